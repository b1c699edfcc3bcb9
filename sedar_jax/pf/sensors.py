"""SeDAR sensor models, each written for one particle, all in log space.

A scan is K columns, each (bearing, label, range): label 0 carries no label term and a
NaN range (or one at/over ``range_max``) carries no range term. Per-beam likelihoods
are AMCL's likelihood-field mixture ``z_hit * exp(-d^2 / (2 sigma^2)) + z_rand / range_max``
with d the (capped) distance-field value at the beam's end:

* ``amcl`` -- d from the occupancy field at the range endpoint (the baseline).
* ``range-label`` -- d from the *observed label's* field at the range endpoint, with the
  label's prior-derived sigma (paper: w_occ = 0, w_lbl = 1). A column without a range
  or without a label carries no term.
* ``range-combined`` -- per beam ``w_occ * p_range + w_lbl * p_label`` (paper 0.25 / 0.75);
  a ranged column with no label keeps its range term.
* ``rays`` -- range-less semantic raycasting: march to the first stopping cell and
  score the observed label's field there. A ray that leaves the map, runs out of steps
  or passes ``ray_max_range`` scores the capped (worst) distance, never "no term":
  otherwise particles looking out of the building would be rewarded.

Beams combine as a product (sum of logs) by default; ``amcl-cubes`` copies AMCL's ad-hoc
``1 + sum(p^3)`` on purpose, for like-for-like comparisons with the peer.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax import Array

from sedar_jax.config import FilterConfig, FilterParams
from sedar_jax.fields import MapFields
from sedar_jax.pf.geometry import compose, lookup, world_to_cell, world_to_map_frame


class Scan(NamedTuple):
    """One frame's SeDAR scan, already subsampled to the beams in use.

    Attributes:
        cos_bearing, sin_bearing: f32[K] of the column bearings (sensor frame).
        label: i32[K] class ids (0 = none).
        range: f32[K] metres, NaN = no range.
    """

    cos_bearing: Array
    sin_bearing: Array
    label: Array
    range: Array


def beam_indices(num_columns: int, max_beams: int) -> np.ndarray:
    """AMCL's beam subsampling: ``max_beams`` columns at step (K - 1) / (max_beams - 1)."""
    if max_beams >= num_columns:
        return np.arange(num_columns)
    if max_beams == 1:
        return np.zeros(1, np.int64)
    step = (num_columns - 1) / (max_beams - 1)
    return np.round(np.arange(max_beams) * step).astype(np.int64)


def make_scan(bearing: Array, label: Array, range_: Array, indices: np.ndarray) -> Scan:
    """Subsample a frame's columns and precompute the bearings' cos/sin."""
    b = bearing[indices]
    return Scan(jnp.cos(b), jnp.sin(b), label[indices].astype(jnp.int32), range_[indices])


def _gauss(distance: Array, sigma: Array) -> Array:
    return jnp.exp(-(distance * distance) / (2.0 * sigma * sigma))


def label_sigmas(fields: MapFields, params: FilterParams) -> Array:
    """f32[L] sigma per class slot: the override, else sigma_hit / sqrt(P(l))."""
    derived = params.sigma_hit / jnp.sqrt(jnp.maximum(fields.label_prior, 1e-12))
    return jnp.where(jnp.isnan(params.sigma_label), derived, params.sigma_label)


def _beam_directions(sensor_pose: Array, scan: Scan) -> tuple[Array, Array]:
    """World-frame unit directions f32[K] of each beam (angle-sum identity: the bearing
    trig is precomputed once per scan, only the heading's is per particle)."""
    c, s = jnp.cos(sensor_pose[2]), jnp.sin(sensor_pose[2])
    return c * scan.cos_bearing - s * scan.sin_bearing, s * scan.cos_bearing + c * scan.sin_bearing


def _label_slots(fields: MapFields, scan: Scan) -> tuple[Array, Array]:
    """Slot per beam and whether the beam carries a label term."""
    slot = fields.slot_of_id[jnp.clip(scan.label, 0, 255)]
    has_label = (slot >= 0) & fields.label_present[jnp.maximum(slot, 0)]
    return jnp.maximum(slot, 0), has_label


def _range_endpoints(sensor_pose: Array, scan: Scan, params: FilterParams) -> tuple[Array, Array, Array]:
    """Endpoint cells of ranged beams: (x, y, has_range)."""
    has_range = jnp.isfinite(scan.range) & (scan.range < params.range_max) & (scan.range >= 0)
    r = jnp.where(has_range, scan.range, 0.0)
    dx, dy = _beam_directions(sensor_pose, scan)
    return sensor_pose[0] + r * dx, sensor_pose[1] + r * dy, has_range


def _capped_lookup(fields: MapFields, grid: Array, x: Array, y: Array, cap: Array) -> Array:
    row, col, inside = world_to_cell(fields, x, y)
    return jnp.minimum(lookup(grid, row, col, inside, cap), cap)


