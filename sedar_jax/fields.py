"""Likelihood fields of a semantic floorplan, built once on the host.

Everything the jitted filter reads about the map is computed here with scipy's exact
Euclidean distance transform and handed to the device as one :class:`MapFields`
NamedTuple of arrays (the wall between host and device: nothing under ``pf/`` imports
scipy or opencv). Distances are between *cell centres*, in metres, and are stored
uncapped; the filter caps them with ``laser_likelihood_max_dist`` at look-up time, so a
sweep over the cap needs no rebuild.

Label priors and sigmas (SeDAR Sec. III-B): the prior of label l is its share of the
labelled cells, ``P(l) = n_l / sum_k n_k``, and its likelihood field decays with
``sigma_l = sigma_hit / sqrt(P(l))``: rarer labels (doors, windows) get wider, more
lenient fields. A class named in ``classes`` with no cell has no field and its
observations add no term.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, NamedTuple

import numpy as np
from scipy import ndimage

from sedar_jax.io.maps import FREE, OCCUPIED, SemanticMap

if TYPE_CHECKING:  # pf.ray_doors imports this module
    from sedar_jax.pf.ray_doors import DoorTable

#: Stand-in for "no such cell anywhere" (e.g. the door distance of a map without
#: doors). Finite, so ``0 * FAR`` is 0 and never NaN; large enough that any penalty or
#: Gaussian built from it is as good as zero.
FAR_M = 1.0e6
RAY_STOP_CLASSES = ("wall", "window", "door")


class MapFields(NamedTuple):
    """Device-side description of a semantic map (all arrays; image order, row 0 top).

    Attributes:
        resolution: f32[] metres per cell.
        origin: f32[3] x, y (m), yaw (rad) of the lower-left cell's outer corner.
        occ_dist: f32[H, W] metres to the nearest occupied cell (0 on one), uncapped.
        label_dist: f32[L, H, W] metres to the nearest cell of class slot l, uncapped
            (FAR_M everywhere for a class with no cell).
        label_present: bool[L] the class has at least one cell.
        label_prior: f32[L] share of labelled cells carrying class l (0 if absent).
        slot_of_id: i32[256] class id -> slot in ``label_dist`` (-1: id 0 or unnamed).
        door_dist: f32[H, W] metres to the nearest door cell, uncapped (FAR_M if none).
        passable: bool[H, W] free or door cells: the motion prior's free space.
        ghost_cost: f32[(H + 2) * (W + 2)] metres of door distance the ghost prior
            charges a particle in each cell: 0 on passable cells, ``door_dist``
            elsewhere, in a frame of one cell of FAR_M (off the map counts as occupied
            and far from any door), flat image order. One gather per point, indexed by
            :func:`~sedar_jax.pf.geometry.padded_cell_index`.
        ray_dist: f32[H, W] smallest distance in cells from any point of a cell to any
            ray-stopping cell (wall, window, door or occupied); -1 on stopping cells.
            The sphere-tracing field.
        free_cells: i32[M, 2] (row, col) of the cells global initialisation and
            recovery sample from (free cells inside the building).
        ray_dir: optional u8[H, W, B] directional clearance of the ray-stopping cells
            (:func:`directional_clearance`, for ``ray_method="directional"``); None
            unless asked for (it costs seconds to build and B bytes per cell).
        ray_lut: optional u16[H, W, B] first-hit table (:mod:`sedar_jax.pf.ray_lut`,
            for ``ray_method="lut"``), attached by the caller after building; None
            otherwise.
        door_slot: i32[] the slot of the "door" class in ``label_dist`` (-1: none).
        ray_doors: optional :class:`sedar_jax.pf.ray_doors.DoorTable`: where a ray goes
            on after a door cell (for ``ray_doors`` other than "closed"), attached by
            the caller; None otherwise.
    """

    resolution: np.ndarray
    origin: np.ndarray
    occ_dist: np.ndarray
    label_dist: np.ndarray
    label_present: np.ndarray
    label_prior: np.ndarray
    slot_of_id: np.ndarray
    door_dist: np.ndarray
    passable: np.ndarray
    ghost_cost: np.ndarray
    ray_dist: np.ndarray
    free_cells: np.ndarray
    ray_dir: np.ndarray | None = None
    ray_lut: np.ndarray | None = None
    door_slot: np.ndarray = np.int32(-1)
    ray_doors: DoorTable | None = None


class FieldsReport(NamedTuple):
    """What :func:`build_fields` found, for users and logs (host-side, plain Python)."""

    class_names: tuple[str, ...]
    class_ids: tuple[int, ...]
    cell_counts: tuple[int, ...]
    priors: tuple[float, ...]
    num_free_cells: int
    num_init_cells: int
    init_region: str


def framed_ghost_cost(passable: np.ndarray, door_dist: np.ndarray) -> np.ndarray:
    """:attr:`MapFields.ghost_cost` of bool[H, W] ``passable`` and f32[H, W] ``door_dist``."""
    cost = np.where(passable, 0.0, door_dist).astype(np.float32)
    return np.pad(cost, 1, constant_values=FAR_M).reshape(-1)


def distance_to(mask: np.ndarray, resolution: float) -> np.ndarray:
    """f32[H, W] metres from each cell centre to the nearest True cell (FAR_M if none)."""
    if not mask.any():
        return np.full(mask.shape, FAR_M, np.float32)
    return (ndimage.distance_transform_edt(~mask) * resolution).astype(np.float32)


def door_components(door: np.ndarray) -> tuple[np.ndarray, int]:
    """(i32[H, W] door number 1..M of each door cell, 0 elsewhere; M): the doors of a
    map as the 8-connected runs of door cells of bool[H, W] ``door``."""
    components, num = ndimage.label(door, structure=np.ones((3, 3), bool))
    return components.astype(np.int32), int(num)


def ray_clearance(stop: np.ndarray) -> np.ndarray:
    """f32[H, W]: smallest distance (cells) from any point of each cell to any stopping
    cell, -1 on stopping cells.

    The distance between two unit squares whose centres are (dx, dy) apart is
    hypot(max(|dx| - 1, 0), max(|dy| - 1, 0)), which is the centre distance to the
    nearest cell of the stopping set grown by one cell (3 x 3): so one exact EDT of the
    grown set gives it.
    """
    if not stop.any():
        return np.full(stop.shape, FAR_M, np.float32)
    grown = ndimage.binary_dilation(stop, structure=np.ones((3, 3), bool))
    clearance = ndimage.distance_transform_edt(~grown).astype(np.float32)
    clearance[stop] = -1.0
    return clearance


def label_priors(semantic_map: SemanticMap) -> tuple[np.ndarray, np.ndarray]:
    """Cell counts i64[L] and priors f64[L] of the map's classes, in ``classes`` order."""
    counts = np.array([(semantic_map.labels == cid).sum() for cid in semantic_map.classes], np.int64)
    total = counts.sum()
    priors = counts / total if total > 0 else np.zeros(len(counts))
    return counts, priors


