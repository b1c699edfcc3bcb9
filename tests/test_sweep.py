"""Sweeps: spec parsing, batched == one-by-one runs, crash-safe resumable results table
(torn line, real SIGKILL), report, sharding over 2 forced host devices, Ray executor."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import jax
import numpy as np
import pytest
import yaml

from sedar_jax.api import Localiser
from sedar_jax.config import FilterParams
from sedar_jax.errors import InputError
from sedar_jax.io.sequence import Sequence, save_sequence
from sedar_jax.pf.filter import kld_tiers
from sedar_jax.sim.office import generate_corridor
from sedar_jax.sim.sensor import SedarCamera, make_world, simulate_scans
from sedar_jax.sim.trajectory import noisy_odometry
from sedar_jax.sweep import (
    ResultsTable,
    cell_params,
    columns_for,
    group_cells,
    load_spec,
    params_axes_of,
    parse_spec,
    plan_cells,
    read_results,
    report,
    run_sweep,
)

REPO = Path(__file__).resolve().parents[1]
METRICS = ("aligned_rmse", "unaligned_rmse", "unaligned_max", "convergence_frame", "updates", "success_1m")
FLOAT_METRICS = ("aligned_rmse", "unaligned_rmse", "unaligned_max")


def assert_same_metrics(row: dict[str, str], reference: dict[str, str]) -> None:
    """The same cell run in another chunk: counts and flags equal, errors equal up to
    float32 rounding (XLA vectorises a batch of 1 and of 4 differently, which can move
    a transcendental's last bit and so a pose's)."""
    for key in METRICS:
        if key in FLOAT_METRICS:
            np.testing.assert_allclose(float(row[key]), float(reference[key]), rtol=1e-6, err_msg=key)
        else:
            assert row[key] == reference[key], (key, row["cell_id"])


def curved_run(num_frames: int = 24, seed: int = 0) -> Sequence:
    """A gentle S along the corridor (not a straight line, so Horn alignment is defined)."""
    semantic_map = generate_corridor()
    rng = np.random.default_rng(seed)
    t = np.linspace(0.0, 1.0, num_frames)
    x, y = 1.5 + 5.0 * t, 0.3 * np.sin(np.pi * t)
    poses = np.column_stack([x, y, np.arctan2(np.gradient(y), np.gradient(x))])
    world = make_world(semantic_map, rng, furniture=False, door_shift_m=0.0)
    camera = SedarCamera(num_columns=32)
    scans = simulate_scans(world, poses, rng, camera)
    return Sequence(
        stamp=1.7e9 + np.arange(num_frames) / 5.0,
        odom=noisy_odometry(poses, rng),
        bearing=camera.bearings(),
        label=scans.label,
        range=scans.range,
        range_max=float(camera.range_max_m),
        sensor_offset=np.zeros(3, np.float32),
        map=semantic_map,
        groundtruth=poses,
    )


SPEC = {
    "name": "tiny",
    "sequences": [{"path": "seq"}],
    "modes": ["range-label"],
    "inits": ["room"],
    "particles": "64",
    "fixed_particles": True,
    "grid": {"ghost_factor": [0.0, 5.0]},
    "seeds": 2,
    "save_estimates": True,
}


@pytest.fixture(scope="module")
def workdir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("sweep")
    save_sequence(curved_run(), root / "seq")
    (root / "tiny.yaml").write_text(yaml.safe_dump(SPEC))
    return root


@pytest.fixture(scope="module")
def local_rows(workdir: Path) -> list[dict[str, str]]:
    path = run_sweep(load_spec(workdir / "tiny.yaml"), workdir / "local", progress=False)
    return read_results(path)


def _by_id(rows: list[dict[str, str]]) -> dict[str, dict[str, str]]:
    return {r["cell_id"]: r for r in rows}


def _env() -> dict[str, str]:
    env = dict(os.environ, JAX_PLATFORMS="cpu", SEDAR_JAX_CACHE=str(REPO / ".jax_cache"))
    env["PYTHONPATH"] = str(REPO) + os.pathsep + env.get("PYTHONPATH", "")
    return env


def test_spec_errors_name_the_key(workdir: Path) -> None:
    with pytest.raises(InputError, match="modes"):
        parse_spec({**SPEC, "modes": ["sonar"]}, "s", workdir)
    with pytest.raises(InputError, match="did you mean"):
        parse_spec({**SPEC, "grid": {"ghost_factr": [1.0]}}, "s", workdir)
    with pytest.raises(InputError, match="unknown key"):
        parse_spec({**SPEC, "sedes": 3}, "s", workdir)


@pytest.mark.parametrize(
    "change, key, problem",
    [
        ({"grid": {"ghost_factor": [0.0, 3.0], "w_occ": []}}, "grid.w_occ", "is empty"),
        ({"modes": []}, "modes", "is empty"),
        ({"inits": []}, "inits", "is empty"),
        ({"sequences": []}, "sequences", "is empty"),
        ({"list": []}, "list", "is empty"),
        ({"sequences": [{"path": "seq", "frmaes": 30}]}, "sequences[0].frmaes", "unknown key"),
        ({"sequences": [{"builtin": "office", "path": "x"}]}, "sequences[0].path", "unknown key"),
        ({"particles": {"room": "64", "globl": "5"}}, "particles.globl", "unknown init"),
        ({"fixed_particles": "flase"}, "fixed_particles", "expected true or false"),
        ({"save_estimates": "no thanks"}, "save_estimates", "expected true or false"),
        ({"seeds": [True]}, "seeds", "list of integers"),
        ({"grid": {"alphas": [0.1], "alpha1": [0.2]}}, "grid", "cannot go with ['alpha1']"),
    ],
)
def test_spec_mistakes_that_once_ran_silently(workdir: Path, change: dict, key: str, problem: str) -> None:
    """Each of these ran (an outside audit): an empty axis dropped the whole grid, a typo'd
    key was ignored, ``bool("flase")`` is True, overlapping axes let their order decide."""
    data = {k: v for k, v in SPEC.items() if not ("list" in change and k == "grid")}
    with pytest.raises(InputError) as info:
        parse_spec({**data, **change}, "s.yaml", workdir)
    assert info.value.field == key and problem in info.value.problem, str(info.value)
    with pytest.raises(InputError, match="the sweep file is empty"):
        parse_spec({}, "s.yaml", workdir)


def test_grid_cells_ids_and_groups(workdir: Path) -> None:
    spec = parse_spec({**SPEC, "grid": {"ghost_factor": [0.0, 5.0], "particles": ["64", "32"]}}, "s", workdir)
    cells = plan_cells(spec)
    assert len(cells) == 2 * 2 * 2
    assert len({c.cell_id for c in cells}) == len(cells)
    # Particle capacity changes shapes: two programs; ghost factor and seed do not.
    assert sorted(len(g) for g in group_cells(cells).values()) == [4, 4]
    again = plan_cells(parse_spec({**SPEC, "grid": {"ghost_factor": [0.0, 5.0], "particles": ["64", "32"]}},
                                  "s", workdir))  # fmt: skip
    assert [c.cell_id for c in again] == [c.cell_id for c in cells]


def test_params_axes_batch_only_the_swept_leaves(workdir: Path) -> None:
    spec = parse_spec({**SPEC, "grid": {"ghost_factor": [0.0, 5.0], "alphas": [0.05, 0.1]}}, "s", workdir)
    cells = plan_cells(spec)
    seq = curved_run()
    loc = Localiser.for_sequence(seq, "range-label", cells[0].settings, fixed_particles=True)
    axes = params_axes_of([cell_params(c.settings, loc.report.class_names, seq) for c in cells])
    swept = {name for name, ax in axes._asdict().items() if ax == 0}
    assert swept == {"ghost_factor", "alphas"}
    assert isinstance(axes, FilterParams)


def test_a_label_confusion_axis_batches_the_matrix(workdir: Path) -> None:
    """Whole mappings are grid values too: two label models, one program, only the
    confusion matrix batched."""
    doors_as_walls = {"door": {"door": 0.5, "wall": 0.4}}
    spec = parse_spec({**SPEC, "grid": {"label_confusion": [{}, doors_as_walls]}}, "s", workdir)
    cells = plan_cells(spec)
    assert len({c.cell_id for c in cells}) == len(cells) == 4
    assert len(group_cells(cells)) == 1
    seq = curved_run()
    loc = Localiser.for_sequence(seq, "range-label", cells[0].settings, fixed_particles=True)
    params = [cell_params(c.settings, loc.report.class_names, seq) for c in cells]
    axes = params_axes_of(params)
    assert {name for name, ax in axes._asdict().items() if ax == 0} == {"label_confusion"}
    totals = sorted(float(p.label_confusion.sum()) for p in params)
    np.testing.assert_allclose(totals, [2.9, 2.9, 3.0, 3.0], rtol=1e-6)


def assert_lanes_are_single_runs(
    cells: list, seq: Sequence, loc: Localiser, rows: dict[str, dict[str, str]], out: Path
) -> None:
    """Each cell's saved estimate and update count are those of the Localiser's own
    room-level run for the cell's seed, ghost factor and update gate."""
    for cell in cells:
        s = cell.settings
        params = loc.with_params(ghost_factor=s.ghost_factor, update_min_d=s.update_min_d)
        single = loc.run_sequence(jax.random.key(cell.seed), seq, init="room", params=params)
        est = np.loadtxt(out / "estimates" / f"{cell.cell_id}.tum")
        np.testing.assert_allclose(est[:, 1:3], single.poses[:, :2], atol=2e-3)
        assert int(rows[cell.cell_id]["updates"]) == int(single.info["updated"].sum())


