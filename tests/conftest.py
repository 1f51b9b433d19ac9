"""Test set-up: the reference numbers are float64 (importing jaxbiman changes no global state,
so the tests turn it on here, before any computation)."""

import jax

jax.config.update("jax_enable_x64", True)
