"""Corridor buildings (office wings) for the segmentation stage's training renders."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from sedar_jax.io.maps import FREE, OCCUPIED
from segmentation.data import corridor_maps, generated_maps, render_set
from segmentation.floorplan import DOOR, WALL, WINDOW, generate_corridor_building
from segmentation.render import along_corridors, free_space


@pytest.mark.parametrize("seed", [0, 1, 2, 3, 11])
def test_corridor_building_layout(seed):
    m = generate_corridor_building(seed)
    again = generate_corridor_building(seed)
    assert np.array_equal(m.labels, again.labels) and np.array_equal(m.occupancy, again.occupancy)
    # the spec's conventions: doors free, walls and windows occupied
    assert np.all(m.occupancy[m.labels == DOOR] == FREE)
    assert np.all(m.occupancy[(m.labels == WALL) | (m.labels == WINDOW)] == OCCUPIED)
    assert (m.labels == DOOR).any() and (m.labels == WALL).any()
    boxes = m.meta["corridors"]
    main = [b for b in boxes if b[4] == 0]
    assert main and len(boxes) in (1, 3, 4)
    for r0, r1, c0, c1, _axis in boxes:
        assert np.all(m.occupancy[r0:r1, c0:c1] == FREE) and np.all(m.labels[r0:r1, c0:c1] == 0)
        assert np.all(m.meta["inside"][r0:r1, c0:c1])
    r0, r1, c0, c1, _ = main[0]
    assert (c1 - c0) * m.resolution >= 14.0 - 1e-6  # long enough to look far down
    # every free cell inside is reachable from the first corridor through free cells and doors
    passable = ((m.occupancy == FREE) & (m.meta["inside"] | (m.labels == DOOR))).astype(np.uint8)
    _n, comp = cv2.connectedComponents(passable, connectivity=4)
    corridor_comp = comp[(r0 + r1) // 2, (c0 + c1) // 2]
    rooms = m.meta["inside"] & (comp != corridor_comp)
    assert rooms.sum() < 0.02 * m.meta["inside"].sum()


def test_along_corridors_puts_poses_in_corridors_looking_along():
    m = generate_corridor_building(1)
    rng = np.random.default_rng(0)
    poses = np.tile([[1.0, 1.0, 0.3]], (400, 1))
    moved = along_corridors(m, poses, rng, prob=0.5)
    changed = np.any(moved != poses, axis=1)
    assert 0.35 < changed.mean() < 0.65
    ok = free_space(m, 0.35)
    for x, y, theta in moved[changed]:
        r, c = (int(v) for v in m.world_to_pixel(x, y))
        assert ok[r, c]
        boxes = [b for b in m.meta["corridors"] if b[0] <= r < b[1] and b[2] <= c < b[3]]
        assert boxes
        axis_angle = 0.0 if boxes[0][4] == 0 else math.pi / 2
        off = abs((theta - axis_angle + math.pi / 2) % math.pi - math.pi / 2)  # either direction
        assert off < 4 * 0.35


def test_along_corridors_leaves_other_maps_and_their_random_stream_alone():
    ((_name, m),) = generated_maps(5, 1)
    poses = np.array([[1.0, 2.0, 0.0], [3.0, 4.0, 1.0]])
    rng = np.random.default_rng(3)
    out = along_corridors(m, poses, rng, prob=1.0)
    assert np.array_equal(out, poses)
    assert rng.random() == np.random.default_rng(3).random()
    # so render_set draws the same frames for such maps with or without the option
    a = render_set([("b", m)], 2, seed=4, along_corridor_prob=0.0)
    b = render_set([("b", m)], 2, seed=4, along_corridor_prob=0.7)
    assert np.array_equal(a.rgb, b.rgb) and np.array_equal(a.labels, b.labels)


def test_corridor_renders_see_far_walls_and_doors():
    s = render_set(corridor_maps(3_000_010, 2), 6, seed=1, along_corridor_prob=1.0, furniture=False)
    row = s.depth.shape[1] // 2
    far = np.nanmax(np.where(s.depth[:, row] > 0, s.depth[:, row], np.nan), axis=1)
    assert np.mean(far > 8.0) >= 1 / 3  # many look far down a corridor (others face its near end)
    assert (s.labels == 2).any()  # doors along the corridor (canonical DOOR)