def test_batched_cells_equal_one_by_one_runs(workdir: Path, local_rows: list[dict[str, str]]) -> None:
    """Each lane of the vmapped program is the Localiser's own run for that seed."""
    spec = load_spec(workdir / "tiny.yaml")
    cells = plan_cells(spec)
    seq = curved_run()
    loc = Localiser.for_sequence(seq, "range-label", cells[0].settings, fixed_particles=True)
    rows = _by_id(local_rows)
    assert set(rows) == {c.cell_id for c in cells}
    assert_lanes_are_single_runs(cells, seq, loc, rows, workdir / "local")
    # Different seeds and ghost factors give different runs (the axes really vary).
    assert len({r["unaligned_rmse"] for r in local_rows}) == len(local_rows)


def test_large_kld_cells_run_alone_with_the_particle_tiers(workdir: Path) -> None:
    """On a CPU a cell of >= 8192 particles is a chunk of one, run without vmap and with
    the KLD tiers (8192 and 4096 here), so it gives the Localiser's own numbers."""
    spec = parse_spec({**SPEC, "particles": "1000:8192", "fixed_particles": False,
                       "grid": {"ghost_factor": [5.0]}, "seeds": [3, 4]}, "s", workdir)  # fmt: skip
    cells = plan_cells(spec)
    rows = _by_id(read_results(run_sweep(spec, workdir / "solo", progress=False)))
    assert [rows[c.cell_id]["batch_size"] for c in cells] == ["1", "1"]
    seq = curved_run()
    loc = Localiser.for_sequence(seq, "range-label", cells[0].settings)
    assert len(kld_tiers(loc.config)) == 2
    params = loc.with_params(ghost_factor=5.0)
    for cell in cells:
        single = loc.run_sequence(jax.random.key(cell.seed), seq, init="room", params=params)
        est = np.loadtxt(workdir / "solo" / "estimates" / f"{cell.cell_id}.tum")
        np.testing.assert_allclose(est[:, 1:3], single.poses[:, :2], atol=1e-5)
        assert int(rows[cell.cell_id]["updates"]) == int(single.info["updated"].sum())


