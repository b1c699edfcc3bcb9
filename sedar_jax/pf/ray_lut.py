"""First-hit lookup table: semantic raycasting as one gather (``ray_method="lut"``).

range_libc's "giant lookup table" (and F3Loc's precomputed rays): for every cell and
every heading bin, the first stopping cell along the ray from the cell's centre in the
bin's central direction, found once by the exact marcher (:func:`cast_rays`). A query
then rounds its origin to a cell and its heading to a bin and reads the answer.

That rounding is the price: the origin moves by up to 0.7 cells and the heading by up
to half a bin (1.4 degrees at 128 bins), so a ray that grazes a corner or ends near a
label boundary can hit a neighbouring cell. ``bench/ray_agreement.py`` measures how
often the hit cell differs from the exact traversal; ``march`` and ``directional`` stay
the exact references.

Storage: u16 per (cell, bin), the distance from the cell centre to the middle of the
ray's chord through the hit cell, in units of 1 / ``scale`` cells, so that decoding it
along the bin direction lands inside that cell; ``LUT_MISS`` when the ray leaves the map
first. ``scale`` is as fine as the map's diagonal allows (at most ``MAX_SCALE``), so
only chords shorter than about 2 / scale cells (a ray clipping a corner) can decode
into a neighbour. H x W x B x 2 bytes (the office at 128 bins: 59 MB).

Building a table takes seconds to minutes (the office: about 10 s on 2 cores), so
besides the in-process cache each table is kept on disk, keyed by the map's stopping
cells, the bin count and ``TABLE_VERSION``: by default under
``~/.cache/sedar_jax/first_hit``, elsewhere with ``SEDAR_JAX_TABLE_CACHE=DIR``, not at
all with ``SEDAR_JAX_TABLE_CACHE=off``. A file that does not load as the expected
array is rebuilt and replaced; a cache that cannot be written is skipped with a
warning.
"""

from __future__ import annotations

import hashlib
import math
import os
import warnings
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
from jax import Array

from sedar_jax.fields import MapFields
from sedar_jax.io.atomic import atomic_write_with
from sedar_jax.pf.raycast import cast_rays, heading_bins

LUT_MISS = 65535
#: Bump when what a table holds changes (encoding, bin centres, the marcher's answer):
#: it is part of the on-disk cache key.
TABLE_VERSION = 1
#: Largest table ``Localiser`` builds; a bigger map falls back to "directional".
LUT_MAX_MB = 1024.0
MAX_SCALE = 256.0  # codes per cell, at most
_MAX_CODE = LUT_MISS - 1
# Marching plan while building: rays may cross the whole map, and a full chunk of
# cell-centre rays has more long ones than a particle cloud (stages as raycast's).
BUILD_STAGES = ((16, 1.0), (48, 0.25), (192, 0.06))


def bin_centres(num_bins: int) -> np.ndarray:
    """f64[B] central angle of each heading bin (rad, map frame): bin b covers
    [-pi + b w, -pi + (b + 1) w), w = 2 pi / B, as :func:`raycast.heading_bins`."""
    return -math.pi + (np.arange(num_bins) + 0.5) * (2.0 * math.pi / num_bins)


def _chord_middle(u0: Array, v0: Array, du: Array, dv: Array, t: Array) -> Array:
    """Distance to the middle of the ray's chord through the cell it stands in at ``t``
    (``t`` is just past the cell's entry boundary, see :func:`cast_rays`)."""
    u, v = u0 + t * du, v0 + t * dv
    fu, fv = jnp.floor(u), jnp.floor(v)

    def to_exit(x: Array, fx: Array, dx: Array) -> Array:
        gap = jnp.where(dx > 0, fx + 1.0 - x, fx - x)
        return jnp.where(dx != 0, gap / jnp.where(dx != 0, dx, 1.0), jnp.inf)

    return t + 0.5 * jnp.minimum(to_exit(u, fu, du), to_exit(v, fv, dv))


def table_megabytes(height: int, width: int, num_bins: int) -> float:
    """Size of the first-hit table of an H x W map with B bins, MB (2 bytes per entry)."""
    return height * width * num_bins * 2 / 2**20


def table_scale(height: int, width: int) -> float:
    """Codes per cell of a table for an H x W map: the whole diagonal fits in u16."""
    return float(min(MAX_SCALE, math.floor(_MAX_CODE / (math.hypot(height, width) + 2.0))))


