"""Label a sequence's camera frames and rewrite its SeDAR scanlines.

``segment_sequence(SEQ)`` reads ``camera.yaml``, ``rgb/`` (and ``depth/`` when present),
runs the network in batches, extracts the horizon scanline of every frame and rewrites
the ``label``, ``bearing`` and ``range`` arrays of ``sequence.npz`` atomically (a
temporary file renamed over the old one), keeping every other array. Network classes
are mapped to the sequence's ids by *name* (``classes`` in ``map.yaml``): a map without
a ``window`` class gets 0 where the network sees a window.

``floor_range_max``: ranges for an RGB-only camera. A column without a valid depth
(no ``depth/``, or outside the depth sensor's range) gets the floor-line range of the
network's own floor (:func:`segmentation.scanline.floor_line_range`) when it is below
``floor_range_max`` metres, and ``range_max`` becomes at least ``floor_range_max``.
``from_labels`` puts the ground-truth ``labels/`` images through the same code instead
of the network: what a perfect segmenter would give, for comparisons.

A column whose label the network is unsure of (its share of the band's probability
below ``min_confidence``, :data:`DEFAULT_MIN_CONFIDENCE`) gets 0, "unknown": the filter
then gives that column no label term, where a likely wrong label would pull the
particles towards the wrong place. Its range, if any, is kept.

Frames from another camera are resized before the network so that a pixel spans the
angle it spanned in training (:data:`NETWORK_FX`), and the labels resized back to the
camera's size: a CNN does not carry over across scales. On the test frames rendered at
640 x 480 the shipped network scores 0.33 mIoU (wall/door/window) and 0.58 scanline
accuracy fed them as they are, and 0.68 and 0.85 resized (segmentation/MODEL_CARD.md).
"""

from __future__ import annotations

import sys
import time
import zipfile
import zlib
from pathlib import Path

import cv2
import numpy as np
import torch

from sedar_jax.errors import InputError
from sedar_jax.io.atomic import atomic_write_with
from sedar_jax.io.maps import parse_classes, quiet_imread
from sedar_jax.io.yaml_file import read_yaml_mapping
from segmentation.camera import Camera, load_camera
from segmentation.model import predict_classes, predict_probabilities
from segmentation.render import CEILING, CLASS_NAMES, DOOR, FLOOR, NUM_CLASSES, WALL, WINDOW
from segmentation.scanline import (
    DEFAULT_BAND,
    band_rows,
    extract_scanline,
    floor_line_range,
    label_confidence,
)
from segmentation.weights_io import load_model

#: Focal length (pixels) of the frames the network learnt from: ``segmentation.train``
#: renders with :meth:`Camera.kinect` (160 x 120, 58 degrees horizontal field of view).
NETWORK_FX = Camera.kinect().fx

#: Columns whose label holds less than this share of the band's probability become 0
#: ("unknown"). Chosen for the shipped weights on the unseen test buildings of
#: ``segmentation.evaluate`` (its ``scanline_selective``), not on any sequence: the
#: smallest multiple of 0.1 at which the labels kept are right at least 90 % of the
#: time (stage 9: 0.6 keeps 92 % of the labelled columns, 0.908 right; 0.5 keeps 98 %,
#: 0.887 right). segmentation/MODEL_CARD.md has the whole curve.
DEFAULT_MIN_CONFIDENCE = 0.6


def network_size(camera: Camera) -> tuple[int, int] | None:
    """(width, height) at which a pixel of ``camera`` spans the angle a training pixel
    did (fx and fy to :data:`NETWORK_FX`); None when that is within 5 % of its own size."""
    scale_x, scale_y = NETWORK_FX / camera.fx, NETWORK_FX / camera.fy
    if abs(scale_x - 1.0) < 0.05 and abs(scale_y - 1.0) < 0.05:
        return None
    return max(2, round(camera.width * scale_x)), max(2, round(camera.height * scale_y))