def test_rerun_skips_finished_cells(workdir: Path, local_rows: list[dict[str, str]]) -> None:
    before = (workdir / "local" / "results.csv").read_bytes()
    t0 = time.monotonic()
    run_sweep(load_spec(workdir / "tiny.yaml"), workdir / "local", progress=False)
    assert (workdir / "local" / "results.csv").read_bytes() == before
    assert time.monotonic() - t0 < 10


def test_torn_last_line_is_dropped_and_rows_are_not_duplicated(tmp_path: Path, workdir: Path) -> None:
    spec = load_spec(workdir / "tiny.yaml")
    columns = columns_for(spec)
    table = ResultsTable(tmp_path / "results.csv", columns)
    table.append({"cell_id": "a" * 16, "seed": 0})
    table.append({"cell_id": "b" * 16, "seed": 1})
    table.append({"cell_id": "a" * 16, "seed": 9})  # already there: skipped
    with open(tmp_path / "results.csv", "ab") as fh:
        fh.write(b"cccccccccccccccc,tiny,seq,range-la")  # a writer killed mid-line
    again = ResultsTable(tmp_path / "results.csv", columns)
    assert again.done == {"a" * 16, "b" * 16}
    assert (tmp_path / "results.csv").read_bytes().endswith(b"\n")
    again.append({"cell_id": "c" * 16, "seed": 2})
    rows = read_results(tmp_path / "results.csv")
    assert [r["cell_id"][0] for r in rows] == ["a", "b", "c"]
    assert rows[0]["seed"] == "0"
    with pytest.raises(InputError, match="columns differ"):
        ResultsTable(tmp_path / "results.csv", [*columns, "extra"])


