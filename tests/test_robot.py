"""Tests of :mod:`jaxbiman.arms.robot` and :mod:`jaxbiman.arms.puma560`.

The library builds M from link Jacobians, C from the Christoffel symbols of M and G from the
COM Jacobians. Every check here reaches the same quantities by an *independent* route:

* a Lagrangian derivation written in this file (its own DH kinematics as products of elementary
  transforms, kinetic energy from ``jax.jvp`` of COM positions and rotations, M as the Hessian
  of T in qd, G as the gradient of the potential, C from the Christoffel symbols of that M);
* a recursive Newton-Euler algorithm in plain numpy (Luh-Walker-Paul, link frames, as in
  Corke's ``rne``);
* physics (energy conservation, power balance, skew-symmetry of Mdot - 2C);
* numbers from Corke's Robotics Toolbox (published values and a stored reference file).
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from types import SimpleNamespace

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxbiman as jb

N = 6
# The PUMA 560's standard-DH rows (Corke's model), kept here so that the own derivation below
# does not read them back from the library's chain representation.
PUMA_DH = dict(d=[0.6718, 0.0, 0.15005, 0.4318, 0.0, 0.0], a=[0.0, 0.4318, 0.0203, 0.0, 0.0, 0.0],
               alpha=[np.pi / 2, 0.0, -np.pi / 2, np.pi / 2, -np.pi / 2, 0.0])
DATA = Path(__file__).parent / "data" / "rtb_puma560_reference.json"


def rel_err(a, b) -> float:
    """Frobenius-norm relative error of a against reference b."""
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    return float(np.linalg.norm(a - b) / max(np.linalg.norm(b), 1e-300))


# --------------------------------------------------------------------------- fixtures


@pytest.fixture(scope="module")
def arm():
    return jb.puma560()


@pytest.fixture(scope="module")
def arm_fric():
    return jb.puma560(friction=True)


@pytest.fixture(scope="module")
def states():
    """A few random (q, qd, qdd), fixed seed; q spans full turns, not only the joint limits."""
    rng = np.random.default_rng(12345)
    k = 6
    return SimpleNamespace(
        q=rng.uniform(-np.pi, np.pi, (k, N)),
        qd=rng.uniform(-2.0, 2.0, (k, N)),
        qdd=rng.uniform(-5.0, 5.0, (k, N)),
        tau=rng.uniform(-20.0, 20.0, (k, N)),
    )


@pytest.fixture(scope="module")
def lib():
    """The library's functions, jitted and batched over states (arm is broadcast)."""
    b1 = (None, 0)
    b2 = (None, 0, 0)
    b3 = (None, 0, 0, 0)
    return SimpleNamespace(
        M=jax.jit(jax.vmap(jb.mass_matrix, in_axes=b1)),
        G=jax.jit(jax.vmap(jb.gravity_torque, in_axes=b1)),
        C=jax.jit(jax.vmap(jb.coriolis_matrix, in_axes=b2)),
        fric=jax.jit(jax.vmap(jb.friction_torque, in_axes=b1)),
        ID=jax.jit(jax.vmap(jb.inverse_dynamics, in_axes=b3)),
        FD=jax.jit(jax.vmap(jb.forward_dynamics, in_axes=b3)),
        # single-state versions
        fkine=jax.jit(jb.fkine),
        jacobian=jax.jit(jb.jacobian),
        M1=jax.jit(jb.mass_matrix),
        C1=jax.jit(jb.coriolis_matrix),
        G1=jax.jit(jb.gravity_torque),
        ID1=jax.jit(jb.inverse_dynamics),
        FD1=jax.jit(jb.forward_dynamics),
        terms=jax.jit(jb.arm_terms),
        dM1=jax.jit(jax.jacfwd(jb.mass_matrix, argnums=1)),
        Mdot1=jax.jit(lambda arm, q, qd: jax.jvp(lambda x: jb.mass_matrix(arm, x), (q,), (qd,))[1]),
    )


# --------------------------------------------------------------------------- own derivation


def _mat(rows):
    return jnp.stack([jnp.stack([jnp.asarray(x, dtype=float) for x in r]) for r in rows])


def _rot_z(t):
    c, s = jnp.cos(t), jnp.sin(t)
    return _mat([[c, -s, 0, 0], [s, c, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]])


def _rot_x(t):
    c, s = jnp.cos(t), jnp.sin(t)
    return _mat([[1, 0, 0, 0], [0, c, -s, 0], [0, s, c, 0], [0, 0, 0, 1]])


