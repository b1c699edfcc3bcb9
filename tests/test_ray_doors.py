"""Rays through doorways (``ray_doors``): the continuation table against the exact DDA
oracle, the three door models on a hand-made scene for every ray caster, and the
simulator's open-door world."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import tiny_maps
from oracle import cell_centre_world, dda, oracle_fields

from sedar_jax.config import FilterConfig, Settings, make_params, settings_from_mapping
from sedar_jax.errors import InputError
from sedar_jax.fields import build_fields
from sedar_jax.io.maps import FREE
from sedar_jax.pf.ray_doors import (
    DOOR_COUNT_PARTICLES,
    DOOR_PRIOR_SHARE,
    DOOR_SEEN_OPEN,
    DOOR_SEEN_SHUT,
    attach_door_table,
    build_door_table,
    combine_door_scores,
    door_share,
    door_shares,
    initial_door_counts,
    learn_door_counts,
    num_doors,
    shut_share,
)
from sedar_jax.pf.ray_lut import attach_first_hit_table, bin_centres
from sedar_jax.pf.sensors import beam_tables, log_likelihoods, make_scan
from sedar_jax.sim.sensor import cast_rays, make_world

CORNER_GAP = 2e-3


@pytest.mark.parametrize("name", ["box_room", "corridor_with_rooms"])
def test_door_table_is_exact_on_the_rays_it_stores(name: str) -> None:
    """From every door cell's centre along every bin's centre, the table's cell is the
    exact traversal's first stopping cell once doors stop nothing (corner ties aside),
    and a ray that leaves the map is a miss."""
    semantic_map = getattr(tiny_maps, name)()
    num_bins = 32
    fields = jax.device_put(build_fields(semantic_map)[0])
    doors, unfinished = build_door_table(fields, num_bins)
    assert unfinished == 0
    of = oracle_fields(semantic_map)
    door = semantic_map.labels == tiny_maps.DOOR
    through = of.stop & ~door
    height, width = door.shape
    rows, cols = np.nonzero(door)
    assert doors.beyond.shape == doors.reach.shape == (len(rows), num_bins)
    assert np.array_equal(np.flatnonzero(doors.index >= 0), rows * width + cols)
    angles = bin_centres(num_bins)
    agree = total = 0
    for row, col in zip(rows, cols, strict=True):
        entry = doors.index[row * width + col]
        for k in range(num_bins):
            u0, v0 = col + 0.5, height - 1 - row + 0.5
            ref = dda(through, u0, v0, math.cos(angles[k]), math.sin(angles[k]), 1e9)
            beyond = int(doors.beyond[entry, k])
            if ref.kind != "hit":
                assert beyond == -1 or ref.min_tie_gap < CORNER_GAP
                continue
            total += 1
            same = beyond == ref.row * width + ref.col
            agree += same
            assert same or ref.min_tie_gap < CORNER_GAP
            if same:
                assert abs(float(doors.reach[entry, k]) - ref.distance) < 1e-2  # the marcher nudges 1e-3
            assert beyond < 0 or not door.reshape(-1)[beyond]  # a door never ends a continuation
    assert total > 100 and agree / total >= 0.99


def test_a_map_without_doors_has_an_empty_table() -> None:
    fields = jax.device_put(build_fields(tiny_maps.no_door_room())[0])
    doors, _ = build_door_table(fields, 16)
    assert np.all(doors.index == -1) and doors.beyond.shape == (1, 16) and np.all(doors.beyond == -1)


# Four identical rooms above a corridor (tiny_maps.corridor_with_rooms; image row 0 is
# the top): a camera in the corridor looks straight up through the second room's door;
# beyond it the ray meets the room's far (top) wall, row 0.
SCENE = tiny_maps.corridor_with_rooms()
ROOM = 30
DOOR_ROW, DOOR_COL = ROOM, ROOM + ROOM // 2
CAMERA_ROW = ROOM + 6


def _scene_fields(ray_method: str) -> tuple:
    fields = jax.device_put(build_fields(SCENE, ray_bins=32 if ray_method == "directional" else 0)[0])
    if ray_method == "lut":
        fields = attach_first_hit_table(fields, 128)
    return attach_door_table(fields, 128)


@pytest.mark.parametrize("ray_method", ["march", "directional", "lut"])
def test_door_models_on_a_ray_through_a_doorway(ray_method: str) -> None:
    """Observed "wall": closed scores the wall field at the door cell (the door's middle
    is 0.4 m from its jamb), open and either the far wall (distance 0). Observed "door":
    closed and either score the door cell (distance 0), open the far wall."""
    fields = _scene_fields(ray_method)
    _, report = build_fields(SCENE)
    params = jax.device_put(make_params(Settings(), report.class_names, 4.0, None))
    x, y = cell_centre_world(SCENE, CAMERA_ROW, DOOR_COL)
    pose = jnp.asarray([[x, y, math.pi / 2]], jnp.float32)  # facing up the image (+y)
    bearing = jnp.zeros(1, jnp.float32)
    slot = {name: i for i, name in enumerate(report.class_names)}
    scores = {}
    for model in ("closed", "open", "either"):
        config = FilterConfig(
            mode="rays", capacity=1, min_particles=1, ray_method=ray_method, ray_doors=model
        )
        tables = beam_tables(fields, params, config)
        for seen in ("wall", "door"):
            cid = {"wall": tiny_maps.WALL, "door": tiny_maps.DOOR}[seen]
            scan = make_scan(bearing, jnp.asarray([cid]), jnp.full(1, jnp.nan), np.arange(1))
            log_lik = log_likelihoods(fields, params, pose, scan, config, tables).log_lik
            scores[model, seen] = float(log_lik[0])
    width = SCENE.labels.shape[1]
    cell_score = np.asarray(tables.score)
    at_door = cell_score[:, DOOR_ROW * width + DOOR_COL]
    far_wall = cell_score[:, 0 * width + DOOR_COL]
    np.testing.assert_allclose(scores["closed", "wall"], at_door[slot["wall"]], rtol=1e-5)
    np.testing.assert_allclose(scores["open", "wall"], far_wall[slot["wall"]], rtol=1e-5)
    np.testing.assert_allclose(scores["either", "wall"], far_wall[slot["wall"]], rtol=1e-5)
    np.testing.assert_allclose(scores["closed", "door"], at_door[slot["door"]], rtol=1e-5)
    np.testing.assert_allclose(scores["either", "door"], at_door[slot["door"]], rtol=1e-5)
    np.testing.assert_allclose(scores["open", "door"], far_wall[slot["door"]], rtol=1e-5)
    assert scores["either", "wall"] > scores["closed", "wall"] + 1.0
    assert scores["either", "door"] > scores["open", "door"] + 1.0


def test_rays_that_meet_no_door_score_the_same_under_every_model() -> None:
    """Away from doors the models agree to the bit (random poses in a room, 64 rays)."""
    fields = _scene_fields("lut")
    _, report = build_fields(SCENE)
    params = jax.device_put(make_params(Settings(), report.class_names, 4.0, None))
    rng = np.random.default_rng(0)
    poses = np.stack([rng.uniform(0.5, 2.5, 200), rng.uniform(1.0, 2.5, 200), rng.uniform(-3, 3, 200)], 1)
    bearing = jnp.asarray(np.linspace(-0.5, 0.5, 64), jnp.float32)
    scan = make_scan(bearing, jnp.full(64, tiny_maps.WALL), jnp.full(64, jnp.nan), np.arange(64))
    out = {}
    for model in ("closed", "either"):
        config = FilterConfig(mode="rays", capacity=200, min_particles=1, ray_method="lut", ray_doors=model)
        tables = beam_tables(fields, params, config)
        out[model] = np.asarray(
            log_likelihoods(fields, params, jnp.asarray(poses, jnp.float32), scan, config, tables)[0]
        )
    through_door = out["either"] != out["closed"]
    assert np.all(out["either"] >= out["closed"])  # a door never costs a ray under "either"
    assert 0 < through_door.sum() < len(poses)  # some particles look through the door, most not


def test_ray_doors_setting_is_validated() -> None:
    with pytest.raises(InputError, match="ray_doors"):
        settings_from_mapping({"ray_doors": "ajar"}, "cfg.yaml")
    with pytest.raises(ValueError, match="ray_doors"):
        FilterConfig(ray_doors="ajar")


def test_the_simulator_can_leave_the_doors_open() -> None:
    """A closed-door world shows the door to a camera looking at it; an open-door world
    shows what lies beyond, and the robot drives through the doorway either way."""
    rng = np.random.default_rng(0)
    x, y = cell_centre_world(SCENE, CAMERA_ROW, DOOR_COL)
    labels = {}
    for doors_open in (False, True):
        world = make_world(SCENE, rng, furniture=False, door_shift_m=0.0, doors_open=doors_open)
        distance, label = cast_rays(world, np.array([x]), np.array([y]), np.array([math.pi / 2]), 20.0)
        labels[doors_open] = (float(distance[0]), int(label[0]))
        assert world.as_map().occupancy[DOOR_ROW, DOOR_COL] == FREE
    assert labels[False][1] == tiny_maps.DOOR and labels[True][1] == tiny_maps.WALL
    assert labels[True][0] > labels[False][0] + 2.0


def test_the_simulator_can_open_some_doors() -> None:
    """``doors_open=p``: each door of the corridor scene (4 doors) opens with probability
    p, drawn after the rest of the world, which is the closed-door world's cell for cell.
    Every door's camera looks up through the doorway."""
    doors_cols = [i * 30 + 15 for i in range(4)]
    x_y = [cell_centre_world(SCENE, CAMERA_ROW, col) for col in doors_cols]
    xs, ys = np.array([p[0] for p in x_y]), np.array([p[1] for p in x_y])
    up = np.full(4, math.pi / 2)

    def seen(doors_open: bool | float, seed: int) -> tuple[list[int], np.ndarray]:
        world = make_world(
            SCENE, np.random.default_rng(seed), furniture=2, door_shift_m=0.0, doors_open=doors_open
        )
        return [int(v) for v in cast_rays(world, xs, ys, up, 20.0)[1]], world.solid

    shut_labels = seen(False, 3)[0]
    assert shut_labels == [tiny_maps.DOOR] * 4
    open_counts = []
    for seed in range(12):
        labels, solid = seen(0.5, seed)
        assert set(labels) <= {tiny_maps.DOOR, tiny_maps.WALL, 0}  # beyond a door: wall or furniture
        open_counts.append(4 - labels.count(tiny_maps.DOOR))
        _, closed_solid = seen(False, seed)
        # Only door cells changed: the furniture and walls are the closed world's.
        changed = closed_solid != solid
        assert not np.any(changed & ~closed_solid)
    assert 0 < sum(open_counts) < 4 * 12  # some doors open, some shut
    assert seen(0.0, 3)[0] == shut_labels and tiny_maps.DOOR not in seen(1.0, 3)[0]
    with pytest.raises(ValueError, match="doors_open"):
        make_world(SCENE, np.random.default_rng(0), doors_open=1.5)


