"""Simulator: floorplan generator, trajectories, odometry, SeDAR sensor, sequences."""

from __future__ import annotations

import math
from functools import cache
from pathlib import Path

import numpy as np
import pytest
from scipy import ndimage

from sedar_jax.io.maps import FREE, OCCUPIED, SemanticMap, load_map
from sedar_jax.io.sequence import load_sequence
from sedar_jax.sim.office import (
    DEFAULT_OFFICE_SEED,
    DOOR,
    WALL,
    WINDOW,
    default_office_path,
    generate_corridor,
    generate_office,
    generate_office_layout,
    generate_small_building,
    generate_small_building_layout,
)
from sedar_jax.sim.sensor import (
    SedarCamera,
    World,
    add_furniture,
    cast_rays,
    column_bearings,
    kinect_depth_std,
    make_world,
    simulate_scans,
)
from sedar_jax.sim.simulate import simulate, simulate_sequence, write_sequence_dir
from sedar_jax.sim.trajectory import free_space, noisy_odometry, outside_mask, simulate_trajectory

SHARED = Path(__file__).resolve().parents[1].parent / "shared"


@cache
def office_layout(seed: int = DEFAULT_OFFICE_SEED):
    return generate_office_layout(seed)


@cache
def small_layout(seed: int = 0):
    return generate_small_building_layout(seed)


# ---------------------------------------------------------------- floorplans


def test_office_is_deterministic_per_seed() -> None:
    a, b, c = generate_office(7), generate_office(7), generate_office(8)
    np.testing.assert_array_equal(a.labels, b.labels)
    np.testing.assert_array_equal(a.occupancy, b.occupancy)
    assert not np.array_equal(a.labels, c.labels)


def test_shipped_office_is_the_seeded_one() -> None:
    path = default_office_path()
    shipped = load_map(path)
    generated = generate_office(DEFAULT_OFFICE_SEED)
    np.testing.assert_array_equal(shipped.labels, generated.labels)
    np.testing.assert_array_equal(shipped.occupancy, generated.occupancy)
    assert shipped.classes == {1: "wall", 2: "door", 3: "window"}
    assert shipped.size_m == pytest.approx((49.0, 49.0))
    assert shipped.resolution == pytest.approx(0.1)
    total = sum(p.stat().st_size for p in path.parent.iterdir())
    assert total < 400_000


def _door_components(semantic_map: SemanticMap) -> list[tuple[slice, slice]]:
    labelled, _ = ndimage.label(semantic_map.labels == DOOR, structure=np.ones((3, 3)))
    return ndimage.find_objects(labelled)


