"""Glitches inside a valid sequence: frames with no labelled column, frames whose ranges
are all NaN, odometry teleports, dropped frames. The filter keeps going, never produces
a non-finite pose, and says what it skipped (StepInfo flags; ``sedar localise`` counts
them in its JSON summary and writes them per frame to ``EST.info.csv``).

One simulated corridor sequence (T = 40 frames after any frame drop, K = 16 columns),
64 fixed particles, one compiled Localiser per mode shared by the module.
"""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import jax
import numpy as np
import pytest

from sedar_jax.api import Localiser
from sedar_jax.cli import main
from sedar_jax.config import load_settings
from sedar_jax.errors import InputError
from sedar_jax.io.sequence import Sequence, validate_arrays
from sedar_jax.sim.office import generate_corridor
from sedar_jax.sim.simulate import simulate_sequence, write_sequence_dir

T, K, N = 40, 16, 64
# Tracking settings (the simulator's odometry is far better than nav2's 0.2 alphas).
CONFIG = (
    "alpha1: 0.05\nalpha2: 0.05\nalpha3: 0.05\nalpha4: 0.05\nlikelihood_exponent: 0.3\n"
    f"min_particles: {N}\nmax_particles: {N}\nkld: false\n"
)
TIGHT = (0.1, 0.1, 0.05)  # start spread (m, m, rad) around the true start


def take(seq: Sequence, keep: np.ndarray) -> Sequence:
    """The frames ``keep`` of ``seq`` (a frame drop when ``keep`` skips some)."""
    return Sequence(
        stamp=seq.stamp[keep],
        odom=seq.odom[keep],
        bearing=seq.bearing,
        label=seq.label[keep],
        range=seq.range[keep],
        range_max=seq.range_max,
        sensor_offset=seq.sensor_offset,
        map=seq.map,
        groundtruth=seq.groundtruth[keep],
    )


def with_arrays(seq: Sequence, **arrays: np.ndarray) -> Sequence:
    fields = {name: getattr(seq, name) for name in Sequence.__dataclass_fields__}
    fields.update(arrays)
    return Sequence(**fields)


def teleport(odom: np.ndarray, at: int, dx: float, dy: float, dtheta: float) -> np.ndarray:
    """Odometry that jumps by a rigid transform at frame ``at`` and is exact after it
    (every later relative motion is unchanged)."""
    out = odom.copy()
    c, s = math.cos(dtheta), math.sin(dtheta)
    x, y = odom[at:, 0], odom[at:, 1]
    out[at:, 0] = c * x - s * y + dx
    out[at:, 1] = s * x + c * y + dy
    out[at:, 2] = odom[at:, 2] + dtheta
    return out


@pytest.fixture(scope="module")
def long_seq() -> Sequence:
    return simulate_sequence(generate_corridor(), 3, T + 5, num_columns=K)


@pytest.fixture(scope="module")
def seq(long_seq: Sequence) -> Sequence:
    return take(long_seq, np.arange(T))


