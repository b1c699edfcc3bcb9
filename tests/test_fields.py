"""Likelihood fields and map geometry against the brute-force oracle (tests/oracle.py)."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import tiny_maps
from oracle import FAR, cell_centre_world, oracle_fields, world_to_cell

from sedar_jax.config import Settings, make_params
from sedar_jax.fields import MapFields, build_fields
from sedar_jax.io.maps import FREE, SemanticMap
from sedar_jax.pf import geometry
from sedar_jax.pf.motion import log_ghost_prior_at
from sedar_jax.pf.sensors import label_sigmas

MAPS = {
    "box_room": lambda: tiny_maps.box_room(origin=(1.5, -2.0, 0.3)),
    "open_room": lambda: tiny_maps.open_room(origin=(-3.0, 0.7, -2.2)),
    "no_door_room": tiny_maps.no_door_room,
    "corridor_with_rooms": lambda: tiny_maps.corridor_with_rooms(num_rooms=3),
}


@pytest.fixture(scope="module", params=sorted(MAPS))
def built(request: pytest.FixtureRequest) -> tuple[SemanticMap, MapFields, object]:
    """(map, engine fields, oracle fields) for each tiny map."""
    semantic_map = MAPS[request.param]()
    fields, _ = build_fields(semantic_map)
    return semantic_map, fields, oracle_fields(semantic_map)


def test_distance_fields_match_brute_force(built: tuple) -> None:
    semantic_map, fields, of = built
    assert fields.occ_dist.shape == semantic_map.labels.shape
    np.testing.assert_allclose(fields.occ_dist, of.occ_dist, rtol=1e-6, atol=1e-5)
    np.testing.assert_allclose(fields.door_dist, of.door_dist, rtol=1e-6, atol=1e-5)
    np.testing.assert_allclose(fields.ray_dist, of.ray_dist, rtol=1e-6, atol=1e-5)
    np.testing.assert_array_equal(fields.passable, of.passable)
    assert fields.label_dist.shape == (len(semantic_map.classes), *semantic_map.labels.shape)
    for slot, cid in enumerate(semantic_map.classes):
        np.testing.assert_allclose(
            fields.label_dist[slot], of.label_dist[cid], rtol=1e-6, atol=1e-5, err_msg=f"class {cid}"
        )
    # distances are between cell centres, in metres: 0 on the target, one cell to a neighbour
    assert float(fields.resolution) == pytest.approx(semantic_map.resolution)
    np.testing.assert_allclose(fields.origin, semantic_map.origin, atol=1e-6)


def test_label_priors_sigmas_and_slots(built: tuple) -> None:
    semantic_map, fields, of = built
    total = sum(of.counts.values())
    for slot, cid in enumerate(semantic_map.classes):
        assert bool(fields.label_present[slot]) == (of.counts[cid] > 0)
        assert float(fields.label_prior[slot]) == pytest.approx(of.counts[cid] / total, rel=1e-6)
        assert int(fields.slot_of_id[cid]) == slot
    assert int(fields.slot_of_id[0]) == -1
    unnamed = [i for i in range(256) if i not in semantic_map.classes]
    assert np.all(fields.slot_of_id[unnamed] == -1)
    assert np.sum(fields.label_prior) == pytest.approx(1.0, rel=1e-6)

    names = tuple(semantic_map.classes.values())
    sigma_hit = 0.17
    params = make_params(Settings(sigma_hit=sigma_hit), names, range_max=5.0)
    sigmas = np.asarray(label_sigmas(jax.device_put(fields), jax.device_put(params)))
    for slot, cid in enumerate(semantic_map.classes):
        if of.counts[cid] > 0:
            expected = sigma_hit / math.sqrt(of.counts[cid] / total)
            assert sigmas[slot] == pytest.approx(expected, rel=1e-5)
    # an override replaces the derived sigma of that class only
    override = make_params(Settings(sigma_hit=sigma_hit, sigma_label={"wall": 0.9}), names, range_max=5.0)
    sigmas2 = np.asarray(label_sigmas(jax.device_put(fields), jax.device_put(override)))
    wall_slot = names.index("wall")
    assert sigmas2[wall_slot] == pytest.approx(0.9)
    others = [s for s in range(len(names)) if s != wall_slot]
    np.testing.assert_array_equal(sigmas2[others], sigmas[others])


def test_free_cells_are_free(built: tuple) -> None:
    semantic_map, fields, _ = built
    rows, cols = fields.free_cells[:, 0], fields.free_cells[:, 1]
    assert len(rows) > 0
    assert np.all(semantic_map.occupancy[rows, cols] == FREE)


def test_class_without_cells_is_absent() -> None:
    semantic_map = tiny_maps.open_room()
    fields, report = build_fields(semantic_map)
    slot = int(fields.slot_of_id[tiny_maps.PILLAR])
    assert slot >= 0
    assert not bool(fields.label_present[slot])
    assert float(fields.label_prior[slot]) == 0.0
    assert np.all(fields.label_dist[slot] >= 1e5)
    assert report.cell_counts[slot] == 0


def test_map_without_doors_has_finite_door_field_and_no_nan_prior() -> None:
    semantic_map = tiny_maps.no_door_room()
    fields, _ = build_fields(semantic_map)
    door_slot = int(fields.slot_of_id[tiny_maps.DOOR])
    assert not bool(fields.label_present[door_slot])
    assert np.all(np.isfinite(fields.door_dist))
    assert np.all(fields.door_dist == FAR)
    # ghost prior over every cell centre (and points off the map) is exactly 0 with eps_g = 0
    cells = [(r, c) for r in range(semantic_map.height) for c in range(semantic_map.width)]
    xy = np.array([cell_centre_world(semantic_map, r, c) for r, c in cells])
    xy = np.concatenate([xy, [[-50.0, 30.0], [1e4, -1e4]]])
    prior = jax.jit(jax.vmap(log_ghost_prior_at, in_axes=(None, 0, 0, None)))
    dev = jax.device_put(fields)
    out0 = np.asarray(
        prior(dev, jnp.asarray(xy[:, 0], jnp.float32), jnp.asarray(xy[:, 1], jnp.float32), jnp.float32(0.0))
    )
    assert not np.any(np.isnan(out0))
    assert np.all(out0 == 0.0)
    out3 = np.asarray(
        prior(dev, jnp.asarray(xy[:, 0], jnp.float32), jnp.asarray(xy[:, 1], jnp.float32), jnp.float32(3.0))
    )
    assert np.all(np.isfinite(out3))
    assert np.all(out3 <= 0.0)


def test_world_to_cell_hand_example() -> None:
    # origin yawed by +90 deg: the map's u axis points along world +y, v along world -x
    semantic_map = tiny_maps.box_room(height=40, width=60, resolution=0.1, origin=(1.0, 2.0, math.pi / 2))
    assert world_to_cell(semantic_map, 0.95, 2.05) == (39, 0, True)  # lower-left cell
    assert world_to_cell(semantic_map, 1.0 - 3.95, 2.0 + 5.95) == (0, 59, True)  # upper-right
    assert world_to_cell(semantic_map, 1.05, 2.05)[2] is False  # v < 0: below the map


def test_world_to_cell_matches_map_server_and_engine() -> None:
    semantic_map = tiny_maps.open_room(origin=(-3.0, 0.7, -2.2))
    fields, _ = build_fields(semantic_map)
    rng = np.random.default_rng(3)
    # points around the map's extent, in world coordinates
    uv = rng.uniform(-0.5, 1.2, size=(2000, 2)) * np.array(semantic_map.size_m)
    ox, oy, yaw = semantic_map.origin
    x = ox + math.cos(yaw) * uv[:, 0] - math.sin(yaw) * uv[:, 1]
    y = oy + math.sin(yaw) * uv[:, 0] + math.cos(yaw) * uv[:, 1]
    expected = np.array([world_to_cell(semantic_map, a, b) for a, b in zip(x, y, strict=True)])
    row_ms, col_ms = semantic_map.world_to_pixel(x, y)
    np.testing.assert_array_equal(row_ms, expected[:, 0])
    np.testing.assert_array_equal(col_ms, expected[:, 1])
    row, col, inside = jax.jit(geometry.world_to_cell)(
        jax.device_put(fields), jnp.asarray(x, jnp.float32), jnp.asarray(y, jnp.float32)
    )
    # float32 may flip a cell for points within ~1e-5 cells of a boundary: require 99.5 %
    same = (np.asarray(row) == expected[:, 0]) & (np.asarray(col) == expected[:, 1])
    assert same.mean() >= 0.995
    np.testing.assert_array_equal(np.asarray(inside)[same], expected[same, 2].astype(bool))
    assert 0.2 < expected[:, 2].mean() < 0.8  # both inside and outside points were tested