@pytest.mark.parametrize(("kind", "seed"), [("office", DEFAULT_OFFICE_SEED), ("office", 3), ("small", 0)])
def test_floorplan_structure(kind: str, seed: int) -> None:
    layout = office_layout(seed) if kind == "office" else small_layout(seed)
    m = layout.map
    res = m.resolution
    assert m.classes == {WALL: "wall", DOOR: "door", WINDOW: "window"}
    # Doors are free, walls and windows occupied; nothing unknown.
    assert np.all(m.occupancy[m.labels == DOOR] == FREE)
    assert np.all(m.occupancy[(m.labels == WALL) | (m.labels == WINDOW)] == OCCUPIED)
    assert np.all(m.labels[m.occupancy == OCCUPIED] != 0)
    assert set(np.unique(m.occupancy).tolist()) == {FREE, OCCUPIED}
    # 1 m free margin around the building.
    margin = round(1.0 / res)
    ring = np.ones(m.occupancy.shape, bool)
    ring[margin:-margin, margin:-margin] = False
    assert np.all(m.occupancy[ring] == FREE)

    outside = outside_mask(m)
    inside_free = (m.occupancy == FREE) & ~outside
    # Every room and corridor is one connected free space through the doors ...
    _, num_open = ndimage.label(inside_free)
    assert num_open == 1
    # ... and closing the doors separates every room: one region per room plus the
    # connected corridors.
    closed, num_closed = ndimage.label(inside_free & (m.labels != DOOR))
    assert num_closed == len(layout.rooms) + 1
    corridor_id = closed[layout.corridors[0][0], layout.corridors[0][2]]
    for r0, r1, c0, c1 in layout.rooms:
        ids = np.unique(closed[r0:r1, c0:c1])
        assert ids.size == 1 and ids[0] not in (0, corridor_id)
    # The robot (radius 0.2 m + 0.1 m margin) can reach every room.
    space = free_space(m)
    assert space.num_regions == len(layout.rooms) + 1
    for r0, r1, c0, c1 in layout.rooms:
        assert space.traversable[r0:r1, c0:c1].any()

    # Doors: 0.9-1.0 m wide gaps, one wall thick, between two different regions.
    wall = round(0.2 / res)
    doors = _door_components(m)
    assert len(doors) == len(layout.doors) >= len(layout.rooms)
    for rows, cols in doors:
        long_side = max(rows.stop - rows.start, cols.stop - cols.start) * res
        short_side = min(rows.stop - rows.start, cols.stop - cols.start)
        assert 0.9 - res / 2 <= long_side <= 1.0 + res / 2
        assert short_side == wall
        box = closed[max(rows.start - 1, 0) : rows.stop + 1, max(cols.start - 1, 0) : cols.stop + 1]
        assert len(set(np.unique(box).tolist()) - {0}) == 2

    # Windows: only in exterior walls (within one wall thickness of the outside).
    windows = m.labels == WINDOW
    assert windows.sum() > 0
    near_outside = ndimage.binary_dilation(outside, structure=np.ones((3, 3)), iterations=wall)
    assert np.all(near_outside[windows])
    interior_walls = (m.labels == WALL) & ~near_outside
    assert interior_walls.sum() > 0


def test_office_has_the_papers_ambiguity() -> None:
    layout = office_layout()
    assert len(layout.rooms) >= 30 and len(layout.doors) >= 40
    widths = np.array([c1 - c0 for _, _, c0, c1 in layout.rooms]) * layout.map.resolution
    assert widths.min() >= 2.4
    assert np.std(widths) > 0.3  # varied sizes ...
    # ... but many rooms of (nearly) the same module width.
    counts = np.unique(np.round(widths, 1), return_counts=True)[1]
    assert counts.max() >= 5


def test_small_building_repeats_rooms() -> None:
    layout = small_layout()
    w, h = layout.map.size_m
    assert 20.0 <= w <= 25.0 and h <= 25.0
    sizes = np.array([((r1 - r0), (c1 - c0)) for r0, r1, c0, c1 in layout.rooms]) * layout.map.resolution
    assert len(sizes) >= 8
    assert np.ptp(sizes[:, 1]) <= 0.1  # identical widths
    assert np.ptp(sizes[:, 0]) <= 0.6
    with pytest.raises(ValueError):
        generate_small_building(width_m=15.0)


def test_corridor_map() -> None:
    m = generate_corridor()
    assert m.size_m == pytest.approx((10.0, 4.0))
    xs = np.linspace(1.0, 9.0, 50)
    row, col = m.world_to_pixel(xs, np.zeros_like(xs))
    assert np.all(m.occupancy[row, col] == FREE)
    row, col = m.world_to_pixel(np.array([5.0]), np.array([1.5]))  # beyond the left wall
    assert outside_mask(m)[row[0], col[0]]
    assert len(_door_components(m)) == 3
    assert (m.labels == WINDOW).any()


# ---------------------------------------------------------------- trajectories


