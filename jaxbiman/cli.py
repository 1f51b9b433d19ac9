"""Command line: ``jaxbiman {info,reproduce,sweep,tune,boundary,bench}``; parses, then calls the
layers."""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from .core.cache import default_cache_dir, use_compilation_cache

#: where the CLI keeps JAX's persistent compilation cache (a second run starts at once).
CACHE_DIR = default_cache_dir()


def configure_jax(cpu_devices: int | None = None, cache_dir=CACHE_DIR,
                  multi_output: bool = False) -> None:
    """Process-wide JAX set-up of the command line, done before any computation: float64, one
    XLA:CPU device per core (``cpu_devices``, default all cores; sweeps shard their batch over
    them), XLA:CPU's options for the engines (:func:`jaxbiman.engine.fast.xla.use_cpu_options`:
    the scan of one scenario compiled as one kernel, batches kernel by kernel, and with
    ``multi_output`` multi-output fusion for the fast engine's batches; unless ``XLA_FLAGS``
    sets XLA's backend options itself) and the persistent compilation cache. A library user
    does the same with ``jax.config.update("jax_num_cpu_devices", os.cpu_count())`` and
    ``use_cpu_options()`` (``use_cpu_options(True)`` for sweeps) right after ``import jax``.
    Where JAX has started already (e.g. the CLI called from a test), the device count and flags
    stay."""
    import jax

    from .engine.fast import xla

    jax.config.update("jax_enable_x64", True)
    try:
        jax.config.update("jax_num_cpu_devices", cpu_devices or os.cpu_count() or 1)
    except RuntimeError:  # backends initialised before us: keep what the process has
        pass
    else:
        xla.use_cpu_options(multi_output)
    if cache_dir:
        use_compilation_cache(cache_dir)


def _info(args) -> int:
    import numpy as np

    import jaxbiman as jb

    if args.arm == "puma560":
        arm = jb.puma560(armature=not args.no_armature, friction=args.friction)
    elif args.no_armature or args.friction:
        raise ValueError(f"--no-armature and --friction are PUMA 560 options; the {args.arm} "
                         f"model has neither armature nor friction data")
    else:
        arm = jb.ARMS[args.arm].build()
    spec = jb.ARMS[args.arm]
    q = spec.posture
    np.set_printoptions(precision=4, suppress=True)
    print(f"{spec.description}, {arm.n} joints, SI units")
    print("  joint   placement P_i translation (m)   mass (kg)  Jm G^2 (kg m^2)  effort (N m)")
    t = np.asarray(arm.placement_translation)
    for i in range(arm.n):
        x, y, z = t[i + 1]
        print(f"  {i + 1:4d}   {x:8.4f} {y:8.4f} {z:8.4f}        {float(arm.mass[i]):9.2f} "
              f"{float(arm.armature[i]):12.4f}  {float(arm.effort_limit[i]):12.1f}")
    print("nominal posture q0 (rad):", q)
    print("fkine(q0) translation (m):", np.asarray(jb.fkine(arm, q))[:3, 3])
    print("gravity_torque(q0) (N m):", np.asarray(jb.gravity_torque(arm, q)))
    print("mass_matrix(q0) (kg m^2):\n", np.asarray(jb.mass_matrix(arm, q)))
    import jax

    devices = jax.devices()
    print(f"JAX: {len(devices)} {devices[0].platform} device(s) (sweeps shard over them), "
          f"float64 {'on' if jax.config.jax_enable_x64 else 'off'}, XLA_FLAGS "
          f"{os.environ.get('XLA_FLAGS') or '(none)'}")
    return 0


