"""No lost output: results, estimates and reports are written atomically (temporary file
in the same directory, then rename). A writer that fails mid-write, a process killed
mid-write, or a run that fails between its output files leaves every file either as it
was or complete and new, never half written, and no temporary file behind.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import sedar_jax.io.atomic as atomic
from sedar_jax.cli import localise
from sedar_jax.io.atomic import atomic_write_text, atomic_write_with
from sedar_jax.io.sequence import NPZ_FILE, load_sequence, save_sequence
from sedar_jax.io.tum import read_tum, write_tum
from sedar_jax.sim.office import generate_corridor
from sedar_jax.sim.simulate import simulate_sequence

REPO = Path(__file__).resolve().parents[1]
T, K, N = 40, 16, 64
CONFIG = (
    "alpha1: 0.05\nalpha2: 0.05\nalpha3: 0.05\nalpha4: 0.05\nlikelihood_exponent: 0.3\n"
    f"min_particles: {N}\nmax_particles: {N}\nkld: false\n"
)


class Boom(RuntimeError):
    """The injected failure."""


def leftovers(directory: Path) -> list[str]:
    return sorted(p.name for p in directory.iterdir() if p.name.endswith(".tmp"))


def test_writer_fails_mid_write(tmp_path: Path) -> None:
    path = tmp_path / "report.json"
    path.write_text('{"old": true}\n')

    def half_then_fail(handle) -> None:
        handle.write(b'{"new": ')
        handle.flush()
        raise Boom("disk full")

    with pytest.raises(Boom):
        atomic_write_with(path, half_then_fail)
    assert json.loads(path.read_text()) == {"old": True}
    assert leftovers(tmp_path) == []
    atomic_write_text(path, '{"new": true}\n')
    assert json.loads(path.read_text()) == {"new": True}


def test_tum_write_fails_at_fsync(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    path = tmp_path / "est.tum"
    write_tum(path, np.arange(3.0), np.zeros((3, 3)))
    old = path.read_bytes()

    def fail(fd: int) -> None:
        raise Boom("fsync")

    monkeypatch.setattr(atomic.os, "fsync", fail)
    with pytest.raises(Boom):
        write_tum(path, np.arange(5.0), np.ones((5, 3)))
    assert path.read_bytes() == old
    assert leftovers(tmp_path) == []


def test_new_file_keeps_the_usual_mode(tmp_path: Path) -> None:
    path = tmp_path / "x.txt"
    atomic_write_text(path, "x")
    umask = os.umask(0)
    os.umask(umask)
    assert path.stat().st_mode & 0o777 == 0o666 & ~umask


def test_sequence_npz_write_fails(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    seq = simulate_sequence(generate_corridor(), 0, 6, num_columns=4)
    save_sequence(seq, tmp_path)
    old = (tmp_path / NPZ_FILE).read_bytes()

    def partial_savez(handle, **arrays) -> None:
        handle.write(b"PK\x03\x04 half an archive")
        raise Boom("interrupted")

    monkeypatch.setattr(np, "savez_compressed", partial_savez)
    with pytest.raises(Boom):
        save_sequence(seq, tmp_path)
    assert (tmp_path / NPZ_FILE).read_bytes() == old
    assert load_sequence(tmp_path).num_frames == 6
    assert leftovers(tmp_path) == []


@pytest.mark.parametrize("kill_after", ["write", "fsync"])
def test_process_killed_mid_write(tmp_path: Path, kill_after: str) -> None:
    path = tmp_path / "est.tum"
    path.write_text("old complete file\n")
    child = f"""
import os, signal
from sedar_jax.io.atomic import atomic_open
with atomic_open({str(path)!r}) as handle:
    handle.write("new but never finished\\n" * 1000)
    handle.flush()
    {"os.fsync(handle.fileno())" if kill_after == "fsync" else "pass"}
    os.kill(os.getpid(), signal.SIGKILL)
"""
    proc = subprocess.run([sys.executable, "-c", child], capture_output=True, timeout=60)
    assert proc.returncode == -signal.SIGKILL
    assert path.read_text() == "old complete file\n"


def test_localise_interrupted_between_outputs(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """A run that dies after its first output file leaves each file complete: the new
    estimate, and the old info and config files."""
    seq = simulate_sequence(generate_corridor(), 3, T, num_columns=K)
    directory = save_sequence(seq, tmp_path / "seq")
    cfg = tmp_path / "cfg.yaml"
    cfg.write_text(CONFIG)
    out = tmp_path / "est.tum"
    monkeypatch.setenv("SEDAR_JAX_CACHE", str(REPO / ".jax_cache"))
    args = (directory, "range-combined", "room", out, str(N))
    localise(*args, seed=0, config_path=str(cfg), progress=False)
    old = {p.name: p.read_bytes() for p in tmp_path.iterdir() if p.name.startswith("est.")}
    assert sorted(old) == ["est.config.yaml", "est.info.csv", "est.tum"]

    real_replace = os.replace
    calls = []

    def replace_then_die(src: str, dst: str) -> None:
        calls.append(dst)
        if len(calls) == 2:
            raise Boom("killed between files")
        real_replace(src, dst)

    monkeypatch.setattr(atomic.os, "replace", replace_then_die)
    with pytest.raises(Boom):
        localise(*args, seed=1, config_path=str(cfg), progress=False)
    assert leftovers(tmp_path) == []
    new_tum = (tmp_path / "est.tum").read_bytes()
    assert new_tum != old["est.tum"]  # seed 1's estimate, complete
    stamps, poses = read_tum(out)
    assert stamps.shape == (T,) and np.isfinite(poses).all()
    assert (tmp_path / "est.info.csv").read_bytes() == old["est.info.csv"]
    assert (tmp_path / "est.config.yaml").read_bytes() == old["est.config.yaml"]
