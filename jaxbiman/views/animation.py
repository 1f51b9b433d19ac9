"""An animation of a rollout: both arms (links as lines through the joint origins), the ball and
the hands' paths in 3-D, for a GIF file or a notebook.

Built from public pieces only: the joint origins are :func:`jaxbiman.arms.robot.link_frames` of the
logged joint angles, each arm's base is its logged hand position less its forward kinematics at
the first row. Nothing is shown or saved unless asked (:func:`save_gif`).
"""

from __future__ import annotations

from pathlib import Path

import jax
import jax.numpy as jnp
import matplotlib.pyplot as plt
import numpy as np
from matplotlib import animation as mpl_animation

from ..arms import robot
from ..engine.scenarios import arm_pair
from ..models.metrics import FAILURE_NAMES

__all__ = ["joint_positions", "animate", "save_gif"]

_ARM_COLOURS = ("tab:blue", "tab:red")


def joint_positions(log, arms: robot.Arm, rows=None) -> np.ndarray:
    """World positions of each arm's base and joint origins, base to hand: (R, 2, n + 2, 3) m
    at the log rows ``rows`` (default all). ``arms``: both arms' models on a leading axis 2
    (``scenarios.arm_pair``; one unbatched Arm stands for twins). Each base is the logged hand
    position at row 0 less the hand's forward kinematics there (the bases do not move)."""
    q = np.asarray(log.q)
    rows = np.arange(q.shape[0]) if rows is None else np.asarray(rows)
    if np.ndim(arms.mass) == 1:
        arms = jax.tree_util.tree_map(lambda x: jnp.stack([x, x]), arms)
    frames = jax.vmap(jax.vmap(robot.link_frames))
    pair = jax.tree_util.tree_map(lambda x: jnp.broadcast_to(x, (len(rows),) + x.shape), arms)
    local = np.asarray(frames(pair, q[rows]))[..., :3, 3]  # (R, 2, n + 1, 3), base frames
    local = np.concatenate([np.zeros_like(local[..., :1, :]), local], axis=-2)  # the base
    hand0 = np.asarray(jax.vmap(robot.fkine)(arms, q[0]))[:, :3, 3]
    bases = np.asarray(log.x)[0] - hand0  # (2, 3)
    return local + bases[None, :, None, :]


def _rows(log, frames: int) -> np.ndarray:
    """``frames`` log rows spread over the live part of the run, plus a few frozen rows after
    a failure so that the end is seen."""
    alive = np.asarray(log.alive, bool)
    last = int(np.flatnonzero(alive)[-1]) if alive.any() else 0
    n = len(alive)
    end = min(n - 1, last + max(1, (last + 1) // max(frames, 1))) if last < n - 1 else last
    return np.unique(np.linspace(0, end, frames).round().astype(int))


def animate(log, scenario, *, frames: int = 40, interval_ms: int = 100, title: str = ""):
    """A ``matplotlib.animation.FuncAnimation`` of a rollout: ``log`` from
    :func:`jaxbiman.rollout` of ``scenario`` (its arm and ball radius are used), ``frames``
    rows spread over the run. Save it with :func:`save_gif`, or show it in a notebook with
    ``IPython.display.HTML(anim.to_jshtml())``."""
    if frames < 2:
        raise ValueError(f"animate: frames = {frames!r} is out of range: allowed int >= 2")
    rows = _rows(log, frames)
    joints = joint_positions(log, arm_pair(scenario), rows)  # (R, 2, n + 2, 3)
    ball = np.asarray(log.ball_position)[rows]
    x, x_ref = np.asarray(log.x), np.asarray(log.x_ref)
    t = np.asarray(log.t)[rows]
    failure = np.asarray(log.failure)
    fail_row = int(np.argmax(failure != 0)) if np.any(failure != 0) else None

    fig = plt.figure(figsize=(4.6, 4.0), constrained_layout=True)
    ax = fig.add_subplot(projection="3d")
    points = np.concatenate([joints.reshape(-1, 3), ball, x.reshape(-1, 3)])
    centre, span = points.mean(axis=0), float(np.max(np.ptp(points, axis=0))) / 2 + 0.05
    for k, set_lim in enumerate((ax.set_xlim, ax.set_ylim, ax.set_zlim)):
        set_lim(centre[k] - span, centre[k] + span)
    ax.set_xlabel("x (m)", fontsize=7)
    ax.set_ylabel("y (m)", fontsize=7)
    ax.set_zlabel("z (m)", fontsize=7)
    ax.tick_params(labelsize=6)
    ax.view_init(elev=20, azim=-60)
    for arm in range(2):  # the desired hand paths, dashed
        ax.plot(*x_ref[:, arm].T, "--", color=_ARM_COLOURS[arm], lw=0.8, alpha=0.6)
    links = [ax.plot([], [], [], "-o", color=c, lw=2.5, ms=3)[0] for c in _ARM_COLOURS]
    trails = [ax.plot([], [], [], "-", color=c, lw=1)[0] for c in _ARM_COLOURS]
    ball_dot = ax.plot([], [], [], "o", color="tab:green",
                       ms=max(4.0, 40 * float(np.asarray(scenario.ball.radius))))[0]
    label = ax.set_title("", fontsize=8)

    def draw(i):
        r = rows[i]
        for arm in range(2):
            links[arm].set_data_3d(*joints[i, arm].T)
            trails[arm].set_data_3d(*x[: r + 1, arm].T)
        ball_dot.set_data_3d([ball[i, 0]], [ball[i, 1]], [ball[i, 2]])
        status = ""
        if fail_row is not None and r >= fail_row:
            status = (f", {FAILURE_NAMES[int(failure[fail_row])]} at "
                      f"{float(np.asarray(log.t)[fail_row]):.3f} s")
        label.set_text(f"{title + ': ' if title else ''}t = {t[i]:.2f} s{status}")
        return [*links, *trails, ball_dot, label]

    anim = mpl_animation.FuncAnimation(fig, draw, frames=len(rows), interval=interval_ms,
                                       blit=False)
    _FIGURES[id(anim)] = fig
    return anim


_FIGURES: dict = {}  # animation id -> its figure, for save_gif to close


def save_gif(anim, path, *, fps: int = 10, dpi: int = 80) -> Path:
    """Write an animation from :func:`animate` as a GIF (matplotlib's Pillow writer; Pillow
    comes with matplotlib) and close its figure. Returns the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    anim.save(path, writer=mpl_animation.PillowWriter(fps=fps), dpi=dpi)
    fig = _FIGURES.pop(id(anim), None)
    if fig is not None:
        plt.close(fig)
    return path
