"""Pinocchio side by side: a Pinocchio model built from the same DH rows, its check against
jaxbiman, and the one-arm computed-torque job as a Python loop over Pinocchio (the way a user
would run it). Pinocchio is optional (``pip install .[bench]``)."""

from __future__ import annotations

from functools import partial

import jax
import numpy as np

from ..arms import robot
from ..arms.puma560 import puma560
from .config import CT_DT, CT_GAINS, PIN_MISSING

__all__ = ["import_pinocchio", "build_pinocchio_model", "check_pinocchio_model",
           "ct_job_pinocchio", "sym", "hot_path"]

def import_pinocchio():
    try:
        import pinocchio
    except ImportError:
        return None
    return pinocchio


def placement(pin, arm, i):
    """SE3 of the arm's fixed placement P_i (:class:`~jaxbiman.arms.robot.Arm`)."""
    return pin.SE3(np.asarray(arm.placement_rotation[i], np.float64),
                   np.asarray(arm.placement_translation[i], np.float64))


def build_pinocchio_model(arm=None):
    """A Pinocchio model of an :class:`~jaxbiman.arms.robot.Arm` (default: PUMA 560).

    Joint i is a revolute-z joint at frame i-1 (turned by the offset); frame i is the placement
    P_i after it, which places the body inertia (given about the COM in frame i) and the next
    joint (for a standard-DH arm, P_i = Tz(d_i) Tx(a_i) Rx(alpha_i)). Armature ``Jm G^2`` goes
    to ``model.armature``; friction is not modelled.

    Returns:
        ``(model, info)``; info says whether crba and aba include the armature (checked here) so
        callers can add it by hand where they do not.

    Raises:
        ImportError: with :data:`PIN_MISSING` when Pinocchio is absent.
    """
    pin = import_pinocchio()
    if pin is None:
        raise ImportError(PIN_MISSING)
    arm = puma560() if arm is None else arm
    offset = np.asarray(arm.offset, np.float64)
    mass, com, inertia = (np.asarray(getattr(arm, k), np.float64)
                          for k in ("mass", "com", "inertia"))
    model = pin.Model()
    model.name = "puma560_dh"
    parent, prev = 0, placement(pin, arm, 0)
    for i in range(arm.n):
        c, s = np.cos(offset[i]), np.sin(offset[i])
        rz = pin.SE3(np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]), np.zeros(3))
        jid = model.addJoint(parent, pin.JointModelRZ(), prev * rz, f"joint{i + 1}")
        link = placement(pin, arm, i + 1)
        model.appendBodyToJoint(jid, pin.Inertia(mass[i], com[i], inertia[i]), link)
        parent, prev = jid, link
    model.armature = np.asarray(arm.armature, np.float64)
    model.gravity = pin.Motion(np.asarray(arm.gravity, np.float64), np.zeros(3))

    # does Pinocchio put the armature on the diagonal of M (crba) and into aba?
    bare = model.copy()
    bare.armature = np.zeros(arm.n)
    data, data0 = model.createData(), bare.createData()
    q = np.linspace(-1.0, 1.0, arm.n)
    qd = np.linspace(0.5, -0.5, arm.n)
    tau = np.linspace(-2.0, 3.0, arm.n)
    dM = sym(pin.crba(model, data, q)) - sym(pin.crba(bare, data0, q))
    crba_ok = bool(np.allclose(dM, np.diag(model.armature), atol=1e-12))
    M = sym(pin.crba(bare, data0, q)) + np.diag(model.armature)
    nle = pin.rnea(bare, data0, q, qd, np.zeros(arm.n))
    aba_ok = bool(np.allclose(pin.aba(model, data, q, qd, tau),
                              np.linalg.solve(M, tau - nle), atol=1e-9))
    M_raw = np.array(pin.crba(model, data, q))
    info = {"crba_includes_armature": crba_ok, "aba_includes_armature": aba_ok,
            "crba_fills_lower_triangle": bool(np.allclose(M_raw, M_raw.T))}
    return model, info


def sym(M):
    """Symmetric matrix from the upper triangle (what crba is documented to fill)."""
    M = np.asarray(M)
    return np.triu(M) + np.triu(M, 1).T


def pin_mass(pin, model, data, q, info):
    M = sym(pin.crba(model, data, q))
    return M if info["crba_includes_armature"] else M + np.diag(model.armature)


