"""Odometry motion models (sample moments, exactness, symmetry) and the ghost-factor prior."""

from __future__ import annotations

import math
from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import tiny_maps
from jax import Array
from oracle import cell_centre_world, compose, differential_stds, log_ghost_prior, omni_stds, oracle_fields

from sedar_jax.fields import build_fields
from sedar_jax.pf.motion import MOTION_MODELS, log_ghost_prior_at, log_ghost_prior_path

NUM_SAMPLES = 20000
SIGMAS = 5.0  # tolerance of the moment checks, in standard errors
ALPHAS = np.array([0.02, 0.01, 0.03, 0.008, 0.05], np.float32)  # all distinct: a swap shows
POSE0 = np.array([1.0, -2.0, 0.7], np.float32)


def _build(model: str) -> Callable[[Array, Array, Array, Array], Array]:
    sample = MOTION_MODELS[model]

    def one(key: Array, pose: Array, delta: Array, alphas: Array) -> Array:
        return sample(jax.random.normal(key, (3,)), pose, delta, alphas)

    return jax.jit(jax.vmap(one, in_axes=(0, 0, None, None)))


SAMPLERS = {name: _build(name) for name in MOTION_MODELS}


def run(
    model: str,
    delta: tuple[float, float, float],
    alphas: np.ndarray,
    seed: int = 0,
    poses: np.ndarray | None = None,
) -> np.ndarray:
    """f64[NUM_SAMPLES, 3] samples of ``model`` from ``poses`` (default POSE0 repeated)."""
    keys = jax.random.split(jax.random.key(seed), NUM_SAMPLES)
    if poses is None:
        poses = np.tile(POSE0, (NUM_SAMPLES, 1))
    out = SAMPLERS[model](
        keys,
        jnp.asarray(poses, jnp.float32),
        jnp.asarray(delta, jnp.float32),
        jnp.asarray(alphas, jnp.float32),
    )
    return np.asarray(out, np.float64)


def wrap(a: np.ndarray) -> np.ndarray:
    return (a + np.pi) % (2 * np.pi) - np.pi


def check_moments(samples: np.ndarray, mean: float, std: float, name: str) -> None:
    """Sample mean within SIGMAS standard errors of ``mean``, sample std likewise of ``std``."""
    n = len(samples)
    assert abs(samples.mean() - mean) <= SIGMAS * std / math.sqrt(n), (name, samples.mean(), mean)
    assert abs(samples.std() - std) <= SIGMAS * std / math.sqrt(2 * n), (name, samples.std(), std)


@pytest.mark.parametrize("delta", [(0.8, 0.3, 0.4), (-0.6, 0.1, -0.5)], ids=["forward", "backward"])
def test_differential_noise_matches_model(delta: tuple[float, float, float]) -> None:
    out = run("differential", delta, ALPHAS)
    rot1, rot2, std_rot1, std_trans, std_rot2 = differential_stds(np.array(delta), ALPHAS)
    trans = math.hypot(delta[0], delta[1])
    assert trans > 5 * std_trans  # samples never drive backwards: the heading is recoverable
    dx, dy = out[:, 0] - POSE0[0], out[:, 1] - POSE0[1]
    rot1_hat = wrap(np.arctan2(dy, dx) - POSE0[2])
    trans_hat = np.hypot(dx, dy)
    rot2_hat = wrap(out[:, 2] - POSE0[2] - rot1_hat)
    check_moments(wrap(rot1_hat - rot1), 0.0, std_rot1, "rot1")
    check_moments(trans_hat, trans, std_trans, "trans")
    check_moments(wrap(rot2_hat - rot2), 0.0, std_rot2, "rot2")
    # the three draws are independent
    c = np.corrcoef(np.stack([wrap(rot1_hat - rot1), trans_hat, wrap(rot2_hat - rot2)]))
    assert np.all(np.abs(c[np.triu_indices(3, 1)]) < SIGMAS / math.sqrt(NUM_SAMPLES))