def _reproduce(args) -> int:
    from .studies.reproduce import run_reproduction

    base = None
    if args.scenario_file:  # the four studies on this file's arm, ball, path and timing
        from .engine.scenarios import Scenario

        base = Scenario.from_dict(_read_json(args.scenario_file))
    if args.arm != "puma560":
        if base is not None and base.arm.n != 6:
            raise ValueError(f"--arm {args.arm} maps a PUMA 560 scenario, but "
                             f"--scenario-file has a {base.arm.n}-joint arm")
        extra = dict(arm=args.arm)
    else:
        extra = {}
    run_reproduction(args.out, law_form=args.law_form, figures=not args.no_figures,
                     progress=lambda m: print(m, flush=True), base=base, **extra)
    if args.readings:
        from .studies.readings import run_readings

        print("readings matrix: the four studies under each reading of the paper's "
              "ambiguities", flush=True)
        run_readings(args.out, progress=lambda m: print(m, flush=True))
        print(f"wrote {args.out}/readings.md, readings.json", flush=True)
    return 0


def _bench(args) -> int:
    from . import bench

    results = bench.run_bench(quick=args.quick, json_path=args.json, sections=args.section,
                              progress=lambda m: print(m, file=sys.stderr, flush=True))
    print(bench.format_table(results))
    return 0


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"wants an integer >= 1, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"wants an integer >= 1, got {value}")
    return value


def _positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"wants a number > 0, got {text!r}") from None
    if not value > 0 or value == float("inf"):  # also rejects nan
        raise argparse.ArgumentTypeError(f"wants a finite number > 0, got {text!r}")
    return value


def _parse_axis(text: str):
    """'path=start:stop:num' (inclusive linspace) or 'path=v1,v2,...'."""
    import numpy as np

    if "=" not in text:
        raise argparse.ArgumentTypeError(f"--axis wants PATH=VALUES, got {text!r}")
    path, values = text.split("=", 1)
    try:
        if ":" in values:
            start, stop, num = values.split(":")
            if int(num) < 1:
                raise ValueError(f"the number of values must be >= 1, got {num}")
            return path, np.linspace(float(start), float(stop), int(num))
        return path, np.array([float(v) for v in values.split(",")])
    except ValueError as err:
        raise argparse.ArgumentTypeError(f"--axis {text!r}: {err}") from None


def _summary_metrics() -> tuple:
    from .models.metrics import Summary

    return Summary.names()


def _read_json(path, flag: str = "--scenario-file") -> dict:
    import json

    try:
        return json.loads(Path(path).read_text())
    except json.JSONDecodeError as err:
        raise ValueError(f"{flag} {path}: not JSON ({err})") from None


#: the paper scenario each command starts from when neither --scenario nor --gains says
DEFAULT_SCENARIO = {"sweep": "task_space", "tune": "hybrid_external",
                    "boundary": "task_space_external"}


def _gains_doc(args):
    """The ``--gains`` JSON document (None without the flag)."""
    gains = getattr(args, "gains", None)
    return _read_json(gains, "--gains") if gains else None


def _resolve_scenario(args, doc) -> None:
    """Set ``args.scenario``: as given; else the scenario ``--gains`` was tuned on (a
    ``tuned.json`` records it); else the command's default. Gains tuned on one paper scenario
    are refused on another, which would run another controller with them."""
    from .engine.scenarios import PAPER_SCENARIOS

    tuned_on = doc.get("scenario") if isinstance(doc, dict) else None
    tuned_on = tuned_on if tuned_on in PAPER_SCENARIOS else None  # a file's base is not named
    if args.scenario is None:
        args.scenario = tuned_on if tuned_on and not args.scenario_file else \
            DEFAULT_SCENARIO[args.command]
    elif tuned_on and tuned_on != args.scenario and not args.scenario_file:
        raise UsageError(f"--gains {args.gains} was tuned on scenario {tuned_on!r}, not "
                         f"--scenario {args.scenario!r}; drop --scenario to use {tuned_on!r}, "
                         f"or pass a {{path: value}} JSON of the gains to apply them elsewhere")


