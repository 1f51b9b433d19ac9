"""jaxbiman: a differentiable JAX simulator of biomimetic adaptive bimanual control.

Importing jaxbiman turns on float64 in JAX (``jax_enable_x64``); see the README for float32.
"""

import jax

jax.config.update("jax_enable_x64", True)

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

__version__ = "0.1.0"

__all__ = [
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
