"""Tracking: from a Gaussian start near the truth, every mode follows a straight run.

The scans come from the simulator's own raycaster (not the filter's), in the
corridor map with doors on both sides and windows. Stated errors: final error and
RMSE over the second half of the run.
"""

from __future__ import annotations

import dataclasses

import jax
import numpy as np
import pytest
from sim_helpers import straight_run

from sedar_jax.api import Localiser
from sedar_jax.config import Settings
from sedar_jax.sim.office import generate_corridor

MODES = ("amcl", "range-label", "range-combined", "rays")
# Stated tracking errors (m). AMCL sees only side walls within 4.5 m of depth in a
# straight corridor, so along the corridor it leans on odometry: a looser bound.
MAX_RMSE = {"amcl": 0.35, "range-label": 0.25, "range-combined": 0.25, "rays": 0.3}
SETTINGS = Settings(max_particles=400, min_particles=400, alpha1=0.05, alpha2=0.05, alpha3=0.05,
                    alpha4=0.05, likelihood_exponent=0.3, update_min_d=0.1)


@pytest.fixture(scope="module")
def run() -> object:
    return straight_run(generate_corridor(), start=(1.0, 0.0), end=(9.0, 0.0), seed=3)


CASES = [(mode, "lut") for mode in MODES] + [("rays", "directional"), ("rays", "march")]


@pytest.mark.parametrize(("mode", "ray_method"), CASES)
def test_each_mode_tracks_a_straight_run(run: object, mode: str, ray_method: str) -> None:
    settings = dataclasses.replace(SETTINGS, ray_method=ray_method)
    loc = Localiser.for_sequence(run, mode, settings, fixed_particles=True)
    assert loc.config.ray_method == ray_method
    start = run.groundtruth[0] + np.array([0.25, -0.2, 0.08])
    state = loc.init_pose(jax.random.key(1), start, std=(0.3, 0.3, 0.1))
    frames = loc.frames(run.odom, run.label, run.range)
    _, info = loc.run(jax.random.key(2), state, frames)
    poses = np.asarray(info.pose, np.float64)
    err = np.hypot(*(poses[:, :2] - run.groundtruth[:, :2]).T)
    half = len(err) // 2
    rmse_second_half = float(np.sqrt(np.mean(err[half:] ** 2)))
    assert np.all(np.isfinite(poses))
    assert rmse_second_half < MAX_RMSE[mode], f"{mode}: RMSE {rmse_second_half:.3f} m"
    assert err[-1] < MAX_RMSE[mode] * 1.5, f"{mode}: final error {err[-1]:.3f} m"
    assert int(np.asarray(info.updated).sum()) > 10


def test_odometry_alone_drifts_more_than_the_filter(run: object) -> None:
    """Negative control: started 0.7 m ahead along the corridor, dead reckoning (the
    scan's weight set to zero) keeps the offset; the sensor is what removes it. The
    ghost prior is off in both arms (it alone trims a cloud that overruns the
    corridor's end wall)."""
    loc = Localiser.for_sequence(run, "range-combined", SETTINGS, fixed_particles=True)
    start = run.groundtruth[0] + np.array([0.7, 0.0, 0.0])
    frames = loc.frames(run.odom, run.label, run.range)
    errs = {}
    arms = (("filter", loc.with_params(ghost_factor=0.0)),
            ("odometry", loc.with_params(ghost_factor=0.0, likelihood_exponent=0.0)))
    for name, params in arms:
        state = loc.init_pose(jax.random.key(1), start, std=(0.5, 0.2, 0.1))
        _, info = loc.run(jax.random.key(2), state, frames, params)
        errs[name] = float(np.hypot(*(np.asarray(info.pose)[-1, :2] - run.groundtruth[-1, :2])))
    assert errs["odometry"] > 0.4, errs
    assert errs["filter"] < 0.25, errs
