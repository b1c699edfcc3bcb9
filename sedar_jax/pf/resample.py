"""Log-weight normalisation, effective sample size and resamplers (jit-friendly).

Resamplers return indices into the particle array. The CDF is float32; the queries are
capped just below its last value and searched with ``side="right"``, so a particle of
zero weight (a flat step of the CDF, including inactive slots at the tail) is never
picked (the blackjax guard).
"""

from __future__ import annotations

from collections.abc import Callable

import jax
import jax.numpy as jnp
from jax import Array


def normalise_log_weights(log_w: Array, active: Array) -> tuple[Array, Array]:
    """Normalise log weights over the active slots.

    NaN counts as -inf. If no active particle has a finite weight the result falls back
    to uniform over the active slots, never NaN.

    Args:
        log_w: f32[N] unnormalised log weights.
        active: bool[N] live slots.

    Returns:
        (f32[N] normalised log weights, -inf on inactive slots; bool[] fell back).
    """
    log_w = jnp.where(active & ~jnp.isnan(log_w), log_w, -jnp.inf)
    log_total = jax.nn.logsumexp(log_w)
    fell_back = ~jnp.isfinite(log_total)
    num_active = jnp.maximum(jnp.sum(active), 1).astype(jnp.float32)
    uniform = jnp.where(active, -jnp.log(num_active), -jnp.inf)
    safe_total = jnp.where(fell_back, 0.0, log_total)
    return jnp.where(fell_back, uniform, log_w - safe_total), fell_back


def effective_sample_size(log_w: Array) -> Array:
    """1 / sum(w^2) of normalised log weights f32[N]."""
    return jnp.exp(-jax.nn.logsumexp(2.0 * log_w))


def adaptive_exponent(
    log_prior_w: Array,
    log_lik: Array,
    max_exponent: Array,
    min_ess_ratio: Array,
    iterations: int = 12,
) -> Array:
    """The largest tempering exponent beta in (0, ``max_exponent``] whose reweighting
    keeps the effective sample size at least ``min_ess_ratio`` times the ESS of the
    weights before the scan (bisection; the conditional-ESS rule of adaptive SMC).

    A scan whose likelihood would collapse the cloud onto a few particles is applied
    in part; one that the cloud can absorb (a tracked robot) gets ``max_exponent``.
    ``min_ess_ratio = 0`` always gives ``max_exponent``. The smallest beta tried is
    ``max_exponent / 2**iterations``: some of every scan is always applied.

    Args:
        log_prior_w: f32[N] log weights before the scan (-inf = inactive).
        log_lik: f32[N] the scan's log likelihoods (-inf allowed, no NaN).
        max_exponent, min_ess_ratio: f32[].

    Returns:
        f32[] beta.
    """

    def ess(beta: Array) -> Array:
        tempered = jnp.where(jnp.isneginf(log_lik), -jnp.inf, beta * log_lik)
        log_w = log_prior_w + tempered
        log_total = jax.nn.logsumexp(log_w)
        value = jnp.exp(2.0 * log_total - jax.nn.logsumexp(2.0 * log_w))
        return jnp.where(jnp.isfinite(value), value, 0.0)

    def search() -> Array:
        target = min_ess_ratio * ess(jnp.float32(0.0))

        def bisect(_: int, bounds: tuple[Array, Array]) -> tuple[Array, Array]:
            lo, hi = bounds
            mid = 0.5 * (lo + hi)
            ok = ess(mid) >= target
            return jnp.where(ok, mid, lo), jnp.where(ok, hi, mid)

        floor = max_exponent / (2.0**iterations)
        lo, _ = jax.lax.fori_loop(0, iterations, bisect, (floor, max_exponent))
        return jnp.where(ess(max_exponent) >= target, max_exponent, lo)

    # Off (the default): skip the ~26 passes over the weights of the search.
    return jax.lax.cond(min_ess_ratio > 0, search, lambda: jnp.asarray(max_exponent, jnp.float32))


def _search(log_w: Array, queries: Array) -> Array:
    cdf = jnp.cumsum(jnp.exp(log_w))
    cdf = cdf / cdf[-1]
    queries = jnp.minimum(queries, jnp.nextafter(cdf[-1], jnp.float32(0.0)))
    return jnp.searchsorted(cdf, queries, side="right").astype(jnp.int32)


def systematic(key: Array, log_w: Array, num_samples: int) -> Array:
    """Systematic resampling: one uniform offset, evenly spaced queries."""
    offset = jax.random.uniform(key, ())
    return _search(log_w, (offset + jnp.arange(num_samples)) / num_samples)


def stratified(key: Array, log_w: Array, num_samples: int) -> Array:
    """Stratified resampling: one uniform draw per stratum."""
    u = jax.random.uniform(key, (num_samples,))
    return _search(log_w, (u + jnp.arange(num_samples)) / num_samples)


def multinomial(key: Array, log_w: Array, num_samples: int) -> Array:
    """Multinomial resampling: i.i.d. draws from the weights."""
    return _search(log_w, jax.random.uniform(key, (num_samples,)))


RESAMPLERS: dict[str, Callable[[Array, Array, int], Array]] = {
    "systematic": systematic,
    "stratified": stratified,
    "multinomial": multinomial,
}
