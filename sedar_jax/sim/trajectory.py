"""Room-to-room robot trajectories on a floorplan, and wheel odometry with drift.

The robot (a TurtleBot-like differential drive, radius :data:`ROBOT_RADIUS_M`) drives
from a point in one room to a point in another, through the doors:

1. **Free space.** Cells that are free in the map and in the extra ``obstacles``
   (furniture), inside the building, and at least ``robot_radius + margin`` from
   anything else (a Euclidean distance transform, scipy). The outside of the
   building (the free region that touches the image border) is never entered.
2. **Regions.** Cutting the free space at the door cells leaves one connected region
   per room or corridor; every leg ends in a different region than it started.
3. **Plan.** Dijkstra on the 8-connected grid (``scipy.sparse.csgraph``) with an edge
   cost that grows near walls (clearance under 1 m costs up to 5x), so paths run
   along the middle of corridors and doorways like a navigation stack's.
4. **Smooth.** The cell path is resampled every 5 cm and smoothed with a Gaussian
   (sigma 0.4 m); if that brings it closer than ``robot_radius`` to an obstacle,
   sigma is halved until it does not.
5. **Time.** The smoothed path is followed exactly: speed limited by ``max_speed``,
   by ``max_turn_rate / curvature`` and by ``max_accel`` (a forward and a backward
   pass), rotating in place to face each new leg, with a pause and sometimes a look
   around at every goal.

The trajectory is then sampled at ``rate_hz`` (default :data:`FRAME_RATE_HZ` = 5 Hz:
one SeDAR scan every ~8 cm at 0.4 m/s, as often as the paper's filter updates) with a
little stamp jitter, stamps starting near 1.7e9 s (a ROS-era Unix time, so a float32
stamp would visibly break).

:func:`noisy_odometry` integrates noisy motion increments in the form of the
odometry motion model (Thrun, Burgard, Fox, *Probabilistic Robotics*, Table 5.6:
rot1, trans, rot2 with alpha noise) plus the systematic errors of real wheels (a
translation scale error, a rotation scale error and a yaw drift per metre), in an
odometry frame that is offset and rotated from the map frame.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy import ndimage
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from sedar_jax.io.maps import FREE, SemanticMap

ROBOT_RADIUS_M = 0.2
FRAME_RATE_HZ = 5.0
START_STAMP_S = 1.7e9

_NEIGHBOURS = ((0, 1), (1, 0), (1, 1), (1, -1))  # the other four are these reversed


@dataclass(frozen=True)
class MotionLimits:
    """TurtleBot-like limits.

    Attributes:
        max_speed: m/s.
        max_turn_rate: rad/s, while driving and when turning in place.
        max_accel: m/s^2 along the path.
    """

    max_speed: float = 0.4
    max_turn_rate: float = 0.9
    max_accel: float = 0.4


@dataclass(frozen=True, eq=False)
class FreeSpace:
    """Where the robot's centre may go, and the rooms it goes between.

    Attributes:
        traversable: bool[H, W], cells the robot centre may occupy.
        clearance: f64[H, W], metres from each cell centre to the nearest cell that is
            not free (or is furniture / outside the building).
        regions: i32[H, W], 1..num_regions for traversable non-door cells of the main
            connected component (rooms, corridors), 0 elsewhere.
        num_regions: number of regions.
        semantic_map: the map.
    """

    traversable: np.ndarray
    clearance: np.ndarray
    regions: np.ndarray
    num_regions: int
    semantic_map: SemanticMap


def outside_mask(semantic_map: SemanticMap) -> np.ndarray:
    """bool[H, W]: free, non-door cells connected to the image border (outside the building).

    Doors are treated as closed, so a building with an entrance is still "inside".
    """
    door = semantic_map.mask("door")
    free = (semantic_map.occupancy == FREE) & ~door
    labels, _ = ndimage.label(free)
    border = np.unique(np.concatenate([labels[0], labels[-1], labels[:, 0], labels[:, -1]]))
    border = border[border > 0]
    return np.isin(labels, border)


def free_space(
    semantic_map: SemanticMap,
    obstacles: np.ndarray | None = None,
    robot_radius_m: float = ROBOT_RADIUS_M,
    margin_m: float = 0.1,
    min_region_m2: float = 1.5,
) -> FreeSpace:
    """Traversable cells, clearance and rooms of a map.

    Args:
        semantic_map: the floorplan.
        obstacles: optional bool[H, W] extra obstacles (e.g. furniture of the
            simulated world) in map cells.
        robot_radius_m: robot radius, metres.
        margin_m: extra distance kept from obstacles when planning, metres.
        min_region_m2: regions smaller than this (nooks, door reveals) get no goals.

    Returns:
        The :class:`FreeSpace`.
    """
    res = semantic_map.resolution
    outside = outside_mask(semantic_map)
    free = (semantic_map.occupancy == FREE) & ~outside
    if obstacles is not None:
        free &= ~obstacles
    # A plain laser map has no closed building: its free space runs to the border and
    # only a few pockets look enclosed. Then drive anywhere free (the rule of
    # sedar_jax.fields.interior_free_mask: enclosed space under a tenth of the free).
    all_free = semantic_map.occupancy == FREE
    if free.sum() < 0.1 * all_free.sum():
        free = all_free if obstacles is None else all_free & ~obstacles
    clearance = ndimage.distance_transform_edt(free) * res
    traversable = clearance > robot_radius_m + margin_m
    components, count = ndimage.label(traversable, structure=np.ones((3, 3)))
    if count == 0:
        raise ValueError("no cell of the map is wide enough for the robot")
    sizes = np.bincount(components.ravel())
    sizes[0] = 0
    traversable = components == int(np.argmax(sizes))
    cut = traversable & ~semantic_map.mask("door")
    regions, num = ndimage.label(cut)
    areas = np.bincount(regions.ravel(), minlength=num + 1) * res * res
    keep = np.zeros(num + 1, bool)
    keep[1:] = areas[1:] >= min_region_m2
    if not np.any(keep):
        keep[1:] = areas[1:] > 0
    renumber = np.cumsum(keep) * keep
    regions = renumber[regions].astype(np.int32)
    return FreeSpace(traversable, clearance, regions, int(keep.sum()), semantic_map)


class GridPlanner:
    """Shortest paths on the traversable grid, cheaper along the middle of free space.

    Args:
        space: the :class:`FreeSpace`.
        clearance_ref_m: clearance below which the cost grows.
        clearance_weight: the cost at zero clearance is ``1 + clearance_weight``
            times the length.
    """

    def __init__(self, space: FreeSpace, clearance_ref_m: float = 1.0, clearance_weight: float = 4.0) -> None:
        self.space = space
        height, width = space.traversable.shape
        self.shape = (height, width)
        penalty = 1.0 + clearance_weight * np.clip(1.0 - space.clearance / clearance_ref_m, 0.0, 1.0)
        flat = np.flatnonzero(space.traversable.ravel())
        self.index = np.full(height * width, -1, np.int64)
        self.index[flat] = np.arange(flat.size)
        self.cells = flat
        rows, cols = np.divmod(flat, width)
        src, dst, cost = [], [], []
        for dr, dc in _NEIGHBOURS:
            r2, c2 = rows + dr, cols + dc
            ok = (r2 >= 0) & (r2 < height) & (c2 >= 0) & (c2 < width)
            ok[ok] = space.traversable[r2[ok], c2[ok]]
            a = self.index[rows[ok] * width + cols[ok]]
            b = self.index[r2[ok] * width + c2[ok]]
            length = math.hypot(dr, dc)
            w = 0.5 * length * (penalty[rows[ok], cols[ok]] + penalty[r2[ok], c2[ok]])
            src += [a, b]
            dst += [b, a]
            cost += [w, w]
        n = flat.size
        self.graph = coo_matrix(
            (np.concatenate(cost), (np.concatenate(src), np.concatenate(dst))), shape=(n, n)
        ).tocsr()

    def plan(self, start: tuple[int, int], goal: tuple[int, int]) -> np.ndarray:
        """i64[N, 2] (row, col) cells from ``start`` to ``goal``, both traversable.

        Raises:
            ValueError: if either end is not traversable or no path exists.
        """
        width = self.shape[1]
        a = self.index[start[0] * width + start[1]]
        b = self.index[goal[0] * width + goal[1]]
        if a < 0 or b < 0:
            raise ValueError(f"start {start} or goal {goal} is not traversable")
        _, predecessors = dijkstra(self.graph, indices=int(a), return_predecessors=True)
        if predecessors[b] < 0 and a != b:
            raise ValueError(f"no path from {start} to {goal}")
        nodes = [int(b)]
        while nodes[-1] != a:
            nodes.append(int(predecessors[nodes[-1]]))
        flat = self.cells[np.asarray(nodes[::-1])]
        return np.column_stack(np.divmod(flat, width))


def _clearance_at(space: FreeSpace, xy: np.ndarray) -> np.ndarray:
    row, col = space.semantic_map.world_to_pixel(xy[:, 0], xy[:, 1])
    h, w = space.clearance.shape
    inside = (row >= 0) & (row < h) & (col >= 0) & (col < w)
    out = np.zeros(len(xy))
    out[inside] = space.clearance[row[inside], col[inside]]
    return out


def smooth_path(
    space: FreeSpace,
    cells: np.ndarray,
    spacing_m: float = 0.05,
    sigma_m: float = 0.4,
    robot_radius_m: float = ROBOT_RADIUS_M,
) -> np.ndarray:
    """Cell path -> f64[N, 2] smooth world path (x, y), keeping ``robot_radius_m`` clearance.

    The end points stay where they are. Sigma is halved until every point clears
    obstacles by ``robot_radius_m`` (the raw cell path clears them by radius + margin).
    """
    x, y = space.semantic_map.pixel_to_world(cells[:, 0], cells[:, 1])
    xy = np.column_stack([x, y])
    seg = np.linalg.norm(np.diff(xy, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    if s[-1] < spacing_m:
        return xy[[0, -1]] if len(xy) > 1 else xy
    n = max(2, math.ceil(s[-1] / spacing_m) + 1)
    grid = np.linspace(0.0, s[-1], n)
    raw = np.column_stack([np.interp(grid, s, xy[:, 0]), np.interp(grid, s, xy[:, 1])])
    sigma = sigma_m / (s[-1] / (n - 1))
    while sigma >= 0.5:
        smooth = ndimage.gaussian_filter1d(raw, sigma, axis=0, mode="nearest")
        # Blend back to the exact end points over ~2 sigma so the leg starts and ends
        # where it was planned.
        ramp = np.clip(np.minimum(np.arange(n), np.arange(n)[::-1]) / (2 * sigma), 0.0, 1.0)[:, None]
        smooth = ramp * smooth + (1 - ramp) * raw
        if np.all(_clearance_at(space, smooth) >= robot_radius_m):
            return smooth
        sigma /= 2
    return raw


def _wrap(angle: np.ndarray | float) -> np.ndarray:
    """Angles to (-pi, pi]."""
    return -((-np.asarray(angle) + np.pi) % (2 * np.pi) - np.pi)


@dataclass
class _Timeline:
    """Piecewise-linear (t, x, y, unwrapped yaw) knots of the robot's motion."""

    t: list[float] = field(default_factory=list)
    x: list[float] = field(default_factory=list)
    y: list[float] = field(default_factory=list)
    yaw: list[float] = field(default_factory=list)

    def add(self, t: float, x: float, y: float, yaw: float) -> None:
        if self.t and t <= self.t[-1] + 1e-9:
            self.x[-1], self.y[-1], self.yaw[-1] = x, y, yaw
            return
        self.t.append(t)
        self.x.append(x)
        self.y.append(y)
        self.yaw.append(yaw)

    @property
    def end(self) -> float:
        return self.t[-1]

    def turn_to(self, yaw: float, rate: float) -> None:
        """Rotate in place to ``yaw`` (taking the short way round)."""
        target = self.yaw[-1] + float(_wrap(yaw - self.yaw[-1]))
        self.turn_by(target - self.yaw[-1], rate)

    def turn_by(self, angle: float, rate: float) -> None:
        if abs(angle) > 1e-9:
            self.add(self.end + abs(angle) / rate, self.x[-1], self.y[-1], self.yaw[-1] + angle)

    def wait(self, seconds: float) -> None:
        self.add(self.end + seconds, self.x[-1], self.y[-1], self.yaw[-1])


