"""The timing kit: medians after a warm-up, AOT compile times, XLA's memory analysis, and a
description of the machine the numbers come from."""

from __future__ import annotations

import os
import platform
import statistics
import subprocess
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from .mujoco_adapter import import_mujoco
from .pin_adapter import import_pinocchio

__all__ = ["block", "timeit", "compile_timed", "memory", "environment", "cpu_model", "source"]

def block(x):
    return jax.block_until_ready(x)


def timeit(fn, *args, repeats: int, budget_s: float, warmup: int = 1) -> dict:
    """Median wall time of ``fn(*args)`` over ``repeats`` runs after ``warmup`` runs."""
    for _ in range(warmup):
        block(fn(*args))
    times = []
    for _ in range(max(repeats, 1)):
        t0 = time.perf_counter()
        block(fn(*args))
        times.append(time.perf_counter() - t0)
        if sum(times) > budget_s:
            break
    return {"median_s": statistics.median(times), "min_s": min(times), "repeats": len(times)}


def compile_timed(fn, *args):
    """AOT-compile a jitted ``fn`` for ``args``; returns (compiled, seconds to lower+compile)."""
    t0 = time.perf_counter()
    compiled = fn.lower(*args).compile()
    return compiled, time.perf_counter() - t0


def memory(compiled) -> dict | None:
    """XLA's memory analysis of a compiled computation, bytes (None where unsupported)."""
    try:
        ma = compiled.memory_analysis()
    except Exception:  # noqa: BLE001 - backends without the analysis
        return None
    if ma is None:
        return None
    keys = ("temp_size_in_bytes", "argument_size_in_bytes", "output_size_in_bytes",
            "alias_size_in_bytes", "generated_code_size_in_bytes")
    out = {k: int(getattr(ma, k, 0) or 0) for k in keys}
    out["peak_estimate_bytes"] = (out["temp_size_in_bytes"] + out["argument_size_in_bytes"]
                                  + out["output_size_in_bytes"] - out["alias_size_in_bytes"])
    return out


def source() -> dict:
    """The code the numbers were measured on: ``commit`` (the checkout's HEAD) and ``dirty``
    (whether tracked files differed from it); both None where jaxbiman is not run from a git
    checkout (an installed wheel)."""
    root = Path(__file__).resolve().parents[2]

    def git(*args):
        return subprocess.run(["git", "-C", str(root), *args], capture_output=True, text=True,
                              timeout=30, check=True).stdout.strip()

    try:
        if Path(git("rev-parse", "--show-toplevel")).resolve() != root:
            return {"commit": None, "dirty": None}
        return {"commit": git("rev-parse", "HEAD"),
                "dirty": bool(git("status", "--porcelain", "--untracked-files=no"))}
    except (OSError, subprocess.SubprocessError):
        return {"commit": None, "dirty": None}


def environment() -> dict:
    """What the numbers were measured on: the machine, the versions, XLA's flags, the time and
    the code (:func:`source`)."""
    try:
        affinity = len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        affinity = os.cpu_count()
    try:
        import jaxlib

        jaxlib_version = jaxlib.__version__
    except (ImportError, AttributeError):
        jaxlib_version = None
    pin, mj = import_pinocchio(), import_mujoco()
    return {
        "platform": platform.platform(),
        "machine": platform.machine(),
        "processor": platform.processor() or cpu_model(),
        "cpu_count": os.cpu_count(),
        "cpus_usable": affinity,
        "python": sys.version.split()[0],
        "numpy": np.__version__,
        "jax": jax.__version__,
        "jaxlib": jaxlib_version,
        "backend": jax.default_backend(),
        "devices": [str(d) for d in jax.devices()],
        "dtype": str(jnp.result_type(float)),
        "xla_flags": os.environ.get("XLA_FLAGS", ""),
        "pinocchio": getattr(pin, "__version__", None) if pin else None,
        "mujoco": getattr(mj, "__version__", None) if mj else None,
        "time": time.strftime("%Y-%m-%d %H:%M:%S"),
        **source(),
    }


def cpu_model() -> str:
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return ""