def build_first_hit_table(
    fields: MapFields, num_bins: int = 128, chunk: int = 1 << 20
) -> tuple[np.ndarray, int]:
    """The u16[H, W, B] first-hit table of ``fields`` (see the module docstring; codes
    in 1 / :func:`table_scale` cells) and the number of entries whose build ray ran out
    of steps (stored as misses; reported).

    Rays are cast from every cell centre (stopping cells included: their entry is 0)
    with the exact marcher, ``chunk`` rays per call.
    """
    height, width = np.asarray(fields.ray_dist).shape
    angles = bin_centres(num_bins)
    cos_b = np.cos(angles).astype(np.float32)
    sin_b = np.sin(angles).astype(np.float32)
    max_cells = float(math.hypot(height, width) + 2.0)
    scale = table_scale(height, width)

    def cast(u0: Array, v0: Array, du: Array, dv: Array) -> tuple[Array, Array]:
        hits = cast_rays(fields, u0, v0, du, dv, jnp.float32(max_cells), BUILD_STAGES)
        mid = _chord_middle(u0, v0, du, dv, hits.distance)
        code = jnp.clip(jnp.round(mid * scale), 0, _MAX_CODE).astype(jnp.int32)
        return jnp.where(hits.hit, code, LUT_MISS), hits.num_unfinished

    cast_jit = jax.jit(cast)
    total = height * width * num_bins
    flat = np.arange(total, dtype=np.int64)
    out = np.empty(total, np.uint16)
    unfinished = 0
    for start in range(0, total, chunk):
        idx = flat[start : start + chunk]
        size = len(idx)
        if size < chunk:  # pad the last chunk: one compiled shape
            idx = np.concatenate([idx, np.zeros(chunk - size, np.int64)])
        cell, b = np.divmod(idx, num_bins)
        row, col = np.divmod(cell, width)
        u0 = (col + 0.5).astype(np.float32)
        v0 = (height - 1 - row + 0.5).astype(np.float32)
        codes, lost = cast_jit(u0, v0, cos_b[b], sin_b[b])
        out[start : start + size] = np.asarray(codes)[:size]
        unfinished += int(lost) if size == chunk else 0
    return out.reshape(height, width, num_bins), unfinished


def lookup_rays(
    table: Array,
    u0: Array,
    v0: Array,
    angle: Array,
    max_cells: Array,
) -> tuple[Array, Array, Array]:
    """Hit cell, hit flag and distance of rays (any shape) from the first-hit table.

    Args:
        table: u16[H, W, B] from :func:`build_first_hit_table`.
        u0, v0: f32 ray origins in cells from the map's lower-left corner.
        angle: f32 map-frame ray headings (rad).
        max_cells: f32[] beyond this distance a ray is a miss.

    Returns:
        (i32 flat index row * W + col of the hit cell, clipped; bool hit; f32 cells
        from the origin cell's centre to the middle of the hit cell's chord).
    """
    origin = _origin_cells(table, u0, v0)
    return _read_hits(table, origin, heading_bins(angle, table.shape[-1]), max_cells)


def _origin_cells(table: Array, u0: Array, v0: Array) -> tuple[Array, Array, Array, Array]:
    """(fu, fv, inside, cell) of ray origins (any shape): the floored map-frame
    position, whether it is on the map and its flat cell index (clipped)."""
    height, width, _ = table.shape
    fu, fv = jnp.floor(u0), jnp.floor(v0)
    col = fu.astype(jnp.int32)
    row = (height - 1) - fv.astype(jnp.int32)
    inside = (col >= 0) & (col < width) & (row >= 0) & (row < height)
    cell = jnp.clip(row, 0, height - 1) * width + jnp.clip(col, 0, width - 1)
    return fu, fv, inside, cell


def _read_hits(
    table: Array, origin: tuple[Array, Array, Array, Array], b: Array, max_cells: Array
) -> tuple[Array, Array, Array]:
    """Decode the table entries of origins ``origin`` (:func:`_origin_cells`, any shape
    broadcasting against the heading bins ``b``): (flat hit cell, hit, distance)."""
    height, width, num_bins = table.shape
    fu, fv, inside, cell = origin
    code = table.reshape(-1)[cell * num_bins + b].astype(jnp.int32)
    t = code.astype(jnp.float32) * (1.0 / table_scale(height, width))
    centre = bin_centres(num_bins)
    cu = fu + 0.5 + t * jnp.asarray(np.cos(centre), jnp.float32)[b]
    cv = fv + 0.5 + t * jnp.asarray(np.sin(centre), jnp.float32)[b]
    hit_col = jnp.floor(cu).astype(jnp.int32)
    hit_row = (height - 1) - jnp.floor(cv).astype(jnp.int32)
    flat = jnp.clip(hit_row, 0, height - 1) * width + jnp.clip(hit_col, 0, width - 1)
    hit = inside & (code != LUT_MISS) & (t <= max_cells)
    return flat, hit, t


