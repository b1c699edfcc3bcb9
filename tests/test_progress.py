"""The progress bar's rate leaves out a slow first step (JIT compilation)."""

from __future__ import annotations

import pytest

from sedar_jax import progress as progress_module
from sedar_jax.progress import Progress


def test_rate_and_eta_leave_out_the_first_step(monkeypatch: pytest.MonkeyPatch, capsys) -> None:
    clock = iter([0.0, 10.0, 11.0, 12.0])  # created at 0 s; a 10 s first chunk, then 1 s chunks
    monkeypatch.setattr(progress_module.time, "monotonic", lambda: next(clock))
    with Progress(40, "frames", "run") as bar:
        for _ in range(3):
            bar.advance(10)
    lines = capsys.readouterr().err.splitlines()
    assert lines[0] == "run 10/40 frames [ 25%] 1.0 frames/s ETA 30s"  # all it knows so far
    assert lines[1] == "run 20/40 frames [ 50%] 10.0 frames/s ETA 2s"
    assert lines[2] == "run 30/40 frames [ 75%] 10.0 frames/s ETA 1s"
