"""`sedar simulate --rgb`: camera frames rendered in the simulated world, per the dataset spec."""

from __future__ import annotations

import math
import subprocess
import sys
from dataclasses import replace

import cv2
import numpy as np
import pytest
import yaml
from conftest import REPO

from sedar_jax.cli import main
from sedar_jax.io.maps import load_map
from sedar_jax.io.sequence import load_sequence
from sedar_jax.sim.office import default_office_path
from sedar_jax.sim.simulate import simulate
from segmentation.camera import Camera, load_camera
from segmentation.render import _image_ids, render_frame, solid_mask
from segmentation.sim_frames import camera_poses, simulation_style

LABEL_MAX_M = 10.0  # SedarCamera.label_max_m: beyond it the simulator's true label is 0


@pytest.fixture(scope="module")
def office():
    return load_map(default_office_path())


def test_simulate_rgb_writes_frames_per_spec(tmp_path, office, capsys):
    out = tmp_path / "seq"
    args = ["simulate", "--out", str(out), "--frames", "4", "--columns", "160", "--no-range", "--seed", "2"]
    assert main([*args, "--rgb"]) == 0
    capsys.readouterr()

    seq = load_sequence(out)
    T = seq.num_frames
    assert T == 4
    for sub in ("rgb", "depth", "labels"):
        assert sorted(p.name for p in (out / sub).iterdir()) == [f"{i:06d}.png" for i in range(T)]
    raw = yaml.safe_load((out / "camera.yaml").read_text())
    assert {"width", "height", "fx", "fy", "cx", "cy", "height_m", "depth_scale"} <= set(raw)
    camera, image_classes = load_camera(out / "camera.yaml")
    assert (camera.width, camera.height) == (160, 120)
    assert math.isclose(2 * math.degrees(math.atan(camera.width / 2 / camera.fx)), 58.0, rel_tol=1e-9)
    assert camera.cx == (camera.width - 1) / 2 and camera.cy == (camera.height - 1) / 2
    # floor and ceiling get ids the map does not use; map classes keep their ids
    assert set(image_classes.values()) == {"floor", "ceiling"}
    assert not set(image_classes) & set(office.classes)
    allowed = {0, *office.classes, *image_classes}
    # the sequence's columns are the camera's: same bearings as the spec's atan2(cx - u, fx)
    np.testing.assert_allclose(seq.bearing, camera.bearings(), atol=1e-6)

    truth = simulate(office, 2, num_frames=4, num_columns=160, range_mode="none")
    np.testing.assert_array_equal(seq.label, truth.sequence.label)  # --rgb leaves the scans alone
    rows = [math.floor(camera.cy), math.ceil(camera.cy)]
    agree_noisy = []
    for i in range(T):
        rgb = cv2.imread(str(out / "rgb" / f"{i:06d}.png"), cv2.IMREAD_UNCHANGED)
        depth = cv2.imread(str(out / "depth" / f"{i:06d}.png"), cv2.IMREAD_UNCHANGED)
        labels = cv2.imread(str(out / "labels" / f"{i:06d}.png"), cv2.IMREAD_UNCHANGED)
        assert rgb.dtype == np.uint8 and rgb.shape == (120, 160, 3)
        assert depth.dtype == np.uint16 and depth.shape == (120, 160)
        assert labels.dtype == np.uint8 and labels.shape == (120, 160)
        assert set(np.unique(labels).tolist()) <= allowed
        metres = depth.astype(np.float64) / camera.depth_scale
        valid = depth > 0
        assert valid.any()
        assert np.all((metres[valid] >= camera.range_min) & (metres[valid] <= camera.range_max))
        # the horizon rows show exactly what the simulator's noise-free scanline saw
        seen = truth.scans.true_range[i] <= LABEL_MAX_M
        for r in rows:
            np.testing.assert_array_equal(labels[r][seen], truth.scans.true_label[i][seen])
        # and the depth there is the simulator's range, as a z-depth
        z = truth.scans.true_range[i] * np.cos(camera.bearings().astype(np.float64))
        ok = valid[rows[0]] & seen
        assert ok.sum() > 50
        assert np.median(np.abs(metres[rows[0]][ok] - z[ok])) < 0.02
        # the noisy scan the filter reads (2 % confusion, boundary bleeding) mostly agrees
        agree_noisy.append(np.mean(labels[rows[0]] == seq.label[i]))
    assert np.mean(agree_noisy) > 0.9