def label_frames(
    model: torch.nn.Module,
    rgb: np.ndarray,
    camera: Camera,
    device: torch.device,
    batch_size: int = 16,
    flip: bool = True,
    rescale: bool = True,
    probability_rows: np.ndarray | None = None,
) -> np.ndarray | tuple[np.ndarray, np.ndarray]:
    """u8[B, H, W] network class ids of u8[B, H, W, 3] frames of ``camera``; with
    ``rescale`` each frame goes through the network at :func:`network_size` (area
    averaging down, bilinear up) and its labels come back by nearest neighbour.

    With ``probability_rows`` (i64[R] image rows) also returns the class probabilities
    of those rows, f32[B, C, R, W] (resized back bilinearly): (labels, probabilities).
    """
    size = network_size(camera) if rescale else None
    if size is not None and len(rgb):
        shrink = size[0] * size[1] < camera.width * camera.height
        how = cv2.INTER_AREA if shrink else cv2.INTER_LINEAR
        frames = np.stack([cv2.resize(frame, size, interpolation=how) for frame in rgb])
    else:
        frames = rgb
    if probability_rows is None:
        pred = predict_classes(model, frames, device, batch_size=batch_size, flip=flip)
        probs = None
    else:
        probs = predict_probabilities(model, frames, device, batch_size=batch_size, flip=flip)
        pred = probs.argmax(axis=1).astype(np.uint8)
    if frames is not rgb:
        back = (camera.width, camera.height)
        pred = np.stack([cv2.resize(p, back, interpolation=cv2.INTER_NEAREST) for p in pred])
        if probs is not None:
            probs = np.stack(
                [
                    cv2.resize(p.transpose(1, 2, 0), back, interpolation=cv2.INTER_LINEAR).transpose(2, 0, 1)
                    for p in probs
                ]
            )
    if probability_rows is None:
        return pred
    return pred, np.ascontiguousarray(probs[:, :, probability_rows])


def map_classes(map_yaml: Path) -> dict[int, str]:
    """The ``classes`` of a sequence's map.yaml (id -> name)."""
    return parse_classes(map_yaml, read_yaml_mapping(map_yaml, "map_server keys").get("classes"))


def map_class_lut(map_yaml: Path) -> np.ndarray:
    """u8[NUM_CLASSES]: canonical network class -> the map's id by name (0 when absent)."""
    by_name = {name: cid for cid, name in map_classes(map_yaml).items()}
    lut = np.zeros(NUM_CLASSES, np.uint8)
    for canon in (WALL, DOOR, WINDOW):
        lut[canon] = by_name.get(CLASS_NAMES[canon], 0)
    return lut


def check_image_classes(camera_yaml: Path, image_classes: dict[int, str], map_yaml: Path) -> None:
    """Image-only classes (floor, ceiling) need ids of their own: the spec keeps the map's
    ids for the map's classes, and an id used twice would turn those columns into 0."""
    in_map = map_classes(map_yaml)
    for cid, name in sorted(image_classes.items()):
        if cid in in_map:
            raise InputError(
                camera_yaml,
                "image_classes",
                f"id {cid} ({name}) is the map's class {in_map[cid]} in {map_yaml.name}; "
                "image-only classes need ids the map does not use",
            )


def _frame_paths(folder: Path, num_frames: int) -> list[Path]:
    if not folder.is_dir():
        raise InputError(folder, "", "folder not found")
    names = sorted(p.name for p in folder.glob("*.png"))
    expected = [f"{i:06d}.png" for i in range(num_frames)]
    if names != expected:
        missing = sorted(set(expected) - set(names))
        extra = sorted(set(names) - set(expected))
        detail = f"missing {missing[:3]}" if missing else f"unexpected {extra[:3]}"
        raise InputError(folder, "", f"has {len(names)} frames, sequence.npz has {num_frames} ({detail})")
    return [folder / n for n in expected]


def _check_size(path: Path, image: np.ndarray, camera: Camera) -> None:
    """InputError unless the frame is camera.yaml's width x height."""
    if image.shape[:2] != (camera.height, camera.width):
        raise InputError(
            path,
            "",
            f"image is {image.shape[1]}x{image.shape[0]}, camera.yaml says {camera.width}x{camera.height}",
        )


def read_rgb(path: Path, camera: Camera) -> np.ndarray:
    """u8[H, W, 3] RGB of one frame; InputError if unreadable or the wrong size/type."""
    image = quiet_imread(path, cv2.IMREAD_UNCHANGED)
    if image is None:
        raise InputError(path, "", "cannot decode image (missing, corrupt or not a PNG)")
    if image.dtype != np.uint8 or image.ndim != 3 or image.shape[2] not in (3, 4):
        raise InputError(path, "", f"expected 8-bit RGB, got {image.dtype} with shape {image.shape}")
    _check_size(path, image, camera)
    return cv2.cvtColor(image[:, :, :3], cv2.COLOR_BGR2RGB)


