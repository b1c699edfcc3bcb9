"""Standard-normal draws for the motion model: Threefry bits, 16 bits per draw.

The motion model needs three normal draws per particle and update. With
``jax.random.normal`` they were the largest cost of a filter update on CPU after the
sensor model (2.6 ms of 15 at 50k particles): XLA CPU runs jax's Threefry as a rolled
loop that copies its state every four rounds, and the inverse error function costs
3.5 ns a draw. Here:

* the bits come from the same generator, Threefry-2x32 with 20 rounds (Salmon et al.,
  SC 2011; jax's default), written out round by round so that XLA fuses it into one
  vectorised loop. Its key is two words drawn from the caller's ``jax.random`` key, its
  counters are 0, 1, 2, ...; :func:`threefry2x32` gives the same words as
  ``jax.extend.random.threefry_2x32`` (tested);
* each 32-bit word gives two draws through a table of the 65536 normal quantiles
  ``ndtri((i + 0.5) / 65536)``. The draws reach 4.3 sigma at most (a standard normal
  exceeds that with probability 1.5e-5; their variance is 0.99998), ample for odometry
  noise, whose model is a rough one anyway.
"""

from __future__ import annotations

import functools
import statistics

import numpy as np
from jax import Array
from jax import numpy as jnp
from jax import random as jax_random

from sedar_jax.pf.fusion import computed_apart

#: Threefry-2x32 rotation constants (Random123), one per round, repeating every 8.
_ROTATIONS = (13, 15, 26, 6, 17, 29, 16, 24)
_KEY_PARITY = 0x1BD11BDA
_ROUNDS = 20


@functools.cache
def normal_quantiles() -> np.ndarray:
    """f32[65536] standard-normal quantiles at the midpoints of 65536 equal slices of
    (0, 1), from the standard library's float64 inverse CDF (Wichura's AS 241; the
    particle filter does not depend on scipy). Built once, in about 20 ms."""
    inverse_cdf = statistics.NormalDist().inv_cdf
    size = 1 << 16
    return np.array([inverse_cdf((i + 0.5) / size) for i in range(size)], np.float32)


def _rotate_left(x: Array, bits: int) -> Array:
    return (x << jnp.uint32(bits)) | (x >> jnp.uint32(32 - bits))


def threefry2x32(key: Array, x0: Array, x1: Array) -> tuple[Array, Array]:
    """Threefry-2x32-20 of counter pairs (x0, x1) (u32[M] each) under ``key`` (u32[2]).

    Returns the two u32[M] output words. Unsigned 32-bit arithmetic wraps, as the
    algorithm needs.
    """
    ks = (key[0], key[1], key[0] ^ key[1] ^ jnp.uint32(_KEY_PARITY))
    x0 = x0 + ks[0]
    x1 = x1 + ks[1]
    for r in range(_ROUNDS):
        x0 = x0 + x1
        x1 = _rotate_left(x1, _ROTATIONS[r % 8]) ^ x0
        if r % 4 == 3:  # key injection after every four rounds
            i = r // 4 + 1
            x0 = x0 + ks[i % 3]
            x1 = x1 + ks[(i + 1) % 3] + jnp.uint32(i)
    return x0, x1


def standard_normals(key: Array, num: int) -> Array:
    """f32[num] standard-normal draws (16-bit quantiles, see the module docstring) from
    a ``jax.random`` key: the same key gives the same draws."""
    num_counters = -(-num // 4)  # two words per counter, two draws per word

    def words(key_words: Array) -> tuple[Array, Array]:
        counters = jnp.arange(num_counters, dtype=jnp.uint32)
        return threefry2x32(key_words, counters, jnp.zeros_like(counters))

    # Computed into memory first: fused into the table gather, the 20 rounds would run
    # one element at a time (fusion.computed_apart).
    y0, y1 = computed_apart(words, jax_random.bits(key, (2,), jnp.uint32))
    low, high = jnp.uint32(0xFFFF), jnp.uint32(16)
    slots = jnp.concatenate([y0 & low, y0 >> high, y1 & low, y1 >> high])[:num]
    return jnp.asarray(normal_quantiles())[slots.astype(jnp.int32)]
