"""Ray methods against the exact DDA oracle.

ray_method="directional": the directional clearance table is a true lower bound, and
the march on it finds the exact DDA oracle's stopping cell as the isotropic march does
(>= 99.9 % of hits, disagreements only where a ray grazes a corner).

ray_method="lut": the first-hit table is exact on the rays it stores and near the
exact hit on any other ray."""

from __future__ import annotations

import math
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import tiny_maps
from oracle import dda, oracle_fields

from sedar_jax.fields import DIR_SCALE, DIR_STOP, build_fields, directional_clearance
from sedar_jax.pf.ray_lut import bin_centres, build_first_hit_table, lookup_particle_rays, lookup_rays
from sedar_jax.pf.raycast import cast_rays, default_stages

NUM_RAYS = 4000
CORNER_GAP = 2e-3
MAPS = {
    "box_room": partial(tiny_maps.box_room, origin=(1.5, -2.0, 0.3)),
    "corridor_with_rooms": tiny_maps.corridor_with_rooms,
}


def _rays(stop: np.ndarray, seed: int) -> tuple[np.ndarray, ...]:
    rng = np.random.default_rng(seed)
    height = stop.shape[0]
    rows, cols = np.nonzero(~stop)
    pick = rng.integers(0, len(rows), NUM_RAYS)
    u0 = (cols[pick] + rng.uniform(0, 1, NUM_RAYS)).astype(np.float32)
    v0 = (height - 1 - rows[pick] + rng.uniform(0, 1, NUM_RAYS)).astype(np.float32)
    angle = rng.uniform(-math.pi, math.pi, NUM_RAYS)
    return u0, v0, np.cos(angle).astype(np.float32), np.sin(angle).astype(np.float32), angle


@pytest.mark.parametrize("name", sorted(MAPS))
def test_table_is_a_lower_bound_of_the_free_distance(name: str) -> None:
    semantic_map = MAPS[name]()
    stop = oracle_fields(semantic_map).stop
    num_bins = 16
    table = directional_clearance(stop, num_bins, reach=24.0)
    assert table.shape == (*stop.shape, num_bins)
    assert np.all(table[stop] == DIR_STOP) and np.all(table[~stop] < DIR_STOP)
    u0, v0, du, dv, angle = _rays(stop, 0)
    height = stop.shape[0]
    bins = np.clip(np.floor((angle + math.pi) * num_bins / (2 * math.pi)).astype(int), 0, num_bins - 1)
    rows = height - 1 - np.floor(v0).astype(int)
    cols = np.floor(u0).astype(int)
    bound = table[rows, cols, bins] / DIR_SCALE
    exact = np.array(
        [
            dda(stop, float(a), float(b), float(c), float(d), 1e9)
            for a, b, c, d in zip(u0, v0, du, dv, strict=True)
        ]
    )
    dist = np.array([r.distance if r.kind == "hit" else np.inf for r in exact])
    assert np.all(bound <= dist + 1e-6), np.nonzero(bound > dist + 1e-6)[0][:10]
    # and it is worth having: well above the isotropic clearance on average
    fields, _ = build_fields(semantic_map)
    iso = fields.ray_dist[rows, cols]
    assert bound.mean() > 1.5 * iso.mean()


@pytest.mark.parametrize("name", sorted(MAPS))
def test_directional_march_hits_the_oracle_cell(name: str) -> None:
    semantic_map = MAPS[name]()
    fields_np, _ = build_fields(semantic_map, ray_bins=32)
    fields = jax.device_put(fields_np)
    stop = oracle_fields(semantic_map).stop
    u0, v0, du, dv, _ = _rays(stop, 1)
    max_cells = 10.0 / float(semantic_map.resolution)
    cast = jax.jit(cast_rays, static_argnums=6)
    width = stop.shape[1]
    out = {}
    for method, table in (("march", None), ("directional", fields.ray_dir)):
        hits = cast(
            fields,
            jnp.asarray(u0),
            jnp.asarray(v0),
            jnp.asarray(du),
            jnp.asarray(dv),
            jnp.float32(max_cells),
            default_stages(64, method),
            table,
        )
        out[method] = (
            np.asarray(hits.hit),
            np.asarray(hits.flat_index),
            np.asarray(hits.distance),
            int(hits.num_unfinished),
        )
    ref = [
        dda(stop, float(a), float(b), float(c), float(d), max_cells)
        for a, b, c, d in zip(u0, v0, du, dv, strict=True)
    ]
    kind = np.array([r.kind for r in ref])
    cell = np.array([r.row * width + r.col for r in ref])
    gap = np.array([r.min_tie_gap for r in ref])
    hit, flat, t, unfinished = out["directional"]
    is_hit = kind == "hit"
    same = is_hit & hit & (flat == cell)
    assert is_hit.sum() > 1000
    assert same.sum() / is_hit.sum() >= 0.999
    assert np.all(gap[is_hit & ~same] < CORNER_GAP)
    assert not np.any(hit[~is_hit] & (gap[~is_hit] >= CORNER_GAP))
    np.testing.assert_allclose(
        t[same], np.array([r.distance for r in ref])[same], atol=2e-3 + 1e-5 * max_cells
    )
    # the same answers as the isotropic march, with fewer unfinished rays
    hit_m, flat_m, _, unfinished_m = out["march"]
    agree = (hit == hit_m) & (~hit | (flat == flat_m))
    assert agree.mean() >= 0.999
    assert unfinished <= unfinished_m


