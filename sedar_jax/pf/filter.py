"""The SeDAR particle filter: initialisation, one jitted step, a whole sequence as a scan.

One filter update (Probabilistic Robotics' MCL, Table 8.2, with AMCL's refinements):

1. accumulate odometry; update only after ``update_min_d`` / ``update_min_a`` of motion
   (or when forced, e.g. on frame 0), as AMCL does;
2. sample the motion model per particle, apply the ghost-factor prior along the motion;
3. weight by the sensor model (log space), normalise (uniform fallback, never NaN);
4. augmented MCL: track short/long-term average likelihoods (alpha_fast/alpha_slow);
5. estimate = heaviest cluster of the weighted cloud;
6. resample (every ``resample_interval`` updates or when ESS is low), injecting random
   free-space poses with probability max(0, 1 - w_fast / w_slow), and adapt the active
   particle count by KLD sampling within a fixed capacity.

State and info are NamedTuples of arrays; the PRNG key is an explicit argument of every
random function; ``build_step(config)`` captures only static configuration, so changing
a :class:`FilterParams` value never recompiles.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax import Array

from sedar_jax.config import FilterConfig, FilterParams
from sedar_jax.fields import MapFields
from sedar_jax.pf import kld
from sedar_jax.pf.estimate import best_cluster
from sedar_jax.pf.geometry import cell_centre_to_world, compose, wrap_angle
from sedar_jax.pf.motion import MOTION_MODELS, log_ghost_prior_at, log_ghost_prior_path, motion_noise
from sedar_jax.pf.ray_doors import (
    door_share,
    door_shares,
    initial_door_counts,
    learn_door_counts,
    num_doors,
    shut_share,
)
from sedar_jax.pf.resample import (
    RESAMPLERS,
    adaptive_exponent,
    effective_sample_size,
    normalise_log_weights,
    scan_outlier_mixture,
)
from sedar_jax.pf.sensors import BeamTables, Scan, beam_indices, beam_tables, count_terms, log_likelihoods


class FilterState(NamedTuple):
    """Carry of the filter (fixed shapes; N = capacity).

    Attributes:
        pose: f32[N, 3] particles, map frame.
        log_weight: f32[N] normalised log weights, -inf on inactive slots.
        num_active: i32[] live slots are ``arange(N) < num_active``.
        log_w_slow, log_w_fast: f32[] augmented-MCL running averages (log), NaN = unset.
        odom_since_update: f32[3] motion since the last update, in that update's base frame.
        updates_since_resample: i32[].
        num_updates: i32[] filter updates so far.
        estimate: f32[3] best-cluster pose at the last update.
        covariance: f32[3, 3] its covariance.
        cluster_weight: f32[] its weight share.
        door_counts: f32[M, 2] ``ray_doors="learn"``: per door of the map, rays that met
            it and saw a door, and rays that met it, slowly forgotten
            (:func:`~sedar_jax.pf.ray_doors.learn_door_counts`); unused otherwise.
    """

    pose: Array
    log_weight: Array
    num_active: Array
    log_w_slow: Array
    log_w_fast: Array
    odom_since_update: Array
    updates_since_resample: Array
    num_updates: Array
    estimate: Array
    covariance: Array
    cluster_weight: Array
    door_counts: Array


class FrameInput(NamedTuple):
    """One frame of input (stack along a leading T axis for :func:`build_run`).

    Attributes:
        odom_delta: f32[3] motion since the previous frame in its base frame
            (computed on the host in float64).
        label: i32[K] class id per column.
        range: f32[K] metres, NaN = none.
        force_update: bool[] run the sensor update whatever the motion (frame 0).
    """

    odom_delta: Array
    label: Array
    range: Array
    force_update: Array


class StepInfo(NamedTuple):
    """Per-frame diagnostics (the scan stacks them over T).

    Attributes:
        pose: f32[3] the estimate for this frame: last update's best cluster moved by
            the odometry since.
        covariance: f32[3, 3] of that cluster.
        cluster_weight: f32[] its weight share.
        updated: bool[] the filter update ran on this frame.
        resampled: bool[].
        num_active: i32[] live particles after the frame.
        ess: f32[] effective sample size before resampling (on updates; else carried).
        localised: bool[] confident estimate (needs no ground truth).
        fallback: bool[] every likelihood was zero / -inf: weights fell back to uniform.
        odom_jump: bool[] the frame's odometry step was a glitch and was dropped.
        no_terms: bool[] an update ran with no beam carrying a term (odometry only).
        inject_prob: f32[] augmented-MCL injection probability used in resampling.
        log_mean_likelihood: f32[] log of the weighted mean likelihood (model evidence);
            NaN on a frame without an update (compare infos with ``equal_nan=True``).
        rays_unfinished: i32[] rays (``rays`` mode) that ran out of step budget and
            scored as misses.
        exponent: f32[] the tempering exponent the update used (0 without an update).
        door_seen: f32[] the share of rays meeting a door that saw one, after the
            frame (``ray_doors="learn"``; its starting value under other models).
            With a ``label_confusion``, learn's thresholds apply to it corrected for
            the segmenter's door recall (:func:`~sedar_jax.pf.ray_doors.shut_share`).
    """

    pose: Array
    covariance: Array
    cluster_weight: Array
    updated: Array
    resampled: Array
    num_active: Array
    ess: Array
    localised: Array
    fallback: Array
    odom_jump: Array
    no_terms: Array
    inject_prob: Array
    log_mean_likelihood: Array
    rays_unfinished: Array
    exponent: Array
    door_seen: Array


def _pad(values: Array, length: int, fill: float) -> Array:
    """Pad ``values`` along axis 0 to ``length`` with ``fill``."""
    extra = length - values.shape[0]
    if extra == 0:
        return values
    filler = jnp.full((extra, *values.shape[1:]), fill, values.dtype)
    return jnp.concatenate([values, filler])


def kld_tiers(config: FilterConfig) -> tuple[int, ...]:
    """Particle-count tiers the update may run at: capacity, capacity / 2, ... while at
    least ``min_particles`` and 4096 (at most 3 tiers; just the capacity without KLD or
    with ``config.particle_tiers`` off).

    KLD shrinks the live count once the filter converges, but shapes are static: the
    update is compiled once per tier and runs on the smallest tier that holds every
    live particle, so a converged 50k-capacity filter pays for 25k, not 50k.
    """
    tiers = [config.capacity]
    while config.kld and config.particle_tiers and len(tiers) < 3:
        half = tiers[-1] // 2
        if half < max(config.min_particles, 4096):
            break
        tiers.append(half)
    return tuple(tiers)


def _active_mask(capacity: int, num_active: Array) -> Array:
    return jnp.arange(capacity) < num_active


def _new_state(pose: Array, num_active: Array, config: FilterConfig, doors: int = 1) -> FilterState:
    active = _active_mask(config.capacity, num_active)
    log_w, _ = normalise_log_weights(jnp.zeros(config.capacity), active)
    est = best_cluster(pose, log_w, config.cluster_radius)
    nan = jnp.float32(jnp.nan)
    return FilterState(
        pose=pose,
        log_weight=log_w,
        num_active=jnp.asarray(num_active, jnp.int32),
        log_w_slow=nan,
        log_w_fast=nan,
        odom_since_update=jnp.zeros(3, jnp.float32),
        updates_since_resample=jnp.int32(0),
        num_updates=jnp.int32(0),
        estimate=est.pose,
        covariance=est.covariance,
        cluster_weight=est.weight,
        door_counts=initial_door_counts(doors),
    )


def sample_free_poses(key: Array, fields: MapFields, num: int) -> Array:
    """f32[num, 3] poses uniform over ``fields.free_cells`` (uniform in each cell, any heading)."""
    k_cell, k_jitter, k_theta = jax.random.split(key, 3)
    idx = jax.random.randint(k_cell, (num,), 0, fields.free_cells.shape[0])
    cells = fields.free_cells[idx]
    cx, cy = cell_centre_to_world(fields, cells[:, 0], cells[:, 1])
    jitter = (jax.random.uniform(k_jitter, (num, 2)) - 0.5) * fields.resolution
    c, s = jnp.cos(fields.origin[2]), jnp.sin(fields.origin[2])
    x = cx + c * jitter[:, 0] - s * jitter[:, 1]
    y = cy + s * jitter[:, 0] + c * jitter[:, 1]
    theta = jax.random.uniform(k_theta, (num,), minval=-jnp.pi, maxval=jnp.pi)
    return jnp.stack([x, y, theta], axis=1).astype(jnp.float32)


def init_global(
    key: Array, fields: MapFields, config: FilterConfig, num_particles: int | None = None
) -> FilterState:
    """Particles uniform over the building's free space (``num_particles`` of them active,
    default the whole capacity)."""
    num = config.capacity if num_particles is None else num_particles
    pose = sample_free_poses(key, fields, config.capacity)
    return _new_state(pose, jnp.int32(num), config, num_doors(fields))


def init_gaussian(
    key: Array,
    mean: Array,
    std: Array,
    config: FilterConfig,
    num_particles: int | None = None,
    doors: int = 1,
) -> FilterState:
    """Particles ~ N(mean, diag(std^2)) (theta wrapped); the paper's room-level start
    uses std (2 m, 2 m, 2 rad). ``doors``: the map's number of doors for
    ``ray_doors="learn"`` (:func:`~sedar_jax.pf.ray_doors.num_doors`)."""
    num = config.capacity if num_particles is None else num_particles
    noise = jax.random.normal(key, (config.capacity, 3)) * jnp.asarray(std, jnp.float32)[None, :]
    pose = jnp.asarray(mean, jnp.float32)[None, :] + noise
    pose = pose.at[:, 2].set(wrap_angle(pose[:, 2]))
    return _new_state(pose, jnp.int32(num), config, doors)


def _gated(acc: Array, params: FilterParams) -> Array:
    # Each component separately, as nav2; here in the base frame at the last update
    # (nav2: the odometry frame, so 0.25 m straight ahead at a 45 deg heading does not
    # pass its 0.25 m threshold).
    return (
        (jnp.abs(acc[0]) > params.update_min_d)
        | (jnp.abs(acc[1]) > params.update_min_d)
        | (jnp.abs(wrap_angle(acc[2])) > params.update_min_a)
    )


def odometry_glitch(delta: Array, jump_d: Array | float, jump_a: Array | float) -> Array:
    """bool[...]: which odometry steps f32[..., 3] (dx, dy m, dtheta rad) the filter
    drops as glitches rather than moving by them: a translation over ``jump_d`` m, a
    turn over ``jump_a`` rad, or a non-finite component."""
    delta = jnp.asarray(delta, jnp.float32)
    finite = jnp.all(jnp.isfinite(delta), axis=-1)
    delta = jnp.where(jnp.isfinite(delta), delta, 0.0)
    too_far = jnp.hypot(delta[..., 0], delta[..., 1]) > jump_d
    return too_far | (jnp.abs(delta[..., 2]) > jump_a) | ~finite


def build_step(config: FilterConfig, bearing: Array) -> Callable:
    """Make ``step(key, state, frame, fields, params[, tables]) -> (state, info)`` for
    ``config``. ``tables`` are :func:`~sedar_jax.pf.sensors.beam_tables` of the same
    params; when omitted the step builds them (a run builds them once instead).

    Args:
        config: static configuration.
        bearing: f32[K] column bearings of the sequence (rad, sensor frame). Static in
            shape; the subsampled beam indices are fixed here (AMCL's max_beams).
    """
    num_columns = int(np.asarray(bearing).shape[0])
    indices = beam_indices(num_columns, config.max_beams)
    bearing = jnp.asarray(bearing, jnp.float32)
    sample_motion = MOTION_MODELS[config.motion_model]
    resampler = RESAMPLERS[config.resampler]
    capacity = config.capacity

    def motion_and_prior(
        key: Array, state: FilterState, delta: Array, fields: MapFields, params: FilterParams
    ) -> tuple[Array, Array]:
        # One draw for the whole cloud: per-particle key splitting costs more than the model.
        size = state.pose.shape[0]
        noise = motion_noise(key, size)
        moved = jax.vmap(sample_motion, in_axes=((0, 0, 0), 0, None, None))(
            noise, state.pose, delta, params.alphas
        )
        if not config.use_ghost_prior:
            return moved, jnp.zeros(size)
        if config.ghost_along_path:
            prior = log_ghost_prior_path(
                fields, state.pose, moved, params.ghost_factor, config.ghost_path_samples
            )
        else:
            prior = log_ghost_prior_at(fields, moved[:, 0], moved[:, 1], params.ghost_factor)
        return moved, prior

    def resample(
        key: Array, pose: Array, log_w: Array, inject_prob: Array, fields: MapFields, params: FilterParams
    ) -> tuple[Array, Array, Array]:
        k_pick, k_inject, k_free, k_perm = jax.random.split(key, 4)
        picked = pose[resampler(k_pick, log_w, capacity)]

        def inject_random_poses() -> Array:
            inject = jax.random.uniform(k_inject, (capacity,)) < inject_prob
            return jnp.where(inject[:, None], sample_free_poses(k_free, fields, capacity), picked)

        # Drawn inside the branch: the usual update injects nothing and draws nothing.
        picked = jax.lax.cond(inject_prob > 0, inject_random_poses, lambda: picked)
        if config.kld:
            picked = kld.shuffle(k_perm, picked)
            num_active = kld.adaptive_count(picked, params.pf_err, params.pf_z, config.min_particles)
        else:
            num_active = jnp.int32(capacity)
        active = _active_mask(capacity, num_active)
        new_log_w = jnp.where(active, -jnp.log(num_active.astype(jnp.float32)), -jnp.inf)
        return picked, new_log_w, num_active

    def update_prefix(
        size: int,
        key: Array,
        state: FilterState,
        acc: Array,
        scan: Scan,
        fields: MapFields,
        params: FilterParams,
        tables: BeamTables,
    ) -> tuple[FilterState, tuple]:
        """The filter update on the first ``size`` slots (all live ones); resampling
        refills the whole capacity."""
        k_motion, k_resample = jax.random.split(key)
        state = state._replace(pose=state.pose[:size], log_weight=state.log_weight[:size])
        active = _active_mask(size, state.num_active)
        moved, log_prior = motion_and_prior(k_motion, state, acc, fields, params)
        learns_doors = config.mode == "rays" and config.ray_doors == "learn"
        if learns_doors and state.door_counts.shape[0] != num_doors(fields):
            raise ValueError(
                f"the state counts {state.door_counts.shape[0]} doors, the map has {num_doors(fields)}: "
                "init_gaussian(..., doors=num_doors(fields))"
            )
        # learn's thresholds apply to the share of door rays whose door is shut.
        door_shut = shut_share(door_shares(state.door_counts), fields, params)
        sensed = log_likelihoods(fields, params, moved, scan, config, tables, door_shut)
        log_lik, rays_unfinished = sensed.log_lik, sensed.rays_unfinished
        # Tempering: 60 columns of one camera are far from independent, and their plain
        # product makes the weights collapse onto a handful of particles at once.
        log_lik = jnp.where(jnp.isnan(log_lik), -jnp.inf, log_lik)
        log_prior_w = jnp.where(active, state.log_weight + log_prior, -jnp.inf)
        exponent = adaptive_exponent(
            log_prior_w, log_lik, params.likelihood_exponent, params.tempering_min_ess
        )
        log_lik = jnp.where(jnp.isneginf(log_lik), -jnp.inf, exponent * log_lik)
        log_w_unnorm = state.log_weight + log_prior + log_lik
        robust_lik = scan_outlier_mixture(log_lik, active, params.scan_outlier_share)
        log_w, fell_back = normalise_log_weights(state.log_weight + log_prior + robust_lik, active)

        # Augmented MCL (Probabilistic Robotics Table 8.3), in log space. A frame whose
        # scan carries no term (every range NaN, say) says nothing about the fit: it
        # scores every particle log 1 = 0 and would drag both averages towards 1, so it
        # leaves them alone (nav2 has no update at all without a scan).
        num_terms = count_terms(fields, params, scan, config.mode)
        log_w_avg = jax.nn.logsumexp(jnp.where(active, log_w_unnorm, -jnp.inf))
        first = jnp.isnan(state.log_w_slow)
        has_terms = num_terms > 0

        def running(log_old: Array, alpha: Array) -> Array:
            mixed = jnp.logaddexp(jnp.log1p(-alpha) + log_old, jnp.log(alpha) + log_w_avg)
            mixed = jnp.where(alpha > 0, mixed, log_old)
            fresh = jnp.where(first | ~jnp.isfinite(log_old), log_w_avg, mixed)
            return jnp.where(has_terms, fresh, log_old)

        log_w_slow = running(state.log_w_slow, params.alpha_slow)
        log_w_fast = running(state.log_w_fast, params.alpha_fast)
        ratio = jnp.exp(jnp.clip(log_w_fast - log_w_slow, -80.0, 80.0))
        both_finite = jnp.isfinite(log_w_slow) & jnp.isfinite(log_w_fast)
        inject_prob = jnp.where(both_finite, jnp.clip(1.0 - ratio, 0.0, params.max_inject), 0.0)

        door_counts = state.door_counts
        if learns_doors:
            door_counts = learn_door_counts(door_counts, log_w, sensed.door_codes, params.door_rate)

        est = best_cluster(moved, log_w, config.cluster_radius)
        ess = effective_sample_size(log_w)
        due = ((state.updates_since_resample + 1) % config.resample_interval) == 0
        low_ess = ess < params.resample_ess_ratio * state.num_active.astype(jnp.float32)
        do_resample = due | low_ess
        new_pose, new_log_w, new_active = jax.lax.cond(
            do_resample,
            lambda: resample(k_resample, moved, log_w, inject_prob, fields, params),
            lambda: (_pad(moved, capacity, 0.0), _pad(log_w, capacity, -jnp.inf), state.num_active),
        )
        new_state = FilterState(
            pose=new_pose,
            log_weight=new_log_w,
            num_active=new_active,
            log_w_slow=log_w_slow,
            log_w_fast=log_w_fast,
            odom_since_update=jnp.zeros(3, jnp.float32),
            updates_since_resample=jnp.where(do_resample, 0, state.updates_since_resample + 1),
            num_updates=state.num_updates + 1,
            estimate=est.pose,
            covariance=est.covariance,
            cluster_weight=est.weight,
            door_counts=door_counts,
        )
        extra = (do_resample, ess, fell_back, inject_prob, log_w_avg, rays_unfinished, exponent)
        return new_state, extra

    tiers = kld_tiers(config)

    def update(
        key: Array,
        state: FilterState,
        acc: Array,
        scan: Scan,
        fields: MapFields,
        params: FilterParams,
        tables: BeamTables,
    ) -> tuple[FilterState, tuple]:
        if len(tiers) == 1:
            return update_prefix(capacity, key, state, acc, scan, fields, params, tables)
        # The smallest tier that holds every live particle (tiers are decreasing).
        tier = jnp.sum(jnp.asarray(tiers) >= state.num_active) - 1
        branches = [functools.partial(update_prefix, size) for size in tiers]
        return jax.lax.switch(tier, branches, key, state, acc, scan, fields, params, tables)

    def skip(
        key: Array,
        state: FilterState,
        acc: Array,
        scan: Scan,
        fields: MapFields,
        params: FilterParams,
        tables: BeamTables,
    ) -> tuple[FilterState, tuple]:
        ess = effective_sample_size(state.log_weight)
        extra = (
            jnp.zeros((), bool),
            ess,
            jnp.zeros((), bool),
            jnp.float32(0.0),
            jnp.float32(jnp.nan),
            jnp.int32(0),
            jnp.float32(0.0),
        )
        return state._replace(odom_since_update=acc), extra

    def step(
        key: Array,
        state: FilterState,
        frame: FrameInput,
        fields: MapFields,
        params: FilterParams,
        tables: BeamTables | None = None,
    ) -> tuple[FilterState, StepInfo]:
        if tables is None:
            tables = beam_tables(fields, params, config)
        delta = jnp.where(jnp.isfinite(frame.odom_delta), frame.odom_delta, 0.0).astype(jnp.float32)
        jump = odometry_glitch(frame.odom_delta, params.odom_jump_d, params.odom_jump_a)
        delta = jnp.where(jump, jnp.zeros(3), delta)
        acc = compose(state.odom_since_update, delta)
        scan = Scan(
            cos_bearing=jnp.cos(bearing[indices]),
            sin_bearing=jnp.sin(bearing[indices]),
            label=frame.label[indices].astype(jnp.int32),
            range=frame.range[indices].astype(jnp.float32),
        )
        do_update = frame.force_update | _gated(acc, params)
        new_state, (resampled, ess, fell_back, inject_prob, log_avg, unfinished, exponent) = jax.lax.cond(
            do_update, update, skip, key, state, acc, scan, fields, params, tables
        )
        cov = new_state.covariance
        localised = (
            (new_state.cluster_weight >= params.localised_min_weight)
            & (jnp.sqrt(jnp.maximum(jnp.linalg.eigvalsh(cov[:2, :2])[-1], 0.0)) <= params.localised_max_std)
            & (jnp.sqrt(jnp.maximum(cov[2, 2], 0.0)) <= params.localised_max_yaw_std)
        )
        mode = config.mode
        no_terms = do_update & (count_terms(fields, params, scan, mode) == 0)
        info = StepInfo(
            pose=compose(new_state.estimate, new_state.odom_since_update),
            covariance=cov,
            cluster_weight=new_state.cluster_weight,
            updated=do_update,
            resampled=resampled,
            num_active=new_state.num_active,
            ess=ess,
            localised=localised,
            fallback=fell_back,
            odom_jump=jump,
            no_terms=no_terms,
            inject_prob=inject_prob,
            log_mean_likelihood=log_avg,
            rays_unfinished=unfinished,
            exponent=exponent,
            door_seen=door_share(new_state.door_counts),
        )
        return new_state, info

    return step


def build_run(config: FilterConfig, bearing: Array) -> Callable:
    """Make ``run(keys, state, frames, fields, params) -> (final_state, infos)``: a run of
    frames as one ``lax.scan`` (infos stacked over T; no T x N clouds are kept).

    ``keys`` holds one PRNG key per frame, so a sequence cut into chunks (for progress
    reports) gives the same answer as one scan over it.
    """
    step = build_step(config, bearing)

    def run(
        keys: Array, state: FilterState, frames: FrameInput, fields: MapFields, params: FilterParams
    ) -> tuple[FilterState, StepInfo]:
        # The per-cell beam scores depend on the params only: built once per run.
        tables = beam_tables(fields, params, config)

        def body(carry: FilterState, xs: tuple[Array, FrameInput]) -> tuple[FilterState, StepInfo]:
            k, frame = xs
            return step(k, carry, frame, fields, params, tables)

        return jax.lax.scan(body, state, (keys, frames))

    return run