def read_depth(path: Path, camera: Camera) -> np.ndarray:
    """f32[H, W] z-depth in metres (0 = invalid) of one 16-bit depth PNG."""
    image = quiet_imread(path, cv2.IMREAD_UNCHANGED)
    if image is None:
        raise InputError(path, "", "cannot decode image (missing, corrupt or not a PNG)")
    if image.dtype != np.uint16 or image.ndim != 2:
        raise InputError(
            path, "", f"expected a 16-bit single-channel depth image, got {image.dtype} {image.shape}"
        )
    _check_size(path, image, camera)
    return image.astype(np.float32) / np.float32(camera.depth_scale)


def read_label_frame(path: Path, camera: Camera) -> np.ndarray:
    """u8[H, W] class ids of one ``labels/`` ground-truth frame."""
    image = quiet_imread(path, cv2.IMREAD_UNCHANGED)
    if image is None:
        raise InputError(path, "", "cannot decode image (missing, corrupt or not a PNG)")
    if image.dtype != np.uint8 or image.ndim != 2:
        raise InputError(path, "", f"expected 8-bit class ids, got {image.dtype} with shape {image.shape}")
    _check_size(path, image, camera)
    return image


def _read_npz(path: Path) -> dict[str, np.ndarray]:
    if not path.is_file():
        raise InputError(path, "", "file not found")
    try:
        with np.load(path, allow_pickle=False) as loaded:
            arrays = {k: loaded[k] for k in loaded.files}
    except (zipfile.BadZipFile, zlib.error, ValueError, OSError, EOFError, AttributeError) as exc:
        raise InputError(path, "", f"cannot read npz archive ({exc.__class__.__name__})") from None
    if "stamp" not in arrays:
        raise InputError(path, "stamp", "missing required key")
    if arrays["stamp"].ndim != 1:
        raise InputError(path, "stamp", f"expected shape (T,), got {arrays['stamp'].shape}")
    return arrays


def pick_device(device: str | torch.device | None) -> torch.device:
    """``device`` if given, else CUDA when torch sees a GPU, else CPU."""
    if device is not None:
        return torch.device(device)
    return torch.device("cuda" if torch.cuda.is_available() else "cpu")


