"""Pose estimate: mean and covariance of the heaviest mode (AMCL's best cluster).

AMCL clusters its kd-tree leaves and publishes the heaviest cluster's mean; the mean of
a multimodal cloud (two rooms at once) would sit in a wall between them. The jit-
friendly equivalent here: draw a few candidate centres in proportion to weight
(deterministic systematic queries), measure the exact weight mass within
``radius`` of each, start at the heaviest and run a few mean-shift iterations with a
flat disc kernel. The cluster is every particle within ``radius`` of the final centre;
its weight is that mass. Zero-weight (inactive) particles never contribute.
"""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp
from jax import Array

from sedar_jax.pf.geometry import wrap_angle

NUM_CANDIDATES = 64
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


def _candidates(log_w: Array) -> Array:
    cdf = jnp.cumsum(jnp.exp(log_w))
    cdf = cdf / cdf[-1]
    queries = (0.5 + jnp.arange(NUM_CANDIDATES)) / NUM_CANDIDATES
    queries = jnp.minimum(queries, jnp.nextafter(cdf[-1], jnp.float32(0.0)))
    return jnp.searchsorted(cdf, queries, side="right")


def best_cluster(poses: Array, log_w: Array, radius: float) -> Estimate:
    """Estimate of the heaviest mode of a weighted cloud.

    Args:
        poses: f32[N, 3] particles (map frame).
        log_w: f32[N] normalised log weights (-inf = inactive).
        radius: metres, the mode's disc radius.

    Returns:
        The :class:`Estimate` (finite whenever the weights are normalised).
    """
    w = jnp.exp(log_w)
    xy = poses[:, :2]
    r2 = radius * radius
    centres = xy[_candidates(log_w)]
    d2 = jnp.sum((centres[:, None, :] - xy[None, :, :]) ** 2, axis=-1)
    mass = jnp.sum(jnp.where(d2 <= r2, w[None, :], 0.0), axis=1)
    centre = centres[jnp.argmax(mass)]

    def member_weights(c: Array) -> Array:
        return jnp.where(jnp.sum((xy - c) ** 2, axis=1) <= r2, w, 0.0)

    for _ in range(MEAN_SHIFT_ITERATIONS):
        wm = member_weights(centre)
        total = jnp.sum(wm)
        shifted = jnp.sum(wm[:, None] * xy, axis=0) / jnp.where(total > 0, total, 1.0)
        centre = jnp.where(total > 0, shifted, centre)

    wm = member_weights(centre)
    total = jnp.sum(wm)
    # Fall back to the whole cloud if the disc is empty (cannot happen with a centre
    # drawn from the cloud, but keeps the estimate finite by construction).
    wm = jnp.where(total > 0, wm, w)
    total = jnp.sum(wm)
    wn = wm / total
    mean_xy = jnp.sum(wn[:, None] * xy, axis=0)
    mean_theta = jnp.arctan2(jnp.sum(wn * jnp.sin(poses[:, 2])), jnp.sum(wn * jnp.cos(poses[:, 2])))
    dev = jnp.concatenate([xy - mean_xy, wrap_angle(poses[:, 2:3] - mean_theta)], axis=1)
    cov = (wn[:, None] * dev).T @ dev
    return Estimate(jnp.concatenate([mean_xy, mean_theta[None]]), cov, total / jnp.sum(w))