def _label_distance(
    fields: MapFields, slot: Array, row: Array, col: Array, inside: Array, cap: Array
) -> Array:
    height, width = fields.occ_dist.shape
    d = fields.label_dist[slot, jnp.clip(row, 0, height - 1), jnp.clip(col, 0, width - 1)]
    return jnp.minimum(jnp.where(inside, d, cap), cap)


def beams_amcl(
    fields: MapFields, params: FilterParams, sensor_pose: Array, scan: Scan, config: FilterConfig
) -> tuple[Array, Array]:
    """Per-beam likelihood f32[K] and validity bool[K] of AMCL's likelihood field."""
    x, y, has_range = _range_endpoints(sensor_pose, scan, params)
    d = _capped_lookup(fields, fields.occ_dist, x, y, params.max_dist)
    p = params.z_hit * _gauss(d, params.sigma_hit) + params.z_rand / params.range_max
    return p, has_range


def _label_beam_terms(fields: MapFields, params: FilterParams, sensor_pose: Array, scan: Scan):
    x, y, has_range = _range_endpoints(sensor_pose, scan, params)
    slot, has_label = _label_slots(fields, scan)
    row, col, inside = world_to_cell(fields, x, y)
    d = _label_distance(fields, slot, row, col, inside, params.max_dist)
    sigma = label_sigmas(fields, params)[slot]
    p = params.z_hit * _gauss(d, sigma) + params.z_rand / params.range_max
    return p, has_range, has_label


def beams_range_label(
    fields: MapFields, params: FilterParams, sensor_pose: Array, scan: Scan, config: FilterConfig
) -> tuple[Array, Array]:
    """Range endpoint scored in the observed label's field (paper: w_occ 0, w_lbl 1)."""
    p, has_range, has_label = _label_beam_terms(fields, params, sensor_pose, scan)
    return p, has_range & has_label


def beams_range_combined(
    fields: MapFields, params: FilterParams, sensor_pose: Array, scan: Scan, config: FilterConfig
) -> tuple[Array, Array]:
    """``w_occ * p_range + w_lbl * p_label`` per ranged beam (p_range alone without a label)."""
    p_range, has_range = beams_amcl(fields, params, sensor_pose, scan, config)
    p_label, _, has_label = _label_beam_terms(fields, params, sensor_pose, scan)
    mixed = params.w_occ * p_range + params.w_lbl * p_label
    return jnp.where(has_label, mixed, p_range), has_range


def ray_origins(fields: MapFields, params: FilterParams, pose: Array, scan: Scan) -> tuple[Array, ...]:
    """Map-frame origin and directions (cells) of one particle's K rays."""
    sensor_pose = compose(pose, params.sensor_offset)
    dx, dy = _beam_directions(sensor_pose, scan)
    u0, v0 = world_to_map_frame(fields, sensor_pose[0], sensor_pose[1])
    cy, sy = jnp.cos(fields.origin[2]), jnp.sin(fields.origin[2])
    num = dx.shape[0]
    return jnp.full(num, u0), jnp.full(num, v0), cy * dx + sy * dy, -sy * dx + cy * dy


def score_ray_hits(
    fields: MapFields, params: FilterParams, scan: Scan, flat_index: Array, hit: Array
) -> tuple[Array, Array]:
    """Per-beam likelihood of one particle's K ray hits (the observed label's field at
    the hit cell; the capped worst value for a miss) and validity (has a label)."""
    slot, has_label = _label_slots(fields, scan)
    num_cells = fields.occ_dist.size
    d = fields.label_dist.reshape(-1)[slot * num_cells + flat_index]
    d = jnp.minimum(jnp.where(hit, d, params.max_dist), params.max_dist)
    sigma = label_sigmas(fields, params)[slot]
    p = params.z_hit * _gauss(d, sigma) + params.z_rand / params.range_max
    return p, has_label


