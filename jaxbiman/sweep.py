"""Parameter sweeps: ``vmap`` of :func:`jaxbiman.simulate.evaluate` over a grid of conditions.

A sweep treats a rollout as a pure function ``scenario -> Summary``. Any leaf of the scenario
can be an axis, named by its dotted path (``'vibration.amplitude'``, ``'ball.mass'``,
``'controller.task.q_stiffness'`` for a whole vector...). Conditions run in fixed-size chunks, one
compilation for all of them; with several devices each chunk is sharded across them. Each
finished chunk is written to ``out/chunks/`` atomically, so an interrupted sweep resumes where it
stopped and loses nothing already computed.
"""

from __future__ import annotations

import dataclasses
import hashlib
import itertools
import json
import os
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from .scenarios import Scenario, get_path, set_path, validate
from .simulate import evaluate

__all__ = ["grid", "batched_scenario", "run_sweep", "load_sweep"]


def grid(axes: dict) -> dict:
    """Cartesian product of axis values: ``{path: (N, ...) array}`` with N = prod of lengths."""
    names = list(axes)
    values = [np.asarray(axes[k], dtype=float) for k in names]
    for k, v in zip(names, values, strict=True):
        if v.ndim == 0 or len(v) == 0:
            raise ValueError(f"sweep axis {k!r} must be a non-empty sequence, got {axes[k]!r}")
    index = list(itertools.product(*[range(len(v)) for v in values]))
    return {k: np.stack([v[i[j]] for i in index]) for j, (k, v) in enumerate(zip(names, values,
                                                                              strict=True))}


def batched_scenario(base: Scenario, conditions: dict):
    """``(scenario, in_axes)``: base with each swept leaf replaced by its (N, ...) values.

    ``in_axes`` is the matching pytree of 0 (swept) and None (shared), for ``jax.vmap``.
    """
    sc = base
    axes = jax.tree_util.tree_map(lambda _: None, base)
    for path, values in conditions.items():
        leaf = np.asarray(get_path(base, path))
        # the scenario's dtype (a float32 scenario gets float32 axes, or the scan's carry
        # would mix precisions)
        dtype = leaf.dtype if np.issubdtype(leaf.dtype, np.floating) else np.float64
        values = np.asarray(values, dtype=dtype)
        if values.shape[1:] != leaf.shape:
            if values.ndim == 1 and leaf.ndim >= 1:  # a scalar axis scales a whole vector leaf
                values = values.reshape((-1,) + (1,) * leaf.ndim) * leaf
            else:
                raise ValueError(f"sweep axis {path!r}: values of shape {values.shape[1:]} per "
                                 f"condition, expected {leaf.shape}")
        sc = set_path(sc, path, jnp.asarray(values))
        axes = set_path(axes, path, 0)
    return sc, axes


def _take(tree, axes, sl):
    return jax.tree_util.tree_map(lambda x, a: x if a is None else x[sl], tree, axes,
                                  is_leaf=lambda x: x is None)


def _fingerprint(base: Scenario, conditions: dict, chunk: int, engine: str = "fast") -> str:
    h = hashlib.sha256()
    for leaf in jax.tree_util.tree_leaves(base):
        h.update(np.asarray(leaf).tobytes())
    h.update(repr(jax.tree_util.tree_structure(base)).encode())
    for k, v in conditions.items():
        h.update(k.encode())
        h.update(np.asarray(v).tobytes())
    h.update(str(chunk).encode())
    if engine != "reference":  # stores written before engines existed came from the reference
        h.update(engine.encode())
    return h.hexdigest()[:16]


def _progress_bar(done, total, t0, width=30):
    frac = done / max(total, 1)
    elapsed = time.perf_counter() - t0
    eta = elapsed / frac - elapsed if frac > 0 else float("nan")
    bar = "#" * int(width * frac) + "-" * (width - int(width * frac))
    return f"\r[{bar}] {done}/{total} conditions, {elapsed:6.1f} s elapsed, ETA {eta:6.1f} s"


