"""The engine: failure detection and freezing, validation, streaming metrics, substeps,
float32 and gradients. Short horizons; compiled functions are shared through jax.jit caches."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxbiman as jb
from jaxbiman import metrics, simulate
from jaxbiman.core.trees import cast_floating
from jaxbiman.engine.scenarios import paper_scenario

SHORT = 300  # control steps (0.3 s)


@pytest.fixture(scope="module")
def short_logs():
    """no_adaptation and task_space over 0.3 s: one compilation serves both."""
    out = {}
    for name in ("no_adaptation", "task_space"):
        sc = paper_scenario(name, n_steps=SHORT)
        out[name] = (sc, *simulate.rollout(sc, return_state=True))
    return out


def test_drop_is_detected_with_its_time_and_the_state_frozen(short_logs):
    sc, log, final = short_logs["no_adaptation"]
    s = metrics.to_json(metrics.summarise(log))
    assert s["failure"] == "dropped" and not s["completed"]
    d = np.asarray(log.hand_distance)
    # independent reading of the log: the first step whose hand distance reaches 2r is logged
    # one control step after the step that produced it
    first = int(np.argmax(d >= 2 * float(sc.ball.radius)))
    assert d[first - 1] < 0.5 <= d[first]
    assert s["failure_time_s"] == pytest.approx(float(log.t[first]), abs=1e-9)
    alive = np.asarray(log.alive)
    assert alive[:first].all() and not alive[first + 1:].any()
    # frozen: every row after the failure repeats the same state
    q = np.asarray(log.q)
    assert np.all(q[first + 1:] == q[first + 1])
    assert int(final.failure) == 1 and not bool(final.alive)


def test_task_space_adaptation_survives_the_same_start(short_logs):
    _, log, final = short_logs["task_space"]
    assert bool(final.alive) and np.asarray(log.alive).all()
    assert float(np.max(np.asarray(log.hand_distance))) < 0.5


def test_instability_is_detected_before_the_state_turns_non_finite():
    sc = paper_scenario("task_space", n_steps=200, ball__stiffness=1e8, ball__mass=1e-3)
    log, final = simulate.rollout(sc, return_state=True)
    assert int(final.failure) == 2
    assert np.all(np.isfinite(np.asarray(final.q)))
    t_fail = float(final.failure_time)
    assert 0 < t_fail < 0.2
    assert np.all(np.isfinite(np.asarray(log.tau)))


def test_bounds_trip_instability_at_the_first_step():
    sc = paper_scenario("task_space", n_steps=SHORT, limits__max_joint_speed=1e-9)
    s = metrics.to_json(simulate.evaluate(sc))
    assert s["failure"] == "unstable"
    assert s["failure_time_s"] == pytest.approx(1e-3)


def test_evaluate_matches_summarise_of_rollout(short_logs):
    for sc, log, _ in short_logs.values():
        a = metrics.summarise(log)
        b = simulate.evaluate(sc)
        for key in a.keys():
            np.testing.assert_allclose(np.asarray(a[key]), np.asarray(b[key]), rtol=1e-12,
                                       atol=1e-14, err_msg=key)


def test_physics_substeps_change_the_result_and_converge():
    """Finer physics steps move the result, by less each time the step is halved again, and
    the 1-step result is already close (first-order Euler between control periods)."""
    base = paper_scenario("task_space", n_steps=SHORT)
    err = {n: np.asarray(simulate.evaluate(dataclasses.replace(base, substeps=n))
                         .rms_position_error_m) for n in (1, 4, 8)}
    d14, d48 = np.abs(err[4] - err[1]), np.abs(err[8] - err[4])
    assert np.all(d14 > 1e-9 * np.abs(err[1])), "substeps do not change the result"
    assert np.all(d48 < d14), (d14, d48)
    assert np.all(d14 < 0.05 * np.abs(err[1]))


def test_gradient_through_rollout_matches_finite_differences():
    base = paper_scenario("hybrid_external", n_steps=150)

    def loss(qk):
        law = dataclasses.replace(base.controller.task, q_stiffness=qk)
        sc = dataclasses.replace(base, controller=dataclasses.replace(base.controller, task=law))
        return jnp.sum(simulate.evaluate(sc).rms_tracking_error)

    qk = jnp.asarray(base.controller.task.q_stiffness)
    g = jax.grad(loss)(qk)
    assert np.all(np.isfinite(np.asarray(g)))
    for i in (0, 1, 3):
        h = 1e-3 * float(qk[i])
        e = jnp.zeros(6).at[i].set(h)
        fd = (loss(qk + e) - loss(qk - e)) / (2 * h)
        assert float(g[i]) == pytest.approx(float(fd), rel=1e-4, abs=1e-12)


def test_segment_checkpoints_give_the_same_gradient_in_less_memory():
    """checkpoint=k keeps one carry per segment of k steps (here 9 of 16 and a last of 6):
    the value and gradient of checkpoint=True, for the temporary memory XLA plans for fewer
    carries; a k below 2 is refused by name."""
    base = paper_scenario("hybrid_external", n_steps=150)

    def loss(qk, every):
        sc = base.replace(controller__task__q_stiffness=qk)
        return jnp.sum(simulate.evaluate(sc, checkpoint=every, engine="reference")
                       .rms_tracking_error)

    qk = jnp.asarray(base.controller.task.q_stiffness)
    programs = {every: jax.jit(jax.value_and_grad(lambda q, every=every: loss(q, every)))
                .lower(qk).compile() for every in (True, 16)}
    (v_step, g_step), (v_seg, g_seg) = programs[True](qk), programs[16](qk)
    assert float(v_seg) == pytest.approx(float(v_step), rel=1e-13)
    np.testing.assert_allclose(np.asarray(g_seg), np.asarray(g_step), rtol=1e-12)
    temp = {k: p.memory_analysis().temp_size_in_bytes for k, p in programs.items()}
    assert temp[16] < 0.5 * temp[True], temp
    with pytest.raises(ValueError, match="checkpoint must be True, False or an int k >= 2"):
        simulate.evaluate(base, checkpoint=1)


@pytest.mark.parametrize("override", [{"ball__stiffness": 1e9}, {"vibration__amplitude": 1e150}],
                         ids=["stiff_ball", "huge_vibration"])
def test_gradient_stays_finite_after_an_instability(override):
    """The forward Summary of a run that blows up is finite, and so must its gradient
    be; the frozen state is the last one within the limits."""
    # the horizon of test_studies' drop-gradient test: the same gradient program
    sc = paper_scenario("task_space", n_steps=200).replace(**override)
    log, final = simulate.rollout(sc, return_state=True)
    assert int(final.failure) == 2
    assert float(np.max(np.abs(np.asarray(final.qd)))) <= float(sc.limits.max_joint_speed)

    def loss(margin):
        return jnp.mean(simulate.evaluate(sc.replace(controller__margin=margin))
                        .rms_tracking_error)

    assert np.isfinite(float(loss(sc.controller.margin)))
    g = np.asarray(jax.grad(loss)(sc.controller.margin))
    assert np.all(np.isfinite(g)), g


def test_gradient_is_finite_when_the_ball_drops_at_the_first_step():
    """Found by the property test: a 229 m spring drops the ball at once, no step counts, the
    RMS error is sqrt(0) = 0 and its plain gradient was NaN (now the safe sqrt's zero). The
    horizon of the instability test: the same gradient program, compiled once."""
    sc = paper_scenario("hybrid_external", n_steps=200, ball__natural_length=228.9,
                        limits__max_joint_speed=43.0, limits__max_position_error=19.0)

    def loss(margin):
        return jnp.sum(simulate.evaluate(sc.replace(controller__margin=margin))
                       .rms_tracking_error)

    s = simulate.evaluate(sc)
    assert int(s.failure) == 1 and float(s.rms_tracking_error[0]) == 0.0  # dropped at once
    g = np.asarray(jax.grad(loss)(sc.controller.margin))
    assert np.all(np.isfinite(g)), g


def test_float32_agrees_with_float64_on_the_paper_scenario():
    """Full 4.8 s hybrid scenario; float32 is the accelerator path."""
    sc64 = paper_scenario("hybrid_external")
    sc32 = cast_floating(sc64, jnp.float32)
    s64, s32 = simulate.evaluate(sc64), simulate.evaluate(sc32)
    assert s32.rms_tracking_error.dtype == jnp.float32
    assert bool(s32.completed) and bool(s64.completed)
    for key in ("rms_tracking_error", "rms_position_error_m", "effort"):
        np.testing.assert_allclose(np.asarray(s32[key]), np.asarray(s64[key]), rtol=2e-3,
                                   err_msg=key)


# --------------------------------------------------------------------------- validation


@pytest.mark.parametrize(
    "overrides,field",
    [
        (dict(ball__mass=-1.0), "ball.mass"),
        (dict(trajectory__duration=-4.8), "trajectory.duration"),
        (dict(control_dt=-1e-3), "control_dt"),
        (dict(hand_distance=0.5), "hand_distance"),
        (dict(hand_distance=0.6), "hand_distance"),
        (dict(vibration__frequency=1000.0), "vibration.frequency"),
        (dict(controller__task__q_stiffness=jnp.ones(5)), "controller.task.q_stiffness"),
        (dict(controller__margin=jnp.ones((6, 2))), "controller.margin"),
        (dict(q0=jnp.zeros((2, 5))), "q0"),
        (dict(ball__radius=float("nan")), "ball.radius"),
    ],
)
def test_invalid_scenarios_fail_before_compilation_naming_the_field(overrides, field):
    with pytest.raises(ValueError, match=field.replace(".", r"\.")):
        paper_scenario("task_space", **overrides)


def test_error_message_states_value_and_range():
    with pytest.raises(ValueError) as info:
        paper_scenario("task_space", vibration__frequency=1000.0)
    msg = str(info.value)
    assert "1000" in msg and "substeps >= 10" in msg
    ok = paper_scenario("task_space", vibration__frequency=1000.0, substeps=10)
    assert ok.substeps == 10
    with pytest.raises(ValueError, match=r"hand_distance = 0\.5 .*\(0, 0\.5\)"):
        paper_scenario("task_space", hand_distance=0.5)


@pytest.mark.parametrize("change, field", [
    ({"hand_distance": float("nan")}, "Scenario.hand_distance"),
    ({"control_dt": 0.0}, "Scenario.control_dt"),
    ({"control_dt": float("nan")}, "Scenario.control_dt"),
    ({"trajectory__duration": float("nan")}, "Scenario.trajectory.duration"),
])
def test_replace_and_validate_name_the_field_of_a_bad_value(change, field):
    """Each is refused naming the field (unchecked: a ZeroDivisionError, a NaN-to-int error or
    silence)."""
    with pytest.raises(ValueError, match=field.replace(".", r"\.")):
        jb.validate(paper_scenario("task_space", n_steps=5).replace(**change))


@pytest.mark.parametrize("change, message", [
    ({"ball__mass": "heavy"}, r"Scenario\.ball\.mass must be a real number"),
    ({"ball__mass": None}, r"Scenario\.ball\.mass must be a real number"),
    ({"ball": 5.0}, r"Scenario\.ball must be a Ball"),
    ({"vibration__amplitude": True}, r"Scenario\.vibration\.amplitude must be a real"),
])
def test_replace_rejects_values_of_the_wrong_kind(change, message):
    """Each is refused naming the field (unchecked: a JAX error deep inside, or a silent run)."""
    with pytest.raises(ValueError, match=message):
        paper_scenario("task_space", n_steps=5).replace(**change)


def test_a_vector_on_a_scalar_field_is_refused_unless_batched():
    sc = paper_scenario("task_space", n_steps=5).replace(ball__mass=[1.0, 2.0])
    with pytest.raises(ValueError, match=r"Scenario\.ball\.mass must be a scalar"):
        simulate.evaluate(sc)
    jb.validate(sc, batched=True)  # a batch of two masses, as run_sweep builds


def test_rollout_validates_a_replaced_scenario():
    sc = dataclasses.replace(paper_scenario("task_space", n_steps=10),
                             ball=jb.payload.Ball(mass=0.0))
    with pytest.raises(ValueError, match="ball.mass"):
        simulate.rollout(sc)


def test_non_finite_and_numpy_integer_overrides():
    with pytest.raises(ValueError, match="trajectory.displacement"):
        paper_scenario("task_space", trajectory__displacement=jnp.array([0.0, jnp.nan, 0.0]))
    with pytest.raises(ValueError, match="arm.placement_translation"):
        paper_scenario("task_space", arm__placement_translation=jnp.full((7, 3), jnp.inf))
    sc = paper_scenario("task_space", n_steps=np.int64(100))
    assert sc.n_steps == 100 and isinstance(sc.n_steps, int)


def test_leader_follower_reference_follows_the_measured_left_hand():
    """Controller.right_reference='measured' (eq. (13) with the measured x_L): the right hand's
    logged task reference is the left hand's measured position plus the start offset, its
    reference twist the left hand's twist; the left hand's reference is unchanged."""
    sc = paper_scenario("task_space_external", n_steps=200)
    planned = simulate.rollout(sc)
    follow = simulate.rollout(sc.replace(controller__right_reference="measured"))
    offset = np.asarray(planned.x[0, 1] - planned.x[0, 0])
    np.testing.assert_allclose(follow.x_ref[:, 1], follow.x[:, 0] + offset, atol=1e-12)
    np.testing.assert_allclose(follow.xd_ref[:, 1], follow.xd[:, 0], atol=1e-12)
    np.testing.assert_allclose(follow.x_ref[:, 0], planned.x_ref[:, 0], atol=1e-12)
    assert not np.allclose(follow.x[:, 1], planned.x[:, 1], atol=1e-6)  # it does act
