"""Parameter sweeps: ``vmap`` of :func:`jaxbiman.engine.simulate.evaluate` over a grid of
conditions.

A sweep treats a rollout as a pure function ``scenario -> Summary``. Any leaf of the scenario
can be an axis, named by its dotted path (``'vibration.amplitude'``, ``'ball.mass'``,
``'controller.task.q_stiffness'`` for a whole vector...). Conditions run in fixed-size chunks, one
compilation for all of them; with several devices each chunk is sharded across them. Each
finished chunk is written to ``out/chunks/`` atomically, so an interrupted sweep resumes where it
stopped and loses nothing already computed.
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import itertools
import json
import os
import threading
import time
import warnings
import zipfile
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from ..core import executables
from ..engine.scenarios import Scenario, get_path, set_path, validate
from ..engine.simulate import evaluate
from ..models.metrics import check_metrics
from .results import SweepResult

__all__ = ["grid", "sample", "batched_scenario", "run_sweep", "load_sweep", "SweepResult"]

#: seconds a process of a multi-process sweep waits for a chunk another process computes.
WAIT_FOR_PEERS_S = 3600.0


def sample(ranges: dict, n: int, *, method: str = "lhs", seed: int = 0) -> dict:
    """``n`` seeded samples of the box ``ranges`` (``{path: (low, high)}``), for
    ``run_sweep(..., product=False)``: ``method='lhs'`` (Latin hypercube: each axis cut into n
    equal strata, one sample in each, strata paired at random) or ``'random'`` (uniform).
    Returns ``{path: (n,) array}``."""
    if method not in ("lhs", "random"):
        raise ValueError(f"sample: method must be 'lhs' or 'random', got {method!r}")
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise ValueError(f"sample: n = {n!r} is out of range: allowed int >= 1")
    rng = np.random.default_rng(seed)
    out = {}
    for path, bounds in ranges.items():
        try:
            low, high = (float(b) for b in bounds)
        except (TypeError, ValueError):
            raise ValueError(f"sample: {path} wants (low, high), got {bounds!r}") from None
        if not (np.isfinite(low) and np.isfinite(high) and low <= high):
            raise ValueError(f"sample: {path} range ({low:g}, {high:g}) must be finite with "
                             f"low <= high")
        u = ((rng.permutation(n) + rng.random(n)) / n if method == "lhs" else rng.random(n))
        out[path] = low + (high - low) * u
    return out


def _is_categorical(values) -> bool:
    """A categorical axis: a dict of labelled choices, or a sequence of strings (a static
    choice such as ``controller.margin_space``) or of sub-models (e.g. ``Controller``s)."""
    if isinstance(values, dict):
        return True
    if isinstance(values, (str, bytes)) or not isinstance(values, (list, tuple)):
        return False
    return len(values) > 0 and all(isinstance(v, str) or dataclasses.is_dataclass(v)
                                   for v in values)


def _refuse_repeats(axes: dict, categorical: dict) -> None:
    """A grid axis that holds a value twice would run it twice and leave ``sel`` unable to
    tell the two apart: refuse it, naming the axis and the value."""
    for path, values in axes.items():
        if path in categorical:
            labels = categorical[path][0]
            seen = [x for i, x in enumerate(labels) if x in labels[:i]]
        else:
            arr = np.asarray(values, dtype=float)
            rows = [tuple(np.ravel(r)) for r in arr.reshape(len(arr), -1)] if arr.ndim else []
            seen = [float(r[0]) if len(r) == 1 else [float(x) for x in r]
                    for i, r in enumerate(rows) if r in rows[:i]]
        if seen:
            raise ValueError(f"sweep axis {path!r} holds {seen[0]!r} more than once; give each "
                             f"value of a grid axis once (or pass product=False for "
                             f"per-condition values)")


def _categories(path: str, values) -> tuple[list, list]:
    if isinstance(values, dict):
        if not values:
            raise ValueError(f"sweep axis {path!r} has no categories")
        return [str(k) for k in values], list(values.values())
    labels = [v if isinstance(v, str) else f"{type(v).__name__}_{i}" for i, v in
              enumerate(values)]
    return labels, list(values)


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
    for path, values in conditions.items():
        leaf = np.asarray(get_path(base, path))
        # the scenario's dtype (a float32 scenario gets float32 axes, or the scan's carry
        # would mix precisions)
        dtype = leaf.dtype if np.issubdtype(leaf.dtype, np.floating) else np.float64
        if np.issubdtype(leaf.dtype, np.integer):  # a seed: integers stay integers
            raw = np.asarray(values, dtype=float)
            if not np.all(np.isfinite(raw) & (raw == np.round(raw))):
                raise ValueError(f"sweep axis {path!r} holds integers (a seed), got "
                                 f"{raw[raw != np.round(raw)][:1].tolist()}")
            dtype = leaf.dtype
        values = np.asarray(values, dtype=dtype)
        if values.shape[1:] != leaf.shape:
            if values.ndim == 1 and leaf.ndim >= 1:  # a scalar axis scales a whole vector leaf
                values = values.reshape((-1,) + (1,) * leaf.ndim) * leaf
            else:
                raise ValueError(f"sweep axis {path!r}: values of shape {values.shape[1:]} per "
                                 f"condition, expected {leaf.shape}")
        sc = set_path(sc, path, jnp.asarray(values))
    # after the values: a path into an absent optional part (actuators.delay) has put it in
    axes = jax.tree_util.tree_map(lambda _: None, sc)
    for path in conditions:
        axes = set_path(axes, path, 0)
    return sc, axes


def _take(tree, axes, sl):
    return jax.tree_util.tree_map(lambda x, a: x if a is None else x[sl], tree, axes,
                                  is_leaf=lambda x: x is None)


def _metrics_key(metrics: tuple) -> str:
    """What identifies the user's metrics: their types, static fields and leaves."""
    h = hashlib.sha256(repr(jax.tree_util.tree_structure(metrics)).encode())
    for leaf in jax.tree_util.tree_leaves(metrics):
        h.update(np.asarray(leaf).tobytes())
    return h.hexdigest()[:16]


