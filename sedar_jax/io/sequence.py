"""SeDAR sequences: a directory with ``map.yaml``, ``sequence.npz``, ``groundtruth.tum``.

The format is ``shared/spec/dataset-format.md`` (v1); this module reads and writes it
with numpy only (never jax), so the segmentation stage and plain scripts can use it.

What ``load_sequence`` accepts beyond the letter of the spec, and what it refuses:

* Numeric arrays in a dtype that converts without surprise are cast to the spec's
  dtype (float32 ``odom`` -> float64, with a warning when float32 steps by more than
  1 mm at its coordinates; float64 ``bearing`` -> float32, int64 ``label`` -> uint8
  when every id is in 0..255). Booleans, strings, complex numbers and object
  arrays are refused, as is any float ``label``.
* ``range``: NaN means "no range for this column"; ``+inf`` is read as NaN too (many
  drivers report "nothing within range" as inf); a negative range (``-inf`` included)
  is an error.
* ``bearing``: radians in any of the usual conventions, (-pi, pi] or [0, 2 pi) (the
  spec sets no range); values within 2 pi of 0 are wrapped to (-pi, pi] (pi rounded to
  float32, so a float32 writer's ``np.float32(np.pi)`` stays pi). Beyond 2 pi is an
  error: such a scan is almost surely in degrees.
* ``range_max`` must be finite and positive, except in a sequence without a single
  finite range (RGB only), where NaN, inf or 0 read as ``RANGELESS_RANGE_MAX_M`` with a
  warning.
* ``sensor_offset`` is optional (zeros when absent). Keys the spec does not name are
  ignored, so a newer writer can add some.
* ``groundtruth.tum`` is optional; when present its stamps must equal ``stamp`` within
  1e-6 s (TUM files carry 9 decimals; a float64 at 1.7e9 s resolves 2.4e-7 s).

Every problem is one :class:`~sedar_jax.errors.InputError` that names the file and the
key, e.g. ``run1/sequence.npz: odom: expected shape (T, 3) = (120, 3), got (120, 2)``.
"""

from __future__ import annotations

import math
import warnings
import zipfile
import zlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from sedar_jax.errors import InputError
from sedar_jax.io.atomic import atomic_write_with
from sedar_jax.io.maps import SemanticMap, load_map, save_map
from sedar_jax.io.tum import read_tum, write_tum

MAP_FILE = "map.yaml"
NPZ_FILE = "sequence.npz"
GROUNDTRUTH_FILE = "groundtruth.tum"
REQUIRED_KEYS = ("stamp", "odom", "bearing", "label", "range", "range_max")
STAMP_TOLERANCE_S = 1e-6
# float32 pi is 3.14159274 > math.pi: a bearing written as np.float32(np.pi) is "pi".
_PI_F32 = float(np.float32(np.pi))


@dataclass(frozen=True, eq=False)
class Sequence:
    """One SeDAR sequence in memory (what ``sequence.npz`` + map + ground truth hold).

    Attributes:
        stamp: f64[T] seconds, strictly increasing.
        odom: f64[T, 3] x, y (m), theta (rad) of the base in a fixed odometry frame.
        bearing: f32[K] column bearings in the sensor frame, rad, 0 ahead, + to the left.
        label: u8[T, K] class id per column (0 = nothing semantic).
        range: f32[T, K] planar range per column, metres; NaN = no range.
        range_max: the sensor's maximum range, metres.
        sensor_offset: f32[3] x, y (m), theta (rad) of the sensor in the base frame.
        map: the semantic floorplan the sequence is localised in.
        groundtruth: f64[T, 3] true x, y, yaw of the base in the map frame, same stamps,
            or None.
        directory: where the sequence was loaded from, or None when built in memory.
    """

    stamp: np.ndarray
    odom: np.ndarray
    bearing: np.ndarray
    label: np.ndarray
    range: np.ndarray
    range_max: float
    sensor_offset: np.ndarray
    map: SemanticMap
    groundtruth: np.ndarray | None = None
    directory: Path | None = None

    @property
    def num_frames(self) -> int:
        """T, the number of frames."""
        return int(self.stamp.shape[0])

    @property
    def num_columns(self) -> int:
        """K, the number of scanline columns."""
        return int(self.bearing.shape[0])

    @property
    def has_range(self) -> bool:
        """False for a range-less (RGB-only) sequence, whose ``range`` is all NaN."""
        return bool(np.any(np.isfinite(self.range)))