# ray_method="lut": the first-hit table is exact for the rays it stores (cell centre,
# bin centre) and an approximation for any other ray.


def _lut_for(name: str, num_bins: int) -> tuple:
    semantic_map = MAPS[name]()
    fields_np, _ = build_fields(semantic_map)
    fields = jax.device_put(fields_np)
    table, unfinished = build_first_hit_table(fields, num_bins, chunk=1 << 14)
    return semantic_map, fields, table, unfinished


def _oracle_cells(stop: np.ndarray, u0, v0, du, dv, max_cells: float) -> tuple[np.ndarray, ...]:
    width = stop.shape[1]
    ref = [
        dda(stop, float(a), float(b), float(c), float(d), max_cells)
        for a, b, c, d in zip(u0, v0, du, dv, strict=True)
    ]
    kind = np.array([r.kind for r in ref])
    cell = np.array([r.row * width + r.col for r in ref])
    gap = np.array([r.min_tie_gap for r in ref])
    return kind == "hit", cell, gap


@pytest.mark.parametrize("name", sorted(MAPS))
def test_lut_is_exact_on_the_rays_it_stores(name: str) -> None:
    num_bins = 32
    semantic_map, _, table, unfinished = _lut_for(name, num_bins)
    stop = oracle_fields(semantic_map).stop
    height, width = stop.shape
    assert table.shape == (height, width, num_bins) and table.dtype == np.uint16
    assert unfinished == 0
    rng = np.random.default_rng(2)
    rows, cols = np.nonzero(~stop)
    pick = rng.integers(0, len(rows), NUM_RAYS)
    b = rng.integers(0, num_bins, NUM_RAYS)
    angle = bin_centres(num_bins)[b]
    u0 = (cols[pick] + 0.5).astype(np.float32)
    v0 = (height - 1 - rows[pick] + 0.5).astype(np.float32)
    max_cells = 1e6
    flat, hit, _ = jax.jit(lookup_rays)(jnp.asarray(table), jnp.asarray(u0), jnp.asarray(v0),
                                     jnp.asarray(angle, jnp.float32), jnp.float32(max_cells))  # fmt: skip
    flat, hit = np.asarray(flat), np.asarray(hit)
    du, dv = np.cos(angle).astype(np.float32), np.sin(angle).astype(np.float32)
    is_hit, cell, gap = _oracle_cells(stop, u0, v0, du, dv, max_cells=max_cells)
    assert is_hit.sum() > 1000
    same = is_hit & hit & (flat == cell)
    assert same.sum() / is_hit.sum() >= 0.999
    assert np.all(gap[is_hit & ~same] < CORNER_GAP)
    # every decoded hit lies on a stopping cell; leaving the map is a miss
    assert np.all(stop.reshape(-1)[flat[hit]])
    assert not np.any(hit[~is_hit] & (gap[~is_hit] >= CORNER_GAP))


