"""A SeDAR sensor simulator: a forward RGB-D camera reduced to one scanline.

Mendez et al. (ICRA 2018, Sec. III) turn each RGB-D frame into a *SeDAR scan*: per
image column a bearing, the semantic label of what the column sees (wall, door,
window or nothing) and, when depth is available, a range. This module produces such
scans for a robot driving in a *world* that is built from the map but differs from it
the way a real building differs from its floorplan.

**The world** (:func:`make_world`) is the map upsampled ``upsample`` times (default 2,
so 5 cm cells for a 10 cm map) with:

* doors moved along their wall by 0.1-0.3 m (a drawn door is rarely exactly where
  the real one is), as far as the wall on either side allows;
* furniture: axis-aligned boxes against room walls (not in the corridors: the
  largest door-bounded region), away from doors, that block rays and carry label 0
  (they are not in the map) and that the robot drives around;
* optionally a scale error: world metres = ``scale`` x map metres (a floorplan drawn
  at the wrong scale), so odometry and ranges are ``scale`` times the map's.

Rays stop at any cell that is occupied or labelled in the world. Doors are surfaces
for the camera (it sees the frame or the leaf and labels the column "door"), as in
the filter's raycast grid, but the robot drives through them: a ray leaves the door
cells its camera stands in before it can hit one. With ``doors_open`` the doors are
neither: rays pass through doorways and see what lies beyond (all doors, or each door
with a given probability: a building with some doors open).

**The raycaster** is independent of the filter's (which sphere-traces a distance
field): an exact grid traversal (Amanatides & Woo, "A fast voxel traversal algorithm
for ray tracing", Eurographics 1987) on the fine world grid, vectorised over rays in
numpy, returning the distance at which each ray enters its first solid cell.

**The camera** (:class:`SedarCamera`) is Kinect-like: 58 degree horizontal field of
view, column u at bearing ``atan2(cx - u, fx)`` (positive to the left, as in the
spec), depth noise of standard deviation 0.0012 + 0.0019 (z - 0.4)^2 m in the z-depth
z (Khoshelham & Elberink, Sensors 2012; the form Nguyen et al., 3DIMPVT 2012, fit)
plus a little extra, ranges only for z >= 0.5 m and planar range <= 4.5 m (NaN
otherwise, so no range exceeds ``range_max``), labels out to 10 m (label 0 beyond),
a small probability of a wrong class, and label bleeding at class boundaries in the
image (a column next to a boundary sometimes takes its neighbour's label).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy import ndimage

from sedar_jax.io.maps import FREE, OCCUPIED, SemanticMap

KINECT_HFOV_DEG = 58.0


@dataclass(frozen=True, eq=False)
class World:
    """The simulated building on a fine grid (image order, row 0 at the top).

    Attributes:
        solid: bool[Hf, Wf], cells that stop rays (walls, windows, doors, furniture,
            unknown).
        passable: bool[Hf, Wf], solid cells the robot drives through (doors): a ray
            skips those its camera stands in.
        label: u8[Hf, Wf], class id of each cell (furniture and free space: 0).
        upsample: fine cells per map cell along each axis.
        semantic_map: the map the world was built from.
        scale: world metres per map metre.
        furniture: i64[N, 4] fine-grid boxes (row0, row1, col0, col1), half-open.
        door_shift_m: f64[D] how far each door was moved along its wall, map metres.
    """

    solid: np.ndarray
    passable: np.ndarray
    label: np.ndarray
    upsample: int
    semantic_map: SemanticMap
    scale: float = 1.0
    furniture: np.ndarray = field(default_factory=lambda: np.zeros((0, 4), np.int64))
    door_shift_m: np.ndarray = field(default_factory=lambda: np.zeros(0))

    @property
    def resolution(self) -> float:
        """Fine cell size in map metres."""
        return self.semantic_map.resolution / self.upsample

    def as_map(self) -> SemanticMap:
        """The world at map resolution, for planning: a map cell is occupied when any of
        its fine cells is a hard obstacle (wall, window, furniture), a door when any is
        a door and none is a hard obstacle."""
        return _coarse_map(
            self.semantic_map, self.solid & ~self.passable, self.passable, self.label, self.upsample
        )

    def furniture_mask(self) -> np.ndarray:
        """bool[H, W] map cells that furniture overlaps."""
        f = self.upsample
        mask = np.zeros(self.solid.shape, bool)
        for r0, r1, c0, c1 in self.furniture:
            mask[r0:r1, c0:c1] = True
        h, w = self.semantic_map.occupancy.shape
        return mask.reshape(h, f, w, f).any(axis=(1, 3))


def _coarse_map(
    semantic_map: SemanticMap, hard: np.ndarray, door: np.ndarray, label: np.ndarray, f: int
) -> SemanticMap:
    h, w = semantic_map.occupancy.shape
    hard_c = hard.reshape(h, f, w, f).any(axis=(1, 3))
    door_c = door.reshape(h, f, w, f).any(axis=(1, 3)) & ~hard_c
    labels = semantic_map.labels.copy()
    door_id = semantic_map.class_id("door")
    wall_id = semantic_map.class_id("wall")
    if door_id is not None:
        labels[door_c] = door_id
        stale = (labels == door_id) & ~door_c
        labels[stale] = wall_id if wall_id is not None else 0
    occupancy = semantic_map.occupancy.copy()
    occupancy[hard_c] = OCCUPIED
    occupancy[door_c] = FREE
    # Furniture is occupied but not a class of the map.
    label_c = label.reshape(h, f, w, f).max(axis=(1, 3))
    labels[hard_c & (label_c == 0)] = 0
    return SemanticMap(
        occupancy=occupancy,
        labels=labels,
        classes=dict(semantic_map.classes),
        resolution=semantic_map.resolution,
        origin=semantic_map.origin,
        source=semantic_map.source,
    )


def _upsample(array: np.ndarray, f: int) -> np.ndarray:
    return np.repeat(np.repeat(array, f, axis=0), f, axis=1)


def _door_fits(
    solid: np.ndarray, passable: np.ndarray, label: np.ndarray, a0: int, a1: int, col: int, wall_id: int
) -> bool:
    """Column ``col`` can take a door spanning rows [a0, a1): wall (or door) on those
    rows and free space right above and below, i.e. the same straight wall."""
    if not 0 <= col < solid.shape[1]:
        return False
    wall = passable[a0:a1, col] | (solid[a0:a1, col] & (label[a0:a1, col] == wall_id))
    return bool(wall.all() and not solid[a0 - 1, col] and not solid[a1, col])


def _shift_doors(
    solid: np.ndarray,
    passable: np.ndarray,
    label: np.ndarray,
    semantic_map: SemanticMap,
    f: int,
    rng: np.random.Generator,
    shift_range_m: tuple[float, float],
) -> np.ndarray:
    """Move each door along its wall in place (fine grid); returns the shifts in metres.

    A door may only move over cells that are wall with free space on both sides (the
    same wall), so it never opens into a junction or a perpendicular wall.
    """
    door_id, wall_id = semantic_map.class_id("door"), semantic_map.class_id("wall")
    if door_id is None:
        return np.zeros(0)
    components, count = ndimage.label(semantic_map.labels == door_id, structure=np.ones((3, 3)))
    slices = ndimage.find_objects(components)
    res_f = semantic_map.resolution / f
    shifts = np.zeros(count)
    lo, hi = shift_range_m
    hf, wf = solid.shape
    for k, sl in enumerate(slices, start=1):
        r0, r1, c0, c1 = sl[0].start * f, sl[0].stop * f, sl[1].start * f, sl[1].stop * f
        along_cols = (c1 - c0) >= (r1 - r0)
        want = rng.uniform(lo, hi) * rng.choice([-1.0, 1.0])
        steps = round(abs(want) / res_f)
        if steps == 0:
            continue
        sign = 1 if want > 0 else -1
        # Transpose so the door always runs along axis 1 of the views below.
        sol, pas, lab = (solid, passable, label) if along_cols else (solid.T, passable.T, label.T)
        a0, a1, b0, b1 = (r0, r1, c0, c1) if along_cols else (c0, c1, r0, r1)
        if a0 == 0 or a1 >= (hf if along_cols else wf):
            continue

        moved = 0
        for _ in range(steps):
            nxt = b1 + moved if sign > 0 else b0 + moved - 1
            if not _door_fits(sol, pas, lab, a0, a1, nxt, wall_id or 0):
                break
            moved += sign
        if moved == 0:
            continue
        old = pas[a0:a1, b0:b1] & (lab[a0:a1, b0:b1] == door_id)
        if not old.all():
            continue
        nb0, nb1 = b0 + moved, b1 + moved
        sol[a0:a1, b0:b1] = True
        pas[a0:a1, b0:b1] = False
        lab[a0:a1, b0:b1] = wall_id or 0
        sol[a0:a1, nb0:nb1] = True
        pas[a0:a1, nb0:nb1] = True
        lab[a0:a1, nb0:nb1] = door_id
        shifts[k - 1] = moved * res_f
    return shifts


def _place_furniture(
    solid: np.ndarray,
    passable: np.ndarray,
    label: np.ndarray,
    semantic_map: SemanticMap,
    f: int,
    rng: np.random.Generator,
    count: int | None,
    door_clearance_m: float,
    robot_radius_m: float,
) -> np.ndarray:
    """Boxes against room walls, away from doors, never cutting the free space in two."""
    from sedar_jax.sim.trajectory import outside_mask

    coarse = _coarse_map(semantic_map, solid & ~passable, passable, label, f)
    res = semantic_map.resolution
    res_f = res / f
    door = coarse.mask("door")
    free = (coarse.occupancy == FREE) & ~door & ~outside_mask(coarse)
    # Keep the corridors (the largest door-bounded region, as a rule) clear, as real
    # corridors are: furniture goes into rooms.
    regions, num = ndimage.label(free)
    room = free.copy()
    if num > 1:
        sizes = np.bincount(regions.ravel())
        sizes[0] = 0
        room &= regions != int(np.argmax(sizes))
    if count is None:
        count = int(room.sum() * res * res / 15.0)  # one box per ~15 m^2 of room floor
    if count <= 0 or not np.any(free):
        return np.zeros((0, 4), np.int64)
    far_from_doors = ndimage.distance_transform_edt(~door) * res >= door_clearance_m
    hard = coarse.occupancy != FREE
    h, w = hard.shape
    padded = np.pad(hard, 1, constant_values=True)
    # Wall-side of each free cell: up, down, left, right neighbour is a hard cell.
    sides = np.stack([padded[:-2, 1:-1], padded[2:, 1:-1], padded[1:-1, :-2], padded[1:-1, 2:]])
    candidates = np.argwhere(room & far_from_doors & sides.any(axis=0))
    if len(candidates) == 0:
        return np.zeros((0, 4), np.int64)

    need = robot_radius_m + 0.1
    traversable = ndimage.distance_transform_edt(free) * res > need
    grow = math.ceil(need / res)
    structure = np.ones((3, 3))
    baseline = int(ndimage.label(traversable, structure=structure)[1])
    taken = np.zeros((h, w), bool)
    boxes: list[tuple[int, int, int, int]] = []
    for _ in range(count * 10):
        if len(boxes) >= count:
            break
        r, c = candidates[rng.integers(len(candidates))]
        side = int(rng.choice(np.flatnonzero(sides[:, r, c])))
        length = round(rng.uniform(0.6, 2.0) / res_f)
        depth = round(rng.uniform(0.4, 0.9) / res_f)
        cr, cc = (r * f + f // 2), (c * f + f // 2)
        if side == 0:  # wall above
            box = (r * f, r * f + depth, cc - length // 2, cc - length // 2 + length)
        elif side == 1:  # wall below
            box = ((r + 1) * f - depth, (r + 1) * f, cc - length // 2, cc - length // 2 + length)
        elif side == 2:  # wall to the left
            box = (cr - length // 2, cr - length // 2 + length, c * f, c * f + depth)
        else:
            box = (cr - length // 2, cr - length // 2 + length, (c + 1) * f - depth, (c + 1) * f)
        r0, r1, c0, c1 = box
        if r0 < 0 or c0 < 0 or r1 > h * f or c1 > w * f or solid[r0:r1, c0:c1].any():
            continue
        cr0, cr1, cc0, cc1 = r0 // f, (r1 - 1) // f + 1, c0 // f, (c1 - 1) // f + 1
        if not (room[cr0:cr1, cc0:cc1] & far_from_doors[cr0:cr1, cc0:cc1]).all():
            continue
        if taken[cr0:cr1, cc0:cc1].any():
            continue
        # The robot's centre keeps `need` from the box (a square grow: conservative).
        trial = traversable.copy()
        trial[max(0, cr0 - grow) : cr1 + grow, max(0, cc0 - grow) : cc1 + grow] = False
        if int(ndimage.label(trial, structure=structure)[1]) > baseline:
            continue
        traversable = trial
        taken[cr0:cr1, cc0:cc1] = True
        solid[r0:r1, c0:c1] = True
        label[r0:r1, c0:c1] = 0
        boxes.append(box)
    return np.asarray(boxes, np.int64).reshape(-1, 4)


def make_world(
    semantic_map: SemanticMap,
    rng: np.random.Generator,
    furniture: bool | int = True,
    door_shift_m: float | tuple[float, float] = (0.1, 0.3),
    scale_error: float = 0.0,
    *,
    doors_open: bool | float = False,
    upsample: int = 2,
    door_clearance_m: float = 1.2,
    robot_radius_m: float = 0.2,
) -> World:
    """Build the simulated world from a map (see the module docstring).

    Args:
        semantic_map: the floorplan.
        rng: numpy Generator.
        furniture: True: about one box per 15 m^2 of room floor; False or 0: none; an int:
            that many boxes (fewer if they do not fit).
        door_shift_m: each door moves along its wall by a distance drawn uniformly from
            this (lo, hi) range, in a random direction; a float x means (x, x); 0: none.
        scale_error: world metres = (1 + scale_error) x map metres.
        doors_open: the doors stand open: rays pass through doorways and the column
            sees (and is labelled with) whatever lies beyond, as a raycaster that stops
            only at occupied cells would simulate it. Default: doors are surfaces. A
            float p in (0, 1): each door (a connected run of door cells, where the
            world has it) stands open with probability p, drawn after everything
            else, so the rest of the world is the one ``doors_open=False`` builds.
        upsample: fine cells per map cell along each axis (>= 1).
        door_clearance_m: furniture keeps this far from door cells.
        robot_radius_m: furniture never leaves a gap the robot cannot pass.

    Returns:
        The :class:`World`.
    """
    if upsample < 1:
        raise ValueError(f"upsample must be >= 1, got {upsample}")
    if not 1.0 + scale_error > 0:
        raise ValueError(f"scale_error must be > -1, got {scale_error}")
    share_open = float(doors_open)
    if not 0.0 <= share_open <= 1.0:
        raise ValueError(f"doors_open must be a bool or a probability in [0, 1], got {doors_open}")
    f = int(upsample)
    door = semantic_map.mask("door")
    hard = (semantic_map.occupancy != FREE) & ~door  # walls, windows, unknown
    # Doors (and any other class drawn on free cells) stop rays but not the robot.
    surface = ~hard & (semantic_map.labels != 0)
    if share_open == 1.0:
        surface &= ~door
    solid = _upsample(hard | surface, f)
    passable = _upsample(surface, f)
    label = _upsample(semantic_map.labels, f).copy()

    shift = (float(door_shift_m), float(door_shift_m)) if np.isscalar(door_shift_m) else door_shift_m
    shifts = np.zeros(0)
    if max(abs(shift[0]), abs(shift[1])) > 0:
        shifts = _shift_doors(solid, passable, label, semantic_map, f, rng, (shift[0], shift[1]))
    count = None if furniture is True else int(furniture)
    boxes = np.zeros((0, 4), np.int64)
    if count is None or count > 0:
        boxes = _place_furniture(
            solid, passable, label, semantic_map, f, rng, count, door_clearance_m, robot_radius_m
        )
    if 0.0 < share_open < 1.0:
        _open_some_doors(solid, passable, label, semantic_map, rng, share_open)
    return World(
        solid=solid,
        passable=passable,
        label=label,
        upsample=f,
        semantic_map=semantic_map,
        scale=1.0 + float(scale_error),
        furniture=boxes,
        door_shift_m=shifts,
    )


def _open_some_doors(
    solid: np.ndarray,
    passable: np.ndarray,
    label: np.ndarray,
    semantic_map: SemanticMap,
    rng: np.random.Generator,
    share_open: float,
) -> None:
    """Open each door of the fine world grid (a connected run of door cells the robot
    drives through) with probability ``share_open``, in place."""
    door_id = semantic_map.class_id("door")
    if door_id is None:
        return
    doors, num = ndimage.label(passable & (label == door_id), structure=np.ones((3, 3)))
    opened = np.flatnonzero(rng.random(num) < share_open) + 1
    cells = np.isin(doors, opened)
    solid[cells] = False
    passable[cells] = False


def add_furniture(world: World, boxes: list[tuple[float, float, float, float]]) -> World:
    """A copy of ``world`` with extra furniture boxes (for hand-made test scenes).

    Args:
        world: the world.
        boxes: (x_min, y_min, x_max, y_max) in the map frame, metres; the box covers
            the fine cells whose centres lie inside (axis-aligned in the image, so for
            a rotated map origin the corners are taken in map-aligned coordinates).

    Returns:
        The new :class:`World` (the input is not modified).
    """
    semantic_map = world.semantic_map
    ox, oy, yaw = semantic_map.origin
    cos_y, sin_y = math.cos(yaw), math.sin(yaw)
    res = world.resolution
    hf = world.solid.shape[0]
    solid, label, passable = world.solid.copy(), world.label.copy(), world.passable.copy()
    added = []
    for x0, y0, x1, y1 in boxes:
        us, vs = [], []
        for x, y in ((x0, y0), (x1, y1)):
            us.append(cos_y * (x - ox) + sin_y * (y - oy))
            vs.append(-sin_y * (x - ox) + cos_y * (y - oy))
        c0, c1 = math.ceil(min(us) / res - 0.5), math.floor(max(us) / res - 0.5) + 1
        v0, v1 = math.ceil(min(vs) / res - 0.5), math.floor(max(vs) / res - 0.5) + 1
        r0, r1 = max(0, hf - v1), max(0, hf - v0)
        c0, c1 = max(0, c0), max(0, c1)
        solid[r0:r1, c0:c1] = True
        passable[r0:r1, c0:c1] = False
        label[r0:r1, c0:c1] = 0
        added.append((r0, r1, c0, c1))
    return World(
        solid=solid,
        passable=passable,
        label=label,
        upsample=world.upsample,
        semantic_map=semantic_map,
        scale=world.scale,
        furniture=np.concatenate([world.furniture, np.asarray(added, np.int64).reshape(-1, 4)]),
        door_shift_m=world.door_shift_m,
    )


def cast_rays(
    world: World, x: np.ndarray, y: np.ndarray, angle: np.ndarray, max_range_m: float
) -> tuple[np.ndarray, np.ndarray]:
    """Exact grid traversal of rays through the world's fine grid.

    Args:
        world: the world.
        x, y: f64[N] ray origins, map frame, map metres.
        angle: f64[N] ray directions, map frame, rad.
        max_range_m: give up after this distance, map metres.

    Returns:
        (distance f64[N] map metres to the first solid cell, inf when none within
        ``max_range_m`` or the ray leaves the map; label u8[N] of that cell, 0 when
        none).
    """
    semantic_map = world.semantic_map
    ox, oy, yaw = semantic_map.origin
    x, y, angle = (np.asarray(a, np.float64).ravel() for a in (x, y, angle))
    n = x.size
    cos_y, sin_y = math.cos(yaw), math.sin(yaw)
    res = world.resolution
    # Map-aligned coordinates in fine cells, v pointing up (row = Hf - 1 - floor(gv)).
    gu = (cos_y * (x - ox) + sin_y * (y - oy)) / res
    gv = (-sin_y * (x - ox) + cos_y * (y - oy)) / res
    du, dv = np.cos(angle - yaw), np.sin(angle - yaw)
    hf, wf = world.solid.shape
    max_t = max_range_m / res

    col = np.floor(gu).astype(np.int64)
    vrow = np.floor(gv).astype(np.int64)
    step_u = np.where(du > 0, 1, -1)
    step_v = np.where(dv > 0, 1, -1)
    with np.errstate(divide="ignore", invalid="ignore"):
        delta_u = np.where(du != 0, 1.0 / np.abs(du), np.inf)
        delta_v = np.where(dv != 0, 1.0 / np.abs(dv), np.inf)
        t_u = np.where(du > 0, (col + 1 - gu) * delta_u, np.where(du < 0, (gu - col) * delta_u, np.inf))
        t_v = np.where(dv > 0, (vrow + 1 - gv) * delta_v, np.where(dv < 0, (gv - vrow) * delta_v, np.inf))

    distance = np.full(n, np.inf)
    label = np.zeros(n, np.uint8)
    inside = (col >= 0) & (col < wf) & (vrow >= 0) & (vrow < hf)
    armed = np.ones(n, bool)  # False while the ray is still in the doorway it started in
    start = np.flatnonzero(inside)
    rows0 = hf - 1 - vrow[start]
    hit0 = world.solid[rows0, col[start]] & ~world.passable[rows0, col[start]]
    distance[start[hit0]] = 0.0
    label[start[hit0]] = world.label[rows0[hit0], col[start[hit0]]]
    armed[start] = ~world.passable[rows0, col[start]]
    active = start[~hit0]
    max_steps = math.ceil(2 * max_t) + 4
    for _ in range(max_steps):
        if active.size == 0:
            break
        tu, tv = t_u[active], t_v[active]
        take_u = tu < tv
        t_enter = np.where(take_u, tu, tv)
        col[active] += np.where(take_u, step_u[active], 0)
        vrow[active] += np.where(take_u, 0, step_v[active])
        t_u[active] = np.where(take_u, tu + delta_u[active], tu)
        t_v[active] = np.where(take_u, tv, tv + delta_v[active])
        c, v = col[active], vrow[active]
        ok = (c >= 0) & (c < wf) & (v >= 0) & (v < hf) & (t_enter <= max_t)
        r = hf - 1 - np.where(ok, v, 0)
        c_safe = np.where(ok, c, 0)
        solid = world.solid[r, c_safe] & ok
        door = world.passable[r, c_safe] & ok
        hit = solid & (armed[active] | ~door)
        hit_idx = active[hit]
        distance[hit_idx] = t_enter[hit] * res
        label[hit_idx] = world.label[r[hit], c_safe[hit]]
        armed[active] |= ~door
        active = active[ok & ~hit]
    return distance, label


def column_bearings(num_columns: int, hfov_deg: float = KINECT_HFOV_DEG) -> np.ndarray:
    """f32[K] bearings of a pinhole camera's columns: atan2(cx - u, fx), + to the left.

    With fx = (K / 2) / tan(hfov / 2) and cx = (K - 1) / 2 (OpenCV: pixel u's centre
    at x = u), the outer pixel *edges* span the field of view.
    """
    if num_columns < 1:
        raise ValueError(f"num_columns must be >= 1, got {num_columns}")
    fx = (num_columns / 2) / math.tan(math.radians(hfov_deg) / 2)
    cx = (num_columns - 1) / 2
    u = np.arange(num_columns, dtype=np.float64)
    return np.arctan2(cx - u, fx).astype(np.float32)


def kinect_depth_std(z: np.ndarray) -> np.ndarray:
    """Axial depth noise std (m) of a Kinect v1 at z-depth ``z`` (m)."""
    return 0.0012 + 0.0019 * (np.asarray(z) - 0.4) ** 2


@dataclass(frozen=True)
class SedarCamera:
    """Camera and scan-extraction errors of the simulated SeDAR sensor.

    Attributes:
        num_columns: K.
        hfov_deg: horizontal field of view, degrees.
        depth_min_m: z-depths below this give no range (Kinect near limit).
        range_max_m: planar ranges above this give no range (the sequence's
            ``range_max``).
        label_max_m: labels are seen out to this planar distance; beyond, label 0.
        depth_extra_std_m: depth noise added to the Kinect model (calibration, the
            scanline not being exactly level).
        depth_outlier_prob: chance that a valid range is replaced by a uniform one in
            [depth_min_m, true range] (mixed pixels, reflections).
        confusion_prob: chance that a column's label is replaced by another class id
            (or 0), uniformly.
        bleed_prob: chance that a column next to a label boundary in the image takes
            its neighbour's label.
    """

    num_columns: int = 64
    hfov_deg: float = KINECT_HFOV_DEG
    depth_min_m: float = 0.5
    range_max_m: float = 4.5
    label_max_m: float = 10.0
    depth_extra_std_m: float = 0.005
    depth_outlier_prob: float = 0.005
    confusion_prob: float = 0.02
    bleed_prob: float = 0.25

    def bearings(self) -> np.ndarray:
        """f32[K] column bearings, rad."""
        return column_bearings(self.num_columns, self.hfov_deg)


@dataclass(frozen=True, eq=False)
class Scans:
    """Simulated scans and the truth behind them.

    Attributes:
        label: u8[T, K] observed labels.
        range: f32[T, K] observed planar ranges, world metres, NaN = none.
        true_label: u8[T, K] label of the first surface hit (0 beyond label range).
        true_range: f64[T, K] planar distance to it, world metres (inf: none).
    """

    label: np.ndarray
    range: np.ndarray
    true_label: np.ndarray
    true_range: np.ndarray


def simulate_scans(
    world: World,
    poses: np.ndarray,
    rng: np.random.Generator,
    camera: SedarCamera | None = None,
    sensor_offset: tuple[float, float, float] = (0.0, 0.0, 0.0),
    range_mode: str = "depth",
) -> Scans:
    """SeDAR scans of a trajectory.

    Args:
        world: the world (from :func:`make_world`).
        poses: f64[T, 3] true base poses x, y (map metres), yaw (rad), map frame.
        rng: numpy Generator.
        camera: the camera model (default :class:`SedarCamera`).
        sensor_offset: x, y (world metres), theta (rad) of the camera in the base frame.
        range_mode: "depth" (ranges) or "none" (RGB only: every range NaN).

    Returns:
        The :class:`Scans`.
    """
    if range_mode not in ("depth", "none"):
        raise ValueError(f"range_mode must be 'depth' or 'none', got {range_mode!r}")
    camera = camera or SedarCamera()
    poses = np.asarray(poses, np.float64).reshape(-1, 3)
    num_frames, k = poses.shape[0], camera.num_columns
    bearing = camera.bearings().astype(np.float64)
    sx, sy, sth = sensor_offset
    cos_p, sin_p = np.cos(poses[:, 2]), np.sin(poses[:, 2])
    # The offset is in world metres; the raycast runs in map metres.
    cam_x = poses[:, 0] + (cos_p * sx - sin_p * sy) / world.scale
    cam_y = poses[:, 1] + (sin_p * sx + cos_p * sy) / world.scale
    angle = poses[:, 2:3] + sth + bearing[None, :]
    dist_map, true_label = cast_rays(
        world,
        np.repeat(cam_x, k),
        np.repeat(cam_y, k),
        angle.ravel(),
        camera.label_max_m / world.scale,
    )
    true_range = (dist_map * world.scale).reshape(num_frames, k)
    true_label = true_label.reshape(num_frames, k)
    true_label = np.where(true_range <= camera.label_max_m, true_label, 0).astype(np.uint8)

    label = _bleed(true_label, rng, camera.bleed_prob)
    ids = np.array([0, *sorted(world.semantic_map.classes)], np.uint8)
    confuse = rng.random((num_frames, k)) < camera.confusion_prob
    if ids.size > 1 and np.any(confuse):
        # A uniformly drawn *other* id: offset the current id's position by 1..n-1.
        position = np.searchsorted(ids, label[confuse])
        position = np.minimum(position, ids.size - 1)
        offset = rng.integers(1, ids.size, size=position.size)
        label[confuse] = ids[(position + offset) % ids.size]

    rng_out = np.full((num_frames, k), np.nan, np.float32)
    if range_mode == "depth":
        cos_b = np.broadcast_to(np.cos(bearing)[None, :], true_range.shape)
        z = true_range * cos_b
        seen = np.flatnonzero(np.isfinite(z))
        zs = z.ravel()[seen]
        std = np.hypot(kinect_depth_std(zs), camera.depth_extra_std_m)
        noisy = zs + rng.normal(size=zs.shape) * std
        outlier = rng.random(zs.shape) < camera.depth_outlier_prob
        low = camera.depth_min_m
        noisy[outlier] = rng.uniform(low, np.maximum(zs[outlier], low))
        planar = noisy / cos_b.ravel()[seen]
        valid = (noisy >= low) & (planar <= camera.range_max_m)
        flat = rng_out.ravel()
        flat[seen[valid]] = planar[valid]
        rng_out = flat.reshape(num_frames, k)
    return Scans(label=label, range=rng_out, true_label=true_label, true_range=true_range)


def _bleed(labels: np.ndarray, rng: np.random.Generator, prob: float) -> np.ndarray:
    """Columns at a label boundary take a differing neighbour's label with ``prob``."""
    out = labels.copy()
    if labels.shape[1] < 2 or prob <= 0:
        return out
    left = np.full(labels.shape, -1, np.int16)
    right = np.full(labels.shape, -1, np.int16)
    left[:, 1:] = labels[:, :-1]
    right[:, :-1] = labels[:, 1:]
    differs_l = (left >= 0) & (left != labels)
    differs_r = (right >= 0) & (right != labels)
    pick_right = np.where(differs_l & differs_r, rng.random(labels.shape) < 0.5, differs_r)
    neighbour = np.where(pick_right, right, left)
    bleed = (differs_l | differs_r) & (rng.random(labels.shape) < prob)
    out[bleed] = neighbour[bleed].astype(np.uint8)
    return out
