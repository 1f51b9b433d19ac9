"""Labelled sweep results: named dimensions, coordinates, selection and an xarray view.

:func:`jaxbiman.sweep.run_sweep` returns a :class:`SweepResult`. It is also a read-only mapping
of flat per-condition arrays (``result["rms_tracking_error"]`` is (N, 2), ``result["axis:PATH"]``
the swept values), so code written against plain dicts keeps working; the labelled views are
:attr:`SweepResult.dims`, :meth:`SweepResult.grid`, :meth:`SweepResult.sel` and
:meth:`SweepResult.to_xarray`.
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Mapping

import numpy as np

from .metrics import FAILURE_NAMES

__all__ = ["SweepResult", "COMPONENTS", "ARMS", "metric_dims"]

#: coordinate labels of the trailing dimensions of the metrics.
ARMS = ("left", "right")
COMPONENTS = ("x", "y", "z", "roll", "pitch", "yaw")


def metric_dims(name: str, shape: tuple) -> tuple:
    """Names of a metric's own dimensions (after the condition axis): () for scalars,
    ('arm',), ('arm', 'component') for task-space (2, 6) and ('arm', 'joint') for (2, n)."""
    if len(shape) == 0:
        return ()
    if len(shape) == 1:
        return ("arm",)
    joint = name.startswith("peak_joint")
    return ("arm", "joint" if joint else "component")


@dataclasses.dataclass(frozen=True)
class SweepResult(Mapping):
    """What a sweep computed, labelled.

    Attributes:
        axes: swept path -> values along its dimension (a grid, ``product=True``) or per
            condition (samples, ``product=False``); a categorical axis holds labels (str).
        product: whether the conditions are the grid of ``axes`` (dims = the axes, in order, the
            last varying fastest) or listed one by one (dims = ``('condition',)``).
        data: Summary field -> (N, ...) per-condition array, in condition order.
        conditions: swept path -> (N, ...) value of every condition.
        scenario: the base scenario, :meth:`~jaxbiman.scenarios.Scenario.to_dict`.
        meta: jaxbiman version, dtype, engine, chunk size.
    """

    axes: dict
    product: bool
    data: dict
    conditions: dict
    scenario: dict = dataclasses.field(default_factory=dict)
    meta: dict = dataclasses.field(default_factory=dict)

    # ---- the flat mapping (compatible with the plain dict of earlier versions)

    def _flat(self) -> dict:
        out = dict(self.data)
        out.update({f"axis:{k}": v for k, v in self.conditions.items()})
        return out

    def __getitem__(self, key):
        flat = self._flat()
        if key not in flat:
            raise KeyError(f"{key!r}: not a metric or axis of this sweep; metrics "
                           f"{sorted(self.data)}, axes {['axis:' + k for k in self.conditions]}")
        return flat[key]

    def __iter__(self):
        return iter(self._flat())

    def __len__(self):
        return len(self._flat())

    # ---- labelled views

    @property
    def n(self) -> int:
        """Number of conditions."""
        return len(next(iter(self.data.values())))

    @property
    def dims(self) -> tuple:
        """Names of the condition dimensions: the axes of a grid, or ``('condition',)``."""
        return tuple(self.axes) if self.product else ("condition",)

    @property
    def shape(self) -> tuple:
        """Sizes of :attr:`dims`."""
        return tuple(len(v) for v in self.axes.values()) if self.product else (self.n,)

    @property
    def failure_names(self) -> np.ndarray:
        """(N,) failure of each condition by name: ``''``, ``'dropped'`` or ``'unstable'``."""
        return np.array([FAILURE_NAMES[int(c)] or "" for c in self.data["failure"]])

    def grid(self, name: str) -> np.ndarray:
        """Metric or axis ``name`` reshaped to :attr:`shape` + its own dimensions."""
        flat = self[name] if not name.startswith("axis:") else self[name]
        flat = np.asarray(flat)
        return flat.reshape(self.shape + flat.shape[1:])

    def coords(self, dim: str) -> np.ndarray:
        """Coordinate values along ``dim`` (an axis, 'condition', 'arm', 'component', 'joint')."""
        if dim in self.axes and self.product:
            return np.asarray(self.axes[dim])
        if dim == "condition":
            return np.arange(self.n)
        if dim == "arm":
            return np.array(ARMS)
        if dim == "component":
            return np.array(COMPONENTS)
        if dim == "joint":
            return np.arange(1, self.data["peak_joint_stiffness_diag"].shape[-1] + 1)
        raise KeyError(f"no dimension {dim!r}; dims {self.dims}")

    def sel(self, selection: dict | None = None, **by_name) -> SweepResult:
        """The sub-grid at the given axis values (``sel({'vibration.amplitude': 10.0})`` or
        ``sel(vibration__amplitude=10.0)``); each selected axis is dropped from the grid.
        Values must be on the grid (to 1e-9 relative, or equal labels)."""
        if not self.product:
            raise ValueError("sel() needs a grid sweep (product=True); index conditions "
                             "with numpy on the flat arrays instead")
        wanted = dict(selection or {})
        wanted.update({k.replace("__", "."): v for k, v in by_name.items()})
        keep = np.ones(self.n, dtype=bool)
        axes = dict(self.axes)
        for path, value in wanted.items():
            if path not in self.axes:
                raise KeyError(f"{path!r} is not an axis of this sweep; axes {list(self.axes)}")
            along = np.asarray(self.axes[path])
            if along.dtype.kind in "US":
                hit = along == value
            else:
                hit = np.isclose(along.astype(float), float(value), rtol=1e-9, atol=0.0)
            if not hit.any():
                raise KeyError(f"{path} = {value!r} is not on the grid; values {along.tolist()}")
            index = np.unravel_index(np.arange(self.n), self.shape)[list(self.axes).index(path)]
            keep &= index == int(np.argmax(hit))
            del axes[path]
        return SweepResult(axes=axes, product=True,
                           data={k: np.asarray(v)[keep] for k, v in self.data.items()},
                           conditions={k: np.asarray(v)[keep] for k, v in self.conditions.items()
                                       if k in axes},
                           scenario=self.scenario, meta=self.meta)

    def to_xarray(self):
        """An ``xarray.Dataset``: one variable per metric on (dims..., its own dims), the
        axes as coordinates, ``failure`` as names, the base scenario and the metadata as
        attributes (JSON). Needs xarray (``pip install jaxbiman[analysis]``); write it with
        ``.to_netcdf(path)`` or ``.to_zarr(path)``."""
        try:
            import xarray as xr
        except ImportError:
            raise ImportError("to_xarray needs xarray: pip install 'jaxbiman[analysis]'") from None
        variables = {}
        for name, flat in self.data.items():
            flat = np.asarray(flat)
            values = flat.reshape(self.shape + flat.shape[1:])
            if name == "failure":
                values = self.failure_names.reshape(self.shape)
            variables[name] = (self.dims + metric_dims(name, flat.shape[1:]), values)
        coords = {d: self.coords(d) for d in self.dims}
        if not self.product:
            coords.update({k: ("condition", np.asarray(v).reshape(self.n, -1)[:, 0]
                               if np.asarray(v).dtype.kind not in "US" else np.asarray(v))
                           for k, v in self.conditions.items()})
        n_joint = np.asarray(self.data["peak_joint_stiffness_diag"]).shape[-1]
        coords.update(arm=list(ARMS), component=list(COMPONENTS),
                      joint=np.arange(1, n_joint + 1))
        attrs = {"scenario": json.dumps(self.scenario), **{
            k: (json.dumps(v) if not isinstance(v, (str, int, float)) else v)
            for k, v in self.meta.items()}}
        return xr.Dataset(variables, coords=coords, attrs=attrs)
