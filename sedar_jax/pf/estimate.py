"""Pose estimate: mean and covariance of the heaviest mode (AMCL's best cluster).

AMCL clusters its kd-tree leaves and publishes the heaviest cluster's mean; the mean of
a multimodal cloud (two rooms at once) would sit in a wall between them. The jit-
friendly equivalent here, O(N):

1. histogram the weights on a grid of ``radius``-sized square bins, wrapped onto a
   fixed 256 x 256 torus (so its size does not depend on the map; bins 256 radii
   apart share a slot);
2. start at the particle whose 3 x 3 bin neighbourhood holds the most weight;
3. a few mean-shift iterations with a flat disc kernel of ``radius``.

The cluster is every particle within ``radius`` of the final centre; its weight is
that mass. Zero-weight (inactive) particles never contribute.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
from jax import Array

from sedar_jax.pf.fusion import computed_apart
from sedar_jax.pf.geometry import sincos, wrap_angle

GRID_BITS = 8
MEAN_SHIFT_ITERATIONS = 4


class Estimate(NamedTuple):
    """Best-cluster estimate.

    Attributes:
        pose: f32[3] weighted mean (circular mean for theta).
        covariance: f32[3, 3] weighted covariance of x, y, theta within the cluster.
        weight: f32[] share of the total weight in the cluster.
    """

    pose: Array
    covariance: Array
    weight: Array


def _seed(x: Array, y: Array, w: Array, radius: float) -> Array:
    """f32[2]: the position of the weighted particle with the heaviest 3 x 3 bin
    neighbourhood (x, y, w: f32[N])."""
    size = 1 << GRID_BITS

    def slots(x: Array, y: Array) -> Array:
        # Two's-complement masking wraps negative bins too; huge or NaN positions of
        # inactive slots land in some bin with zero weight.
        ix = jnp.floor(x / radius).astype(jnp.int32) & (size - 1)
        iy = jnp.floor(y / radius).astype(jnp.int32) & (size - 1)
        return iy * size + ix

    slot = computed_apart(slots, x, y)
    mass = jax.ops.segment_sum(w, slot, num_segments=size * size).reshape(size, size)
    wrapped = jnp.pad(mass, 1, mode="wrap")
    rows = wrapped[:-2] + wrapped[1:-1] + wrapped[2:]
    around = rows[:, :-2] + rows[:, 1:-1] + rows[:, 2:]
    # Only weighted particles may seed (inactive slots sit anywhere).
    best = jnp.argmax(jnp.where(w > 0, around.reshape(-1)[slot], -1.0))
    return jnp.stack([x[best], y[best]])


def _weighted_sums(rows: Array, weights: Array) -> Array:
    """f32[R]: sum over particles of weights * each row of f32[R, N], in one pass (a
    matrix-vector product) rather than one reduction per row."""
    return jnp.dot(rows, weights, precision="highest")


def best_cluster(poses: Array, log_w: Array, radius: float) -> Estimate:
    """Estimate of the heaviest mode of a weighted cloud.

    Args:
        poses: f32[N, 3] particles (map frame).
        log_w: f32[N] normalised log weights (-inf = inactive).
        radius: metres, the mode's disc radius.

    Returns:
        The :class:`Estimate` (finite whenever the weights are normalised).
    """
    # Columns as separate 1-D arrays: XLA CPU reduces an [N, 2] array over N about 20x
    # slower than two [N] arrays (5 ms against 0.2 ms per pass at N = 50k).
    x, y, theta = poses[:, 0], poses[:, 1], poses[:, 2]
    w = jnp.exp(log_w)
    r2 = radius * radius
    centre = _seed(x, y, w, radius)
    position_rows = jnp.stack([jnp.ones_like(x), x, y])

    def member_weights(c: Array) -> Array:
        return jnp.where((x - c[0]) ** 2 + (y - c[1]) ** 2 <= r2, w, 0.0)

    for _ in range(MEAN_SHIFT_ITERATIONS):
        total, sum_x, sum_y = _weighted_sums(position_rows, member_weights(centre))
        safe = jnp.where(total > 0, total, 1.0)
        centre = jnp.where(total > 0, jnp.stack([sum_x, sum_y]) / safe, centre)

    wm = member_weights(centre)
    total = jnp.sum(wm)
    # Fall back to the whole cloud if the disc is empty (cannot happen with a centre
    # taken from a weighted particle, but keeps the estimate finite by construction).
    wm = jnp.where(total > 0, wm, w)
    total = jnp.sum(wm)
    wn = wm / total
    sin_theta, cos_theta = sincos(theta)
    mean_x, mean_y, sum_sin, sum_cos = _weighted_sums(jnp.stack([x, y, sin_theta, cos_theta]), wn)
    mean_theta = jnp.arctan2(sum_sin, sum_cos)
    dev = (x - mean_x, y - mean_y, wrap_angle(theta - mean_theta))
    cov = jnp.stack([jnp.stack([jnp.sum(wn * a * b) for b in dev]) for a in dev])
    return Estimate(jnp.stack([mean_x, mean_y, mean_theta]), cov, total / jnp.sum(w))
