"""Figures in the spirit of the paper's Figs. 4, 5, 7, 8 and 9. Takes logs, computes no physics.

Every function returns a :class:`matplotlib.figure.Figure`; nothing is shown or saved here.
Only the live part of a run is drawn (a failed run stops at its failure time). ``animate`` and
``save_gif`` (from :mod:`jaxbiman.views.animation`) turn a rollout into a 3-D animation.
"""

from __future__ import annotations

import functools

import matplotlib.pyplot as plt
import numpy as np

from .animation import animate, save_gif

__all__ = ["fig_tracking", "fig_task_adaptation", "fig_tracking_norm", "fig_adaptation_compare",
           "fig_joint_adaptation", "fig_sweep", "fig_sweep_maps", "sweep_grid", "MAP_METRICS",
           "TASK_COLOURS", "axis_label", "fig_tuning_cost", "fig_tuning_runs", "fig_pareto",
           "fig_gain_changes", "fig_boundary", "animate", "save_gif", "fig_heldout_budget",
           "fig_effort_front", "fig_cost_profiles"]

#: x, y, z blue, green, red; roll, pitch, yaw cyan, purple, orange (as in Fig. 5).
TASK_COLOURS = ["tab:blue", "tab:green", "tab:red", "c", "tab:purple", "tab:orange"]
_AXES = ["x", "y", "z", "roll", "pitch", "yaw"]


def _live(log):
    alive = np.asarray(log.alive)
    last = int(np.argmin(alive)) + 1 if not alive.all() else alive.size
    return slice(0, max(last, 1))


def fig_tracking(log_a, log_b, titles=("without adaptation", "with adaptation"), axis=1):
    """Fig. 4: hand position and velocity along ``axis`` (actual solid, desired dashed) and the
    input torque of the left arm, for two runs (rows)."""
    fig, ax = plt.subplots(2, 3, figsize=(13, 6.5), constrained_layout=True)
    for row, (log, title) in enumerate(zip((log_a, log_b), titles, strict=False)):
        s = _live(log)
        t = np.asarray(log.t)[s]
        for arm, ls_col in ((0, "tab:blue"), (1, "tab:red")):
            name = "left" if arm == 0 else "right"
            ax[row, 0].plot(t, np.asarray(log.x)[s, arm, axis], color=ls_col, label=f"{name}")
            ax[row, 0].plot(t, np.asarray(log.x_ref)[s, arm, axis], "--", color=ls_col)
            ax[row, 1].plot(t, np.asarray(log.xd)[s, arm, axis], color=ls_col, label=name)
            ax[row, 1].plot(t, np.asarray(log.xd_ref)[s, arm, axis], "--", color=ls_col)
        tau = np.asarray(log.tau)[s, 0]
        for j in range(tau.shape[-1]):
            ax[row, 2].plot(t, tau[:, j], label=f"joint {j + 1}")
        ax[row, 0].set_ylabel(f"{_AXES[axis]} position (m)")
        ax[row, 1].set_ylabel(f"{_AXES[axis]} velocity (m/s)")
        ax[row, 2].set_ylabel("left-arm torque (N m)")
        ax[row, 0].set_title(f"{title}: position")
        ax[row, 1].set_title(f"{title}: velocity")
        ax[row, 2].set_title(f"{title}: input torque")
        for a in ax[row]:
            a.set_xlabel("time (s)")
            a.grid(alpha=0.3)
    from matplotlib.lines import Line2D

    style = [Line2D([], [], color="tab:blue", label="left, actual"),
             Line2D([], [], color="tab:red", label="right, actual"),
             Line2D([], [], color="k", ls="--", label="desired (dashed)")]
    ax[0, 0].legend(handles=style, fontsize=8)
    ax[0, 2].legend(fontsize=7, ncol=2)
    return fig


def _plot_components(a, t, values, comps, colours=TASK_COLOURS, labels=_AXES):
    for c in comps:
        a.plot(t, values[:, c], color=colours[c], label=labels[c])
    a.grid(alpha=0.3)
    a.set_xlabel("time (s)")


#: units of the adapted terms: (translational x, y, z; rotational roll, pitch, yaw).
_TASK_UNITS = {"force": ("N", "N m"), "stiffness_diag": ("N/m", "N m/rad"),
               "damping_diag": ("N s/m", "N m s/rad")}
_TASK_NAMES = {"force": "F_x", "stiffness_diag": "diag K_x", "damping_diag": "diag D_x"}