def _base_scenario(args, **overrides):
    """The study's starting scenario: ``--scenario-file`` (a ``Scenario.to_dict`` JSON), else
    the paper scenario ``--scenario`` (default: the one ``--gains`` was tuned on); then
    ``overrides``, then the ``--gains``."""
    from .engine.scenarios import Scenario, paper_scenario

    doc = _gains_doc(args)
    _resolve_scenario(args, doc)
    if args.scenario_file:
        sc = Scenario.from_dict(_read_json(args.scenario_file))
        sc = sc.replace(**overrides) if overrides else sc
    else:
        sc = paper_scenario(args.scenario, **overrides)
    return sc.with_gains(doc) if doc is not None else sc


def _sweep(args) -> int:
    import json
    from pathlib import Path

    import numpy as np

    from .core import progress
    from .studies.sweep import run_sweep
    from .views import plots

    names = [path for path, _ in args.axis]
    twice = sorted({k for k in names if names.count(k) > 1})
    if twice:
        raise UsageError(f"--axis {twice[0]} is given more than once; give each path once")
    axes = dict(args.axis)
    overrides = {"n_steps": args.steps} if args.steps else {}
    base = _base_scenario(args, substeps=args.substeps, **overrides)
    n = int(np.prod([len(v) for v in axes.values()]))
    show = progress.printer()
    show(f"sweep of {args.scenario_file or args.scenario}: {n} conditions x {base.n_steps} "
         f"control steps -> {args.out}")
    res = run_sweep(base, axes, out=args.out, chunk=args.chunk, progress=show,
                    engine=args.engine)
    show.close()
    out = Path(args.out)
    (out / "scenario.json").write_text(json.dumps(base.to_dict(), indent=1))  # the study's base
    fig = plots.fig_sweep(res, names[0], names[1] if len(names) > 1 else None, args.metric)
    fig.savefig(out / "sweep.png", dpi=110)
    rows = ["\t".join(names + ["completed", "failure_time_s", args.metric + "_mean"])]
    metric = np.asarray(res[args.metric]).reshape(n, -1).mean(axis=1)
    for i in range(n):
        vals = [f"{np.ravel(res['axis:' + k][i])[0]:g}" for k in names]
        rows.append("\t".join(vals + [str(bool(res["completed"][i])),
                                       f"{res['failure_time_s'][i]:g}", f"{metric[i]:.6g}"]))
    (out / "results.tsv").write_text("\n".join(rows) + "\n")
    done = int(np.sum(res["completed"]))
    print(json.dumps({"conditions": n, "completed": done, "out": str(out)}))
    return 0


def _parse_bracket(text: str):
    """``--along PATH=LO:HI``: the traced path and its bracket."""
    path, eq, values = text.partition("=")
    try:
        parts = values.split(":")
        if not eq or len(parts) != 2:
            raise ValueError("wants PATH=LO:HI")
        lo, hi = (float(v) for v in parts)
    except ValueError as err:
        raise argparse.ArgumentTypeError(f"--along {text!r}: {err} (e.g. "
                                         f"push.amplitude=10:400)") from None
    return path, (lo, hi)


def _boundary(args) -> int:
    import json

    import numpy as np

    from .core import progress
    from .studies.boundaries import boundary, sensitivity, sensitivity_table
    from .views import plots

    args.across = args.across or []
    names = [path for path, _ in args.across]
    twice = sorted({k for k in names if names.count(k) > 1})
    if twice:
        raise UsageError(f"--across {twice[0]} is given more than once; give each path once")
    overrides = {"n_steps": args.steps} if args.steps else {}
    base = _base_scenario(args, substeps=args.substeps, **overrides)
    along, bracket = args.along
    show = progress.printer()
    n = int(np.prod([len(v) for _, v in args.across])) if args.across else 1
    res = boundary(base, along, dict(args.across), bracket=bracket, tol=args.tol,
                   engine=args.engine, progress=show)
    out = res.save(args.out)
    (out / "scenario.json").write_text(json.dumps(base.to_dict(), indent=1))
    label = args.scenario_file or args.scenario
    plots.fig_boundary({label: res}).savefig(out / "boundary.png", dpi=90)
    print(res.table())
    if args.sensitivity:
        show("d(critical)/d log(gain) by the implicit function theorem ...")
        sens = sensitivity(res, base)
        (out / "sensitivity.json").write_text(json.dumps(sens, indent=1))
        table = sensitivity_table(res, sens)
        (out / "sensitivity.txt").write_text(table + "\n")
        print(table)
    print(json.dumps({"points": n, "found": int(np.sum(res.status == "found")),
                      "rollouts": int(res.rollouts.sum()), "out": str(out)}))
    return 0