def test_cli_simulates_open_doors_and_localises_with_either(tmp_path, capsys) -> None:
    """``sedar simulate --doors-open`` writes a sequence whose columns see through the
    doorways (fewer "door" columns than the closed-door world of the same seed), and
    ``ray_doors: either`` from a config file runs on it; camera frames are refused."""
    from sedar_jax.cli import main
    from sedar_jax.io.tum import read_tum

    config = tmp_path / "doors.yaml"
    counts = {}
    for flag in ([], ["--doors-open"]):
        out = tmp_path / ("open" if flag else "closed")
        assert main(["simulate", "--out", str(out), "--frames", "40", "--seed", "3", *flag]) == 0
        counts[bool(flag)] = int(np.sum(np.load(out / "sequence.npz")["label"] == 2))  # office: door id 2
    assert counts[True] < counts[False] / 2
    config.write_text("ray_doors: either\nmin_particles: 200\nmax_particles: 200\n")
    est = tmp_path / "open" / "rays.tum"
    code = main(["localise", str(tmp_path / "open"), "--mode", "rays", "--init", "room",
                 "--config", str(config), "--out", str(est), "--quiet"])  # fmt: skip
    assert code == 0
    stamps, poses = read_tum(est)
    assert len(stamps) == 40 and np.all(np.isfinite(poses))
    assert "ray_doors: either" in (tmp_path / "open" / "rays.config.yaml").read_text()
    capsys.readouterr()
    assert main(["simulate", "--out", str(tmp_path / "x"), "--doors-open", "--rgb"]) == 2
    assert "--doors-open" in capsys.readouterr().err
    assert main(["simulate", "--out", str(tmp_path / "x"), "--doors-open", "1.5"]) == 2
    assert "SHARE must be in [0, 1]" in capsys.readouterr().err
    half = tmp_path / "half"
    assert main(["simulate", "--out", str(half), "--frames", "40", "--seed", "3", "--doors-open", "0.5"]) == 0
    assert counts[True] <= int(np.sum(np.load(half / "sequence.npz")["label"] == 2)) <= counts[False]