def fig_task_adaptation(log, arm=0, title="task-space adaptation"):
    """Fig. 5: adapted F_x, diag K_x and diag D_x of one arm (left by default); translational
    components (x, y, z) on the top row, rotational (roll, pitch, yaw) below, each with its
    unit."""
    fig, ax = plt.subplots(2, 3, figsize=(13, 6.5), constrained_layout=True)
    s = _live(log)
    t = np.asarray(log.t)[s]
    for col, field in enumerate(("force", "stiffness_diag", "damping_diag")):
        values = np.asarray(getattr(log, field))[s, arm]
        for row, (comps, kind) in enumerate(((range(3), "translational"),
                                             (range(3, 6), "rotational"))):
            a = ax[row, col]
            _plot_components(a, t, values, comps)
            a.set_ylabel(f"{_TASK_NAMES[field]} ({_TASK_UNITS[field][row]})")
            a.set_title(f"{title}: {_TASK_NAMES[field]}, {kind}", fontsize=9)
    ax[0, 0].legend(fontsize=8)
    ax[1, 0].legend(fontsize=8)
    return fig


def fig_tracking_norm(log_a, log_b, titles=("task space", "hybrid")):
    """Fig. 7: ||eps_x|| of the left and right hands for two runs."""
    fig, ax = plt.subplots(2, 2, figsize=(11, 6), sharey=True, constrained_layout=True)
    for row, (log, title) in enumerate(zip((log_a, log_b), titles, strict=False)):
        s = _live(log)
        t = np.asarray(log.t)[s]
        eps = np.linalg.norm(np.asarray(log.eps_x)[s], axis=-1)
        for arm in (0, 1):
            ax[row, arm].plot(t, eps[:, arm], color="tab:blue")
            ax[row, arm].set_title(f"{title}: {'left' if arm == 0 else 'right'} hand")
            ax[row, arm].set_ylabel("||eps_x|| (m/s and rad/s, eq. (19))")
            ax[row, arm].set_xlabel("time (s)")
            ax[row, arm].grid(alpha=0.3)
    return fig


def fig_adaptation_compare(log_a, log_b, titles=("task space", "hybrid"), arm=0):
    """Fig. 8: F_x, diag K_x, diag D_x (x, y, z) of one arm for two runs (rows), on a shared
    scale per column so the rows compare; each column names the ratio of the two runs' peaks
    (max |value| over x, y, z and time). Diagonal K and D may go negative: eq. (20) drives
    them with eps e^T, whose diagonal has either sign (PAPER_NOTES 7)."""
    fig, ax = plt.subplots(2, 3, figsize=(13, 6.5), sharey="col", constrained_layout=True)
    logs = (log_a, log_b)
    for row, (log, title) in enumerate(zip(logs, titles, strict=False)):
        s = _live(log)
        t = np.asarray(log.t)[s]
        for a, field in zip(ax[row], ("force", "stiffness_diag", "damping_diag"), strict=False):
            _plot_components(a, t, np.asarray(getattr(log, field))[s, arm], range(3))
            a.set_title(f"{title}: {_TASK_NAMES[field]} (x, y, z)", fontsize=9)
            a.set_ylabel(f"{_TASK_NAMES[field]} ({_TASK_UNITS[field][0]})")
    for col, field in enumerate(("force", "stiffness_diag", "damping_diag")):
        peaks = [np.max(np.abs(np.asarray(getattr(log, field))[_live(log), arm, :3]))
                 for log in logs]
        if peaks[1] > 0:
            ax[1, col].text(0.02, 0.95, f"peak {titles[0]} / {titles[1]} = "
                            f"{peaks[0] / peaks[1]:.1f}x", transform=ax[1, col].transAxes,
                            va="top", fontsize=8, bbox=dict(fc="w", alpha=0.8, lw=0))
    ax[0, 0].legend(fontsize=8)
    return fig


def fig_joint_adaptation(log, joints=(0, 1)):
    """Fig. 9: adapted tau_sh, diag K_sh, diag D_sh on the proximal joints, both arms (rows)."""
    fig, ax = plt.subplots(2, 3, figsize=(13, 6.5), constrained_layout=True)
    s = _live(log)
    t = np.asarray(log.t)[s]
    colours = ["tab:blue", "tab:green", "tab:red", "c", "tab:purple", "tab:orange"]
    labels = [f"joint {j + 1}" for j in range(6)]
    for arm in (0, 1):
        for a, field, label, unit in zip(ax[arm], ("joint_force", "joint_stiffness_diag",
                                                   "joint_damping_diag"),
                                         ("tau_sh", "diag K_sh", "diag D_sh"),
                                         ("N m", "N m/rad", "N m s/rad"), strict=False):
            _plot_components(a, t, np.asarray(getattr(log, field))[s, arm], joints, colours,
                             labels)
            a.set_title(f"{'left' if arm == 0 else 'right'} arm: {label}")
            a.set_ylabel(f"{label} ({unit})")
    ax[0, 0].legend(fontsize=8)
    return fig