def check_pinocchio_model(arm=None, samples: int = 8, seed: int = 0) -> dict:
    """Largest differences between Pinocchio and jaxbiman at random states (float64).

    Keys: fkine, mass (M), gravity (G), bias (C qd + G, from rnea with qdd = 0), coriolis
    (Pinocchio's computeCoriolisMatrix against jaxbiman's Christoffel C from autodiff of M),
    coriolis_times_qd (the same times qd), velocity_product and coriolis_times (Pinocchio's
    C qd and C v against the hot path's ``ArmTerms.velocity_product`` / ``coriolis_times``),
    forward (aba against forward_dynamics).
    """
    pin = import_pinocchio()
    arm = puma560() if arm is None else arm
    model, info = build_pinocchio_model(arm)
    data = model.createData()
    n = arm.n
    rng = np.random.default_rng(seed)
    err = dict.fromkeys(("fkine", "mass", "gravity", "bias", "coriolis", "coriolis_times_qd",
                         "velocity_product", "coriolis_times", "forward"), 0.0)
    jit = {k: jax.jit(partial(f, arm)) for k, f in (
        ("fkine", robot.fkine), ("mass", robot.mass_matrix), ("gravity", robot.gravity_torque),
        ("coriolis", robot.coriolis_matrix), ("forward", robot.forward_dynamics),
        ("terms", hot_path))}
    for _ in range(samples):
        q = rng.uniform(-np.pi, np.pi, n)
        qd = rng.uniform(-2.0, 2.0, n)
        tau = rng.uniform(-10.0, 10.0, n)
        pin.forwardKinematics(model, data, q)
        diffs = {
            "fkine": data.oMi[n].homogeneous - np.asarray(jit["fkine"](q)),
            "mass": pin_mass(pin, model, data, q, info) - np.asarray(jit["mass"](q)),
        }
        G_jax = np.asarray(jit["gravity"](q))
        C_jax = np.asarray(jit["coriolis"](q, qd))
        diffs["gravity"] = pin.computeGeneralizedGravity(model, data, q) - G_jax
        diffs["bias"] = pin.rnea(model, data, q, qd, np.zeros(n)) - (C_jax @ qd + G_jax)
        C_pin = np.array(pin.computeCoriolisMatrix(model, data, q, qd))
        diffs["coriolis"] = C_pin - C_jax
        diffs["coriolis_times_qd"] = C_pin @ qd - C_jax @ qd
        v = rng.uniform(-2.0, 2.0, n)
        h, cv = (np.asarray(x) for x in jit["terms"](q, qd, v))
        diffs["velocity_product"] = C_pin @ qd - h
        diffs["coriolis_times"] = C_pin @ v - cv
        fwd = np.asarray(jit["forward"](q, qd, tau))
        diffs["forward"] = (pin.aba(model, data, q, qd, tau) - fwd
                            if info["aba_includes_armature"] else np.zeros(n))
        for k, v in diffs.items():
            err[k] = max(err[k], float(np.max(np.abs(v))))
    return {"max_abs_diff": err, "samples": samples, **info}


def hot_path(arm, q, qd, v):
    """C(q, qd) qd and C(q, qd) v the simulator's way (analytic, from arm_terms)."""
    terms = robot.arm_terms(arm, q)
    return terms.velocity_product(qd), terms.coriolis_times(qd, v)


def ct_job_pinocchio(model, info, ref, dt=CT_DT, gains=CT_GAINS):
    """The same job as :func:`ct_job_jax` in a Python loop over Pinocchio (crba,
    computeCoriolisMatrix, computeGeneralizedGravity, aba). Returns numpy arrays like it."""
    pin = import_pinocchio()
    data = model.createData()
    kp, kd = gains
    q_ref, qd_ref, qdd_ref = ref
    q = np.array(q_ref[0], np.float64)
    qd = np.zeros_like(q)
    out = np.empty_like(q_ref)
    armature = None if info["crba_includes_armature"] else np.diag(model.armature)
    use_aba = info["aba_includes_armature"]
    for k in range(q_ref.shape[0]):
        out[k] = q
        M = sym(pin.crba(model, data, q))
        if armature is not None:
            M = M + armature
        C = pin.computeCoriolisMatrix(model, data, q, qd)
        G = pin.computeGeneralizedGravity(model, data, q)
        tau = M @ qdd_ref[k] + C @ qd_ref[k] + G - kp * (q - q_ref[k]) - kd * (qd - qd_ref[k])
        if use_aba:
            qdd = pin.aba(model, data, q, qd, tau)
        else:
            qdd = np.linalg.solve(M, tau - C @ qd - G)
        qd = qd + dt * qdd
        q = q + dt * qd
    return out, q, qd
