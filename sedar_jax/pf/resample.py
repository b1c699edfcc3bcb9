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

SCAN_BLOCK = 32
# Below this many elements the scan's fixed cost outweighs what it saves.
BLOCKED_SCAN_MIN = 8192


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


def scan_outlier_mixture(log_lik: Array, active: Array, share: Array) -> Array:
    """log((1 - share) p + share p_best) of tempered log likelihoods ``log_lik``.

    The scan is an outlier with probability ``share``: the segmenter failed on the
    frame and its labels say nothing about the pose. The outlier's likelihood is the
    same for every particle; it is set to the best active particle's, the scale of a
    scan that fits. So one update lowers no particle's weight by more than a factor
    ``share`` against the best one's, and one bad frame cannot wipe out the hypothesis
    that the next frames support. -inf (a particle the sensor model rules out) stays
    -inf. ``share = 0`` (off) returns ``log_lik``.

    Args:
        log_lik: f32[N] tempered scan log likelihoods (no NaN).
        active: bool[N] live slots.
        share: f32[] in [0, 1).

    Returns:
        f32[N].
    """
    best = jnp.max(jnp.where(active & jnp.isfinite(log_lik), log_lik, -jnp.inf))
    mixed = jnp.logaddexp(jnp.log1p(-share) + log_lik, jnp.log(share) + best)
    keep = (share <= 0) | ~jnp.isfinite(best) | jnp.isneginf(log_lik)
    return jnp.where(keep, log_lik, mixed)


def _blocked_scan(
    values: Array, combine: Callable[[Array, Array], Array], across: Callable[[Array], Array], identity: float
) -> Array:
    """Inclusive running ``combine`` (add or max, with its ``identity``) of f32/i32[N].

    XLA CPU runs its ``cumsum`` / ``cummax`` at about 12 ns an element. Here the array
    is cut into blocks of ``SCAN_BLOCK``; one sequential scan runs down all blocks side by
    side (vectorised), and ``across`` (the library's own cumulative op) carries the
    block totals forward. Exact for integers and for max; a float sum is rounded in a
    different order from ``cumsum``'s.
    """
    n = values.shape[0]
    if n < BLOCKED_SCAN_MIN:
        return across(values)
    rows = -(-n // SCAN_BLOCK)
    # Padding goes at the end, so it never reaches the first n outputs.
    grid = jnp.pad(values, (0, rows * SCAN_BLOCK - n)).reshape(rows, SCAN_BLOCK).T

    def step(running: Array, column: Array) -> tuple[Array, Array]:
        running = combine(running, column)
        return running, running

    _, within = jax.lax.scan(step, jnp.full(rows, identity, values.dtype), grid)
    carried_in = jnp.concatenate([jnp.full(1, identity, values.dtype), across(within[-1])[:-1]])
    return combine(within, carried_in[None, :]).T.reshape(-1)[:n]


def _cdf(log_w: Array) -> Array:
    """f32[N] normalised cumulative weights, non-decreasing, and flat on zero weights.

    A float32 prefix sum that is not one left-to-right loop (XLA's is a tree, and
    :func:`_blocked_scan` adds blocks apart) can make the running total dip or step up
    at a zero-weight particle (seen at N ~ 1M). A running maximum over the totals, with
    a zero-weight particle's own total left out, restores both properties that the
    searches rely on (the maximum is exact in any order).
    """
    w = jnp.exp(log_w)
    total = _blocked_scan(w, jnp.add, jnp.cumsum, 0.0)
    cdf = _blocked_scan(jnp.where(w > 0, total, -jnp.inf), jnp.maximum, jax.lax.cummax, -jnp.inf)
    return cdf / cdf[-1]


def _cap(cdf: Array, queries: Array) -> Array:
    """Queries capped just below the CDF's last value (so no search passes the last
    weighted particle)."""
    return jnp.minimum(queries, jnp.nextafter(cdf[-1], jnp.float32(0.0)))


def _search(log_w: Array, queries: Array) -> Array:
    """i32[M] for any f32[M] queries in [0, 1]: the first particle whose CDF exceeds
    each query (a binary search per query)."""
    cdf = _cdf(log_w)
    return jnp.searchsorted(cdf, _cap(cdf, queries), side="right").astype(jnp.int32)


def _search_sorted(log_w: Array, queries: Array) -> Array:
    """The same indices as :func:`_search` for non-decreasing queries with
    ``queries[j]`` within one slot of ``j / M`` (systematic and stratified), in O(N + M)
    instead of a binary search per query.

    A merge: particle i is picked for the queries between ``m[i - 1]`` and ``m[i]``,
    where ``m[i]`` counts the queries below its CDF value, so the index of query j is
    the number of particles with ``m[i] <= j``. ``m`` is estimated from ``cdf * M``
    and corrected against the actual queries; if a correction was not enough (it always
    is for these queries) the binary search runs instead.
    """
    num_samples = queries.shape[0]
    cdf = _cdf(log_w)
    queries = _cap(cdf, queries)

    def query(j: Array) -> Array:
        return queries[jnp.clip(j, 0, num_samples - 1)]

    below = jnp.clip(jnp.round(cdf * num_samples), 0, num_samples).astype(jnp.int32)
    for _ in range(2):
        below = jnp.where((below > 0) & (query(below - 1) >= cdf), below - 1, below)
        below = jnp.where((below < num_samples) & (query(below) < cdf), below + 1, below)
    exact = jnp.all(
        ((below == 0) | (query(below - 1) < cdf)) & ((below == num_samples) | (query(below) >= cdf))
    )
    below = jax.lax.cond(
        exact, lambda: below, lambda: jnp.searchsorted(queries, cdf, side="left").astype(jnp.int32)
    )
    starts = jnp.zeros(num_samples + 1, jnp.int32).at[below].add(1)
    return _blocked_scan(starts, jnp.add, jnp.cumsum, 0)[:num_samples]


def systematic(key: Array, log_w: Array, num_samples: int) -> Array:
    """Systematic resampling: one uniform offset, evenly spaced queries."""
    offset = jax.random.uniform(key, ())
    return _search_sorted(log_w, (offset + jnp.arange(num_samples)) / num_samples)


def stratified(key: Array, log_w: Array, num_samples: int) -> Array:
    """Stratified resampling: one uniform draw per stratum."""
    u = jax.random.uniform(key, (num_samples,))
    return _search_sorted(log_w, (u + jnp.arange(num_samples)) / num_samples)


def multinomial(key: Array, log_w: Array, num_samples: int) -> Array:
    """Multinomial resampling: i.i.d. draws from the weights."""
    return _search(log_w, jax.random.uniform(key, (num_samples,)))


RESAMPLERS: dict[str, Callable[[Array, Array, int], Array]] = {
    "systematic": systematic,
    "stratified": stratified,
    "multinomial": multinomial,
}