def _per_condition(result: dict, key: str, components=None):
    v = np.asarray(result[key], dtype=float)
    if components is not None:
        v = v[..., components]
    return v.reshape(v.shape[0], -1).mean(axis=1)  # mean over arms (and the components)


def sweep_grid(result: dict, x: str, y: str, metric: str, components=None, failed=False):
    """``(xs, ys, values, completed)`` of a two-axis sweep on its grid: ``values[j, i]`` is the
    metric (mean over arms and ``components``, default all) at ``xs[i]``, ``ys[j]``, NaN where
    the run failed (a failed run's metrics cover only its live part, so they are never shown
    beside completed ones) or, with ``failed=True``, where it completed; ``completed`` is the
    boolean map."""
    xv, yv = _per_condition(result, f"axis:{x}"), _per_condition(result, f"axis:{y}")
    value = _per_condition(result, metric, components)
    ok = np.asarray(result["completed"], dtype=bool)
    ux, uy = np.unique(xv), np.unique(yv)
    img = np.full((len(uy), len(ux)), np.nan)
    done = np.zeros_like(img, dtype=bool)
    for xi, yi, v, k in zip(xv, yv, value, ok, strict=True):
        j, i = np.searchsorted(uy, yi), np.searchsorted(ux, xi)
        done[j, i] = k
        img[j, i] = v if k != failed else np.nan
    return ux, uy, img, done


def _heat(ax, ux, uy, img, done, label, cmap="viridis", norm=None):
    # cells on the grid's index positions, labelled with the values (grids may be uneven)
    mesh = ax.pcolormesh(np.arange(len(ux)), np.arange(len(uy)), np.ma.masked_invalid(img),
                         shading="nearest", cmap=cmap, norm=norm)
    ax.set_facecolor("0.85")  # failed cells: grey with a red cross
    ax.figure.colorbar(mesh, ax=ax, label=label)
    ax.set_xticks(np.arange(len(ux)), [f"{v:g}" for v in ux], rotation=90, fontsize=7)
    ax.set_yticks(np.arange(len(uy)), [f"{v:g}" for v in uy], fontsize=7)
    fy, fx = np.nonzero(~done)
    ax.plot(fx, fy, "rx", ms=7, label="failed")
    if done.any() and (~done).any():  # the success boundary between the cell centres
        ax.contour(np.arange(len(ux)), np.arange(len(uy)), done.astype(float), levels=[0.5],
                   colors="k", linewidths=1.5)
        ax.plot([], [], "-", color="k", lw=1.5, label="grid's success boundary")
    if (~done).any():
        _legend(ax)


def _legend(ax, outside=False):
    """The legend of every labelled line and patch of ``ax``, kept in place when redrawn."""
    handles, labels = ax.get_legend_handles_labels()
    old = ax.get_legend()
    if old is not None:  # a categorical map's patches are not artists of the axes
        handles = list(old.legend_handles) + handles
        labels = [t.get_text() for t in old.get_texts()] + labels
        old.remove()
    seen = dict(zip(labels, handles, strict=True))
    if outside:
        ax.legend(seen.values(), seen.keys(), fontsize=7, loc="upper left",
                  bbox_to_anchor=(1.0, 1.0), frameon=False)
    else:
        ax.legend(seen.values(), seen.keys(), fontsize=6, loc="lower left", framealpha=0.85)


def fig_sweep(result: dict, x: str, y: str | None = None, metric: str = "rms_tracking_error"):
    """A sweep at a glance: ``metric`` (mean over both hands) against one axis (line) or two
    axes (heat map); failed conditions are marked and their (partial) metrics left out."""
    value = _per_condition(result, metric)
    ok = np.asarray(result["completed"], dtype=bool)
    fig, ax = plt.subplots(figsize=(6.5, 4.5), constrained_layout=True)
    if y is None:
        xs = _per_condition(result, f"axis:{x}")
        order = np.argsort(xs)
        shown = np.where(ok, value, np.nan)
        ax.plot(xs[order], shown[order], "-o", ms=3, label=metric)
        ymin = np.nanmin(shown) if ok.any() else 0.0
        ax.plot(xs[~ok], np.full((~ok).sum(), ymin), "rx", label="failed")
        ax.set_xlabel(axis_label(x))
        ax.set_ylabel(metric)
        ax.legend()
    else:
        ux, uy, img, done = sweep_grid(result, x, y, metric)
        _heat(ax, ux, uy, img, done, metric)
        ax.set_xlabel(axis_label(x))
        ax.set_ylabel(axis_label(y))
    ax.set_title(f"sweep: {metric} (x: failed)")
    return fig