def lookup_particle_rays(
    table: Array,
    u0: Array,
    v0: Array,
    heading: Array,
    bearing: Array,
    max_cells: Array,
) -> tuple[Array, Array, Array]:
    """:func:`lookup_rays` for the K rays of each of n particles (a scan's beams):
    the same answers, with the origin cell worked out once per particle. (Computing
    the table index apart, or in particle chunks, as the range modes do, measured
    slower here: the table gather misses the cache either way.)

    Args:
        table: u16[H, W, B].
        u0, v0: f32[n] sensor positions in cells from the map's lower-left corner.
        heading: f32[n] map-frame sensor headings (rad).
        bearing: f32[K] beam bearings (rad, sensor frame).
        max_cells: f32[].

    Returns:
        (i32[n, K] flat hit cells, bool[n, K] hit, f32[n, K] distance in cells).
    """
    origin = tuple(a[:, None] for a in _origin_cells(table, u0, v0))
    b = heading_bins(heading[:, None] + bearing[None, :], table.shape[-1])
    return _read_hits(table, origin, b, max_cells)


_CACHE: dict[tuple[str, int], np.ndarray] = {}
_CACHE_SIZE = 2


def table_cache_dir() -> Path | None:
    """Where first-hit tables are kept on disk (None: not at all); see the module doc."""
    setting = os.environ.get("SEDAR_JAX_TABLE_CACHE")
    if setting is None:
        return Path.home() / ".cache" / "sedar_jax" / "first_hit"
    if setting.strip().lower() in ("", "off", "0", "none"):
        return None
    return Path(setting)


def _load_cached(path: Path, shape: tuple[int, int, int]) -> np.ndarray | None:
    """The table stored at ``path`` if it is a u16 array of ``shape``, else None."""
    if not path.is_file():
        return None
    try:
        table = np.load(path, allow_pickle=False)
    except (OSError, ValueError, EOFError):
        return None
    if not isinstance(table, np.ndarray) or table.dtype != np.uint16 or table.shape != shape:
        return None
    return table


def _store(path: Path, table: np.ndarray) -> None:
    try:
        atomic_write_with(path, lambda handle: np.save(handle, table))
    except OSError as error:
        warnings.warn(f"ray_lut: cannot cache the first-hit table in {path.parent}: {error}", stacklevel=3)


def first_hit_table(fields: MapFields, num_bins: int) -> np.ndarray:
    """The first-hit table of ``fields``: from memory, from the disk cache, or built
    (and then cached in both)."""
    stop = np.ascontiguousarray(np.asarray(fields.ray_dist) < 0)
    digest = hashlib.sha256(stop.tobytes() + str(stop.shape).encode()).hexdigest()
    key = (digest, num_bins)
    if key in _CACHE:
        return _CACHE[key]
    shape = (stop.shape[0], stop.shape[1], num_bins)
    directory = table_cache_dir()
    path = None if directory is None else directory / f"{digest[:40]}-b{num_bins}-v{TABLE_VERSION}.npy"
    table = None if path is None else _load_cached(path, shape)
    if table is None:
        table, unfinished = build_first_hit_table(fields, num_bins)
        if unfinished:
            warnings.warn(
                f"ray_lut: {unfinished} of {table.size} table rays ran out of steps and count as misses",
                stacklevel=3,
            )
        if path is not None:
            _store(path, table)
    while len(_CACHE) >= _CACHE_SIZE:
        _CACHE.pop(next(iter(_CACHE)))
    _CACHE[key] = table
    return table


def attach_first_hit_table(fields: MapFields, num_bins: int) -> MapFields:
    """``fields`` with ``ray_lut`` set (:func:`first_hit_table`: built once per map and
    bin count, kept on disk and for the last two maps of this process, as a demo or a
    sweep makes several Localisers on one map)."""
    return fields._replace(ray_lut=jnp.asarray(first_hit_table(fields, num_bins)))
