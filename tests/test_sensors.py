"""Per-particle log likelihoods of every sensor model against the NumPy oracle.

One map (the open room, shifted and rotated, with a ``pillar`` class that no cell
carries), one beam count and one particle count, so each (mode, aggregation) compiles
once; every scan below reuses that program.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import tiny_maps
from jax import Array
from oracle import SensorSetup, cell_centre_world, log_likelihoods, map_metres_to_world, oracle_fields

from sedar_jax.config import BEAM_AGGREGATIONS, MODES, FilterConfig, Settings, make_config, make_params
from sedar_jax.fields import build_fields
from sedar_jax.io.maps import FREE
from sedar_jax.pf.sensors import log_likelihoods as engine_log_likelihoods
from sedar_jax.pf.sensors import make_scan

NUM_BEAMS = 16
NUM_PARTICLES = 64
RANGE_MAX = 3.0
UNNAMED_ID = 9  # a class id the map does not name at all
OFFSET = (0.12, -0.05, 0.3)
CORNER_GAP = 2e-3  # cells; see test_raycast.py
SETTINGS = Settings(
    z_hit=0.6,
    z_rand=0.4,
    sigma_hit=0.15,
    laser_likelihood_max_dist=1.0,
    w_occ=0.3,
    w_lbl=0.7,
    sigma_label={"window": 0.5},
    ray_max_range=4.0,
)
MAP = tiny_maps.open_room(origin=(-3.0, 0.7, -2.2))
FIELDS_NP, REPORT = build_fields(MAP)
FIELDS = jax.device_put(FIELDS_NP)
PARAMS = jax.device_put(make_params(SETTINGS, REPORT.class_names, RANGE_MAX, np.array(OFFSET)))
OF = oracle_fields(MAP)
SETUP = SensorSetup(
    z_hit=SETTINGS.z_hit,
    z_rand=SETTINGS.z_rand,
    sigma_hit=SETTINGS.sigma_hit,
    max_dist=SETTINGS.laser_likelihood_max_dist,
    range_max=RANGE_MAX,
    ray_max_range=SETTINGS.ray_max_range,
    w_occ=SETTINGS.w_occ,
    w_lbl=SETTINGS.w_lbl,
    sensor_offset=OFFSET,
    sigma_override={tiny_maps.WINDOW: 0.5},
)
BEARING = (np.linspace(-math.pi, math.pi, NUM_BEAMS, endpoint=False) + 0.05).astype(np.float32)

_COMPILED: dict[tuple[str, str], Callable] = {}


def engine(mode: str, how: str) -> Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray]:
    """log likelihoods f32[N] of poses f32[N, 3] for one (label, range) scan."""
    if (mode, how) not in _COMPILED:
        config = FilterConfig(mode=mode, capacity=NUM_PARTICLES, min_particles=1, beam_aggregation=how)

        @jax.jit
        def batch(fields, params, poses: Array, label: Array, range_: Array) -> Array:
            scan = make_scan(jnp.asarray(BEARING), label, range_, np.arange(NUM_BEAMS))
            out = engine_log_likelihoods(fields, params, poses, scan, config)
            return out.log_lik, out.rays_unfinished

        _COMPILED[mode, how] = batch

    def call(poses: np.ndarray, label: np.ndarray, range_: np.ndarray, params: object = PARAMS) -> np.ndarray:
        out, num_unfinished = _COMPILED[mode, how](
            FIELDS,
            params,
            jnp.asarray(poses, jnp.float32),
            jnp.asarray(label, jnp.int32),
            jnp.asarray(range_, jnp.float32),
        )
        assert int(num_unfinished) == 0  # the room is small: every ray ends within budget
        return np.asarray(out)

    return call


def random_particles(seed: int) -> np.ndarray:
    """Poses in free space, plus a few off the map, in the gap and facing out of it."""
    rng = np.random.default_rng(seed)
    res = MAP.resolution
    free = np.argwhere(MAP.occupancy == FREE)
    cells = free[rng.integers(0, len(free), NUM_PARTICLES)]
    poses = []
    for r, c in cells:
        u = (c + rng.uniform(0.02, 0.98)) * res
        v = (MAP.height - 1 - r + rng.uniform(0.02, 0.98)) * res
        poses.append((*map_metres_to_world(MAP, u, v), rng.uniform(-math.pi, math.pi)))
    poses = np.array(poses)
    yaw = MAP.origin[2]
    gap_row = MAP.height // 2
    gx, gy = cell_centre_world(MAP, gap_row, 0)
    poses[0] = (gx, gy, yaw + math.pi)  # in the wall gap, looking out of the map
    gx, gy = cell_centre_world(MAP, gap_row, 3)
    poses[1] = (gx, gy, yaw + math.pi - 0.1)  # inside, looking out through the gap
    poses[2] = (*map_metres_to_world(MAP, -2.0, 1.0), 0.7)  # off the map
    poses[3] = (*map_metres_to_world(MAP, 5.0, -1.0), -2.0)  # off the map
    return poses.astype(np.float32)


def random_scan(seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Labels from every kind (0, each class, the empty class, an unnamed id) and ranges
    with NaNs, one exactly at range_max and some beyond it."""
    rng = np.random.default_rng(seed)
    ids = np.array([0, tiny_maps.WALL, tiny_maps.DOOR, tiny_maps.WINDOW, tiny_maps.PILLAR, UNNAMED_ID])
    label = rng.choice(ids, NUM_BEAMS, p=[0.15, 0.35, 0.15, 0.15, 0.1, 0.1])
    label[:6] = ids  # every kind at least once
    range_ = rng.uniform(0.05, RANGE_MAX * 1.2, NUM_BEAMS)
    range_[rng.random(NUM_BEAMS) < 0.15] = np.nan
    range_[6] = np.nan
    range_[7] = RANGE_MAX
    range_[8] = RANGE_MAX + 0.5
    return label, range_.astype(np.float32)


