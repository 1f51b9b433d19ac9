"""The README's main job and first example on a fresh install, timed.

In a new virtual environment (a temporary folder) this installs the checkout with the pinned
versions (``pip install -e . -c constraints.txt``), runs ``jaxbiman reproduce`` into a temporary
folder, compares its ``summary.md`` byte for byte with the stored ``docs/reproduce/summary.md``,
and runs the README's first example (its first ``python`` code block) in a fresh process. Each
step's wall time, the machine and the commit go to ``benchmarks/fresh_install.json``.

    python benchmarks/fresh_install.py [--json benchmarks/fresh_install.json]

The install needs the package index (or a local mirror pip is configured for).
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import platform
import re
import subprocess
import sys
import tempfile
import time

ROOT = pathlib.Path(__file__).resolve().parents[1]


def timed(cmd, **kw) -> float:
    """Run ``cmd`` (checked); its wall time in seconds."""
    t0 = time.perf_counter()
    subprocess.run(cmd, check=True, **kw)
    return time.perf_counter() - t0


def first_example() -> str:
    """The README's first ``python`` code block."""
    text = (ROOT / "README.md").read_text()
    return re.search(r"```python\n(.*?)```", text, re.DOTALL).group(1)


def git(*args) -> str:
    return subprocess.run(["git", "-C", str(ROOT), *args], capture_output=True, text=True,
                          check=True).stdout.strip()


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--json", default=str(ROOT / "benchmarks" / "fresh_install.json"))
    a = p.parse_args(argv)
    env = {k: v for k, v in os.environ.items() if k not in ("XLA_FLAGS", "JAXBIMAN_CACHE",
                                                            "JAX_COMPILATION_CACHE_DIR")}
    with tempfile.TemporaryDirectory() as tmp:
        tmp = pathlib.Path(tmp)
        venv, out = tmp / "venv", tmp / "reproduce"
        python = venv / "bin" / "python"
        make = timed([sys.executable, "-m", "venv", str(venv)])
        install = timed([str(python), "-m", "pip", "install", "-q", "-e", str(ROOT), "-c",
                         str(ROOT / "constraints.txt")], env=env)
        # a fresh compilation cache, so the timing is a first run's
        env["JAXBIMAN_CACHE"] = str(tmp / "cache")
        reproduce = timed([str(venv / "bin" / "jaxbiman"), "reproduce", "--out", str(out)],
                          env=env, cwd=tmp, stdout=subprocess.DEVNULL)
        stored = (ROOT / "docs" / "reproduce" / "summary.md").read_text()
        equal = (out / "summary.md").read_text() == stored
        example = timed([str(python), "-c", first_example()], env=env, cwd=tmp)
        versions = subprocess.run([str(python), "-c", "import jax, numpy; print(jax.__version__,"
                                   " numpy.__version__)"], capture_output=True, text=True,
                                  check=True).stdout.split()
    from jaxbiman.bench.timing import cpu_model  # this checkout's, for the machine's name

    doc = {"commit": git("rev-parse", "HEAD"),
           "dirty": bool(git("status", "--porcelain", "--untracked-files=no")),
           "time": time.strftime("%Y-%m-%d %H:%M:%S"), "processor": cpu_model(),
           "cpus_usable": len(os.sched_getaffinity(0)), "python": platform.python_version(),
           "jax": versions[0], "numpy": versions[1],
           "seconds": {"venv": round(make, 1), "install": round(install, 1),
                       "reproduce": round(reproduce, 1), "first_example": round(example, 1)},
           "summary_md_equals_stored": equal}
    pathlib.Path(a.json).write_text(json.dumps(doc, indent=1) + "\n")
    print(json.dumps(doc, indent=1))
    if not equal:
        sys.exit("summary.md differs from docs/reproduce/summary.md")


if __name__ == "__main__":
    main()
