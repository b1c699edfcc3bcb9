"""The motion model's normal draws: an unrolled Threefry-2x32 and 16-bit quantiles."""

from __future__ import annotations

import jax
import jax.extend.random as jax_extend_random
import jax.numpy as jnp
import numpy as np
from scipy import special, stats

from sedar_jax.pf.noise import normal_quantiles, standard_normals, threefry2x32

draw = jax.jit(standard_normals, static_argnums=1)


def test_threefry_matches_the_random123_known_answers() -> None:
    # Threefry-2x32-20 test vectors of the Random123 distribution (kat_vectors)
    cases = [
        ((0x00000000, 0x00000000), (0x00000000, 0x00000000), (0x6B200159, 0x99BA4EFE)),
        ((0xFFFFFFFF, 0xFFFFFFFF), (0xFFFFFFFF, 0xFFFFFFFF), (0x1CB996FC, 0xBB002BE7)),
        ((0x13198A2E, 0x03707344), (0x243F6A88, 0x85A308D3), (0xC4923A9C, 0x483DF7A0)),
    ]
    for key, counter, expected in cases:
        y0, y1 = threefry2x32(
            jnp.asarray(key, jnp.uint32),
            jnp.asarray([counter[0]], jnp.uint32),
            jnp.asarray([counter[1]], jnp.uint32),
        )
        assert (int(y0[0]), int(y1[0])) == expected


def test_threefry_gives_jax_s_own_words() -> None:
    key = jnp.asarray([0x0BADC0DE, 0x12345678], jnp.uint32)
    x0 = jnp.arange(4096, dtype=jnp.uint32) * jnp.uint32(2654435761)
    x1 = jnp.arange(4096, dtype=jnp.uint32) + jnp.uint32(99)
    y0, y1 = jax.jit(threefry2x32)(key, x0, x1)
    reference = jax_extend_random.threefry_2x32(key, jnp.concatenate([x0, x1]))
    np.testing.assert_array_equal(np.concatenate([y0, y1]), np.asarray(reference))


def test_quantile_table_is_scipy_s_ndtri_symmetric_and_sorted() -> None:
    table = normal_quantiles()
    assert table.shape == (65536,) and table.dtype == np.float32
    exact = special.ndtri((np.arange(65536) + 0.5) / 65536)
    np.testing.assert_allclose(table, exact, rtol=1e-6, atol=1e-7)
    assert np.all(np.diff(table) > 0)
    np.testing.assert_array_equal(table, -table[::-1])
    assert 4.32 < table[-1] < 4.33


def test_draws_are_reproducible_and_standard_normal() -> None:
    a = np.asarray(draw(jax.random.key(7), 400_003))
    np.testing.assert_array_equal(a, np.asarray(draw(jax.random.key(7), 400_003)))
    b = np.asarray(draw(jax.random.key(8), 400_003))
    assert a.shape == (400_003,) and np.mean(a == b) < 0.01
    for z in (a, b):
        assert abs(z.mean()) < 0.01 and abs(z.var() - 1.0) < 0.01
        assert stats.kstest(z.astype(np.float64), "norm").pvalue > 1e-3
    # the four quarters (the four 16-bit halves of each counter's output) are uncorrelated
    quarter = len(a) // 4
    corr = np.corrcoef(a[: 4 * quarter].reshape(4, quarter))
    assert np.max(np.abs(corr - np.eye(4))) < 0.01
    # every 16-bit slot is hit about equally often (chi-square over the 65536 slots)
    z = np.asarray(draw(jax.random.key(9), 4_000_000))
    counts = np.bincount(np.searchsorted(normal_quantiles(), z), minlength=65536)
    assert counts.size == 65536 and stats.chisquare(counts).pvalue > 1e-3


def test_typed_and_raw_keys_both_work() -> None:
    raw = draw(jax.random.PRNGKey(3), 10)
    typed = draw(jax.random.key(3), 10)
    np.testing.assert_array_equal(np.asarray(raw), np.asarray(typed))