def compare(
    mode: str,
    how: str,
    poses: np.ndarray,
    label: np.ndarray,
    range_: np.ndarray,
    params: object = PARAMS,
    setup: SensorSetup = SETUP,
) -> np.ndarray:
    """Assert engine == oracle (rtol 1e-4) on every particle whose rays pass no cell corner;
    returns the oracle values."""
    got = engine(mode, how)(poses, label, range_, params)
    expected, gaps = log_likelihoods(MAP, OF, setup, mode, how, poses, BEARING, label, range_)
    clean = gaps >= CORNER_GAP
    if mode == "rays":
        print(f"{mode}/{how}: {int((~clean).sum())}/{len(clean)} particles graze a stopping corner (skipped)")
    assert clean.mean() >= 0.9
    np.testing.assert_allclose(got[clean], expected[clean], rtol=1e-4, atol=1e-5)
    return expected


@pytest.mark.parametrize("how", BEAM_AGGREGATIONS)
@pytest.mark.parametrize("mode", MODES)
def test_log_likelihood_matches_oracle(mode: str, how: str) -> None:
    spread = []
    for seed in range(3):
        expected = compare(mode, how, random_particles(seed), *random_scan(seed))
        spread.append(np.ptp(expected))
    assert max(spread) > 0.5  # the particles are told apart: the comparison has teeth