def _parse_conditions(text: str):
    """``--train``/``--heldout`` SPEC: ``PATH=LOW:HIGH[,PATH=LOW:HIGH...][,n=N][,seed=S]``
    (a Latin hypercube of N conditions, default 16, seed 0) or a JSON file ``{path: [values]}``.
    Returns ``(conditions, spec)`` with ``spec`` the text, for the record."""
    import json

    import numpy as np

    if text.endswith(".json"):
        try:
            doc = json.loads(Path(text).read_text())
        except (OSError, json.JSONDecodeError) as err:
            raise argparse.ArgumentTypeError(f"{text}: {err}") from None
        if not isinstance(doc, dict) or not doc:
            raise argparse.ArgumentTypeError(f"{text}: wants {{path: [values]}}")
        return {k: np.atleast_1d(np.asarray(v, float)) for k, v in doc.items()}, text
    ranges, n, seed = {}, 16, 0
    for part in text.split(","):
        key, eq, value = part.partition("=")
        try:
            if not eq:
                raise ValueError("each part is KEY=VALUE")
            if key == "n":
                n = int(value)
            elif key == "seed":
                seed = int(value)
            else:
                low, high = value.split(":")
                ranges[key] = (float(low), float(high))
        except ValueError as err:
            raise argparse.ArgumentTypeError(
                f"{text!r}: {err} (SPEC is PATH=LOW:HIGH,...,n=N,seed=S or a .json file)"
            ) from None
    if not ranges:
        raise argparse.ArgumentTypeError(f"{text!r}: name at least one PATH=LOW:HIGH")
    from .studies.sweep import sample

    try:  # sample checks n >= 1 and finite LOW <= HIGH
        return sample(ranges, n, seed=seed), text
    except ValueError as err:
        raise argparse.ArgumentTypeError(f"{text!r}: {err}") from None


def _tune(args) -> int:
    import json

    from .core import progress
    from .studies.tuning import tune
    from .views import plots

    if args.steps is not None:
        print("jaxbiman tune: --steps is deprecated (here it meant gradient updates, elsewhere "
              "control steps); use --updates", file=sys.stderr)
        args.updates = args.steps
    overrides = {"n_steps": args.steps_horizon} if args.steps_horizon else {}
    base = _base_scenario(args, **overrides)
    # the tuned gains on the full horizon: the tuning horizon is a fact about the tuning
    # (recorded in tuned.json), not about the scenario a later sweep should run
    full = _base_scenario(args) if overrides else base
    if args.train is not None:
        return _tune_robust(args, base, full)
    for flag in ("heldout", "compare", "cvar", "reject", "effort_limit", "linesearch"):
        if getattr(args, flag) is not None:
            raise UsageError(f"--{flag.replace('_', '-')} needs --train (the batch of "
                             f"conditions to tune over)")
    res = tune(base, args.param, steps=args.updates, learning_rate=args.lr,
               progress=progress.printer())
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    doc = {"scenario": None if args.scenario_file else args.scenario,
           "scenario_file": args.scenario_file, "method": res.method,
           "gains": res.gains(), "cost": res.cost.tolist(), "seconds": res.seconds,
           "tuning_n_steps": base.n_steps,
           "initial": {p: v[0].tolist() for p, v in res.params.items()}}
    # the gains, loadable back: Scenario.with_gains("out/tune/tuned.json") or sweep --gains
    (out / "tuned.json").write_text(json.dumps(doc, indent=1))
    (out / "tuned_scenario.json").write_text(
        json.dumps(full.with_gains(res.gains()).to_dict(), indent=1))
    fig, ax = plots.plt.subplots(figsize=(5, 3.5), constrained_layout=True)
    ax.plot(res.cost, "-o", ms=3)
    ax.set_xlabel("update")
    ax.set_ylabel("cost")
    ax.set_title(f"tuning {', '.join(args.param)}")
    fig.savefig(out / "cost.png", dpi=110)
    print(json.dumps({"initial_cost": doc["cost"][0], "final_cost": doc["cost"][-1],
                      "tuned": doc["gains"], "out": str(out)}, indent=1))
    return 0