def test_trajectory_stays_free_and_goes_through_doors() -> None:
    m = office_layout().map
    rng = np.random.default_rng(4)
    traj = simulate_trajectory(m, rng, num_goals=4)
    assert traj.stamp.dtype == np.float64 and traj.pose.dtype == np.float64
    assert traj.stamp[0] > 1.6e9 and np.all(np.diff(traj.stamp) > 0)
    np.testing.assert_allclose(np.diff(traj.stamp), 0.2, atol=0.005)
    row, col = m.world_to_pixel(traj.pose[:, 0], traj.pose[:, 1])
    assert np.all(m.occupancy[row, col] == FREE)
    assert np.sum(m.labels[row, col] == DOOR) >= 4  # at least in and out of rooms
    # Between every frame, too (a sub-frame check at 1 cm spacing).
    fine = np.linspace(0, 1, 9)[:-1]
    xy = traj.pose[:-1, None, :2] + fine[None, :, None] * np.diff(traj.pose[:, :2], axis=0)[:, None, :]
    row, col = m.world_to_pixel(xy[..., 0].ravel(), xy[..., 1].ravel())
    assert np.all(m.occupancy[row, col] == FREE)
    assert np.all(free_space(m).clearance[row, col] >= 0.2)
    # TurtleBot-like limits.
    dt = np.diff(traj.stamp)
    speed = np.linalg.norm(np.diff(traj.pose[:, :2], axis=0), axis=1) / dt
    turn = np.abs(np.angle(np.exp(1j * np.diff(traj.pose[:, 2])))) / dt
    assert speed.max() <= 0.42 and np.median(speed[speed > 0.05]) > 0.25
    assert turn.max() <= 0.95
    assert np.all(np.abs(traj.pose[:, 2]) <= math.pi)
    assert all(a != b for a, b in zip(traj.regions, traj.regions[1:], strict=False))


def test_trajectory_length_options() -> None:
    m = small_layout().map
    assert simulate_trajectory(m, np.random.default_rng(0), num_frames=57).pose.shape == (57, 3)
    assert simulate_trajectory(m, np.random.default_rng(0), duration_s=10.0).pose.shape == (51, 3)


def test_noisy_odometry() -> None:
    m = small_layout().map
    gt = simulate_trajectory(m, np.random.default_rng(1), num_frames=300).pose
    exact = noisy_odometry(
        gt,
        np.random.default_rng(0),
        alphas=(0, 0, 0, 0),
        translation_scale_std=0,
        rotation_scale_std=0,
        yaw_drift_std=0,
        origin=tuple(gt[0]),
    )
    np.testing.assert_allclose(exact[:, :2], gt[:, :2], atol=1e-9)
    np.testing.assert_allclose(np.angle(np.exp(1j * (exact[:, 2] - gt[:, 2]))), 0, atol=1e-9)

    odom = noisy_odometry(gt, np.random.default_rng(2))
    assert odom.dtype == np.float64 and odom.shape == gt.shape
    # A different frame: far from the ground truth in absolute terms ...
    assert np.linalg.norm(odom[0, :2] - gt[0, :2]) > 0.5 or abs(odom[0, 2] - gt[0, 2]) > 0.1
    # ... but its frame-to-frame motion matches, with small noise that accumulates.
    step_gt = np.linalg.norm(np.diff(gt[:, :2], axis=0), axis=1)
    step_od = np.linalg.norm(np.diff(odom[:, :2], axis=0), axis=1)
    # (AMCL's alpha4 gives even a turn in place a little translation noise.)
    assert np.abs(step_gt - step_od).max() < 0.1
    assert 0 < np.abs(step_gt - step_od).mean() < 0.015
    dyaw_gt = np.angle(np.exp(1j * np.diff(gt[:, 2])))
    dyaw_od = np.angle(np.exp(1j * np.diff(odom[:, 2])))
    assert np.abs(dyaw_gt - dyaw_od).max() < 0.2

    unseen = np.zeros(len(gt), bool)
    unseen[100] = True
    carried = noisy_odometry(gt, np.random.default_rng(2), unseen=unseen)
    np.testing.assert_array_equal(carried[100], carried[99])


