"""Sensors, actuators, delay and random disturbances (jaxbiman.models.hardware,
disturbance.Random*): each model against its definition, in rollouts of the reference engine (the
fast engine is held equal to it on every new leaf by test_kernels' generic leaf test), statistics
over seeds, gradients against finite differences, and bad input named."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxbiman as jb
from jaxbiman import hardware, simulate

DT = 1e-3
STEPS = 120


@pytest.fixture(scope="module")
def base():
    return jb.paper_scenario("task_space_external", n_steps=STEPS)


@pytest.fixture(scope="module")
def roll():
    """The reference rollout, jitted once per structure."""
    return jax.jit(lambda s: simulate.rollout(s, engine="reference"))


def test_ideal_parts_change_nothing(base, roll):
    """Sensors() and Actuators() at their defaults are the ideal ones: the log equals the
    paper's scenario (no parts), and the applied torque is the commanded one exactly."""
    plain = roll(base)
    ideal = roll(base.replace(sensors=jb.Sensors(), actuators=jb.Actuators()))
    np.testing.assert_array_equal(ideal.tau_applied, ideal.tau)
    np.testing.assert_array_equal(ideal.q_sensed, ideal.q)
    for field in plain._fields:
        np.testing.assert_allclose(getattr(ideal, field), getattr(plain, field), rtol=1e-12,
                                   atol=1e-12, err_msg=field)
    np.testing.assert_array_equal(plain.tau_applied, plain.tau)


def test_delay_shifts_the_applied_torque_by_whole_periods(base, roll):
    log = roll(base.replace(actuators__delay=3 * DT))
    tau, applied = np.asarray(log.tau), np.asarray(log.tau_applied)
    np.testing.assert_array_equal(applied[3:], tau[:-3])
    np.testing.assert_array_equal(applied[:3], np.broadcast_to(tau[0], applied[:3].shape))
    assert np.abs(applied - tau).max() > 1e-3  # the delay acted


def test_fractional_delay_interpolates(base, roll):
    log = roll(base.replace(actuators__delay=2.5 * DT))
    tau, applied = np.asarray(log.tau), np.asarray(log.tau_applied)
    np.testing.assert_allclose(applied[3:], 0.5 * (tau[1:-2] + tau[:-3]), rtol=1e-12,
                               atol=1e-12)


def test_delay_gradient_is_the_forward_difference():
    """d(tau_applied)/d(delay) by jax.grad equals the one-sided (forward) finite difference
    at whole periods, 0 included, and the slope between them: 0 for a constant command, -b/dt
    on a ramp of b per period, 0 at the ramp's start (before it the command was constant)."""
    w = jnp.array([0.3, -1.2, 0.7, 2.0, -0.4, 1.1])  # a direction: grad of w . tau_applied
    for dt in (1e-3, 2e-4):
        c, b = jnp.linspace(-4.0, 6.0, 6), jnp.linspace(0.5, -2.0, 6)
        commands = {"constant": [c] * 9, "ramp": [c] * 3 + [c + b * k for k in range(1, 7)]}
        for name, taus in commands.items():
            act = jb.Actuators()
            memory = hardware.init(None, act, c).actuators
            memory, _ = hardware.actuate(act, memory, taus[0], dt, True)
            for tau in taus[1:-1]:
                memory, _ = hardware.actuate(act, memory, tau, dt, False)

            def applied(delay, memory=memory, tau=taus[-1], dt=dt):
                return w @ hardware.actuate(jb.Actuators(delay=delay), memory, tau, dt,
                                            False)[1]

            # whole periods as a user writes them (0.0006 / 0.0002 is 2.9999999999999996)
            for periods in (0, 2, 3, 6, 8, 2.4, 5.7):
                delay = float(f"{periods * dt:.6g}")
                h = 1e-4 * dt
                forward = (applied(delay + h) - applied(delay)) / h
                grad = jax.grad(applied)(jnp.asarray(delay))
                np.testing.assert_allclose(grad, forward, rtol=1e-6, atol=1e-6 / dt,
                                           err_msg=f"{name}, dt {dt}, delay {delay}")
                if name == "constant" or periods >= 6:
                    assert abs(float(grad)) < 1e-6 / dt, (name, dt, delay)
                else:
                    np.testing.assert_allclose(grad, -(w @ b) / dt, rtol=1e-6)