def _tune_robust(args, base, full) -> int:
    import json

    from .core import progress
    from .studies.tuning import RobustObjective
    from .studies.tuning_study import compare, write_study

    train, train_spec = args.train
    objective = RobustObjective(base, args.param, train, cvar=args.cvar,
                                effort_weight=args.effort_weight, engine=args.engine,
                                effort_limit=args.effort_limit)
    compared = set(args.compare or [])
    heldout = {spec: conditions for conditions, spec in args.heldout or []}
    show = progress.printer()  # compare checks each held-out set against train first
    study = compare(objective, heldout, steps=args.updates, learning_rate=args.lr,
                    cma="cma" in compared, cma_budget_factor=args.cma_budget,
                    hybrid={} if "hybrid" in compared else None, reject=args.reject,
                    linesearch=args.linesearch,
                    population=args.population, sigma=args.sigma, seed=args.seed,
                    progress=show)
    show.close()
    written = write_study(args.out, study, full_scenario=full,
                          meta={"scenario": None if args.scenario_file else args.scenario,
                                "scenario_file": args.scenario_file,
                                "tuning_n_steps": base.n_steps, "train": train_spec})
    print(json.dumps({"train": train_spec, "conditions": objective.conditions,
                      "initial_cost": float(study["gradient"].cost[0]),
                      "equal_budget": study["equal_budget"], "heldout": study["heldout"],
                      "wrote": [str(p) for p in written]}, indent=1))
    return 0


class UsageError(ValueError):
    """A mistake on the command line found after parsing (reported like argparse's)."""


class _HELP(argparse.ArgumentDefaultsHelpFormatter):
    """Every option's help shows its default; options without a value default (None, flags)
    say what happens in words instead of '(default: None)'."""

    def _get_help_string(self, action):
        if action.default is None or action.default is False or action.required:  # not 0
            return action.help
        return super()._get_help_string(action)


class _Parser(argparse.ArgumentParser):
    """argparse, but a mistake is one line (no usage dump): ``jaxbiman sweep: error: ...``."""

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def _scenario_options(parser, command: str) -> None:
    """--scenario-file, --scenario and --gains: where a study's scenario comes from."""
    from .engine.scenarios import PAPER_SCENARIOS

    parser.add_argument("--scenario-file", default=None, metavar="FILE",
                        help="start from this scenario (JSON of Scenario.to_dict, e.g. a "
                             "sweep's scenario.json or tune's tuned_scenario.json) instead of "
                             "--scenario")
    parser.add_argument("--scenario", default=None, choices=PAPER_SCENARIOS,
                        help="paper scenario to start from (default: the one --gains was tuned "
                             f"on, else {DEFAULT_SCENARIO[command]})")
    parser.add_argument("--gains", default=None, metavar="FILE",
                        help="set these gains first: a tune tuned.json (or {path: value} JSON)")


def _timing_options(parser) -> None:
    """--steps and --substeps: the horizon and the physics step of each rollout."""
    parser.add_argument("--steps", type=_positive_int, default=None,
                        help="control steps (default: one period of the trajectory)")
    parser.add_argument("--substeps", type=_positive_int, default=1,
                        help="physics steps per control step")


