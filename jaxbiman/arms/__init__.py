"""Arms: serial chains (from DH rows or a URDF), their kinematics and rigid-body dynamics, and
the registry of shipped arms (the paper's PUMA 560, a Panda, a UR5)."""

from .registry import ARMS, REFERENCE_PAYLOAD, ArmSpec, get, panda, ur5

__all__ = ["ARMS", "REFERENCE_PAYLOAD", "ArmSpec", "get", "panda", "ur5"]
