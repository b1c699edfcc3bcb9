"""Planar pose algebra and map look-ups, for single poses (vmap for batches).

Poses are f32[3] (x, y in metres, theta in radians). Grids are in image order (row 0
at the top, largest y), exactly as map_server; see :mod:`sedar_jax.io.maps`.
"""

from __future__ import annotations

import jax.numpy as jnp
from jax import Array

from sedar_jax.fields import MapFields


def wrap_angle(angle: Array) -> Array:
    """Angle(s) wrapped into [-pi, pi)."""
    return (angle + jnp.pi) % (2 * jnp.pi) - jnp.pi


def compose(pose: Array, delta: Array) -> Array:
    """pose (+) delta: apply ``delta`` (expressed in ``pose``'s frame) to ``pose``."""
    c, s = jnp.cos(pose[2]), jnp.sin(pose[2])
    return jnp.stack(
        [
            pose[0] + c * delta[0] - s * delta[1],
            pose[1] + s * delta[0] + c * delta[1],
            wrap_angle(pose[2] + delta[2]),
        ]
    )


def world_to_map_frame(fields: MapFields, x: Array, y: Array) -> tuple[Array, Array]:
    """World (x, y) -> (u, v) in cells along the map's columns and up its rows,
    measured from the lower-left corner (continuous, not floored)."""
    c, s = jnp.cos(fields.origin[2]), jnp.sin(fields.origin[2])
    dx, dy = x - fields.origin[0], y - fields.origin[1]
    return (c * dx + s * dy) / fields.resolution, (-s * dx + c * dy) / fields.resolution


def map_frame_to_cell(fields: MapFields, u: Array, v: Array) -> tuple[Array, Array, Array]:
    """Continuous (u, v) in cells -> integer (row, col) and an inside-the-map flag."""
    height, width = fields.occ_dist.shape
    col = jnp.floor(u).astype(jnp.int32)
    row = (height - 1) - jnp.floor(v).astype(jnp.int32)
    inside = (col >= 0) & (col < width) & (row >= 0) & (row < height)
    return row, col, inside


def world_to_cell(fields: MapFields, x: Array, y: Array) -> tuple[Array, Array, Array]:
    """World (x, y) in metres -> (row, col, inside)."""
    u, v = world_to_map_frame(fields, x, y)
    return map_frame_to_cell(fields, u, v)


def lookup(grid: Array, row: Array, col: Array, inside: Array, outside_value: Array | float) -> Array:
    """grid[row, col], or ``outside_value`` where the cell is off the map."""
    height, width = grid.shape
    # A flat gather is ~2x faster than a 2-D one on XLA CPU.
    flat_index = jnp.clip(row, 0, height - 1) * width + jnp.clip(col, 0, width - 1)
    return jnp.where(inside, grid.reshape(-1)[flat_index], outside_value)


def cell_centre_to_world(fields: MapFields, row: Array, col: Array) -> tuple[Array, Array]:
    """Centre of cell (row, col) -> world (x, y)."""
    height = fields.occ_dist.shape[0]
    u = (col.astype(jnp.float32) + 0.5) * fields.resolution
    v = (height - row.astype(jnp.float32) - 0.5) * fields.resolution
    c, s = jnp.cos(fields.origin[2]), jnp.sin(fields.origin[2])
    return fields.origin[0] + c * u - s * v, fields.origin[1] + s * u + c * v