# ---------------------------------------------------------------- sensor


def box_room(length: float = 14.0, width: float = 4.0, res: float = 0.05) -> SemanticMap:
    """A closed room, inner x in [0.5, length - 0.5], y in [0.5, width - 0.5].

    The east wall (x >= length - 0.5) is a wall, the west wall a window, a door cell
    block sits in the north wall at x in [3, 4].
    """
    h, w = round(width / res), round(length / res)
    occ = np.full((h, w), OCCUPIED, np.int8)
    lab = np.full((h, w), WALL, np.uint8)
    t = round(0.5 / res)
    occ[t:-t, t:-t] = FREE
    lab[t:-t, t:-t] = 0
    lab[t:-t, :t] = WINDOW
    door_cols = slice(round(3.0 / res), round(4.0 / res))
    occ[:t, door_cols] = FREE
    lab[:t, door_cols] = DOOR
    return SemanticMap(occupancy=occ, labels=lab, classes={1: "wall", 2: "door", 3: "window"}, resolution=res)


def bare_world(semantic_map: SemanticMap, scale_error: float = 0.0) -> World:
    return make_world(
        semantic_map, np.random.default_rng(0), furniture=False, door_shift_m=0.0, scale_error=scale_error
    )


CLEAN = SedarCamera(
    num_columns=5, depth_outlier_prob=0.0, confusion_prob=0.0, bleed_prob=0.0, depth_extra_std_m=0.0
)


def test_column_bearings() -> None:
    b = column_bearings(64)
    assert b.dtype == np.float32 and b.shape == (64,)
    assert b[0] > 0 > b[-1]  # column 0 looks left
    np.testing.assert_allclose(b, -b[::-1], atol=1e-6)
    fx = 32 / math.tan(math.radians(29))
    np.testing.assert_allclose(b, np.arctan2(31.5 - np.arange(64), fx), atol=1e-6)
    assert 2 * math.degrees(b[0]) < 58.0 < 2 * math.degrees(b[0]) + 2
    assert column_bearings(5)[2] == 0.0


def test_wall_straight_ahead_at_known_distance() -> None:
    world = bare_world(box_room())
    # Looking east from x = 10.5: the wall face is at x = 13.5, 3.0 m ahead.
    poses = np.tile([10.5, 2.0, 0.0], (400, 1))
    scans = simulate_scans(world, poses, np.random.default_rng(1), CLEAN)
    centre = scans.range[:, 2]
    assert np.all(scans.label[:, 2] == WALL)
    assert np.all(np.isfinite(centre))
    sigma = float(kinect_depth_std(3.0))
    assert abs(np.mean(centre) - 3.0) < 0.01
    assert np.std(centre) == pytest.approx(sigma, rel=0.2)
    assert np.all(np.abs(centre - 3.0) < 5 * sigma)
    np.testing.assert_allclose(scans.true_range[0, 2], 3.0, atol=1e-9)


def test_depth_limit_and_label_range() -> None:
    world = bare_world(box_room(length=24.0))
    # The window (west wall face at x = 0.5) seen from 8 m: label yes, range no.
    poses = np.array([[8.5, 2.0, math.pi], [11.5, 2.0, math.pi], [3.5, 2.0, math.pi]])
    scans = simulate_scans(world, poses, np.random.default_rng(0), CLEAN)
    assert scans.label[0, 2] == WINDOW and np.isnan(scans.range[0, 2])
    assert scans.label[1, 2] == 0 and np.isnan(scans.range[1, 2])  # 11 m: beyond label range
    assert scans.label[2, 2] == WINDOW and abs(scans.range[2, 2] - 3.0) < 0.05
    # Every range from a long, noisy run respects the limits.
    rng = np.random.default_rng(3)
    poses = np.column_stack([rng.uniform(1, 23, 300), rng.uniform(1, 3, 300), rng.uniform(-3, 3, 300)])
    scans = simulate_scans(world, poses, rng, SedarCamera(num_columns=32, depth_outlier_prob=0.0))
    valid = np.isfinite(scans.range)
    assert valid.any() and (~valid).any()
    assert np.all(scans.range[valid] <= 4.5) and np.all(scans.range[valid] >= 0.5)
    assert np.all(np.isnan(scans.range[scans.true_range > 4.7]))
    assert np.any((scans.true_range > 4.5) & (scans.true_range < 10) & (scans.true_label != 0))
    none = simulate_scans(world, poses[:10], rng, range_mode="none")
    assert np.all(np.isnan(none.range))


