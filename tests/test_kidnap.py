"""Kidnapped robot: carried to another room mid-run (``simulate(..., kidnap_at=K)`` on
the small building). With augmented-MCL recovery on, range-combined and rays (with the
injection capped) relocalise on several of eight seeds, and on clearly more than with
recovery off, so recovery is what does it. The full measurement (24 seeds) is
``bench/reliability.py kidnap``; the figures are in docs/RELIABILITY.md.

The thresholds leave room for chance: a particle filter amplifies float rounding, so
another CPU (or XLA version) turns some seeds' successes into failures and others'
failures into successes. Over 24 seeds (RELIABILITY) about 16 of 24 relocalise with
recovery and 1-3 without; the asserts below fail with a probability of a few percent
at those rates, where the suite's earlier 3-of-4 asserts failed about half the time.

Recovery values: alpha_slow = 0.001, alpha_fast = 0.5 (rays: and recovery_max_inject =
0.25), with alphas 0.05 and likelihood_exponent 0.3.
"""

from __future__ import annotations

import jax
import numpy as np
import pytest
import tiny_maps

from sedar_jax.api import Localiser
from sedar_jax.config import Settings, make_params
from sedar_jax.io.sequence import Sequence
from sedar_jax.sim.office import generate_small_building
from sedar_jax.sim.simulate import simulate_sequence

KIDNAP_AT, FRAMES, PARTICLES = 60, 360, 5000
SEEDS = tuple(range(8))
WITHIN_FRAMES = 300  # relocalised at most this many frames (60 s at 5 Hz) after the kidnap
TOL_M, HOLD = 0.5, 10
RECOVERY = {"recovery_alpha_slow": 0.001, "recovery_alpha_fast": 0.5}
TRACKING = {"alpha1": 0.05, "alpha2": 0.05, "alpha3": 0.05, "alpha4": 0.05, "likelihood_exponent": 0.3}


def settings(num_particles: int, **changes: float) -> Settings:
    return Settings(
        **{
            **TRACKING,
            "min_particles": num_particles,
            "max_particles": num_particles,
            "kld": False,
            **changes,
        }
    )


def relocalised_after(error: np.ndarray, kidnap_at: int) -> int | None:
    """Frames from the kidnapping until the error stays below TOL_M for HOLD frames."""
    ok = error < TOL_M
    for f in range(kidnap_at, len(error) - HOLD + 1):
        if ok[f : f + HOLD].all():
            return f - kidnap_at
    return None


@pytest.fixture(scope="module")
def sequences() -> list[Sequence]:
    m = generate_small_building(0)
    return [simulate_sequence(m, seed, FRAMES, kidnap_at=KIDNAP_AT) for seed in SEEDS]


def run_all(sequences: list[Sequence], mode: str, **recovery: float) -> list[tuple[bool, int | None]]:
    """(tracked before the kidnap, frames to relocalise) per seed; one compile."""
    base = settings(PARTICLES, **recovery)
    loc = Localiser.for_sequence(sequences[0], mode, base, fixed_particles=True)
    out = []
    for seed, seq in zip(SEEDS, sequences, strict=True):
        params = make_params(base, loc.report.class_names, seq.range_max, seq.sensor_offset, mode)
        params = jax.device_put(params)
        result = loc.run_sequence(jax.random.key(seed), seq, init="room", params=params)
        assert np.all(np.isfinite(result.poses))
        error = np.hypot(*(result.poses[:, :2] - seq.groundtruth[:, :2]).T)
        tracked = bool(error[KIDNAP_AT - HOLD : KIDNAP_AT].max() < TOL_M)
        out.append((tracked, relocalised_after(error, KIDNAP_AT)))
    return out


def test_kidnap_sequence_is_a_kidnapping(sequences: list[Sequence]) -> None:
    for seq in sequences:
        gt = seq.groundtruth
        assert np.hypot(*(gt[KIDNAP_AT, :2] - gt[KIDNAP_AT - 1, :2])) > 3.0
        np.testing.assert_array_equal(seq.odom[KIDNAP_AT], seq.odom[KIDNAP_AT - 1])