#: the heat maps of :func:`fig_sweep_maps`: (Summary field, label, components averaged).
MAP_METRICS = (("rms_tracking_error", "RMS ||eps_x|| (m/s, rad/s)", None),
               ("effort", "effort, integral ||tau||^2 dt (N^2 m^2 s)", None),
               ("peak_stiffness_diag", "peak diag K_x, mean of x, y, z (N/m)", slice(0, 3)))


@functools.cache
def axis_label(path: str) -> str:
    """A swept path with its declared unit, e.g. ``'push.amplitude (N)'``."""
    from ..core.fields import unit
    from ..engine.scenarios import Scenario

    u = unit(Scenario(), path)
    return f"{path} ({u})" if u and u not in ("per entry", "per joint") else path


def _grid_axes(ax, x, y):
    ax.set_xlabel(axis_label(x), fontsize=8)
    ax.set_ylabel(axis_label(y), fontsize=8)


def _success(ax, ux, uy, codes, names, colours):
    """Categorical map: ``codes[j, i]`` indexes ``names``/``colours``; a legend, no colour bar."""
    from matplotlib.colors import BoundaryNorm, ListedColormap
    from matplotlib.patches import Patch

    ax.pcolormesh(np.arange(len(ux)), np.arange(len(uy)), codes, shading="nearest",
                  cmap=ListedColormap(colours), norm=BoundaryNorm(np.arange(len(names) + 1) - 0.5,
                                                                  len(names)))
    ax.set_xticks(np.arange(len(ux)), [f"{v:g}" for v in ux], rotation=90, fontsize=7)
    ax.set_yticks(np.arange(len(uy)), [f"{v:g}" for v in uy], fontsize=7)
    shown = sorted(set(np.ravel(codes).astype(int)))
    ax.legend([Patch(color=colours[k]) for k in shown], [names[k] for k in shown], fontsize=7,
              loc="upper left", bbox_to_anchor=(1.0, 1.0), frameon=False)


def _overlay(ax, ux, uy, traced, x, y, outside=False):
    """A traced boundary (``along`` = x, one ``across`` axis = y) on a map drawn on the grid's
    index positions: the critical values interpolated between the cells' centres; added to the
    legend (``outside``: a success map's, beside the axes)."""
    if traced.along != x or list(traced.conditions) != [y]:
        raise ValueError(f"fig_sweep_maps: a boundary traced along {traced.along!r} across "
                         f"{list(traced.conditions)} cannot be drawn on the {x!r} x {y!r} map")
    found = (traced.status == "found") & (traced.critical >= ux[0]) & (traced.critical <= ux[-1])
    ys = np.interp(traced.conditions[y][found], uy, np.arange(len(uy)))
    xs = np.interp(traced.critical[found], ux, np.arange(len(ux)))
    ax.plot(xs, ys, "--o", color="w", mec="k", ms=4, lw=1.5, label="traced boundary")
    _legend(ax, outside=outside)