def test_furniture_blocks_and_has_no_label() -> None:
    world = add_furniture(bare_world(box_room()), [(7.0, 1.5, 8.0, 2.5)])
    poses = np.array([[10.5, 2.0, math.pi]])  # looking west at the box face, x = 8.0
    scans = simulate_scans(world, poses, np.random.default_rng(0), CLEAN)
    assert scans.true_label[0, 2] == 0
    assert scans.true_range[0, 2] == pytest.approx(2.5, abs=world.resolution)
    assert scans.label[0, 2] == 0 and abs(scans.range[0, 2] - 2.5) < 0.05


def test_doors_stop_rays_but_not_a_camera_in_the_doorway() -> None:
    world = bare_world(box_room())
    north = math.pi / 2
    d, lab = cast_rays(world, np.array([3.5, 3.5, 5.0]), np.array([2.0, 3.7, 3.7]), np.full(3, north), 10.0)
    assert lab[0] == DOOR and d[0] == pytest.approx(1.5, abs=1e-9)  # door face at y = 3.5
    assert lab[1] == 0 and math.isinf(d[1])  # from inside the door: out into the open
    assert lab[2] == WALL and d[2] == 0.0  # a camera inside a wall sees the wall
    # Sideways from the doorway: the door frame (wall) at x = 4.0.
    d, lab = cast_rays(world, np.array([3.5]), np.array([3.7]), np.array([0.0]), 10.0)
    assert lab[0] == WALL and d[0] == pytest.approx(0.5, abs=1e-9)


def test_scale_error_scales_ranges() -> None:
    world = bare_world(box_room(), scale_error=0.05)
    scans = simulate_scans(world, np.array([[10.5, 2.0, 0.0]]), np.random.default_rng(0), CLEAN)
    assert scans.true_range[0, 2] == pytest.approx(3.0 * 1.05, abs=1e-9)