def test_omni_noise_matches_model() -> None:
    delta = (0.6, -0.2, 0.3)
    out = run("omni", delta, ALPHAS)
    std_trans, std_rot, std_strafe = omni_stds(np.array(delta), ALPHAS)
    trans = math.hypot(delta[0], delta[1])
    bearing = math.atan2(delta[1], delta[0]) + POSE0[2]
    cb, sb = math.cos(bearing), math.sin(bearing)
    dx, dy = out[:, 0] - POSE0[0], out[:, 1] - POSE0[1]
    along = dx * cb + dy * sb  # translation along the motion's bearing
    across = dx * sb - dy * cb  # strafe, perpendicular to it (nav2's sign)
    check_moments(along, trans, std_trans, "trans")
    check_moments(across, 0.0, std_strafe, "strafe")
    check_moments(wrap(out[:, 2] - POSE0[2] - delta[2]), 0.0, std_rot, "rot")
    # alpha5 is what drives the strafe noise here
    no_a5 = omni_stds(np.array(delta), np.array([*ALPHAS[:4], 0.0]))[2]
    assert std_strafe > 2 * no_a5


@pytest.mark.parametrize("delta", [(-0.009, 0.0, 0.0), (0.0, 0.009, 0.3), (0.006, -0.006, -0.2)])
def test_a_step_under_a_centimetre_keeps_its_direction(delta: tuple[float, float, float]) -> None:
    """nav2 applies a step under 1 cm straight ahead (a slow reverse, ungated, drove the
    cloud forwards); without noise the particle must land where odometry says."""
    out = run("differential", delta, np.zeros(5, np.float32))
    np.testing.assert_allclose(out[0], compose(POSE0, np.array(delta)), atol=1e-6)
    # the noise still takes the turn as all rot2, as nav2: no rotation noise from the
    # tiny step's direction (for the sideways step, pi/2 of rot1 would give 1.1 rad)
    heading = wrap(run("differential", delta, np.array([0.5, 0, 0, 0, 0], np.float32))[:, 2] - POSE0[2])
    expected = math.sqrt(0.5) * abs(delta[2])
    assert abs(heading.std() - expected) < 0.03 * expected + 1e-6, (heading.std(), expected)


def test_omni_alphas_keep_their_nav2_roles() -> None:
    """alpha1 alone: a rotation's noise is in the heading only; alpha4 alone: in the
    translation and the strafe only (they were swapped, as in ROS 1's uncorrected model)."""
    delta = (0.5, 0.0, 0.6)
    bearing = POSE0[2]  # the motion is straight ahead
    cb, sb = math.cos(bearing), math.sin(bearing)
    rotation_std = 0.6 * math.sqrt(0.5)
    for alphas, expected in (
        ((0.5, 0, 0, 0, 0), {"heading": rotation_std, "along": 0.0, "across": 0.0}),
        ((0, 0, 0, 0.5, 0), {"heading": 0.0, "along": rotation_std, "across": rotation_std}),
    ):
        out = run("omni", delta, np.array(alphas, np.float32))
        dx, dy = out[:, 0] - POSE0[0], out[:, 1] - POSE0[1]
        measured = {
            "heading": wrap(out[:, 2] - POSE0[2] - delta[2]).std(),
            "along": (dx * cb + dy * sb).std(),
            "across": (dx * sb - dy * cb).std(),
        }
        for name, std in expected.items():
            assert abs(measured[name] - std) < 0.03 * rotation_std + 1e-4, (alphas, name, measured)


DELTAS = [
    (0.5, 0.0, 0.0),
    (-0.4, 0.0, 0.0),
    (0.3, -0.2, 1.2),
    (0.0, 0.3, 0.0),
    (-0.2, -0.25, -3.0),
    (0.0, 0.0, 0.9),  # pure rotation
]