def interior_free_mask(semantic_map: SemanticMap) -> tuple[np.ndarray, str]:
    """The free cells inside the building, where global initialisation spreads particles.

    Real floorplans have free space around their outer walls, reachable through the
    entrance doors; spreading particles there wastes them on poses the robot cannot
    have. With door cells treated as closed, the inside is every free component that
    does not touch the map border (plus the door cells next to it). Plain laser maps
    have no such enclosure (free space runs to the border, unknown around it); when the
    enclosed part is under a tenth of the free space, the largest connected free region
    is used instead. Returns the mask and a sentence saying which rule applied.
    """
    free = semantic_map.occupancy == FREE
    door = semantic_map.mask("door") & free
    closed, _ = ndimage.label(free & ~door)
    border = np.unique(np.concatenate([closed[0], closed[-1], closed[:, 0], closed[:, -1]]))
    inside = (closed > 0) & ~np.isin(closed, border)
    inside |= door & ndimage.binary_dilation(inside)
    if inside.sum() >= 0.1 * free.sum():
        return inside, "free cells enclosed by the building (doors closed, not connected to the map border)"
    components, count = ndimage.label(free)
    if count == 0:
        return free, "all free cells"
    sizes = np.bincount(components.ravel())[1:]
    largest = components == (int(np.argmax(sizes)) + 1)
    return largest, "the largest connected free region (no enclosed building found)"


