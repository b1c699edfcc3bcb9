"""Wide doors (double, sliding, patio) in the generated training buildings."""

from __future__ import annotations

import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from sedar_jax.io.maps import FREE, OCCUPIED
from segmentation.data import EVAL_SEED_BASE, generated_maps
from segmentation.floorplan import DOOR, WALL, WIDE_DOOR_M, WINDOW, generate_building

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))

from door_diagnostics import door_widths_m, range_binned


def door_lengths_m(labels: np.ndarray, resolution: float) -> np.ndarray:
    """f[K]: the long side of each 8-connected door region, metres (bench/door_diagnostics.py's)."""
    return door_widths_m(labels, resolution, DOOR)


def reachable_share(m) -> float:
    """Share of the building's inside free cells in its largest region joined through free cells and doors."""
    passable = ((m.occupancy == FREE) & (m.meta["inside"] | (m.labels == DOOR))).astype(np.uint8)
    _n, comp = cv2.connectedComponents(passable, connectivity=4)
    inside = comp[m.meta["inside"] & (comp > 0)]
    return float(np.bincount(inside).max() / max(inside.size, 1))


def test_no_wide_doors_unless_asked():
    """The default draws the buildings of before: 0 is the default, and no door of the
    test buildings is wider than the ordinary 1.4 m."""
    for seed in range(EVAL_SEED_BASE, EVAL_SEED_BASE + 8):
        plain = generate_building(seed)
        assert np.array_equal(plain.labels, generate_building(seed, wide_doors=0.0).labels)
        assert door_lengths_m(plain.labels, plain.resolution).max() <= 1.4 + 1e-9
    names = [name for name, _ in generated_maps(EVAL_SEED_BASE, 2, wide_doors=0.5)]
    assert names == [f"generated_{EVAL_SEED_BASE}", f"generated_{EVAL_SEED_BASE + 1}"]


@pytest.mark.parametrize("seed", [0, 5, 12])
def test_wide_doors_keep_the_map_conventions_and_the_rooms_reachable(seed):
    m = generate_building(seed, wide_doors=1.0)
    assert np.array_equal(m.labels, generate_building(seed, wide_doors=1.0).labels)
    assert np.all(m.occupancy[m.labels == DOOR] == FREE)
    assert np.all(m.occupancy[(m.labels == WALL) | (m.labels == WINDOW)] == OCCUPIED)
    plain = generate_building(seed)
    # wider doors never cut a room off that the ordinary doors reached
    assert reachable_share(m) >= reachable_share(plain) - 0.02


def test_wide_doors_are_wide_and_as_many_as_asked():
    """At 1 most doors are wide (an interior wall too short for one keeps an ordinary
    door); hardly any is wider than WIDE_DOOR_M's top (two doors meet at a wall joint
    now and then); the share grows with the option."""
    shares = []
    for chance in (0.0, 0.3, 1.0):
        lengths = np.concatenate(
            [door_lengths_m(m.labels, m.resolution) for _, m in generated_maps(100, 30, wide_doors=chance)]
        )
        assert np.mean(lengths > WIDE_DOOR_M[1] + 0.1) < 0.03  # + one 0.1 m cell of rounding
        shares.append(float(np.mean(lengths > 1.4 + 1e-9)))
    assert shares[0] == 0.0
    assert 0.15 < shares[1] < shares[2]
    assert shares[2] > 0.6


def test_door_diagnostics_bins_columns_by_range() -> None:
    """bench/door_diagnostics.py: door widths of a hand-made grid, and the per-range
    shares of a hand-made scanline (a door called wall near, right far)."""
    grid = np.zeros((20, 40), np.uint8)
    grid[2, 5:25] = DOOR  # 20 cells
    grid[10:14, 30] = DOOR  # 4 cells, vertical
    assert sorted(door_widths_m(grid, 0.1, DOOR).round(6)) == [0.4, 2.0]
    assert door_widths_m(grid, 0.1, 7).size == 0
    truth = np.array([DOOR] * 4 + [WALL] * 2, np.uint8)
    pred = np.array([WALL, WALL, DOOR, DOOR, WALL, DOOR], np.uint8)
    ranges = np.array([0.5, 0.7, 4.0, 4.2, 0.5, 0.6])
    out = range_binned(truth, pred, ranges)
    near, far = out["door"][0], out["door"][5]
    assert near["range_m"] == [0.0, 1.0] and near["columns"] == 2 and near["right"] == 0.0
    assert near["called_wall"] == 1.0
    assert far["range_m"] == [3.5, 5.0] and far["columns"] == 2 and far["right"] == 1.0
    assert out["wall"][0]["right"] == 0.5 and out["window"][0]["columns"] == 0
