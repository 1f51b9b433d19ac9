"""Object, trajectory, disturbance and adaptation models against independent expectations."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxbiman as jb
from jaxbiman import adaptation, disturbance, payload, trajectory
from jaxbiman.engine.scenarios import Scenario

U = jnp.array([0.0, 1.0, 0.0])


# --------------------------------------------------------------------------- object


def test_ball_at_natural_length_exerts_no_force_and_squeezed_ball_pushes_apart():
    ball = payload.Ball(mass=1.0, stiffness=1000.0, damping=10.0, natural_length=0.25)
    centre = jnp.array([0.5, 0.1, 0.6])
    rest = payload.BallState(centre, jnp.zeros(3))
    z = jnp.zeros(3)
    fl, fr, acc = payload.hand_forces(ball, rest, centre - 0.25 * U, centre + 0.25 * U, z, z, U)
    np.testing.assert_allclose(fl, 0, atol=1e-12)
    np.testing.assert_allclose(fr, 0, atol=1e-12)
    np.testing.assert_allclose(acc, 0, atol=1e-12)
    # hands 1 cm inside the rest length on each side: equal and opposite, outward, k * 0.01
    fl, fr, acc = payload.hand_forces(ball, rest, centre - 0.24 * U, centre + 0.24 * U, z, z, U)
    np.testing.assert_allclose(fl, -fr, atol=1e-12)
    np.testing.assert_allclose(fl, -10.0 * U, atol=1e-9)
    np.testing.assert_allclose(acc, 0, atol=1e-12)


def test_ball_matches_state_space_form_of_eq4():
    """eq. (4) with the input vector read as [X_L, X_R, Xd_L, Xd_R] (PAPER_NOTES 4), 1-D."""
    k, d, m, l = 800.0, 7.0, 0.7, 0.25
    ball = payload.Ball(mass=m, stiffness=k, damping=d, natural_length=l)
    rng = np.random.default_rng(0)
    for _ in range(5):
        xm, vm, xl, xr, vl, vr = rng.normal(size=6) * 0.1
        state = payload.BallState(jnp.array([0.0, xm, 0.0]), jnp.array([0.0, vm, 0.0]))
        _, _, acc = payload.hand_forces(ball, state, xl * U, xr * U, vl * U, vr * U, U)
        A = np.array([[0, 1], [-2 * k / m, -2 * d / m]])
        B = np.array([[0, 0, 0, 0], [k / m, k / m, d / m, d / m]])
        expected = A @ [xm, vm] + B @ [xl, xr, vl, vr]
        np.testing.assert_allclose(acc[1], expected[1], rtol=1e-12, atol=1e-12)
        # Newton's third law, eq. (2): the ball's momentum change balances the hand forces
        fl, fr, _ = payload.hand_forces(ball, state, xl * U, xr * U, vl * U, vr * U, U)
        np.testing.assert_allclose(-m * acc, fl + fr, atol=1e-12)


# --------------------------------------------------------------------------- trajectory


def test_minimum_jerk_endpoints():
    for s, want in ((0.0, (0.0, 0.0, 0.0)), (1.0, (1.0, 0.0, 0.0))):
        np.testing.assert_allclose(trajectory.minimum_jerk(jnp.asarray(s)), want, atol=1e-14)
    G, dG, ddG = trajectory.minimum_jerk(jnp.asarray(0.5))
    assert float(G) == pytest.approx(0.5)
    assert float(dG) == pytest.approx(1.875)  # peak speed 15/8 of the mean
    assert float(ddG) == pytest.approx(0.0, abs=1e-14)


@pytest.mark.parametrize("profile", trajectory.PROFILES)
def test_task_reference_derivatives_match_finite_differences(profile):
    traj = trajectory.MinimumJerk(duration=4.8, profile=profile)
    start = jnp.array([0.6, -0.15, 0.66])
    f = lambda t: trajectory.task_reference(traj, start, t)
    h = 1e-5
    for t in (0.3, 1.1, 2.0, 3.3, 4.5):
        p_plus, v_plus, _ = f(t + h)
        p_minus, v_minus, _ = f(t - h)
        _, v, a = f(t)
        np.testing.assert_allclose(v, (p_plus - p_minus) / (2 * h), atol=1e-8)
        np.testing.assert_allclose(a, (v_plus - v_minus) / (2 * h), atol=1e-6)


def test_profiles_endpoints():
    start = jnp.zeros(3)
    disp = jnp.array([0.0, -0.2, 0.0])
    out = trajectory.MinimumJerk(4.8, disp, "out_and_back")
    hold = trajectory.MinimumJerk(4.8, disp, "move_and_hold")
    full = trajectory.MinimumJerk(4.8, disp, "full_period")
    np.testing.assert_allclose(trajectory.task_reference(out, start, 2.4)[0], disp, atol=1e-14)
    np.testing.assert_allclose(trajectory.task_reference(out, start, 4.8)[0], 0, atol=1e-14)
    np.testing.assert_allclose(trajectory.task_reference(hold, start, 4.0)[0], disp, atol=1e-14)
    np.testing.assert_allclose(trajectory.task_reference(hold, start, 4.0)[1], 0, atol=1e-14)
    np.testing.assert_allclose(trajectory.task_reference(full, start, 4.8)[0], disp, atol=1e-14)
    np.testing.assert_allclose(trajectory.task_reference(full, start, 2.4)[0], disp / 2,
                               atol=1e-14)


@pytest.fixture(scope="module")
def joint_ref():
    arm = jb.puma560()
    traj = trajectory.MinimumJerk()
    ref = jax.jit(trajectory.joint_reference, static_argnums=(5,))(
        arm, jnp.eye(3), jnp.asarray(jb.QN), traj, 1e-3, 4800)
    return arm, traj, ref


def test_joint_reference_reproduces_task_reference_through_fkine(joint_ref):
    arm, traj, ref = joint_ref
    poses = jax.vmap(jb.fkine, in_axes=(None, 0))(arm, ref.q)
    start = poses[0, :3, 3]
    t = jnp.arange(4800) * 1e-3
    p, v, _ = jax.vmap(trajectory.task_reference, in_axes=(None, None, 0))(traj, start, t)
    assert float(jnp.max(jnp.abs(poses[:, :3, 3] - p))) < 1e-8
    # orientation is held, eq. (9)
    assert float(jnp.max(jnp.abs(poses[:, :3, :3] - poses[0, :3, :3]))) < 1e-8
    # qd* maps to the reference velocity, qdd* is the derivative of qd*
    J = jax.vmap(jb.jacobian, in_axes=(None, 0))(arm, ref.q)
    xd = jnp.einsum("tij,tj->ti", J, ref.qd)
    np.testing.assert_allclose(xd[:, :3], v, atol=1e-10)
    np.testing.assert_allclose(xd[:, 3:], 0, atol=1e-10)
    fd = (ref.qd[2:] - ref.qd[:-2]) / 2e-3
    smooth = np.abs(np.arange(1, 4799) - 2400) > 2  # jerk flips sign at the turn, t = T/2
    np.testing.assert_allclose(ref.qdd[1:-1][smooth], fd[smooth], atol=2e-4)
    np.testing.assert_allclose(ref.qdd[2400], 0, atol=1e-12)  # at rest at the turn


# --------------------------------------------------------------------------- disturbances


def test_internal_vibration_is_rectified():
    vib = disturbance.Vibration(amplitude=10.0, frequency=50.0)
    t = jnp.linspace(0, 0.1, 1001)
    fl, fr = jax.vmap(disturbance.internal_forces, in_axes=(None, 0, None))(vib, t, U)
    y = 10.0 * np.sin(2 * np.pi * 50.0 * np.asarray(t))
    assert np.all(np.asarray(fl[:, 1]) <= 0) and np.all(np.asarray(fr[:, 1]) >= 0)
    np.testing.assert_allclose(fl[:, 1] + fr[:, 1], y, atol=1e-12)  # halves add up to eq. (24)
    np.testing.assert_allclose(fl[:, 1], np.minimum(y, 0), atol=1e-12)
    np.testing.assert_allclose(fl[:, [0, 2]], 0)
    # mean push of a half-rectified sine is A / pi
    assert float(jnp.mean(fr[:-1, 1])) == pytest.approx(10.0 / np.pi, rel=1e-2)


def test_external_push_masks_distal_joints():
    push = disturbance.Push(amplitude=50.0, frequency=1.0)
    J = jb.jacobian(jb.puma560(), jb.QN)
    tau = disturbance.external_torque(push, 0.25, J)
    F = 50.0 * np.array([1, 1, 1, 0, 0, 0.0])
    np.testing.assert_allclose(tau[:2], (np.asarray(J).T @ F)[:2], rtol=1e-12)
    np.testing.assert_allclose(tau[2:], 0)


# --------------------------------------------------------------------------- adaptation


def _law(form, **kw):
    base = dict(q_force=jnp.full(6, 10.0), q_stiffness=jnp.full(6, 100.0),
                q_damping=jnp.full(6, 1.0), a=0.2, b=3.0, mask=jnp.ones(6), form=form)
    base.update(kw)
    return adaptation.AdaptiveLaw(**base)


@pytest.mark.parametrize("form,factor", [("per_step", 1 / 1.2), ("continuous", 1 / 1.0002)])
def test_zero_error_terms_decay_geometrically(form, factor):
    rng = np.random.default_rng(1)
    s = adaptation.AdaptiveState(jnp.asarray(rng.normal(size=6)),
                                 jnp.asarray(rng.normal(size=(6, 6))),
                                 jnp.asarray(rng.normal(size=(6, 6))))
    z = jnp.zeros(6)
    out = s
    for _ in range(10):
        out = adaptation.update(_law(form), out, z, z, z, 1e-3)
    for got, want in zip(out, s, strict=False):
        np.testing.assert_allclose(got, np.asarray(want) * factor**10, rtol=1e-12)


def test_update_satisfies_the_implicit_law_as_written():
    """delta X = Gamma (Q eps e^T - gamma X(t)), eqs. (17), (32), with the new X on the right."""
    rng = np.random.default_rng(2)
    e, ed = jnp.asarray(rng.normal(size=6)), jnp.asarray(rng.normal(size=6))
    eps = ed + 20 * e
    mask = jnp.array([1.0, 1.0, 0, 0, 0, 0])
    law = _law("per_step", mask=mask)
    s0 = adaptation.AdaptiveState(jnp.asarray(rng.normal(size=6)) * mask,
                                  jnp.asarray(rng.normal(size=(6, 6))) * mask[:, None],
                                  jnp.asarray(rng.normal(size=(6, 6))) * mask[:, None])
    s1 = adaptation.update(law, s0, e, ed, eps, 1e-3)
    gamma = 0.2 / (1 + 3 * float(jnp.sum(eps**2)))
    G = np.diag(np.asarray(mask))
    np.testing.assert_allclose(s1.force - s0.force, G @ (10 * eps - gamma * s1.force), atol=1e-10)
    np.testing.assert_allclose(s1.stiffness - s0.stiffness,
                               G @ (100 * np.outer(eps, e) - gamma * s1.stiffness), atol=1e-9)
    np.testing.assert_allclose(s1.damping - s0.damping,
                               G @ (np.outer(eps, ed) - gamma * s1.damping), atol=1e-10)
    assert np.all(np.asarray(s1.stiffness)[2:] == 0)  # masked rows never adapt


def test_element_wise_reading_of_eq20_keeps_k_and_d_diagonal():
    """product='diagonal' (PAPER_NOTES 7): the diagonal follows the same implicit law as the
    outer product's diagonal, and no off-diagonal entry ever appears."""
    rng = np.random.default_rng(3)
    outer, diagonal = _law("per_step"), _law("per_step", product="diagonal")
    s_o = s_d = adaptation.init(6)
    for _ in range(5):
        e, ed = jnp.asarray(rng.normal(size=6)), jnp.asarray(rng.normal(size=6))
        eps = ed + 20 * e
        s_o = adaptation.update(outer, s_o, e, ed, eps, 1e-3)
        s_d = adaptation.update(diagonal, s_d, e, ed, eps, 1e-3)
        for full, diag in ((s_o.stiffness, s_d.stiffness), (s_o.damping, s_d.damping)):
            np.testing.assert_allclose(np.diag(diag), np.diag(full), rtol=1e-12)
            assert np.all(np.asarray(diag)[~np.eye(6, dtype=bool)] == 0)
        np.testing.assert_allclose(s_d.force, s_o.force, rtol=1e-12)
    assert np.any(np.asarray(s_o.stiffness)[~np.eye(6, dtype=bool)] != 0)