def _trans(x, y, z):
    return _mat([[1, 0, 0, x], [0, 1, 0, y], [0, 0, 1, z], [0, 0, 0, 1]])


def own_link_poses(arm, q):
    """Poses of links 1..n: T_i = T_{i-1} Rz(q_i + offset_i) Tz(d_i) Tx(a_i) Rx(alpha_i)."""
    T = jnp.eye(4)
    out = []
    for i in range(N):
        T = (
            T
            @ _rot_z(q[i] + arm.offset[i])
            @ _trans(0.0, 0.0, PUMA_DH["d"][i])
            @ _trans(PUMA_DH["a"][i], 0.0, 0.0)
            @ _rot_x(PUMA_DH["alpha"][i])
        )
        out.append(T)
    return jnp.stack(out)


def own_coms_and_rotations(arm, q):
    T = own_link_poses(arm, q)
    R = T[:, :3, :3]
    pc = jnp.stack([R[i] @ arm.com[i] + T[i, :3, 3] for i in range(N)])
    return pc, R


def _vee(W):
    """Axial vector of a skew-symmetric 3x3 matrix (jnp or numpy in, same kind out)."""
    xp = np if isinstance(W, np.ndarray) else jnp
    return xp.stack([W[2, 1], W[0, 2], W[1, 0]])


def own_kinetic_energy(arm, q, qd):
    """T = sum 0.5 m |v_c|^2 + 0.5 w^T (R I R^T) w + 0.5 sum Jm G^2 qd^2 by differentiation."""
    (pc, R), (vc, Rdot) = jax.jvp(lambda x: own_coms_and_rotations(arm, x), (q,), (qd,))
    T = 0.0
    for i in range(N):
        w = _vee(Rdot[i] @ R[i].T)
        inertia_base = R[i] @ arm.inertia[i] @ R[i].T
        T = T + 0.5 * arm.mass[i] * vc[i] @ vc[i] + 0.5 * w @ inertia_base @ w
    return T + 0.5 * jnp.sum(arm.motor_inertia * arm.gear_ratio**2 * qd**2)


def own_potential(arm, q):
    pc, _ = own_coms_and_rotations(arm, q)
    return -jnp.sum(arm.mass * (pc @ arm.gravity))


def own_mass_matrix(arm, q):
    return jax.hessian(own_kinetic_energy, argnums=2)(arm, q, jnp.zeros(N))


def own_dmass(arm, q):
    """dM[i, j, k] = dM_ij / dq_k of the test's own mass matrix."""
    return jax.jacfwd(lambda x: own_mass_matrix(arm, x))(q)


def christoffel_loops(dM, qd):
    """C_ij = sum_k 0.5 (dM_ij/dq_k + dM_ik/dq_j - dM_jk/dq_i) qd_k, written as plain loops."""
    dM = np.asarray(dM)
    C = np.zeros((N, N))
    for i in range(N):
        for j in range(N):
            for k in range(N):
                C[i, j] += 0.5 * (dM[i, j, k] + dM[i, k, j] - dM[j, k, i]) * qd[k]
    return C


@pytest.fixture(scope="module")
def own():
    b1 = (None, 0)
    return SimpleNamespace(
        M=jax.jit(jax.vmap(own_mass_matrix, in_axes=b1)),
        dM=jax.jit(jax.vmap(own_dmass, in_axes=b1)),
        G=jax.jit(jax.vmap(jax.grad(own_potential, argnums=1), in_axes=b1)),
    )


