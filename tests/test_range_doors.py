"""``range_doors``: range terms that end on a shut door's leaf (sedar_jax.pf.sensors.beam_tables)."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import tiny_maps
from oracle import cell_centre_world

from sedar_jax.config import FilterConfig, Settings, make_params, settings_from_mapping
from sedar_jax.errors import InputError
from sedar_jax.fields import build_fields
from sedar_jax.pf.sensors import beam_tables, log_likelihoods, make_scan

ROOM = tiny_maps.box_room()  # door cells: row 0, columns 20-27; walls beside them
CAMERA_ROW = 10  # 1.0 m below the door's row


def _score(mode: str, range_doors: str, camera_col: int, label: int) -> float:
    """Log likelihood of one beam straight up (+y) with a 1.0 m range, which ends in
    row 0: on the door's leaf from column 20-27, on the wall beside it otherwise."""
    fields, report = build_fields(ROOM)
    fields = jax.device_put(fields)
    params = jax.device_put(make_params(Settings(), report.class_names, 4.0, None))
    config = FilterConfig(mode=mode, capacity=1, min_particles=1, range_doors=range_doors)
    x, y = cell_centre_world(ROOM, CAMERA_ROW, camera_col)
    pose = jnp.asarray([[x, y, math.pi / 2]], jnp.float32)
    scan = make_scan(jnp.zeros(1), jnp.asarray([label]), jnp.asarray([1.0]), np.arange(1))
    tables = beam_tables(fields, params, config)
    return float(log_likelihoods(fields, params, pose, scan, config, tables).log_lik[0])


def test_a_range_labelled_door_that_ends_on_the_leaf_beats_one_that_ends_on_the_wall_beside_it() -> None:
    """The robot faces a shut door and sees it ("door", range to the leaf). The map draws
    the doorway free, so with ``free`` the range term finds no obstacle at the leaf
    (0.4 m from the jamb) and a wrong pose 0.7 m to the side, whose range ends on the
    wall, scores higher. ``labelled`` counts door cells as obstacles for door beams:
    the true pose wins."""
    truth, beside = 24, 17
    door = tiny_maps.DOOR
    free_truth, free_beside = (
        _score("range-combined", "free", truth, door),
        _score("range-combined", "free", beside, door),
    )
    lab_truth, lab_beside = (
        _score("range-combined", "labelled", truth, door),
        _score("range-combined", "labelled", beside, door),
    )
    assert free_beside > free_truth + 0.1
    assert lab_truth > lab_beside + 0.01
    assert lab_truth > free_truth + 0.1
    # The beam beside the door ends on a wall: no door cell there, the same score.
    np.testing.assert_allclose(lab_beside, free_beside, rtol=1e-6)
    np.testing.assert_allclose(lab_truth, _score("range-combined", "shut", truth, door), rtol=1e-6)


def test_only_door_beams_change_under_labelled_and_every_beam_under_shut() -> None:
    wall = tiny_maps.WALL
    truth = 24
    free_wall = _score("range-combined", "free", truth, wall)
    np.testing.assert_allclose(_score("range-combined", "labelled", truth, wall), free_wall, rtol=1e-6)
    assert _score("range-combined", "shut", truth, wall) > free_wall + 0.1
    # amcl has no labels: "labelled" is its model as drawn (the baseline is unchanged).
    amcl_free = _score("amcl", "free", truth, tiny_maps.DOOR)
    np.testing.assert_allclose(_score("amcl", "labelled", truth, tiny_maps.DOOR), amcl_free, rtol=1e-6)
    assert _score("amcl", "shut", truth, tiny_maps.DOOR) > amcl_free + 1.0
    # range-label has no range term to change.
    np.testing.assert_allclose(
        _score("range-label", "shut", truth, tiny_maps.DOOR),
        _score("range-label", "free", truth, tiny_maps.DOOR),
        rtol=1e-6,
    )


def test_labelled_tables_follow_the_formula() -> None:
    """The door layer: w_occ * mixture(min(occupancy, door) distance) + w_lbl * p_label;
    the other layers as drawn (checked cell by cell against NumPy)."""
    fields, report = build_fields(ROOM)
    settings = Settings()
    params = make_params(settings, report.class_names, 4.0, None)
    tables = {
        name: np.asarray(
            beam_tables(fields, params, FilterConfig(mode="range-combined", range_doors=name)).score
        )
        for name in ("free", "labelled")
    }
    door = report.class_names.index("door")

    def mixture(distance: np.ndarray) -> np.ndarray:
        d = np.minimum(distance, settings.laser_likelihood_max_dist).reshape(-1)
        gauss = np.exp(-d * d / (2 * settings.sigma_hit**2))
        return settings.z_hit * gauss + settings.z_rand / 4.0

    shift = settings.w_occ * (
        mixture(np.minimum(fields.occ_dist, fields.door_dist)) - mixture(fields.occ_dist)
    )
    expected_door = np.log(np.exp(tables["free"][door]) + shift)
    np.testing.assert_allclose(tables["labelled"][door], expected_door, rtol=1e-5, atol=1e-6)
    others = [i for i in range(tables["free"].shape[0]) if i != door]
    np.testing.assert_array_equal(tables["labelled"][others], tables["free"][others])
    assert np.any(shift > 0.1)  # the door cells changed


def test_range_doors_setting_is_validated_and_defaults_to_labelled() -> None:
    assert Settings().range_doors == "labelled"
    with pytest.raises(InputError, match="range_doors"):
        settings_from_mapping({"range_doors": "ajar"}, "cfg.yaml")
    with pytest.raises(ValueError, match="range_doors"):
        FilterConfig(range_doors="ajar")
