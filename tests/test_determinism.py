"""Determinism on CPU: the same sequence, config and seed give bit-identical estimates
across runs, in one process and in two separate ``sedar localise`` processes (TUM bytes
compared); a different seed gives a different estimate (checked in-process).
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import jax
import numpy as np
import pytest

from sedar_jax.api import Localiser
from sedar_jax.config import load_settings
from sedar_jax.io.sequence import Sequence
from sedar_jax.progress import Progress
from sedar_jax.sim.office import generate_corridor
from sedar_jax.sim.simulate import simulate_sequence, write_sequence_dir

REPO = Path(__file__).resolve().parents[1]
T, K, N = 40, 16, 64
# The configuration of tests/test_glitches.py, so the compiled programs are shared
# through the persistent cache.
CONFIG = (
    "alpha1: 0.05\nalpha2: 0.05\nalpha3: 0.05\nalpha4: 0.05\nlikelihood_exponent: 0.3\n"
    f"min_particles: {N}\nmax_particles: {N}\nkld: false\n"
)


@pytest.fixture(scope="module")
def seq() -> Sequence:
    return simulate_sequence(generate_corridor(), 7, T, num_columns=K)


@pytest.fixture(scope="module")
def seq_dir(seq: Sequence, tmp_path_factory: pytest.TempPathFactory) -> Path:
    directory = tmp_path_factory.mktemp("det")
    write_sequence_dir(seq, directory / "seq")
    (directory / "cfg.yaml").write_text(CONFIG)
    return directory


def sedar(args: list[str]) -> subprocess.CompletedProcess:
    exe = Path(sys.executable).with_name("sedar")
    cmd = [str(exe)] if exe.exists() else [sys.executable, "-m", "sedar_jax.cli"]
    env = dict(os.environ, JAX_PLATFORMS="cpu", SEDAR_JAX_CACHE=str(REPO / ".jax_cache"))
    return subprocess.run([*cmd, *args], capture_output=True, text=True, timeout=300, env=env)


def test_same_seed_same_bits_in_process(seq: Sequence, seq_dir: Path) -> None:
    settings = load_settings(seq_dir / "cfg.yaml")
    loc = Localiser.for_sequence(seq, "range-combined", settings, fixed_particles=True)
    a = loc.run_sequence(jax.random.key(5), seq, init="room")
    b = loc.run_sequence(jax.random.key(5), seq, init="room")
    c = loc.run_sequence(jax.random.key(6), seq, init="room")
    assert a.poses.tobytes() == b.poses.tobytes()
    assert a.covariance.tobytes() == b.covariance.tobytes()
    for name in a.info:
        assert a.info[name].tobytes() == b.info[name].tobytes(), name
    assert a.poses.tobytes() != c.poses.tobytes()
    # A fresh Localiser (new jit objects, same program) gives the same bits too.
    fresh = Localiser.for_sequence(seq, "range-combined", settings, fixed_particles=True)
    d = fresh.run_sequence(jax.random.key(5), seq, init="room")
    assert a.poses.tobytes() == d.poses.tobytes()


def test_two_processes_same_tum_bytes(seq_dir: Path) -> None:
    outputs = {}
    # Two processes (each ~20 s on 2 shared cores); seeds that differ are checked in-process.
    for run, seed in (("a", 3), ("b", 3)):
        out = seq_dir / f"{run}.tum"
        proc = sedar(
            [
                *("localise", str(seq_dir / "seq"), "--mode", "range-combined", "--init", "room"),
                *("--particles", str(N), "--config", str(seq_dir / "cfg.yaml"), "--seed", str(seed)),
                *("--out", str(out), "--quiet"),
            ]
        )
        assert proc.returncode == 0, proc.stderr
        outputs[run] = (out.read_bytes(), (seq_dir / f"{run}.info.csv").read_bytes())
    assert outputs["a"] == outputs["b"]
    lines = outputs["a"][0].decode().splitlines()
    assert len(lines) == T and all(len(line.split()) == 8 for line in lines)
    assert np.isfinite(np.loadtxt(seq_dir / "a.tum")).all()


class _RecordingProgress(Progress):
    def __init__(self, total: int) -> None:
        super().__init__(total, "frames", enabled=False)
        self.steps: list[int] = []

    def advance(self, n: int = 1) -> None:
        self.steps.append(n)
        super().advance(n)


def test_chunked_run_gives_the_single_scan_answer(seq: Sequence, seq_dir: Path) -> None:
    """``chunk`` pads the last chunk with no-op frames; the poses must not change. The
    progress bar advances per chunk, once the chunk is computed (the state handed to
    ``on_chunk`` is ready, not still being dispatched)."""
    settings = load_settings(seq_dir / "cfg.yaml")
    loc = Localiser.for_sequence(seq, "range-combined", settings, fixed_particles=True)
    whole = loc.run_sequence(jax.random.key(5), seq, init="room")
    bar = _RecordingProgress(T)
    ready: list[bool] = []

    def on_chunk(done: int, state) -> None:
        ready.append(all(leaf.is_ready() for leaf in jax.tree.leaves(state)))

    chunked = loc.run_sequence(jax.random.key(5), seq, init="room", chunk=16, progress=bar, on_chunk=on_chunk)
    np.testing.assert_array_equal(chunked.poses, whole.poses)
    assert bar.steps == [16, 16, 8] and bar.done == T
    assert ready == [True] * 4  # the initial state, then one per chunk