def build_fields(
    semantic_map: SemanticMap, init_region: np.ndarray | None = None, ray_bins: int = 0
) -> tuple[MapFields, FieldsReport]:
    """Build every field of ``semantic_map`` (numpy arrays; ``jax.device_put`` them).

    Args:
        semantic_map: the loaded floorplan.
        init_region: optional bool[H, W] of cells where global initialisation and
            recovery may put particles (intersected with free space). Default: the free
            cells inside the building (see :func:`interior_free_mask`).
        ray_bins: heading bins B of the directional ray clearance ``ray_dir``
            (0: not built).

    Returns:
        The fields and a report of label priors and the initialisation region.
    """
    res = float(semantic_map.resolution)
    occupied = semantic_map.occupancy == OCCUPIED
    labels = semantic_map.labels
    class_ids = tuple(semantic_map.classes)
    counts, priors = label_priors(semantic_map)

    shape = labels.shape
    label_dist = np.stack(
        [distance_to(labels == cid, res) for cid in class_ids] or [np.full(shape, FAR_M, np.float32)]
    )
    present = counts > 0 if class_ids else np.zeros(1, bool)
    prior_arr = priors.astype(np.float32) if class_ids else np.zeros(1, np.float32)
    slot_of_id = np.full(256, -1, np.int32)
    for slot, cid in enumerate(class_ids):
        slot_of_id[cid] = slot

    door = semantic_map.mask("door")
    door_id = semantic_map.class_id("door")
    stop = occupied.copy()
    for name in RAY_STOP_CLASSES:
        stop |= semantic_map.mask(name)
    ray_dist = ray_clearance(stop)

    if init_region is not None:
        if init_region.shape != shape or init_region.dtype != bool:
            raise ValueError(f"init_region must be bool{shape}, got {init_region.dtype}{init_region.shape}")
        region = init_region & (semantic_map.occupancy == FREE)
        region_name = "user-given region"
        if not region.any():
            raise ValueError("init_region holds no free cell")
    else:
        region, region_name = interior_free_mask(semantic_map)
    rows, cols = np.nonzero(region)
    passable = (semantic_map.occupancy == FREE) | door
    door_dist = distance_to(door, res)

    fields = MapFields(
        resolution=np.float32(res),
        origin=np.asarray(semantic_map.origin, np.float32),
        occ_dist=distance_to(occupied, res),
        label_dist=label_dist,
        label_present=present,
        label_prior=prior_arr,
        slot_of_id=slot_of_id,
        door_dist=door_dist,
        passable=passable,
        ghost_cost=framed_ghost_cost(passable, door_dist),
        ray_dist=ray_dist.astype(np.float32),
        free_cells=np.stack([rows, cols], axis=1).astype(np.int32),
        ray_dir=directional_clearance(stop, ray_bins) if ray_bins > 0 else None,
        door_slot=np.int32(slot_of_id[door_id] if door_id is not None else -1),
    )
    report = FieldsReport(
        class_names=tuple(semantic_map.classes.values()),
        class_ids=class_ids,
        cell_counts=tuple(int(c) for c in counts),
        priors=tuple(float(p) for p in priors),
        num_free_cells=int((semantic_map.occupancy == FREE).sum()),
        num_init_cells=len(rows),
        init_region=region_name,
    )
    return fields, report


#: Code of a stopping cell in :func:`directional_clearance` tables.
DIR_STOP = 255
#: Largest clearance code (``DIR_STOP - 1``): distances are stored in ``1 / DIR_SCALE`` cells.
DIR_MAX_CODE = 254
DIR_SCALE = 4.0


def _wedge_hull(lo: float, hi: float, length: float) -> np.ndarray:
    """f64[V, 2] counter-clockwise convex hull of the unit square [0, 1]^2 swept along
    every direction in [lo, hi] (rad, hi - lo < pi) up to ``length`` cells (a superset:
    the hull of the square and its two copies moved by ``length`` along lo and hi,
    taken far enough that the chord between them lies beyond the distances used)."""
    corners = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
    far = length / math.cos((hi - lo) / 2.0)
    pts = np.concatenate(
        [
            corners,
            corners + far * np.array([math.cos(lo), math.sin(lo)]),
            corners + far * np.array([math.cos(hi), math.sin(hi)]),
        ]
    )
    # monotone chain
    pts = pts[np.lexsort((pts[:, 1], pts[:, 0]))]

    def half(points: np.ndarray) -> list[np.ndarray]:
        chain: list[np.ndarray] = []
        for p in points:
            while len(chain) >= 2:
                a, b = chain[-2], chain[-1]
                if (b[0] - a[0]) * (p[1] - a[1]) - (b[1] - a[1]) * (p[0] - a[0]) <= 0:
                    chain.pop()
                else:
                    break
            chain.append(p)
        return chain

    lower, upper = half(pts), half(pts[::-1])
    return np.array(lower[:-1] + upper[:-1])


