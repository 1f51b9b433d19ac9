"""Figures in the spirit of the paper's Figs. 4, 5, 7, 8 and 9. Takes logs, computes no physics.

Every function returns a :class:`matplotlib.figure.Figure`; nothing is shown or saved here.
Only the live part of a run is drawn (a failed run stops at its failure time).
"""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np

__all__ = ["fig_tracking", "fig_task_adaptation", "fig_tracking_norm", "fig_adaptation_compare",
           "fig_joint_adaptation", "fig_sweep", "TASK_COLOURS"]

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
    ax[0, 0].legend(fontsize=8)
    ax[0, 2].legend(fontsize=7, ncol=2)
    return fig


def _plot_components(a, t, values, comps, colours=TASK_COLOURS, labels=_AXES):
    for c in comps:
        a.plot(t, values[:, c], color=colours[c], label=labels[c])
    a.grid(alpha=0.3)
    a.set_xlabel("time (s)")


def fig_task_adaptation(log, arm=0, comps=range(6), title="task-space adaptation"):
    """Fig. 5: adapted F_x, diag K_x and diag D_x of one arm (left by default)."""
    fig, ax = plt.subplots(1, 3, figsize=(13, 3.8), constrained_layout=True)
    s = _live(log)
    t = np.asarray(log.t)[s]
    for a, field, label in zip(ax, ("force", "stiffness_diag", "damping_diag"),
                               ("F_x", "diag K_x", "diag D_x"), strict=False):
        _plot_components(a, t, np.asarray(getattr(log, field))[s, arm], comps)
        a.set_title(f"{title}: {label}")
    ax[0].legend(fontsize=8, ncol=2)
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
            ax[row, arm].set_ylabel("||eps_x||")
            ax[row, arm].set_xlabel("time (s)")
            ax[row, arm].grid(alpha=0.3)
    return fig


def fig_adaptation_compare(log_a, log_b, titles=("task space", "hybrid"), arm=0):
    """Fig. 8: F_x, diag K_x, diag D_x (x, y, z) of one arm for two runs (rows)."""
    fig, ax = plt.subplots(2, 3, figsize=(13, 6.5), constrained_layout=True)
    for row, (log, title) in enumerate(zip((log_a, log_b), titles, strict=False)):
        s = _live(log)
        t = np.asarray(log.t)[s]
        for a, field, label in zip(ax[row], ("force", "stiffness_diag", "damping_diag"),
                                   ("F_x", "diag K_x", "diag D_x"), strict=False):
            _plot_components(a, t, np.asarray(getattr(log, field))[s, arm], range(3))
            a.set_title(f"{title}: {label}")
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
        for a, field, label in zip(ax[arm],
                                   ("joint_force", "joint_stiffness_diag", "joint_damping_diag"),
                                   ("tau_sh", "diag K_sh", "diag D_sh"), strict=False):
            _plot_components(a, t, np.asarray(getattr(log, field))[s, arm], joints, colours,
                             labels)
            a.set_title(f"{'left' if arm == 0 else 'right'} arm: {label}")
    ax[0, 0].legend(fontsize=8)
    return fig


def fig_sweep(result: dict, x: str, y: str | None = None, metric: str = "rms_tracking_error"):
    """A sweep at a glance: ``metric`` (mean over both hands) against one axis (line) or two
    axes (heat map); failed conditions are marked."""
    value = np.asarray(result[metric], dtype=float)
    value = value.reshape(value.shape[0], -1).mean(axis=1)
    ok = np.asarray(result["completed"], dtype=bool)
    xs = np.asarray(result[f"axis:{x}"], dtype=float)
    xs = xs.reshape(xs.shape[0], -1)[:, 0]
    fig, ax = plt.subplots(figsize=(6.5, 4.5), constrained_layout=True)
    if y is None:
        order = np.argsort(xs)
        ax.plot(xs[order], value[order], "-o", ms=3, label=metric)
        ax.plot(xs[~ok], value[~ok], "rx", label="failed")
        ax.set_xlabel(x)
        ax.set_ylabel(metric)
        ax.legend()
    else:
        ys = np.asarray(result[f"axis:{y}"], dtype=float)
        ys = ys.reshape(ys.shape[0], -1)[:, 0]
        ux, uy = np.unique(xs), np.unique(ys)
        img = np.full((len(uy), len(ux)), np.nan)
        fail = np.zeros_like(img, dtype=bool)
        for xi, yi, v, k in zip(xs, ys, value, ok, strict=True):
            img[np.searchsorted(uy, yi), np.searchsorted(ux, xi)] = v
            fail[np.searchsorted(uy, yi), np.searchsorted(ux, xi)] = not k
        # cells on the grid's index positions, labelled with the values (grids may be uneven)
        mesh = ax.pcolormesh(np.arange(len(ux)), np.arange(len(uy)), img, shading="nearest",
                             cmap="viridis")
        fig.colorbar(mesh, ax=ax, label=metric)
        ax.set_xticks(np.arange(len(ux)), [f"{v:g}" for v in ux])
        ax.set_yticks(np.arange(len(uy)), [f"{v:g}" for v in uy])
        fy, fx = np.nonzero(fail)
        ax.plot(fx, fy, "rx", ms=9, label="failed")
        if fail.any():
            ax.legend(loc="upper left", framealpha=0.8)
        ax.set_xlabel(x)
        ax.set_ylabel(y)
    ax.set_title(f"sweep: {metric}")
    return fig
