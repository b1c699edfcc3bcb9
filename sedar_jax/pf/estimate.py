"""Pose estimate: mean and covariance of the heaviest mode (AMCL's best cluster).

AMCL clusters its kd-tree leaves and publishes the heaviest cluster's mean; the mean of
a multimodal cloud (two rooms at once) would sit in a wall between them. The jit-
friendly equivalent here, O(N):

1. histogram the weights on a grid of ``radius``-sized square bins (hashed into a
   fixed table, so its size does not depend on the map);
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

from sedar_jax.pf.geometry import sincos, wrap_angle

HASH_BITS = 16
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


def _slot(ix: Array, iy: Array) -> Array:
    h = (ix.astype(jnp.uint32) * jnp.uint32(73856093)) ^ (iy.astype(jnp.uint32) * jnp.uint32(19349663))
    return (h & jnp.uint32((1 << HASH_BITS) - 1)).astype(jnp.int32)


def _seed(xy: Array, w: Array, radius: float) -> Array:
    """f32[2]: the particle position with the heaviest 3 x 3 bin neighbourhood."""
    ix = jnp.floor(xy[:, 0] / radius).astype(jnp.int32)
    iy = jnp.floor(xy[:, 1] / radius).astype(jnp.int32)
    mass = jax.ops.segment_sum(w, _slot(ix, iy), num_segments=1 << HASH_BITS)
    around = jnp.zeros_like(w)
    for dx in (-1, 0, 1):
        for dy in (-1, 0, 1):
            around = around + mass[_slot(ix + dx, iy + dy)]
    # Only weighted particles may seed (inactive slots sit anywhere).
    return xy[jnp.argmax(jnp.where(w > 0, around, -1.0))]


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
    centre = _seed(poses[:, :2], w, radius)

    def member_weights(c: Array) -> Array:
        return jnp.where((x - c[0]) ** 2 + (y - c[1]) ** 2 <= r2, w, 0.0)

    def weighted_mean(weights: Array, total: Array) -> Array:
        safe = jnp.where(total > 0, total, 1.0)
        return jnp.stack([jnp.sum(weights * x), jnp.sum(weights * y)]) / safe

    for _ in range(MEAN_SHIFT_ITERATIONS):
        wm = member_weights(centre)
        total = jnp.sum(wm)
        centre = jnp.where(total > 0, weighted_mean(wm, total), centre)

    wm = member_weights(centre)
    total = jnp.sum(wm)
    # Fall back to the whole cloud if the disc is empty (cannot happen with a centre
    # taken from a weighted particle, but keeps the estimate finite by construction).
    wm = jnp.where(total > 0, wm, w)
    total = jnp.sum(wm)
    wn = wm / total
    mean_x, mean_y = jnp.sum(wn * x), jnp.sum(wn * y)
    sin_theta, cos_theta = sincos(theta)
    mean_theta = jnp.arctan2(jnp.sum(wn * sin_theta), jnp.sum(wn * cos_theta))
    dev = (x - mean_x, y - mean_y, wrap_angle(theta - mean_theta))
    cov = jnp.stack([jnp.stack([jnp.sum(wn * a * b) for b in dev]) for a in dev])
    return Estimate(jnp.stack([mean_x, mean_y, mean_theta]), cov, total / jnp.sum(w))