def rnea_numpy(arm, q, qd, qdd):
    """Recursive Newton-Euler in link frames (standard DH), plain numpy, armature included.

    Forward: angular velocity/acceleration and linear acceleration of every frame origin and
    centre of mass, expressed in the link's own frame, starting from a base acceleration of
    -gravity. Backward: force and moment that link i-1 exerts on link i (moment about the origin
    of frame i-1), projected on the joint axis.
    """
    p = {f.name: np.asarray(getattr(arm, f.name), np.float64) for f in dataclasses.fields(arm)}
    p.update({k: np.asarray(v, np.float64) for k, v in PUMA_DH.items()})  # the DH rows
    z0 = np.array([0.0, 0.0, 1.0])

    def rz(t):
        c, s = np.cos(t), np.sin(t)
        return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])

    def rx(t):
        c, s = np.cos(t), np.sin(t)
        return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])

    rots, pstar = [], []
    for i in range(N):
        th = q[i] + p["offset"][i]
        R = rz(th) @ rx(p["alpha"][i])  # frame i in frame i-1
        t = rz(th) @ np.array([p["a"][i], 0.0, p["d"][i]])  # o_i - o_{i-1} in frame i-1
        rots.append(R)
        pstar.append(R.T @ t)  # ... in frame i

    w, wd, vd = np.zeros(3), np.zeros(3), -p["gravity"]
    forces, moments = [], []
    for i in range(N):
        Rt = rots[i].T
        wd = Rt @ (wd + z0 * qdd[i] + np.cross(w, z0 * qd[i]))
        w = Rt @ (w + z0 * qd[i])
        vd = np.cross(wd, pstar[i]) + np.cross(w, np.cross(w, pstar[i])) + Rt @ vd
        r, inertia = p["com"][i], p["inertia"][i]
        vc = np.cross(wd, r) + np.cross(w, np.cross(w, r)) + vd
        forces.append(p["mass"][i] * vc)
        moments.append(inertia @ wd + np.cross(w, inertia @ w))

    tau = np.zeros(N)
    f, nn = np.zeros(3), np.zeros(3)
    for i in reversed(range(N)):
        Rn = np.eye(3) if i == N - 1 else rots[i + 1]
        r = p["com"][i]
        nn = Rn @ nn + np.cross(pstar[i], Rn @ f) + np.cross(pstar[i] + r, forces[i]) + moments[i]
        f = Rn @ f + forces[i]
        armature = p["motor_inertia"][i] * p["gear_ratio"][i] ** 2
        tau[i] = nn @ (rots[i].T @ z0) + armature * qdd[i]
    return tau


# --------------------------------------------------------------------------- 1. structure


def test_mass_matrix_symmetric_positive_definite(arm, lib):
    rng = np.random.default_rng(0)
    q = rng.uniform(-np.pi, np.pi, (50, N))
    M = np.asarray(lib.M(arm, q))
    assert M.shape == (50, N, N)
    np.testing.assert_allclose(M, np.swapaxes(M, 1, 2), rtol=0, atol=1e-13)
    eig = np.linalg.eigvalsh(M)
    assert eig.min() > 1e-3, eig.min()  # armature alone gives >= 0.19 kg m^2 on each joint
    # also PD without armature (the links alone)
    M0 = np.asarray(lib.M(jb.puma560(armature=False), q))
    assert np.linalg.eigvalsh(M0).min() > 0


@pytest.mark.parametrize("friction", [False, True])
def test_inverse_dynamics_is_m_qdd_plus_c_qd_plus_g(arm, arm_fric, lib, states, friction):
    a = arm_fric if friction else arm
    M, C, G = lib.M(a, states.q), lib.C(a, states.q, states.qd), lib.G(a, states.q)
    tau = np.asarray(lib.ID(a, states.q, states.qd, states.qdd))
    expect = np.einsum("kij,kj->ki", M, states.qdd) + np.einsum("kij,kj->ki", C, states.qd) + G
    if friction:
        expect = expect + lib.fric(a, states.qd)
    np.testing.assert_allclose(tau, expect, rtol=1e-12, atol=1e-11)


@pytest.mark.parametrize("friction", [False, True])
def test_forward_dynamics_inverts_inverse_dynamics(arm, arm_fric, lib, states, friction):
    a = arm_fric if friction else arm
    tau = lib.ID(a, states.q, states.qd, states.qdd)
    qdd = np.asarray(lib.FD(a, states.q, states.qd, tau))
    np.testing.assert_allclose(qdd, states.qdd, rtol=0, atol=1e-10)
    # and the other way round, from a torque
    qdd2 = lib.FD(a, states.q, states.qd, states.tau)
    np.testing.assert_allclose(
        np.asarray(lib.ID(a, states.q, states.qd, qdd2)), states.tau, rtol=0, atol=1e-10
    )


def test_arm_terms_consistent_with_separate_functions(arm, lib, states):
    for q, qd in zip(states.q[:3], states.qd[:3], strict=True):
        t = lib.terms(arm, q)
        np.testing.assert_allclose(t.pose, lib.fkine(arm, q), atol=1e-14)
        np.testing.assert_allclose(t.frames[-1], t.pose, atol=0)
        np.testing.assert_allclose(t.jacobian, lib.jacobian(arm, q), atol=1e-14)
        np.testing.assert_allclose(t.mass, lib.M1(arm, q), atol=1e-13)
        np.testing.assert_allclose(t.gravity, lib.G1(arm, q), atol=1e-12)
        np.testing.assert_allclose(t.coriolis(qd), lib.C1(arm, q, qd), atol=1e-13)
        # the hot path's analytic velocity product against the autodiff Christoffel C
        v = qd[::-1] * 0.7 - 0.1
        np.testing.assert_allclose(t.velocity_product(qd), lib.C1(arm, q, qd) @ qd, atol=1e-12)
        np.testing.assert_allclose(t.coriolis_times(qd, v), lib.C1(arm, q, qd) @ v, atol=1e-12)