@pytest.mark.parametrize("how", BEAM_AGGREGATIONS)
@pytest.mark.parametrize("mode", MODES)
def test_columns_without_terms(mode: str, how: str) -> None:
    poses = random_particles(11)
    label, range_ = random_scan(11)
    no_label = np.zeros(NUM_BEAMS, np.int64)
    absent = np.where(np.arange(NUM_BEAMS) % 2 == 0, tiny_maps.PILLAR, UNNAMED_ID)
    no_range = np.full(NUM_BEAMS, np.nan, np.float32)
    too_far = np.where(np.arange(NUM_BEAMS) % 2 == 0, RANGE_MAX, RANGE_MAX + 1.0).astype(np.float32)
    label_terms = mode in ("range-label", "rays")
    range_terms = mode in ("amcl", "range-label", "range-combined")
    cases = {
        "label 0": (no_label, range_, label_terms),
        "absent / unnamed class": (absent, range_, label_terms),
        "NaN ranges": (label, no_range, range_terms),
        "ranges >= range_max": (label, too_far, range_terms),
    }
    for name, (lab, rng_, empty) in cases.items():
        expected = compare(mode, how, poses, lab, rng_)
        got = engine(mode, how)(poses, lab, rng_)
        if empty:  # no beam carries a term: log 1 for the product, log(1 + 0) for the cubes
            np.testing.assert_array_equal(got, 0.0, err_msg=name)
            np.testing.assert_array_equal(expected, 0.0, err_msg=name)
        else:
            assert np.ptp(got) > 0.1, name  # the other kind of term is still there


# A segmenter that calls most doors "wall", and a row for the class without cells,
# which must change nothing.
CONFUSION = {
    "door": {"door": 0.3, "wall": 0.6, "window": 0.05},
    "wall": {"wall": 0.8, "door": 0.1, "window": 0.05},
    "pillar": {"wall": 0.5},
}


@pytest.mark.parametrize("mode", ["range-label", "range-combined", "rays"])
def test_label_confusion_matches_oracle(mode: str) -> None:
    """With ``label_confusion`` a label term sums the Gaussians of every true class,
    each weighted by P(observed | true): engine and oracle agree, and the scores differ
    from the paper's model on the same scan."""
    import dataclasses

    settings = dataclasses.replace(SETTINGS, label_confusion=CONFUSION)
    params = jax.device_put(make_params(settings, REPORT.class_names, RANGE_MAX, np.array(OFFSET)))
    ids = {name: cid for cid, name in MAP.classes.items()}
    setup = dataclasses.replace(
        SETUP,
        confusion={ids[t]: {ids[o]: p for o, p in row.items()} for t, row in CONFUSION.items()},
    )
    for seed in range(2):
        poses, (label, range_) = random_particles(seed), random_scan(seed)
        confused = compare(mode, "product", poses, label, range_, params, setup)
        plain = compare(mode, "product", poses, label, range_)
        assert np.abs(confused - plain).max() > 0.1


def test_label_confusion_defaults_to_the_identity() -> None:
    """No ``label_confusion`` (or one that names every class as itself) is the paper's
    model: the same beam tables to the bit."""
    from sedar_jax.pf.sensors import beam_tables

    names = REPORT.class_names
    identity = {name: {name: 1.0} for name in names}
    explicit = make_params(Settings(label_confusion=identity), names, RANGE_MAX)
    default = make_params(Settings(), names, RANGE_MAX)
    np.testing.assert_array_equal(default.label_confusion, np.eye(len(names)))
    np.testing.assert_array_equal(explicit.label_confusion, default.label_confusion)
    config = FilterConfig(mode="range-label")
    a = beam_tables(FIELDS, jax.device_put(explicit), config).score
    b = beam_tables(FIELDS, jax.device_put(default), config).score
    np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    # stored as [observed, true]
    matrix = make_params(Settings(label_confusion=CONFUSION), names, RANGE_MAX).label_confusion
    slot = {name: i for i, name in enumerate(names)}
    assert matrix[slot["wall"], slot["door"]] == pytest.approx(0.6)
    assert matrix[slot["door"], slot["door"]] == pytest.approx(0.3)
    assert matrix[slot["window"], slot["window"]] == 1.0  # not given: observed as itself