def _as_numeric(source: Path, key: str, value: object, dtype: type, integer: bool = False) -> np.ndarray:
    """``value`` as an array of ``dtype``, refusing kinds that would convert silently."""
    array = np.asarray(value)
    kind = array.dtype.kind
    allowed = "iu" if integer else "iuf"
    if kind not in allowed:
        wanted = "an integer" if integer else "a real numeric"
        raise InputError(source, key, f"expected {wanted} dtype ({np.dtype(dtype).name}), got {array.dtype}")
    if integer:
        if array.size and (array.min() < 0 or array.max() > 255):
            raise InputError(
                source, key, f"class ids must be in 0..255, got values in {array.min()}..{array.max()}"
            )
        return array.astype(dtype)
    with np.errstate(over="ignore", invalid="ignore"):
        cast = array.astype(dtype)
    # A float64 too large for float32 would become inf without a word.
    if np.any(np.isfinite(array) & ~np.isfinite(cast)):
        raise InputError(source, key, f"values overflow {np.dtype(dtype).name}")
    return cast


def _shape(source: Path, key: str, array: np.ndarray, expected: tuple[int, ...], names: str) -> None:
    if array.shape != expected:
        raise InputError(source, key, f"expected shape {names} = {expected}, got {array.shape}")


def _finite(source: Path, key: str, array: np.ndarray) -> None:
    bad = ~np.isfinite(array)
    if np.any(bad):
        first = tuple(int(i) for i in np.argwhere(bad)[0])
        raise InputError(source, key, f"non-finite value (NaN or inf) at index {first}")


#: ``range_max`` (m) of a sequence without a single range whose own is not finite or
#: not positive (a writer's way of saying "no range sensor"): the label range of ``sedar
#: simulate --no-range``; ``rays`` uses it only in the uniform term of its likelihood.
RANGELESS_RANGE_MAX_M = 10.0

#: Odometry positions stored in a float dtype whose steps at the sequence's coordinates
#: exceed this (metres) draw a warning: relative motion is read from position differences.
COARSE_ODOM_STEP_M = 1e-3


def _warn_coarse_odom(source: Path | str, odom: np.ndarray, stored: np.dtype) -> None:
    """Warn when ``odom`` was stored in a float narrower than float64 and is far enough
    from its frame's origin that the stored positions step by more than a millimetre
    (float32 does at 8 km: 7.8e-3 m steps at 100 km)."""
    if stored.kind != "f" or stored.itemsize >= 8 or odom.size == 0:
        return
    step = float(np.spacing(np.abs(odom[:, :2]).max().astype(stored)))
    if step > COARSE_ODOM_STEP_M:
        warnings.warn(
            f"{source}: odom: stored as {stored}, which resolves only {step * 1000:.3g} mm at these "
            "coordinates (the spec says float64); relative motion loses that much per frame",
            stacklevel=3,
        )