@pytest.mark.parametrize("name", sorted(MAPS))
def test_lut_approximates_any_ray(name: str) -> None:
    """Origins rounded to the cell centre (<= 0.71 cells) and headings to the bin centre
    (<= half a bin): hits land near the exact ones, mostly on the same class."""
    num_bins = 128
    semantic_map, _, table, _ = _lut_for(name, num_bins)
    stop = oracle_fields(semantic_map).stop
    width = stop.shape[1]
    u0, v0, du, dv, angle = _rays(stop, 3)
    max_cells = 10.0 / float(semantic_map.resolution)
    flat, hit, _ = jax.jit(lookup_rays)(jnp.asarray(table), jnp.asarray(u0), jnp.asarray(v0),
                                     jnp.asarray(angle, jnp.float32), jnp.float32(max_cells))  # fmt: skip
    flat, hit = np.asarray(flat), np.asarray(hit)
    is_hit, cell, _ = _oracle_cells(stop, u0, v0, du, dv, max_cells=max_cells)
    both = is_hit & hit
    assert both.sum() >= 0.97 * is_hit.sum()
    apart = np.maximum(np.abs(flat // width - cell // width), np.abs(flat % width - cell % width))
    labels = semantic_map.labels.reshape(-1)
    assert np.mean(apart[both] <= 2) >= 0.95, np.bincount(np.minimum(apart[both], 9))
    assert np.mean(labels[flat[both]] == labels[cell[both]]) >= 0.9


@pytest.mark.parametrize("name", sorted(MAPS))
def test_lut_per_particle_lookup_equals_the_per_ray_one(name: str) -> None:
    """The filter's lookup (origin cell once per particle, K bearings) gives exactly the
    per-ray lookup's answers, origins off the map and short range caps included."""
    semantic_map, _, table, _ = _lut_for(name, 128)
    stop = oracle_fields(semantic_map).stop
    u0, v0, _, _, heading = _rays(stop, 5)
    u0[:40] = -3.0  # off the map: never a hit
    bearing = np.linspace(-1.0, 1.0, 24)
    angle = (heading[:, None] + bearing[None, :]).astype(np.float32)
    for max_cells in (5.0, 1e9):
        per_ray = jax.jit(lookup_rays)(
            jnp.asarray(table),
            jnp.asarray(np.broadcast_to(u0[:, None], angle.shape)),
            jnp.asarray(np.broadcast_to(v0[:, None], angle.shape)),
            jnp.asarray(angle),
            jnp.float32(max_cells),
        )
        per_particle = jax.jit(lookup_particle_rays)(
            jnp.asarray(table),
            jnp.asarray(u0),
            jnp.asarray(v0),
            jnp.asarray(heading, jnp.float32),
            jnp.asarray(bearing, jnp.float32),
            jnp.float32(max_cells),
        )
        hit = np.asarray(per_ray[1])
        assert hit.any() and not hit[:40].any()
        np.testing.assert_array_equal(np.asarray(per_particle[1]), hit)
        np.testing.assert_array_equal(np.asarray(per_particle[0])[hit], np.asarray(per_ray[0])[hit])


def test_a_table_too_large_falls_back_to_the_exact_method(monkeypatch: pytest.MonkeyPatch) -> None:
    import sedar_jax.api as api
    from sedar_jax.config import Settings

    semantic_map = MAPS["box_room"]()
    bearing = np.linspace(-0.5, 0.5, 8).astype(np.float32)
    small = api.Localiser(semantic_map, "rays", bearing, 4.0, Settings(ray_method="lut"))
    assert small.config.ray_method == "lut" and small.fields.ray_lut is not None
    monkeypatch.setattr(api, "LUT_MAX_MB", 1e-3)
    with pytest.warns(UserWarning, match="directional"):
        big = api.Localiser(semantic_map, "rays", bearing, 4.0, Settings(ray_method="lut"))
    assert big.config.ray_method == "directional" and big.fields.ray_lut is None
    assert big.fields.ray_dir is not None


def test_first_hit_tables_are_kept_on_disk(tmp_path, monkeypatch: pytest.MonkeyPatch) -> None:
    """A table built once is loaded from the disk cache by the next process (here: an
    empty in-process cache); a corrupt file is rebuilt and replaced; "off" writes
    nothing; an unwritable cache only warns."""
    from sedar_jax.pf import ray_lut

    fields = jax.device_put(build_fields(tiny_maps.box_room())[0])
    monkeypatch.setenv("SEDAR_JAX_TABLE_CACHE", str(tmp_path / "tables"))
    monkeypatch.setattr(ray_lut, "_CACHE", {})
    built = ray_lut.first_hit_table(fields, 16)
    (stored,) = (tmp_path / "tables").iterdir()
    np.testing.assert_array_equal(np.load(stored), built)

    def no_build(*args: object, **kwargs: object) -> None:
        raise AssertionError("the table should have come from the disk cache")

    monkeypatch.setattr(ray_lut, "_CACHE", {})
    real_build = ray_lut.build_first_hit_table
    monkeypatch.setattr(ray_lut, "build_first_hit_table", no_build)
    np.testing.assert_array_equal(ray_lut.first_hit_table(fields, 16), built)

    stored.write_bytes(b"not an npy file")
    monkeypatch.setattr(ray_lut, "_CACHE", {})
    monkeypatch.setattr(ray_lut, "build_first_hit_table", real_build)
    np.testing.assert_array_equal(ray_lut.first_hit_table(fields, 16), built)
    np.testing.assert_array_equal(np.load(stored), built)

    monkeypatch.setenv("SEDAR_JAX_TABLE_CACHE", "off")
    monkeypatch.setattr(ray_lut, "_CACHE", {})
    assert ray_lut.table_cache_dir() is None
    np.testing.assert_array_equal(ray_lut.first_hit_table(fields, 8), real_build(fields, 8)[0])
    assert [p.name for p in (tmp_path / "tables").iterdir()] == [stored.name]

    blocker = tmp_path / "a_file"
    blocker.write_text("")
    monkeypatch.setenv("SEDAR_JAX_TABLE_CACHE", str(blocker / "tables"))
    monkeypatch.setattr(ray_lut, "_CACHE", {})
    with pytest.warns(UserWarning, match="cannot cache the first-hit table"):
        np.testing.assert_array_equal(ray_lut.first_hit_table(fields, 16), built)