def test_saturation_and_rate_limit_hold(base, roll):
    limit = np.array([30.0, 30.0, 10.0, 2.0, 2.0, 2.0])
    hard = roll(base.replace(actuators__torque_limit=limit))
    applied = np.abs(np.asarray(hard.tau_applied))
    assert np.all(applied <= limit + 1e-12)
    assert np.any(np.isclose(applied, limit))  # it bound somewhere
    smooth = roll(base.replace(actuators__torque_limit=limit, actuators__saturation="smooth"))
    assert np.all(np.abs(np.asarray(smooth.tau_applied)) < limit)
    rate = np.full(6, 100.0)
    limited = roll(base.replace(actuators__rate_limit=rate))
    steps = np.abs(np.diff(np.asarray(limited.tau_applied), axis=0))
    assert np.all(steps <= rate * DT * (1 + 1e-9))
    assert np.any(np.isclose(steps, rate * DT))


def test_lag_is_the_exact_first_order_response():
    act = jb.Actuators(lag=jnp.full(6, 0.01))
    u = jnp.linspace(1.0, 6.0, 6)
    memory = hardware.init(None, act, jnp.zeros(6)).actuators
    memory, y0 = hardware.actuate(act, memory, jnp.zeros(6), DT, True)
    out = []
    for _ in range(20):
        memory, y = hardware.actuate(act, memory, u, DT, False)
        out.append(y)
    k = np.arange(1, 21)[:, None]
    np.testing.assert_allclose(np.stack(out), np.asarray(u) * (1 - np.exp(-k * DT / 0.01)),
                               rtol=1e-12)


def _settle(act, u, dt, seconds):
    """The torque applied after ``seconds`` of the command ``u`` (n,), from rest (0 in the
    first period)."""
    memory = hardware.init(None, act, jnp.zeros_like(u)).actuators
    memory, _ = hardware.actuate(act, memory, jnp.zeros_like(u), dt, True)

    def period(memory, _):
        memory, y = hardware.actuate(act, memory, u, dt, False)
        return memory, y

    return jax.lax.scan(period, memory, None, length=int(round(seconds / dt)))[1][-1]


@pytest.mark.parametrize("saturation", ["smooth", "hard"])
def test_a_constant_command_settles_at_the_saturated_command(saturation):
    """Saturation acts on the actuator's output only, not inside the lag's memory: under lag
    and rate limit, at any period, a constant command u settles at tau_max tanh(u / tau_max)
    (smooth) or clip(u, -tau_max, tau_max) (hard)."""
    u = jnp.array([2.0, -3.0, 0.4, 1.5, -0.2, 7.0])
    limit = jnp.array([1.0, 1.0, 0.5, 2.0, 0.3, jnp.inf])  # N m
    expected = (np.where(np.isfinite(limit), limit * np.tanh(u / limit), u)
                if saturation == "smooth" else np.clip(u, -limit, limit))
    for lag, rate in ((0.0, np.inf), (0.05, np.inf), (0.005, np.inf), (0.0, 40.0),
                      (0.02, 40.0)):
        for dt in (2e-3, 1e-3, 2e-4):
            act = jb.Actuators(lag=jnp.full(6, lag), rate_limit=jnp.full(6, rate),
                               torque_limit=limit, saturation=saturation, delay=2.5 * dt)
            applied = jax.jit(_settle, static_argnums=(2, 3))(act, u, dt, 1.5)
            np.testing.assert_allclose(applied, expected, rtol=1e-7, atol=1e-9,
                                       err_msg=f"lag {lag} s, rate {rate} N m/s, dt {dt} s")


