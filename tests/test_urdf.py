"""General chains (jaxbiman.arms.robot.make_chain, make_arm's conventions), URDF loading
(jaxbiman.arms.urdf) and the shipped arms (jaxbiman.arms), each checked by an independent route:

* Pinocchio (an optional extra; skipped without it) on the same URDF files: M(q), g(q),
  C(q, qd) qd and the tip pose at random states, to 1e-10;
* products of elementary transforms written here (modified DH, tools);
* the same chain read two ways (a table and its URDF text), and physical invariants (total
  mass, fixed links folded).
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxbiman as jb
from jaxbiman import fields, robot, trajectory, urdf

SHIPPED = {"panda": ("panda.urdf", "panda_link0", "panda_hand"),
           "ur5": ("ur5.urdf", "base_link", "tool0")}


def _rx(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[1, 0, 0, 0], [0, c, -s, 0], [0, s, c, 0], [0, 0, 0, 1.0]])


def _rz(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0, 0], [s, c, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1.0]])


def _tr(x, y, z):
    T = np.eye(4)
    T[:3, 3] = (x, y, z)
    return T


@pytest.fixture(scope="module")
def terms():
    return jax.jit(robot.arm_terms)


@pytest.fixture(scope="module")
def pin():
    return pytest.importorskip("pinocchio")


def _pin_model(pin, path, joints):
    model = pin.buildModelFromUrdf(str(path))
    lock = [model.getJointId(n) for n in model.names[1:] if n not in joints]
    if lock:  # the fingers: locked at 0, as jaxbiman folds them into the hand
        model = pin.buildReducedModel(model, lock, pin.neutral(model))
    assert tuple(model.names[1:]) == tuple(joints)
    return model


@pytest.mark.parametrize("name", sorted(SHIPPED))
def test_shipped_urdf_arms_equal_pinocchio(pin, terms, name):
    fname, root, tip = SHIPPED[name]
    chain = jb.urdf_chain(urdf.DATA / fname, root, tip)
    arm = chain.arm
    model = _pin_model(pin, urdf.DATA / fname, chain.joints)
    data = model.createData()
    frame = model.getFrameId(tip)
    rng = np.random.default_rng(11)
    for _ in range(5):
        q, qd = rng.uniform(-np.pi, np.pi, arm.n), rng.uniform(-2, 2, arm.n)
        t = terms(arm, jnp.asarray(q))
        M = np.array(pin.crba(model, data, q))
        M = np.triu(M) + np.triu(M, 1).T
        g = np.array(pin.computeGeneralizedGravity(model, data, q))
        h = np.array(pin.nonLinearEffects(model, data, q, qd)) - g
        pin.framesForwardKinematics(model, data, q)
        np.testing.assert_allclose(t.mass, M, atol=1e-10)
        np.testing.assert_allclose(t.gravity, g, atol=1e-10)
        np.testing.assert_allclose(t.velocity_product(jnp.asarray(qd)), h, atol=1e-10)
        np.testing.assert_allclose(t.pose, data.oMf[frame].homogeneous, atol=1e-10)


def test_shipped_arms_keep_the_urdf_limits_and_masses():
    panda = jb.panda()
    assert panda.n == 7 and jb.ur5().n == 6
    np.testing.assert_array_equal(panda.effort_limit, [87, 87, 87, 87, 12, 12, 12])
    np.testing.assert_allclose(panda.qlim[3], [-3.0718, -0.0698])
    np.testing.assert_allclose(panda.velocity_limit[-1], 2.61)
    # every link but the root carries its mass: link 7 holds link 8, the hand and both fingers
    masses = {"panda_link7": 0.735522, "panda_link8": 0.0, "panda_hand": 0.73,
              "panda_leftfinger": 0.015, "panda_rightfinger": 0.015}
    text = (urdf.DATA / "panda.urdf").read_text()
    for link, m in masses.items():
        assert (f'<link name="{link}"' in text) and (m == 0.0 or f'value="{m}"' in text)
    np.testing.assert_allclose(panda.mass[-1], sum(masses.values()), rtol=1e-12)


def _mdh_table():
    rng = np.random.default_rng(4)
    n = 6
    alpha = rng.uniform(-np.pi, np.pi, n)
    a = rng.uniform(-0.3, 0.3, n)
    d = rng.uniform(-0.3, 0.3, n)
    mass = rng.uniform(0.5, 3.0, n)
    com = rng.uniform(-0.1, 0.1, (n, 3))
    inertia = []
    for _ in range(n):
        A = rng.normal(size=(3, 3))
        inertia.append(0.01 * (A @ A.T) + 0.01 * np.eye(3))
    return dict(alpha=alpha, a=a, d=d, mass=mass, com=com, inertia=np.array(inertia))


def _mdh_urdf(t) -> str:
    """The modified-DH table as URDF text: joint i's origin is Rx(alpha_{i-1}) Tx(a_{i-1})
    Tz(d_i) (rpy = (alpha, 0, 0), xyz = (a, -sin(alpha) d, cos(alpha) d)); link i's frame is
    DH frame i, so its numbers go in as they are."""
    f = lambda x: repr(float(x))
    parts = ['<robot name="mdh"><link name="l0"/>']
    for i in range(len(t["mass"])):
        al, a, d = t["alpha"][i], t["a"][i], t["d"][i]
        I, c = t["inertia"][i], t["com"][i]
        parts.append(
            f'<link name="l{i + 1}"><inertial><origin xyz="{f(c[0])} {f(c[1])} {f(c[2])}"/>'
            f'<mass value="{f(t["mass"][i])}"/><inertia ixx="{f(I[0, 0])}" ixy="{f(I[0, 1])}" '
            f'ixz="{f(I[0, 2])}" iyy="{f(I[1, 1])}" iyz="{f(I[1, 2])}" izz="{f(I[2, 2])}"/>'
            f'</inertial></link>'
            f'<joint name="j{i + 1}" type="revolute"><parent link="l{i}"/>'
            f'<child link="l{i + 1}"/><origin rpy="{f(al)} 0 0" '
            f'xyz="{f(a)} {f(-np.sin(al) * d)} {f(np.cos(al) * d)}"/><axis xyz="0 0 1"/>'
            f'<limit lower="-3" upper="3" effort="10" velocity="1"/></joint>')
    return "".join(parts) + "</robot>"


def test_modified_dh_equals_its_transform_product_and_its_urdf(terms):
    t = _mdh_table()
    arm = jb.make_arm(**t, convention="modified")
    same = jb.load_urdf(_mdh_urdf(t))
    rng = np.random.default_rng(5)
    for _ in range(4):
        q, qd = rng.uniform(-np.pi, np.pi, 6), rng.uniform(-2, 2, 6)
        T = np.eye(4)
        for i in range(6):  # Craig: T_i = T_{i-1} Rx(alpha_{i-1}) Tx(a_{i-1}) Rz(q_i) Tz(d_i)
            T = T @ _rx(t["alpha"][i]) @ _tr(t["a"][i], 0, 0) @ _rz(q[i]) @ _tr(0, 0, t["d"][i])
        np.testing.assert_allclose(jb.fkine(arm, q), T, atol=1e-13)
        a, b = terms(arm, jnp.asarray(q)), terms(same, jnp.asarray(q))
        np.testing.assert_allclose(a.mass, b.mass, atol=1e-12)
        np.testing.assert_allclose(a.gravity, b.gravity, atol=1e-12)
        np.testing.assert_allclose(a.velocity_product(jnp.asarray(qd)),
                                   b.velocity_product(jnp.asarray(qd)), atol=1e-12)


def test_modified_dh_equals_pinocchio(pin, terms, tmp_path):
    t = _mdh_table()
    arm = jb.make_arm(**t, convention="modified")
    path = tmp_path / "mdh.urdf"
    path.write_text(_mdh_urdf(t))
    model = _pin_model(pin, path, [f"j{i + 1}" for i in range(6)])
    data = model.createData()
    q = np.random.default_rng(6).uniform(-np.pi, np.pi, 6)
    M = np.array(pin.crba(model, data, q))
    np.testing.assert_allclose(terms(arm, jnp.asarray(q)).mass, np.triu(M) + np.triu(M, 1).T,
                               atol=1e-10)


def test_a_tool_moves_the_end_effector_and_not_the_dynamics(terms):
    puma = jb.puma560()
    tool = _tr(0.01, -0.02, 0.15) @ _rz(0.3) @ _rx(-0.7)
    kw = dict(d=[0.6718, 0.0, 0.15005, 0.4318, 0.0, 0.0], a=[0.0, 0.4318, 0.0203, 0.0, 0.0, 0.0],
              alpha=[np.pi / 2, 0.0, -np.pi / 2, np.pi / 2, -np.pi / 2, 0.0],
              mass=puma.mass, com=puma.com, inertia=puma.inertia,
              motor_inertia=puma.motor_inertia, gear_ratio=puma.gear_ratio)
    with_tool = jb.make_arm(**kw, tool=tool)
    q = jnp.asarray(np.random.default_rng(8).uniform(-np.pi, np.pi, 6))
    np.testing.assert_allclose(jb.fkine(with_tool, q), np.asarray(jb.fkine(puma, q)) @ tool,
                               atol=1e-14)
    np.testing.assert_allclose(terms(with_tool, q).mass, terms(puma, q).mass, atol=1e-13)
    np.testing.assert_allclose(terms(with_tool, q).gravity, terms(puma, q).gravity, atol=1e-13)


def _link(name, inertial=""):
    return f'<link name="{name}">{inertial}</link>'


def _inertial(x, m, ixx, iyy, izz):
    return (f'<inertial><origin xyz="{x} 0 0"/><mass value="{m}"/><inertia ixx="{ixx}" '
            f'iyy="{iyy}" izz="{izz}" ixy="0" ixz="0" iyz="0"/></inertial>')


_JOINTS = ('<joint name="j1" type="continuous"><parent link="b"/><child link="l1"/>'
           '<axis xyz="0 1 0"/></joint><joint name="j2" type="revolute"><parent link="l1"/>'
           '<child link="l2"/><origin xyz="0.2 0 0" rpy="0.1 0.2 0.3"/><axis xyz="1 0 0"/>'
           '<limit lower="-1" upper="1" effort="5" velocity="2"/></joint>')


def test_fixed_joints_fold_into_one_rigid_body(terms):
    """A link split in two halves joined by a fixed joint has the dynamics of the whole link:
    2 kg at x = 0.1 m with I = diag(0.01, 0.02, 0.03), or 1 kg at 0.05 m and 1 kg at 0.15 m,
    each with diag(0.005, 0.0075, 0.0125) (the parallel-axis terms make up the rest)."""
    l2 = _link("l2", _inertial(0.0, 1, 0.01, 0.01, 0.01))
    whole = ('<robot name="a">' + _link("b") + _link("l1", _inertial(0.1, 2, 0.01, 0.02, 0.03))
             + l2 + _JOINTS + '</robot>')
    split = ('<robot name="a">' + _link("b") + _link("l1", _inertial(0.05, 1, 0.005, 0.0075,
                                                                      0.0125))
             + _link("l1b", _inertial(0.0, 1, 0.005, 0.0075, 0.0125)) + l2 + _JOINTS
             + '<joint name="fix" type="fixed"><parent link="l1"/><child link="l1b"/>'
               '<origin xyz="0.15 0 0"/></joint></robot>')
    a, b = jb.urdf_chain(whole), jb.urdf_chain(split, "b", "l2")
    assert a.joints == b.joints == ("j1", "j2")
    assert float(a.arm.qlim[0, 1]) == np.inf and float(a.arm.effort_limit[1]) == 5.0
    q = jnp.asarray([0.4, -0.9])
    np.testing.assert_allclose(terms(b.arm, q).mass, terms(a.arm, q).mass, atol=1e-14)
    np.testing.assert_allclose(terms(b.arm, q).gravity, terms(a.arm, q).gravity, atol=1e-14)


@pytest.mark.parametrize("edit, match", [
    (('name="j2" type="revolute"', 'name="j2" type="prismatic"'), "j2.*prismatic"),
    (('<axis xyz="1 0 0"/>', '<axis xyz="1 0 0"/><mimic joint="j1"/>'), "j2.*mimics"),
    (('<child link="l2"/>', '<child link="l3"/>'), "unknown link 'l3'"),
    (('<axis xyz="1 0 0"/>', '<axis xyz="0 0 0"/>'), "j2.*axis must be non-zero"),
])
def test_unsupported_urdf_is_refused_by_name(edit, match):
    text = ('<robot name="a"><link name="b"/><link name="l1"/><link name="l2"/>'
            '<joint name="j1" type="revolute"><parent link="b"/><child link="l1"/>'
            '<axis xyz="0 0 1"/></joint><joint name="j2" type="revolute"><parent link="l1"/>'
            '<child link="l2"/><axis xyz="1 0 0"/></joint></robot>')
    with pytest.raises(ValueError, match=match):
        jb.urdf_chain(text.replace(*edit), "b", "l2")
    with pytest.raises(ValueError, match="tip link 'b' does not descend"):
        jb.urdf_chain(text, "l1", "b")


def test_a_rotation_that_is_not_one_is_refused():
    rot = np.stack([np.eye(3)] * 3)
    rot[1] = np.diag([1.0, 1.0, -1.0])  # a reflection
    with pytest.raises(ValueError, match=r"placement_rotation 1 \(P_1\)"):
        jb.make_chain(placement_rotation=rot, placement_translation=np.zeros((3, 3)),
                      mass=[1.0, 1.0], com=np.zeros((2, 3)), inertia=np.stack([np.eye(3)] * 2))


# --------------------------------------------------------------------------- bad descriptions:
# refused naming the file, the URDF link or joint and the allowed range

def _arm_urdf():
    return ('<robot name="a">' + _link("b") + _link("l1", _inertial(0.1, 2, 0.01, 0.02, 0.03))
            + _link("l2", _inertial(0.0, 1, 0.01, 0.01, 0.01)) + _JOINTS + '</robot>')


def test_malformed_xml_is_refused_naming_the_file_and_the_line(tmp_path):
    path = tmp_path / "broken.urdf"
    path.write_text('<robot name="a">\n<link name="b">\n</robot>')
    with pytest.raises(ValueError, match=r"broken\.urdf.*not well-formed XML.*line 3"):
        jb.load_urdf(path)
    with pytest.raises(ValueError, match=r"URDF text.*not well-formed XML.*line 1"):
        jb.load_urdf('<robot name="a"><link name="b"></robot>')


@pytest.mark.parametrize("edit, match", [
    (('<mass value="2"/>', '<mass value="-1"/>'), r"link 'l1'.*mass = -1 kg .*\[0, inf\)"),
    (('<mass value="2"/>', '<mass value="nan"/>'), r"link 'l1'.*mass = nan kg .*\[0, inf\)"),
    (('<mass value="2"/>', '<mass value="inf"/>'), r"link 'l1'.*mass = inf kg .*\[0, inf\)"),
    (('ixx="0.01" iyy="0.02"', 'ixx="-0.01" iyy="0.02"'),
     r"link 'l1'.*inertia .*symmetric positive semi-definite.*eigenvalues >= 0"),
    (('izz="0.03" ixy="0"', 'izz="0.03" ixy="0.05"'),
     r"link 'l1'.*inertia .*symmetric positive semi-definite"),
    (('izz="0.01" ixy="0" ixz="0" iyz="0"', 'izz="0.01" ixy="0" ixz="0" iyz="nan"'),
     r"link 'l2'.*inertia iyz.*finite"),
    (('<origin xyz="0.1 0 0"/>', '<origin xyz="0.1 0 inf"/>'),
     r"link 'l1'.*inertial origin xyz.*finite"),
    (('<origin xyz="0.2 0 0"', '<origin xyz="0.2 nan 0"'), r"joint 'j2'.*origin xyz.*finite"),
    (('rpy="0.1 0.2 0.3"', 'rpy="0.1 inf 0.3"'), r"joint 'j2'.*origin rpy.*finite"),
    (('<axis xyz="1 0 0"/>', '<axis xyz="1 nan 0"/>'), r"joint 'j2'.*axis.*finite"),
    (('effort="5"', 'effort="nan"'), r"joint 'j2'.*limit effort.*finite"),
    (('upper="1"', 'upper="inf"'), r"joint 'j2'.*limit upper.*finite"),
], ids=["negative mass", "nan mass", "inf mass", "negative moment", "indefinite inertia",
        "nan inertia", "inf inertial origin", "nan joint origin", "inf joint rpy", "nan axis",
        "nan effort", "inf upper limit"])
def test_bad_numbers_are_refused_naming_the_file_and_the_element(tmp_path, edit, match):
    text = _arm_urdf()
    assert text.count(edit[0]) == 1
    path = tmp_path / "arm.urdf"
    path.write_text(text.replace(*edit))
    with pytest.raises(ValueError, match=r"arm\.urdf.*" + match):
        jb.load_urdf(path, "b", "l2")


def test_principal_moments_that_no_rigid_body_has_are_warned_of(tmp_path):
    """A + B >= C for every permutation of the principal moments (each is the integral of a
    sum of two squared distances): a link that breaks it is warned of by name; the shipped
    arms do not."""
    import warnings

    path = tmp_path / "arm.urdf"
    path.write_text(_arm_urdf().replace('iyy="0.02" izz="0.03"', 'iyy="0.02" izz="0.05"'))
    with pytest.warns(UserWarning, match=r"arm\.urdf.*link 'l1'.*principal moments.*"
                                         r"A \+ B >= C"):
        jb.load_urdf(path, "b", "l2")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        jb.load_urdf(_arm_urdf(), "b", "l2")
        for fname, root, tip in SHIPPED.values():
            jb.load_urdf(urdf.DATA / fname, root, tip)


@pytest.fixture(scope="module")
def panda_reference():
    spec = jb.ARMS["panda"]
    arm = spec.build()
    q0 = jnp.asarray(spec.posture)
    T0 = jb.fkine(arm, q0)
    start = (T0[:3, 3], T0[:3, :3])

    @jax.jit
    def run(traj, redundancy, posture):
        def step(q, k):
            return trajectory.joint_reference_step(arm, jnp.eye(3), start, traj, 1e-3, q,
                                                   k * 1e-3, redundancy, posture)
        return jax.lax.scan(step, q0, jnp.arange(2400.0))[1]

    return arm, q0, T0, run


def _redundancy(gain):
    return jb.Redundancy(gain=jnp.asarray(gain), damping=jnp.asarray(0.0))


def test_redundant_joint_reference_tracks_the_path(panda_reference):
    """A 7-joint arm's joint reference (trajectory.Redundancy): fkine(q*) follows the planned
    hand path at any posture gain, and qd* is the rate of q*."""
    arm, q0, T0, run = panda_reference
    traj = jb.MinimumJerk()
    p_ref = jax.vmap(lambda s: trajectory.task_reference(traj, T0[:3, 3], s)[0])(
        jnp.arange(2400) * 1e-3)
    for gain in (0.0, 5.0):
        ref = run(traj, _redundancy(gain), q0)
        T = jax.vmap(lambda q: jb.fkine(arm, q))(ref.q)
        np.testing.assert_allclose(T[:, :3, 3], p_ref, atol=1e-9)
        np.testing.assert_allclose(T[:, :3, :3], jnp.broadcast_to(T0[:3, :3], T[:, :3, :3].shape),
                                   atol=1e-9)
        np.testing.assert_allclose(np.diff(ref.q, axis=0) / 1e-3,
                                   0.5 * (ref.qd[1:] + ref.qd[:-1]), atol=2e-4)


def test_null_space_term_pulls_the_joints_to_the_posture_and_not_the_hand(panda_reference):
    """With the hand held still, the self-motion moves q* towards another posture at rate
    ``gain`` (its null-space part decays like exp(-gain t)); with gain 0 nothing moves."""
    arm, q0, T0, run = panda_reference
    still = jb.MinimumJerk(displacement=jnp.zeros(3))
    posture = q0 + jnp.asarray([0.3, -0.2, 0.25, 0.1, -0.3, 0.2, 0.1])
    N0 = None
    for gain in (0.0, 5.0):
        ref = run(still, _redundancy(gain), posture)
        T = jax.vmap(lambda q: jb.fkine(arm, q))(ref.q)
        np.testing.assert_allclose(T, jnp.broadcast_to(T0, T.shape), atol=1e-9)
        if gain == 0.0:
            np.testing.assert_allclose(ref.q, jnp.broadcast_to(q0, ref.q.shape), atol=1e-12)
            continue
        J = jax.vmap(lambda q: jb.jacobian(arm, q))(ref.q)
        null_gap = jax.vmap(lambda J, q: (jnp.eye(7) - jnp.linalg.pinv(J) @ J) @ (posture - q))
        gap = np.linalg.norm(null_gap(J, ref.q), axis=-1)
        N0 = gap[0]
        assert gap[-1] < 1e-3 * N0 and gap[1000] < 0.02 * N0  # exp(-5 t): 7e-3 at t = 1 s
        assert np.linalg.norm(ref.q[-1] - q0) > 0.05  # the joints did move


# --------------------------------------------------------------------------- redundant arm:
# qdd* is the rate of qd*, and the self-motion stays out of the hand's motion at any damping

#: a posture away from the Panda's start, for the self-motion to pull towards, rad
POSTURE_OFFSET = [0.3, -0.2, 0.25, 0.1, -0.3, 0.2, 0.1]


@pytest.mark.parametrize("name", ["panda", "ur5"])
def test_jacobian_rate_from_the_jacobian_is_its_time_derivative(name):
    """``trajectory.jacobian_rate(J, qd)``, built from J alone, equals d/dt J(q + t qd) at t = 0
    (forward mode through ``robot.jacobian``), and Jdot qd is ``robot.jacobian_rate_times``."""
    spec = jb.ARMS[name]
    arm = spec.build()
    rng = np.random.default_rng(5)
    for _ in range(3):
        q = jnp.asarray(np.asarray(spec.posture) + rng.uniform(-0.5, 0.5, arm.n))
        qd = jnp.asarray(rng.uniform(-1.0, 1.0, arm.n))
        J, Jdot = jax.jvp(lambda q: jb.jacobian(arm, q), (q,), (qd,))
        rate = jnp.stack([jnp.stack(row) for row in trajectory.jacobian_rate(J, qd)])
        np.testing.assert_allclose(rate, Jdot, atol=1e-12)
        np.testing.assert_allclose(rate @ qd, robot.jacobian_rate_times(
            robot.link_frames(arm, q), qd), atol=1e-12)


@pytest.fixture(scope="module")
def panda_open_loop(panda_reference):
    """``run(redundancy, posture)``: the Panda's joint reference steps over the first 1.2 s of
    the path, each step started at the hand's own pose (no pose error, no Newton correction),
    so that q* moves at qd* alone: the curve along which qdd* must be the rate of qd*."""
    arm, q0, _, _ = panda_reference
    traj = jb.MinimumJerk()

    @jax.jit
    def run(redundancy, posture):
        def step(q, k):
            hand = robot.link_frames(arm, q)[-1]
            p_ref = trajectory.task_reference(traj, jnp.zeros(3), k * 1e-3)[0]
            start = (hand[:3, 3] - p_ref, hand[:3, :3])
            return trajectory.joint_reference_step(arm, jnp.eye(3), start, traj, 1e-3, q,
                                                   k * 1e-3, redundancy, posture)
        return jax.lax.scan(step, q0, jnp.arange(1200.0))[1]

    return run


@pytest.mark.parametrize("gain, damping", [(0.0, 0.0), (5.0, 0.0), (5.0, 0.1)])
def test_redundant_joint_acceleration_is_the_rate_of_the_joint_velocity(
        panda_reference, panda_open_loop, gain, damping):
    """qdd* is d/dt qd*(q*, t) with q* moving at qd*, eqs. (11)-(12), the rates of J# and of
    the null-space term included: the central differences of the qd* series equal qdd* to
    O(dt^2) while the hand moves and the self-motion pulls towards another posture, undamped
    and damped; undamped, also along the step's own reference (which then moves at qd*)."""
    arm, q0, T0, run = panda_reference
    redundancy = jb.Redundancy(gain=jnp.asarray(gain), damping=jnp.asarray(damping))
    posture = q0 + jnp.asarray(POSTURE_OFFSET) if gain else q0
    refs = [panda_open_loop(redundancy, posture)]
    if damping == 0.0:
        refs.append(run(jb.MinimumJerk(), redundancy, posture))
    for ref in refs:
        rate = (ref.qd[2:] - ref.qd[:-2]) / 2e-3
        t = np.arange(1, ref.qd.shape[0] - 1) * 1e-3
        smooth = np.abs(t - 2.4) > 0.01  # the path's jerk jumps at T/2, where it turns back
        np.testing.assert_allclose(rate[smooth], ref.qdd[1:-1][smooth], rtol=0, atol=2e-5)
        assert float(jnp.max(jnp.abs(ref.qdd))) > 0.3  # the accelerations are not all small