def validate_arrays(
    source: Path | str, arrays: dict[str, object], classes: dict[int, str]
) -> dict[str, np.ndarray]:
    """Check and cast the ``sequence.npz`` arrays to the spec's dtypes and shapes.

    Args:
        source: the npz file (for messages).
        arrays: key -> array-like, as read from the npz (extra keys are ignored).
        classes: the map's class ids -> names; labels must be 0 or one of these ids.

    Returns:
        key -> array with exactly the spec's dtype: stamp f64[T], odom f64[T, 3],
        bearing f32[K], label u8[T, K], range f32[T, K] (+inf replaced by NaN),
        range_max f32[], sensor_offset f32[3].

    Raises:
        InputError: naming ``source`` and the offending key.
    """
    source = Path(source)
    for key in REQUIRED_KEYS:
        if key not in arrays:
            raise InputError(source, key, "missing required key")

    stored_stamp_dtype = np.asarray(arrays["stamp"]).dtype
    stamp = _as_numeric(source, "stamp", arrays["stamp"], np.float64)
    if stamp.ndim != 1:
        raise InputError(source, "stamp", f"expected shape (T,), got {stamp.shape}")
    num_frames = stamp.shape[0]
    if num_frames == 0:
        raise InputError(source, "stamp", "the sequence has no frames (T = 0)")
    _finite(source, "stamp", stamp)
    if np.any(np.diff(stamp) <= 0):
        bad = int(np.argmax(np.diff(stamp) <= 0)) + 1
        hint = ""
        # float32 steps by 128 s at Unix times (1.7e9 s), so its stamps collapse
        if stored_stamp_dtype.kind == "f" and stored_stamp_dtype.itemsize < 8:
            hint = f" (stored as {stored_stamp_dtype}, too coarse for these times; the spec says float64)"
        raise InputError(source, "stamp", f"stamps are not strictly increasing at frame {bad}{hint}")

    stored_odom_dtype = np.asarray(arrays["odom"]).dtype
    odom = _as_numeric(source, "odom", arrays["odom"], np.float64)
    _shape(source, "odom", odom, (num_frames, 3), "(T, 3)")
    _finite(source, "odom", odom)
    _warn_coarse_odom(source, odom, stored_odom_dtype)

    bearing = _as_numeric(source, "bearing", arrays["bearing"], np.float32)
    if bearing.ndim != 1:
        raise InputError(source, "bearing", f"expected shape (K,), got {bearing.shape}")
    num_columns = bearing.shape[0]
    if num_columns == 0:
        raise InputError(source, "bearing", "the scan is empty (K = 0)")
    _finite(source, "bearing", bearing)
    b64 = bearing.astype(np.float64)
    outside = np.abs(b64) > 2.0 * _PI_F32
    if np.any(outside):
        first = int(np.argmax(outside))
        raise InputError(
            source,
            "bearing",
            f"bearings must be radians within 2 pi of 0 (degrees?), column {first} is {float(b64[first])!r}",
        )
    turns = np.where(b64 > _PI_F32, -1.0, np.where(b64 <= -_PI_F32, 1.0, 0.0))
    bearing = (b64 + turns * 2.0 * math.pi).astype(np.float32)

    label = _as_numeric(source, "label", arrays["label"], np.uint8, integer=True)
    rng = _as_numeric(source, "range", arrays["range"], np.float32)
    if label.ndim == 2 and rng.ndim == 2 and label.shape == rng.shape and label.shape[1] != num_columns:
        raise InputError(
            source,
            "bearing",
            f"has {num_columns} columns but label and range have {label.shape[1]} "
            f"(shape (T, K) = {label.shape})",
        )
    _shape(source, "label", label, (num_frames, num_columns), "(T, K)")
    unknown = sorted(set(np.unique(label).tolist()) - {0} - set(classes))
    if unknown:
        named = ", ".join(f"{k}: {v}" for k, v in sorted(classes.items())) or "none"
        raise InputError(source, "label", f"label ids {unknown} are not among the map's classes ({named})")

    _shape(source, "range", rng, (num_frames, num_columns), "(T, K)")
    with np.errstate(invalid="ignore"):
        negative = rng < 0
    if np.any(negative):
        first = tuple(int(i) for i in np.argwhere(negative)[0])
        raise InputError(source, "range", f"negative range {float(rng[first])} at index {first}")
    rng = np.where(np.isposinf(rng), np.float32(np.nan), rng).astype(np.float32)

    range_max = _as_numeric(source, "range_max", arrays["range_max"], np.float32)
    if range_max.shape != ():
        raise InputError(source, "range_max", f"expected a scalar (shape ()), got shape {range_max.shape}")
    if not math.isfinite(float(range_max)) or float(range_max) <= 0:
        if np.any(np.isfinite(rng)):
            raise InputError(source, "range_max", f"must be finite and > 0, got {float(range_max)!r}")
        # Nothing is measured against it: only the likelihood's uniform term needs a scale.
        warnings.warn(
            f"{source}: range_max: {float(range_max)!r} in a sequence without ranges; "
            f"using {RANGELESS_RANGE_MAX_M} m",
            stacklevel=3,
        )
        range_max = np.float32(RANGELESS_RANGE_MAX_M)

    if "sensor_offset" in arrays:
        offset = _as_numeric(source, "sensor_offset", arrays["sensor_offset"], np.float32)
        _shape(source, "sensor_offset", offset, (3,), "(x, y, theta)")
        _finite(source, "sensor_offset", offset)
    else:
        offset = np.zeros(3, np.float32)

    return {
        "stamp": stamp,
        "odom": odom,
        "bearing": bearing,
        "label": label,
        "range": rng,
        "range_max": np.asarray(range_max, np.float32),
        "sensor_offset": offset,
    }


def _read_npz(path: Path) -> dict[str, np.ndarray]:
    if not path.is_file():
        raise InputError(path, "", "is a directory, not a file" if path.is_dir() else "file not found")
    with open(path, "rb") as handle:
        magic = handle.read(6)
    if magic[:4] != b"PK\x03\x04" and magic[:6] != b"\x93NUMPY" and magic[:4] != b"PK\x05\x06":
        raise InputError(path, "", "not an .npz archive (no zip signature)")
    try:
        loaded = np.load(path, allow_pickle=False)
    except (zipfile.BadZipFile, zlib.error, ValueError, OSError, EOFError) as exc:
        raise InputError(path, "", f"cannot read npz archive ({exc.__class__.__name__}: {exc})") from None
    if not isinstance(loaded, np.lib.npyio.NpzFile):
        raise InputError(path, "", "expected an .npz archive of named arrays, got a single .npy array")
    arrays = {}
    with loaded:
        for key in loaded.files:
            try:
                arrays[key] = loaded[key]
            except ValueError as exc:
                # allow_pickle=False refuses object arrays with a ValueError.
                raise InputError(path, key, f"cannot read array ({exc})") from None
            except (zipfile.BadZipFile, zlib.error, OSError, EOFError) as exc:
                raise InputError(path, key, f"corrupt array data ({exc.__class__.__name__}: {exc})") from None
    return arrays