def test_raycast_matches_a_dense_march() -> None:
    rng = np.random.default_rng(5)
    draw = rng.random((40, 50))
    occ = np.where(draw < 0.08, OCCUPIED, FREE).astype(np.int8)
    lab = np.where(occ == OCCUPIED, rng.choice([WALL, WINDOW], occ.shape), 0).astype(np.uint8)
    lab[draw > 0.96] = DOOR  # free door cells: hit, unless the ray starts in them
    m = SemanticMap(occ, lab, {1: "wall", 2: "door", 3: "window"}, 0.1, origin=(-1.0, 2.0, 0.3))
    world = make_world(m, rng, furniture=False, door_shift_m=0.0, upsample=3)
    assert world.passable.any()
    n = 300
    x = rng.uniform(-1, 4, n)
    y = rng.uniform(2, 6, n)
    angle = rng.uniform(-math.pi, math.pi, n)
    dist, label = cast_rays(world, x, y, angle, 3.0)
    # Oracle: march in 0.5 mm steps and look up the fine cell of each sample.
    t = np.arange(0, 3.0, 0.0005)
    ox, oy, yaw = m.origin
    px = x[:, None] + t[None, :] * np.cos(angle)[:, None] - ox
    py = y[:, None] + t[None, :] * np.sin(angle)[:, None] - oy
    u = math.cos(yaw) * px + math.sin(yaw) * py
    v = -math.sin(yaw) * px + math.cos(yaw) * py
    res = world.resolution
    col = np.floor(u / res).astype(int)
    row = world.solid.shape[0] - 1 - np.floor(v / res).astype(int)
    inside = (row >= 0) & (row < world.solid.shape[0]) & (col >= 0) & (col < world.solid.shape[1])
    hits = np.zeros_like(inside)
    hits[inside] = world.solid[row[inside], col[inside]]
    passable = np.zeros_like(inside)
    passable[inside] = world.passable[row[inside], col[inside]]
    hits &= ~np.cumprod(passable, axis=1).astype(bool)  # the doorway the camera stands in
    # A ray that leaves the map never comes back to hit something.
    left = np.cumsum(~inside, axis=1) > 0
    hits &= ~left
    first = np.where(hits.any(axis=1), hits.argmax(axis=1), -1)
    expected = np.where(first >= 0, t[np.maximum(first, 0)], np.inf)
    assert np.array_equal(np.isinf(dist), np.isinf(expected))
    finite = np.isfinite(dist)
    np.testing.assert_allclose(dist[finite], expected[finite], atol=0.0006)
    k = np.flatnonzero(finite & (first > 0))
    np.testing.assert_array_equal(label[k], world.label[row[k, first[k]], col[k, first[k]]])


def test_label_errors_confusion_and_bleeding() -> None:
    world = bare_world(box_room())
    rng = np.random.default_rng(0)
    poses = np.column_stack([rng.uniform(1, 13, 500), rng.uniform(1, 3, 500), rng.uniform(-3, 3, 500)])
    cam = SedarCamera(num_columns=32, confusion_prob=0.05, bleed_prob=0.0)
    scans = simulate_scans(world, poses, rng, cam)
    wrong = scans.label != scans.true_label
    assert wrong.mean() == pytest.approx(0.05, abs=0.01)
    cam = SedarCamera(num_columns=32, confusion_prob=0.0, bleed_prob=0.5)
    scans = simulate_scans(world, poses, rng, cam)
    wrong = scans.label != scans.true_label
    truth = scans.true_label.astype(int)
    boundary = np.zeros_like(wrong)
    boundary[:, 1:] |= truth[:, 1:] != truth[:, :-1]
    boundary[:, :-1] |= truth[:, :-1] != truth[:, 1:]
    assert wrong.any() and not np.any(wrong & ~boundary)
    assert wrong[boundary].mean() == pytest.approx(0.5, abs=0.1)


def test_world_moves_doors_and_places_furniture() -> None:
    m = small_layout().map
    world = make_world(m, np.random.default_rng(2))
    shifts = np.abs(world.door_shift_m)
    assert len(shifts) == len(_door_components(m))
    assert np.all((shifts == 0) | ((shifts >= 0.1 - 1e-9) & (shifts <= 0.3 + 1e-9)))
    assert np.mean(shifts > 0) > 0.5
    f = world.upsample
    assert np.sum(world.label == DOOR) == np.sum(m.labels == DOOR) * f * f  # doors keep their size
    assert not np.array_equal(world.label == DOOR, np.repeat(np.repeat(m.labels == DOOR, f, 0), f, 1))
    assert len(world.furniture) >= 5
    furniture = np.zeros(world.solid.shape, bool)
    for r0, r1, c0, c1 in world.furniture:
        furniture[r0:r1, c0:c1] = True
    assert np.all(world.solid[furniture]) and np.all(world.label[furniture] == 0)
    # Away from doors, out of the corridor, and the robot can still go everywhere.
    door_f = np.repeat(np.repeat(m.labels == DOOR, f, 0), f, 1)
    assert ndimage.distance_transform_edt(~door_f)[furniture].min() * world.resolution >= 1.0
    space = free_space(world.as_map())
    assert space.num_regions == free_space(m).num_regions
    # A trajectory in this world never drives into furniture.
    traj = simulate_trajectory(m, np.random.default_rng(0), num_goals=4, space=space)
    row, col = m.world_to_pixel(traj.pose[:, 0], traj.pose[:, 1])
    assert not np.any(world.furniture_mask()[row, col])
    assert np.all(m.occupancy[row, col] == FREE)


