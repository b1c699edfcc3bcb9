"""The NumPy benchmark peer (bench/numpy_filter.py) computes the engine's update.

Same particles, same scan, same fields: the per-particle log likelihoods of every
sensor mode must agree with the jitted engine (float32 both; a beam endpoint that falls
within rounding of a cell boundary may pick the neighbouring cell, so a few particles
may differ). The update's other stages are checked on their invariants.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import tiny_maps

from sedar_jax.config import MODES, FilterConfig, Settings, make_params
from sedar_jax.fields import build_fields
from sedar_jax.pf.sensors import log_likelihoods as engine_log_likelihoods
from sedar_jax.pf.sensors import make_scan

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))
import numpy_filter

NUM_BEAMS = 16
NUM_PARTICLES = 256
RANGE_MAX = 3.0
OFFSET = (0.12, -0.05, 0.3)
SETTINGS = Settings(sigma_hit=0.15, laser_likelihood_max_dist=1.0, w_occ=0.3, w_lbl=0.7, ray_max_range=4.0)
MAP = tiny_maps.open_room(origin=(-3.0, 0.7, -2.2))
FIELDS_NP, REPORT = build_fields(MAP)
FIELDS = jax.device_put(FIELDS_NP)
PARAMS_NP = make_params(SETTINGS, REPORT.class_names, RANGE_MAX, np.array(OFFSET))
PARAMS = jax.device_put(PARAMS_NP)


def _inputs(seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    free = FIELDS_NP.free_cells[rng.integers(0, len(FIELDS_NP.free_cells), NUM_PARTICLES)]
    res, height = float(MAP.resolution), MAP.height
    u = (free[:, 1] + rng.uniform(0, 1, NUM_PARTICLES)) * res
    v = (height - free[:, 0] - rng.uniform(0, 1, NUM_PARTICLES)) * res
    ox, oy, yaw = MAP.origin
    x = ox + math.cos(yaw) * u - math.sin(yaw) * v
    y = oy + math.sin(yaw) * u + math.cos(yaw) * v
    theta = rng.uniform(-math.pi, math.pi, NUM_PARTICLES)
    poses = np.stack([x, y, theta], 1).astype(np.float32)
    bearing = (np.linspace(-math.pi, math.pi, NUM_BEAMS, endpoint=False) + 0.05).astype(np.float32)
    label = rng.choice([*MAP.classes, 0], NUM_BEAMS).astype(np.int32)
    range_ = rng.uniform(0.2, RANGE_MAX * 1.1, NUM_BEAMS).astype(np.float32)
    range_[::5] = np.nan
    return poses, bearing, label, range_


@pytest.mark.parametrize("mode", MODES)
def test_log_likelihoods_match_the_engine(mode: str) -> None:
    poses, bearing, label, range_ = _inputs(0)
    config = FilterConfig(mode=mode, capacity=NUM_PARTICLES, min_particles=1, max_beams=NUM_BEAMS)
    scan = make_scan(jnp.asarray(bearing), jnp.asarray(label), jnp.asarray(range_), np.arange(NUM_BEAMS))
    engine = jax.jit(engine_log_likelihoods, static_argnums=4)(
        FIELDS, PARAMS, jnp.asarray(poses), scan, config
    ).log_lik
    ours = numpy_filter.log_likelihoods(
        FIELDS_NP, PARAMS_NP, poses, numpy_filter.NumpyScan(bearing, label, range_), mode
    )
    engine = np.asarray(engine)
    assert np.isfinite(ours).all() and np.isfinite(engine).all()
    close = np.isclose(ours, engine, rtol=1e-4, atol=1e-3)
    assert close.mean() >= 0.97, (mode, np.nonzero(~close)[0][:10], ours[~close][:5], engine[~close][:5])
    # not trivially equal: the likelihoods vary across particles
    assert np.std(engine) > 0.1


def test_update_keeps_particles_normalised_and_on_the_map() -> None:
    poses, bearing, label, range_ = _inputs(1)
    rng = np.random.default_rng(0)
    log_w = np.full(NUM_PARTICLES, -np.log(NUM_PARTICLES), np.float32)
    new, new_log_w, est = numpy_filter.update(
        rng,
        FIELDS_NP,
        PARAMS_NP,
        poses,
        log_w,
        np.array([0.2, 0.0, 0.1], np.float32),
        numpy_filter.NumpyScan(bearing, label, range_),
        "rays",
    )
    assert new.shape == poses.shape and np.isfinite(new).all()
    np.testing.assert_allclose(np.exp(new_log_w).sum(), 1.0, rtol=1e-5)
    assert np.isfinite(est).all()


def test_systematic_never_picks_zero_weight() -> None:
    w = np.zeros(100, np.float32)
    w[[3, 50]] = 0.5
    idx = numpy_filter.systematic(np.random.default_rng(0), w, 100)
    assert set(np.unique(idx)) == {3, 50}