def test_learn_chooses_the_model_from_the_share_of_door_rays_that_see_a_door() -> None:
    closed, opened = jnp.asarray([-3.0, -1.0, -2.0]), jnp.asarray([-1.0, -3.0, -0.5])
    at_door = jnp.asarray([True, True, False])
    for share, expected in (
        (DOOR_SEEN_SHUT, [-3.0, -1.0, -2.0]),  # shut: the first hit
        (0.5 * (DOOR_SEEN_OPEN + DOOR_SEEN_SHUT), [-1.0, -1.0, -2.0]),  # undecided: the better
        (0.5 * DOOR_SEEN_OPEN, [-1.0, -3.0, -2.0]),  # open: beyond the door
    ):
        got = combine_door_scores("learn", at_door, closed, opened, jnp.float32(share))
        np.testing.assert_array_equal(np.asarray(got), expected)
    assert DOOR_PRIOR_SHARE >= DOOR_SEEN_SHUT > DOOR_SEEN_OPEN  # it starts with the doors shut


def test_shut_share_corrects_for_the_segmenters_door_recall() -> None:
    """With labels taken as true the shut share is the share that saw a door, bit for
    bit; with a segmenter that names doors "door" half of the time and walls "door" a
    tenth of the time, a seen share of 0.3 means half the doors are shut, 0.1 none."""
    fields = build_fields(SCENE)[0]
    _, report = build_fields(SCENE)
    names = report.class_names
    identity = make_params(Settings(), names, 4.0, None)
    for share in (0.0, 0.13, 0.3, 1.0):
        got = shut_share(jnp.float32(share), fields, identity)
        assert float(got) == np.float32(share)
    confusion = {"door": {"door": 0.5, "wall": 0.4}, "wall": {"wall": 0.9, "door": 0.1}}
    weak = make_params(Settings(label_confusion=confusion), names, 4.0, None)
    wall_prior = report.priors[names.index("wall")]
    present = [p for name, p in zip(names, report.priors, strict=True) if name != "door" and p > 0]
    false_alarm = 0.1 * wall_prior / sum(present)  # walls are named "door" 10 % of the time
    for shut in (0.0, 0.5, 1.0):
        seen = 0.5 * shut + false_alarm * (1.0 - shut)
        np.testing.assert_allclose(float(shut_share(jnp.float32(seen), fields, weak)), shut, atol=1e-6)
    assert float(shut_share(jnp.float32(0.0), fields, weak)) == 0.0  # clipped, not negative