# --------------------------------------------------------------------------- 2. second derivation


def test_own_kinematics_match_fkine(arm, lib, states):
    own_fk = jax.jit(lambda a, q: own_link_poses(a, q)[-1])
    for q in states.q[:3]:
        np.testing.assert_allclose(own_fk(arm, q), lib.fkine(arm, q), atol=1e-14)


def test_mass_matrix_is_hessian_of_kinetic_energy(arm, lib, own, states):
    M_own = np.asarray(own.M(arm, states.q))
    M_lib = np.asarray(lib.M(arm, states.q))
    for k in range(len(states.q)):
        assert rel_err(M_lib[k], M_own[k]) < 1e-12
    # T = 0.5 qd^T M qd at a nonzero velocity too (T really is quadratic in qd)
    q, qd = states.q[0], states.qd[0]
    T = float(own_kinetic_energy(arm, q, qd))
    assert T == pytest.approx(0.5 * qd @ M_lib[0] @ qd, rel=1e-12)


def test_gravity_is_gradient_of_potential(arm, lib, own, states):
    G_own = np.asarray(own.G(arm, states.q))
    G_lib = np.asarray(lib.G(arm, states.q))
    np.testing.assert_allclose(G_lib, G_own, rtol=1e-12, atol=1e-11)


def test_coriolis_from_christoffel_symbols_of_own_mass_matrix(arm, lib, own, states):
    dM = np.asarray(own.dM(arm, states.q))
    C_lib = np.asarray(lib.C(arm, states.q, states.qd))
    for k in range(len(states.q)):
        C_own = christoffel_loops(dM[k], states.qd[k])
        assert rel_err(C_lib[k], C_own) < 1e-11


def test_inverse_dynamics_matches_numpy_rnea(arm, lib, states):
    tau = np.asarray(lib.ID(arm, states.q, states.qd, states.qdd))
    for k in range(len(states.q)):
        ref = rnea_numpy(arm, states.q[k], states.qd[k], states.qdd[k])
        assert rel_err(tau[k], ref) < 1e-12, (tau[k], ref)
    # gravity alone, and a zero-gravity arm
    G = np.asarray(lib.G(arm, states.q))
    zeros = np.zeros(N)
    for k in range(len(states.q)):
        np.testing.assert_allclose(G[k], rnea_numpy(arm, states.q[k], zeros, zeros), atol=1e-11)
    arm0 = dataclasses.replace(arm, gravity=jnp.zeros(3))
    tau0 = np.asarray(lib.ID(arm0, states.q, states.qd, states.qdd))
    for k in range(len(states.q)):
        ref = rnea_numpy(arm0, states.q[k], states.qd[k], states.qdd[k])
        assert rel_err(tau0[k], ref) < 1e-12


# --------------------------------------------------------------------------- 3. identities


def test_mdot_minus_2c_is_skew_symmetric(arm, lib, states):
    for q, qd in zip(states.q, states.qd, strict=True):
        Mdot = lib.Mdot1(arm, q, qd)
        Nmat = np.asarray(Mdot - 2.0 * lib.C1(arm, q, qd))
        scale = np.linalg.norm(np.asarray(Mdot))
        assert np.linalg.norm(Nmat + Nmat.T) < 1e-13 * max(scale, 1.0)
        # and a random quadratic form vanishes
        x = np.random.default_rng(1).normal(size=N)
        assert abs(x @ Nmat @ x) < 1e-12 * max(scale, 1.0)


def test_jacobian_against_autodiff_of_fkine(arm, lib, states):
    dT_fn = jax.jit(jax.jacfwd(jb.fkine, argnums=1))
    for q in states.q:
        T = np.asarray(lib.fkine(arm, q))
        dT = np.asarray(dT_fn(arm, q))  # (4, 4, n)
        J = np.asarray(lib.jacobian(arm, q))
        assert J.shape == (6, N)
        Jv = dT[:3, 3, :]
        Jw = np.stack([_vee(dT[:3, :3, i] @ T[:3, :3].T) for i in range(N)], axis=1)
        np.testing.assert_allclose(J[:3], Jv, atol=1e-13)
        np.testing.assert_allclose(J[3:], Jw, atol=1e-13)