def test_frames_follow_the_simulated_world_not_the_map(office):
    """Over frames spread along a long drive, the rendered horizon row equals the scanline
    truth column for column, furniture and shifted doors included; rendering the plain map
    instead (doors where drawn, no furniture) does not."""
    sim = simulate(office, 1, num_frames=1500, num_columns=160, range_mode="none")
    camera = Camera.kinect()
    fine, style = simulation_style(sim.world, camera, seed=0)
    lut, _ = _image_ids(fine)
    poses = camera_poses(sim.sequence.groundtruth, np.zeros(3))
    solid = solid_mask(fine)
    plain_style = replace(style, boxes=())
    plain_solid = solid_mask(office)
    door, window = office.class_id("door"), office.class_id("window")
    counts = {"door": 0, "window": 0, "furniture": 0}
    plain_mismatch = 0
    assert np.abs(sim.world.door_shift_m).max() > 0 and len(sim.world.furniture) > 0
    # frames spread along the drive, plus those that see the most door, window and furniture
    seen_all = sim.scans.true_range <= LABEL_MAX_M
    frames = set(range(0, 1500, 150))
    for cls in (door, window, 0):
        frames |= set(np.argsort(-np.sum(seen_all & (sim.scans.true_label == cls), axis=1))[:3].tolist())
    for i in sorted(frames):
        frame = render_frame(fine, tuple(poses[i]), camera, style, solid=solid)
        truth = sim.scans.true_label[i]
        seen = sim.scans.true_range[i] <= LABEL_MAX_M
        row = lut[frame.labels[round(camera.cy)]]
        np.testing.assert_array_equal(row[seen], truth[seen], err_msg=f"frame {i}")
        counts["door"] += int(np.sum(seen & (truth == door)))
        counts["window"] += int(np.sum(seen & (truth == window)))
        counts["furniture"] += int(np.sum(seen & (truth == 0)))
        plain = render_frame(office, tuple(poses[i]), camera, plain_style, solid=plain_solid)
        plain_mismatch += int(np.sum(seen & (lut[plain.labels[round(camera.cy)]] != truth)))
    assert min(counts.values()) > 20, counts  # the check covered every kind of column
    assert plain_mismatch > 50


def test_frame_writer_loads_neither_torch_nor_jax():
    code = (
        "import sys, sedar_jax.cli, segmentation.sim_frames, segmentation.render; "
        "print('torch' in sys.modules, 'jax' in sys.modules)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=REPO)
    assert out.stdout.split() == ["False", "False"]


def test_simulate_rgb_at_another_camera_height(tmp_path, capsys):
    """A lower camera: camera.yaml says so, the horizon still sees the scan's labels, and
    the floor line read with camera.yaml's height gives the depth image's ranges (the
    frames were drawn from that height)."""
    from segmentation.scanline import extract_scanline, floor_line_range

    out = tmp_path / "low"
    args = ["simulate", "--out", str(out), "--frames", "6", "--columns", "160", "--no-range"]
    assert main([*args, "--seed", "4", "--rgb", "--camera-height", "0.5"]) == 0
    camera, image_classes = load_camera(out / "camera.yaml")
    assert camera.height_m == 0.5
    floor_id = {name: cid for cid, name in image_classes.items()}["floor"]
    seq = load_sequence(out)
    agree, errors = [], []
    for i in range(seq.num_frames):
        labels = cv2.imread(str(out / "labels" / f"{i:06d}.png"), cv2.IMREAD_UNCHANGED)
        depth = cv2.imread(str(out / "depth" / f"{i:06d}.png"), cv2.IMREAD_UNCHANGED) / camera.depth_scale
        labelled = seq.label[i] > 0
        agree.append(np.mean(labels[round(camera.cy)][labelled] == seq.label[i][labelled]))
        _, _, from_depth = extract_scanline(labels, camera, depth, ignore=tuple(image_classes))
        from_floor = floor_line_range(labels, camera, floor_id)
        both = np.isfinite(from_depth) & np.isfinite(from_floor)
        errors.extend(np.abs(from_floor[both] / from_depth[both] - 1.0))
    assert np.mean(agree) > 0.8
    assert len(errors) > 100 and np.median(errors) < 0.05
    capsys.readouterr()
    assert main(["simulate", "--out", str(tmp_path / "bad"), "--rgb", "--camera-height", "3"]) == 2
    assert "--camera-height" in capsys.readouterr().err
    assert main(["simulate", "--out", str(tmp_path / "bad"), "--camera-height", "0.5"]) == 2
    assert "only with --rgb" in capsys.readouterr().err