@pytest.fixture(scope="module")
def config_path(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("cfg") / "tracking.yaml"
    path.write_text(CONFIG)
    return path


@pytest.fixture(scope="module")
def localisers(seq: Sequence, config_path: Path) -> dict[str, Localiser]:
    settings = load_settings(config_path)
    return {
        mode: Localiser.for_sequence(seq, mode, settings, fixed_particles=True)
        for mode in ("range-combined", "rays")
    }


def run(loc: Localiser, seq: Sequence, seed: int = 0, **params: float) -> tuple[np.ndarray, dict]:
    """Tracking run from a tight start at the true pose; (poses f64[T, 3], info)."""
    k_init, k_run = jax.random.split(jax.random.key(seed))
    state = loc.init_pose(k_init, seq.groundtruth[0], TIGHT)
    frames = loc.frames(seq.odom, seq.label, seq.range)
    _, infos = loc.run(k_run, state, frames, loc.with_params(**params) if params else None)
    info = {k: np.asarray(v) for k, v in infos._asdict().items()}
    return info["pose"].astype(np.float64), info


def error(poses: np.ndarray, seq: Sequence) -> np.ndarray:
    return np.hypot(*(poses[:, :2] - seq.groundtruth[:, :2]).T)


def beams_with_range(seq: Sequence) -> np.ndarray:
    return (np.isfinite(seq.range) & (seq.range < seq.range_max)).sum(axis=1)


def test_clean_run_tracks(localisers: dict[str, Localiser], seq: Sequence) -> None:
    for mode, loc in localisers.items():
        poses, info = run(loc, seq)
        assert np.all(np.isfinite(poses))
        assert error(poses, seq).max() < 0.5, mode
        assert not info["odom_jump"].any() and not info["fallback"].any()


def test_frames_with_no_labelled_column(localisers: dict[str, Localiser], seq: Sequence) -> None:
    label = seq.label.copy()
    label[10:20] = 0
    glitched = with_arrays(seq, label=label)
    poses, info = run(localisers["rays"], glitched)
    assert np.all(np.isfinite(poses)) and np.all(np.isfinite(info["covariance"]))
    expected = info["updated"] & ((glitched.label > 0).sum(axis=1) == 0)
    np.testing.assert_array_equal(info["no_terms"], expected)
    assert info["no_terms"][10:20].any()
    assert not info["fallback"].any()
    # Odometry alone carries it through 10 frames (2 s); it still tracks afterwards.
    assert error(poses, glitched).max() < 0.6


def test_frames_with_all_ranges_nan(localisers: dict[str, Localiser], seq: Sequence) -> None:
    rng = seq.range.copy()
    rng[10:20] = np.nan
    glitched = with_arrays(seq, range=rng)
    poses, info = run(localisers["range-combined"], glitched)
    assert np.all(np.isfinite(poses))
    np.testing.assert_array_equal(info["no_terms"], info["updated"] & (beams_with_range(glitched) == 0))
    assert info["no_terms"][10:20].any()
    assert error(poses, glitched).max() < 0.6


@pytest.mark.parametrize(
    "jump",
    [(3.0, 0.0, 0.0), (0.0, -1.5, 0.0), (0.0, 0.0, 2.0), (0.5, 0.5, -1.2)],
    ids=["3m-x", "1.5m-y", "2rad", "0.7m-1.2rad"],
)
def test_odometry_jump_is_dropped_not_smeared(
    localisers: dict[str, Localiser], seq: Sequence, jump: tuple[float, float, float]
) -> None:
    at = 20
    glitched = with_arrays(seq, odom=teleport(seq.odom, at, *jump))
    loc = localisers["range-combined"]
    poses, info = run(loc, glitched)
    np.testing.assert_array_equal(np.nonzero(info["odom_jump"])[0], [at])
    assert np.all(np.isfinite(poses))
    # Dropping the step keeps the estimate where it was; the cloud does not spread.
    assert error(poses, glitched).max() < 0.6
    assert np.sqrt(info["covariance"][at:, 0, 0]).max() < 0.5

    # The threshold is what does it: with the check off, the jump lands in the estimate.
    poses_off, info_off = run(loc, glitched, odom_jump_d=1e6, odom_jump_a=1e6)
    assert not info_off["odom_jump"].any()
    moved = float(np.hypot(*(poses_off[at, :2] - poses_off[at - 1, :2])))
    turned = abs((poses_off[at, 2] - poses_off[at - 1, 2] + np.pi) % (2 * np.pi) - np.pi)
    assert moved > 0.5 or turned > 0.5


def test_non_finite_odometry_step_online(localisers: dict[str, Localiser], seq: Sequence) -> None:
    """Online ``step`` with a NaN odometry step: flagged as a jump, the pose stays finite."""
    loc = localisers["range-combined"]
    key = jax.random.key(1)
    state = loc.init_pose(key, seq.groundtruth[0], TIGHT)
    state, info = loc.step(key, state, np.zeros(3), seq.label[0], seq.range[0], force_update=True)
    state, info = loc.step(key, state, np.array([np.nan, 0.0, np.inf]), seq.label[1], seq.range[1])
    assert bool(info.odom_jump)
    assert np.all(np.isfinite(np.asarray(info.pose))) and np.all(np.isfinite(np.asarray(state.pose)))


def test_dropped_frames_keep_going_and_are_reported(
    long_seq: Sequence,
    localisers: dict[str, Localiser],
    config_path: Path,
    tmp_path: Path,
    capsys: pytest.CaptureFixture,
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    keep = np.r_[0:15, 20 : T + 5]  # frames 15..19 (1 s) were dropped
    dropped = take(long_seq, keep)
    assert dropped.num_frames == T
    poses, info = run(localisers["range-combined"], dropped)
    assert not info["odom_jump"].any()  # 1 s of motion is no teleport
    assert error(poses, dropped).max() < 0.6

    # Glitches of every kind in one sequence, through the CLI.
    label, rng = dropped.label.copy(), dropped.range.copy()
    rng[25:30] = np.nan
    glitched = with_arrays(dropped, odom=teleport(dropped.odom, 32, 4.0, 0.0, 0.0), label=label, range=rng)
    directory = write_sequence_dir(glitched, tmp_path / "seq")
    out = tmp_path / "est.tum"
    argv = ["localise", str(directory), "--mode", "range-combined", "--init", "room", "--particles", str(N)]
    argv += ["--config", str(config_path), "--out", str(out), "--quiet"]
    # The CLI turns on the persistent compile cache: keep it on the suite's.
    monkeypatch.setenv("SEDAR_JAX_CACHE", str(Path(__file__).resolve().parents[1] / ".jax_cache"))
    assert main(argv) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["frames"] == T
    assert summary["stamp_gaps"] == 1
    assert summary["odom_jumps"] == 1
    assert summary["updates_without_terms"] >= 1
    assert summary["fallbacks"] == 0
    with open(f"{out.with_suffix('')}.info.csv") as handle:
        rows = list(csv.DictReader(handle))
    assert len(rows) == T
    assert [int(r["frame"]) for r in rows if r["stamp_gap"] == "1"] == [15]
    assert [int(r["frame"]) for r in rows if r["odom_jump"] == "1"] == [32]
    no_terms = [int(r["frame"]) for r in rows if r["no_terms"] == "1"]
    assert no_terms and all(25 <= f < 30 or beams_with_range(glitched)[f] == 0 for f in no_terms)
    assert sum(int(r["no_terms"]) for r in rows) == summary["updates_without_terms"]


def test_repeated_or_decreasing_stamps_are_input_errors(seq: Sequence) -> None:
    for bad in (10, 11):
        stamp = seq.stamp.copy()
        stamp[bad] = stamp[9] - (bad - 10) * 0.1  # repeated, then decreasing
        arrays = {
            "stamp": stamp,
            "odom": seq.odom,
            "bearing": seq.bearing,
            "label": seq.label,
            "range": seq.range,
            "range_max": np.float32(seq.range_max),
        }
        with pytest.raises(InputError, match=f"stamp: stamps are not strictly increasing at frame {bad}"):
            validate_arrays("x/sequence.npz", arrays, seq.map.classes)


def test_odometry_glitch_rule_on_hand_made_steps() -> None:
    """One rule decides what the filter drops (and what the ghost-path warning leaves
    out): a step over ``jump_d`` m or a turn over ``jump_a`` rad, or a non-finite one."""
    from sedar_jax.pf.filter import odometry_glitch

    steps = np.array(
        [
            [0.6, 0.79, 0.0],
            [0.6, 0.81, 0.0],
            [0.0, 0.0, -0.99],
            [0.0, 0.0, -1.01],
            [np.nan, 0.0, 0.0],
            [0.0, 0.0, np.inf],
        ]
    )
    dropped = np.asarray(odometry_glitch(steps, 1.0, 1.0))
    np.testing.assert_array_equal(dropped, [False, True, False, True, True, True])
    assert not bool(odometry_glitch(steps[0], 1.0, 1.0)) and bool(odometry_glitch(steps[1], 1.0, 1.0))