def run_sweep(base: Scenario, axes: dict, *, out: str | Path | None = None, chunk: int = 256,
              progress=None, product: bool = True, engine: str = "fast") -> dict:
    """Evaluate ``base`` at every condition of ``axes``; returns ``{field: (N, ...) array}``.

    Args:
        base: scenario of the shared values (e.g. ``paper_scenario('task_space')``).
        axes: ``{dotted path: values}``; with ``product=True`` the Cartesian grid of them, else
            equal-length per-condition values.
        out: folder for resumable results (``chunks/*.npz``, ``results.npz``, ``sweep.json``).
        chunk: conditions per compiled call (padded; a multiple of the device count is used).
        progress: callable taking a string (a progress bar line), or None.
        engine: ``'fast'`` (the batched kernels, default) or ``'reference'`` (the array step;
            same numbers to round-off), see :data:`jaxbiman.simulate.ENGINES`.

    The result holds every :class:`~jaxbiman.metrics.Summary` field plus the axis values.
    """
    if not axes:
        raise ValueError("run_sweep: axes is empty; give at least one {dotted path: values}")
    if product:
        conditions = grid(axes)
    else:
        conditions = {k: np.asarray(v, float) for k, v in axes.items()}
        lengths = {k: (len(v) if v.ndim else 0) for k, v in conditions.items()}
        if len(set(lengths.values())) != 1 or 0 in lengths.values():
            raise ValueError(f"run_sweep(product=False): every axis needs the same number (>= 1)"
                             f" of values, got lengths {lengths}")
    n = len(next(iter(conditions.values())))
    batched, in_axes = batched_scenario(base, conditions)
    validate(batched, batched=True)  # every condition, before anything compiles
    devices = jax.devices()
    chunk = max(len(devices), (min(chunk, n) + len(devices) - 1) // len(devices) * len(devices))
    n_chunks = (n + chunk - 1) // chunk
    fn = jax.jit(jax.vmap(lambda sc: evaluate(sc, engine=engine), in_axes=(in_axes,)))
    sharding = None
    if len(devices) > 1:
        mesh = jax.sharding.Mesh(np.array(devices), ("batch",))
        sharding = jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec("batch"))

    chunk_dir = None
    if out is not None:
        out = Path(out)
        chunk_dir = out / "chunks"
        chunk_dir.mkdir(parents=True, exist_ok=True)
        fp = _fingerprint(base, conditions, chunk, engine)
        meta = out / "sweep.json"
        if meta.exists() and json.loads(meta.read_text()).get("fingerprint") != fp:
            raise ValueError(f"{out} holds a different sweep; choose another --out or delete it")
        meta.write_text(json.dumps({"fingerprint": fp, "n_conditions": n, "chunk": chunk,
                                    "axes": {k: np.asarray(v).tolist() for k, v in axes.items()},
                                    "product": product}, indent=1))

    parts = []
    t0 = time.perf_counter()
    for c in range(n_chunks):
        lo, hi = c * chunk, min((c + 1) * chunk, n)
        path = chunk_dir / f"chunk_{c:05d}.npz" if chunk_dir is not None else None
        if path is not None and path.exists():
            with np.load(path) as f:
                parts.append({k: f[k] for k in f.files})
        else:
            idx = np.minimum(np.arange(lo, lo + chunk), n - 1)  # pad with the last condition
            sub = _take(batched, in_axes, idx)
            if sharding is not None:
                sub = jax.tree_util.tree_map(
                    lambda x, a: x if a is None else jax.device_put(x, sharding), sub, in_axes,
                    is_leaf=lambda x: x is None)
            res = jax.device_get(fn(sub))
            part = {f.name: np.asarray(getattr(res, f.name))[: hi - lo]
                    for f in dataclasses.fields(res)}
            if path is not None:
                tmp = path.with_suffix(".tmp.npz")
                np.savez(tmp, **part)
                os.replace(tmp, path)
            parts.append(part)
        if progress:
            progress(_progress_bar(hi, n, t0))
    result = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
    result.update({f"axis:{k}": np.asarray(v) for k, v in conditions.items()})
    if out is not None:
        np.savez(out / "results.npz", **result)
    return result


def load_sweep(out: str | Path) -> dict:
    """Results of a finished sweep written by :func:`run_sweep`."""
    with np.load(Path(out) / "results.npz") as f:
        return {k: f[k] for k in f.files}