def segment_sequence(
    sequence_dir: str | Path,
    weights: str | Path | None = None,
    batch_size: int = 16,
    device: str | torch.device | None = None,
    progress: bool = True,
    band: int = DEFAULT_BAND,
    floor_range_max: float | None = None,
    from_labels: bool = False,
    flip: bool = True,
    rescale: bool = True,
    min_confidence: float = DEFAULT_MIN_CONFIDENCE,
) -> dict:
    """Rewrite ``label``, ``bearing`` and ``range`` of ``sequence.npz`` from the camera frames.

    Args:
        sequence_dir: a sequence with ``map.yaml``, ``sequence.npz``, ``camera.yaml``, ``rgb/``
            and optionally ``depth/`` (without it ``range`` becomes all NaN).
        weights: network weights (default: the shipped ``segmentation/weights/sedar_seg.pt``).
        batch_size: frames per forward pass.
        device: torch device (default: CUDA if available, else CPU).
        progress: print progress to stderr.
        band: horizon band height for the scanline vote, pixels.
        floor_range_max: metres; fill the ranges that depth does not give from the floor
            line (see the module docstring), up to this range. None: depth only.
        from_labels: read the ground-truth ``labels/`` images (map ids, with floor and
            ceiling named in camera.yaml's ``image_classes``) instead of running the
            network: the same scanlines and floor ranges from a perfect segmenter.
        flip: average the network's output on each frame and on its mirror image
            (:func:`segmentation.model.predict_classes`; twice the inference time).
        rescale: run the network at the pixel size it was trained at
            (:func:`label_frames`); False feeds the frames at their own size.
        min_confidence: a column whose label has a smaller share of the band's
            probability (:func:`segmentation.scanline.label_confidence`) gets label 0,
            "unknown", instead of a likely wrong label (0 keeps every label; see
            :data:`DEFAULT_MIN_CONFIDENCE`). Not applied with ``from_labels``.

    Returns:
        Summary: frames, columns, seconds, frames per second, device, count of each label
        id, and how many columns were set to 0 for want of confidence.

    Raises:
        InputError: missing or corrupt files, image sizes that disagree with camera.yaml,
            or a frame count that is not T.
    """
    seq = Path(sequence_dir)
    if not seq.is_dir():
        raise InputError(seq, "", "sequence directory not found")
    if batch_size < 1:
        raise InputError("argument", "batch_size", f"must be >= 1, got {batch_size}")
    if not 0.0 <= min_confidence <= 1.0:
        raise InputError("argument", "min_confidence", f"must be within 0-1, got {min_confidence}")
    if floor_range_max is not None and not (0.0 < floor_range_max < float("inf")):
        raise InputError("argument", "floor_range", f"must be a finite range > 0 m, got {floor_range_max}")
    needs = ("depth_scale",) if (seq / "depth").exists() else ()
    if floor_range_max is not None:
        needs += ("height_m",)
    camera, image_classes = load_camera(seq / "camera.yaml", needs)
    check_image_classes(seq / "camera.yaml", image_classes, seq / "map.yaml")
    npz_path = seq / "sequence.npz"
    arrays = _read_npz(npz_path)
    T = int(arrays["stamp"].shape[0])
    depth_paths = _frame_paths(seq / "depth", T) if (seq / "depth").exists() else None
    if from_labels:
        frame_paths = _frame_paths(seq / "labels", T)
        by_name = {name: cid for cid, name in image_classes.items()}
        if floor_range_max is not None and "floor" not in by_name:
            raise InputError(seq / "camera.yaml", "image_classes", "names no floor id for the floor ranges")
        to_map_ids = np.arange(256, dtype=np.uint8)  # labels/ already holds map ids
        ignore, floor_id, dev = tuple(image_classes), by_name.get("floor", 0), "none (labels/)"
    else:
        frame_paths = _frame_paths(seq / "rgb", T)
        to_map_ids = map_class_lut(seq / "map.yaml")
        ignore, floor_id = (FLOOR, CEILING), FLOOR
        dev = pick_device(device)
        model = load_model(weights, dev)

    labels = np.zeros((T, camera.width), np.uint8)
    ranges = np.full((T, camera.width), np.nan, np.float32)
    bearing = camera.bearings()
    rows = band_rows(camera, band)
    abstained = 0
    t0 = time.time()
    for start in range(0, T, batch_size):
        stop = min(start + batch_size, T)
        if from_labels:
            pred = np.stack([read_label_frame(p, camera) for p in frame_paths[start:stop]])
        else:
            rgb = np.stack([read_rgb(p, camera) for p in frame_paths[start:stop]])
            pred, band_probs = label_frames(model, rgb, camera, dev, batch_size, flip, rescale, rows)
        for j, i in enumerate(range(start, stop)):
            depth = read_depth(depth_paths[i], camera) if depth_paths is not None else None
            lab, bearing, rng = extract_scanline(pred[j], camera, depth, band=band, ignore=ignore)
            if not from_labels and min_confidence > 0:
                unsure = (lab != 0) & (label_confidence(band_probs[j], lab, ignore) < min_confidence)
                abstained += int(unsure.sum())
                lab = np.where(unsure, 0, lab).astype(np.uint8)
            if floor_range_max is not None:
                floor = floor_line_range(pred[j], camera, floor_id)
                rng = np.where(np.isnan(rng) & (floor < floor_range_max), floor, rng)
            labels[i] = to_map_ids[lab]
            ranges[i] = rng
        if progress:
            print(
                f"segment: {stop}/{T} frames ({stop / max(time.time() - t0, 1e-9):.1f} fps)", file=sys.stderr
            )
    seconds = time.time() - t0
    network_input = (rescale and network_size(camera)) or (camera.width, camera.height)

    arrays["label"] = labels
    arrays["bearing"] = bearing.astype(np.float32)
    arrays["range"] = ranges
    stored_max = float(np.asarray(arrays.get("range_max", np.nan)).reshape(-1)[0])
    if not (0.0 < stored_max < float("inf")):
        # absent, or a range-less writer's NaN / inf / 0: the camera's depth range now
        arrays["range_max"] = np.float32(camera.range_max)
    if floor_range_max is not None:
        arrays["range_max"] = np.float32(max(float(arrays["range_max"]), floor_range_max))
    atomic_write_with(npz_path, lambda handle: np.savez_compressed(handle, **arrays))
    ids, counts = np.unique(labels, return_counts=True)
    return {
        "frames": T,
        "columns": camera.width,
        "seconds": round(seconds, 3),
        "fps": round(T / max(seconds, 1e-9), 2),
        "device": str(dev),
        "network_input": None if from_labels else list(network_input),
        "label_counts": {int(i): int(c) for i, c in zip(ids, counts, strict=True)},
        "min_confidence": None if from_labels else min_confidence,
        "abstained_columns": abstained,
    }
