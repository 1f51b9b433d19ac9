"""Command line: ``jaxbiman {info,reproduce,bench}``; parses arguments, calls the layers below."""

from __future__ import annotations

import argparse
import sys


def _info(args) -> int:
    import numpy as np

    import jaxbiman as jb

    arm = jb.puma560(armature=not args.no_armature, friction=args.friction)
    np.set_printoptions(precision=4, suppress=True)
    print("PUMA 560 (Corke's standard-DH model), SI units")
    print("  joint   d (m)     a (m)   alpha (rad)  mass (kg)  Jm G^2 (kg m^2)")
    for i in range(arm.n):
        print(f"  {i + 1:4d} {float(arm.d[i]):8.4f} {float(arm.a[i]):8.4f} "
              f"{float(arm.alpha[i]):10.4f} {float(arm.mass[i]):9.2f} "
              f"{float(arm.armature[i]):12.4f}")
    print("fkine(qn) translation (m):", np.asarray(jb.fkine(arm, jb.QN))[:3, 3])
    print("gravity_torque(qn) (N m):", np.asarray(jb.gravity_torque(arm, jb.QN)))
    print("mass_matrix(qn) (kg m^2):\n", np.asarray(jb.mass_matrix(arm, jb.QN)))
    return 0


def _reproduce(args) -> int:
    from .reproduce import run_reproduction

    run_reproduction(args.out, law_form=args.law_form, figures=not args.no_figures,
                     progress=lambda m: print(m, flush=True))
    return 0


def _bench(args) -> int:
    from . import bench

    results = bench.run_bench(quick=args.quick, json_path=args.json,
                              progress=lambda m: print(m, file=sys.stderr, flush=True))
    print(bench.format_table(results))
    return 0


def build_parser() -> argparse.ArgumentParser:
    """The argument parser (one subcommand per study)."""
    p = argparse.ArgumentParser(
        prog="jaxbiman",
        description="Differentiable JAX simulator of biomimetic hybrid adaptive control of two "
                    "PUMA 560 arms carrying a vibrating ball (Smith et al.).")
    sub = p.add_subparsers(dest="command", metavar="COMMAND")
    info = sub.add_parser("info", help="print the arm model and a few reference values")
    info.add_argument("--no-armature", action="store_true", help="drop motor inertia Jm G^2")
    info.add_argument("--friction", action="store_true", help="include joint friction")
    info.set_defaults(func=_info)
    rep = sub.add_parser("reproduce", help="run the paper's studies (Secs. IV-V): figures, "
                         "summary.md, summary.json")
    rep.add_argument("--out", default="out/reproduce", help="output folder (default: %(default)s)")
    rep.add_argument("--law-form", default="per_step", choices=["per_step", "continuous"],
                     help="adaptation law as printed per control step, or its rate form")
    rep.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    rep.set_defaults(func=_reproduce)
    b = sub.add_parser("bench", help="measure speed on this machine (vs Pinocchio if installed)")
    b.add_argument("--quick", action="store_true", help="small sizes, few repeats")
    b.add_argument("--json", default=None, metavar="FILE", help="also write results as JSON")
    b.set_defaults(func=_bench)
    return p


def main(argv=None) -> int:
    """Entry point of the ``jaxbiman`` console script."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 0
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