def load_sequence(directory: str | Path) -> Sequence:
    """Read a sequence directory (``map.yaml``, ``sequence.npz``, optional ``groundtruth.tum``).

    Args:
        directory: the sequence directory.

    Returns:
        The validated :class:`Sequence`, arrays in the spec's dtypes.

    Raises:
        InputError: on any missing, malformed or inconsistent input, naming the file
            and key.
    """
    directory = Path(directory)
    if not directory.is_dir():
        raise InputError(directory, "", "sequence directory not found")
    semantic_map = load_map(directory / MAP_FILE)
    npz_path = directory / NPZ_FILE
    arrays = validate_arrays(npz_path, _read_npz(npz_path), semantic_map.classes)

    groundtruth = None
    gt_path = directory / GROUNDTRUTH_FILE
    if gt_path.exists():
        gt_stamp, groundtruth = read_tum(gt_path)
        stamp = arrays["stamp"]
        if gt_stamp.shape != stamp.shape:
            raise InputError(
                gt_path, "", f"has {gt_stamp.shape[0]} poses but {NPZ_FILE} has {stamp.shape[0]} frames"
            )
        diff = np.abs(gt_stamp - stamp)
        if np.any(diff > STAMP_TOLERANCE_S):
            bad = int(np.argmax(diff > STAMP_TOLERANCE_S))
            raise InputError(
                gt_path,
                f"pose {bad}",
                f"stamp {gt_stamp[bad]:.9f} differs from {NPZ_FILE} stamp {stamp[bad]:.9f} "
                f"by more than {STAMP_TOLERANCE_S} s",
            )

    return Sequence(
        stamp=arrays["stamp"],
        odom=arrays["odom"],
        bearing=arrays["bearing"],
        label=arrays["label"],
        range=arrays["range"],
        range_max=float(arrays["range_max"]),
        sensor_offset=arrays["sensor_offset"],
        map=semantic_map,
        groundtruth=groundtruth,
        directory=directory,
    )


def save_sequence(seq: Sequence, directory: str | Path) -> Path:
    """Write ``seq`` as a sequence directory; every file is written atomically.

    Writes ``map.yaml`` + ``map.pgm`` + ``labels.png`` (via ``save_map``),
    ``sequence.npz`` (compressed, exactly the spec's dtypes) and, when ``seq`` has
    ground truth, ``groundtruth.tum``. The arrays are validated first, so an invalid
    sequence is refused before anything is written.

    Args:
        seq: the sequence.
        directory: target directory (created if missing).

    Returns:
        The directory.

    Raises:
        InputError: if the arrays break the spec (naming the npz path and key).
        ValueError: if the ground truth is not f64[T, 3] and finite.
    """
    directory = Path(directory)
    npz_path = directory / NPZ_FILE
    arrays = validate_arrays(
        npz_path,
        {
            "stamp": seq.stamp,
            "odom": seq.odom,
            "bearing": seq.bearing,
            "label": seq.label,
            "range": seq.range,
            "range_max": np.float32(seq.range_max),
            "sensor_offset": seq.sensor_offset,
        },
        seq.map.classes,
    )
    if seq.groundtruth is not None:
        gt = np.asarray(seq.groundtruth, np.float64)
        if gt.shape != (seq.num_frames, 3) or not np.all(np.isfinite(gt)):
            raise ValueError(f"groundtruth must be finite f64[T, 3], T = {seq.num_frames}; got {gt.shape}")
    directory.mkdir(parents=True, exist_ok=True)
    save_map(seq.map, directory)
    atomic_write_with(npz_path, lambda handle: np.savez_compressed(handle, **arrays))
    gt_path = directory / GROUNDTRUTH_FILE
    if seq.groundtruth is not None:
        write_tum(gt_path, arrays["stamp"], gt)
    elif gt_path.exists():
        # A stale ground truth from an earlier write would no longer match the stamps.
        gt_path.unlink()
    return directory
