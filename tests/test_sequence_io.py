"""sequence.npz / groundtruth.tum reading, writing and validation (spec v1)."""

from __future__ import annotations

import warnings
import zipfile
from pathlib import Path

import numpy as np
import pytest

from sedar_jax.errors import InputError
from sedar_jax.io.maps import FREE, OCCUPIED, SemanticMap
from sedar_jax.io.sequence import Sequence, load_sequence, save_sequence
from sedar_jax.io.tum import write_tum

T, K = 6, 5


def tiny_map() -> SemanticMap:
    occupancy = np.full((20, 30), FREE, np.int8)
    labels = np.zeros((20, 30), np.uint8)
    occupancy[0, :] = occupancy[-1, :] = OCCUPIED
    labels[0, :] = labels[-1, :] = 1
    labels[0, 10:14] = 3
    return SemanticMap(
        occupancy=occupancy,
        labels=labels,
        classes={1: "wall", 2: "door", 3: "window"},
        resolution=0.1,
        origin=(-1.0, -2.0, 0.0),
    )


def valid_arrays() -> dict[str, np.ndarray]:
    rng = np.random.default_rng(0)
    rng_values = rng.uniform(0.5, 4.0, (T, K)).astype(np.float32)
    rng_values[0, 1] = np.nan
    return {
        "stamp": 1.7e9 + 0.123456 + 0.2 * np.arange(T),
        "odom": np.cumsum(rng.normal(0, 0.1, (T, 3)), axis=0),
        "bearing": np.linspace(0.5, -0.5, K).astype(np.float32),
        "label": rng.integers(0, 4, (T, K)).astype(np.uint8),
        "range": rng_values,
        "range_max": np.float32(4.5),
        "sensor_offset": np.array([0.1, 0.0, 0.0], np.float32),
    }


def make_sequence(groundtruth: bool = True) -> Sequence:
    a = valid_arrays()
    gt = np.column_stack([np.linspace(0, 1, T), np.linspace(0, 0.5, T), np.linspace(-3, 3, T)])
    return Sequence(
        stamp=a["stamp"],
        odom=a["odom"],
        bearing=a["bearing"],
        label=a["label"],
        range=a["range"],
        range_max=4.5,
        sensor_offset=a["sensor_offset"],
        map=tiny_map(),
        groundtruth=gt if groundtruth else None,
    )


def write_npz(directory: Path, arrays: dict[str, object]) -> None:
    np.savez(directory / "sequence.npz", **arrays)


def test_round_trip(tmp_path: Path) -> None:
    seq = make_sequence()
    save_sequence(seq, tmp_path)
    back = load_sequence(tmp_path)
    assert back.directory == tmp_path
    assert back.num_frames == T and back.num_columns == K
    for key in ("stamp", "odom", "bearing", "label", "range", "sensor_offset"):
        np.testing.assert_array_equal(getattr(back, key), getattr(seq, key), err_msg=key)
    assert back.range_max == pytest.approx(4.5)
    np.testing.assert_allclose(back.groundtruth[:, :2], seq.groundtruth[:, :2], atol=1e-8)
    dyaw = np.angle(np.exp(1j * (back.groundtruth[:, 2] - seq.groundtruth[:, 2])))
    np.testing.assert_allclose(dyaw, 0, atol=1e-8)
    np.testing.assert_array_equal(back.map.labels, seq.map.labels)
    np.testing.assert_array_equal(back.map.occupancy, seq.map.occupancy)
    assert back.map.classes == seq.map.classes


def test_written_dtypes_are_the_spec(tmp_path: Path) -> None:
    save_sequence(make_sequence(), tmp_path)
    with np.load(tmp_path / "sequence.npz") as npz:
        dtypes = {key: (npz[key].dtype, npz[key].shape) for key in npz.files}
    assert dtypes == {
        "stamp": (np.float64, (T,)),
        "odom": (np.float64, (T, 3)),
        "bearing": (np.float32, (K,)),
        "label": (np.uint8, (T, K)),
        "range": (np.float32, (T, K)),
        "range_max": (np.float32, ()),
        "sensor_offset": (np.float32, (3,)),
    }


def test_without_groundtruth_and_offset(tmp_path: Path) -> None:
    save_sequence(make_sequence(groundtruth=True), tmp_path)
    save_sequence(make_sequence(groundtruth=False), tmp_path)
    assert not (tmp_path / "groundtruth.tum").exists()  # the stale one is removed
    arrays = valid_arrays()
    del arrays["sensor_offset"]
    write_npz(tmp_path, arrays)
    seq = load_sequence(tmp_path)
    assert seq.groundtruth is None
    np.testing.assert_array_equal(seq.sensor_offset, np.zeros(3, np.float32))


