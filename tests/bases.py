"""Scenarios that several test modules build alike (so that they also compile alike)."""

import jax.numpy as jnp

import jaxbiman as jb


def hardware_base(n_steps: int = 40):
    """hybrid_external with every hardware model on, set so that each of its leaves acts
    within 40 steps: the velocity by filtered differences, a smooth saturation (a finite limit
    always acts), a rate limit that binds, and random disturbances that start at once."""
    return jb.paper_scenario("hybrid_external", n_steps=n_steps).replace(
        sensors=jb.Sensors(counts_per_rev=4096.0, noise_q=1e-4, noise_qd=1e-3,
                           velocity_cutoff=200.0, seed=3, velocity="difference"),
        actuators=jb.Actuators(delay=0.0015, lag=jnp.full(6, 0.002),
                               rate_limit=jnp.full(6, 200.0), torque_limit=jnp.full(6, 60.0),
                               saturation="smooth"),
        vibration=jb.RandomVibration(rms=8.0, f_low=30.0, f_high=90.0, seed=5),
        push=jb.RandomPush(amplitude_low=20.0, amplitude_high=80.0, onset_low=0.0,
                           onset_high=0.01, seed=7))