def _follow(timeline: _Timeline, path: np.ndarray, limits: MotionLimits) -> None:
    """Append the timed traversal of a smooth path (already facing its start tangent)."""
    d = np.diff(path, axis=0)
    ds = np.linalg.norm(d, axis=1)
    keep = ds > 1e-9
    if not np.any(keep):
        return
    d, ds = d[keep], ds[keep]
    pts = np.vstack([path[:1], path[1:][keep]])
    heading = np.unwrap(np.arctan2(d[:, 1], d[:, 0]))
    heading += timeline.yaw[-1] + float(_wrap(heading[0] - timeline.yaw[-1])) - heading[0]
    # Heading at each knot: the segment heading, averaged at interior knots.
    knot_yaw = np.concatenate([[heading[0]], 0.5 * (heading[:-1] + heading[1:]), [heading[-1]]])
    dyaw = np.abs(np.diff(knot_yaw))
    curvature = dyaw / ds
    v_seg = np.minimum(limits.max_speed, limits.max_turn_rate / np.maximum(curvature, 1e-9))
    v = np.concatenate([[0.0], np.minimum(v_seg[:-1], v_seg[1:]), [0.0]])
    for i in range(1, len(v)):  # accelerate
        v[i] = min(v[i], math.sqrt(v[i - 1] ** 2 + 2 * limits.max_accel * ds[i - 1]))
    for i in range(len(v) - 2, -1, -1):  # brake
        v[i] = min(v[i], math.sqrt(v[i + 1] ** 2 + 2 * limits.max_accel * ds[i]))
    dt = np.maximum(ds / np.maximum(0.5 * (v[:-1] + v[1:]), 1e-6), dyaw / limits.max_turn_rate)
    t = timeline.end + np.cumsum(dt)
    for k in range(len(t)):
        timeline.add(float(t[k]), float(pts[k + 1, 0]), float(pts[k + 1, 1]), float(knot_yaw[k + 1]))