def fig_sweep_maps(results: dict, x: str, y: str, metrics=MAP_METRICS, boundaries=None):
    """Success maps and heat maps of two-axis sweeps, one row per controller.

    Args:
        results: ``{label: run_sweep result}`` over the same grid (e.g. two controllers).
        x, y: the two swept paths.
        metrics: ``(field, label, components)`` triples drawn after the success map.
        boundaries: optional ``{label: Boundary}`` traced along x across y
            (:func:`jaxbiman.boundary`); each is drawn, dashed white, on its row's maps.

    Each row: the success map (completed in green, failed in red; left out, and said in the
    next title, when every run completed), then
    each metric where the run completed (grey with a cross where it failed). A controller that
    completes nowhere shows its failure time instead. With two results a last row shows, where
    both completed, the ratio of each metric (second over first) on a log colour scale, and
    which of them completed where they differ. Panels that would carry nothing are left out.
    """
    from matplotlib.colors import LogNorm

    labels = list(results)
    done_of = {label: sweep_grid(results[label], x, y, "completed")[3] for label in labels}
    ux, uy = sweep_grid(results[labels[0]], x, y, "completed")[:2]
    success = not all(d.all() for d in done_of.values())  # else no success column at all
    first = int(success)  # the column of the first metric
    rows = len(labels) + (1 if len(labels) == 2 else 0)
    cols = first + len(metrics)
    fig, axes = plt.subplots(rows, cols, figsize=(3.9 * cols, 3.0 * rows), squeeze=False,
                             constrained_layout=True)
    for r, label in enumerate(labels):
        done = done_of[label]
        if success and done.all():  # an all-green map carries nothing: said in the next title
            axes[r, 0].remove()
        elif success:
            _success(axes[r, 0], ux, uy, done.astype(int), ["failed", "completed"],
                     ["tab:red", "tab:green"])
            axes[r, 0].set_title(f"{label}: completed {int(done.sum())} of {done.size}",
                                 fontsize=9)
            _grid_axes(axes[r, 0], x, y)
            if boundaries and label in boundaries:
                _overlay(axes[r, 0], ux, uy, boundaries[label], x, y, outside=True)
        for k, (metric, name, comps) in enumerate(metrics):
            ax = axes[r, first + k]
            if not done.any():  # nothing completed: when it failed, then nothing else
                if k == 0 and "failure_time_s" in results[label]:
                    _, _, t_fail, _ = sweep_grid(results[label], x, y, "failure_time_s",
                                                 failed=True)
                    _heat(ax, ux, uy, t_fail, np.ones_like(done), "failure time (s)",
                          cmap="magma")
                    ax.set_title(f"{label}: failure time (every run fails)", fontsize=9)
                    _grid_axes(ax, x, y)
                else:
                    ax.remove()
                continue
            _, _, img, _ = sweep_grid(results[label], x, y, metric, comps)
            _heat(ax, ux, uy, img, done, name)
            if boundaries and label in boundaries:
                _overlay(ax, ux, uy, boundaries[label], x, y)
            note = f" (all {done.size} completed)" if done.all() and k == 0 else ""
            ax.set_title(f"{label}: {name.split(' (')[0]}{note}", fontsize=9)
            _grid_axes(ax, x, y)
    if len(labels) == 2:
        a, b = labels
        da, db = done_of[a], done_of[b]
        if success and np.array_equal(da, db):
            axes[-1, 0].remove()
        elif success:
            codes = np.where(da & db, 0, np.where(da, 1, np.where(db, 2, 3)))
            _success(axes[-1, 0], ux, uy, codes, ["both", f"only {a}", f"only {b}", "neither"],
                     ["tab:green", "tab:orange", "tab:blue", "tab:red"])
            axes[-1, 0].set_title(f"which completed: {a} vs {b}", fontsize=9)
            _grid_axes(axes[-1, 0], x, y)
        both = da & db
        for k, (metric, name, comps) in enumerate(metrics):
            ax = axes[-1, first + k]
            if not both.any():
                ax.remove()
                continue
            _, _, ia, _ = sweep_grid(results[a], x, y, metric, comps)
            _, _, ib, _ = sweep_grid(results[b], x, y, metric, comps)
            ratio = np.where(both & (ia > 0) & (ib > 0), ib / np.where(ia > 0, ia, 1.0), np.nan)
            spread = np.nanmax(np.abs(np.log10(ratio))) if np.isfinite(ratio).any() else 0.0
            lim = 10 ** max(spread, 0.05)
            _heat(ax, ux, uy, ratio, both, f"ratio {b} / {a} (log scale)", cmap="coolwarm",
                  norm=LogNorm(1 / lim, lim))
            ax.set_title(f"{b} / {a}: {name.split(' (')[0]}", fontsize=9)
            _grid_axes(ax, x, y)
    return fig


def fig_tuning_cost(runs: dict, backward_cost: float, equal_budget: float | None = None):
    """Training cost against budget (forward two-arm steps, a backward step counted as
    ``backward_cost`` of them) for tuning runs ``{label: TuneResult}``; a dotted line marks
    ``equal_budget``."""
    fig, ax = plt.subplots(figsize=(6, 3.8), constrained_layout=True)
    for label, res in runs.items():
        ax.plot(res.budget(backward_cost), res.cost, "-o", ms=3, label=label)
    if equal_budget is not None:
        ax.axvline(equal_budget, color="k", ls=":", lw=1, label="equal budget")
    ax.set_xlabel("budget (forward two-arm control steps)")
    ax.set_ylabel("training cost")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    return fig


