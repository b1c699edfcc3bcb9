"""bench/floorplans.py's segmenter-like label noise: the rates it promises, whole-surface
failures on some frames, classes the map lacks left alone, seeded."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))
from floorplans import segmenter_noise

IDS = {"wall": 1, "door": 2, "window": 3}


def test_rates_and_bad_frames() -> None:
    rng = np.random.default_rng(0)
    label = rng.choice(np.array([0, 1, 2, 3], np.uint8), size=(4000, 60), p=[0.1, 0.6, 0.2, 0.1])
    noisy = segmenter_noise(label, IDS, np.random.default_rng(5), bad_frames=0.0)
    door, wall = label == 2, label == 1
    assert abs((noisy[door] == 1).mean() - 0.3) < 0.01
    assert abs((noisy[wall] == 2).mean() - 0.08) < 0.01
    assert abs((noisy[wall] == 3).mean() - 0.05) < 0.01
    assert np.array_equal(noisy[label == 0], label[label == 0])  # "nothing" stays nothing
    assert np.array_equal(noisy[label == 3], label[label == 3])
    # bad frames: one run of a single class over a third to two thirds of the columns
    bad = segmenter_noise(label, IDS, np.random.default_rng(5), 0.0, 0.0, 0.0, bad_frames=0.25)
    changed = np.any(bad != label, axis=1)
    assert 0.2 < changed.mean() < 0.3
    for t in np.nonzero(changed)[0][:50]:
        cols = np.nonzero(bad[t] != label[t])[0]
        run = bad[t, cols.min() : cols.max() + 1]
        assert len(np.unique(run)) == 1 and run[0] in (1, 2, 3)
        assert cols.max() - cols.min() + 1 < 40


def test_seeded_and_a_map_without_doors() -> None:
    label = np.random.default_rng(1).choice(np.array([0, 1, 3], np.uint8), size=(200, 32))
    a = segmenter_noise(label, {"wall": 1, "window": 3}, np.random.default_rng(2))
    b = segmenter_noise(label, {"wall": 1, "window": 3}, np.random.default_rng(2))
    assert np.array_equal(a, b)
    assert not np.any(a == 2)  # no door class: nothing becomes a door
    assert a.dtype == np.uint8 and a.shape == label.shape