@dataclass(frozen=True, eq=False)
class Trajectory:
    """A sampled ground-truth trajectory.

    Attributes:
        stamp: f64[T] seconds.
        pose: f64[T, 3] x, y (m), yaw (rad, in (-pi, pi]) of the base, map frame.
        regions: region ids (see :class:`FreeSpace`) of the goals, in visiting order.
        length_m: length of the driven path, metres.
    """

    stamp: np.ndarray
    pose: np.ndarray
    regions: list[int]
    length_m: float


def _goal_cell(space: FreeSpace, rng: np.random.Generator, region: int) -> tuple[int, int]:
    """A random cell of ``region`` well away from its walls (and from its doors)."""
    mask = space.regions == region
    clearance = np.where(mask, space.clearance, 0.0)
    # Well inside: in a 3.5 m wide office the middle 1.5 m strip, not the doorway.
    threshold = min(1.0, 0.7 * float(clearance.max()))
    rows, cols = np.nonzero(clearance >= threshold)
    k = int(rng.integers(len(rows)))
    return int(rows[k]), int(cols[k])


def simulate_trajectory(
    semantic_map: SemanticMap,
    rng: np.random.Generator,
    *,
    num_frames: int | None = None,
    duration_s: float | None = None,
    num_goals: int = 6,
    rate_hz: float = FRAME_RATE_HZ,
    limits: MotionLimits | None = None,
    obstacles: np.ndarray | None = None,
    space: FreeSpace | None = None,
    start_away_from: tuple[float, float] | None = None,
    t0: float | None = None,
    stamp_jitter_s: float = 0.002,
) -> Trajectory:
    """Drive from room to room through doors and sample the poses at ``rate_hz``.

    Args:
        semantic_map: the floorplan (the map frame is the trajectory's frame).
        rng: numpy Generator (the only source of randomness).
        num_frames: T; keeps adding goals until the trajectory is long enough.
        duration_s: alternative to ``num_frames``: T = floor(duration * rate) + 1.
        num_goals: with neither ``num_frames`` nor ``duration_s``: the number of legs.
        rate_hz: frame rate, Hz.
        limits: speed limits (default :class:`MotionLimits`).
        obstacles: optional bool[H, W] extra obstacles in map cells (furniture).
        space: a precomputed :func:`free_space` (then ``obstacles`` is ignored).
        start_away_from: start in a region that does not contain this (x, y), is not
            the largest region (the corridors) and, when the map allows, at least 5 m
            from it (a kidnapping's destination).
        t0: first stamp, s; default 1.7e9 plus a random offset under a day.
        stamp_jitter_s: each stamp is off its nominal time by up to this much.

    Returns:
        The :class:`Trajectory`.
    """
    limits = limits or MotionLimits()
    if space is None:
        space = free_space(semantic_map, obstacles)
    if space.num_regions == 0:
        raise ValueError("the map has no region to drive in")
    if num_frames is None and duration_s is not None:
        num_frames = math.floor(duration_s * rate_hz) + 1
    if num_frames is not None and num_frames < 1:
        raise ValueError(f"num_frames must be >= 1, got {num_frames}")
    planner = GridPlanner(space)

    regions = list(range(1, space.num_regions + 1))
    if start_away_from is None:
        region = int(rng.choice(regions))
        cell = _goal_cell(space, rng, region)
    else:
        cell, region = _far_start(space, rng, start_away_from)
    x0, y0 = semantic_map.pixel_to_world(cell[0], cell[1])
    timeline = _Timeline()
    timeline.add(0.0, float(x0), float(y0), float(rng.uniform(-math.pi, math.pi)))
    visited = [region]
    length = 0.0
    needed = None if num_frames is None else (num_frames - 1) / rate_hz + 1.0
    legs = 0
    while (needed is None and legs < num_goals) or (needed is not None and timeline.end < needed):
        legs += 1
        if legs > 10_000:
            raise RuntimeError("trajectory generation does not progress")
        others = [r for r in regions if r != region] or regions
        region = int(rng.choice(others))
        goal = _goal_cell(space, rng, region)
        if goal == cell:
            continue
        path = smooth_path(space, planner.plan(cell, goal))
        cell = goal
        visited.append(region)
        if len(path) < 2:
            continue
        length += float(np.sum(np.linalg.norm(np.diff(path, axis=0), axis=1)))
        lead = path[min(len(path) - 1, 4)] - path[0]
        timeline.turn_to(math.atan2(lead[1], lead[0]), limits.max_turn_rate)
        _follow(timeline, path, limits)
        timeline.wait(float(rng.uniform(0.5, 2.0)))
        if rng.random() < 0.5:  # look around the room
            timeline.turn_by(
                float(rng.choice([-1, 1]) * rng.uniform(0.5, 1.5) * math.pi), limits.max_turn_rate
            )

    if num_frames is None:
        num_frames = math.floor(timeline.end * rate_hz) + 1
    nominal = np.arange(num_frames) / rate_hz
    times = nominal + rng.uniform(-stamp_jitter_s, stamp_jitter_s, num_frames)
    times[0] = 0.0
    knots_t = np.asarray(timeline.t)
    pose = np.column_stack(
        [
            np.interp(times, knots_t, timeline.x),
            np.interp(times, knots_t, timeline.y),
            _wrap(np.interp(times, knots_t, timeline.yaw)),
        ]
    )
    if t0 is None:
        t0 = START_STAMP_S + float(rng.uniform(0.0, 86_400.0))
    return Trajectory(stamp=t0 + times, pose=pose, regions=visited, length_m=length)


