"""Semantic raycasting: march rays to the first stopping cell (SeDAR Sec. III-D).

Sphere tracing on the ray-stop distance field (range_libc's ``RayMarching``), made
exact on the grid. ``fields.ray_dist`` holds, per cell, the smallest distance (cells)
from *any point of that cell* to any stopping cell (wall, window, door or occupied),
and -1 on stopping cells. From a point in cell c no stopping cell lies within
``ray_dist[c]``, so that step is safe; near obstacles it is 0 and the ray advances to
the next cell boundary instead (one DDA step), so no cell is ever skipped: the first
stopping cell found is the one an exact grid traversal finds, up to ties at corners.

A vmapped ``while_loop`` waits for its slowest lane, and a fixed ``fori_loop`` pays the
full budget for every ray; most rays stop within a few steps. So rays march in
*stages*: every ray takes the first stage's steps, then the unfinished ones are
compacted into a smaller fixed-size buffer for the next stage, and so on (static shapes
throughout). Rays that do not fit a stage's buffer, or outlast the total budget, are
counted as unfinished and score as misses; the count is reported per frame.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
from jax import Array

from sedar_jax.fields import MapFields

_BOUNDARY_NUDGE = 1e-3  # cells: step just past a boundary so the next cell is entered


class RayHits(NamedTuple):
    """Result of :func:`cast_rays` (all f32/i32/bool of the rays' shape, flattened).

    Attributes:
        distance: f32[R] distance travelled, cells.
        flat_index: i32[R] row * W + col of the cell where the ray stopped (clipped).
        hit: bool[R] stopped on a stopping cell within range.
        num_unfinished: i32[] rays that ran out of budget or buffer (scored as misses).
    """

    distance: Array
    flat_index: Array
    hit: Array
    num_unfinished: Array


def default_stages(max_steps: int) -> tuple[tuple[int, float], ...]:
    """Split a step budget into stages of (steps, share of rays that may take part).

    In the default office ~94 % of rays stop within 12-16 steps and 99.1 % within 32,
    99.9 % within 64. Compaction costs about as much as a few marching steps over all
    rays, so there are only three stages.
    """
    plan = ((12, 1.0), (20, 0.12), (max(max_steps - 32, 0), 0.02))
    stages, used = [], 0
    for steps, share in plan:
        take = min(steps, max_steps - used)
        if take > 0:
            stages.append((take, share))
            used += take
    return tuple(stages)


def _march(
    fields: MapFields,
    u0: Array,
    v0: Array,
    du: Array,
    dv: Array,
    max_cells: Array,
    t: Array,
    done: Array,
    hit: Array,
    num_steps: int,
) -> tuple[Array, Array, Array]:
    """Advance rays (arrays of any one shape) by ``num_steps`` marching steps."""
    height, width = fields.ray_dist.shape
    flat = fields.ray_dist.reshape(-1)
    inv_u = jnp.where(du != 0, 1.0 / jnp.where(du != 0, du, 1.0), jnp.inf)
    inv_v = jnp.where(dv != 0, 1.0 / jnp.where(dv != 0, dv, 1.0), jnp.inf)

    def step(_: int, carry: tuple[Array, Array, Array]) -> tuple[Array, Array, Array]:
        t, done, hit = carry
        u, v = u0 + t * du, v0 + t * dv
        fu, fv = jnp.floor(u), jnp.floor(v)
        col = fu.astype(jnp.int32)
        row = (height - 1) - fv.astype(jnp.int32)
        inside = (col >= 0) & (col < width) & (row >= 0) & (row < height)
        clearance = flat[jnp.clip(row * width + col, 0, height * width - 1)]
        in_range = t <= max_cells
        stops_here = inside & (clearance < 0.0)
        hit = hit | (~done & stops_here & in_range)
        done = done | stops_here | ~inside | ~in_range
        to_u = jnp.where(du > 0, (1.0 - (u - fu)) * inv_u, -(u - fu) * inv_u)
        to_v = jnp.where(dv > 0, (1.0 - (v - fv)) * inv_v, -(v - fv) * inv_v)
        boundary_step = jnp.minimum(jnp.abs(to_u), jnp.abs(to_v)) + _BOUNDARY_NUDGE
        return jnp.where(done, t, t + jnp.maximum(clearance, boundary_step)), done, hit

    return jax.lax.fori_loop(0, num_steps, step, (t, done, hit))


def _compact(mask: Array, size: int) -> Array:
    """i32[size]: indices of the first ``size`` True entries of ``mask``, padded with
    ``len(mask)`` (an out-of-bounds index that scatters drop)."""
    num = mask.shape[0]
    position = jnp.cumsum(mask.astype(jnp.int32)) - 1
    target = jnp.where(mask, position, size)
    return jnp.full(size, num, jnp.int32).at[target].set(jnp.arange(num, dtype=jnp.int32), mode="drop")


def cast_rays(
    fields: MapFields,
    u0: Array,
    v0: Array,
    du: Array,
    dv: Array,
    max_cells: Array,
    stages: tuple[tuple[int, float], ...],
) -> RayHits:
    """Cast R rays in the map frame (units: cells from the map's lower-left corner).

    Args:
        fields: map fields (uses ``ray_dist``).
        u0, v0: f32[R] ray origins.
        du, dv: f32[R] unit directions in the map frame.
        max_cells: f32[] beyond this distance a ray is a miss.
        stages: static (steps, share) pairs, see :func:`default_stages`.

    Returns:
        :class:`RayHits`. ``hit`` is False for rays that left the map, passed
        ``max_cells`` or ran out of steps.
    """
    num_rays = u0.shape[0]
    t = jnp.zeros(num_rays, jnp.float32)
    done = jnp.zeros(num_rays, bool)
    hit = jnp.zeros(num_rays, bool)
    for i, (steps, share) in enumerate(stages):
        if i == 0 or share >= 1.0:
            t, done, hit = _march(fields, u0, v0, du, dv, max_cells, t, done, hit, steps)
            continue
        size = max(1, min(num_rays, math.ceil(share * num_rays)))
        idx = _compact(~done, size)
        valid = idx < num_rays
        safe = jnp.minimum(idx, num_rays - 1)
        t_s, done_s, hit_s = _march(
            fields,
            u0[safe],
            v0[safe],
            du[safe],
            dv[safe],
            max_cells,
            t[safe],
            done[safe] | ~valid,
            hit[safe],
            steps,
        )
        t = t.at[idx].set(t_s, mode="drop")
        done = done.at[idx].set(done_s, mode="drop")
        hit = hit.at[idx].set(hit_s, mode="drop")
    height, width = fields.ray_dist.shape
    u, v = u0 + t * du, v0 + t * dv
    col = jnp.floor(u).astype(jnp.int32)
    row = (height - 1) - jnp.floor(v).astype(jnp.int32)
    flat_index = jnp.clip(row * width + col, 0, height * width - 1)
    return RayHits(t, flat_index, hit, jnp.sum(~done).astype(jnp.int32))
