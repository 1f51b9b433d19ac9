"""Labelled sweep results: named dimensions, coordinates, selection and an xarray view.

:func:`jaxbiman.studies.sweep.run_sweep` returns a :class:`SweepResult`. It is also a read-only
mapping of flat per-condition arrays (``result["rms_tracking_error"]`` is (N, 2),
``result["axis:PATH"]`` the swept values), so code written against plain dicts keeps working; the
labelled views are :attr:`SweepResult.dims`, :meth:`SweepResult.grid`, :meth:`SweepResult.sel` and
:meth:`SweepResult.to_xarray`.
"""

from __future__ import annotations

import dataclasses
import json
import warnings
from collections.abc import Mapping

import numpy as np

from ..models.metrics import FAILURE_NAMES, Summary

__all__ = ["SweepResult", "COMPONENTS", "SIDES", "metric_dims"]

#: coordinate labels of the trailing dimensions of the metrics.
SIDES = ("left", "right")  # the labels of the two arms on the "arm" axis
COMPONENTS = ("x", "y", "z", "roll", "pitch", "yaw")


def metric_dims(name: str, shape: tuple, declared: dict | None = None) -> tuple:
    """Names of a metric's own dimensions (after the condition axis), as the metric declares
    them (:meth:`Summary.dims <jaxbiman.models.metrics.Summary.dims>`, or a user's metric in
    ``declared``, ``{name: dims}``), checked against its ``shape``."""
    declared = declared or {}
    dims = tuple(declared[name]) if name in declared else Summary.dims(name)
    if len(dims) != len(shape):
        raise ValueError(f"metric {name!r} declares dimensions {dims}, but its values have "
                         f"shape {tuple(shape)} after the condition axis")
    return dims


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
        scenario: the base scenario, :meth:`~jaxbiman.engine.scenarios.Scenario.to_dict`.
        meta: jaxbiman version, dtype, engine, chunk size; ``metric_dims``, the dimensions
            the user's metrics declare, where a sweep has any.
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
            return np.array(SIDES)
        if dim == "component":
            return np.array(COMPONENTS)
        if dim == "joint":
            return np.arange(1, self.data["peak_joint_stiffness_diag"].shape[-1] + 1)
        raise KeyError(f"no dimension {dim!r}; dims {self.dims}")

    # ---- statistics over one dimension (a seed: a Monte-Carlo study)

    def _along(self, name: str, over: str) -> np.ndarray:
        """Metric ``name`` on the grid with dimension ``over`` moved last."""
        if not self.product or over not in self.axes:
            raise KeyError(f"{over!r} is not an axis of this grid sweep; axes {list(self.axes)}")
        values = np.asarray(self.grid(name), dtype=float)
        return np.moveaxis(values, list(self.axes).index(over), -1)

    def reduced_axes(self, over: str) -> dict:
        """The grid's axes without ``over``: the dimensions of the statistics below."""
        self._along("completed", over)  # checks the axis
        return {k: v for k, v in self.axes.items() if k != over}

    def success_probability(self, over: str) -> np.ndarray:
        """Fraction of the runs along ``over`` (e.g. ``'sensors.seed'``) that completed, on the
        remaining grid (:meth:`reduced_axes`)."""
        return self._along("completed", over).mean(axis=-1)

    def mean(self, name: str, over: str, *, completed_only: bool = True) -> np.ndarray:
        """Mean of metric ``name`` along ``over``: the remaining grid + the metric's own dims.
        With ``completed_only`` (default) over the runs that completed (nan where none did)."""
        return self._reduce(np.nanmean, name, over, completed_only)

    def std(self, name: str, over: str, *, completed_only: bool = True) -> np.ndarray:
        """Sample standard deviation (ddof 1) of ``name`` along ``over`` (as :meth:`mean`)."""
        return self._reduce(lambda v, axis: np.nanstd(v, axis=axis, ddof=1), name, over,
                            completed_only)

    def quantile(self, name: str, q, over: str, *, completed_only: bool = True) -> np.ndarray:
        """Quantile(s) ``q`` in [0, 1] of ``name`` along ``over`` (as :meth:`mean`); several q
        give a leading axis of them."""
        return self._reduce(lambda v, axis: np.nanquantile(v, q, axis=axis), name, over,
                            completed_only)

    def _reduce(self, fn, name, over, completed_only):
        values = self._along(name, over)
        if completed_only:
            done = self._along("completed", over) > 0.5
            done = done.reshape(done.shape[:-1] + (1,) * (values.ndim - done.ndim) +
                                done.shape[-1:])
            values = np.where(done, values, np.nan)
        values = np.moveaxis(values, -1, 0)  # the reduced axis first, for any metric shape
        with warnings.catch_warnings():  # all-nan slices (nothing completed) give nan
            warnings.simplefilter("ignore", RuntimeWarning)
            return fn(values, axis=0)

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
            variables[name] = (self.dims + metric_dims(name, flat.shape[1:],
                                                       self.meta.get("metric_dims")), values)
        coords = {d: self.coords(d) for d in self.dims}
        if not self.product:
            coords.update({k: ("condition", np.asarray(v).reshape(self.n, -1)[:, 0]
                               if np.asarray(v).dtype.kind not in "US" else np.asarray(v))
                           for k, v in self.conditions.items()})
        n_joint = np.asarray(self.data["peak_joint_stiffness_diag"]).shape[-1]
        coords.update(arm=list(SIDES), component=list(COMPONENTS),
                      joint=np.arange(1, n_joint + 1))
        attrs = {"scenario": json.dumps(self.scenario), **{
            k: (json.dumps(v) if not isinstance(v, (str, int, float)) else v)
            for k, v in self.meta.items()}}
        return xr.Dataset(variables, coords=coords, attrs=attrs)
