"""Field declarations that carry their unit, shape and allowed range, and the walk that checks
them (no physics).

A model dataclass declares each number where it declares the field::

    stiffness: jax.Array = param(1000.0, unit="N/m", low=0.0)
    q_force: jax.Array = param(..., unit="per step", low=0.0, shape=("dim",))

and :func:`check` validates any instance in plain Python, before anything is traced: a
``ValueError`` names the field's full path, the value and the allowed range. Shapes may name a
size (``"n"``: the arm's joints, ``"dim"``: the space a law acts in) that the caller binds.
Leading batch axes (for ``jax.vmap``) are allowed after the declared shape is matched from the
right. Checks across fields (the hand distance against the ball, the frequency resolution)
stay in ``scenarios.validate``.
"""

from __future__ import annotations

import dataclasses

import jax
import numpy as np

__all__ = ["param", "part", "choice", "check", "take", "scale", "unit", "scalar_paths", "require",
           "traced", "declared"]


def param(default=dataclasses.MISSING, *, unit: str, low=None, high=None, low_open=False,
          high_open=False, shape=(), factory=None, infinite=False, resolved=False,
          at_most=None):
    """A numeric leaf with its unit, allowed range [low, high] (open ends with ``low_open`` /
    ``high_open``; None: unbounded) and shape (ints or size names); ``infinite=True`` also
    allows +inf (a limit that is off). Checks across fields, declared here and made by
    ``scenarios.validate``: ``resolved=True`` marks a frequency (Hz) that the physics step must
    resolve; ``at_most="other"`` a value that must not exceed the sibling field ``other`` (the
    low end of a range)."""
    meta = dict(unit=unit, low=low, high=high, low_open=low_open, high_open=high_open,
                shape=tuple(shape), infinite=infinite, resolved=resolved, at_most=at_most)
    if factory is not None:
        return dataclasses.field(default_factory=factory, metadata=meta)
    return dataclasses.field(default=default, metadata=meta)


def part(factory, **sizes):
    """A sub-model field (a dataclass); ``sizes`` binds size names inside it, e.g.
    ``part(paper_task_law, dim=6)`` or ``dim="n"`` (the caller's n)."""
    return dataclasses.field(default_factory=factory, metadata=dict(sizes=sizes))


def choice(default, choices):
    """A static (non-leaf) string field restricted to ``choices``."""
    return dataclasses.field(default=default, metadata=dict(static=True, choices=tuple(choices)))


def declared(obj, key: str) -> dict:
    """``{field name: declared value}`` of the fields of the dataclass ``obj`` that declare
    ``key`` in their :func:`param` (e.g. ``"resolved"`` or ``"at_most"``); {} for anything
    else."""
    if not dataclasses.is_dataclass(obj) or isinstance(obj, type):
        return {}
    return {f.name: f.metadata[key] for f in dataclasses.fields(obj) if f.metadata.get(key)}


def traced(*xs) -> bool:
    """True when a value is a tracer (inside ``jax.jit``): it is checked later, by value."""
    return any(isinstance(x, jax.core.Tracer) for x in xs)


def _allowed(m) -> str:
    lo = "-inf" if m["low"] is None else f"{m['low']:g}"
    hi = "inf" if m["high"] is None else f"{m['high']:g}"
    left = "(" if m["low"] is None or m["low_open"] else "["
    right = ")" if (m["high"] is None and not m.get("infinite")) or m["high_open"] else "]"
    return f"{left}{lo}, {hi}{right} {m['unit']}".rstrip()


def require(name: str, x, ok, allowed: str) -> None:
    """Raise ``ValueError`` naming ``name`` unless ``x`` is finite and ``ok(x)`` everywhere."""
    if traced(x):
        return
    x = np.asarray(x, dtype=float)
    if not np.all(np.isfinite(x)):
        raise ValueError(f"{name} must be finite, got {x}")
    good = ok(x)
    if not np.all(good):
        bad = x[~good] if x.ndim else x
        raise ValueError(f"{name} = {np.ravel(bad)[0]:g} is out of range: allowed {allowed}")