def _far_start(
    space: FreeSpace, rng: np.random.Generator, away: tuple[float, float], min_distance_m: float = 5.0
) -> tuple[tuple[int, int], int]:
    row, col = space.semantic_map.world_to_pixel(np.array([away[0]]), np.array([away[1]]))
    h, w = space.regions.shape
    here = int(space.regions[row[0], col[0]]) if 0 <= row[0] < h and 0 <= col[0] < w else 0
    # "Another room": not the one it was in and, where there is a choice, not the
    # corridors (the largest region).
    areas = np.bincount(space.regions.ravel(), minlength=space.num_regions + 1)
    corridor = int(np.argmax(areas[1:])) + 1
    candidates = [r for r in range(1, space.num_regions + 1) if r not in (here, corridor)]
    candidates = candidates or [r for r in range(1, space.num_regions + 1) if r != here] or [here]
    best = None
    for _ in range(50):
        region = int(rng.choice(candidates))
        cell = _goal_cell(space, rng, region)
        x, y = space.semantic_map.pixel_to_world(cell[0], cell[1])
        if math.hypot(float(x) - away[0], float(y) - away[1]) >= min_distance_m:
            return cell, region
        best = best or (cell, region)
    assert best is not None
    return best


def noisy_odometry(
    poses: np.ndarray,
    rng: np.random.Generator,
    *,
    alphas: tuple[float, float, float, float] = (0.02, 0.01, 0.02, 0.005),
    translation_scale_std: float = 0.01,
    rotation_scale_std: float = 0.01,
    yaw_drift_std: float = 0.005,
    origin: tuple[float, float, float] | None = None,
    unseen: np.ndarray | None = None,
) -> np.ndarray:
    """Wheel odometry for a true trajectory: noisy increments integrated in an odom frame.

    Each frame-to-frame motion is split into (rot1, trans, rot2) as in the odometry
    motion model (Probabilistic Robotics, Table 5.6) and perturbed with zero-mean
    Gaussian noise of standard deviation ``sqrt(a1 rot^2 + a2 trans^2)`` (rotations)
    and ``sqrt(a3 trans^2 + a4 (rot1^2 + rot2^2))`` (translation), the alphas of AMCL.
    On top, per sequence: ``trans *= 1 + e_t``, ``rot *= 1 + e_r`` and a yaw drift
    ``b |trans|`` with e_t, e_r, b zero-mean normals (wheel radius and wheel base
    errors). The noise is per frame, so like AMCL's it depends on the frame rate.

    Args:
        poses: f64[T, 3] true x, y (m), yaw (rad) of the base (any fixed frame).
        rng: numpy Generator.
        alphas: (a1 rad^2/rad^2, a2 rad^2/m^2, a3 m^2/m^2, a4 m^2/rad^2).
        translation_scale_std: std of e_t (dimensionless).
        rotation_scale_std: std of e_r (dimensionless).
        yaw_drift_std: std of b, rad per metre.
        origin: odom pose of frame 0 (x, y, yaw); default random, so the odom frame
            differs from the map frame by an offset and a rotation.
        unseen: optional bool[T]: True at frame i when the motion from frame i - 1 to i
            is invisible to the wheels (the robot was carried): the increment is zero.

    Returns:
        f64[T, 3] x, y, yaw (in (-pi, pi]) in the odometry frame.
    """
    poses = np.asarray(poses, np.float64)
    num = poses.shape[0]
    a1, a2, a3, a4 = alphas
    if origin is None:
        origin = (rng.uniform(-20, 20), rng.uniform(-20, 20), rng.uniform(-math.pi, math.pi))
    e_t = rng.normal(0.0, translation_scale_std)
    e_r = rng.normal(0.0, rotation_scale_std)
    drift = rng.normal(0.0, yaw_drift_std)

    dx, dy = np.diff(poses[:, 0]), np.diff(poses[:, 1])
    trans = np.hypot(dx, dy)
    dyaw = _wrap(np.diff(poses[:, 2]))
    rot1 = np.where(trans > 1e-6, _wrap(np.arctan2(dy, dx) - poses[:-1, 2]), 0.0)
    # Driving backwards: a small rot1 and a negative translation, not a half turn.
    backwards = np.abs(rot1) > math.pi / 2
    rot1 = np.where(backwards, _wrap(rot1 - math.pi), rot1)
    trans = np.where(backwards, -trans, trans)
    rot2 = _wrap(dyaw - rot1)
    noise = rng.normal(size=(3, num - 1))
    rot1_hat = rot1 * (1 + e_r) + noise[0] * np.sqrt(a1 * rot1**2 + a2 * trans**2)
    trans_hat = trans * (1 + e_t) + noise[1] * np.sqrt(a3 * trans**2 + a4 * (rot1**2 + rot2**2))
    rot2_hat = rot2 * (1 + e_r) + drift * np.abs(trans) + noise[2] * np.sqrt(a1 * rot2**2 + a2 * trans**2)
    if unseen is not None:
        hidden = np.asarray(unseen, bool)[1:]
        rot1_hat[hidden] = trans_hat[hidden] = rot2_hat[hidden] = 0.0

    odom = np.empty((num, 3))
    odom[0] = origin
    x, y, yaw = (float(v) for v in origin)
    for i in range(num - 1):
        yaw += rot1_hat[i]
        x += trans_hat[i] * math.cos(yaw)
        y += trans_hat[i] * math.sin(yaw)
        yaw += rot2_hat[i]
        odom[i + 1] = x, y, yaw
    odom[:, 2] = _wrap(odom[:, 2])
    return odom