def build_parser() -> argparse.ArgumentParser:
    """The argument parser (one subcommand per study); every option's help shows its default."""
    from .arms.registry import ARMS
    from .engine.simulate import ENGINES
    from .models.adaptation import FORMS
    from .studies.tuning import LINESEARCHES

    engines = [e for e in ENGINES if e != "auto"]  # the ones a batched call names itself
    p = _Parser(
        prog="jaxbiman", formatter_class=_HELP,
        description="Differentiable JAX simulator of biomimetic hybrid adaptive control of two "
                    "PUMA 560 arms carrying a vibrating ball (Smith et al.).")
    p.add_argument("--cpu-devices", type=_positive_int, default=None, metavar="N",
                   help="XLA:CPU devices to shard batches over (default: one per core)")
    p.add_argument("--no-cache", action="store_true",
                   help=f"do not use the persistent compilation cache ({CACHE_DIR})")
    p.add_argument("--debug", action="store_true",
                   help="show the full traceback of an error (also: JAXBIMAN_DEBUG=1)")
    sub = p.add_subparsers(dest="command", metavar="COMMAND")
    info = sub.add_parser("info", help="print the arm model and a few reference values",
                          formatter_class=_HELP)
    info.add_argument("--arm", default="puma560", choices=list(ARMS),
                      help="which shipped arm (jaxbiman.arms)")
    info.add_argument("--no-armature", action="store_true", help="drop motor inertia Jm G^2")
    info.add_argument("--friction", action="store_true", help="include joint friction")
    info.set_defaults(func=_info, parser=info)
    rep = sub.add_parser("reproduce", help="run the paper's studies (Secs. IV-V): figures, "
                         "summary.md, summary.json", formatter_class=_HELP)
    rep.add_argument("--out", default="out/reproduce", help="output folder")
    rep.add_argument("--law-form", default="per_step", choices=list(FORMS),
                     help="adaptation law as printed per control step, or its rate form")
    rep.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    rep.add_argument("--scenario-file", default=None, metavar="FILE",
                     help="run the four studies on this scenario's arm, ball, trajectory, "
                          "limits and timing (JSON of Scenario.to_dict; the studies set the "
                          "controller and the disturbances)")
    rep.add_argument("--arm", default="puma560", choices=list(ARMS),
                     help="run the studies on two of this arm (jaxbiman.arms: its posture, "
                          "the paper's per-joint gains by joint role, disturbances scaled by "
                          "payload)")
    rep.add_argument("--readings", action="store_true",
                     help="also run the readings matrix: the claims under each reading of the "
                          "paper's ambiguities (readings.md, readings.json; about 2.5 minutes "
                          "more on 2 cores)")
    rep.set_defaults(func=_reproduce, parser=rep)

    sw = sub.add_parser("sweep", help="evaluate a scenario over a grid of parameters (vmap, "
                        "resumable)", formatter_class=_HELP)
    _scenario_options(sw, "sweep")
    sw.add_argument("--axis", action="append", type=_parse_axis, required=True,
                    metavar="PATH=VALUES", help="e.g. vibration.amplitude=0:20:21 or "
                    "vibration.frequency=50,100,200 (repeat for a grid)")
    _timing_options(sw)
    sw.add_argument("--chunk", type=_positive_int, default=256,
                    help="conditions per compiled call")
    sw.add_argument("--engine", default="fast", choices=engines,
                    help="the batched kernels, or the reference step (same numbers; compiles "
                         "faster, runs slower per step; see docs/PERFORMANCE.md)")
    sw.add_argument("--metric", default="rms_tracking_error", choices=_summary_metrics(),
                    metavar="METRIC", help="Summary field to plot and tabulate (any field of "
                    "jaxbiman.Summary, e.g. effort, peak_stiffness_diag)")
    sw.add_argument("--out", default="out/sweep", help="output folder")
    sw.set_defaults(func=_sweep, parser=sw)
    tu = sub.add_parser("tune", help="tune gains by gradient descent through the rollout",
                        formatter_class=_HELP)
    _scenario_options(tu, "tune")
    tu.add_argument("--param", action="append", required=True, metavar="PATH",
                    help="gain to tune, e.g. controller.margin (repeatable)")
    tu.add_argument("--train", type=_parse_conditions, default=None, metavar="SPEC",
                    help="tune over this batch of conditions: PATH=LOW:HIGH,...,n=N,seed=S "
                         "(Latin hypercube; n=16, seed=0 unless given) or a JSON file "
                         "{path: [values]}; without it, tune the one scenario")
    tu.add_argument("--heldout", type=_parse_conditions, action="append", default=None,
                    metavar="SPEC", help="held-out conditions (as --train, disjoint from it) "
                    "on which paper and tuned gains are compared (repeatable)")
    tu.add_argument("--compare", choices=["cma", "hybrid"], action="append", default=None,
                    help="also tune by CMA-ES (evosax) at the gradient's budget (cma), or by "
                         "gradient descent on a third of it and CMA-ES from its best iterate "
                         "on the rest (hybrid; repeatable)")
    tu.add_argument("--reject", type=_positive_float, default=None, metavar="FRACTION",
                    help="with --train: step rejection, an iterate this fraction costlier "
                         "than the run's best is undone and the step halved")
    tu.add_argument("--linesearch", choices=list(LINESEARCHES), default=None,
                    help="with --train: a line search along each update, --lr its largest "
                         "step (backtracking: Adam's direction, Armijo; lbfgs: L-BFGS, zoom), "
                         "every trial counted in the budget")
    tu.add_argument("--effort-limit", type=_positive_float, default=None, metavar="X",
                    help="with --train: cap each condition's effort rate at X times the "
                         "initial gains' there (a barrier in the robust cost; combine with "
                         "--effort-weight 0 to make effort a constraint only)")
    tu.add_argument("--cma-budget", type=_positive_float, default=1.0, metavar="X",
                    help="CMA-ES budget as a multiple of the gradient run's")
    tu.add_argument("--population", type=_positive_int, default=None,
                    help="CMA-ES gain sets per generation (default: Hansen's 4 + 3 ln D, 12 "
                         "for 19 log-gains)")
    tu.add_argument("--sigma", type=_positive_float, default=0.3,
                    help="CMA-ES initial step on the log-gains")
    tu.add_argument("--seed", type=int, default=0, help="CMA-ES sampling seed")
    tu.add_argument("--cvar", type=_positive_float, default=None, metavar="ALPHA",
                    help="cost over the batch: mean of the worst ALPHA fraction (default: "
                         "the mean)")
    tu.add_argument("--effort-weight", type=float, default=1e-4,
                    help="weight of the effort rate (per N^2 m^2) in the robust cost, whose "
                         "tracking term is the RMS pose error in mm")
    tu.add_argument("--engine", default="auto", choices=list(ENGINES),
                    help="engine of the batched rollouts (auto: the fast engine's gradient "
                         "where its faster updates pay for its longer compile, else the "
                         "reference; same numbers)")
    tu.add_argument("--updates", type=_positive_int, default=20, help="gradient updates")
    tu.add_argument("--steps", type=_positive_int, default=None, help=argparse.SUPPRESS)
    tu.add_argument("--lr", type=_positive_float, default=0.05,
                    help="Adam step on log-gains (with --train: the peak of a cosine decay)")
    tu.add_argument("--steps-horizon", type=_positive_int, default=None,
                    help="control steps per rollout (default: one period of the trajectory)")
    tu.add_argument("--out", default="out/tune",
                    help="output folder: tuned.json (the gains, for sweep --gains or "
                         "Scenario.with_gains), tuned_scenario.json, cost.png; with --train "
                         "also heldout.md/json and, with --compare, tuned_cma.json or "
                         "tuned_hybrid.json")
    tu.set_defaults(func=_tune, parser=tu)
    bo = sub.add_parser("boundary", help="trace the success boundary: the critical value of one "
                        "parameter at each point of a grid (root-finding on the failure "
                        "margin)", formatter_class=_HELP)
    bo.add_argument("--along", type=_parse_bracket, required=True, metavar="PATH=LO:HI",
                    help="the traced scalar field and its bracket, e.g. push.amplitude=10:400")
    bo.add_argument("--across", action="append", type=_parse_axis, default=None,
                    metavar="PATH=VALUES", help="the grid of other conditions, e.g. "
                    "push.frequency=0.2,1,5,10 (repeat for a grid; default: the scenario "
                    "alone)")
    _scenario_options(bo, "boundary")
    bo.add_argument("--tol", type=_positive_float, default=None,
                    help="bracket width at which a point is done (default: (HI - LO) / 1000)")
    _timing_options(bo)
    bo.add_argument("--engine", default="reference", choices=engines,
                    help="engine of the batched margin and its derivative (the reference's "
                         "forward mode compiles and runs faster; see docs/BOUNDARY.md)")
    bo.add_argument("--sensitivity", action="store_true",
                    help="also d(critical)/d log(gain) of every gain (implicit function "
                         "theorem; sensitivity.txt, sensitivity.json)")
    bo.add_argument("--out", default="out/boundary",
                    help="output folder: boundary.txt, boundary.json, boundary.png, "
                         "scenario.json")
    bo.set_defaults(func=_boundary, parser=bo)
    b = sub.add_parser("bench", help="measure speed on this machine (vs Pinocchio and MuJoCo "
                                     "if installed)",
                       formatter_class=_HELP)
    b.add_argument("--quick", action="store_true",
                   help="a few minutes: small sizes, few repeats, not the long sections "
                        "(robust, arms, mujoco; compile latency of the reference engine only)")
    b.add_argument("--json", default=None, metavar="FILE",
                   help="also write results as JSON (default: no file)")
    from .bench import SECTIONS

    b.add_argument("--section", action="append", default=None,
                   choices=[name for name, _ in SECTIONS],
                   help="run only this section (repeatable; default: all, or with --quick the "
                        "quick mode's)")
    b.set_defaults(func=_bench, parser=b)
    return p