def _fingerprint(base: Scenario, conditions: dict, chunk: int, engine: str = "fast",
                 metrics: tuple = ()) -> str:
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
    if metrics:  # (stores without a user's metric keep their fingerprint)
        h.update(_metrics_key(metrics).encode())
    return h.hexdigest()[:16]


#: seconds between the "still running" lines of a long chunk (a chunk is one compiled call,
#: so nothing inside it can report; this is a clock beside it)
HEARTBEAT_S = 15.0


@contextlib.contextmanager
def _heartbeat(progress, what: str, expected: float | None):
    """While the block runs, say every :data:`HEARTBEAT_S` that ``what`` is still running,
    with the time it has taken and, if ``expected`` (s, from earlier chunks) is known, about
    how long is left."""
    if not progress:
        yield
        return
    done = threading.Event()
    t0 = time.perf_counter()

    def beat():
        while not done.wait(HEARTBEAT_S):
            elapsed = time.perf_counter() - t0
            left = (f", about {max(expected - elapsed, 0.0):.0f} s left" if expected else "")
            progress(f"{what} running: {elapsed:.0f} s{left}")

    thread = threading.Thread(target=beat, daemon=True)
    thread.start()
    try:
        yield
    finally:
        done.set()
        thread.join()


def _progress_bar(done, total, elapsed, eta, width=30):
    frac = done / max(total, 1)
    bar = "#" * int(width * frac) + "-" * (width - int(width * frac))
    return (f"[{bar}] {done}/{total} conditions, {elapsed:6.1f} s elapsed, "
            f"ETA {eta:6.1f} s")


def _first_difference(a, b, where: str) -> str | None:
    """The dotted path of the first leaf where two plain documents differ (None if equal)."""
    if isinstance(a, dict) and isinstance(b, dict):
        for k in sorted(set(a) | set(b)):
            if k not in a or k not in b:
                return f"{where}.{k}"
            d = _first_difference(a[k], b[k], f"{where}.{k}")
            if d:
                return d
        return None
    return None if a == b else where


