"""Training frames taken just in front of a door (render.approach_doors)."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from segmentation.data import generated_maps, render_set
from segmentation.floorplan import DOOR, generate_building
from segmentation.render import approach_doors, free_space


def test_approach_doors_puts_the_camera_close_to_a_door_facing_it():
    m = generate_building(3)
    rows, cols = np.nonzero(m.labels == DOOR)
    door_x, door_y = m.pixel_to_world(rows, cols)
    rng = np.random.default_rng(0)
    poses = np.tile([[1.0, 1.0, 0.3]], (300, 1))
    moved = approach_doors(m, poses, rng, prob=0.5)
    changed = np.any(moved != poses, axis=1)
    assert 0.35 < changed.mean() < 0.65
    free = free_space(m, 0.0)
    for x, y, theta in moved[changed]:
        r, c = (int(v) for v in m.world_to_pixel(x, y))
        assert free[r, c]
        d = np.hypot(door_x - x, door_y - y)
        assert d.min() <= 0.9 + 1e-9
        # some door cell within 0.9 m lies within the heading's 0.3 rad of jitter
        near = d <= 0.9 + 1e-9
        bearing = np.arctan2(door_y[near] - y, door_x[near] - x) - theta
        assert np.min(np.abs((bearing + math.pi) % (2 * math.pi) - math.pi)) <= 0.3 + 1e-9


def test_door_closeups_fill_the_frame_with_door():
    maps = generated_maps(5, 2)
    plain = render_set(maps, 12, seed=3, with_depth=False)
    close = render_set(maps, 12, seed=3, with_depth=False, door_closeup_prob=1.0)
    plain_door = (plain.labels == 2).mean()  # canonical DOOR
    close_door = (close.labels == 2).mean()
    assert close_door > 0.4 and close_door > 3 * plain_door


@pytest.mark.parametrize("prob", [0.0, 1.0])
def test_no_closeups_draw_nothing(prob):
    m = generate_building(3)
    poses = np.array([[1.0, 2.0, 0.0], [3.0, 4.0, 1.0]])
    no_doors = replace(m, labels=np.where(m.labels == DOOR, 0, m.labels).astype(m.labels.dtype))
    for semantic_map, p in ((m, 0.0), (no_doors, prob)):
        rng = np.random.default_rng(3)
        assert np.array_equal(approach_doors(semantic_map, poses, rng, p), poses)
        assert rng.random() == np.random.default_rng(3).random()
    # so render_set without the option draws the frames it drew before it existed
    a = render_set([("b", m)], 2, seed=4)
    b = render_set([("b", m)], 2, seed=4, door_closeup_prob=0.0)
    assert np.array_equal(a.rgb, b.rgb) and np.array_equal(a.labels, b.labels)


def test_evaluate_scores_door_closeups_apart():
    from segmentation import evaluate

    args = ["--generated", "1", "--frames", "1", "--real-frames", "0", "--corridor", "0", "--threads", "1"]
    result = evaluate.main([*args, "--door-closeups", "2"])
    assert "real" not in result and "all" not in result  # --real-frames 0: no real set
    close = result["door_closeups"]
    assert close["frames"] == 2 and result["generated"]["frames"] == 1
    assert 0.0 <= close["scanline_accuracy"] <= 1.0
    kept = [row["kept"] for row in close["scanline_selective"]]
    assert kept == sorted(kept, reverse=True)  # a higher bar keeps fewer columns