def fig_pareto(rows: list):
    """Error-effort trade-off of :func:`jaxbiman.studies.tuning_study.pareto` rows: mean RMS pose
    error (mm) against mean effort, after tuning at each effort weight (labelled), and at the start.
    The line joins only the non-dominated points; a dominated one is drawn hollow."""
    fig, ax = plt.subplots(figsize=(5.5, 4), constrained_layout=True)
    done = sorted((r for r in rows if r["tuned"]["mean_error_mm"] is not None),
                  key=lambda r: r["tuned"]["mean_effort"])
    e = np.array([r["tuned"]["mean_effort"] for r in done], float)
    m = np.array([r["tuned"]["mean_error_mm"] for r in done], float)
    front = _front(e, m)
    if front.any():
        ax.plot(e[front], m[front], "-o", color="C0", label="tuned (non-dominated)")
    if (~front).any():
        ax.plot(e[~front], m[~front], "o", mfc="none", color="C0", label="tuned (dominated)")
    for k, (r, x, y) in enumerate(zip(done, e, m, strict=True)):
        ax.annotate(f"w={r['effort_weight']:.0e}", (x, y), fontsize=7,
                    xytext=(5, 6 if k % 2 == 0 else -11), textcoords="offset points")
    start = rows[0]["initial"]
    if start["mean_error_mm"] is not None:
        ax.plot([start["mean_effort"]], [start["mean_error_mm"]], "k*", ms=10,
                label="paper gains")
    ax.set_xlabel("mean effort (N$^2$ m$^2$ s)")
    ax.set_ylabel("mean RMS pose error (mm)")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    return fig


def fig_tuning_runs(runs: list, equal_budget: float | None = None, title: str = ""):
    """Training cost against budget for the runs of :func:`jaxbiman.studies.tuning_study.replicate`
    (its ``runs`` list): per run a thin line of the best cost so far (and, where it differs,
    the current iterate's cost dotted, faint), the mean over each method's runs of the best so
    far bold; a sparse dotted line marks ``equal_budget``. Each line kind is in the legend."""
    fig, ax = plt.subplots(figsize=(6, 3.8), constrained_layout=True)
    methods = list(dict.fromkeys(r["method"] for r in runs))
    iterates_drawn = False
    for k, method in enumerate(methods):
        mine = [r for r in runs if r["method"] == method]
        best = [np.minimum.accumulate(r["cost_history"]) for r in mine]
        for r, b in zip(mine, best, strict=True):
            ax.plot(r["budget_history"], b, "-", color=f"C{k}", lw=0.7, alpha=0.5)
            if not np.array_equal(b, r["cost_history"]):
                ax.plot(r["budget_history"], r["cost_history"], ":", color=f"C{k}", lw=0.6,
                        alpha=0.3)
                iterates_drawn = True
        ax.plot(mine[0]["budget_history"], np.mean(best, axis=0), "-o", color=f"C{k}", ms=3,
                lw=2, label=f"{method} (mean of {len(mine)} runs)")
    ax.plot([], [], "-", color="0.4", lw=0.7, label="one run: best so far")
    if iterates_drawn:
        ax.plot([], [], ":", color="0.4", lw=0.6, label="one run: current iterate")
    if equal_budget is not None:
        ax.axvline(equal_budget, color="k", ls=(0, (1, 3)), lw=1, label="equal budget")
    ax.set_xlabel("budget (forward-step equivalents)")
    ax.set_ylabel("training cost (≈ mm)")
    ax.set_yscale("log")
    ax.set_title(title, fontsize=9)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    return fig


def _front(x, y):
    """Mask of the non-dominated points of (x, y), both minimised."""
    return np.array([not np.any((x <= x[i]) & (y <= y[i]) & ((x < x[i]) | (y < y[i])))
                     for i in range(len(x))], bool)


def fig_heldout_budget(runs: list, budget: float, paper: dict, methods: dict):
    """Held-out mean RMS pose error against budget, one panel per held-out group: for each
    method (``methods``: {label: the runs' method names at the budget fractions}) the mean
    over its runs at each fraction of ``budget`` with a bar of one sample standard deviation;
    ``paper`` ({group: heldout row}) is the paper gains' level, dashed. ``runs`` is a
    :func:`jaxbiman.studies.tuning_study.replicate` ``runs`` list (each with its ``fraction``)."""
    groups = list(paper)
    fig, axes = plt.subplots(1, len(groups), figsize=(5 * len(groups), 3.8),
                             constrained_layout=True, squeeze=False)
    for ax, group in zip(axes[0], groups, strict=True):
        for k, (label, names) in enumerate(methods.items()):
            xs, ms, ss = [], [], []
            for name in names:
                mine = [r["heldout"][group]["mean_error_mm"] for r in runs
                        if r["method"] == name]
                mine = [m for m in mine if m is not None]
                if not mine:
                    continue
                frac = next(r["fraction"] for r in runs if r["method"] == name)
                xs.append(frac * budget)
                ms.append(np.mean(mine))
                ss.append(np.std(mine, ddof=1) if len(mine) > 1 else 0.0)
            ax.errorbar(np.asarray(xs) * (1 + 0.015 * (k - 1)), ms, yerr=ss, fmt="-o", ms=4,
                        capsize=3, color=f"C{k}", label=label)
        ax.axhline(paper[group]["mean_error_mm"], color="k", ls="--", lw=1,
                   label="paper gains")
        ax.set_title(group, fontsize=9)
        ax.set_xlabel("budget (forward-step equivalents)")
        ax.set_ylabel("held-out mean RMS pose error (mm)")
        ax.grid(alpha=0.3)
    axes[0][0].legend(fontsize=8)
    return fig


