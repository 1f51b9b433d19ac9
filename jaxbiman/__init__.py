"""jaxbiman: a differentiable JAX simulator of biomimetic adaptive bimanual control.

Importing jaxbiman turns on float64 in JAX (``jax_enable_x64``); see the README for float32.
"""

import jax

jax.config.update("jax_enable_x64", True)

from ._tree import cast_floating  # noqa: E402
from .adaptation import AdaptiveLaw, AdaptiveState  # noqa: E402
from .control import Controller  # noqa: E402
from .disturbance import Push, Vibration  # noqa: E402
from .metrics import Summary, summarise  # noqa: E402
from .payload import Ball  # noqa: E402
from .puma560 import QN, QR, QS, QZ, puma560  # noqa: E402
from .robot import (  # noqa: E402
    Arm,
    ArmTerms,
    arm_terms,
    coriolis_matrix,
    fkine,
    forward_dynamics,
    friction_torque,
    gravity_torque,
    inverse_dynamics,
    jacobian,
    make_arm,
    mass_matrix,
)
from .scenarios import PAPER_SCENARIOS, Limits, Scenario, paper_scenario, validate  # noqa: E402
from .simulate import Log, evaluate, rollout  # noqa: E402
from .sweep import run_sweep  # noqa: E402
from .trajectory import MinimumJerk  # noqa: E402
from .tuning import tune  # noqa: E402

__version__ = "0.1.0"

__all__ = [
    "AdaptiveLaw",
    "AdaptiveState",
    "Ball",
    "Controller",
    "Limits",
    "Log",
    "MinimumJerk",
    "PAPER_SCENARIOS",
    "Push",
    "Scenario",
    "Summary",
    "Vibration",
    "cast_floating",
    "evaluate",
    "paper_scenario",
    "rollout",
    "run_sweep",
    "summarise",
    "tune",
    "validate",
    "Arm",
    "ArmTerms",
    "QN",
    "QR",
    "QS",
    "QZ",
    "arm_terms",
    "coriolis_matrix",
    "fkine",
    "forward_dynamics",
    "friction_torque",
    "gravity_torque",
    "inverse_dynamics",
    "jacobian",
    "make_arm",
    "mass_matrix",
    "puma560",
]