def rays_log_likelihoods(
    fields: MapFields, params: FilterParams, poses: Array, scan: Scan, config: FilterConfig
) -> tuple[Array, Array]:
    """``rays`` mode for a batch: f32[N] log likelihoods and the unfinished-ray count.

    The per-particle parts (ray set-up, scoring) are vmapped; the march in between runs
    over all N * K rays at once so that it can compact unfinished rays between stages.
    """
    from sedar_jax.pf.raycast import cast_rays, default_stages, heading_bins, materialise

    # Per-particle origin and map-frame heading trig, computed once (see materialise):
    # every ray is then a few multiply-adds (the rotation of ray_origins, folded).
    sensor = jax.vmap(compose, in_axes=(0, None))(poses, params.sensor_offset)
    u0p, v0p = world_to_map_frame(fields, sensor[:, 0], sensor[:, 1])
    heading = sensor[:, 2] - fields.origin[2]
    u0p, v0p, c, s = materialise(u0p, v0p, jnp.cos(heading), jnp.sin(heading))
    du = c[:, None] * scan.cos_bearing[None, :] - s[:, None] * scan.sin_bearing[None, :]
    dv = s[:, None] * scan.cos_bearing[None, :] + c[:, None] * scan.sin_bearing[None, :]
    u0 = jnp.broadcast_to(u0p[:, None], du.shape)
    v0 = jnp.broadcast_to(v0p[:, None], du.shape)
    shape = u0.shape
    table = ray_bin = None
    if config.ray_method == "directional":
        if fields.ray_dir is None:
            raise ValueError(
                'ray_method="directional" needs MapFields.ray_dir: build_fields(..., ray_bins=32)'
            )
        table = fields.ray_dir
        # heading bins from angles (one atan2 per beam, not per ray)
        angle = heading[:, None] + jnp.arctan2(scan.sin_bearing, scan.cos_bearing)[None, :]
        ray_bin = heading_bins(angle.reshape(-1), table.shape[-1])
    hits = cast_rays(
        fields,
        u0.reshape(-1),
        v0.reshape(-1),
        du.reshape(-1),
        dv.reshape(-1),
        params.ray_max_range / fields.resolution,
        default_stages(config.ray_max_steps, config.ray_method),
        table,
        ray_bin,
    )
    p, valid = jax.vmap(score_ray_hits, in_axes=(None, None, None, 0, 0))(
        fields, params, scan, hits.flat_index.reshape(shape), hits.hit.reshape(shape)
    )
    log_lik = jax.vmap(aggregate, in_axes=(0, 0, None))(p, valid, config.beam_aggregation)
    return log_lik, hits.num_unfinished


BeamModel = Callable[[MapFields, FilterParams, Array, Scan, FilterConfig], tuple[Array, Array]]
SENSOR_MODELS: dict[str, BeamModel] = {
    "amcl": beams_amcl,
    "range-label": beams_range_label,
    "range-combined": beams_range_combined,
}
"""Range modes, one particle each; ``rays`` is batched (see :func:`rays_log_likelihoods`)."""


def get_sensor_model(mode: str) -> BeamModel:
    """The beam model of ``mode``; ValueError listing the valid names otherwise."""
    try:
        return SENSOR_MODELS[mode]
    except KeyError:
        valid = ", ".join([*SENSOR_MODELS, "rays"])
        raise ValueError(f"unknown range sensor mode {mode!r}; valid modes: {valid}") from None


def aggregate(p: Array, valid: Array, how: str) -> Array:
    """Combine per-beam likelihoods into one log likelihood (valid beams only)."""
    if how == "product":
        return jnp.sum(jnp.where(valid, jnp.log(p), 0.0))
    # AMCL's likelihood_field: p = 1 + sum(pz^3) -- copied from the peer on purpose.
    return jnp.log1p(jnp.sum(jnp.where(valid, p * p * p, 0.0)))


def log_likelihood(
    fields: MapFields, params: FilterParams, pose: Array, scan: Scan, config: FilterConfig
) -> Array:
    """Log likelihood f32[] of ``scan`` for one particle ``pose`` (base, map frame) in a
    range mode (``amcl``, ``range-label``, ``range-combined``)."""
    sensor_pose = compose(pose, params.sensor_offset)
    p, valid = get_sensor_model(config.mode)(fields, params, sensor_pose, scan, config)
    return aggregate(p, valid, config.beam_aggregation)


def log_likelihoods(
    fields: MapFields, params: FilterParams, poses: Array, scan: Scan, config: FilterConfig
) -> tuple[Array, Array]:
    """f32[N] log likelihoods of ``scan`` for particles ``poses`` f32[N, 3], and the
    number of rays that ran out of steps (always 0 in range modes)."""
    if config.mode == "rays":
        return rays_log_likelihoods(fields, params, poses, scan, config)
    log_lik = jax.vmap(log_likelihood, in_axes=(None, None, 0, None, None))(
        fields, params, poses, scan, config
    )
    return log_lik, jnp.int32(0)


def count_terms(fields: MapFields, params: FilterParams, scan: Scan, mode: str) -> Array:
    """Number of beams of ``scan`` that carry a term in ``mode`` (pose-independent)."""
    slot = fields.slot_of_id[jnp.clip(scan.label, 0, 255)]
    has_label = (slot >= 0) & fields.label_present[jnp.maximum(slot, 0)]
    has_range = jnp.isfinite(scan.range) & (scan.range < params.range_max) & (scan.range >= 0)
    valid = {
        "amcl": has_range,
        "range-label": has_range & has_label,
        "range-combined": has_range,
        "rays": has_label,
    }[mode]
    return jnp.sum(valid.astype(jnp.int32))