def test_quantised_q_is_on_the_grid_and_noise_matches_its_fields():
    counts = 4096.0
    sensors = jb.Sensors(counts_per_rev=counts)
    q = jnp.linspace(-2.0, 2.0, 6)
    memory = hardware.init(sensors, None, q).sensors
    z = jnp.zeros(6)
    _, q_m, _ = hardware.sense(sensors, memory, q, q, z, z, DT, True)
    ticks = np.asarray(q_m) / (2 * np.pi / counts)
    np.testing.assert_allclose(ticks, np.round(ticks), atol=1e-9)
    assert np.abs(np.asarray(q_m) - np.asarray(q)).max() <= np.pi / counts + 1e-15
    # the straight-through gradient: that of the identity
    grad = jax.grad(lambda q: hardware.sense(sensors, memory, q, q, z, z, DT, True)[1].sum())(q)
    np.testing.assert_array_equal(grad, np.ones(6))
    # noise over 4096 seeds: zero mean, the field's standard deviation, independent seeds
    noisy = jb.Sensors(noise_q=2e-3, noise_qd=5e-2)
    draw = jax.vmap(lambda s: hardware.noise(
        jb.Sensors(seed=s), jnp.asarray(7.0), (2, 2, 6), jnp.float64))(jnp.arange(4096))
    q_m = jax.vmap(lambda zz: hardware.sense(noisy, memory, q, q, zz[0, 0], zz[0, 1], DT,
                                             True)[1:])(draw)
    err_q, err_qd = np.asarray(q_m[0]) - np.asarray(q), np.asarray(q_m[1]) - np.asarray(q)
    for err, sigma in ((err_q, 2e-3), (err_qd, 5e-2)):
        assert abs(err.mean()) < 4 * sigma / np.sqrt(err.size)
        assert abs(err.std() / sigma - 1) < 0.03
    assert abs(np.corrcoef(err_q[:, 0], err_q[:, 1])[0, 1]) < 0.06
    again = hardware.noise(jb.Sensors(seed=3), jnp.asarray(7.0), (2, 2, 6), jnp.float64)
    np.testing.assert_array_equal(again, draw[3])


def test_velocity_by_filtered_differences():
    """A ramp q = w t: the raw difference is w from the second period; the filter approaches
    it as 1 - (1 - alpha)^k, alpha = 1 - exp(-2 pi f_c dt)."""
    w, fc = jnp.linspace(0.1, 0.6, 6), 50.0
    for cutoff in (np.inf, fc):
        sensors = jb.Sensors(velocity="difference", velocity_cutoff=cutoff)
        memory = hardware.init(sensors, None, jnp.zeros(6)).sensors
        z = jnp.zeros(6)
        out = []
        for k in range(30):
            memory, _, v = hardware.sense(sensors, memory, w * k * DT, w, z, z, DT, k == 0)
            out.append(v)
        out = np.stack(out)
        alpha = 1 - np.exp(-2 * np.pi * cutoff * DT)
        k = np.arange(30)[:, None]
        np.testing.assert_allclose(out, np.asarray(w) * (1 - (1 - alpha) ** k), rtol=1e-9,
                                   atol=1e-12)


def test_sensed_state_drives_the_controller(base, roll):
    sc = base.replace(sensors__noise_q=1e-3, sensors__seed=1)
    log = roll(sc)
    diff = np.asarray(log.q_sensed) - np.asarray(log.q)
    assert 0.5e-3 < diff.std() < 2e-3
    assert np.abs(np.asarray(log.tau) - np.asarray(roll(base).tau)).max() > 1e-3
    other = roll(sc.replace(sensors__seed=2))
    assert not np.allclose(other.q_sensed, log.q_sensed)
    np.testing.assert_array_equal(roll(sc).q_sensed, log.q_sensed)  # a seed is one realisation


def test_random_vibration_rms_band_and_rectification():
    vib = jb.RandomVibration(rms=10.0, f_low=20.0, f_high=60.0, seed=4, components=64)
    t = jnp.arange(0, 20.0, 1e-3)
    y = np.asarray(jax.vmap(vib.signal)(t))
    assert abs(np.sqrt(np.mean(y**2)) / 10.0 - 1) < 0.02
    power = np.abs(np.fft.rfft(y)) ** 2
    f = np.fft.rfftfreq(len(y), 1e-3)
    assert power[(f >= 19.5) & (f <= 60.5)].sum() / power.sum() > 0.99
    left, right = jax.vmap(lambda s: vib.forces(s, jnp.array([0.0, 1.0, 0.0])))(t)
    assert np.all(np.asarray(left)[:, 1] <= 0) and np.all(np.asarray(right)[:, 1] >= 0)
    np.testing.assert_allclose(np.asarray(right)[:, 1] + np.asarray(left)[:, 1], y)
    other = np.asarray(jax.vmap(jb.RandomVibration(rms=10.0, f_low=20.0, f_high=60.0,
                                                   seed=5, components=64).signal)(t))
    assert abs(np.corrcoef(y, other)[0, 1]) < 0.1


