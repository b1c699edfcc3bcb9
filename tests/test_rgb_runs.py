"""bench/rgb_runs.py: the summary of end-to-end runs, and its argument checks."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))

from rgb_runs import main, summarise


def runs_of(weights: str, sequence: str, ates: list[float], set_name: str = "office") -> list[dict]:
    return [
        {"weights": weights, "set": set_name, "sequence": sequence, "ate_aligned_m": a, "success_1m": a < 1.0}
        for a in ates
    ]


def test_summary_counts_means_and_ratios_to_the_perfect_labels() -> None:
    runs = runs_of("perfect", "seed0", [0.2, 0.4]) + runs_of("perfect", "seed1", [0.5, 0.5])
    runs += runs_of("net.pt", "seed0", [0.3, 1.5]) + runs_of("net.pt", "seed1", [0.5, 0.6])
    runs += runs_of("net.pt", "phb", [0.9], set_name="b")
    by_key = {(s["weights"], s["set"]): s for s in summarise(runs)}
    assert set(by_key) == {("perfect", "office"), ("net.pt", "office"), ("net.pt", "b")}
    net = by_key[("net.pt", "office")]
    assert net["runs"] == 4 and net["within_1m"] == 3 and net["mean_ate_m"] == pytest.approx(0.725)
    seed0 = net["per_sequence"]["seed0"]
    assert seed0["mean_ate_m"] == pytest.approx(0.9) and seed0["within_1m"] == 1
    assert seed0["ratio_to_perfect"] == pytest.approx(3.0)  # 0.9 m against the perfect labels' 0.3 m
    assert net["per_sequence"]["seed1"]["ratio_to_perfect"] == pytest.approx(1.1)
    # no perfect-label runs on set b: no ratio
    assert "ratio_to_perfect" not in by_key[("net.pt", "b")]["per_sequence"]["phb"]
    assert by_key[("perfect", "office")]["per_sequence"]["seed0"]["ratio_to_perfect"] == 1.0


def test_bad_arguments_are_one_line_usage_errors(tmp_path, capsys) -> None:
    with pytest.raises(SystemExit) as exit_info:
        main(["--weights", str(tmp_path / "missing.pt")])
    assert exit_info.value.code == 2
    assert "--weights" in capsys.readouterr().err.strip().splitlines()[-1]
    with pytest.raises(SystemExit):
        main(["--weights", "perfect", "shipped", "--min-confidence", "0.6", "0.7", "0.8"])
    assert "one per --weights entry" in capsys.readouterr().err


def test_a_failed_step_is_one_line_and_exit_status_1(tmp_path, capsys) -> None:
    """sedar simulate refuses 0 frames: the script stops with that command's last line."""
    code = main(["--weights", "perfect", "--sets", "office", "--office-seeds", "0", "--office-frames", "0"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 1 and len(err) == 1
    assert err[0].startswith("bench/rgb_runs.py: error: ") and "simulate" in err[0] and "exit" in err[0]