def test_sigkill_mid_sweep_loses_only_cells_in_flight(
    workdir: Path, local_rows: list[dict[str, str]]
) -> None:
    # 30 cells, one per chunk: room for the kill to land mid-sweep. (With 12, a fresh CI
    # machine once wrote all of them between two polls.)
    cells = 30
    (workdir / "kill.yaml").write_text(yaml.safe_dump({**SPEC, "seeds": cells // 2}))
    out = workdir / "killed"
    cmd = [sys.executable, "-m", "sedar_jax.cli", "sweep", str(workdir / "kill.yaml"), "--out", str(out),
           "--batch-size", "1", "--quiet"]  # fmt: skip
    proc = subprocess.Popen(cmd, env=_env(), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    results = out / "results.csv"
    deadline = time.monotonic() + 90
    try:
        while time.monotonic() < deadline:
            if results.exists() and len(read_results(results)) >= 1:
                break
            assert proc.poll() is None, proc.stderr.read().decode()[-2000:]
            time.sleep(0.01)
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        proc.wait(30)
    assert proc.returncode == -signal.SIGKILL
    partial = read_results(results)
    assert 1 <= len(partial) < cells, "the kill should land mid-sweep"
    run_sweep(load_spec(workdir / "kill.yaml"), out, progress=False, batch_size=1)
    rows = read_results(results)
    ids = [r["cell_id"] for r in rows]
    assert len(ids) == len(set(ids)) == cells
    assert {r["cell_id"] for r in partial} <= set(ids)
    text = results.read_text()
    assert text.endswith("\n") and text.count("\n") == cells + 1
    reference = _by_id(local_rows)
    shared = [r for r in rows if r["cell_id"] in reference]
    assert len(shared) == 4  # seeds 0 and 1: the same cells as the uninterrupted run
    for r in shared:
        assert_same_metrics(r, reference[r["cell_id"]])


def test_report_tables_and_plot(workdir: Path, local_rows: list[dict[str, str]], capsys) -> None:
    text = report(workdir / "local")
    assert "Room-level initialisation" in text
    assert "ghost_factor = 0.0" in text and "ghost_factor = 5.0" in text
    assert "(n=2)" in text
    assert (workdir / "local" / "report.md").exists()
    assert list((workdir / "local" / "plots").glob("*.png"))


def test_two_forced_host_devices_shard_the_batch(
    workdir: Path, local_rows: list[dict[str, str]]
) -> None:
    code = (
        "import jax, sys; from pathlib import Path; from sedar_jax.sweep import load_spec, run_sweep;"
        "assert len(jax.devices()) == 2, jax.devices();"
        f"run_sweep(load_spec(Path({str(workdir / 'tiny.yaml')!r})), Path({str(workdir / 'two')!r}),"
        " progress=False)"
    )
    env = dict(_env(), XLA_FLAGS="--xla_force_host_platform_device_count=2")
    done = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=110)
    assert done.returncode == 0, done.stderr[-3000:]
    rows = read_results(workdir / "two" / "results.csv")
    assert {r["device"].split("@")[0] for r in rows} == {"cpux2"}
    reference = _by_id(local_rows)
    assert set(_by_id(rows)) == set(reference)
    for r in rows:
        for key in ("aligned_rmse", "unaligned_rmse", "updates"):
            want = float(reference[r["cell_id"]][key])
            np.testing.assert_allclose(float(r[key]), want, rtol=1e-3, atol=1e-3)


def test_ray_executor_gives_the_local_rows(workdir: Path, local_rows: list[dict[str, str]]) -> None:
    ray = pytest.importorskip("ray", reason="ray not installed (pip install sedar-jax[ray])")
    os.environ.setdefault("SEDAR_JAX_CACHE", str(REPO / ".jax_cache"))
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False,
             runtime_env={"env_vars": {"JAX_PLATFORMS": "cpu"}})  # fmt: skip
    try:
        path = run_sweep(load_spec(workdir / "tiny.yaml"), workdir / "ray", executor="ray", progress=False)
    finally:
        ray.shutdown()
    rows = _by_id(read_results(path))
    reference = _by_id(local_rows)
    assert set(rows) == set(reference)
    for cid, r in rows.items():
        assert_same_metrics(r, reference[cid])
    assert len(list((workdir / "ray" / "estimates").glob("*.tum"))) == 4


def test_a_swept_update_gate_splits_the_groups_and_equals_one_by_one_runs(workdir: Path) -> None:
    """Lanes with different gates would update on different frames: the vmapped cond
    became a select that ran the update on every frame and rounded apart from the
    one-by-one run (8-14 cm after 120 frames in an outside audit). One group per gate."""
    grid = {"update_min_d": [0.1, 0.3], "ghost_factor": [0.0, 5.0]}
    spec = parse_spec({**SPEC, "name": "gate", "grid": grid, "seeds": 1}, "s", workdir)
    cells = plan_cells(spec)
    groups = list(group_cells(cells).values())
    assert len(cells) == 4 and sorted(len(g) for g in groups) == [2, 2]
    assert all(len({c.settings.update_min_d for c in g}) == 1 for g in groups)
    rows = _by_id(read_results(run_sweep(spec, workdir / "gate", progress=False)))
    seq = curved_run()
    loc = Localiser.for_sequence(seq, "range-label", cells[0].settings, fixed_particles=True)
    assert_lanes_are_single_runs(cells, seq, loc, rows, workdir / "gate")
    assert len({rows[c.cell_id]["updates"] for c in cells}) == 2  # the gates really differ


def test_a_rays_sweep_batches_and_equals_one_by_one_runs(workdir: Path) -> None:
    """``rays`` with ``ray_doors: learn`` (the default) in one vmapped program: the door
    model's conditional has a batched predicate there, which once made the sweep fail
    (a custom batching rule met a batched integer table it closed over)."""
    spec = parse_spec({**SPEC, "name": "rays", "modes": ["rays"], "seeds": 1}, "s", workdir)
    cells = plan_cells(spec)
    assert len(group_cells(cells)) == 1 and len(cells) == 2
    rows = _by_id(read_results(run_sweep(spec, workdir / "rays", progress=False)))
    seq = curved_run()
    loc = Localiser.for_sequence(seq, "rays", cells[0].settings, fixed_particles=True)
    assert loc.config.ray_doors == "learn"
    assert_lanes_are_single_runs(cells, seq, loc, rows, workdir / "rays")


def test_an_out_dir_is_checked_before_anything_is_written(tmp_path: Path, workdir: Path) -> None:
    spec = load_spec(workdir / "tiny.yaml")
    a_file = tmp_path / "file"
    a_file.write_text("not a directory")
    for out, problem in ((a_file, "is a file, not a directory"), (a_file / "sub", "is a file, so")):
        with pytest.raises(InputError, match=problem):
            run_sweep(spec, out, progress=False)
    (tmp_path / "d" / "results.csv").mkdir(parents=True)
    with pytest.raises(InputError, match="is a directory, not a file"):
        run_sweep(spec, tmp_path / "d", progress=False)
    # A class the sequence's map lacks: refused before the first row, and nothing written.
    bad = parse_spec({**SPEC, "grid": {"sigma_label.pillar": [0.2]}}, str(workdir / "tiny.yaml"), workdir)
    with pytest.raises(InputError) as info:
        run_sweep(bad, tmp_path / "late", progress=False)
    assert "sequences[0] (seq), mode range-label" in str(info.value) and "pillar" in str(info.value)
    assert not any((tmp_path / "late" / name).exists() for name in ("results.csv", "sweep.yaml"))


def test_an_out_dir_of_another_sweep_is_refused_and_a_copy_resumes_from_anywhere(
    tmp_path: Path, workdir: Path, local_rows: list[dict[str, str]], monkeypatch: pytest.MonkeyPatch
) -> None:
    out = tmp_path / "out"
    spec = load_spec(workdir / "tiny.yaml")
    run_sweep(spec, out, progress=False, max_chunks=1)
    stored = (out / "sweep.yaml").read_text()
    assert str(workdir / "seq") in stored  # relative paths of the spec made absolute
    other = parse_spec({**SPEC, "settings": {"alpha1": 0.3}}, str(workdir / "tiny.yaml"), workdir)
    with pytest.raises(InputError, match=r"holds another sweep .* other base settings"):
        run_sweep(other, out, progress=False)
    assert (out / "sweep.yaml").read_text() == stored
    # More seeds extend the same sweep; the copy resumes it from another directory.
    monkeypatch.chdir(tmp_path)
    copy = load_spec(out / "sweep.yaml")
    assert copy.sequences == spec.sequences
    rows = read_results(run_sweep(copy, out, progress=False))
    assert sorted(r["cell_id"] for r in rows) == sorted(r["cell_id"] for r in local_rows)


def test_a_damaged_row_mid_table_is_refused_not_truncated(tmp_path: Path, workdir: Path) -> None:
    columns = columns_for(load_spec(workdir / "tiny.yaml"))
    table = ResultsTable(tmp_path / "results.csv", columns)
    for cid in "abc":
        table.append({"cell_id": cid * 16, "seed": 0})
    lines = (tmp_path / "results.csv").read_text().splitlines(keepends=True)
    lines[2] = "bbbbbbbbbbbbbbbb,broken\n"
    damaged = "".join(lines)
    (tmp_path / "results.csv").write_text(damaged)
    with pytest.raises(InputError, match="line 3: 2 fields"):
        ResultsTable(tmp_path / "results.csv", columns)
    assert (tmp_path / "results.csv").read_text() == damaged  # row c is still there


def test_a_list_entry_without_an_axis_records_its_effective_value(tmp_path: Path, workdir: Path) -> None:
    data = {k: v for k, v in SPEC.items() if k != "grid"}
    spec = parse_spec({**data, "list": [{"ghost_factor": 5.0}, {"w_occ": 0.6}], "seeds": 1},
                      str(workdir / "tiny.yaml"), workdir)  # fmt: skip
    assert spec.base.w_occ != 0.6 and spec.base.ghost_factor != 5.0
    rows = read_results(run_sweep(spec, tmp_path / "list", progress=False))
    by_w = {r["p_w_occ"]: r for r in rows}
    assert set(by_w) == {"0.6", str(spec.base.w_occ)}
    assert by_w["0.6"]["p_ghost_factor"] == str(spec.base.ghost_factor)
    assert by_w[str(spec.base.w_occ)]["p_ghost_factor"] == "5.0"


def test_report_names_an_unknown_metric(workdir: Path, local_rows: list[dict[str, str]]) -> None:
    with pytest.raises(InputError, match=r"'aligned_rmsee' is not a column"):
        report(workdir / "local", "aligned_rmsee")


def test_ctrl_c_is_one_line_and_exit_130(monkeypatch: pytest.MonkeyPatch, capsys) -> None:
    import sedar_jax.cli as cli

    def interrupted(args: object) -> int:
        raise KeyboardInterrupt

    monkeypatch.setattr(cli, "_cmd_check_map", interrupted)
    assert cli.main(["check-map", "any.yaml"]) == 130
    assert capsys.readouterr().err == "sedar: interrupted\n"