def test_random_push_draws_within_its_ranges():
    push = jb.RandomPush(amplitude_low=10.0, amplitude_high=50.0, onset_low=0.5,
                         onset_high=1.5, frequency=2.0)
    draws = np.array([jb.RandomPush(amplitude_low=10.0, amplitude_high=50.0, onset_low=0.5,
                                    onset_high=1.5, seed=s).draw() for s in range(64)])
    assert np.all((draws[:, 0] >= 10) & (draws[:, 0] <= 50))
    assert np.all((draws[:, 1] >= 0.5) & (draws[:, 1] <= 1.5))
    assert draws[:, 0].std() > 5 and draws[:, 1].std() > 0.15  # they do vary
    amplitude, onset = push.draw()
    assert np.all(np.asarray(push.wrench(onset - 1e-3)) == 0)
    t = onset + 0.125  # a quarter period at 2 Hz
    np.testing.assert_allclose(push.wrench(t)[:3], amplitude * np.ones(3), rtol=1e-9)


def test_random_models_draw_independent_streams():
    """RandomPush, RandomVibration and the sensor noise at one seed draw from streams of their
    own: over 200 seeds each model's draws are uncorrelated (|r| < 4 / sqrt(200)) with the
    others' (the push's two, the vibration's first frequencies and phases, the sensor noise of
    the first periods)."""
    import itertools

    seeds = jnp.arange(200)
    freq, phase = jax.vmap(lambda s: jb.RandomVibration(seed=s).draw())(seeds)
    noise = jax.vmap(lambda s: jnp.stack([hardware.noise(
        jb.Sensors(seed=s), jnp.asarray(k), (2, 2, 6), jnp.float64)[0, 0, :2]
        for k in range(3)]).ravel())(seeds)
    draws = {"push": np.asarray(jax.vmap(lambda s: jnp.stack(jb.RandomPush(seed=s).draw()))(
                 seeds)),
             "vibration": np.concatenate([np.asarray(freq)[:, :4], np.asarray(phase)[:, :4]], 1),
             "sensor noise": np.asarray(noise)}
    bound = 4 / np.sqrt(len(seeds))
    for (a, x), (b, y) in itertools.combinations(draws.items(), 2):
        r = np.corrcoef(x.T, y.T)[: x.shape[1], x.shape[1]:]
        i, j = np.unravel_index(np.abs(r).argmax(), r.shape)
        assert np.abs(r).max() < bound, f"{a} draw {i} and {b} draw {j}: r = {r[i, j]:.3f}"
    assert all(x.std(0).min() > 0.1 for x in draws.values())  # they do vary


def test_seed_sweep_statistics(base):
    """A seed axis of a sweep is a Monte-Carlo dimension: success probability, mean, std and
    quantiles over it equal numpy on the grid."""
    sc = base.replace(sensors__noise_q=1e-3)
    res = jb.run_sweep(sc, {"actuators.delay": [0.0, 0.004], "sensors.seed": np.arange(4)},
                       engine="reference")
    grid = np.asarray(res.grid("rms_position_error_m"))  # (2, 4, 2)
    done = np.asarray(res.grid("completed"), bool)
    assert done.all()
    np.testing.assert_allclose(res.success_probability("sensors.seed"), done.mean(1))
    np.testing.assert_allclose(res.mean("rms_position_error_m", "sensors.seed"),
                               grid.mean(1))
    np.testing.assert_allclose(res.std("rms_position_error_m", "sensors.seed"),
                               grid.std(1, ddof=1))
    np.testing.assert_allclose(res.quantile("rms_position_error_m", [0.1, 0.9], "sensors.seed"),
                               np.quantile(grid, [0.1, 0.9], axis=1))
    assert np.all(res.std("rms_position_error_m", "sensors.seed") > 0)  # seeds differ
    with pytest.raises(KeyError, match="not an axis"):
        res.mean("rms_position_error_m", "push.amplitude")
    with pytest.raises(ValueError, match="integers"):
        jb.run_sweep(sc, {"sensors.seed": [0.5, 1.0]})