def test_damped_self_motion_does_not_move_the_hand(panda_reference):
    """With damping > 0 the posture term's projector is exact (J N = 0): with the hand held
    still, J(q*) qd* = 0 while the joints move towards another posture, and fkine(q*) holds."""
    arm, q0, T0, run = panda_reference
    still = jb.MinimumJerk(displacement=jnp.zeros(3))
    ref = run(still, jb.Redundancy(gain=jnp.asarray(5.0), damping=jnp.asarray(0.1)),
              q0 + jnp.asarray(POSTURE_OFFSET))
    J = jax.vmap(lambda q: jb.jacobian(arm, q))(ref.q)
    hand = jnp.einsum("kij,kj->ki", J, ref.qd)  # hand twist (6,) of the posture term, each step
    assert float(jnp.max(jnp.abs(hand))) < 1e-8
    assert float(jnp.max(jnp.abs(ref.qd))) > 0.5 and float(jnp.linalg.norm(ref.q[-1] - q0)) > 0.05
    T = jax.vmap(lambda q: jb.fkine(arm, q))(ref.q)
    np.testing.assert_allclose(T, jnp.broadcast_to(T0, T.shape), atol=1e-9)


def test_the_paper_on_other_arms_maps_joints_by_role():
    sc = jb.paper_scenario("hybrid_external", arm="panda", n_steps=10)
    assert sc.arm.n == 7 and sc.q0.shape == (2, 7)
    np.testing.assert_array_equal(sc.controller.margin, [5, 10, 10, 20, 1, 1, 1])
    np.testing.assert_array_equal(sc.controller.joint.mask, [1, 1, 1, 0, 0, 0, 0])
    np.testing.assert_array_equal(sc.push.joint_mask, [1, 1, 1, 0, 0, 0, 0])
    assert sc.push.elbow_frame == 3
    assert float(sc.push.amplitude) == pytest.approx(50.0 * 3.0 / 2.5)
    assert float(sc.vibration.amplitude) == pytest.approx(10.0 * 3.0 / 2.5)
    ur5 = jb.paper_scenario("task_space", arm="ur5", n_steps=10)
    assert float(ur5.vibration.amplitude) == pytest.approx(20.0)
    with pytest.raises(ValueError, match="arm must be one of"):
        jb.paper_scenario("task_space", arm="kuka")
    # a 5-joint arm cannot follow a 6-D hand pose: refused by name when the rollout is traced
    five = fields.take(jb.paper_scenario("task_space", n_steps=5), "n", range(5))
    five = dataclasses.replace(five, arm=jb.make_chain(
        placement_rotation=np.stack([np.eye(3)] * 6),
        placement_translation=np.tile([0.0, 0.0, 0.1], (6, 1)), mass=np.ones(5),
        com=np.zeros((5, 3)), inertia=np.stack([np.eye(3)] * 5)))
    with pytest.raises(ValueError, match="at least 6 joints"):
        jb.rollout(five)