def _relocalised(runs: list[tuple[bool, int | None]]) -> int:
    return sum(f is not None and f <= WITHIN_FRAMES for _, f in runs)


def test_range_combined_relocalises_with_recovery_only(sequences: list[Sequence]) -> None:
    on = run_all(sequences, "range-combined", **RECOVERY)
    off = run_all(sequences, "range-combined", recovery_alpha_slow=0.0, recovery_alpha_fast=0.0)
    # Most runs track until the kidnapping (24 seeds: 20 of 24).
    assert sum(tracked for tracked, _ in off) >= 5, off
    # 24 seeds, 5000 particles: 16 of 24 relocalise with recovery, 1 without.
    assert _relocalised(on) >= 3, on
    assert _relocalised(on) >= _relocalised(off) + 2, (on, off)


def test_rays_relocalises_with_recovery_only(sequences: list[Sequence]) -> None:
    """Rays needs the injection capped (``recovery_max_inject`` 0.25): uncapped, one bad
    frame can replace the whole cloud, which rays cannot afford (24 seeds in
    ``bench/reliability.py kidnap --particles 5000``: 12 relocalise uncapped, 15 capped,
    3 with recovery off)."""
    on = run_all(sequences, "rays", **RECOVERY, recovery_max_inject=0.25)
    off = run_all(sequences, "rays", recovery_alpha_slow=0.0, recovery_alpha_fast=0.0)
    assert sum(tracked for tracked, _ in off) >= 5, off
    assert _relocalised(on) >= 3, on
    assert _relocalised(on) >= _relocalised(off) + 2, (on, off)


# ----------------------------------------------------------------------------- engine bug

N, K = 64, 16


@pytest.fixture(scope="module")
def small_loc() -> Localiser:
    # The configuration of tests/test_degenerate.py (one compiled step for both files).
    s = settings(N, recovery_alpha_slow=0.001, recovery_alpha_fast=0.5)
    return Localiser(
        tiny_maps.box_room(),
        "range-combined",
        np.linspace(0.5, -0.5, K).astype(np.float32),
        4.5,
        s,
        fixed_particles=True,
    )


def test_update_without_terms_leaves_recovery_averages_alone(small_loc: Localiser) -> None:
    key = jax.random.key(0)
    state = small_loc.init_pose(key, (3.0, 2.0, 0.3), (0.3, 0.3, 0.2))
    label = np.full(K, tiny_maps.WALL, np.uint8)
    state, _ = small_loc.step(key, state, np.zeros(3), label, np.full(K, 1.0, np.float32), force_update=True)
    before = (float(state.log_w_slow), float(state.log_w_fast))
    state, info = small_loc.step(
        key, state, np.zeros(3), label, np.full(K, np.nan, np.float32), force_update=True
    )
    assert bool(info.no_terms)
    np.testing.assert_allclose((float(state.log_w_slow), float(state.log_w_fast)), before, atol=1e-4)


def test_injection_cap_bounds_the_injected_share(small_loc: Localiser) -> None:
    """A scan that suddenly fits badly drives 1 - w_fast / w_slow towards 1 (nav2 would
    replace most of the cloud); ``recovery_max_inject`` caps that share."""
    label = np.full(K, tiny_maps.WALL, np.uint8)
    inject = {}
    for cap in (1.0, 0.2):
        params = small_loc.with_params(max_inject=cap)
        key = jax.random.key(0)
        state = small_loc.init_pose(key, (3.0, 2.0, 0.3), (0.3, 0.3, 0.2))
        probs = []
        for metres in (3.1, 0.8, 0.8):  # the far wall is ~3 m ahead; then a bad fit
            state, info = small_loc.step(
                key, state, np.zeros(3), label, np.full(K, metres, np.float32), True, params
            )
            probs.append(float(info.inject_prob))
        inject[cap] = probs
    assert inject[1.0][0] == 0.0 and inject[1.0][-1] > 0.5, inject
    assert inject[0.2][0] == 0.0 and inject[0.2][1:] == pytest.approx([0.2, 0.2]), inject
