"""Pose algebra helpers: the vectorisable sin/cos and angle wrap, and the framed beam-table index."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import tiny_maps

from sedar_jax.config import Settings, make_config, make_params
from sedar_jax.fields import build_fields
from sedar_jax.pf.geometry import map_frame_to_cell, sincos, wrap_angle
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


def test_wrap_angle_lands_in_half_open_interval_and_keeps_the_direction() -> None:
    rng = np.random.default_rng(1)
    pi32 = np.float32(np.pi)
    edges = [pi32, -pi32, np.nextafter(pi32, 0), np.nextafter(-pi32, 0), 3 * pi32, -3 * pi32, 0.0, -0.0]
    near_edges = [
        np.nextafter(np.float32(k * np.pi), np.float32(side * np.inf))
        for k in (-5, -3, -1, 1, 3, 5)
        for side in (-1, 1)
    ]
    angle = np.concatenate([rng.uniform(-50, 50, 100_000), edges, near_edges]).astype(np.float32)
    wrapped = np.asarray(jax.jit(wrap_angle)(jnp.asarray(angle)), np.float64)
    assert np.all(wrapped >= -np.float32(np.pi)) and np.all(wrapped < np.float32(np.pi))
    # the same direction: a whole number of turns away, up to float32 rounding
    turns = (angle.astype(np.float64) - wrapped) / (2 * np.pi)
    np.testing.assert_allclose(turns, np.round(turns), atol=1e-5)
    assert np.isnan(float(wrap_angle(jnp.float32(np.nan))))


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