def test_both_engines_run_two_pandas_alike():
    """The 7-joint pair through both engines (redundant joint reference, the proximal-joint law
    on joints 1-3, the push at the elbow frame 3): every log field equal to 1e-9."""
    sc = jb.paper_scenario("hybrid_external", arm="panda", n_steps=40,
                           push__point="elbow", push__frequency=5.0)
    logs = {eng: jax.jit(lambda s, eng=eng: jb.rollout(s, engine=eng))(sc)
            for eng in ("fast", "reference")}
    for field in logs["reference"]._fields:
        np.testing.assert_allclose(np.asarray(getattr(logs["fast"], field), float),
                                   np.asarray(getattr(logs["reference"], field), float),
                                   rtol=1e-9, atol=1e-12, err_msg=field)
    assert bool(logs["reference"].alive[-1])
    assert float(jnp.max(jnp.abs(logs["reference"].joint_force[:, :, :3]))) > 0
    assert float(jnp.max(jnp.abs(logs["reference"].joint_force[:, :, 3:]))) == 0


@pytest.mark.parametrize("name", ["panda", "ur5"])
def test_inverse_kinematics_reaches_the_pose_nearest_the_nominal_posture(name):
    spec = jb.ARMS[name]
    arm = spec.build()
    ik = jax.jit(lambda T, q: robot.inverse_kinematics(arm, T, q))
    rng = np.random.default_rng(3)
    for _ in range(3):
        target = spec.posture + rng.uniform(-0.3, 0.3, arm.n)
        T = jb.fkine(arm, target)
        q = ik(T, jnp.asarray(spec.posture))
        np.testing.assert_allclose(jb.fkine(arm, q), T, atol=1e-10)
        if arm.n == 6:  # one solution on this branch: the target itself
            np.testing.assert_allclose(q, target, atol=1e-8)
        else:  # redundant: the least-distance solution is nearer the nominal posture
            assert np.linalg.norm(q - spec.posture) < np.linalg.norm(target - spec.posture)
    sc = jb.for_arm(jb.paper_scenario("task_space", n_steps=5), name,
                    hand_position=[0.35, 0.05, 0.45])
    np.testing.assert_allclose(jb.fkine(arm, sc.q0[1])[:3, 3], [0.35, 0.05, 0.45], atol=1e-10)
    with pytest.raises(ValueError, match="out of the .* reach"):
        jb.for_arm(jb.paper_scenario("task_space", n_steps=5), name, hand_position=[3.0, 0, 0])