def _differences(stored: dict, meta: dict) -> str:
    """What makes a stored sweep another one, in words: its axes, base scenario (the first
    differing field), engine, chunk size or precision."""
    parts = []
    for key, label in (("axes", "axes"), ("engine", "engine"), ("chunk", "chunk size"),
                       ("product", "grid or per-condition"), ("dtype", "precision")):
        if stored.get(key) != meta.get(key):
            parts.append(f"{label}: {stored.get(key)!r:.60} there, {meta.get(key)!r:.60} now")
    if "scenario" in stored:
        d = _first_difference(stored["scenario"], meta.get("scenario"), "Scenario")
        if d:
            parts.append(f"base scenario differs at {d}")
    return "; ".join(parts) or "another version or fingerprint"


class _Store:
    """The on-disk chunk store of one sweep (``out/``): ``sweep.json`` (what is swept),
    ``chunks/chunk_NNNNN.npz`` (one per chunk, each stamped with the sweep's fingerprint) and
    ``results.npz`` (everything, once finished). Writes are atomic (temp file, then rename)."""

    def __init__(self, out: Path, fingerprint: str, meta: dict, write: bool = True):
        self.out, self.fp = out, fingerprint
        self.chunks = out / "chunks"
        self.results = out / "results.npz"
        path = out / "sweep.json"
        if not write:  # a second process of a multi-process sweep: process 0 writes it
            self.chunks.mkdir(parents=True, exist_ok=True)
            return
        if path.exists():
            try:
                stored = json.loads(path.read_text())
                found = stored.get("fingerprint")
            except (OSError, ValueError):
                stored, found = {}, None  # unreadable: rewritten below
            if found not in (None, fingerprint):
                raise ValueError(f"{out} holds a different sweep ({_differences(stored, meta)}); "
                                 f"choose another --out or delete it")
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
        data.pop("__process__", None)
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
        _write_npz(self.chunk_path(c), dict(part, __fingerprint__=self.fp,
                                            __process__=jax.process_index()))

    def wait_for_chunk(self, c: int, timeout_s: float) -> dict:
        """Chunk ``c`` once another process has written it (polled every 0.2 s)."""
        t0 = time.perf_counter()
        while True:
            part = self.load_chunk(c) if self.chunk_path(c).exists() else None
            if part is not None:
                return part
            if time.perf_counter() - t0 > timeout_s:
                raise TimeoutError(f"run_sweep: chunk {c} did not appear in {self.chunks} "
                                   f"within {timeout_s:g} s; is every process running?")
            time.sleep(0.2)

    def load_results(self) -> dict | None:
        return self._read(self.results)

    def save_results(self, result: dict) -> None:
        _write_npz(self.results, dict(result, __fingerprint__=self.fp))


def _write_atomic(path: Path, write) -> None:
    tmp = path.with_name(f"{path.name}.{os.getpid()}.tmp")  # one per process
    with open(tmp, "wb") as f:
        write(f)
    os.replace(tmp, path)


def _write_npz(path: Path, arrays: dict) -> None:
    _write_atomic(path, lambda f: np.savez(f, **arrays))


