"""How long a user waits for the first result, cold and warm, on this checkout and optionally
on an earlier commit (a ``git worktree``), side by side in one run: the programs and the
readings of ``jaxbiman bench``'s compile-latency section (:mod:`jaxbiman.bench.latency`), run
on each checkout's own package.

    python benchmarks/compile_latency.py [REV] [--only NAME ...] [--json F]

Writes ``compile_latency.json`` (every reading, the machine, the commits) and
``compile_latency.md`` beside this file.
"""

from __future__ import annotations

import argparse
import json
import pathlib
import subprocess
import sys
import tempfile

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from jaxbiman.bench.latency import PROGRAMS, cold_and_warm  # noqa: E402


def render(doc: dict) -> str:
    from jaxbiman.bench.timing import cpu_model

    env = doc["environment"]
    heads = [("this commit", doc["commit"])] + ([("earlier", doc["earlier"])]
                                                if doc.get("earlier") else [])
    lines = [
        "# Compile latency: the wait for a first result",
        "",
        f"One run of `python benchmarks/compile_latency.py"
        f"{' ' + doc['earlier'] if doc.get('earlier') else ''}` on "
        f"{cpu_model()}, {env['cpus_usable']} cores, {env['time'][:10]}: commit "
        f"{(doc['commit'] or 'unknown')[:7]}{' (with changes)' if doc.get('dirty') else ''}"
        + (f" against {doc['earlier']}" if doc.get("earlier") else "")
        + f"; jax {env['jax']}, float64, default XLA options. Cold: a fresh process with an "
        "empty persistent compilation cache; warm: a second fresh process on that cache. "
        "Seconds; *first result* = tracing and lowering + compile (a cache load when warm) + "
        "the first call. The programs are described in `benchmarks/compile_latency.py`.",
        "",
        "| program | commit | StableHLO ops | cold: trace + lower | cold: compile | cold: first "
        "result | warm: trace + lower | warm: load | warm: first result |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for program in doc["programs"]:
        for label, _ in heads:
            r = doc["readings"][label].get(program)
            if r is None:
                continue
            c, w = r["cold"], r["warm"]
            lines.append(f"| {program} | {label} | {c['stablehlo_ops']:,} | "
                         f"{c['trace_lower_s']:.1f} | {c['compile_s']:.1f} | "
                         f"{c['first_result_s']:.1f} | {w['trace_lower_s']:.1f} | "
                         f"{w['compile_s']:.1f} | {w['first_result_s']:.1f} |")
    return "\n".join(lines) + "\n"


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("rev", nargs="?", help="an earlier commit to measure side by side")
    ap.add_argument("--only", action="append", choices=PROGRAMS, help="measure only these")
    ap.add_argument("--json", default=str(ROOT / "benchmarks" / "compile_latency.json"))
    args = ap.parse_args(argv)
    from jaxbiman.bench import environment

    programs = args.only or list(PROGRAMS)
    env = environment()
    doc = {"environment": env, "commit": env.get("commit"), "dirty": env.get("dirty"),
           "earlier": args.rev, "programs": programs,
           "readings": {"this commit": {}, "earlier": {}}}
    trees = [("this commit", ROOT)]
    worktree = None
    if args.rev:
        worktree = pathlib.Path(tempfile.mkdtemp(prefix="jaxbiman-earlier-"))
        subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", str(worktree),
                        args.rev], check=True, capture_output=True)
        trees.append(("earlier", worktree))
    try:
        for program in programs:
            for label, path in trees:
                print(f"{program}, {label} ...", flush=True)
                doc["readings"][label][program] = cold_and_warm(program, path)
                print("  ", json.dumps(doc["readings"][label][program]), flush=True)
    finally:
        if worktree is not None:
            subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force",
                            str(worktree)], capture_output=True)
    out = pathlib.Path(args.json)
    out.write_text(json.dumps(doc, indent=2) + "\n")
    out.with_suffix(".md").write_text(render(doc))
    print(render(doc))


if __name__ == "__main__":
    main()