def _facing_pumas(n_steps=40):
    """A PUMA 560 and a PUMA 560 with friction facing each other across the ball: the right
    base turned by pi and moved ahead of the left hand, its posture from inverse kinematics so
    that the right hand starts p* from the left along +y."""
    from jaxbiman import scenarios

    sc = jb.paper_scenario("hybrid_external", n_steps=n_steps, push__point="elbow")
    left = np.asarray(jb.fkine(sc.arm, sc.q0[0]))
    offset = np.array([2 * left[0, 3], 0.0, 0.0])  # right base at (2 x_L, p*, 0)
    right_arm = jb.puma560(friction=True)
    target = left.copy()  # the right hand's pose in its own (turned) base frame
    target[:3, 3] = [left[0, 3], -left[1, 3], left[2, 3]]
    target[:3, :3] = np.diag([-1.0, -1.0, 1.0]) @ left[:3, :3]
    q_right = robot.inverse_kinematics(right_arm, target, sc.q0[1])
    sc = sc.replace(right_arm=right_arm, base_yaw=jnp.array([0.0, np.pi]),
                    right_base_offset=jnp.asarray(offset),
                    q0=jnp.stack([sc.q0[0], q_right]))
    return sc, scenarios.arm_pair(sc), right_arm, q_right, target