def run_sweep(base: Scenario, axes: dict, *, out: str | Path | None = None, chunk: int = 256,
              progress=None, product: bool = True, engine: str = "fast",
              metrics: tuple = ()) -> SweepResult:
    """Evaluate ``base`` at every condition of ``axes``; returns a :class:`SweepResult`.

    Args:
        base: scenario of the shared values (e.g. ``paper_scenario('task_space')``).
        axes: ``{dotted path: values}``; with ``product=True`` the Cartesian grid of them, else
            equal-length per-condition values (e.g. from :func:`sample`). An axis whose values
            are strings (a static choice) or sub-models, or a dict ``{label: value}`` of either,
            is categorical: each choice compiles and runs on its own, and the results are
            assembled on one grid (``{"controller": {"task space": c1, "hybrid": c2}}``).
        out: folder for resumable results (``chunks/*.npz``, ``results.npz``, ``sweep.json``).
            Every file carries the sweep's fingerprint: a chunk of another sweep is never
            reused, a truncated or unreadable one is recomputed with a warning, and a finished
            sweep is loaded without writing anything (read-only media work). Under
            ``jax.distributed`` (several processes, e.g. one per host) each process computes
            its share of the chunks into this shared folder and every process returns the
            whole result; ``out`` is then required.
        chunk: conditions per compiled call (padded; a multiple of the device count is used).
        progress: callable taking one line of text: ``'compiling ...'`` before the compile,
            then a bar line after each chunk (its ETA excludes compile time); or None.
        engine: ``'fast'`` (the batched kernels, default) or ``'reference'`` (the array step;
            same numbers to round-off), see :data:`jaxbiman.engine.simulate.ENGINES`.
        metrics: the user's own (:class:`~jaxbiman.models.metrics.Metric`), computed in the
            same rollouts and kept under their names, labelled by the dimensions they declare.

    The result maps every :class:`~jaxbiman.models.metrics.Summary` field to its (N, ...) values per
    condition and ``'axis:PATH'`` to the swept values, and labels them (``dims``, ``grid``,
    ``sel``, ``to_xarray``).
    """
    if not axes:
        raise ValueError("run_sweep: axes is empty; give at least one {dotted path: values}")
    for path, values in axes.items():
        if (len(values) if isinstance(values, (dict, list, tuple)) else np.size(values)) == 0:
            raise ValueError(f"run_sweep: axis {path!r} has no values; an axis needs at least "
                             f"one value")
    metrics = check_metrics(metrics)
    categorical = {k: _categories(k, v) for k, v in axes.items() if _is_categorical(v)}
    if product:
        _refuse_repeats(axes, categorical)
    if categorical:
        return _categorical_sweep(base, axes, categorical, out=out, chunk=chunk,
                                  progress=progress, product=product, engine=engine,
                                  metrics=metrics)
    flat, fp = _numeric_sweep(base, axes, out=out, chunk=chunk, progress=progress,
                              product=product, engine=engine, metrics=metrics)
    return _labelled(base, axes, product, flat, engine, chunk, _declared(metrics))


def _declared(metrics: tuple) -> dict:
    """The dimensions the user's metrics declare, ``{name: [dim, ...]}``."""
    return {m.name: list(m.dims) for m in metrics}


def _version() -> str:
    from ..core.version import __version__

    return __version__


def _labelled(base, axes, product, flat, engine, chunk, declared=None) -> SweepResult:
    """``base``: the base :class:`Scenario`, or its :meth:`~Scenario.to_dict` (a loaded sweep,
    whose models may be a user's own, which only their module can rebuild)."""
    conditions = {k[5:]: v for k, v in flat.items() if k.startswith("axis:")}
    data = {k: v for k, v in flat.items() if not k.startswith("axis:")}
    if product:
        along = {k: (np.asarray(v) if np.asarray(v).dtype.kind in "US"
                     else np.asarray(v, dtype=float)) for k, v in axes.items()}
    else:
        along = dict(conditions)
    scenario = base if isinstance(base, dict) else base.to_dict()
    dtype = str(np.asarray(data["rms_pose_error_m"] if isinstance(base, dict) else base.q0).dtype)
    meta = {"jaxbiman": _version(), "engine": engine, "chunk": chunk, "dtype": dtype}
    if declared:
        meta["metric_dims"] = dict(declared)
    return SweepResult(axes=along, product=product, data=data, conditions=conditions,
                       scenario=scenario, meta=meta)