def main(argv=None) -> int:
    """Entry point of the ``jaxbiman`` console script.

    A user's mistake (a bad value, an unknown field, an unwritable folder) prints one line,
    ``jaxbiman COMMAND: error: ...``, and exits with code 2; ``--debug`` or ``JAXBIMAN_DEBUG=1``
    shows the traceback instead. Ctrl-C exits with 130; finished sweep chunks stay on disk.
    """
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 0
    if args.func is _bench:  # one device in this process (it starts its own for all cores), and
        configure_jax(args.cpu_devices or 1, None)  # compile times without the cache
    else:
        # multi-output fusion speeds up the fast engine's batches and slows the reference
        # engine and the gradient (engine.fast.xla): only a sweep on the fast engine turns it on
        configure_jax(args.cpu_devices, None if args.no_cache else CACHE_DIR,
                      multi_output=args.command == "sweep" and args.engine == "fast")
    debug = args.debug or os.environ.get("JAXBIMAN_DEBUG", "") not in ("", "0")
    try:
        return args.func(args)
    except KeyboardInterrupt:
        if debug:
            raise
        print(f"\njaxbiman {args.command}: interrupted (finished work is kept)", file=sys.stderr)
        return 130
    except (ValueError, AttributeError, OSError) as err:  # user errors, not bugs
        if debug:
            raise
        message = " ".join(str(err).split()) or type(err).__name__
        args.parser.exit(2, f"{args.parser.prog}: error: {message}\n")


if __name__ == "__main__":
    sys.exit(main())