def test_label_confusion_forgives_a_door_seen_as_wall() -> None:
    """A "wall" label on a door cell is penalised by the paper's model; with a
    segmenter known to call doors "wall", the same beam scores almost as a wall hit."""
    from sedar_jax.pf.sensors import beam_tables

    names = REPORT.class_names
    slot = {name: i for i, name in enumerate(names)}
    config = FilterConfig(mode="range-label")
    door_cell = np.flatnonzero(MAP.labels.reshape(-1) == tiny_maps.DOOR)[2]  # inside the door span
    wall_cell = np.flatnonzero(MAP.labels.reshape(-1) == tiny_maps.WALL)[0]
    scores = {}
    for name, confusion in (("paper", {}), ("confused", CONFUSION)):
        params = jax.device_put(make_params(Settings(label_confusion=confusion), names, RANGE_MAX))
        table = np.asarray(beam_tables(FIELDS, params, config).score)[slot["wall"]]
        scores[name] = (table[door_cell], table[wall_cell])
    door_paper, wall_paper = scores["paper"]
    door_confused, wall_confused = scores["confused"]
    assert door_paper < wall_paper - 0.1
    assert door_confused > door_paper + 0.1
    assert wall_confused - door_confused < wall_paper - door_paper


def _mixture(d: float, sigma: float) -> float:
    return SETUP.z_hit * math.exp(-d * d / (2 * sigma * sigma)) + SETUP.z_rand / RANGE_MAX