def test_door_counts_follow_the_posterior_weighted_scan_per_door() -> None:
    """Two doors, three particles (the third inactive), two rays each: a ray's code is
    2 d (+1 when its column says "door"). Door 0 is seen, door 1 met but not seen; a
    door that no ray meets keeps its counts; the building's share pools every door."""
    counts = initial_door_counts(3)
    rate = jnp.float32(0.1)
    log_w = jnp.log(jnp.asarray([0.9, 0.1, 0.0]))
    codes = jnp.asarray([[1, 2], [0, -1], [3, 3]], jnp.int32)
    new = learn_door_counts(counts, log_w, codes, rate)
    expected = [[0.9, 0.9 + 0.1], [0.0, 0.9], [0.0, 0.0]]
    np.testing.assert_allclose(np.asarray(new), expected, rtol=1e-6)
    again = learn_door_counts(new, log_w, jnp.asarray([[2, 2], [2, 2], [-1, -1]], jnp.int32), rate)
    np.testing.assert_allclose(np.asarray(again), [[0.9, 1.0], [0.0, 0.9 * 0.9 + 2.0], [0.0, 0.0]], rtol=1e-6)
    shares = np.asarray(door_shares(again))
    building = float(door_share(again))
    assert shares[0] > building > shares[1]  # door 0 seen, door 1 not: they part ways
    np.testing.assert_allclose(shares[2], building, rtol=1e-6)  # unseen: the building's
    np.testing.assert_allclose(float(door_share(initial_door_counts(3))), DOOR_PRIOR_SHARE, rtol=1e-6)
    # With more particles than DOOR_COUNT_PARTICLES, a strided subset stands for all.
    many = jnp.full(3 * DOOR_COUNT_PARTICLES, -jnp.log(3.0 * DOOR_COUNT_PARTICLES))
    subset_codes = jnp.zeros((DOOR_COUNT_PARTICLES, 1), jnp.int32) + 1
    total = learn_door_counts(initial_door_counts(1), many, subset_codes, jnp.float32(0.0))
    np.testing.assert_allclose(np.asarray(total), [[1.0, 1.0]], rtol=1e-4)