# ---------------------------------------------------------------- end to end


def test_simulate_sequence_deterministic_and_round_trip(tmp_path: Path) -> None:
    m = small_layout().map
    a = simulate_sequence(m, 11, num_frames=120)
    b = simulate_sequence(m, 11, num_frames=120)
    c = simulate_sequence(m, 12, num_frames=120)
    for key in ("stamp", "odom", "label", "range", "groundtruth"):
        np.testing.assert_array_equal(getattr(a, key), getattr(b, key))
    assert not np.array_equal(a.groundtruth, c.groundtruth)
    assert a.num_frames == 120 and a.num_columns == 64
    assert a.range_max == pytest.approx(4.5)
    assert set(np.unique(a.label).tolist()) <= {0, 1, 2, 3}
    write_sequence_dir(a, tmp_path)
    back = load_sequence(tmp_path)
    np.testing.assert_array_equal(back.label, a.label)
    np.testing.assert_array_equal(back.range, a.range)
    np.testing.assert_array_equal(back.stamp, a.stamp)
    np.testing.assert_allclose(back.groundtruth[:, :2], a.groundtruth[:, :2], atol=1e-8)


def test_simulate_rgb_only_and_offset() -> None:
    m = small_layout().map
    seq = simulate_sequence(m, 3, num_frames=30, range_mode="none", num_columns=16, sensor_offset=(0.1, 0, 0))
    assert np.all(np.isnan(seq.range)) and not seq.has_range
    assert seq.range_max == pytest.approx(10.0)
    assert seq.bearing.shape == (16,)
    np.testing.assert_array_equal(seq.sensor_offset, np.array([0.1, 0, 0], np.float32))


def test_kidnap() -> None:
    m = small_layout().map
    sim = simulate(m, 5, num_frames=200, kidnap_at=120)
    gt, odom, stamp = sim.sequence.groundtruth, sim.sequence.odom, sim.sequence.stamp
    jump = np.linalg.norm(gt[120, :2] - gt[119, :2])
    steps = np.linalg.norm(np.diff(gt[:, :2], axis=0), axis=1)
    assert jump >= 5.0 and np.delete(steps, 119).max() < 0.1
    np.testing.assert_array_equal(odom[120], odom[119])  # the wheels saw nothing
    assert np.all(np.diff(stamp) > 0)
    np.testing.assert_allclose(np.diff(stamp), 0.2, atol=0.005)
    space = free_space(sim.world.as_map())
    r0, c0 = m.world_to_pixel(gt[119:120, 0], gt[119:120, 1])
    r1, c1 = m.world_to_pixel(gt[120:121, 0], gt[120:121, 1])
    assert space.regions[r0[0], c0[0]] != space.regions[r1[0], c1[0]]
    with pytest.raises(ValueError):
        simulate(m, 5, num_frames=100, kidnap_at=100)


@pytest.mark.skipif(not (SHARED / "data" / "floorplans").is_dir(), reason="shared floorplans not present")
def test_simulates_in_a_real_floorplan() -> None:
    path = SHARED / "data" / "floorplans" / "cubicasa5k_fra_model" / "map.yaml"
    m = load_map(path)
    sim = simulate(m, 0, num_frames=60, num_columns=16)
    row, col = m.world_to_pixel(sim.sequence.groundtruth[:, 0], sim.sequence.groundtruth[:, 1])
    assert np.all(m.occupancy[row, col] == FREE)
    assert (sim.scans.true_label > 0).mean() > 0.5