def test_facing_arms_of_two_models_run_alike_in_both_engines():
    """Per-arm models (``right_arm``) and base poses (``base_yaw``, ``right_base_offset``):
    the yaw turns the right arm's whole chain in the world; the hands start p* apart along
    +y; both engines give the same log."""
    sc, pair, right_arm, q_right, target = _facing_pumas()
    np.testing.assert_allclose(jb.fkine(right_arm, q_right), target, atol=1e-10)
    Rz = np.diag([-1.0, -1.0, 1.0])  # Rz(pi)
    right = jax.tree_util.tree_map(lambda x: x[1], pair)
    np.testing.assert_allclose(np.asarray(jb.fkine(right, q_right))[:3, :3],
                               Rz @ np.asarray(target)[:3, :3], atol=1e-10)
    logs = {eng: jax.jit(lambda s, eng=eng: jb.rollout(s, engine=eng))(sc)
            for eng in ("fast", "reference")}
    ref = logs["reference"]
    np.testing.assert_allclose(ref.x[0, 1] - ref.x[0, 0], [0.0, 0.48, 0.0], atol=1e-10)
    for field in ref._fields:
        np.testing.assert_allclose(np.asarray(getattr(logs["fast"], field), float),
                                   np.asarray(getattr(ref, field), float),
                                   rtol=1e-9, atol=1e-12, err_msg=field)
    assert bool(ref.alive[-1])
    # the hand twist is the world-frame rate of the hand position (the yaw enters J)
    np.testing.assert_allclose(np.diff(ref.x[:, 1], axis=0) / 1e-3,
                               0.5 * (ref.xd[1:, 1, :3] + ref.xd[:-1, 1, :3]), atol=2e-3)
    again = jb.Scenario.from_dict(sc.to_dict())
    np.testing.assert_allclose(again.right_arm.coulomb, right_arm.coulomb)
    with pytest.raises(ValueError, match="right_arm must have as many joints"):
        sc.replace(right_arm=jb.panda())
