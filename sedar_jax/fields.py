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

from typing import NamedTuple

import numpy as np
from scipy import ndimage

from sedar_jax.io.maps import FREE, OCCUPIED, SemanticMap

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
        ray_dist: f32[H, W] cells (grid units) to the nearest ray-stopping cell
            (wall, window, door or occupied), 0 on one: the sphere-tracing field.
        free_cells: i32[M, 2] (row, col) of the cells global initialisation and
            recovery sample from (free cells inside the building).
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
    ray_dist: np.ndarray
    free_cells: np.ndarray


class FieldsReport(NamedTuple):
    """What :func:`build_fields` found, for users and logs (host-side, plain Python)."""

    class_names: tuple[str, ...]
    class_ids: tuple[int, ...]
    cell_counts: tuple[int, ...]
    priors: tuple[float, ...]
    num_free_cells: int
    num_init_cells: int
    init_region: str


def distance_to(mask: np.ndarray, resolution: float) -> np.ndarray:
    """f32[H, W] metres from each cell centre to the nearest True cell (FAR_M if none)."""
    if not mask.any():
        return np.full(mask.shape, FAR_M, np.float32)
    return (ndimage.distance_transform_edt(~mask) * resolution).astype(np.float32)


def label_priors(semantic_map: SemanticMap) -> tuple[np.ndarray, np.ndarray]:
    """Cell counts i64[L] and priors f64[L] of the map's classes, in ``classes`` order."""
    counts = np.array([(semantic_map.labels == cid).sum() for cid in semantic_map.classes], np.int64)
    total = counts.sum()
    priors = counts / total if total > 0 else np.zeros(len(counts))
    return counts, priors


def interior_free_mask(semantic_map: SemanticMap) -> tuple[np.ndarray, str]:
    """Free cells not 4-connected to the map border: the inside of the building.

    Real floorplans have free space around their outer walls; spreading a global
    initialisation there wastes particles on poses the robot cannot have. Falls back to
    every free cell (and says so) when no free component avoids the border.
    """
    free = semantic_map.occupancy == FREE
    components, _ = ndimage.label(free)
    border = np.unique(np.concatenate([components[0], components[-1], components[:, 0], components[:, -1]]))
    interior = free & ~np.isin(components, border)
    if interior.any():
        return interior, "free cells not connected to the map border"
    return free, "all free cells (no free region is enclosed by the map)"


def build_fields(
    semantic_map: SemanticMap, init_region: np.ndarray | None = None
) -> tuple[MapFields, FieldsReport]:
    """Build every field of ``semantic_map`` (numpy arrays; ``jax.device_put`` them).

    Args:
        semantic_map: the loaded floorplan.
        init_region: optional bool[H, W] of cells where global initialisation and
            recovery may put particles (intersected with free space). Default: the free
            cells inside the building (see :func:`interior_free_mask`).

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
    stop = occupied.copy()
    for name in RAY_STOP_CLASSES:
        stop |= semantic_map.mask(name)
    ray_dist = distance_to(stop, 1.0) if stop.any() else np.full(shape, FAR_M, np.float32)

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

    fields = MapFields(
        resolution=np.float32(res),
        origin=np.asarray(semantic_map.origin, np.float32),
        occ_dist=distance_to(occupied, res),
        label_dist=label_dist,
        label_present=present,
        label_prior=prior_arr,
        slot_of_id=slot_of_id,
        door_dist=distance_to(door, res),
        passable=(semantic_map.occupancy == FREE) | door,
        ray_dist=ray_dist.astype(np.float32),
        free_cells=np.stack([rows, cols], axis=1).astype(np.int32),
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
