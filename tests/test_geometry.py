"""Pose algebra helpers: the vectorisable sin/cos and the framed beam-table index."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import tiny_maps

from sedar_jax.config import Settings, make_config, make_params
from sedar_jax.fields import build_fields
from sedar_jax.pf.geometry import map_frame_to_cell, sincos
from sedar_jax.pf.sensors import beam_tables, padded_cell_index


def test_sincos_matches_float64_trigonometry() -> None:
    rng = np.random.default_rng(0)
    quarter = np.pi / 4
    special = np.array([0.0, -0.0, quarter, -quarter, 2 * quarter, np.pi, -np.pi, 3 * np.pi, 1e-30])
    for limit in (4.0, 100.0, 1e5):
        angle = np.concatenate([rng.uniform(-limit, limit, 200_000), special]).astype(np.float32)
        s, c = jax.jit(sincos)(jnp.asarray(angle))
        exact = angle.astype(np.float64)
        assert np.max(np.abs(np.asarray(s, np.float64) - np.sin(exact))) < 1.2e-7, limit
        assert np.max(np.abs(np.asarray(c, np.float64) - np.cos(exact))) < 1.2e-7, limit
    # far outside the accurate range: still finite (inactive particle slots hold such
    # values and must not poison weighted sums with NaN); NaN in, NaN out
    s, c = sincos(jnp.asarray([1e30, -3e38, 3.4e38], jnp.float32))
    assert np.all(np.isfinite(np.asarray(s))) and np.all(np.isfinite(np.asarray(c)))
    s, c = sincos(jnp.asarray([np.nan, np.inf], jnp.float32))
    assert np.all(np.isnan(np.asarray(s))) and np.all(np.isnan(np.asarray(c)))


def test_padded_cell_index_reads_the_cell_or_the_outside_score() -> None:
    semantic_map = tiny_maps.box_room()
    fields, report = build_fields(semantic_map)
    fields = jax.device_put(fields)
    config = make_config(Settings(), "range-combined")
    params = jax.device_put(make_params(Settings(), report.class_names, 4.0))
    tables = beam_tables(fields, params, config)
    height, width = fields.occ_dist.shape
    rng = np.random.default_rng(1)
    # points on the map, just off each edge, far off, and on cell boundaries
    edges = np.arange(-2, width + 3)
    u = np.concatenate([rng.uniform(-3 * width, 4 * width, 4000), edges]).astype(np.float32)
    v = np.concatenate([rng.uniform(-3 * height, 4 * height, 4000), edges % (height + 4) - 2])
    v = v.astype(np.float32)
    flat = np.asarray(padded_cell_index(fields, jnp.asarray(u), jnp.asarray(v)))
    row, col, inside = (np.asarray(a) for a in map_frame_to_cell(fields, jnp.asarray(u), jnp.asarray(v)))
    assert inside.any() and (~inside).any()
    np.testing.assert_array_equal(flat[inside], (row[inside] + 1) * (width + 2) + col[inside] + 1)
    padded = np.asarray(tables.padded)
    score = np.asarray(tables.score)
    for layer in range(score.shape[0]):
        on_map = score[layer][row[inside] * width + col[inside]]
        np.testing.assert_array_equal(padded[layer][flat[inside]], on_map)
        np.testing.assert_array_equal(padded[layer][flat[~inside]], np.asarray(tables.outside)[layer])