# --------------------------------------------------------------------------- 4./5. energy


@pytest.fixture(scope="module")
def rollout():
    """RK4 of forward_dynamics in lax.scan; also integrates the work of tau and of friction.

    Returns per step: kinetic energy 0.5 qd^T M qd, potential (the test's own V), work done by
    the applied torque, and energy dissipated by friction.
    """

    def run(arm, q0, qd0, amp, dt, steps):
        omega = jnp.array([3.0, 5.0, 7.0, 11.0, 13.0, 17.0])

        def tau_at(t):
            return amp * jnp.sin(omega * t)

        def f(t, x):
            q, qd, _, _ = x
            tau = tau_at(t)
            qdd = jb.forward_dynamics(arm, q, qd, tau)
            return (qd, qdd, qd @ tau, qd @ jb.friction_torque(arm, qd))

        def add(x, k, h):
            return jax.tree_util.tree_map(lambda a, b: a + h * b, x, k)

        def step(carry, _):
            t, x = carry
            k1 = f(t, x)
            k2 = f(t + dt / 2, add(x, k1, dt / 2))
            k3 = f(t + dt / 2, add(x, k2, dt / 2))
            k4 = f(t + dt, add(x, k3, dt))
            x = jax.tree_util.tree_map(
                lambda a, b1, b2, b3, b4: a + dt / 6 * (b1 + 2 * b2 + 2 * b3 + b4),
                x,
                k1,
                k2,
                k3,
                k4,
            )
            q, qd, work, diss = x
            kin = 0.5 * qd @ jb.mass_matrix(arm, q) @ qd
            return (t + dt, x), (kin, own_potential(arm, q), work, diss)

        x0 = (q0, qd0, jnp.zeros(()), jnp.zeros(()))
        kin0 = 0.5 * qd0 @ jb.mass_matrix(arm, q0) @ qd0
        _, (kin, pot, work, diss) = jax.lax.scan(step, (0.0, x0), None, length=steps)
        return (
            jnp.concatenate([kin0[None], kin]),
            jnp.concatenate([own_potential(arm, q0)[None], pot]),
            jnp.concatenate([jnp.zeros(1), work]),
            jnp.concatenate([jnp.zeros(1), diss]),
        )

    return jax.jit(run, static_argnames=("dt", "steps"))


@pytest.fixture(scope="module")
def initial_state():
    rng = np.random.default_rng(2024)
    return rng.uniform(-np.pi, np.pi, N), rng.uniform(-1.0, 1.0, N)


def test_energy_conserved_free_motion_no_gravity(arm, rollout, initial_state):
    arm0 = dataclasses.replace(arm, gravity=jnp.zeros(3))
    q0, qd0 = initial_state
    kin, _, _, _ = map(np.asarray, rollout(arm0, q0, qd0, jnp.zeros(N), dt=1e-4, steps=3000))
    assert kin[0] > 0.1
    drift = np.max(np.abs(kin - kin[0])) / kin[0]
    assert drift < 1e-9, drift  # observed ~4e-15; the brief asked for < 1e-6


def test_energy_conserved_with_gravity(arm, rollout, initial_state):
    q0, qd0 = initial_state
    kin, pot, _, _ = map(np.asarray, rollout(arm, q0, qd0, jnp.zeros(N), dt=1e-4, steps=3000))
    energy = kin + pot
    # relative to the energy exchanged between T and V (far stricter than relative to |E|)
    exchanged = np.ptp(kin)
    assert exchanged > 0.5  # the arm really falls
    drift = np.max(np.abs(energy - energy[0]))
    assert drift < 1e-9 * exchanged, (drift, exchanged)  # observed ~1e-13


@pytest.mark.parametrize("friction", [False, True])
def test_power_balance_along_forced_rollout(arm, arm_fric, rollout, initial_state, friction):
    """E(t) - E(0) = int qd.tau dt - int qd.friction dt, with a time-varying torque."""
    a = arm_fric if friction else arm
    q0, qd0 = initial_state
    amp = jnp.array([20.0, 30.0, 10.0, 1.0, 1.0, 0.5])
    kin, pot, work, diss = map(np.asarray, rollout(a, q0, qd0, amp, dt=1e-4, steps=3000))
    energy = kin + pot
    balance = energy - energy[0] - (work - diss)
    scale = max(np.ptp(energy), np.ptp(work))
    assert scale > 1.0
    assert np.max(np.abs(balance)) < 1e-8 * scale, np.max(np.abs(balance))  # seen <= 1e-10
    if friction:
        assert diss[-1] > 0.1 and np.all(np.diff(diss) >= -1e-12)  # friction only dissipates
    else:
        np.testing.assert_allclose(diss, 0.0, atol=0)


