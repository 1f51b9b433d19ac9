"""jaxbiman: a differentiable JAX simulator of biomimetic adaptive bimanual control.

Importing jaxbiman changes no global state. The paper's reference numbers are float64: enable it
once, right after ``import jax`` and before any computation,
``jax.config.update("jax_enable_x64", True)`` (the CLI does). Without it, scenarios are built in
float32 and :func:`paper_scenario` warns once.
"""

from .adaptation import AdaptiveLaw, AdaptiveState, Law
from .arms import ARMS, ArmSpec, panda, ur5
from .boundaries import Boundary, boundary
from .boundaries import sensitivity as boundary_sensitivity
from .cache import use_compilation_cache
from .control import Controller
from .disturbance import (
    ArmDisturbance,
    ObjectDisturbance,
    Push,
    RandomPush,
    RandomVibration,
    Vibration,
)
from .failure import Limits
from .hardware import Actuators, Sensors
from .metrics import Summary, summarise
from .payload import Ball
from .puma560 import QN, QR, QS, QZ, puma560
from .robot import (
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
    make_chain,
    mass_matrix,
)
from .scenarios import PAPER_SCENARIOS, Scenario, for_arm, paper_scenario, validate
from .simulate import Log, evaluate, rollout
from .sweep import SweepResult, load_sweep, run_sweep, sample
from .trajectory import MinimumJerk, Redundancy
from .trees import cast_floating
from .tuning import RobustObjective, tune, tune_robust
from .urdf import UrdfChain, load_urdf, urdf_chain

__version__ = "0.1.0"

__all__ = [
    "ARMS",
    "use_compilation_cache",
    "ArmSpec",
    "for_arm",
    "load_urdf",
    "urdf_chain",
    "UrdfChain",
    "make_chain",
    "panda",
    "ur5",
    "Redundancy",
    "Actuators",
    "Sensors",
    "RandomPush",
    "RandomVibration",
    "AdaptiveLaw",
    "AdaptiveState",
    "Boundary",
    "boundary",
    "boundary_sensitivity",
    "Law",
    "ObjectDisturbance",
    "ArmDisturbance",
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
    "load_sweep",
    "sample",
    "RobustObjective",
    "tune_robust",
    "SweepResult",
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