def _wedge_offsets(
    lo: float, hi: float, reach: float, margin: float = 1e-3
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Cell offsets (du, dv) (columns right, rows up) whose unit square meets the unit
    square at the origin swept along directions in [lo, hi], with square-to-square
    distance < ``reach``; returns (du, dv, distance) sorted by decreasing distance.

    Separating-axis test of two convex polygons (hull edge normals and the two grid
    axes), with ``margin`` cells in favour of intersecting (conservative)."""
    r = math.ceil(reach) + 2
    du, dv = np.meshgrid(np.arange(-r, r + 1), np.arange(-r, r + 1), indexing="ij")
    du, dv = du.ravel(), dv.ravel()
    dist = np.hypot(np.maximum(np.abs(du) - 1, 0), np.maximum(np.abs(dv) - 1, 0))
    keep = dist < reach
    du, dv, dist = du[keep], dv[keep], dist[keep]
    hull = _wedge_hull(lo, hi, reach + 4.0)
    edges = np.roll(hull, -1, axis=0) - hull
    normals = np.concatenate([np.stack([edges[:, 1], -edges[:, 0]], axis=1), np.eye(2)])
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    square = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
    meets = np.ones(du.shape, bool)
    for n in normals:
        proj = hull @ n
        p_lo, p_hi = proj.min(), proj.max()
        base = du * n[0] + dv * n[1]
        corner = square @ n
        q_lo, q_hi = base + corner.min(), base + corner.max()
        meets &= (q_hi >= p_lo - margin) & (q_lo <= p_hi + margin)
    order = np.argsort(-dist[meets], kind="stable")
    return du[meets][order], dv[meets][order], dist[meets][order]


def directional_clearance(stop: np.ndarray, num_bins: int = 32, reach: float = 48.0) -> np.ndarray:
    """u8[H, W, B] directional ray clearance: a lower bound on the free distance along
    any direction in heading bin b from any point of each cell.

    Heading bin b covers map-frame angles [-pi + b w, -pi + (b + 1) w), w = 2 pi / B
    (atan2(dv, du), v up the rows). The bound is the smallest square-to-square distance
    to a stopping cell whose square meets the cell's square swept along the bin's wedge
    (a stopping cell outside that region cannot be entered by such a ray), looked at up
    to ``reach`` cells, never below the isotropic :func:`ray_clearance`. Stored as
    ``floor(DIR_SCALE * cells)`` clipped to ``DIR_MAX_CODE`` (rounding down keeps it a
    lower bound); ``DIR_STOP`` marks stopping cells. Off the map nothing stops a ray.
    """
    height, width = stop.shape
    width_rad = 2.0 * math.pi / num_bins
    pad = math.ceil(reach) + 3
    padded = np.zeros((height + 2 * pad, width + 2 * pad), bool)
    padded[pad : pad + height, pad : pad + width] = stop
    iso = ray_clearance(stop)
    iso_code = np.floor(np.clip(iso, 0.0, DIR_MAX_CODE / DIR_SCALE) * DIR_SCALE).astype(np.uint8)
    out = np.empty((height, width, num_bins), np.uint8)
    reach_code = np.uint8(min(math.floor(reach * DIR_SCALE), DIR_MAX_CODE))
    eps = 1e-4  # rad: the bin a ray is put in by float32 maths may be off by an ulp
    for b in range(num_bins):
        lo = -math.pi + b * width_rad - eps
        du, dv, dist = _wedge_offsets(lo, lo + width_rad + 2 * eps, reach)
        code = np.full((height, width), reach_code, np.uint8)
        codes = np.minimum(np.floor(dist * DIR_SCALE), DIR_MAX_CODE).astype(np.uint8)
        for oc, ov, c in zip(du, dv, codes, strict=True):
            # image rows grow downwards: an offset dv up the map is -dv rows
            window = padded[pad - ov : pad - ov + height, pad + oc : pad + oc + width]
            code[window] = c  # decreasing distance order: the last write is the nearest
        out[:, :, b] = np.maximum(code, iso_code)
    out[stop] = DIR_STOP
    return out