def _check_field(name: str, value, m, sizes, batched: bool) -> None:
    want = tuple(sizes.get(s, s) if isinstance(s, str) else s for s in m["shape"])
    s = np.shape(value)
    if len(s) < len(want) or s[len(s) - len(want):] != want:
        raise ValueError(f"{name} must have shape {want} (after any batch axes), got {s}")
    if not batched and len(s) != len(want):
        what = "a scalar (shape ())" if want == () else f"of shape {want}"
        raise ValueError(f"{name} must be {what}, got shape {s}; for many values use "
                         f"run_sweep or jax.vmap")

    def ok(v):
        good = np.ones(np.shape(v), bool)
        if m["low"] is not None:
            good &= (v > m["low"]) if m["low_open"] else (v >= m["low"])
        if m["high"] is not None:
            good &= (v < m["high"]) if m["high_open"] else (v <= m["high"])
        return good

    if m.get("infinite") and not traced(value):
        value = np.where(np.isposinf(np.asarray(value, float)), np.finfo(float).max, value)
    require(name, value, ok, _allowed(m))


def check(obj, path: str, sizes: dict, batched: bool = False) -> None:
    """Validate every declared field of the dataclass ``obj`` (recursively); ``path`` names
    ``obj`` in messages. Checks across fields are the caller's (``scenarios.validate``)."""
    for f in dataclasses.fields(obj):
        value, name = getattr(obj, f.name), f"{path}.{f.name}"
        if "choices" in f.metadata and value not in f.metadata["choices"]:
            raise ValueError(f"{name} must be one of {f.metadata['choices']}, got {value!r}")
        if "unit" in f.metadata:
            _check_field(name, value, f.metadata, sizes, batched)
        elif dataclasses.is_dataclass(value) and not isinstance(value, type):
            bind = {k: sizes.get(v, v) for k, v in f.metadata.get("sizes", {}).items()}
            check(value, name, {**sizes, **bind}, batched)


def take(obj, size: str, index, sizes: dict | None = None):
    """A copy of the dataclass ``obj`` with every declared field sized by ``size`` (e.g.
    ``"n"``) re-indexed along that axis by ``index`` (ints): ``x[..., index, ...]``.

    Re-sizes a model to another arm: ``take(controller, "n", role)`` gives each joint of the
    new arm the value of the joint it plays (``role[j]``) in the old one. Sub-models follow the
    sizes their ``part`` binds; absent optional parts stay absent.
    """
    sizes = {} if sizes is None else sizes
    index = np.asarray(index, dtype=int)
    changes = {}
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        if "unit" in f.metadata:
            shape = [sizes.get(s, s) for s in f.metadata["shape"]]
            if size in shape:
                axis = shape.index(size) - len(shape)
                changes[f.name] = jax.numpy.asarray(np.take(np.asarray(value), index, axis=axis))
        elif dataclasses.is_dataclass(value) and not isinstance(value, type):
            bind = {k: sizes.get(v, v) for k, v in f.metadata.get("sizes", {}).items()}
            changes[f.name] = take(value, size, index, {**sizes, **bind})
    return dataclasses.replace(obj, **changes)


def scale(obj, unit: str, factor: float):
    """A copy of the dataclass ``obj`` with every declared field in ``unit`` (e.g. ``"N"``)
    times ``factor``, recursively (a disturbance scaled to another arm)."""
    changes = {}
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        if f.metadata.get("unit") == unit:
            changes[f.name] = value * factor
        elif "unit" not in f.metadata and dataclasses.is_dataclass(value) and \
                not isinstance(value, type):
            changes[f.name] = scale(value, unit, factor)
    return dataclasses.replace(obj, **changes)


def unit(obj, path: str) -> str | None:
    """The declared unit of the field at dotted ``path`` under ``obj`` (None if undeclared)."""
    head, _, rest = path.partition(".")
    for f in dataclasses.fields(obj):
        if f.name == head:
            value = getattr(obj, head)
            if value is None and "optional" in f.metadata:  # an absent optional part
                value = f.metadata["optional"]()
            if rest:
                return unit(value, rest) if dataclasses.is_dataclass(value) else None
            return f.metadata.get("unit")
    return None


def scalar_paths(obj, prefix: str = "") -> list[str]:
    """Dotted paths of every declared real field of shape () under ``obj`` (one number per
    run; integer leaves, the seeds, are left out), absent optional parts included."""
    out = []
    for f in dataclasses.fields(obj):
        value, name = getattr(obj, f.name), f"{prefix}{f.name}"
        if value is None and "optional" in f.metadata:  # an absent part: its default's paths
            value = f.metadata["optional"]()
        if "unit" in f.metadata and f.metadata["shape"] == ():
            if np.asarray(value).dtype.kind not in "iu":  # a seed is not a quantity
                out.append(name)
        elif dataclasses.is_dataclass(value) and not isinstance(value, type):
            out.extend(scalar_paths(value, name + "."))
    return out