def fig_effort_front(fronts: dict, group: str):
    """Error-effort front of :func:`jaxbiman.studies.tuning_study.pareto_limits` rows per method
    (``fronts``: {label: rows}) on the held-out ``group``: mean RMS pose error (mm) against
    mean effort relative to the paper gains', each point labelled with its effort cap; only
    the non-dominated points of a method are joined, a dominated one is drawn hollow."""
    fig, ax = plt.subplots(figsize=(5.5, 4), constrained_layout=True)
    for k, (label, rows) in enumerate(fronts.items()):
        rows = [r for r in rows if r["tuned"][group]["mean_error_mm"] is not None]
        rows.sort(key=lambda r: r["tuned"][group]["mean_effort"])
        e = np.array([r["tuned"][group]["mean_effort"] / r["initial"][group]["mean_effort"]
                      for r in rows], float)
        m = np.array([r["tuned"][group]["mean_error_mm"] for r in rows], float)
        front = _front(e, m)
        ax.plot(e[front], m[front], "-o", color=f"C{k}", label=f"{label} (non-dominated)")
        if (~front).any():
            ax.plot(e[~front], m[~front], "o", mfc="none", color=f"C{k}",
                    label=f"{label} (dominated)")
        for r, x, y in zip(rows, e, m, strict=True):
            ax.annotate(f"cap {r['effort_limit']:g}x", (x, y), fontsize=7, xytext=(4, 4),
                        textcoords="offset points", color=f"C{k}")
    first = next(iter(fronts.values()))[0]["initial"][group]
    ax.plot([1.0], [first["mean_error_mm"]], "k*", ms=10, label="paper gains")
    ax.set_xlabel("mean effort / the paper gains' mean effort")
    ax.set_ylabel("mean RMS pose error (mm)")
    ax.set_title(group, fontsize=9)
    ax.legend(fontsize=7, loc="best")
    ax.grid(alpha=0.3)
    return fig


def fig_cost_profiles(checks: dict):
    """Training cost along the unit descent direction, f(theta + t d) against t (log-units),
    for :func:`jaxbiman.studies.tuning_study.gradient_check` results ``{label: check}``; beside each
    the tangent line of its autodiff slope at t = 0."""
    fig, ax = plt.subplots(figsize=(6, 3.8), constrained_layout=True)
    for k, (label, c) in enumerate(checks.items()):
        t = np.asarray(c["profile_t"], float)
        ax.plot(t, c["profile_cost"], "-o", ms=2.5, color=f"C{k}", label=label)
        ax.plot(t, c["cost"] + c["slope_ad"] * t, ":", color=f"C{k}", lw=1)
    ax.plot([], [], ":", color="0.4", label="autodiff slope at t = 0")
    ax.set_xlabel("t, distance along the descent direction (log-units)")
    ax.set_ylabel("training cost")
    ax.set_yscale("log")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    return fig


def fig_gain_changes(initial: dict, tuned: dict):
    """Tuned gains relative to the initial ones, log10(tuned / initial) per entry, one bar
    group per method: ``initial`` is ``{path: values}``, ``tuned`` ``{label: {path: values}}``
    (e.g. :meth:`TuneResult.gains <jaxbiman.studies.tuning.TuneResult.gains>`)."""
    names, ref = [], []
    for p, v in initial.items():
        v = np.ravel(np.asarray(v, float))
        short = p.replace("controller.", "")
        names += [short] if v.size == 1 else [f"{short}[{i}]" for i in range(v.size)]
        ref.append(v)
    ref = np.concatenate(ref)
    fig, ax = plt.subplots(figsize=(max(6.0, 0.32 * ref.size), 3.8), constrained_layout=True)
    width = 0.8 / max(len(tuned), 1)
    for k, (label, gains) in enumerate(tuned.items()):
        values = np.concatenate([np.ravel(np.asarray(gains[p], float)) for p in initial])
        ax.bar(np.arange(ref.size) + (k - (len(tuned) - 1) / 2) * width,
               np.log10(values / ref), width, label=label)
    ax.axhline(0, color="k", lw=0.8)
    ax.set_xticks(np.arange(ref.size), names, rotation=70, fontsize=7)
    ax.set_xlabel("gain entry")
    ax.set_ylabel("log10(tuned / initial)")
    ax.legend(fontsize=8)
    return fig


