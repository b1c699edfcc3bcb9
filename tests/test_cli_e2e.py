"""End to end through the CLI: an outside-tool sequence, evo_ape agreement, the
range-less bit-identity of ``rays``, the TUM/info/config outputs."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
import tiny_maps
from sim_helpers import straight_run

from sedar_jax.cli import main
from sedar_jax.io.maps import occupancy_to_image
from sedar_jax.io.sequence import load_sequence
from sedar_jax.io.tum import read_tum
from sedar_jax.sim.office import generate_corridor

PARTICLES = ["--particles", "300"]


def write_outside_sequence(directory: Path) -> int:
    """A sequence written with plain numpy/opencv/text, following the spec by hand."""
    directory.mkdir(parents=True)
    m = tiny_maps.box_room()
    cv2.imwrite(str(directory / "floor.png"), occupancy_to_image(m.occupancy))
    cv2.imwrite(str(directory / "labels.png"), m.labels)
    (directory / "map.yaml").write_text(
        "image: floor.png\nresolution: 0.1\norigin: [0.0, 0.0, 0.0]\nnegate: 0\n"
        "occupied_thresh: 0.65\nfree_thresh: 0.196\nlabels: labels.png\n"
        "classes: {1: wall, 2: door, 3: window}\n"
    )
    t, k = 30, 16
    stamp = 1.7e9 + np.arange(t) * 0.2
    odom = np.column_stack([10.0 + np.arange(t) * 0.05, np.full(t, -4.0), np.full(t, 0.3)])
    bearing = np.linspace(0.5, -0.5, k).astype(np.float32)
    label = np.full((t, k), 1, np.uint8)
    rng = np.full((t, k), 2.0, np.float32)
    rng[:, ::3] = np.nan
    np.savez(directory / "sequence.npz", stamp=stamp, odom=odom, bearing=bearing, label=label, range=rng,
             range_max=np.float32(4.5))
    return t


def test_outside_tool_sequence_runs(tmp_path: Path) -> None:
    t = write_outside_sequence(tmp_path / "seq")
    out = tmp_path / "est.tum"
    code = main(["localise", str(tmp_path / "seq"), "--mode", "range-combined", "--init", "room",
                 "--init-pose", "3,2,0", *PARTICLES, "--out", str(out), "--quiet"])
    assert code == 0
    stamps, poses = read_tum(out)
    assert len(stamps) == t and np.all(np.isfinite(poses))
    npz_stamps = np.load(tmp_path / "seq" / "sequence.npz")["stamp"]
    np.testing.assert_allclose(stamps, npz_stamps, atol=1e-6)
    first = out.read_text().split()[0]
    assert len(first.split(".")[1]) >= 9  # at least 9 decimals
    info = (tmp_path / "est.info.csv").read_text().splitlines()
    assert len(info) == t + 1 and info[0].startswith("frame,stamp,updated")
    assert "seed: 0" in (tmp_path / "est.config.yaml").read_text()


@pytest.fixture(scope="module")
def corridor_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from sedar_jax.io.sequence import save_sequence

    seq = straight_run(generate_corridor(), start=(1.0, 0.0), end=(8.0, 0.5), seed=5)
    directory = tmp_path_factory.mktemp("corridor")
    save_sequence(seq, directory)
    return directory


def test_evo_ape_agrees_with_sedar_evaluate(tmp_path: Path, capsys) -> None:
    from sedar_jax.sim.office import generate_small_building
    from sedar_jax.sim.simulate import simulate_sequence, write_sequence_dir

    seq_dir = tmp_path / "building"
    write_sequence_dir(simulate_sequence(generate_small_building(0), seed=7, num_frames=80), seq_dir)
    est = tmp_path / "est.tum"
    assert main(["localise", str(seq_dir), "--mode", "range-label", "--init", "room", *PARTICLES,
                 "--out", str(est), "--quiet"]) == 0
    capsys.readouterr()
    assert main(["evaluate", str(seq_dir / "groundtruth.tum"), str(est), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    # The venv's scripts need not be on PATH (make test calls .venv/bin/python).
    beside = Path(sys.executable).parent / "evo_ape"
    evo_ape = str(beside) if beside.exists() else shutil.which("evo_ape")
    assert evo_ape is not None, "evo is a development dependency"
    results = tmp_path / "evo.zip"
    subprocess.run([evo_ape, "tum", str(seq_dir / "groundtruth.tum"), str(est), "--align",
                    "--save_results", str(results), "--no_warnings"], check=True, capture_output=True)
    import zipfile

    with zipfile.ZipFile(results) as archive:
        stats = json.loads(archive.read("stats.json"))
    assert report["aligned"] is not None, "the simulated route turns: alignment is well posed"
    assert report["aligned"]["rmse"] == pytest.approx(stats["rmse"], abs=1e-6)
    assert report["num_matched"] == len(read_tum(est)[0])


def test_rays_ignores_ranges_bit_identically(corridor_dir: Path, tmp_path: Path) -> None:
    """The same sequence with every range set to NaN gives a bit-identical rays estimate."""
    nan_dir = tmp_path / "no_range"
    shutil.copytree(corridor_dir, nan_dir)
    data = dict(np.load(nan_dir / "sequence.npz"))
    data["range"] = np.full_like(data["range"], np.nan)
    np.savez(nan_dir / "sequence.npz", **data)
    outs = []
    for directory in (corridor_dir, nan_dir):
        out = tmp_path / f"{directory.name}.tum"
        assert main(["localise", str(directory), "--mode", "rays", "--init", "room", *PARTICLES,
                     "--seed", "3", "--out", str(out), "--quiet"]) == 0
        outs.append(out.read_bytes())
    assert outs[0] == outs[1]
    assert not np.any(np.isfinite(load_sequence(nan_dir).range))