def test_forgetting_factor_eq18():
    eps = jnp.array([0.1, 0.2, 0, 0, 0, 0])
    assert float(adaptation.forgetting(eps, 0.2, 3.0)) == pytest.approx(0.2 / (1 + 3 * 0.05))


def test_default_scenario_is_a_pytree_that_vmaps():
    """A scenario flattens to numeric leaves and back, and ``jax.vmap`` maps a model over a
    batch held in any of its leaves: here the vibration amplitude and the push frequency."""
    sc = Scenario()
    leaves, treedef = jax.tree_util.tree_flatten(sc)
    assert all(hasattr(x, "shape") or isinstance(x, float) for x in leaves)
    assert jax.tree_util.tree_unflatten(treedef, leaves) == sc
    assert sc.replace(vibration__amplitude=3.0).vibration.amplitude == 3.0

    def loads(s, t):  # the object's vibration force and the push's wrench at time t
        return (jnp.stack(disturbance.internal_forces(s.vibration, t, U)),
                disturbance.external_wrench(s.push, t))

    amps, freqs = jnp.array([1.0, 2.5, 7.0]), jnp.array([0.5, 1.0, 3.0])
    sc = sc.replace(push__amplitude=50.0)
    batch = sc.replace(vibration__amplitude=amps, push__frequency=freqs)
    axes = jax.tree_util.tree_map(lambda _: None, sc)
    axes = dataclasses.replace(axes, vibration=dataclasses.replace(axes.vibration, amplitude=0),
                               push=dataclasses.replace(axes.push, frequency=0))
    t = 0.123
    force, wrench = jax.vmap(loads, in_axes=(axes, None))(batch, t)
    assert force.shape[0] == 3 and wrench.shape[0] == 3
    for i in range(3):
        one = sc.replace(vibration__amplitude=float(amps[i]), push__frequency=float(freqs[i]))
        f1, w1 = loads(one, t)
        np.testing.assert_allclose(force[i], f1, rtol=1e-14)
        np.testing.assert_allclose(wrench[i], w1, rtol=1e-14)
    assert not np.allclose(force[0], force[1]) and not np.allclose(wrench[0], wrench[2])


def test_frame_helpers_agree_with_fkine_jacobian_and_autodiff():
    arm = jb.puma560()
    q, w = jnp.asarray(jb.QN) + 0.1, jnp.linspace(-1.0, 1.0, 6)
    frames = jb.robot.link_frames(arm, q)
    np.testing.assert_allclose(frames[-1], jb.fkine(arm, q), atol=1e-14)
    J = jb.robot.point_jacobian(frames, frames[-1, :3, 3], 6)
    np.testing.assert_allclose(J, jb.jacobian(arm, q), atol=1e-14)
    _, jdot_w = jax.jvp(lambda q: jb.jacobian(arm, q), (q,), (w,))  # Jdot along w
    np.testing.assert_allclose(jb.robot.jacobian_rate_times(frames, w), jdot_w @ w, atol=1e-12)
    elbow = jb.arm_terms(arm, q).point_jacobian(2)
    np.testing.assert_allclose(elbow[:3, :2], jax.jacfwd(
        lambda q: jb.robot.link_frames(arm, q)[2, :3, 3])(q)[:, :2], atol=1e-12)
    np.testing.assert_allclose(elbow[:, 2:], 0)
