"""What the bench measures and how hard: sizes, repeats and the computed-torque job."""

from __future__ import annotations

import dataclasses

from .latency import PROGRAMS, QUICK_PROGRAMS

__all__ = ["Config", "QUICK", "FULL", "PIN_MISSING", "MUJOCO_MISSING", "CT_GAINS",
           "CT_DISPLACEMENT", "CT_DURATION", "CT_DT"]

#: what the Pinocchio rows say when the package is absent.
PIN_MISSING = "pinocchio not installed: pip install .[bench]"
#: what the MuJoCo rows say when the package is absent.
MUJOCO_MISSING = "mujoco not installed: pip install .[mujoco]"

#: the one-arm computed-torque job of section 5.
CT_GAINS = (100.0, 20.0)  # Kp 1/s^2, Kd 1/s (diagonal): critically damped at 10 rad/s
CT_DISPLACEMENT = (0.3, -0.2, 0.2, 0.1, 0.1, 0.1)  # rad, from QN
CT_DURATION = 4.8  # s
CT_DT = 1e-3  # s


@dataclasses.dataclass(frozen=True)
class Config:
    """Sizes and repeats of one bench run (:data:`QUICK` or :data:`FULL`)."""

    repeats: int  # timed repeats after one warm-up (fewer when one run is slow)
    budget_s: float  # stop repeating a measurement once its timed runs add up to this
    batch_sizes: tuple
    batch_steps: int  # horizon of the batched sweep, control steps
    grad_steps: int  # horizon of the gradient section
    dyn_batch: int
    dyn_scan: int  # calls per jitted scan in section 4
    pin_repeats: int
    reference_sizes: tuple = (1, 256, 1024)  # batch sizes of the reference engine
    multi_sizes: tuple = (1024, 4096)  # batch sizes on every core, float64 and float32
    grad_batch: int = 64  # batch of the batched gradient in section 3
    pin_steps: int = int(round(CT_DURATION / CT_DT))  # steps of the section-5 job
    arm_batch: int = 1024  # batch of section 7 (the shipped arms side by side)
    mujoco_batch: int = 1024  # batch of section 8 (MuJoCo side by side)
    mujoco_steps: int = 1000  # physics steps per rollout in section 8
    sections: tuple | None = None  # the sections this mode runs (None: all of them)
    rollout_fast: bool = True  # section 1 also times one fast-engine rollout
    batch_devices: bool = True  # section 2 also runs a batch on every core (a subprocess)
    batched_grad_engines: tuple = ("reference", "fast")  # section 3's batched gradients
    latency_programs: tuple = PROGRAMS  # section 9's programs (bench.latency)


#: a few minutes: one figure of each kind, no section that compiles the fast engine's gradient
#: or one program per arm (robust, arms, mujoco), and only the reference engine's compile
#: latency.
QUICK = Config(repeats=2, budget_s=5.0, batch_sizes=(256,), batch_steps=100,
                 grad_steps=500, dyn_batch=4096, dyn_scan=200, pin_repeats=2,
                 reference_sizes=(256,), multi_sizes=(256,), grad_batch=8, arm_batch=64,
                 mujoco_batch=64, mujoco_steps=200,
                 sections=("rollout", "batch", "gradient", "dynamics", "pinocchio", "compile"),
                 rollout_fast=False, batch_devices=False, batched_grad_engines=(),
                 latency_programs=QUICK_PROGRAMS)
FULL = Config(repeats=5, budget_s=20.0, batch_sizes=(1, 16, 256, 1024, 4096), batch_steps=200,
                grad_steps=4800, dyn_batch=4096, dyn_scan=1000, pin_repeats=5)