def test_learn_treats_each_door_by_its_own_evidence() -> None:
    """A ray through a doorway in the corridor scene: with the door's own share low
    (seen open) it is scored beyond the door; with that share high, at it; another
    door's share does not matter."""
    fields = _scene_fields("lut")
    _, report = build_fields(SCENE)
    params = jax.device_put(make_params(Settings(), report.class_names, 4.0, None))
    assert num_doors(fields) == 4
    x, y = cell_centre_world(SCENE, CAMERA_ROW, DOOR_COL)
    pose = jnp.asarray([[x, y, math.pi / 2]], jnp.float32)
    scan = make_scan(jnp.zeros(1), jnp.asarray([tiny_maps.WALL]), jnp.full(1, jnp.nan), np.arange(1))
    score = {}
    for name in ("closed", "open", "learn"):
        config = FilterConfig(mode="rays", capacity=1, min_particles=1, ray_method="lut", ray_doors=name)
        tables = beam_tables(fields, params, config)
        if name != "learn":
            score[name] = float(log_likelihoods(fields, params, pose, scan, config, tables).log_lik[0])
            continue
        door = int(
            np.asarray(fields.ray_doors.door_of)[
                np.asarray(fields.ray_doors.index)[DOOR_ROW * SCENE.labels.shape[1] + DOOR_COL]
            ]
        )
        for this, other in ((0.05, 0.9), (0.9, 0.05)):
            shares = jnp.full(4, other).at[door].set(this)
            score["learn", this] = float(
                log_likelihoods(fields, params, pose, scan, config, tables, shares).log_lik[0]
            )
    assert score["open"] > score["closed"] + 1.0
    assert score["learn", 0.05] == score["open"] and score["learn", 0.9] == score["closed"]


def test_learn_tells_open_doors_from_shut_ones_and_tracks_in_both() -> None:
    """Room-level runs in the small building (one seed, 1000 particles): with the doors
    shut the share of door rays that see a door stays in "closed" territory, with them
    open it falls into "open" within a few updates; the open-door run tracks where the
    closed-door model loses the robot."""
    from sedar_jax.api import Localiser
    from sedar_jax.sim.office import generate_small_building
    from sedar_jax.sim.simulate import simulate_sequence

    building = generate_small_building(0)
    errors, shares = {}, {}
    for doors_open in (False, True):
        seq = simulate_sequence(building, 1, 200, furniture=False, door_shift_m=0.0, doors_open=doors_open)
        for model in ("closed", "learn"):
            settings = Settings(alpha1=0.05, alpha2=0.05, alpha3=0.05, alpha4=0.05, ray_doors=model)
            loc = Localiser.for_sequence(seq, "rays", settings, fixed_particles=True)
            result = loc.run_sequence(jax.random.key(1), seq, init="room")
            error = np.hypot(*(result.poses[:, :2] - seq.groundtruth[:, :2]).T)
            errors[doors_open, model] = float(error[100:].mean())
            shares[doors_open, model] = result.info["door_seen"]
    assert np.all(shares[False, "learn"][20:] >= DOOR_SEEN_SHUT)
    assert np.all(shares[True, "learn"][40:] < DOOR_SEEN_OPEN)
    assert np.all(shares[False, "closed"] == np.float32(DOOR_PRIOR_SHARE))  # not learnt
    assert errors[True, "learn"] < 0.5 < errors[True, "closed"], errors
    assert errors[False, "learn"] < 0.5, errors