def test_power_balance_pointwise(arm, states):
    """dE/dt along (qd, qdd = FD(tau)) equals qd.tau, E = 0.5 qd^T M qd + V (own V)."""

    @jax.jit
    def power(q, qd, tau):
        def energy(q, qd):
            return 0.5 * qd @ jb.mass_matrix(arm, q) @ qd + own_potential(arm, q)

        qdd = jb.forward_dynamics(arm, q, qd, tau)
        return jax.jvp(energy, (q, qd), (qd, qdd))[1]

    for q, qd, tau in zip(states.q, states.qd, states.tau, strict=True):
        assert float(power(q, qd, tau)) == pytest.approx(float(qd @ tau), rel=1e-11, abs=1e-10)


def test_friction_opposes_motion_and_matches_toolbox_model(arm_fric):
    rng = np.random.default_rng(3)
    qd = rng.uniform(-2.0, 2.0, (20, N))
    qd = np.where(np.abs(qd) < 0.2, 0.2 * np.sign(qd), qd)  # well outside the smoothing band
    f = np.asarray(jax.vmap(jb.friction_torque, in_axes=(None, 0))(arm_fric, qd))
    assert np.all(f * qd > 0)
    G = np.asarray(arm_fric.gear_ratio)
    B = np.asarray(arm_fric.viscous)
    tc = np.asarray(arm_fric.coulomb)
    expect = G**2 * B * qd + np.abs(G) * np.where(qd > 0, tc[:, 0], tc[:, 1])
    np.testing.assert_allclose(f, expect, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(jb.friction_torque(arm_fric, np.zeros(N)), 0.0, atol=0)


# --------------------------------------------------------------------------- 6. float32


def test_float32_agrees_with_float64_and_stays_float32(arm_fric, states):
    a64 = arm_fric
    a32 = jax.tree_util.tree_map(lambda x: jnp.asarray(x).astype(jnp.float32), a64)
    assert all(x.dtype == jnp.float32 for x in jax.tree_util.tree_leaves(a32))

    @jax.jit
    def everything(a, q, qd, qdd):
        out = {
            "fkine": jb.fkine(a, q),
            "jacobian": jb.jacobian(a, q),
            "M": jb.mass_matrix(a, q),
            "C": jb.coriolis_matrix(a, q, qd),
            "G": jb.gravity_torque(a, q),
            "friction": jb.friction_torque(a, qd),
            "ID": jb.inverse_dynamics(a, q, qd, qdd),
        }
        out["FD"] = jb.forward_dynamics(a, q, qd, out["ID"])
        terms = jb.arm_terms(a, q)
        out.update({f"terms.{k}": v for k, v in terms._asdict().items() if k != "links"})
        out.update({f"terms.links.{k}": v for k, v in terms.links._asdict().items()})
        out["terms.velocity_product"] = terms.velocity_product(qd)
        return out

    for q, qd, qdd in zip(states.q[:3], states.qd[:3], states.qdd[:3], strict=True):
        x32 = [jnp.asarray(x, jnp.float32) for x in (q, qd, qdd)]
        out32 = everything(a32, *x32)
        for name, v in out32.items():
            assert v.dtype == jnp.float32, (name, v.dtype)
        # float64 at the same (rounded) inputs; agreement to 1e-5 relative to the norm
        x64 = [np.asarray(x, np.float64) for x in x32]
        out64 = everything(a64, *x64)
        assert all(v.dtype == jnp.float64 for v in out64.values())
        for name in ("fkine", "jacobian", "M", "C", "G", "friction", "ID",
                     "terms.velocity_product"):
            err = rel_err(out32[name], out64[name])
            assert err < 1e-5, (name, err)
        assert rel_err(out32["FD"], x64[2]) < 1e-4


# --------------------------------------------------------------------------- 7. known values


def test_known_values_from_corke_toolbox(arm, lib):
    # Corke's Robotics Toolbox, Puma560: gravload(qn), fkine(qz).t, fkine(qn).t (4 d.p.)
    np.testing.assert_allclose(
        lib.G1(arm, jb.QN), [0, 31.6399, 6.0351, 0, 0.0283, 0], rtol=0, atol=5e-5
    )
    np.testing.assert_allclose(
        lib.fkine(arm, jb.QZ)[:3, 3], [0.4521, -0.15005, 1.1036], rtol=0, atol=5e-5
    )
    np.testing.assert_allclose(
        lib.fkine(arm, jb.QN)[:3, 3], [0.5963, -0.15005, 0.6574], rtol=0, atol=5e-5
    )
    # toolbox 1.5.0: fkine(qr).t = [0.0203, -0.15005, 1.53543], fkine(qs).t = [0.8636, -0.15005,
    # 0.65153]; z differs by 3e-5 m because jaxbiman rounds d1 = 26.45 in to 0.6718 m
    np.testing.assert_allclose(
        lib.fkine(arm, jb.QR)[:3, 3], [0.0203, -0.15005, 1.5354], rtol=0, atol=5e-5
    )
    np.testing.assert_allclose(
        lib.fkine(arm, jb.QS)[:3, 3], [0.8636, -0.15005, 0.6515], rtol=0, atol=5e-5
    )


def test_rne_matches_stored_toolbox_reference(arm, lib):
    ref = json.loads(DATA.read_text())
    assert ref["toolbox_version"]
    # the reference is for gravity pulling along -z, as in jaxbiman's default
    np.testing.assert_allclose(ref["gravity"], np.asarray(arm.gravity), atol=0)
    q, qd, qdd, tau = (np.asarray(ref[k], np.float64) for k in ("q", "qd", "qdd", "tau"))
    assert q.shape == qd.shape == qdd.shape == tau.shape == (5, N)
    for k in range(5):
        out = lib.ID1(arm, q[k], qd[k], qdd[k])
        assert rel_err(out, tau[k]) < 1e-8, (k, out, tau[k])


# --------------------------------------------------------------------------- 8. bad input


@pytest.mark.parametrize("shape", [(5,), (2, 6), (), (6, 1)])
@pytest.mark.parametrize(
    "fn",
    [
        lambda arm, q: jb.fkine(arm, q),
        lambda arm, q: jb.jacobian(arm, q),
        lambda arm, q: jb.mass_matrix(arm, q),
        lambda arm, q: jb.gravity_torque(arm, q),
        lambda arm, q: jb.arm_terms(arm, q),
        lambda arm, q: jb.inverse_dynamics(arm, q, np.zeros(N), np.zeros(N)),
        lambda arm, q: jb.forward_dynamics(arm, q, np.zeros(N), np.zeros(N)),
        lambda arm, q: jax.jit(jb.mass_matrix)(arm, q),
    ],
    ids=["fkine", "jacobian", "mass", "gravity", "arm_terms", "ID", "FD", "jit-mass"],
)
def test_wrong_shape_q_raises(arm, fn, shape):
    with pytest.raises(ValueError, match=r"'q'.*\(6,\)"):
        fn(arm, np.zeros(shape))


def test_wrong_shape_qd_names_qd(arm):
    with pytest.raises(ValueError, match=r"'qd'.*\(6,\)"):
        jb.coriolis_matrix(arm, np.zeros(N), np.zeros(5))
    with pytest.raises(ValueError, match=r"'qdd'.*\(6,\)"):
        jb.inverse_dynamics(arm, np.zeros(N), np.zeros(N), np.zeros(7))


def test_complex_or_bool_q_raises_type_error(arm):
    with pytest.raises(TypeError, match="'q'"):
        jb.fkine(arm, np.zeros(N, dtype=complex))
    with pytest.raises(TypeError, match="'q'"):
        jb.mass_matrix(arm, jnp.zeros(N, dtype=jnp.complex64))
    with pytest.raises(TypeError, match="'q'"):
        jb.fkine(arm, np.zeros(N, dtype=bool))


def test_integer_q_is_promoted(arm):
    np.testing.assert_allclose(jb.fkine(arm, np.zeros(N, dtype=int)), jb.fkine(arm, jb.QZ))


def _puma_kwargs(arm):
    keys = ["mass", "com", "inertia", "offset", "motor_inertia", "gear_ratio"]
    return {**{k: np.array(getattr(arm, k)) for k in keys},
            **{k: np.array(v) for k, v in PUMA_DH.items()}}


def test_make_arm_round_trip(arm):
    again = jb.make_arm(**_puma_kwargs(arm), qlim=np.asarray(arm.qlim))
    for x, y in zip(jax.tree_util.tree_leaves(again), jax.tree_util.tree_leaves(arm), strict=True):
        np.testing.assert_array_equal(x, y)


def test_make_arm_negative_mass_names_link_and_mass(arm):
    kw = _puma_kwargs(arm)
    kw["mass"][2] = -1.0
    with pytest.raises(ValueError) as err:
        jb.make_arm(**kw)
    assert "link 3" in str(err.value) and "mass" in str(err.value)


def test_make_arm_indefinite_inertia_names_link_and_inertia(arm):
    kw = _puma_kwargs(arm)
    # symmetric, eigenvalues 0.06, -0.04, 0.01
    kw["inertia"][1] = [[0.01, 0.05, 0.0], [0.05, 0.01, 0.0], [0.0, 0.0, 0.01]]
    with pytest.raises(ValueError) as err:
        jb.make_arm(**kw)
    assert "link 2" in str(err.value) and "inertia" in str(err.value)
    kw = _puma_kwargs(arm)
    kw["inertia"][4] = np.diag([1e-3, 1e-3, -1e-4])
    with pytest.raises(ValueError, match=r"inertia of link 5"):
        jb.make_arm(**kw)


def test_non_arm_and_batched_arm_rejected(arm):
    with pytest.raises(TypeError, match="'arm'"):
        jb.fkine({"mass": arm.mass}, np.zeros(N))
    two = jax.tree_util.tree_map(lambda x: jnp.stack([x, x]), arm)
    with pytest.raises(ValueError, match="vmap"):
        jb.mass_matrix(two, np.zeros(N))


# --------------------------------------------------------------------------- 9. jit / vmap / grad


def test_vmap_over_q_matches_loop(arm, lib, states):
    M = np.asarray(lib.M(arm, states.q))
    tau = np.asarray(lib.ID(arm, states.q, states.qd, states.qdd))
    T = np.asarray(jax.vmap(jb.fkine, in_axes=(None, 0))(arm, states.q))
    for k in range(len(states.q)):
        np.testing.assert_allclose(M[k], lib.M1(arm, states.q[k]), atol=1e-13)
        np.testing.assert_allclose(
            tau[k], lib.ID1(arm, states.q[k], states.qd[k], states.qdd[k]), atol=1e-11
        )
        np.testing.assert_allclose(T[k], lib.fkine(arm, states.q[k]), atol=1e-14)
    # the eager (un-jitted) path gives the same numbers
    np.testing.assert_allclose(M[0], jb.mass_matrix(arm, states.q[0]), atol=1e-13)


def test_vmap_over_arms(arm, lib, states):
    heavy = dataclasses.replace(arm, mass=arm.mass * 2.0)
    arms = jax.tree_util.tree_map(lambda x, y: jnp.stack([x, y]), arm, heavy)
    q = states.q[0]
    G = jax.jit(jax.vmap(jb.gravity_torque, in_axes=(0, None)))(arms, q)
    np.testing.assert_allclose(G[0], lib.G1(arm, q), atol=1e-12)
    np.testing.assert_allclose(G[1], 2.0 * G[0], rtol=1e-12, atol=1e-12)


def test_grad_wrt_link_mass_matches_finite_difference(arm, states):
    q, qd, qdd = states.q[1], states.qd[1], states.qdd[1]
    weights = np.random.default_rng(5).normal(size=N)

    @jax.jit
    def loss(mass):
        a = dataclasses.replace(arm, mass=mass)
        return weights @ jb.inverse_dynamics(a, q, qd, qdd)

    mass0 = np.asarray(arm.mass)
    g = np.asarray(jax.jit(jax.grad(loss))(mass0))
    h = 1e-4
    fd = np.array([(loss(mass0 + h * e) - loss(mass0 - h * e)) / (2 * h) for e in np.eye(N)])
    np.testing.assert_allclose(g, fd, rtol=1e-7, atol=1e-9)
    assert np.linalg.norm(g) > 0.1


def test_grad_wrt_q_matches_finite_difference(arm, states):
    q, qd, qdd = states.q[2], states.qd[2], states.qdd[2]
    weights = np.random.default_rng(6).normal(size=N)

    @jax.jit
    def loss(x):
        return weights @ jb.inverse_dynamics(arm, x, qd, qdd)

    g = np.asarray(jax.jit(jax.grad(loss))(q))
    h = 1e-6
    fd = np.array([(loss(q + h * e) - loss(q - h * e)) / (2 * h) for e in np.eye(N)])
    np.testing.assert_allclose(g, fd, rtol=1e-6, atol=1e-6)