def _categorical_sweep(base, axes, categorical, *, out, chunk, progress, product, engine,
                       metrics=()):
    """Categorical axes: one numeric sub-sweep per combination of choices, assembled."""
    numeric = {k: v for k, v in axes.items() if k not in categorical}
    if not numeric:
        raise ValueError("run_sweep: a categorical sweep needs at least one numeric axis "
                         "besides " + ", ".join(categorical))
    sizes = {k: (len(categorical[k][0]) if k in categorical else len(np.asarray(v)))
             for k, v in axes.items()}
    if product:
        index = np.array(list(itertools.product(*[range(sizes[k]) for k in axes])))
    else:
        if len(set(sizes.values())) != 1:
            raise ValueError(f"run_sweep(product=False): every axis needs the same number of "
                             f"values, got lengths {sizes}")
        n = next(iter(sizes.values()))
        index = np.stack([np.arange(n)] * len(axes), axis=1)
    names = list(axes)
    cat_cols = [names.index(k) for k in categorical]
    num_cols = [names.index(k) for k in numeric]
    n = len(index)
    parts, flat = {}, {}
    for combo in sorted({tuple(row[cat_cols]) for row in index}):
        rows = np.where(np.all(index[:, cat_cols] == combo, axis=1))[0]
        sub_base, tag = base, []
        for k, i in zip(categorical, combo, strict=True):
            labels, values = categorical[k]
            sub_base = set_path(sub_base, k, values[i])
            tag.append(f"{k}={labels[i]}")
        sub_axes = {k: np.asarray(numeric[k], dtype=float)[index[rows, c]]
                    for k, c in zip(numeric, num_cols, strict=True)}
        sub_out = None if out is None else Path(out) / _safe(",".join(tag))
        if progress:
            progress(f"category {', '.join(tag)}: {len(rows)} conditions")
        parts[combo], _ = _numeric_sweep(validate(sub_base), sub_axes, out=sub_out, chunk=chunk,
                                         progress=progress, product=False, engine=engine,
                                         metrics=metrics)
        for key, value in parts[combo].items():
            if key not in flat:
                flat[key] = np.zeros((n,) + np.asarray(value).shape[1:], np.asarray(value).dtype)
            flat[key][rows] = value
    for k, (labels, _) in categorical.items():
        flat[f"axis:{k}"] = np.array(labels)[index[:, names.index(k)]]
    ordered = {k: (np.array(categorical[k][0]) if k in categorical else v)
               for k, v in axes.items()}
    if out is not None and jax.process_index() == 0:  # the assembled result, for load_sweep
        out = Path(out)
        meta = {"categorical": list(categorical), "product": product, "engine": engine,
                "chunk": chunk, "scenario": base.to_dict(),
                "axes": {k: np.asarray(v).tolist() for k, v in ordered.items()}}
        if metrics:
            meta["metric_dims"] = _declared(metrics)
        _write_atomic(out / "sweep.json", lambda f: f.write(json.dumps(meta, indent=1).encode()))
        _write_npz(out / "results.npz", flat)
    return _labelled(base, ordered, product, flat, engine, chunk, _declared(metrics))


def _safe(text: str) -> str:
    return "".join(c if c.isalnum() or c in "=.,_-" else "_" for c in text)


