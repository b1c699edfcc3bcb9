"""``scan_outlier_share``: one scan that contradicts the truth cannot wipe out the
particles at the truth, share 0 (the range modes' default) is the paper's update
unchanged, and ``rays`` uses its own share unless the settings name one."""

from __future__ import annotations

import jax
import numpy as np
import pytest
import tiny_maps

from sedar_jax.api import Localiser
from sedar_jax.config import (
    MODE_SCAN_OUTLIER_SHARE,
    MODES,
    Settings,
    scan_outlier_share_for,
    settings_from_mapping,
)
from sedar_jax.sim.sensor import SedarCamera, make_world, simulate_scans

N, K = 400, 32
TRUTH = (4.5, 1.5, 0.0)  # in the box room, 1.5 m from the window wall, facing it
ELSEWHERE = (2.0, 2.5, np.pi)  # 2 m from the opposite wall, facing that
SETTINGS = Settings(
    alpha1=0.0,
    alpha2=0.0,
    alpha3=0.0,
    alpha4=0.0,
    alpha5=0.0,
    likelihood_exponent=1.0,
    min_particles=N,
    max_particles=N,
    kld=False,
)


@pytest.fixture(scope="module")
def setup() -> tuple[Localiser, np.ndarray, np.ndarray]:
    room = tiny_maps.box_room()
    camera = SedarCamera(num_columns=K)
    loc = Localiser(
        room, "range-combined", camera.bearings(), camera.range_max_m, SETTINGS, fixed_particles=True
    )
    world = make_world(room, np.random.default_rng(0), furniture=False, door_shift_m=0.0)
    # the scan the robot would see from the *other* pose: a frame the segmenter got wrong
    scans = simulate_scans(world, np.array([ELSEWHERE]), np.random.default_rng(1), camera)
    return loc, scans.label[0], scans.range[0]


def share_left_at_truth(loc: Localiser, label: np.ndarray, range_: np.ndarray, share: float) -> float:
    """Half the cloud at the truth, half elsewhere; one update on the wrong scan; the
    share of the resampled cloud within 0.3 m of the truth."""
    state = loc.init_pose(jax.random.key(0), TRUTH, (0.05, 0.05, 0.02))
    pose = np.asarray(state.pose).copy()
    pose[N // 2 :] += np.subtract(ELSEWHERE, TRUTH)
    state = state._replace(pose=jax.numpy.asarray(pose))
    params = loc.with_params(scan_outlier_share=share)
    new, _ = loc.step(jax.random.key(1), state, np.zeros(3, np.float32), label, range_, True, params)
    near = np.hypot(*(np.asarray(new.pose)[:, :2] - TRUTH[:2]).T) < 0.3
    return float(near.mean())


def test_one_wrong_scan_leaves_some_of_the_truth(setup) -> None:
    loc, label, range_ = setup
    # the paper's update: the wrong scan takes every particle at the truth
    assert share_left_at_truth(loc, label, range_, 0.0) < 0.01
    # with an outlier share each truth particle keeps `share` of the best weight, so at
    # least share / (1 + share) of the cloud stays at the truth (more, as not every
    # particle elsewhere fits the scan as well as the best), and the scan still wins
    kept = share_left_at_truth(loc, label, range_, 0.2)
    assert 0.2 / 1.2 - 0.03 < kept < 0.5


def test_share_zero_is_the_default_update_bit_for_bit(setup) -> None:
    loc, label, range_ = setup
    state = loc.init_pose(jax.random.key(3), TRUTH, (0.5, 0.5, 0.5))
    args = (jax.random.key(4), state, np.array([0.1, 0.0, 0.05], np.float32), label, range_, True)
    default, _ = loc.step(*args)
    explicit, _ = loc.step(*args, loc.with_params(scan_outlier_share=0.0))
    np.testing.assert_array_equal(np.asarray(default.pose), np.asarray(explicit.pose))
    np.testing.assert_array_equal(np.asarray(default.log_weight), np.asarray(explicit.log_weight))
    mixed, _ = loc.step(*args, loc.with_params(scan_outlier_share=0.3))
    assert not np.array_equal(np.asarray(mixed.pose), np.asarray(default.pose))


def test_the_mode_chooses_the_share_unless_the_settings_do() -> None:
    assert MODE_SCAN_OUTLIER_SHARE == {"rays": 0.5}  # what README and config.py document
    for mode in MODES:
        assert scan_outlier_share_for(Settings(), mode) == (0.5 if mode == "rays" else 0.0)
        assert scan_outlier_share_for(Settings(scan_outlier_share=0.0), mode) == 0.0
        assert scan_outlier_share_for(Settings(scan_outlier_share=0.2), mode) == 0.2
    # a config file may ask for the mode's share by name (-1); other negatives fail
    # (tests/test_validation.py)
    assert settings_from_mapping({"scan_outlier_share": -1}, "test.yaml").scan_outlier_share == -1.0


def test_a_rays_localiser_runs_with_the_rays_share() -> None:
    room = tiny_maps.box_room()
    bearings = SedarCamera(num_columns=K).bearings()
    rays = Localiser(room, "rays", bearings, 4.5, SETTINGS, fixed_particles=True)
    assert float(rays.params.scan_outlier_share) == pytest.approx(0.5)
    assert rays.settings.scan_outlier_share == 0.5  # the effective settings a run records
    off = Localiser(room, "rays", bearings, 4.5, Settings(scan_outlier_share=0.0), fixed_particles=True)
    assert float(off.params.scan_outlier_share) == 0.0