@pytest.mark.parametrize("model", sorted(MOTION_MODELS))
def test_zero_alphas_give_exact_odometry(model: str) -> None:
    rng = np.random.default_rng(5)
    poses = np.stack(
        [rng.uniform(-5, 5, NUM_SAMPLES), rng.uniform(-5, 5, NUM_SAMPLES), rng.uniform(-3, 3, NUM_SAMPLES)], 1
    ).astype(np.float32)
    for delta in DELTAS:
        out = run(model, delta, np.zeros(5, np.float32), poses=poses)
        sub = slice(0, 200)
        expected = np.array([compose(p, np.array(delta)) for p in poses[sub]])
        np.testing.assert_allclose(out[sub, :2], expected[:, :2], atol=2e-5, err_msg=str(delta))
        np.testing.assert_allclose(wrap(out[sub, 2] - expected[:, 2]), 0.0, atol=2e-5, err_msg=str(delta))
        # and every sample, not only the first 200, is the same deterministic motion
        moved = out - poses.astype(np.float64)
        c, s = np.cos(poses[:, 2]), np.sin(poses[:, 2])
        local_x, local_y = c * moved[:, 0] + s * moved[:, 1], -s * moved[:, 0] + c * moved[:, 1]
        np.testing.assert_allclose(local_x, delta[0], atol=5e-5)
        np.testing.assert_allclose(local_y, delta[1], atol=5e-5)


@pytest.mark.parametrize("model", sorted(MOTION_MODELS))
def test_backwards_motion_is_symmetric(model: str) -> None:
    forward = run(model, (0.5, 0.0, 0.2), ALPHAS, seed=3)
    backward = run(model, (-0.5, 0.0, 0.2), ALPHAS, seed=3)  # same noise draws
    np.testing.assert_allclose(backward[:, :2] - POSE0[:2], -(forward[:, :2] - POSE0[:2]), atol=1e-5)
    np.testing.assert_allclose(wrap(backward[:, 2] - forward[:, 2]), 0.0, atol=1e-5)
    assert forward[:, 0].std() > 0.01  # there is noise to be symmetric about


# --------------------------------------------------------------------------- ghost prior

GHOST_MAP = tiny_maps.box_room(origin=(1.5, -2.0, 0.3))
GHOST_FIELDS = jax.device_put(build_fields(GHOST_MAP)[0])
GHOST_OF = oracle_fields(GHOST_MAP)
EPS_G = 3.0
prior_at = jax.jit(jax.vmap(log_ghost_prior_at, in_axes=(None, 0, 0, None)))
prior_path = jax.jit(jax.vmap(log_ghost_prior_path, in_axes=(None, 0, 0, None, None)), static_argnums=4)
CELLS = [(r, c) for r in range(GHOST_MAP.height) for c in range(GHOST_MAP.width)]
CENTRES = np.array([cell_centre_world(GHOST_MAP, r, c) for r, c in CELLS])
OFF_MAP = np.array([[-20.0, 3.0], [50.0, 50.0], [1.4, -2.1], [1e4, -1e4]])


def _prior(xy: np.ndarray, eps: float) -> np.ndarray:
    return np.asarray(
        prior_at(
            GHOST_FIELDS,
            jnp.asarray(xy[:, 0], jnp.float32),
            jnp.asarray(xy[:, 1], jnp.float32),
            jnp.float32(eps),
        )
    )


def test_ghost_prior_matches_formula_on_every_cell() -> None:
    got = _prior(CENTRES, EPS_G)
    expected = np.array([log_ghost_prior(GHOST_MAP, GHOST_OF, x, y, EPS_G) for x, y in CENTRES])
    np.testing.assert_allclose(got, expected, rtol=1e-5, atol=1e-6)
    passable = np.array([GHOST_OF.passable[r, c] for r, c in CELLS])
    assert np.all(got[passable] == 0.0)  # free and door cells
    assert np.all(got[~passable] < 0.0)  # every occupied cell pays
    # chosen points: a wall cell beside the door (0.1 m from it), a far corner
    door_row, door_col = 0, 20
    beside = CELLS.index((door_row, door_col - 1))
    assert got[beside] == pytest.approx(-EPS_G * 0.1, rel=1e-5)
    corner = CELLS.index((GHOST_MAP.height - 1, 0))
    d = math.hypot(GHOST_MAP.height - 1, door_col) * GHOST_MAP.resolution
    assert got[corner] == pytest.approx(-EPS_G * d, rel=1e-5)
    # off the map: at least as bad as the worst cell on it
    assert np.all(_prior(OFF_MAP, EPS_G) <= got.min())


def test_zero_ghost_factor_is_a_no_op() -> None:
    xy = np.concatenate([CENTRES, OFF_MAP])
    out = _prior(xy, 0.0)
    assert not np.any(np.isnan(out))
    assert np.all(out == 0.0)
    starts, ends = _segments()
    path = np.asarray(prior_path(GHOST_FIELDS, starts, ends, jnp.float32(0.0), 8))
    assert np.all(path == 0.0)


