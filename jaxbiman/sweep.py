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
import warnings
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


def _progress_bar(done, total, elapsed, eta, width=30):
    frac = done / max(total, 1)
    bar = "#" * int(width * frac) + "-" * (width - int(width * frac))
    return (f"[{bar}] {done}/{total} conditions, {elapsed:6.1f} s elapsed, "
            f"ETA {eta:6.1f} s")


class _Store:
    """The on-disk chunk store of one sweep (``out/``): ``sweep.json`` (what is swept),
    ``chunks/chunk_NNNNN.npz`` (one per chunk, each stamped with the sweep's fingerprint) and
    ``results.npz`` (everything, once finished). Writes are atomic (temp file, then rename)."""

    def __init__(self, out: Path, fingerprint: str, meta: dict):
        self.out, self.fp = out, fingerprint
        self.chunks = out / "chunks"
        self.results = out / "results.npz"
        path = out / "sweep.json"
        if path.exists():
            try:
                found = json.loads(path.read_text()).get("fingerprint")
            except (OSError, ValueError):
                found = None  # unreadable: rewritten below
            if found not in (None, fingerprint):
                raise ValueError(f"{out} holds a different sweep; choose another --out or "
                                 f"delete it")
            if found == fingerprint:
                return  # nothing to write (a finished store may sit on read-only media)
        self.chunks.mkdir(parents=True, exist_ok=True)
        _write_atomic(path, lambda f: f.write(json.dumps(dict(meta, fingerprint=fingerprint),
                                                          indent=1).encode()))

    def _read(self, path: Path) -> dict | None:
        """A file's arrays if it exists and carries this sweep's fingerprint, else None (with a
        warning naming the file when it is unreadable or belongs to another sweep)."""
        if not path.exists():
            return None
        try:
            with np.load(path) as f:
                data = {k: f[k] for k in f.files}
        except Exception as err:  # truncated or corrupt: zipfile, pickle and OS errors
            warnings.warn(f"run_sweep: {path} is unreadable ({type(err).__name__}: {err}); "
                          f"recomputing it", stacklevel=3)
            return None
        if str(data.pop("__fingerprint__", "")) != self.fp:
            warnings.warn(f"run_sweep: {path} belongs to another sweep; recomputing it",
                          stacklevel=3)
            return None
        return data

    def chunk_path(self, c: int) -> Path:
        return self.chunks / f"chunk_{c:05d}.npz"

    def load_chunk(self, c: int) -> dict | None:
        return self._read(self.chunk_path(c))

    def save_chunk(self, c: int, part: dict) -> None:
        self.chunks.mkdir(parents=True, exist_ok=True)
        _write_npz(self.chunk_path(c), dict(part, __fingerprint__=self.fp))

    def load_results(self) -> dict | None:
        return self._read(self.results)

    def save_results(self, result: dict) -> None:
        _write_npz(self.results, dict(result, __fingerprint__=self.fp))


def _write_atomic(path: Path, write) -> None:
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "wb") as f:
        write(f)
    os.replace(tmp, path)


def _write_npz(path: Path, arrays: dict) -> None:
    _write_atomic(path, lambda f: np.savez(f, **arrays))


def run_sweep(base: Scenario, axes: dict, *, out: str | Path | None = None, chunk: int = 256,
              progress=None, product: bool = True, engine: str = "fast") -> dict:
    """Evaluate ``base`` at every condition of ``axes``; returns ``{field: (N, ...) array}``.

    Args:
        base: scenario of the shared values (e.g. ``paper_scenario('task_space')``).
        axes: ``{dotted path: values}``; with ``product=True`` the Cartesian grid of them, else
            equal-length per-condition values.
        out: folder for resumable results (``chunks/*.npz``, ``results.npz``, ``sweep.json``).
            Every file carries the sweep's fingerprint: a chunk of another sweep is never
            reused, a truncated or unreadable one is recomputed with a warning, and a finished
            sweep is loaded without writing anything (read-only media work).
        chunk: conditions per compiled call (padded; a multiple of the device count is used).
        progress: callable taking one line of text: ``'compiling ...'`` before the compile,
            then a bar line after each chunk (its ETA excludes compile time); or None.
        engine: ``'fast'`` (the batched kernels, default) or ``'reference'`` (the array step;
            same numbers to round-off), see :data:`jaxbiman.simulate.ENGINES`.

    The result holds every :class:`~jaxbiman.metrics.Summary` field plus the axis values.
    """
    if not axes:
        raise ValueError("run_sweep: axes is empty; give at least one {dotted path: values}")
    if isinstance(chunk, bool) or not isinstance(chunk, int) or chunk < 1:
        raise ValueError(f"run_sweep: chunk = {chunk!r} is out of range: allowed int >= 1")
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
    axis_values = {f"axis:{k}": np.asarray(v) for k, v in conditions.items()}

    store = None
    if out is not None:
        store = _Store(Path(out), _fingerprint(base, conditions, chunk, engine),
                       {"n_conditions": n, "chunk": chunk, "product": product, "engine": engine,
                        "axes": {k: np.asarray(v).tolist() for k, v in axes.items()}})
        finished = store.load_results()
        if finished is not None:
            if progress:
                progress(_progress_bar(n, n, 0.0, 0.0) + f" (loaded from {store.results})")
            return finished

    sharding = None
    if len(devices) > 1:
        mesh = jax.sharding.Mesh(np.array(devices), ("batch",))
        sharding = jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec("batch"))

    def inputs(c):
        idx = np.minimum(np.arange(c * chunk, (c + 1) * chunk), n - 1)  # pad with the last
        sub = _take(batched, in_axes, idx)
        if sharding is not None:
            sub = jax.tree_util.tree_map(
                lambda x, a: x if a is None else jax.device_put(x, sharding), sub, in_axes,
                is_leaf=lambda x: x is None)
        return sub

    compiled = None
    parts, computed, run_seconds = [], 0, 0.0
    t0 = time.perf_counter()
    for c in range(n_chunks):
        lo, hi = c * chunk, min((c + 1) * chunk, n)
        part = store.load_chunk(c) if store is not None else None
        if part is None:
            sub = inputs(c)
            if compiled is None:  # compiled once, timed apart from the run
                if progress:
                    progress(f"compiling the {engine} engine for {chunk} conditions x "
                             f"{base.n_steps} steps ...")
                fn = jax.jit(jax.vmap(lambda sc: evaluate(sc, engine=engine),
                                      in_axes=(in_axes,)))
                compiled = fn.lower(sub).compile()
            t = time.perf_counter()
            res = jax.device_get(compiled(sub))
            run_seconds += time.perf_counter() - t
            computed += 1
            part = {f.name: np.asarray(getattr(res, f.name))[: hi - lo]
                    for f in dataclasses.fields(res)}
            if store is not None:
                store.save_chunk(c, part)
        parts.append(part)
        if progress:
            left = sum(1 for k in range(c + 1, n_chunks)
                       if store is None or not store.chunk_path(k).exists())
            eta = run_seconds / computed * left if computed else 0.0
            progress(_progress_bar(hi, n, time.perf_counter() - t0, eta))
    result = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
    result.update(axis_values)
    if store is not None:
        store.save_results(result)
    return result


def load_sweep(out: str | Path) -> dict:
    """Results of a finished sweep written by :func:`run_sweep`."""
    with np.load(Path(out) / "results.npz") as f:
        return {k: f[k] for k in f.files if k != "__fingerprint__"}