def _numeric_sweep(base: Scenario, axes: dict, *, out, chunk, progress, product, engine,
                   metrics=()):
    """The numeric sweep: ``({field: (N, ...)} incl. 'axis:PATH', fingerprint)``."""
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
    devices = jax.local_devices()  # this process's; other processes take other chunks
    rank, ranks = jax.process_index(), jax.process_count()
    if ranks > 1 and out is None:
        raise ValueError("run_sweep: a multi-process sweep needs out= (a folder every process "
                         "can reach) to share its chunks")
    chunk = max(len(devices), (min(chunk, n) + len(devices) - 1) // len(devices) * len(devices))
    n_chunks = (n + chunk - 1) // chunk
    axis_values = {f"axis:{k}": np.asarray(v) for k, v in conditions.items()}
    fp = _fingerprint(base, conditions, chunk, engine, metrics)

    store = None
    if out is not None:
        store = _Store(Path(out), fp,
                       {"n_conditions": n, "chunk": chunk, "product": product, "engine": engine,
                        "axes": {k: np.asarray(v).tolist() for k, v in axes.items()},
                        "dtype": str(np.asarray(base.q0).dtype), "jaxbiman": _version(),
                        "scenario": base.to_dict(),
                        **({"metric_dims": _declared(metrics)} if metrics else {})},
                       write=rank == 0)
        finished = store.load_results()
        if finished is not None:
            if progress:
                progress(_progress_bar(n, n, 0.0, 0.0) + f" (loaded from {store.results})")
            return finished, fp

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
    parts, computed, run_seconds = {}, 0, 0.0
    t0 = time.perf_counter()
    mine = [c for c in range(n_chunks) if c % ranks == rank]
    for c in mine + [c for c in range(n_chunks) if c % ranks != rank]:
        lo, hi = c * chunk, min((c + 1) * chunk, n)
        part = store.load_chunk(c) if store is not None else None
        if part is None and c % ranks != rank:  # another process's chunk: wait for its file
            part = store.wait_for_chunk(c, WAIT_FOR_PEERS_S)
        if part is None:
            sub = inputs(c)
            if compiled is None:  # compiled once (or reused), timed apart from the run
                key = ("sweep", engine, executables.axes_key(in_axes), _metrics_key(metrics))
                size = min(chunk, n)
                what = (f"the {engine} engine for {size} conditions" + (
                    f" (padded to {chunk}: a multiple of the {len(devices)} devices)"
                    if chunk > size else "") + f" x {base.n_steps} steps")
                reused = executables.ready((sub,), key)
                if progress:
                    progress(f"reusing {what}, compiled by an earlier call" if reused else
                             f"compiling {what} ...")
                compiled, seconds = executables.compiled(
                    jax.vmap(lambda sc: evaluate(sc, engine=engine, metrics=metrics),
                             in_axes=(in_axes,)), (sub,), key)
                if progress and not reused:
                    progress(f"compiled in {seconds:.1f} s")
            t = time.perf_counter()
            per_chunk = run_seconds / computed if computed else None
            with _heartbeat(progress, f"chunk {c + 1}/{n_chunks}", per_chunk):
                res = jax.device_get(compiled(sub))
            run_seconds += time.perf_counter() - t
            computed += 1
            part = {name: np.asarray(res[name])[: hi - lo] for name in res.keys()}
            if store is not None:
                store.save_chunk(c, part)
        parts[c] = part
        if progress:
            left = sum(1 for k in mine if k not in parts
                       and (store is None or not store.chunk_path(k).exists()))
            eta = run_seconds / computed * left if computed else 0.0
            progress(_progress_bar(len(parts) * chunk if len(parts) < n_chunks else n, n,
                                   time.perf_counter() - t0, eta))
    ordered = [parts[c] for c in range(n_chunks)]
    result = {k: np.concatenate([p[k] for p in ordered]) for k in ordered[0]}
    result.update(axis_values)
    if store is not None and rank == 0:
        store.save_results(result)
    return result, fp


def load_sweep(out: str | Path) -> SweepResult:
    """The :class:`SweepResult` of a finished sweep written by :func:`run_sweep` to ``out``
    (a categorical sweep: the folder given as its ``out``). Its ``scenario`` is the stored
    dict, which :meth:`Scenario.from_dict <jaxbiman.engine.scenarios.Scenario.from_dict>`
    rebuilds where every model in it is jaxbiman's."""
    out = Path(out)
    meta_path = out / "sweep.json"
    if not meta_path.exists():
        raise FileNotFoundError(f"{out} holds no finished sweep (no sweep.json)")
    try:
        meta = json.loads(meta_path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise ValueError(f"{meta_path} is damaged ({err}); run the sweep again with the same "
                         f"arguments (finished chunks are reused) or delete {out}") from None
    if "categorical" in meta:
        return _load_categorical(out, meta)
    if not (out / "results.npz").exists():
        raise FileNotFoundError(f"{out}: the sweep has not finished (no results.npz); run it "
                                f"again with the same arguments to resume")
    flat = {k: v for k, v in _read_npz(out / "results.npz").items() if k != "__fingerprint__"}
    base = meta["scenario"] if "scenario" in meta else Scenario().to_dict()
    axes = {k: np.asarray(v) for k, v in meta["axes"].items()}
    return _labelled(base, axes, meta["product"], flat, meta.get("engine", "reference"),
                     meta["chunk"], meta.get("metric_dims"))


def _read_npz(path: Path) -> dict:
    """Every array of a results file, or a ``ValueError`` naming the file and what to do."""
    try:
        with np.load(path, allow_pickle=False) as f:
            return {k: f[k] for k in f.files}
    except (ValueError, OSError, EOFError, KeyError, zipfile.BadZipFile) as err:
        raise ValueError(f"{path} is damaged ({' '.join(str(err).split())[:120]}); run the "
                         f"sweep again with the same arguments to rebuild it from its chunks, "
                         f"or delete {path.parent}") from None


def _load_categorical(out: Path, meta: dict) -> SweepResult:
    flat = _read_npz(out / "results.npz")
    axes = {k: np.asarray(v) for k, v in meta["axes"].items()}
    return _labelled(meta["scenario"], axes, meta["product"], flat, meta["engine"],
                     meta["chunk"], meta.get("metric_dims"))
