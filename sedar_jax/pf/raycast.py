"""Semantic raycasting: march a ray to the first stopping cell (SeDAR Sec. III-D).

Fixed-budget sphere tracing on the ray-stop distance field (range_libc's
``RayMarching``), made exact on the grid: from a point in cell c, with D the
centre-to-centre distance (cells) from c to the nearest stopping cell, no stopping cell
lies within ``D - sqrt(2)`` of the point, so that step is safe. Near obstacles that
bound is <= 0 and the ray instead advances to the next cell boundary (one DDA step), so
no cell is ever skipped: the first stopping cell found is the one an exact grid
traversal finds, up to ties at cell corners. A fixed ``fori_loop`` budget is used
because a vmapped ``while_loop`` waits for its slowest lane anyway.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jax import Array

from sedar_jax.fields import MapFields
from sedar_jax.pf.geometry import lookup, map_frame_to_cell

_SQRT2 = 1.4142135
_BOUNDARY_NUDGE = 1e-3  # cells: step just past a boundary so the next cell is entered


def cast_ray(
    fields: MapFields,
    u0: Array,
    v0: Array,
    dir_u: Array,
    dir_v: Array,
    max_range_cells: Array,
    num_steps: int,
) -> tuple[Array, Array, Array, Array]:
    """Cast one ray in the map frame (units: cells).

    Args:
        fields: map fields (uses ``ray_dist``).
        u0, v0: f32[] ray origin in cells from the map's lower-left corner.
        dir_u, dir_v: f32[] unit direction in the map frame.
        max_range_cells: f32[] beyond this distance the ray is a miss.
        num_steps: static step budget.

    Returns:
        ``(distance, row, col, hit)``: distance travelled (cells), the cell where the
        ray stopped and whether it stopped on a stopping cell within range. ``hit`` is
        False when the ray left the map, passed ``max_range_cells`` or ran out of steps.
    """
    inv_u = jnp.where(dir_u != 0, 1.0 / jnp.where(dir_u != 0, dir_u, 1.0), jnp.inf)
    inv_v = jnp.where(dir_v != 0, 1.0 / jnp.where(dir_v != 0, dir_v, 1.0), jnp.inf)

    def march(_: int, carry: tuple[Array, Array, Array]) -> tuple[Array, Array, Array]:
        t, done, hit = carry
        u, v = u0 + t * dir_u, v0 + t * dir_v
        row, col, inside = map_frame_to_cell(fields, u, v)
        clearance = lookup(fields.ray_dist, row, col, inside, 0.0)
        in_range = t <= max_range_cells
        stops_here = inside & (clearance <= 0.0)
        hit = hit | (~done & stops_here & in_range)
        done = done | stops_here | ~inside | ~in_range
        # Distance to the next cell boundary along the ray (one DDA step).
        frac_u, frac_v = u - jnp.floor(u), v - jnp.floor(v)
        to_u = jnp.where(dir_u > 0, (1.0 - frac_u) * inv_u, -frac_u * inv_u)
        to_v = jnp.where(dir_v > 0, (1.0 - frac_v) * inv_v, -frac_v * inv_v)
        boundary_step = jnp.minimum(jnp.abs(to_u), jnp.abs(to_v)) + _BOUNDARY_NUDGE
        step = jnp.maximum(clearance - _SQRT2, boundary_step)
        return jnp.where(done, t, t + step), done, hit

    init = (jnp.zeros((), jnp.float32), jnp.zeros((), bool), jnp.zeros((), bool))
    t, _, hit = jax.lax.fori_loop(0, num_steps, march, init)
    row, col, _ = map_frame_to_cell(fields, u0 + t * dir_u, v0 + t * dir_v)
    return t, row, col, hit
