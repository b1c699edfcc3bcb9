"""First-person RGB, depth and label frames rendered from a semantic floorplan.

A column-wise raycaster (Wolfenstein-style, vectorised in numpy): for every image column
one ray is cast over the map grid with an exact grid traversal (Amanatides & Woo 1987)
to the first wall, door or window cell, then the column is filled from the hit distance
alone, since the optical axis is horizontal and all surfaces are vertical:

* wall: floor to ceiling;
* door: floor to ``door_h``, wall ('lintel') above;
* window: ``sill_h`` to ``window_top``, wall below and above;
* floor below, ceiling above; furniture boxes (not in the map, label 0) occlude.

Appearance is randomised per building (textures drawn from one generator for every
class, so colour alone cannot tell a door from a wall) and per frame (exposure, gamma,
white balance, vignetting, blur, sensor noise). Depth is a Kinect-like z-depth.

Image class ids (canonical, before mapping to a sequence's ids): 0 other, 1 wall,
2 door, 3 window, 4 floor, 5 ceiling.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path

import cv2
import numpy as np

from sedar_jax.errors import InputError
from sedar_jax.io.maps import FREE, SemanticMap
from segmentation.camera import Camera

OTHER, WALL, DOOR, WINDOW, FLOOR, CEILING = range(6)
CLASS_NAMES = ("other", "wall", "door", "window", "floor", "ceiling")
NUM_CLASSES = len(CLASS_NAMES)
TEX_SIZE = 64
# camera heights random_style can build a room around (ceiling >= camera + 1 m, <= 3.4 m)
MIN_CAMERA_HEIGHT_M, MAX_CAMERA_HEIGHT_M = 0.2, 2.0

# material slots of a style
M_WALL0, M_WALL1, M_DOOR, M_WINDOW, M_FLOOR, M_CEIL, M_DFRAME, M_WFRAME, M_SKIRT, M_HANDLE = range(10)
M_FURN0 = 10
NUM_FURN_TEX = 3
M_VOID = M_FURN0 + NUM_FURN_TEX
NUM_MATERIALS = M_VOID + 1
#: ``Style.wall_block`` of a building whose wall texture changes only at corners
CORNERS_ONLY = 1 << 30


def canonical_lut(semantic_map: SemanticMap) -> np.ndarray:
    """u8[256]: map class id -> canonical id, by class *name* (unknown names -> 0)."""
    lut = np.zeros(256, np.uint8)
    by_name = {"wall": WALL, "door": DOOR, "window": WINDOW}
    for cid, name in semantic_map.classes.items():
        lut[cid] = by_name.get(name, OTHER)
    return lut


# ----------------------------------------------------------------------------- raycasting


@dataclass(frozen=True)
class ColumnHits:
    """What each column's ray hit.

    Attributes:
        distance: f64[K] planar distance to the hit along the ray, metres (max_range when none).
        label: u8[K] canonical class of the hit cell (0 when none or unnamed).
        hit: bool[K] the ray hit a solid cell within max_range.
        side: i8[K] 0 if it crossed a cell boundary of constant map x (u), 1 for constant y (v).
        along: f64[K] coordinate of the hit along the face, metres (for texturing).
        row, col: i64[K] the hit cell (clipped into the map when there is no hit).
    """

    distance: np.ndarray
    label: np.ndarray
    hit: np.ndarray
    side: np.ndarray
    along: np.ndarray
    row: np.ndarray
    col: np.ndarray


def solid_mask(semantic_map: SemanticMap) -> np.ndarray:
    """bool[H, W]: cells a ray stops at (anything not free, and labelled cells such as doors)."""
    return (semantic_map.occupancy != FREE) | (semantic_map.labels != 0)


def cast_columns(
    semantic_map: SemanticMap,
    pose: tuple[float, float, float],
    bearings: np.ndarray,
    max_range: float = 30.0,
    solid: np.ndarray | None = None,
) -> ColumnHits:
    """Cast one ray per bearing from ``pose`` to the first solid map cell (exact grid traversal).

    A ray that starts inside a solid cell (a robot standing in a doorway) passes through
    the solid run it starts in and stops at the next one.

    Args:
        semantic_map: the floorplan.
        pose: (x, y, theta) of the camera, metres / radians, world frame.
        bearings: f[K] ray bearings relative to theta, radians, positive to the left.
        max_range: rays stop here, metres.
        solid: optional precomputed :func:`solid_mask`.
    """
    m = semantic_map
    res, H, W = m.resolution, m.height, m.width
    solid = solid_mask(m) if solid is None else solid
    ox, oy, yaw = m.origin
    c, s = math.cos(yaw), math.sin(yaw)
    x, y, th = (float(v) for v in pose)
    gx = (c * (x - ox) + s * (y - oy)) / res
    gy = (-s * (x - ox) + c * (y - oy)) / res
    a = th - yaw + np.asarray(bearings, np.float64)
    dx, dy = np.cos(a), np.sin(a)
    K = a.shape[0]
    ix = np.full(K, math.floor(gx), np.int64)
    iy = np.full(K, math.floor(gy), np.int64)
    stepx = np.where(dx > 0, 1, -1)
    stepy = np.where(dy > 0, 1, -1)
    with np.errstate(divide="ignore", invalid="ignore"):
        tdx = np.where(dx == 0, np.inf, np.abs(1.0 / dx))
        tdy = np.where(dy == 0, np.inf, np.abs(1.0 / dy))
        tmx = np.where(dx == 0, np.inf, np.where(dx > 0, ix + 1 - gx, gx - ix) * tdx)
        tmy = np.where(dy == 0, np.inf, np.where(dy > 0, iy + 1 - gy, gy - iy) * tdy)

    def lookup(ixs: np.ndarray, iys: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        inb = (ixs >= 0) & (ixs < W) & (iys >= 0) & (iys < H)
        out = np.zeros(ixs.shape, bool)
        out[inb] = solid[H - 1 - iys[inb], ixs[inb]]
        return out, inb

    start_solid, _ = lookup(ix[:1], iy[:1])
    skip = np.full(K, bool(start_solid[0]))
    t = np.zeros(K)
    side = np.zeros(K, np.int8)
    hit = np.zeros(K, bool)
    active = np.arange(K)
    t_max = max_range / res
    for _ in range(int(2 * t_max) + 8):
        if active.size == 0:
            break
        xs = tmx[active] < tmy[active]
        ax, ay = active[xs], active[~xs]
        t[ax] = tmx[ax]
        ix[ax] += stepx[ax]
        tmx[ax] += tdx[ax]
        side[ax] = 0
        t[ay] = tmy[ay]
        iy[ay] += stepy[ay]
        tmy[ay] += tdy[ay]
        side[ay] = 1
        sol, inb = lookup(ix[active], iy[active])
        sk = skip[active]
        skip[active] = sk & sol
        stop_hit = sol & ~sk & (t[active] <= t_max)
        hit[active[stop_hit]] = True
        done = stop_hit | ~inb | (t[active] > t_max)
        active = active[~done]
    t = np.where(hit, t, t_max)
    along = np.where(side == 0, gy + t * dy, gx + t * dx) * res
    row = np.clip(H - 1 - iy, 0, H - 1)
    col = np.clip(ix, 0, W - 1)
    label = np.where(hit, canonical_lut(m)[m.labels[row, col]], 0).astype(np.uint8)
    return ColumnHits(t * res, label, hit, side, along, row, col)


def opening_extent(
    semantic_map: SemanticMap, hits: ColumnHits, max_len_m: float = 4.0
) -> tuple[np.ndarray, np.ndarray]:
    """Distance from each hit point to the two ends of its door/window run along the face.

    Returns:
        (to_lo, to_hi): f64[K] metres to the run's end in the -along / +along direction
        (both inf for columns whose hit is not a door or window).
    """
    m = semantic_map
    res, H, W = m.resolution, m.height, m.width
    n = max(2, int(max_len_m / res))
    to_lo = np.full(hits.label.shape, np.inf)
    to_hi = np.full(hits.label.shape, np.inf)
    sel = np.nonzero(hits.hit & ((hits.label == DOOR) | (hits.label == WINDOW)))[0]
    if sel.size == 0:
        return to_lo, to_hi
    row, col, side = hits.row[sel], hits.col[sel], hits.side[sel]
    own = m.labels[row, col]
    k = np.arange(1, n + 1)
    # along-face axis: map y (rows, decreasing row = increasing y) for side 0, map x for side 1
    dr = np.where(side == 0, -1, 0)[:, None]
    dc = np.where(side == 0, 0, 1)[:, None]
    gpos = hits.along[sel] / res  # continuous along coordinate, cells
    idx = np.where(side == 0, (H - 1 - row), col).astype(np.float64)
    ends = []
    for sign in (-1, 1):
        rr = row[:, None] + sign * k[None, :] * dr
        cc = col[:, None] + sign * k[None, :] * dc
        inb = (rr >= 0) & (rr < H) & (cc >= 0) & (cc < W)
        same = np.zeros(rr.shape, bool)
        same[inb] = m.labels[rr[inb], cc[inb]] == np.broadcast_to(own[:, None], rr.shape)[inb]
        first = np.where(same.all(axis=1), n + 1, np.argmin(same, axis=1) + 1)
        ends.append(first)
    lo_edge = idx - ends[0] + 1
    hi_edge = idx + ends[1]
    to_lo[sel] = (gpos - lo_edge) * res
    to_hi[sel] = (hi_edge - gpos) * res
    return np.maximum(to_lo, 0.0), np.maximum(to_hi, 0.0)


# ----------------------------------------------------------------------------- appearance


def _random_colour(rng: np.random.Generator) -> np.ndarray:
    h = rng.uniform(0, 180)
    s = rng.choice([rng.uniform(0, 0.15), rng.uniform(0.1, 0.6), rng.uniform(0.4, 1.0)], p=[0.45, 0.35, 0.2])
    v = rng.uniform(0.25, 1.0)
    hsv = np.array([[[h, s * 255, v * 255]]], np.float32)
    return cv2.cvtColor(hsv.astype(np.uint8), cv2.COLOR_HSV2RGB)[0, 0].astype(np.float32) / 255.0


def make_texture(rng: np.random.Generator, size: int = TEX_SIZE) -> np.ndarray:
    """f32[size, size, 3] in [0, 1]: one random tileable-ish texture (solid, noise, stripes,
    bricks, planks, tiles, checker, gradient), for any class."""
    kind = rng.choice(
        ["solid", "noise", "stripes", "bricks", "planks", "tiles", "checker", "gradient"],
        p=[0.22, 0.16, 0.12, 0.1, 0.12, 0.12, 0.06, 0.1],
    )
    c1 = _random_colour(rng)
    c2 = (
        np.clip(c1 * rng.uniform(0.6, 1.2) + rng.normal(0, 0.08, 3), 0, 1)
        if rng.random() < 0.7
        else _random_colour(rng)
    )
    yy, xx = np.mgrid[0:size, 0:size].astype(np.float32) / size
    if kind == "solid":
        w = np.zeros((size, size), np.float32)
    elif kind == "noise":
        g = rng.random((size // 8, size // 8)).astype(np.float32)
        w = cv2.resize(g, (size, size), interpolation=cv2.INTER_CUBIC)
    elif kind == "stripes":
        period = int(rng.choice([2, 4, 8]))
        coord = xx if rng.random() < 0.6 else yy
        w = (np.floor(coord * period * 2) % 2).astype(np.float32)
    elif kind == "bricks":
        rows = int(rng.choice([4, 8]))
        r = np.floor(yy * rows)
        bx = (xx * rows / 2 + 0.5 * (r % 2)) % 1.0
        by = (yy * rows) % 1.0
        w = ((bx < 0.06) | (by < 0.1)).astype(np.float32)
    elif kind == "planks":
        n = int(rng.choice([4, 8, 16]))
        coord, other = (yy, xx) if rng.random() < 0.5 else (xx, yy)
        plank = np.floor(coord * n)
        grain = 0.5 + 0.5 * np.sin(other * rng.uniform(10, 40) + plank * 1.7 + 3 * np.sin(coord * 20))
        w = 0.5 * grain * (1 - ((coord * n) % 1.0 < 0.08)) + ((coord * n) % 1.0 < 0.08)
    elif kind == "tiles":
        n = int(rng.choice([2, 4, 8]))
        w = (((xx * n) % 1.0 < 0.06) | ((yy * n) % 1.0 < 0.06)).astype(np.float32)
    elif kind == "checker":
        n = int(rng.choice([2, 4]))
        w = ((np.floor(xx * n * 2) + np.floor(yy * n * 2)) % 2).astype(np.float32)
    else:
        w = yy if rng.random() < 0.5 else xx
    tex = c1[None, None] * (1 - w[..., None]) + c2[None, None] * w[..., None]
    tex = tex + rng.normal(0, rng.uniform(0.0, 0.05), tex.shape).astype(np.float32)
    return np.clip(tex, 0, 1).astype(np.float32)


def make_outdoor_texture(rng: np.random.Generator, size: int = TEX_SIZE) -> np.ndarray:
    """f32[size, size, 3]: a view outside (sky gradient, horizon, ground, building blocks),
    often brighter than the room; row 0 is the top. Mostly used on windows, sometimes on
    walls (murals, posters) so that it does not give windows away by colour."""
    yy = np.linspace(0, 1, size, dtype=np.float32)[:, None, None]
    sky_a = np.clip(_random_colour(rng) * 0.3 + np.array([0.6, 0.75, 0.95]) * rng.uniform(0.6, 1.0), 0, 1)
    sky_b = np.clip(sky_a + rng.uniform(0.0, 0.25), 0, 1)
    tex = np.broadcast_to(sky_a * (1 - yy) + sky_b * yy, (size, size, 3)).copy()
    horizon = int(size * rng.uniform(0.35, 0.85))
    ground = _random_colour(rng) * rng.uniform(0.4, 0.9)
    tex[horizon:] = ground + rng.normal(0, 0.06, (size - horizon, size, 3))
    for _ in range(int(rng.integers(0, 6))):
        w = int(rng.integers(size // 10, size // 2))
        c0 = int(rng.integers(0, size - w))
        top = int(rng.integers(size // 8, max(size // 8 + 1, horizon)))
        tex[top:horizon, c0 : c0 + w] = _random_colour(rng) * rng.uniform(0.5, 1.0)
    blob = cv2.resize(rng.random((4, 4)).astype(np.float32), (size, size), interpolation=cv2.INTER_CUBIC)
    tex = tex * (1.0 + 0.15 * (blob[..., None] - 0.5)) * rng.uniform(1.0, 1.5)
    return np.clip(tex, 0, 1).astype(np.float32)


@dataclass(frozen=True)
class Box:
    """A furniture box (not in the map): map-aligned extent in metres, height, texture slot."""

    u0: float
    v0: float
    u1: float
    v1: float
    top: float
    material: int


@dataclass(frozen=True)
class Style:
    """One building's geometry heights (metres) and appearance.

    Attributes:
        ceiling_h, door_h, sill_h, window_top: surface heights above the floor, metres.
        frame_w: door and window frame width, metres (0 = no frame).
        skirt_h: skirting board height, metres (0 = none).
        mullion: whether windows wider than 1.1 m get a vertical bar.
        handle_side: +1 or -1, which side of a door the handle is on.
        textures: f32[NUM_MATERIALS, S, S, 3] texture tiles.
        scales: f32[NUM_MATERIALS] metres per tile.
        side_shade: brightness of faces of constant map y relative to those of constant x.
        falloff: light falloff coefficient, 1/m^2.
        ambient: ambient fraction of the light in [0, 1].
        wall_block: cells per block when picking one of the two wall textures (a huge
            block: the texture changes only with the face's orientation, at corners).
        window_glow: 0 lights windows like the walls; > 0 makes them emissive at this
            brightness (daylight through the glass, brighter than the room).
        boxes: furniture.
    """

    ceiling_h: float
    door_h: float
    sill_h: float
    window_top: float
    frame_w: float
    skirt_h: float
    mullion: bool
    handle_side: int
    textures: np.ndarray
    scales: np.ndarray
    side_shade: float
    falloff: float
    ambient: float
    wall_block: int
    boxes: tuple[Box, ...] = field(default_factory=tuple)
    window_glow: float = 0.0


def free_space(semantic_map: SemanticMap, clearance_m: float) -> np.ndarray:
    """bool[H, W]: free, unlabelled cells at least ``clearance_m`` from any solid cell,
    inside the building where that is known (``meta["inside"]``, else not reachable from
    the map border without crossing a solid cell)."""
    solid = solid_mask(semantic_map)
    free = (~solid).astype(np.uint8)
    dist = cv2.distanceTransform(np.pad(free, 1), cv2.DIST_L2, 5)[1:-1, 1:-1] * semantic_map.resolution
    inside = semantic_map.meta.get("inside") if isinstance(semantic_map.meta, dict) else None
    if inside is None:
        _n, comp = cv2.connectedComponents(free, connectivity=4)
        border = np.unique(np.concatenate([comp[0], comp[-1], comp[:, 0], comp[:, -1]]))
        inside = (free > 0) & ~np.isin(comp, border)
        if not inside.any():
            inside = free > 0
    return inside & (dist >= clearance_m)


def random_boxes(
    semantic_map: SemanticMap, rng: np.random.Generator, camera_h: float, density: float = 0.06
) -> tuple[Box, ...]:
    """Furniture boxes in free space: about ``density`` boxes per square metre of room."""
    ok = free_space(semantic_map, 0.15)
    # keep boxes out of doorways: no box within 1.0 m of a door cell
    door = canonical_lut(semantic_map)[semantic_map.labels] == DOOR
    if door.any():
        far = cv2.distanceTransform((~door).astype(np.uint8), cv2.DIST_L2, 5) * semantic_map.resolution
        ok &= far > 1.0
    rows, cols = np.nonzero(ok)
    area = rows.size * semantic_map.resolution**2
    n = int(rng.poisson(density * area)) if rows.size else 0
    res, H = semantic_map.resolution, semantic_map.height
    boxes = []
    for _ in range(n):
        k = int(rng.integers(rows.size))
        cu, cv = (cols[k] + 0.5) * res, (H - rows[k] - 0.5) * res
        hw, hh = rng.uniform(0.15, 0.9), rng.uniform(0.15, 0.6)
        if rng.random() < 0.5:
            hw, hh = hh, hw
        top = float(rng.choice([rng.uniform(0.3, 0.9), rng.uniform(0.7, 2.0)]))
        # shrink until the whole box lies on acceptable cells
        for _ in range(4):
            r0, r1 = int(H - (cv + hh) / res), int(H - (cv - hh) / res)
            c0, c1 = int((cu - hw) / res), int((cu + hw) / res)
            if (
                r0 >= 0
                and c0 >= 0
                and r1 < H
                and c1 < semantic_map.width
                and ok[r0 : r1 + 1, c0 : c1 + 1].all()
            ):
                boxes.append(
                    Box(cu - hw, cv - hh, cu + hw, cv + hh, top, M_FURN0 + int(rng.integers(NUM_FURN_TEX)))
                )
                break
            hw, hh = hw * 0.6, hh * 0.6
    return tuple(boxes)


def _luma(tex: np.ndarray) -> float:
    return float((tex.reshape(-1, 3) @ np.array([0.299, 0.587, 0.114], np.float32)).mean())


def _contrasting(
    tex: np.ndarray, wall: np.ndarray, inner: np.ndarray, rng: np.random.Generator, min_diff: float = 0.15
) -> np.ndarray:
    """``tex`` made lighter or darker until its mean luma differs from both neighbours by ``min_diff``."""
    lw, li, lt = _luma(wall), _luma(inner), _luma(tex)
    if abs(lt - lw) >= min_diff and abs(lt - li) >= min_diff:
        return tex
    lo, hi = min(lw, li), max(lw, li)
    candidates = [c for c in (lo - min_diff, hi + min_diff) if 0.03 <= c <= 0.97]
    if hi - lo >= 2 * min_diff:
        candidates.append((lo + hi) / 2)
    target = float(rng.choice(candidates)) if candidates else (0.03 if hi > 0.5 else 0.97)
    return np.clip(tex * (target / max(lt, 1e-3)), 0, 1).astype(np.float32)


def random_style(
    semantic_map: SemanticMap,
    rng: np.random.Generator,
    camera_h: float = 1.0,
    furniture: bool = True,
    outdoor_windows: float = 0.5,
    look_variety: float = 0.0,
) -> Style:
    """Draw one building's heights, textures, lighting and furniture.

    ``look_variety`` is the chance of a building drawn with the looks of session 18 (a
    training option; 0, the default and what evaluation renders, draws exactly the
    styles of before): windows glowing with daylight, wall textures that change only at
    corners, and four doors in ten without a frame, so that a door close-up must be told
    from the wall by its own panel; half of those buildings also get everyday looks
    (:func:`_everyday_textures`).

    ``outdoor_windows`` is the chance that the building's windows show a view outside
    (:func:`make_outdoor_texture`) rather than a texture from the common generator; the
    same views also land on walls, doors and furniture now and then.

    Heights keep the horizon meaningful: sill below and window top above the camera,
    doors and the ceiling above it.
    """
    textures = np.stack([make_texture(rng) for _ in range(NUM_MATERIALS)])
    if rng.random() < 0.5:
        textures[M_WALL1] = textures[M_WALL0]
    # sometimes a door or window shares the wall's texture: only geometry and frames tell them apart
    if rng.random() < 0.12:
        textures[M_DOOR] = textures[M_WALL0]
    if rng.random() < 0.08:
        textures[M_WINDOW] = textures[M_WALL0]
    textures[M_VOID] = 0.02
    scales = rng.uniform(0.4, 2.5, NUM_MATERIALS).astype(np.float32)
    scales[M_DFRAME] = scales[M_WFRAME] = scales[M_HANDLE] = 1.0
    ceiling_h = float(rng.uniform(max(2.3, camera_h + 1.0), 3.4))
    # frames (architraves) contrast with the wall around them, as they mostly do in buildings
    for frame_slot, inner in ((M_DFRAME, M_DOOR), (M_WFRAME, M_WINDOW)):
        textures[frame_slot] = _contrasting(textures[frame_slot], textures[M_WALL0], textures[inner], rng)
    if rng.random() < outdoor_windows:
        textures[M_WINDOW] = make_outdoor_texture(rng)
        scales[M_WINDOW] = rng.uniform(1.2, 2.5)
    for slot in (M_WALL1, M_DOOR, M_FURN0):
        if rng.random() < 0.08:
            textures[slot] = make_outdoor_texture(rng)
    door_h = float(rng.uniform(max(1.9, camera_h + 0.5), min(2.3, ceiling_h - 0.1)))
    sill_h = float(rng.uniform(min(0.3, camera_h - 0.2), max(0.35, camera_h - 0.15)))
    window_top = float(rng.uniform(max(camera_h + 0.4, 1.8), max(camera_h + 0.45, ceiling_h - 0.05)))
    style = Style(
        ceiling_h=ceiling_h,
        door_h=door_h,
        sill_h=sill_h,
        window_top=min(window_top, ceiling_h),
        frame_w=float(rng.choice([0.0, rng.uniform(0.04, 0.12)], p=[0.08, 0.92])),
        skirt_h=float(rng.choice([0.0, rng.uniform(0.05, 0.15)])),
        mullion=bool(rng.random() < 0.5),
        handle_side=int(rng.choice([-1, 1])),
        textures=textures,
        scales=scales,
        side_shade=float(rng.uniform(0.6, 1.0)),
        falloff=float(rng.uniform(0.0, 0.12)),
        ambient=float(rng.uniform(0.3, 0.8)),
        wall_block=int(rng.integers(20, 120)),
        boxes=random_boxes(semantic_map, rng, camera_h) if furniture else (),
    )
    # drawn after everything else, and only when asked, so the default stream is unchanged
    if look_variety > 0 and rng.random() < look_variety:
        if rng.random() < 0.5:
            textures = _everyday_textures(textures, rng)
        style = replace(
            style,
            textures=textures,
            window_glow=float(rng.uniform(1.1, 2.0)),
            wall_block=CORNERS_ONLY,
            frame_w=style.frame_w if rng.random() < 0.6 else 0.0,
        )
    return style


def _paint(rng: np.random.Generator, value: tuple[float, float], saturation: float) -> np.ndarray:
    """f32[S, S, 3]: a painted surface, one colour with faint roller noise."""
    hsv = np.array([[[rng.uniform(0, 180), rng.uniform(0, saturation) * 255, rng.uniform(*value) * 255]]])
    colour = cv2.cvtColor(hsv.astype(np.uint8), cv2.COLOR_HSV2RGB)[0, 0].astype(np.float32) / 255.0
    coarse = rng.random((8, 8)).astype(np.float32)
    noise = cv2.resize(coarse, (TEX_SIZE, TEX_SIZE), interpolation=cv2.INTER_CUBIC)
    tex = colour[None, None] * (1.0 + rng.uniform(0.0, 0.08) * (noise[..., None] - 0.5))
    return np.clip(tex, 0, 1).astype(np.float32)


def _everyday_textures(textures: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """The looks of an ordinary building, where appearance goes with the class: pale
    painted walls, wooden or painted doors, windows onto the outside."""
    textures = textures.copy()
    textures[M_WALL0] = _paint(rng, (0.6, 0.95), 0.15)
    textures[M_WALL1] = textures[M_WALL0] if rng.random() < 0.6 else _paint(rng, (0.5, 0.95), 0.3)
    if rng.random() < 0.6:  # wood: a patterned texture's grain in a brown of some shade
        door = make_texture(rng)
        for _ in range(8):  # a pattern, not a plain colour
            if door.std() > 0.02:
                break
            door = make_texture(rng)
        brown = np.array([0.55, 0.36, 0.2], np.float32) * rng.uniform(0.5, 1.3)
        textures[M_DOOR] = np.clip(door.mean(-1, keepdims=True) / max(door.mean(), 1e-3) * brown, 0, 1)
    else:
        textures[M_DOOR] = _paint(rng, (0.2, 0.9), 0.6)
    textures[M_WINDOW] = make_outdoor_texture(rng)
    for frame_slot, inner in ((M_DFRAME, M_DOOR), (M_WFRAME, M_WINDOW)):
        textures[frame_slot] = _contrasting(textures[frame_slot], textures[M_WALL0], textures[inner], rng)
    return textures


# ----------------------------------------------------------------------------- rendering


@dataclass(frozen=True)
class Frame:
    """One rendered frame.

    Attributes:
        rgb: u8[H, W, 3].
        depth: f32[H, W] z-depth, metres, exact (no noise, no range limits).
        labels: u8[H, W] canonical class ids (0 other, 1 wall, 2 door, 3 window, 4 floor, 5 ceiling).
    """

    rgb: np.ndarray
    depth: np.ndarray
    labels: np.ndarray


def _box_hits(boxes: tuple[Box, ...], ou: float, ov: float, a: np.ndarray) -> tuple[np.ndarray, ...]:
    """Slab test of every column ray against every box: (t_near, t_far, side), f64/i8[B, K]."""
    b = np.array([[bx.u0, bx.v0, bx.u1, bx.v1] for bx in boxes], np.float64)
    du, dv = np.cos(a)[None], np.sin(a)[None]
    with np.errstate(divide="ignore", invalid="ignore"):
        tu0, tu1 = (b[:, :1] - ou) / du, (b[:, 2:3] - ou) / du
        tv0, tv1 = (b[:, 1:2] - ov) / dv, (b[:, 3:4] - ov) / dv
    tu_n, tu_f = np.fmin(tu0, tu1), np.fmax(tu0, tu1)
    tv_n, tv_f = np.fmin(tv0, tv1), np.fmax(tv0, tv1)
    # parallel rays: inside the slab -> (-inf, inf), outside -> empty
    par_u = du == 0
    inside_u = (ou > b[:, :1]) & (ou < b[:, 2:3])
    tu_n = np.where(par_u, np.where(inside_u, -np.inf, np.inf), tu_n)
    tu_f = np.where(par_u, np.where(inside_u, np.inf, -np.inf), tu_f)
    par_v = dv == 0
    inside_v = (ov > b[:, 1:2]) & (ov < b[:, 3:4])
    tv_n = np.where(par_v, np.where(inside_v, -np.inf, np.inf), tv_n)
    tv_f = np.where(par_v, np.where(inside_v, np.inf, -np.inf), tv_f)
    t_near = np.maximum(tu_n, tv_n)
    t_far = np.minimum(tu_f, tv_f)
    side = np.where(tu_n > tv_n, 0, 1).astype(np.int8)
    return t_near, t_far, side


def render_frame(
    semantic_map: SemanticMap,
    pose: tuple[float, float, float],
    camera: Camera,
    style: Style,
    solid: np.ndarray | None = None,
) -> Frame:
    """Render the clean (un-augmented) frame seen from ``pose``.

    Args:
        semantic_map: the floorplan.
        pose: (x, y, theta) of the camera in the world frame, metres / radians.
        camera: intrinsics and mounting height.
        style: the building's heights, textures and furniture (:func:`random_style`).
        solid: optional precomputed :func:`solid_mask`.
    """
    Hi, Wi = camera.height, camera.width
    h = camera.height_m
    bearings = camera.bearings().astype(np.float64)
    hits = cast_columns(semantic_map, pose, bearings, solid=solid)
    cosb = np.cos(bearings)
    zcol = hits.distance * cosb  # z-depth of the column's surface
    v = np.arange(Hi, dtype=np.float64)[:, None]
    zh = h + (camera.cy - v) * zcol[None, :] / camera.fy  # height at the surface, metres
    lab_col = np.broadcast_to(hits.label[None, :], (Hi, Wi))
    to_lo, to_hi = opening_extent(semantic_map, hits)

    labels = np.full((Hi, Wi), WALL, np.uint8)
    labels[lab_col == OTHER] = OTHER
    is_door = (lab_col == DOOR) & (zh < style.door_h)
    is_win = (lab_col == WINDOW) & (zh >= style.sill_h) & (zh < style.window_top)
    labels[is_door] = DOOR
    labels[is_win] = WINDOW

    # materials and texture coordinates of the surface
    wall_var = ((hits.row // style.wall_block) * 7 + (hits.col // style.wall_block) * 13 + hits.side) % 2
    mat = np.broadcast_to((M_WALL0 + wall_var)[None, :], (Hi, Wi)).copy()
    tex_s = np.broadcast_to(hits.along[None, :], (Hi, Wi)).copy()
    tex_t = zh.copy()
    lo = np.broadcast_to(to_lo[None, :], (Hi, Wi))
    hi = np.broadcast_to(to_hi[None, :], (Hi, Wi))
    mat[is_door] = M_DOOR
    mat[is_win] = M_WINDOW
    tex_s[is_door | is_win] = lo[is_door | is_win]
    tex_t[is_win] -= style.sill_h
    if style.skirt_h > 0:
        mat[(labels == WALL) & (zh < style.skirt_h)] = M_SKIRT
    fw = style.frame_w
    if fw > 0:
        frame_d = is_door & ((lo < fw) | (hi < fw) | (zh > style.door_h - fw))
        mat[frame_d] = M_DFRAME
        edge_w = (lo < fw) | (hi < fw) | (zh < style.sill_h + fw) | (zh > style.window_top - fw)
        if style.mullion:
            with np.errstate(invalid="ignore"):
                edge_w |= ((lo + hi) > 1.1) & (np.abs(lo - (lo + hi) / 2) < fw / 2)
        mat[is_win & edge_w] = M_WFRAME
    handle_d = lo if style.handle_side < 0 else hi
    handle = is_door & (np.abs(handle_d - 0.1) < 0.05) & (np.abs(zh - 1.0) < 0.025) & (lo + hi > 0.5)
    mat[handle] = M_HANDLE
    no_hit = np.broadcast_to(~hits.hit[None, :], (Hi, Wi))
    mat[no_hit] = M_VOID
    labels[no_hit] = OTHER

    depth = np.broadcast_to(zcol[None, :], (Hi, Wi)).copy()
    side_col = np.broadcast_to(hits.side[None, :], (Hi, Wi))
    shade = np.where(side_col == 1, style.side_shade, 1.0)

    # floor and ceiling: z-depth of the plane point seen by each pixel
    ox, oy, yaw = semantic_map.origin
    c, s = math.cos(yaw), math.sin(yaw)
    ou = c * (pose[0] - ox) + s * (pose[1] - oy)
    ov = -s * (pose[0] - ox) + c * (pose[1] - oy)
    a = pose[2] - yaw + bearings
    with np.errstate(divide="ignore"):
        z_floor = np.where(v > camera.cy, h * camera.fy / (v - camera.cy), np.inf)
        z_ceil = np.where(v < camera.cy, (style.ceiling_h - h) * camera.fy / (camera.cy - v), np.inf)
    floor = zh < 0
    ceil = zh >= style.ceiling_h
    for mask, zplane, cls, m_id in ((floor, z_floor, FLOOR, M_FLOOR), (ceil, z_ceil, CEILING, M_CEIL)):
        zp = np.broadcast_to(zplane, (Hi, Wi))
        r = zp / cosb[None, :]
        labels[mask] = cls
        mat[mask] = m_id
        depth[mask] = zp[mask]
        tex_s[mask] = (ou + r * np.cos(a)[None, :])[mask]
        tex_t[mask] = (ov + r * np.sin(a)[None, :])[mask]
        shade[mask] = 1.0

    # furniture: z-buffered boxes, label 0
    if style.boxes:
        t_near, t_far, bside = _box_hits(style.boxes, ou, ov, a)
        for i, box in enumerate(style.boxes):
            ok = (t_near[i] > 0.05) & (t_near[i] <= t_far[i]) & (t_near[i] < hits.distance)
            if not ok.any():
                continue
            zn = np.where(ok, t_near[i] * cosb, np.inf)
            zf = np.minimum(t_far[i], hits.distance) * cosb
            hz = h + (camera.cy - v) * zn[None, :] / camera.fy
            front = ok[None, :] & (hz >= 0) & (hz < box.top) & (zn[None, :] < depth)
            alongb = np.where(bside[i] == 0, ov + t_near[i] * np.sin(a), ou + t_near[i] * np.cos(a))
            labels[front] = OTHER
            mat[front] = box.material
            depth[front] = np.broadcast_to(zn[None, :], (Hi, Wi))[front]
            tex_s[front] = np.broadcast_to(alongb[None, :], (Hi, Wi))[front]
            tex_t[front] = hz[front]
            shade[front] = np.where(np.broadcast_to(bside[i][None, :], (Hi, Wi)) == 1, style.side_shade, 1.0)[
                front
            ]
            if box.top < h:
                with np.errstate(divide="ignore"):
                    zt = np.where(v > camera.cy, (h - box.top) * camera.fy / (v - camera.cy), np.inf)
                top = ok[None, :] & (zt >= zn[None, :]) & (zt <= zf[None, :]) & (zt < depth)
                ztb = np.broadcast_to(zt, (Hi, Wi))
                labels[top] = OTHER
                mat[top] = box.material
                depth[top] = ztb[top]
                rt = ztb / cosb[None, :]
                tex_s[top] = (ou + rt * np.cos(a)[None, :])[top]
                tex_t[top] = (ov + rt * np.sin(a)[None, :])[top]
                shade[top] = 0.85

    # texture lookup and lighting
    S = style.textures.shape[1]
    sc = style.scales[mat]
    si = np.floor(tex_s / sc * S).astype(np.int64) % S
    ti = np.floor(-tex_t / sc * S).astype(np.int64) % S
    colour = style.textures[mat, ti, si]
    light = style.ambient + (1 - style.ambient) / (1.0 + style.falloff * np.minimum(depth, 30.0) ** 2)
    lit = shade * light
    if style.window_glow > 0:
        lit = np.where(mat == M_WINDOW, style.window_glow, lit)
    colour = colour * lit[..., None]
    rgb = np.clip(colour * 255.0 + 0.5, 0, 255).astype(np.uint8)
    return Frame(rgb=rgb, depth=depth.astype(np.float32), labels=labels)


def augment_rgb(rgb: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Photometric camera effects: exposure, gamma, white balance, vignetting, blur, noise.

    Args:
        rgb: u8[H, W, 3] clean render.
    Returns:
        u8[H, W, 3].
    """
    img = rgb.astype(np.float32) / 255.0
    Hh, Ww = img.shape[:2]
    img = img * rng.uniform(0.5, 1.6) * rng.uniform(0.85, 1.15, 3)[None, None]
    img = np.clip(img, 0, 1) ** rng.uniform(0.7, 1.4)
    if rng.random() < 0.6:
        yy, xx = np.mgrid[0:Hh, 0:Ww].astype(np.float32)
        r2 = ((xx - Ww / 2) / (Ww / 2)) ** 2 + ((yy - Hh / 2) / (Hh / 2)) ** 2
        img = img * (1 - rng.uniform(0, 0.35) * r2 / 2)[..., None]
    p = rng.random()
    if p < 0.35:
        sigma = rng.uniform(0.3, 1.3)
        img = cv2.GaussianBlur(img, (0, 0), sigma)
    elif p < 0.55:
        k = int(rng.integers(2, 6))
        kern = np.zeros((k, k), np.float32)
        if rng.random() < 0.7:
            kern[k // 2, :] = 1.0 / k
        else:
            np.fill_diagonal(kern, 1.0 / k)
        img = cv2.filter2D(img, -1, kern)
    sigma_n = rng.uniform(0.0, 0.04)
    img = img + rng.normal(0, sigma_n, img.shape).astype(np.float32)
    img = img + rng.normal(0, sigma_n * 0.5, (Hh, Ww, 1)).astype(np.float32)
    return np.clip(img * 255 + 0.5, 0, 255).astype(np.uint8)


def kinect_depth(depth: np.ndarray, camera: Camera, rng: np.random.Generator | None = None) -> np.ndarray:
    """Kinect-like measured z-depth: noise growing with z^2, 1 mm steps, 0 where invalid.

    Args:
        depth: f32[H, W] true z-depth, metres.
    Returns:
        f32[H, W] metres, 0 outside [range_min, range_max] (and at a few dropped pixels).
    """
    d = depth.astype(np.float64)
    if rng is not None:
        d = d + rng.normal(0, 1, d.shape) * 0.0015 * d**2
    d = np.round(d * 1000.0) / 1000.0
    valid = np.isfinite(d) & (d >= camera.range_min) & (d <= camera.range_max)
    if rng is not None:
        valid &= rng.random(d.shape) > 0.01
    return np.where(valid, d, 0.0).astype(np.float32)


def sample_poses(
    semantic_map: SemanticMap, rng: np.random.Generator, n: int, clearance_m: float = 0.35
) -> np.ndarray:
    """f64[n, 3]: random camera poses (x, y, theta) in free space inside the building."""
    ok = free_space(semantic_map, clearance_m)
    if not ok.any():
        ok = free_space(semantic_map, 0.0)
    if not ok.any():
        raise InputError(semantic_map.source or "map", "occupancy", "no free cell to put a camera in")
    rows, cols = np.nonzero(ok)
    k = rng.integers(rows.size, size=n)
    x, y = semantic_map.pixel_to_world(rows[k], cols[k])
    jitter = rng.uniform(-0.5, 0.5, (2, n)) * semantic_map.resolution
    theta = rng.uniform(-math.pi, math.pi, n)
    return np.stack([x + jitter[0], y + jitter[1], theta], axis=1)


def along_corridors(
    semantic_map: SemanticMap, poses: np.ndarray, rng: np.random.Generator, prob: float
) -> np.ndarray:
    """Move a fraction ``prob`` of the poses into a corridor, looking along it.

    Uses ``meta["corridors"]`` ((r0, r1, c0, c1, axis) cell boxes, see
    :func:`segmentation.floorplan.generate_corridor_building`); maps without it come back
    unchanged and draw nothing from ``rng``. The heading is the corridor's axis, either
    way, with 0.35 rad (1 sigma) of jitter. Returns a new f64[n, 3].
    """
    poses = np.array(poses, np.float64)
    boxes = semantic_map.meta.get("corridors") if isinstance(semantic_map.meta, dict) else None
    if not boxes or prob <= 0.0:
        return poses
    ok = free_space(semantic_map, 0.35)
    areas = np.array([(r1 - r0) * (c1 - c0) for r0, r1, c0, c1, _ in boxes], np.float64)
    for i in range(poses.shape[0]):
        if rng.random() >= prob:
            continue
        r0, r1, c0, c1, axis = boxes[int(rng.choice(len(boxes), p=areas / areas.sum()))]
        rows, cols = np.nonzero(ok[r0:r1, c0:c1])
        if rows.size == 0:
            continue
        k = int(rng.integers(rows.size))
        x, y = semantic_map.pixel_to_world(np.array([r0 + rows[k]]), np.array([c0 + cols[k]]))
        heading = (0.0 if axis == 0 else math.pi / 2) + (math.pi if rng.random() < 0.5 else 0.0)
        poses[i] = (float(x[0]), float(y[0]), heading + rng.normal(0.0, 0.35))
    return poses


def approach_doors(
    semantic_map: SemanticMap,
    poses: np.ndarray,
    rng: np.random.Generator,
    prob: float,
    max_distance_m: float = 0.9,
) -> np.ndarray:
    """Move a fraction ``prob`` of the poses to just in front of a door, facing it.

    A robot about to drive through a doorway sees the door panel fill most of the frame,
    often with no door frame, floor or ceiling in view (doors are closed panels in these
    renders), a view that :func:`sample_poses` (0.35 m clearance) and :func:`aim_at_openings` (over 0.6 m)
    never give. The camera goes to a free cell 0.1-``max_distance_m`` metres from a
    random door cell, in a random direction, and looks back at that cell with +-0.3 rad
    of jitter (20 tries per pose; a pose with no free spot found stays as it was). Maps
    without doors, or ``prob`` <= 0, come back unchanged and draw nothing from ``rng``.
    Returns a new f64[n, 3].
    """
    poses = np.array(poses, np.float64)
    if prob <= 0.0:
        return poses
    m = semantic_map
    rows, cols = np.nonzero(canonical_lut(m)[m.labels] == DOOR)
    if rows.size == 0:
        return poses
    free = free_space(m, 0.0)
    door_x, door_y = m.pixel_to_world(rows, cols)
    for i in range(poses.shape[0]):
        if rng.random() >= prob:
            continue
        for _ in range(20):
            k = int(rng.integers(rows.size))
            a = rng.uniform(-math.pi, math.pi)
            d = rng.uniform(0.1, max_distance_m)
            x, y = door_x[k] + d * math.cos(a), door_y[k] + d * math.sin(a)
            r, c = m.world_to_pixel(np.array([x]), np.array([y]))
            if 0 <= r[0] < m.height and 0 <= c[0] < m.width and free[r[0], c[0]]:
                poses[i] = (x, y, a + math.pi + rng.uniform(-0.3, 0.3))
                break
    return poses


# ----------------------------------------------------------------------------- sequences on disk


def _image_ids(semantic_map: SemanticMap) -> tuple[np.ndarray, dict[int, str]]:
    """Canonical -> sequence ids (map ids by name; floor/ceiling get free ids, 4 and 5 if free)."""
    lut = np.zeros(NUM_CLASSES, np.uint8)
    for canon in (WALL, DOOR, WINDOW):
        cid = semantic_map.class_id(CLASS_NAMES[canon])
        lut[canon] = cid if cid is not None else 0
    taken = set(semantic_map.classes)
    image_classes: dict[int, str] = {}
    for canon in (FLOOR, CEILING):
        cid = semantic_map.class_id(CLASS_NAMES[canon])
        if cid is None:
            cid = next(i for i in range(4, 256) if i not in taken)
            taken.add(cid)
            image_classes[cid] = CLASS_NAMES[canon]
        lut[canon] = cid
    return lut, image_classes


def _write_png(path: Path, image: np.ndarray) -> None:
    from sedar_jax.io.atomic import atomic_write_bytes

    ok, buf = cv2.imencode(".png", image)
    if not ok:
        raise RuntimeError(f"opencv failed to encode {path}")
    atomic_write_bytes(path, buf.tobytes())


def write_camera_frames(
    sequence_dir: str | Path,
    semantic_map: SemanticMap,
    poses: np.ndarray,
    camera: Camera | None = None,
    seed: int = 0,
    style: Style | None = None,
    furniture: bool = True,
    augment: bool = True,
) -> Camera:
    """Render one frame per pose into ``rgb/``, ``depth/``, ``labels/`` and write ``camera.yaml``.

    Files follow the dataset spec: ``NNNNNN.png`` by zero-based frame index; rgb 8-bit
    RGB, depth 16-bit z-depth in 1/depth_scale metres (0 = invalid, Kinect range), labels
    8-bit class ids (the map's ids for wall/door/window by name, ``image_classes`` ids for
    floor and ceiling, 0 otherwise).

    Args:
        sequence_dir: the sequence directory (created if missing).
        semantic_map: the floorplan the poses live in.
        poses: f[T, 3] camera poses (x, y, theta), world frame, metres / radians.
        camera: intrinsics (default :meth:`Camera.kinect`, 160 x 120 at 1.0 m).
        seed: seeds the building's appearance and the per-frame noise.
        style: building appearance (default: drawn with ``seed``).
        furniture: add furniture boxes (only used when ``style`` is drawn here).
        augment: apply camera effects and depth noise.

    Returns:
        The camera that was written to ``camera.yaml``.
    """
    from sedar_jax.io.atomic import atomic_write_text

    poses = np.asarray(poses, np.float64)
    if poses.ndim != 2 or poses.shape[1] != 3 or not np.all(np.isfinite(poses)):
        raise InputError("argument", "poses", f"expected finite f[T, 3] poses, got shape {poses.shape}")
    camera = camera or Camera.kinect()
    rng = np.random.default_rng(seed)
    style = style or random_style(semantic_map, rng, camera.height_m, furniture=furniture)
    out = Path(sequence_dir)
    for sub in ("rgb", "depth", "labels"):
        (out / sub).mkdir(parents=True, exist_ok=True)
    lut, image_classes = _image_ids(semantic_map)
    solid = solid_mask(semantic_map)
    for i, pose in enumerate(poses):
        frame = render_frame(semantic_map, tuple(pose), camera, style, solid=solid)
        rgb = augment_rgb(frame.rgb, rng) if augment else frame.rgb
        depth_m = kinect_depth(frame.depth, camera, rng if augment else None)
        depth_png = np.clip(np.round(depth_m * camera.depth_scale), 0, 65535).astype(np.uint16)
        name = f"{i:06d}.png"
        _write_png(out / "rgb" / name, cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
        _write_png(out / "depth" / name, depth_png)
        _write_png(out / "labels" / name, lut[frame.labels])
    atomic_write_text(out / "camera.yaml", camera.to_yaml_text(image_classes))
    return camera


def aim_at_openings(
    semantic_map: SemanticMap, poses: np.ndarray, rng: np.random.Generator, prob: float = 0.5
) -> np.ndarray:
    """Turn a fraction ``prob`` of the poses towards a door or window cell within 6 m.

    Uniform headings mostly see plain wall; aiming some frames at openings balances the
    classes. Headings get +-20 degrees of jitter. Returns a new f64[n, 3].
    """
    poses = np.array(poses, np.float64)
    lut = canonical_lut(semantic_map)[semantic_map.labels]
    rows, cols = np.nonzero((lut == DOOR) | (lut == WINDOW))
    if rows.size == 0:
        return poses
    ox, oy = semantic_map.pixel_to_world(rows, cols)
    for i in range(poses.shape[0]):
        if rng.random() >= prob:
            continue
        d = np.hypot(ox - poses[i, 0], oy - poses[i, 1])
        near = np.nonzero((d < 6.0) & (d > 0.6))[0]
        if near.size:
            k = near[rng.integers(near.size)]
            poses[i, 2] = math.atan2(oy[k] - poses[i, 1], ox[k] - poses[i, 0]) + rng.uniform(-0.35, 0.35)
    return poses


def render_training_frame(
    semantic_map: SemanticMap,
    rng: np.random.Generator,
    camera: Camera,
    style: Style,
    solid: np.ndarray | None = None,
    aim_prob: float = 0.5,
) -> Frame:
    """One augmented frame from a random pose (for training and evaluation sets)."""
    pose = aim_at_openings(semantic_map, sample_poses(semantic_map, rng, 1), rng, aim_prob)[0]
    frame = render_frame(semantic_map, tuple(pose), camera, style, solid=solid)
    return replace(frame, rgb=augment_rgb(frame.rgb, rng))