def test_rays_out_of_the_map_score_the_capped_distance() -> None:
    label = np.array([tiny_maps.WALL, tiny_maps.DOOR, tiny_maps.WINDOW, 0] * (NUM_BEAMS // 4))
    range_ = np.full(NUM_BEAMS, np.nan, np.float32)
    poses = random_particles(0)
    got = engine("rays", "product")(poses, label, range_)
    cap = SETUP.max_dist
    per_class = {}
    for cid in (tiny_maps.WALL, tiny_maps.DOOR, tiny_maps.WINDOW):
        sigma = SETUP.sigma_override.get(cid, SETUP.sigma_hit / math.sqrt(OF.prior[cid]))
        per_class[cid] = math.log(_mixture(cap, sigma))
    worst = sum(per_class[int(c)] for c in label if c)
    # poses 2 and 3 are off the map: every ray misses, every labelled beam scores the cap
    np.testing.assert_allclose(got[2:4], worst, rtol=1e-5)
    assert worst < -1.0  # a miss is penalised, not "no term" (which would be 0)
    # a pose looking out through the wall gap: its outward rays miss too, so it scores
    # below a pose whose every ray hits the wall it is labelled with
    all_wall = np.full(NUM_BEAMS, tiny_maps.WALL)
    wall_scores = engine("rays", "product")(poses, all_wall, range_)
    best = NUM_BEAMS * math.log(_mixture(0.0, 1.0))  # every beam at distance 0
    assert wall_scores.max() <= best + 1e-4
    assert wall_scores[0] < wall_scores[4:].max()
    expected, _ = log_likelihoods(MAP, OF, SETUP, "rays", "product", poses[:2], BEARING, all_wall, range_)
    np.testing.assert_allclose(wall_scores[:2], expected, rtol=1e-4)


def test_beam_skipping_drops_beams_most_particles_put_in_open_space() -> None:
    """nav2's do_beamskip: a beam is kept when at least beam_skip_threshold (0.3) of the
    particles put its endpoint within beam_skip_distance (0.5 m) of an obstacle; if more
    than beam_skip_error_threshold of the beams would go, all are kept."""
    from sedar_jax.pf.sensors import _mixture, beams_to_keep

    config = FilterConfig(mode="amcl", beam_skip=True)
    params = make_params(Settings(do_beamskip=True), ("wall",), 4.5)
    near = float(jnp.log(_mixture(jnp.float32(0.1), params.sigma_hit, params)))
    far = float(jnp.log(_mixture(jnp.float32(1.5), params.sigma_hit, params)))
    n = 10
    shares = (1.0, 0.2, 0.4, 1.0)  # share of particles whose endpoint is near a wall
    score = jnp.asarray([[near if i < round(s * n) else far for s in shares] for i in range(n)], jnp.float32)
    valid = jnp.ones(len(shares), bool)
    np.testing.assert_array_equal(beams_to_keep(score, valid, params, config), [True, False, True, True])
    # One beam of four would go: more than an error threshold of 0.2 -> keep them all.
    strict = params._replace(beam_skip_error_threshold=jnp.float32(0.2))
    np.testing.assert_array_equal(beams_to_keep(score, valid, strict, config), [True] * 4)
    # Only the amcl mode skips beams.
    assert make_config(Settings(do_beamskip=True), "amcl").beam_skip
    assert not make_config(Settings(do_beamskip=True), "range-combined").beam_skip


def test_rays_have_no_length_limit_unless_one_is_set() -> None:
    """By default (``ray_max_range`` <= 0) a ray runs to the map's edge: looking down an
    11.5 m corridor at its end wall scores as a wall hit. With a 10 m cap the same ray
    is a miss and scores the capped (worst) distance."""
    semantic_map = tiny_maps.corridor_with_rooms()  # 12.1 m long corridor, y 0.2-1.1 m
    fields_np, report = build_fields(semantic_map)
    fields = jax.device_put(fields_np)
    config = FilterConfig(mode="rays", capacity=1, min_particles=1, max_beams=1)
    scan = make_scan(jnp.zeros(1), jnp.array([tiny_maps.WALL]), jnp.full(1, jnp.nan), np.arange(1))
    pose = jnp.array([[0.5, 0.65, 0.0]], jnp.float32)  # facing +x along the corridor
    scores = {}
    for cap in (Settings().ray_max_range, 10.0):
        params = make_params(Settings(ray_max_range=cap), report.class_names, 4.5)
        log_lik, unfinished, _ = engine_log_likelihoods(fields, jax.device_put(params), pose, scan, config)
        assert int(unfinished) == 0
        scores[cap] = float(log_lik[0])
    assert Settings().ray_max_range <= 0
    assert np.isinf(make_params(Settings(), report.class_names, 4.5).ray_max_range)
    on_the_wall = math.log(0.5 + 0.5 / 4.5)  # z_hit * exp(0) + z_rand / range_max
    assert scores[Settings().ray_max_range] == pytest.approx(on_the_wall, abs=1e-5)
    assert scores[10.0] < on_the_wall - 1.0


@pytest.mark.parametrize("mode", ["amcl", "range-label", "range-combined"])
def test_particle_chunks_give_the_same_likelihoods(mode: str, monkeypatch: pytest.MonkeyPatch) -> None:
    """On CPU the range modes score particles in chunks; 64 particles in chunks of 5
    (the last one padded) must give exactly the values of one chunk, and the oracle's."""
    from sedar_jax.pf import fusion

    poses = random_particles(5)
    label, range_ = random_scan(5)
    config = FilterConfig(mode=mode, capacity=NUM_PARTICLES, min_particles=1)
    scan = make_scan(jnp.asarray(BEARING), jnp.asarray(label), jnp.asarray(range_), np.arange(NUM_BEAMS))

    def run() -> np.ndarray:
        # not jitted: every call traces afresh and sees the patched chunk size
        return np.asarray(engine_log_likelihoods(FIELDS, PARAMS, jnp.asarray(poses), scan, config)[0])

    whole = run()
    monkeypatch.setattr(fusion, "CHUNK_BEAMS", 5 * NUM_BEAMS)
    chunked = run()
    np.testing.assert_array_equal(chunked, whole)
    expected, _ = log_likelihoods(MAP, OF, SETUP, mode, "product", poses, BEARING, label, range_)
    np.testing.assert_allclose(chunked, expected, rtol=1e-4, atol=1e-5)
