"""Random streams: each random model of the package (and a user's own) draws from a stream of
its own, so that models given the same seed (they all default to 0) draw independent numbers."""

from __future__ import annotations

import zlib

import jax
import jax.numpy as jnp

__all__ = ["stream"]


def stream(seed, model: str):
    """The PRNG key of ``model``'s stream at ``seed`` (an integer leaf, may be traced):
    ``jax.random.key(seed)`` folded with the CRC-32 of the name ``model``."""
    key = jax.random.key(jnp.asarray(seed).astype(jnp.uint32))
    return jax.random.fold_in(key, zlib.crc32(model.encode()))