def test_safe_casts_and_inf_ranges(tmp_path: Path) -> None:
    save_sequence(make_sequence(groundtruth=False), tmp_path)
    arrays = valid_arrays()
    arrays["odom"] = arrays["odom"].astype(np.float32)
    arrays["bearing"] = arrays["bearing"].astype(np.float64)
    arrays["label"] = arrays["label"].astype(np.int64)
    arrays["range"] = arrays["range"].astype(np.float64)
    arrays["range"][2, 3] = np.inf
    arrays["range_max"] = 4.5
    write_npz(tmp_path, arrays)
    seq = load_sequence(tmp_path)
    assert seq.odom.dtype == np.float64 and seq.bearing.dtype == np.float32
    assert seq.label.dtype == np.uint8 and seq.range.dtype == np.float32
    assert np.isnan(seq.range[2, 3]) and np.isnan(seq.range[0, 1])
    assert seq.has_range


def test_float32_odometry_far_from_its_origin_warns(tmp_path: Path) -> None:
    """float32 near the origin is fine (the cast above is silent); 50 km out it steps
    by 3.9 mm, and relative motion is read from position differences."""
    save_sequence(make_sequence(groundtruth=False), tmp_path)
    arrays = valid_arrays()
    arrays["odom"] = (arrays["odom"] + [50_000.0, -20_000.0, 0.0]).astype(np.float32)
    write_npz(tmp_path, arrays)
    with pytest.warns(UserWarning, match=r"odom: stored as float32, which resolves only 3\.91 mm") as caught:
        load_sequence(tmp_path)
    assert "sequence.npz" in str(caught[0].message) and "\n" not in str(caught[0].message)
    arrays["odom"] = valid_arrays()["odom"] + [50_000.0, -20_000.0, 0.0]
    write_npz(tmp_path, arrays)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        load_sequence(tmp_path)  # float64 that far out: no warning


def _set(key: str, value: object):
    def mutate(a: dict) -> None:
        a[key] = value

    return mutate


def _drop(key: str):
    def mutate(a: dict) -> None:
        del a[key]

    return mutate


def _poke(key: str, index: tuple, value: float):
    def mutate(a: dict) -> None:
        a[key] = np.array(a[key], copy=True)
        a[key][index] = value

    return mutate


BAD_CASES = {
    "missing stamp": ("stamp", _drop("stamp")),
    "missing odom": ("odom", _drop("odom")),
    "missing bearing": ("bearing", _drop("bearing")),
    "missing label": ("label", _drop("label")),
    "missing range": ("range", _drop("range")),
    "missing range_max": ("range_max", _drop("range_max")),
    "string stamp": ("stamp", _set("stamp", np.array([str(i) for i in range(T)]))),
    "bool odom": ("odom", _set("odom", np.zeros((T, 3), bool))),
    "complex bearing": ("bearing", _set("bearing", np.zeros(K, np.complex64))),
    "float label": ("label", _set("label", np.zeros((T, K), np.float32))),
    "label above 255": ("label", _set("label", np.full((T, K), 256, np.int64))),
    "negative label": ("label", _set("label", np.full((T, K), -1, np.int16))),
    "label not a class": ("label", _poke("label", (1, 1), 7)),
    "stamp 2-d": ("stamp", _set("stamp", np.zeros((T, 1)))),
    "odom wrong width": ("odom", _set("odom", np.zeros((T, 2)))),
    "odom wrong T": ("odom", _set("odom", np.zeros((T + 1, 3)))),
    "label wrong K": ("label", _set("label", np.zeros((T, K + 1), np.uint8))),
    "range wrong T": ("range", _set("range", np.zeros((T - 1, K), np.float32))),
    "range_max not scalar": ("range_max", _set("range_max", np.array([4.5, 4.5], np.float32))),
    "sensor_offset wrong shape": ("sensor_offset", _set("sensor_offset", np.zeros(2, np.float32))),
    "stamp repeats": ("stamp", _poke("stamp", 3, 1.7e9 + 0.123456 + 0.2 * 2)),
    "stamp NaN": ("stamp", _poke("stamp", 2, np.nan)),
    "odom inf": ("odom", _poke("odom", (2, 1), np.inf)),
    "bearing NaN": ("bearing", _poke("bearing", 0, np.nan)),
    "bearing in degrees": ("bearing", _set("bearing", np.linspace(29, -29, K).astype(np.float32))),
    "bearing past 2 pi": ("bearing", _poke("bearing", 0, 7.0)),
    "sensor_offset NaN": ("sensor_offset", _poke("sensor_offset", 2, np.nan)),
    "range_max zero": ("range_max", _set("range_max", np.float32(0.0))),
    "range_max inf": ("range_max", _set("range_max", np.float32(np.inf))),
    "negative range": ("range", _poke("range", (0, 0), -0.1)),
    "minus inf range": ("range", _poke("range", (0, 0), -np.inf)),
    "empty scan": ("bearing", _set("bearing", np.zeros(0, np.float32))),
    "no frames": ("stamp", _set("stamp", np.zeros(0))),
}


