"""Planar pose algebra and map look-ups, for single poses (vmap for batches).

Poses are f32[3] (x, y in metres, theta in radians). Grids are in image order (row 0
at the top, largest y), exactly as map_server; see :mod:`sedar_jax.io.maps`.
"""

from __future__ import annotations

import math

import jax.numpy as jnp
from jax import Array

from sedar_jax.fields import MapFields


def wrap_angle(angle: Array) -> Array:
    """Angle(s) wrapped into [-pi, pi).

    A floor instead of ``%``: XLA CPU computes a float remainder one element at a
    time (about 13 ns each), the floor vectorises. The two selects catch the angles
    that the rounded division puts one turn off, just past either end.
    """
    two_pi = jnp.float32(2.0 * math.pi)
    pi = jnp.float32(math.pi)
    turns = jnp.floor((angle + pi) * jnp.float32(0.5 / math.pi))
    wrapped = angle - two_pi * turns
    wrapped = jnp.where(wrapped < -pi, wrapped + two_pi, wrapped)
    return jnp.where(wrapped >= pi, wrapped - two_pi, wrapped)


# Cody-Waite split of pi / 2 (Cephes sinf's split of pi / 4, doubled: the first parts
# have few significant bits, so that quadrant * part is exact for the quadrants of
# |angle| < 1e5) and minimax polynomials on [-pi / 4, pi / 4] (Cephes sinf / cosf).
_PIO2_PARTS = (1.5703125, 4.837512969970703125e-4, 7.54978995489188216e-8)
_SIN_COEFFS = (-1.9515295891e-4, 8.3321608736e-3, -1.6666654611e-1)
_COS_COEFFS = (2.443315711809948e-5, -1.388731625493765e-3, 4.166664568298827e-2)


def sincos(angle: Array) -> tuple[Array, Array]:
    """(sin, cos) of float32 angles (rad), within 1e-7 of the exact values for
    |angle| < 1e5 (XLA's own: 3e-8); finite but inaccurate beyond (where float32
    resolves an angle to no better than 0.008 rad anyway), NaN for NaN or inf.

    Pure arithmetic, so XLA CPU vectorises it: about 4x faster than ``jnp.sin`` plus
    ``jnp.cos``, which run one element at a time there; per-particle trigonometry was
    a fifth of a filter update.
    """
    angle = jnp.asarray(angle, jnp.float32)
    quadrant = jnp.round(angle * jnp.float32(2.0 / math.pi))
    r = angle
    for part in _PIO2_PARTS:
        r = r - quadrant * jnp.float32(part)
    # |r| <= pi / 4 whenever the reduction is exact; the clip keeps huge angles finite.
    r = jnp.clip(r, -1.0, 1.0)
    r2 = r * r
    sin_poly = jnp.float32(_SIN_COEFFS[0])
    cos_poly = jnp.float32(_COS_COEFFS[0])
    for a, b in zip(_SIN_COEFFS[1:], _COS_COEFFS[1:], strict=True):
        sin_poly = sin_poly * r2 + jnp.float32(a)
        cos_poly = cos_poly * r2 + jnp.float32(b)
    sin_r = r + r * r2 * sin_poly
    cos_r = 1.0 - 0.5 * r2 + r2 * r2 * cos_poly
    q = quadrant.astype(jnp.int32) & 3
    odd = (q & 1) == 1
    sin = jnp.where(odd, cos_r, sin_r)
    cos = jnp.where(odd, sin_r, cos_r)
    return jnp.where(q >= 2, -sin, sin), jnp.where((q == 1) | (q == 2), -cos, cos)


def compose(pose: Array, delta: Array) -> Array:
    """pose (+) delta: apply ``delta`` (expressed in ``pose``'s frame) to ``pose``."""
    s, c = sincos(pose[2])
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


def padded_cell_index(fields: MapFields, u: Array, v: Array) -> Array:
    """i32 flat index into a framed table (:attr:`~sedar_jax.pf.sensors.BeamTables.padded`,
    :attr:`~sedar_jax.fields.MapFields.ghost_cost`) of the cell holding map-frame point
    (u, v) (cells from the lower-left corner): the cell itself when it is on the map, a
    frame cell when not. The same cell as :func:`map_frame_to_cell` wherever that one
    is inside."""
    height, width = fields.occ_dist.shape
    col = jnp.clip(jnp.floor(u), -1.0, width).astype(jnp.int32) + 1
    row = height - jnp.clip(jnp.floor(v), -1.0, height).astype(jnp.int32)
    return row * (width + 2) + col


def cell_centre_to_world(fields: MapFields, row: Array, col: Array) -> tuple[Array, Array]:
    """Centre of cell (row, col) -> world (x, y)."""
    height = fields.occ_dist.shape[0]
    u = (col.astype(jnp.float32) + 0.5) * fields.resolution
    v = (height - row.astype(jnp.float32) - 0.5) * fields.resolution
    c, s = jnp.cos(fields.origin[2]), jnp.sin(fields.origin[2])
    return fields.origin[0] + c * u - s * v, fields.origin[1] + s * u + c * v
