"""XLA CPU loop shaping (pf/fusion.py): the same values, and a vmapped
``computed_apart`` that keeps its conditional (both branches would run as a select)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from sedar_jax.pf.fusion import computed_apart, on_cpu


def _arithmetic(x: jax.Array, y: jax.Array) -> tuple[jax.Array, jax.Array]:
    return x * 2.0 + y, jnp.floor(x * y).astype(jnp.int32)


def test_computed_apart_gives_the_plain_values_batched_or_not() -> None:
    x = jnp.linspace(-3.0, 3.0, 24).reshape(2, 3, 4)
    y = jnp.linspace(0.5, 1.5, 4)

    def apart(a: jax.Array, b: jax.Array) -> tuple[jax.Array, jax.Array]:
        return computed_apart(_arithmetic, a, b)

    for got, want in zip(jax.jit(apart)(x[0, 0], y), _arithmetic(x[0, 0], y), strict=True):
        np.testing.assert_array_equal(got, want)
    once = jax.jit(jax.vmap(apart, in_axes=(0, None)))(x[0], y)
    twice = jax.jit(jax.vmap(jax.vmap(apart, in_axes=(0, None)), in_axes=(0, None)))(x, y)
    for got, want in zip(once, jax.vmap(_arithmetic, in_axes=(0, None))(x[0], y), strict=True):
        np.testing.assert_array_equal(got, want)
    for got, want in zip(twice, _arithmetic(x, y[None, None, :]), strict=True):
        np.testing.assert_array_equal(got, want)


def test_computed_apart_closing_over_traced_values_under_vmap() -> None:
    def outer(scale: jax.Array, x: jax.Array) -> jax.Array:
        return computed_apart(lambda v: v * scale + 1.0, x)

    scales = jnp.asarray([1.0, 2.0, 3.0])
    x = jnp.arange(5.0)
    got = jax.jit(jax.vmap(outer, in_axes=(0, None)))(scales, x)
    np.testing.assert_array_equal(got, scales[:, None] * x[None, :] + 1.0)


def test_vmapped_computed_apart_keeps_one_conditional_and_no_select() -> None:
    def apart(a: jax.Array) -> jax.Array:
        return computed_apart(lambda v: v * 3.0 + 1.0, a)

    text = jax.jit(jax.vmap(apart)).lower(jnp.ones((4, 8))).as_text()
    if on_cpu():
        assert text.count("stablehlo.case") == 1
        assert "stablehlo.select" not in text
    else:  # a plain call off CPU
        assert "stablehlo.case" not in text