def test_learn_tells_the_open_doors_of_a_building_from_its_shut_ones() -> None:
    """A small building with each door open with probability 0.5: at the end of a
    room-level run, the doors the filter saw open have lower shares than those it saw
    shut, and the run tracks."""
    from sedar_jax.api import Localiser
    from sedar_jax.pf.ray_doors import door_shares
    from sedar_jax.sim.office import generate_small_building
    from sedar_jax.sim.simulate import simulate

    building = generate_small_building(0)
    sim = simulate(building, seed=0, num_frames=300, furniture=False, door_shift_m=0.0, doors_open=0.5)
    settings = Settings(alpha1=0.05, alpha2=0.05, alpha3=0.05, alpha4=0.05, ray_doors="learn")
    loc = Localiser.for_sequence(sim.sequence, "rays", settings, fixed_particles=True)
    result = loc.run_sequence(jax.random.key(0), sim.sequence, init="room")
    error = np.hypot(*(result.poses[:, :2] - sim.sequence.groundtruth[:, :2]).T)
    assert float(error[150:].mean()) < 0.5
    doors = loc.fields.ray_doors
    index, door_of = np.asarray(doors.index), np.asarray(doors.door_of)
    width, f = building.labels.shape[1], sim.world.upsample
    rows, cols = np.nonzero(index.reshape(building.labels.shape) >= 0)
    is_open = np.zeros(num_doors(loc.fields), bool)
    for r, c in zip(rows, cols, strict=True):
        is_open[door_of[index[r * width + c]]] |= not sim.world.solid[
            r * f : (r + 1) * f, c * f : (c + 1) * f
        ].any()
    counts = np.asarray(result.final_state.door_counts)
    shares = np.asarray(door_shares(result.final_state.door_counts))
    seen = counts[:, 1] > 2.0  # doors the filter's rays met often enough to judge
    assert np.any(seen & is_open) and np.any(seen & ~is_open)
    assert shares[seen & is_open].max() < shares[seen & ~is_open].min()
    assert np.any(shares[seen & is_open] < DOOR_SEEN_SHUT)


def test_a_state_for_another_number_of_doors_is_refused() -> None:
    """``learn`` needs a state with one count pair per door of the map: a state built
    without them (``init_gaussian``'s default of one) is an error, not a silent
    mix-up of doors."""
    from sedar_jax.api import Localiser
    from sedar_jax.pf.filter import init_gaussian
    from sedar_jax.sim.simulate import simulate_sequence

    seq = simulate_sequence(SCENE, 0, 3, furniture=False, door_shift_m=0.0)
    loc = Localiser.for_sequence(seq, "rays", Settings(ray_doors="learn", max_particles=50, min_particles=50))
    good = loc.init_pose(jax.random.key(0), seq.groundtruth[0])
    assert good.door_counts.shape == (num_doors(loc.fields), 2) == (4, 2)
    loc.step(jax.random.key(1), good, np.zeros(3), seq.label[0], seq.range[0], force_update=True)
    bad = init_gaussian(
        jax.random.key(0), jnp.asarray(seq.groundtruth[0], jnp.float32), jnp.ones(3), loc.config
    )
    with pytest.raises(ValueError, match="doors"):
        loc.step(jax.random.key(1), bad, np.zeros(3), seq.label[0], seq.range[0], force_update=True)


def test_localise_summary_counts_open_and_undecided_doors_apart(tmp_path) -> None:
    """``sedar localise``'s summary: with every door of the office shut no door ends
    "open"; with every door open some do, and the doors not taken for shut are the
    open ones plus the undecided ones (never fewer than the open ones)."""
    from sedar_jax.cli import localise, main

    summaries = {}
    for flag in ([], ["--doors-open"]):
        seq = tmp_path / ("open" if flag else "shut")
        assert main(["simulate", "--out", str(seq), "--frames", "150", "--seed", "2", *flag]) == 0
        summary = localise(seq, "rays", "room", seq / "est.tum", particles="500", progress=False)
        summaries[bool(flag)] = summary
    for summary in summaries.values():
        assert 0 <= summary["doors_open_at_end"] <= summary["doors_not_shut_at_end"]
    assert summaries[False]["doors_open_at_end"] == 0, summaries[False]
    assert summaries[True]["doors_open_at_end"] >= 1, summaries[True]