def test_gradients_match_finite_differences(base):
    """d(RMS position error)/d(delay, lag, q noise, smooth torque limit): autodiff through the
    reference rollout against central differences (the noise at a fixed seed)."""
    sc0 = base.replace(actuators__saturation="smooth", sensors__seed=2)

    def cost(theta):
        sc = sc0.replace(actuators__delay=theta[0], actuators__lag=jnp.full(6, theta[1]),
                         sensors__noise_q=theta[2],
                         actuators__torque_limit=jnp.full(6, theta[3]))
        return jnp.mean(simulate.evaluate(sc, engine="reference").rms_position_error_m)

    theta = jnp.array([2.3e-3, 4e-3, 3e-4, 40.0])
    value_and_grad = jax.jit(jax.value_and_grad(cost))
    f = lambda th: value_and_grad(th)[0]  # noqa: E731  the same program gives the values
    _, g = value_and_grad(theta)
    g = np.asarray(g)
    assert np.all(np.isfinite(g)) and np.all(g != 0)
    for i, h in enumerate([1e-5, 1e-5, 1e-6, 1e-2]):
        e = jnp.zeros(4).at[i].set(h)
        fd = (f(theta + e) - f(theta - e)) / (2 * h)
        np.testing.assert_allclose(g[i], fd, rtol=2e-4, err_msg=f"theta[{i}]")


@pytest.mark.parametrize("change, message", [
    (dict(actuators__delay=0.05), r"actuators.delay = 0.05 s is out of range.*buffer=51"),
    (dict(sensors__noise_q=-1.0), r"sensors.noise_q = -1 is out of range"),
    (dict(actuators__torque_limit=np.zeros(6)), r"actuators.torque_limit = 0 .*\(0, inf\]"),
    (dict(sensors__velocity="guess"), r"sensors.velocity must be one of"),
    (dict(vibration=jb.RandomVibration(f_low=50.0, f_high=20.0)),
     r"vibration.f_low = 50 is out of range"),
    (dict(vibration=jb.RandomVibration(f_high=400.0)), r"vibration.f_high = 400 Hz cannot"),
    (dict(sensors=jb.Limits()), r"sensors must be None or a Sensors"),
])
def test_bad_input_is_named(base, change, message):
    with pytest.raises(ValueError, match=message):
        base.replace(**change)


def test_paths_into_absent_parts(base):
    """A path into an absent part reads its ideal default and, set, puts the part in."""
    from jaxbiman.engine.scenarios import get_path

    assert base.actuators is None and float(get_path(base, "actuators.delay")) == 0.0
    sc = base.replace(actuators__delay=0.002)
    assert isinstance(sc.actuators, jb.Actuators) and float(sc.actuators.delay) == 0.002
    assert sc.sensors is None
    again = jb.Scenario.from_dict(sc.to_dict())
    assert float(again.actuators.delay) == 0.002 and again.sensors is None


def test_cli_sweeps_a_delay_and_seeds(tmp_path, capsys):
    """The command line reaches the hardware leaves like any other (a path into an absent part
    puts it in); the delay acted."""
    import json

    from jaxbiman import cli

    out = tmp_path / "hw"
    code = cli.main(["--no-cache", "sweep", "--scenario", "task_space", "--steps", "60",
                     "--axis", "actuators.delay=0,0.003", "--axis", "sensors.seed=0,1",
                     "--out", str(out), "--engine", "reference"])
    assert code == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["conditions"] == 4
    res = jb.load_sweep(out)
    err = np.asarray(res.grid("rms_position_error_m"))  # (delay, seed, arm)
    assert np.all(np.abs(err[1] - err[0]) > 1e-9)
