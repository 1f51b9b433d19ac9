"""The MuJoCo side of the bench (jaxbiman.bench.mujoco_adapter): the MJCF text is the arms'
chain (checked by composing its bodies' transforms here, without MuJoCo), MuJoCo's M,
C qd + G and hand positions equal jaxbiman's where MuJoCo is installed (``pip install
.[mujoco]``; skipped without it), and the bench says how to install it when it is absent."""

from __future__ import annotations

import xml.etree.ElementTree as ET

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxbiman as jb
from jaxbiman import bench, robot
from jaxbiman.bench import mujoco_adapter
from jaxbiman.engine.scenarios import arm_pair, paper_scenario


def _rot(quat):
    """Rotation matrix of a unit quaternion (w, x, y, z)."""
    w, x, y, z = np.asarray(quat, float) / np.linalg.norm(quat)
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


def _numbers(text):
    return np.array([float(v) for v in text.split()])


def _scenarios():
    facing = paper_scenario("hybrid_external").replace(
        base_yaw=jnp.array([0.0, np.pi]), right_base_offset=jnp.array([0.1, 0.9, 0.0]),
        right_arm=jb.puma560(armature=False))
    return {"puma560": paper_scenario("hybrid_external"),
            "panda": paper_scenario("hybrid_external", arm="panda"),
            "facing_pumas": facing}


@pytest.mark.parametrize("name", ["puma560", "panda", "facing_pumas"])
def test_mjcf_bodies_compose_to_the_arms_forward_kinematics(name):
    """Walk each arm's nested bodies in the MJCF text, turning each hinge by q: the last body
    moved by P_n is the hand pose of jaxbiman's forward kinematics from that arm's base."""
    sc = _scenarios()[name]
    root = ET.fromstring(mujoco_adapter.mjcf(sc))
    pair = arm_pair(sc)
    rng = np.random.default_rng(3)
    for k, prefix in enumerate(("left_", "right_")):
        arm = jax.tree_util.tree_map(lambda x, k=k: x[k], pair)
        body = root.find(f".//body[@name='{prefix}base']")
        joints = root.findall(f".//body[@name='{prefix}base']//joint")
        assert len(joints) == arm.n
        np.testing.assert_allclose([float(j.get("armature")) for j in joints],
                                   np.asarray(arm.armature), rtol=1e-15)
        q = rng.uniform(-np.pi, np.pi, arm.n)
        R, p = np.eye(3), _numbers(body.get("pos"))
        base = p.copy()
        for i in range(arm.n):
            body = body.find("body")
            R, p = R @ _rot(_numbers(body.get("quat"))), p + R @ _numbers(body.get("pos"))
            c, s = np.cos(q[i]), np.sin(q[i])
            R = R @ np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        hand_R = R @ np.asarray(arm.placement_rotation[-1])
        hand_p = p + R @ np.asarray(arm.placement_translation[-1])
        T = np.asarray(robot.fkine(arm, jnp.asarray(q)))
        np.testing.assert_allclose(hand_p - base, T[:3, 3], atol=1e-12)
        np.testing.assert_allclose(hand_R, T[:3, :3], atol=1e-12)


@pytest.mark.parametrize("name", ["puma560", "panda", "facing_pumas"])
def test_mujoco_dynamics_equal_jaxbiman(name):
    pytest.importorskip("mujoco")
    err = mujoco_adapter.check_mujoco_model(_scenarios()[name], samples=4, seed=1)
    for key, value in err.items():
        assert value < 1e-12, (key, value)


def test_mujoco_section_says_how_to_install(monkeypatch):
    monkeypatch.setattr(bench.sections, "import_mujoco", lambda: None)
    res = bench.sections.bench_mujoco(bench.QUICK, lambda _: None)
    assert res == {"error": "mujoco not installed: pip install .[mujoco]"}
    text = bench.format_table({"mode": "quick", "environment": bench.environment(),
                               "mujoco": res})
    assert "### 8. MuJoCo side by side: mujoco not installed: pip install .[mujoco]" in text
