"""jaxbiman: a differentiable JAX simulator of biomimetic adaptive bimanual control.

Importing jaxbiman changes no global state. The paper's reference numbers are float64: enable it
once, right after ``import jax`` and before any computation,
``jax.config.update("jax_enable_x64", True)`` (the CLI does). Without it, scenarios are built in
float32 and :func:`paper_scenario` warns once.

The modules live in folders that are the layers (``core``, ``arms``, ``models``, ``engine``,
``studies``, ``views``; docs/ARCHITECTURE.md); the ones a user reaches for are also here by
their short names (``jb.robot``, ``jb.simulate``, ``jb.metrics``, ``jb.tuning``, ...).
"""

from .arms.puma560 import QN, QR, QS, QZ, puma560
from .arms.registry import ARMS, ArmSpec, panda, ur5
from .arms.robot import (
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
from .arms.urdf import UrdfChain, load_urdf, urdf_chain
from .core.cache import use_compilation_cache
from .core.trees import cast_floating
from .core.version import __version__ as __version__
from .engine.scenarios import PAPER_SCENARIOS, Scenario, for_arm, paper_scenario, validate
from .engine.simulate import Log, evaluate, rollout
from .models.adaptation import AdaptiveLaw, AdaptiveState, Law
from .models.control import Controller
from .models.disturbance import (
    ArmDisturbance,
    ObjectDisturbance,
    Push,
    RandomPush,
    RandomVibration,
    Vibration,
)
from .models.failure import Limits
from .models.hardware import Actuators, Sensors
from .models.metrics import Summary, summarise
from .models.payload import Ball
from .models.trajectory import MinimumJerk, Redundancy
from .studies.boundaries import Boundary, boundary
from .studies.boundaries import sensitivity as boundary_sensitivity
from .studies.sweep import SweepResult, load_sweep, run_sweep, sample
from .studies.tuning import RobustObjective, tune, tune_robust

#: the modules by their short names, ``jb.robot`` for ``jaxbiman.arms.robot``: each is imported
#: on first use (so importing jaxbiman loads no plotting)
MODULES = {
    **{name: f"core.{name}" for name in ("algebra", "cache", "executables", "fields", "linalg",
                                          "progress", "randomness", "trees")},
    **{name: f"arms.{name}" for name in ("robot", "urdf")},
    **{name: f"models.{name}" for name in ("adaptation", "control", "disturbance", "dynamics",
                                            "failure", "hardware", "metrics", "payload",
                                            "trajectory")},
    **{name: f"engine.{name}" for name in ("arrays", "scenarios", "simulate", "step")},
    **{name: f"studies.{name}" for name in ("boundaries", "boundary_tuning", "cmaes", "readings",
                                             "reproduce", "results", "sweep", "tuning",
                                             "tuning_study")},
    **{name: f"views.{name}" for name in ("animation", "plots")},
}


def __getattr__(name):
    if name in MODULES:
        import importlib

        return importlib.import_module(f"{__name__}.{MODULES[name]}")
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__():
    return sorted([*globals(), *MODULES])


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