@pytest.mark.parametrize("case", sorted(BAD_CASES))
def test_invalid_npz_names_file_and_key(tmp_path: Path, case: str) -> None:
    save_sequence(make_sequence(groundtruth=False), tmp_path)
    key, mutate = BAD_CASES[case]
    arrays = valid_arrays()
    mutate(arrays)
    write_npz(tmp_path, arrays)
    with pytest.raises(InputError) as info:
        load_sequence(tmp_path)
    message = str(info.value)
    assert message.startswith(str(tmp_path / "sequence.npz") + ": "), message
    assert info.value.field == key, message


@pytest.mark.parametrize("range_max", [np.nan, np.inf, 0.0])
def test_rangeless_sequence_may_leave_range_max_undefined(tmp_path: Path, range_max: float) -> None:
    """An RGB-only sequence (every range NaN) measures nothing against range_max, so a
    writer's NaN, inf or 0 there reads as the documented default with a warning; the
    same value beside real ranges stays an error (BAD_CASES)."""
    from sedar_jax.io.sequence import RANGELESS_RANGE_MAX_M

    save_sequence(make_sequence(groundtruth=False), tmp_path)
    arrays = valid_arrays()
    arrays["range"] = np.full_like(arrays["range"], np.nan)
    arrays["range_max"] = np.float32(range_max)
    write_npz(tmp_path, arrays)
    with pytest.warns(UserWarning, match="range_max: .* in a sequence without ranges"):
        seq = load_sequence(tmp_path)
    assert seq.range_max == RANGELESS_RANGE_MAX_M
    arrays["range"][0, 0] = 2.0
    write_npz(tmp_path, arrays)
    with pytest.raises(InputError, match="range_max: must be finite and > 0"):
        load_sequence(tmp_path)


def test_object_array_refused(tmp_path: Path) -> None:
    save_sequence(make_sequence(groundtruth=False), tmp_path)
    arrays = valid_arrays()
    arrays["odom"] = np.array([object()] * T, dtype=object)
    write_npz(tmp_path, arrays)
    with pytest.raises(InputError, match=r"sequence\.npz: odom: "):
        load_sequence(tmp_path)


@pytest.mark.parametrize("content", ["garbage", "truncated", "npy"])
def test_corrupt_npz(tmp_path: Path, content: str) -> None:
    save_sequence(make_sequence(groundtruth=False), tmp_path)
    path = tmp_path / "sequence.npz"
    if content == "garbage":
        path.write_bytes(b"this is not a zip file at all")
    elif content == "truncated":
        data = path.read_bytes()
        path.write_bytes(data[: len(data) // 2])
    else:
        with path.open("wb") as handle:
            np.save(handle, np.zeros(3))
    with pytest.raises(InputError, match=r"sequence\.npz: "):
        load_sequence(tmp_path)


def test_corrupt_member_crc(tmp_path: Path) -> None:
    save_sequence(make_sequence(groundtruth=False), tmp_path)
    path = tmp_path / "sequence.npz"
    arrays = valid_arrays()
    np.savez(path, **arrays)  # stored, so the payload bytes are findable
    data = bytearray(path.read_bytes())
    with zipfile.ZipFile(path) as archive:
        info = archive.getinfo("odom.npy")
    start = info.header_offset + 30 + len(info.filename) + 200
    data[start] ^= 0xFF
    path.write_bytes(bytes(data))
    with pytest.raises(InputError, match=r"sequence\.npz: "):
        load_sequence(tmp_path)


def test_missing_files(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="directory not found"):
        load_sequence(tmp_path / "nope")
    save_sequence(make_sequence(groundtruth=False), tmp_path)
    (tmp_path / "sequence.npz").unlink()
    with pytest.raises(InputError, match=r"sequence\.npz: file not found"):
        load_sequence(tmp_path)
    (tmp_path / "map.yaml").unlink()
    with pytest.raises(InputError, match=r"map\.yaml"):
        load_sequence(tmp_path)


def test_groundtruth_stamps_must_match(tmp_path: Path) -> None:
    seq = make_sequence()
    save_sequence(seq, tmp_path)
    gt_path = tmp_path / "groundtruth.tum"
    shifted = seq.stamp.copy()
    shifted[4] += 1e-5
    write_tum(gt_path, shifted, seq.groundtruth)
    with pytest.raises(InputError, match=r"groundtruth\.tum: pose 4: stamp"):
        load_sequence(tmp_path)
    write_tum(gt_path, seq.stamp[:-1], seq.groundtruth[:-1])
    with pytest.raises(InputError, match=r"groundtruth\.tum: has 5 poses"):
        load_sequence(tmp_path)
    # Within tolerance is fine.
    write_tum(gt_path, seq.stamp + 5e-7, seq.groundtruth)
    assert load_sequence(tmp_path).groundtruth is not None


def test_save_refuses_invalid(tmp_path: Path) -> None:
    seq = make_sequence()
    bad = Sequence(**{**seq.__dict__, "label": np.full((T, K), 9, np.uint8)})
    with pytest.raises(InputError, match="label"):
        save_sequence(bad, tmp_path)
    assert not (tmp_path / "sequence.npz").exists()