def _segments() -> tuple[Array, Array]:
    """Motions: across the thin inner wall (col 30), inside free space, into a wall, off the map."""
    a = cell_centre_world(GHOST_MAP, 30, 29)
    b = cell_centre_world(GHOST_MAP, 30, 31)  # 0.2 m away, beyond the 1-cell wall stub
    c = cell_centre_world(GHOST_MAP, 10, 10)
    d = cell_centre_world(GHOST_MAP, 12, 13)
    e = cell_centre_world(GHOST_MAP, 20, 59)  # the right wall
    f = cell_centre_world(GHOST_MAP, 20, 57)
    g = (-20.0, 3.0)
    starts = jnp.asarray([[*a, 0.0], [*c, 0.0], [*f, 0.0], [*c, 0.0]], jnp.float32)
    ends = jnp.asarray([[*b, 0.0], [*d, 0.0], [*e, 0.0], [*g, 0.0]], jnp.float32)
    return starts, ends


def test_path_prior_catches_a_step_across_a_thin_wall() -> None:
    starts, ends = _segments()
    path = np.asarray(prior_path(GHOST_FIELDS, starts, ends, jnp.float32(EPS_G), 8))
    end_only = _prior(np.asarray(ends[:, :2]), EPS_G)
    wall_cost = -EPS_G * float(GHOST_OF.door_dist[30, 30])
    # across the wall stub: both ends free, so the endpoint prior is blind to it
    assert end_only[0] == 0.0
    assert path[0] == pytest.approx(wall_cost, rel=1e-5)
    # a step within free space costs nothing either way
    assert path[1] == 0.0 and end_only[1] == 0.0
    # ending in a wall: the path is at least as bad as its endpoint
    assert end_only[2] < 0.0
    assert path[2] <= end_only[2]
    assert path[3] < wall_cost  # off the map


def test_long_steps_need_the_samples_the_warning_asks_for() -> None:
    """A 1.5 m step across the 1-cell (0.1 m) wall stub, started at 20 phases of a cell:
    8 samples (0.21 m apart) let some steps through unpenalised; the count that
    ``Localiser.frames``'s warning asks for (ceil(1.5 / 0.1) + 1 = 16) catches every one."""
    import warnings

    from sedar_jax.api import Localiser

    x0, y = cell_centre_world(GHOST_MAP, 30, 22)
    phase = np.linspace(0.0, 0.1, 20, endpoint=False)
    starts, ends = np.zeros((20, 3), np.float32), np.zeros((20, 3), np.float32)
    # the map is rotated by its origin's yaw: step along the map's column axis
    yaw = GHOST_MAP.origin[2]
    along = np.array([math.cos(yaw), math.sin(yaw)])
    for i, p in enumerate(phase):
        starts[i, :2] = np.array([x0, y]) + p * along
        ends[i, :2] = starts[i, :2] + 1.5 * along
    crossed = {n: np.asarray(prior_path(GHOST_FIELDS, starts, ends, jnp.float32(EPS_G), n)) for n in (8, 16)}
    assert np.any(crossed[8] == 0.0) and np.all(crossed[8] <= 0.0)
    assert np.all(crossed[16] < 0.0)

    from sedar_jax.config import Settings

    loc = Localiser(GHOST_MAP, "rays", np.zeros(1, np.float32), 4.0, Settings(update_min_d=0.6))
    odom = np.zeros((4, 3))
    odom[:, 0] = [0.0, 0.9, 1.8, 5.0]  # 0.9 m a frame + the 0.6 m gate: 1.5 m (then a glitch)
    label, rng = np.ones((4, 1), np.uint8), np.full((4, 1), np.nan, np.float32)
    with pytest.warns(UserWarning, match="set ghost_path_samples >= 16"):
        loc.frames(odom, label, rng)  # the 3.2 m glitch is dropped by the filter, not counted
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        loc.frames(odom[:3] / 4, label[:3], rng[:3])  # 0.825 m / 7 = 11.8 cm < 1.5 x 10 cm: no warning