def fig_boundary(traced: dict, gridded: dict | None = None):
    """Traced success boundaries, and beside them the same boundaries read off dense grids.

    Args:
        traced: ``{label: Boundary}`` with one ``across`` axis (or none), e.g. two controllers.
        gridded: optional ``{label: grid_boundary(...) dict}``; a second panel shows, per across
            value, the band between the grid's last holding and first failing values with the
            traced points on top.

    Found points are dots on a line; points that hold at the bracket's top are up-triangles at
    the top, those that fail at its bottom down-triangles at the bottom.
    """
    panels = 2 if gridded else 1
    fig, axes = plt.subplots(1, panels, figsize=(5.2 * panels, 3.8), squeeze=False,
                             constrained_layout=True)
    first = next(iter(traced.values()))
    across = next(iter(first.conditions), None)

    def draw(ax, title):
        for k, (label, b) in enumerate(traced.items()):
            colour = f"C{k}"
            xs = b.conditions[across] if across else np.zeros(len(b.critical))
            found = b.status == "found"
            ax.plot(xs[found], b.critical[found], "-o", color=colour, ms=4,
                    label=f"{label} (traced, {int(b.rollouts.sum())} rollouts)")
            up, down = b.status == "above", b.status == "below"
            if up.any():
                ax.plot(xs[up], b.holds[up], "^", color=colour, ms=7, mfc="none",
                        label=f"{label}: holds at the bracket's top")
            if down.any():
                ax.plot(xs[down], b.fails[down], "v", color=colour, ms=7, mfc="none",
                        label=f"{label}: fails at the bracket's bottom")
        if across and np.all(first.conditions[across] > 0) and np.ptp(
                np.log10(first.conditions[across])) > 1:
            ax.set_xscale("log")
        ax.set_xlabel(axis_label(across) if across else "")
        ax.set_ylabel(f"critical {axis_label(first.along)}")
        ax.set_title(title, fontsize=9)

    draw(axes[0, 0], "traced")
    axes[0, 0].legend(fontsize=7)
    if gridded:
        ax = axes[0, 1]
        for k, (label, g) in enumerate(gridded.items()):
            top = np.where(np.isfinite(g["first_failing"]), g["first_failing"],
                           g["last_holding"])
            ax.fill_between(g["across"], g["last_holding"], top, step=None, alpha=0.3,
                            color=f"C{k}", label=f"{label} (grid: last holding to first "
                                                 f"failing)")
        draw(ax, "dense grid (bands) and traced (dots)")
        ax.legend(fontsize=7)
    return fig


def fig_probability_maps(results: dict, x: str, y: str, over: str):
    """Success probability over dimension ``over`` (a seed axis) of grid sweeps, one panel per
    label of ``results`` (``{label: SweepResult}`` over the same grid with axes x, y, over);
    each cell is annotated with its probability."""
    labels = list(results)
    fig, axes = plt.subplots(1, len(labels), figsize=(4.4 * len(labels), 3.6), squeeze=False,
                             constrained_layout=True)
    for ax, label in zip(axes[0], labels, strict=True):
        res = results[label]
        rest = list(res.reduced_axes(over))
        if sorted(rest) != sorted([x, y]):
            raise ValueError(f"fig_probability_maps: {label} has axes {rest} besides {over!r}, "
                             f"expected {x!r} and {y!r}")
        p = res.success_probability(over)
        if rest.index(x) == 0:  # rows along y, columns along x
            p = p.T
        ux, uy = np.asarray(res.axes[x], float), np.asarray(res.axes[y], float)
        mesh = ax.pcolormesh(np.arange(len(ux)), np.arange(len(uy)), p, shading="nearest",
                             cmap="RdYlGn", vmin=0.0, vmax=1.0)
        for j in range(len(uy)):
            for i in range(len(ux)):
                ax.text(i, j, f"{p[j, i]:.2f}", ha="center", va="center", fontsize=7)
        ax.set_xticks(np.arange(len(ux)), [f"{v:g}" for v in ux], rotation=90, fontsize=7)
        ax.set_yticks(np.arange(len(uy)), [f"{v:g}" for v in uy], fontsize=7)
        n = len(res.axes[over])
        ax.set_title(f"{label}: success probability ({n} seeds)", fontsize=9)
        _grid_axes(ax, x, y)
    fig.colorbar(mesh, ax=axes[0].tolist(), label="P(completed)")
    return fig
