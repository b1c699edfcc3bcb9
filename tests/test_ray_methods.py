"""ray_method="directional": the directional clearance table is a true lower bound, and
the march on it finds the exact DDA oracle's stopping cell as the isotropic march does
(>= 99.9 % of hits, disagreements only where a ray grazes a corner)."""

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
