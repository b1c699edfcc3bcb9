"""Score the segmentation network on renders of buildings it never saw.

    python -m segmentation.evaluate [--weights W] [--json out.json]

Test buildings: ``--generated`` buildings from ``EVAL_SEED_BASE`` (the training script
uses other seeds) and every real floorplan in ``shared/data/floorplans`` (CubiCasa5k,
R2V, ZInD conversions; never used in training); these two make the ``all`` set. Apart
from it, ``--corridor`` office wings from ``CORRIDOR_EVAL_SEED_BASE``, half of their
frames looking along a corridor (the views of a robot driving through an office), and
``--door-closeups`` frames per generated test building taken just in front of a door
(a robot about to drive through it; the door fills most of the frame). Each is
rendered with a fresh random appearance, camera at 1.0 m, half the frames aimed at a
door or window (as in training). Prints per-class IoU, the mean IoU over
wall/door/window, pixel accuracy and the scanline label accuracy (band vote, see
:mod:`segmentation.scanline`), for the generated and the real buildings separately and
together, and for the two sets apart, as JSON. Each frame is labelled as ``sedar
segment`` labels it: the network's output averaged with that of the mirrored frame
(``--no-flip``: once).

One draw renders each test building with two random looks, so the 12 real floorplans
get 24 looks in all, and a few hard ones move the set's score by several points
(MODEL_CARD "Appearance draws"). ``--draws N`` renders every set N times with fresh
looks and poses (draw 0 is the one draw of before) and scores the N draws pooled,
with each draw's scores beside them.

``--colour-baseline`` also scores a per-pixel colour-only classifier (the majority class
of each RGB bin, 32 levels per channel, fitted on renders of training buildings): the
renders vary appearance enough that colour alone must not separate the classes.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
import torch
import yaml

from sedar_jax.errors import InputError, run_main
from segmentation.camera import Camera, parse_image_size
from segmentation.data import (
    CORRIDOR_EVAL_SEED_BASE,
    EVAL_SEED_BASE,
    TRAIN_SEED_BASE,
    RenderedSet,
    corridor_maps,
    generated_maps,
    real_maps,
    render_set,
)
from segmentation.metrics import (
    SEMANTIC,
    confusion,
    iou,
    label_confusion,
    scanline_accuracy,
    selective_scanline_accuracy,
)
from segmentation.render import CLASS_NAMES, MAX_CAMERA_HEIGHT_M, MIN_CAMERA_HEIGHT_M, NUM_CLASSES
from segmentation.scanline import band_rows
from segmentation.segment import label_frames
from segmentation.weights_io import DEFAULT_WEIGHTS, load_model

EVAL_SEED = 12345
#: draw k of ``--draws`` renders its sets with the seeds of draw 0 plus k times this
DRAW_SEED_STEP = 1000
#: thresholds at which ``scanline_selective`` reports what --min-confidence would keep
CONFIDENCE_STEPS = tuple(round(0.5 + 0.05 * i, 2) for i in range(10))


def scores(truth: np.ndarray, pred: np.ndarray, camera: Camera) -> dict:
    """Per-class IoU, mean IoU over wall/door/window and over all classes, pixel and scanline accuracy."""
    _, scan_conf = scanline_accuracy(truth, pred, camera)
    return scores_from_confusions(confusion(truth, pred), scan_conf, len(truth))


def scores_from_confusions(conf: np.ndarray, scan_conf: np.ndarray, frames: int) -> dict:
    """:func:`scores` from the pixel and scanline confusions (i64[C, C], summed over any
    number of frame sets)."""
    ious = iou(conf)
    scan_acc = float(np.trace(scan_conf) / max(scan_conf.sum(), 1))
    scan_ious = iou(scan_conf)
    return {
        "frames": frames,
        "iou": {CLASS_NAMES[c]: round(float(ious[c]), 4) for c in range(NUM_CLASSES)},
        "miou_wall_door_window": round(float(np.nanmean(ious[list(SEMANTIC)])), 4),
        "miou_all": round(float(np.nanmean(ious)), 4),
        "pixel_accuracy": round(float(np.trace(conf) / conf.sum()), 4),
        "scanline_accuracy": round(scan_acc, 4),
        "scanline_iou": {CLASS_NAMES[c]: round(float(scan_ious[c]), 4) for c in (0, *SEMANTIC)},
        "label_confusion": label_confusion(scan_conf),
    }


def write_confusion_yaml(path: str, scored: dict, result: dict) -> None:
    """Write ``scored``'s scanline label confusion as a filter settings file."""
    header = (
        f"# P(observed | true) of the scanline labels of {result['weights']} weights on "
        f"{scored['frames']} unseen test frames\n# (python -m segmentation.evaluate); "
        "for sedar localise --config (merge with other settings as needed)\n"
    )
    with open(path, "w") as handle:
        handle.write(header + yaml.safe_dump({"label_confusion": scored["label_confusion"]}, sort_keys=False))


def colour_classifier(train: RenderedSet, levels: int = 32) -> np.ndarray:
    """u8[levels**3]: majority class of each quantised RGB bin over ``train`` (global majority if empty)."""
    q = (train.rgb.astype(np.int64) * levels) // 256
    bins = (q[..., 0] * levels + q[..., 1]) * levels + q[..., 2]
    counts = np.zeros((levels**3, NUM_CLASSES), np.int64)
    np.add.at(counts, (bins.ravel(), train.labels.ravel().astype(np.int64)), 1)
    table = counts.argmax(1)
    table[counts.sum(1) == 0] = int(np.bincount(train.labels.ravel(), minlength=NUM_CLASSES).argmax())
    return table.astype(np.uint8)


def colour_predict(table: np.ndarray, rgb: np.ndarray, levels: int = 32) -> np.ndarray:
    """u8[N, H, W]: the colour-only classifier's labels."""
    q = (rgb.astype(np.int64) * levels) // 256
    return table[(q[..., 0] * levels + q[..., 1]) * levels + q[..., 2]]


def _image_size(text: str) -> tuple[int, int]:
    """argparse type: :func:`parse_image_size`, its error as argparse's."""
    try:
        return parse_image_size(text)
    except InputError as exc:
        raise argparse.ArgumentTypeError(exc.problem) from None


def train_fit(model: torch.nn.Module, weights: str | None, count: int, camera: Camera, flip: bool) -> dict:
    """Scores on the first ``count`` generated buildings of the weights' last training
    run, each frame as that run rendered it (the render is sequential in one seeded
    generator, so a prefix of the buildings gives the same frames)."""
    sidecar = Path(weights).with_suffix(".json") if weights else DEFAULT_WEIGHTS.with_suffix(".json")
    try:
        run = json.loads(sidecar.read_text())["args"]
        seed, frames = int(run["seed"]), int(run["frames_per_building"])
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise InputError(sidecar, "args", f"no training record to rebuild its frames from ({exc})") from None
    buildings = min(count, int(run.get("buildings", count)))
    maps = generated_maps(TRAIN_SEED_BASE + seed * 100_000, buildings, float(run.get("wide_doors", 0.0)))
    heights = tuple(run.get("height_range", (0.85, 1.2)))  # runs before the option: the default
    closeups = float(run.get("door_closeups", 0.0))
    looks = float(run.get("look_variety", 0.0))
    fit = render_set(
        maps,
        frames,
        seed=seed,
        camera=camera,
        height_range=heights,
        door_closeup_prob=closeups,
        look_variety=looks,
    )
    pred = label_frames(model, fit.rgb, camera, torch.device("cpu"), flip=flip)
    return {"seed": seed, **scores(fit.labels, pred, camera)}


def render_draw(
    args: argparse.Namespace,
    camera: Camera,
    maps: tuple[list, list, list],
    seed: int,
) -> dict[str, RenderedSet]:
    """One appearance draw of the test sets, by name: "generated", "real" (when there are
    real floorplans and ``--real-frames``), "corridor" and "door_closeups" (when asked
    for). ``seed`` seeds the generated buildings' looks and poses; the other sets use
    ``seed + 1``, ``+ 3`` and ``+ 4`` (``seed = EVAL_SEED``: the frames of before draws
    existed)."""
    generated, reals, corridors = maps
    heights = (args.camera_height, args.camera_height)
    sets = {"generated": render_set(generated, args.frames, seed, camera, height_range=heights)}
    if reals and args.real_frames > 0:
        sets["real"] = render_set(reals, args.real_frames, seed + 1, camera, height_range=heights)
    if corridors:
        sets["corridor"] = render_set(
            corridors, args.frames, seed + 3, camera, height_range=heights, along_corridor_prob=0.5
        )
    if args.door_closeups > 0:
        sets["door_closeups"] = render_set(
            generated, args.door_closeups, seed + 4, camera, height_range=heights, door_closeup_prob=1.0
        )
    return sets


def per_draw_summary(truth: np.ndarray, pred: np.ndarray, camera: Camera) -> dict[str, float]:
    """mIoU over wall/door/window and scanline accuracy of one draw's frames."""
    scored = scores(truth, pred, camera)
    return {k: scored[k] for k in ("miou_wall_door_window", "scanline_accuracy")}


def _positive_int(text: str) -> int:
    """argparse type: an integer of at least 1."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1, got {value}")
    return value


def _camera_height(text: str) -> float:
    """argparse type: a camera height in metres the renderer can build rooms around."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected metres, got {text!r}") from None
    if not MIN_CAMERA_HEIGHT_M <= value <= MAX_CAMERA_HEIGHT_M:
        raise argparse.ArgumentTypeError(
            f"{value} m is outside {MIN_CAMERA_HEIGHT_M}-{MAX_CAMERA_HEIGHT_M} m "
            "(doors, windows and ceilings are drawn around the camera)"
        )
    return value


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--weights", default=None, help="weights file (default: the shipped weights)")
    ap.add_argument("--generated", type=int, default=24, help="unseen generated buildings")
    ap.add_argument("--frames", type=int, default=12, help="frames per generated building")
    ap.add_argument("--real-frames", type=int, default=24, help="frames per real floorplan")
    ap.add_argument(
        "--corridor",
        type=int,
        default=12,
        help="unseen corridor buildings (office wings), scored apart from the other sets (0: none)",
    )
    ap.add_argument(
        "--door-closeups",
        type=int,
        default=0,
        metavar="N",
        help="also score N frames per unseen generated building taken 0.1-0.9 m in front of a door, "
        "facing it (a robot about to drive through; render.approach_doors), apart from the other sets",
    )
    ap.add_argument("--colour-baseline", action="store_true", help="also score a colour-only classifier")
    ap.add_argument(
        "--train-fit",
        type=int,
        default=0,
        metavar="N",
        help="also score the first N generated buildings the weights were trained on, rendered as "
        "training rendered them (seed and frames from the weights' sidecar): how well the network "
        "fits its own data, against the unseen buildings (underfitting or overfitting)",
    )
    ap.add_argument(
        "--no-flip",
        dest="flip",
        action="store_false",
        help="label each frame once (default: average it with its mirror image, as sedar segment does)",
    )
    ap.add_argument(
        "--image-size",
        type=_image_size,
        default=(160, 120),
        metavar="WxH",
        help="render the test frames at this size (58 degrees across; default 160x120, the training size)",
    )
    ap.add_argument(
        "--native-size",
        dest="rescale",
        action="store_false",
        help="feed frames of another size as they are (default: resized to the training pixel size, "
        "as sedar segment does)",
    )
    ap.add_argument(
        "--camera-height",
        type=_camera_height,
        default=1.0,
        metavar="M",
        help="camera height of every test frame, metres (default 1.0; the heights the weights were trained "
        "at are in their sidecar, args.height_range, 0.85-1.2 when absent)",
    )
    ap.add_argument(
        "--draws",
        type=_positive_int,
        default=1,
        metavar="N",
        help="render the test sets N times with fresh looks and poses (seeds EVAL_SEED + 1000 k; k = 0 is "
        "the one draw of before) and score them pooled, with each draw's mIoU and scanline accuracy "
        "(per_draw): one draw gives the real floorplans only 24 looks",
    )
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--json", default=None, help="also write the results here")
    ap.add_argument(
        "--confusion-yaml",
        default=None,
        help="write the scanline label confusion of all test frames here, as the filter's "
        "label_confusion setting (a config file for sedar localise --config)",
    )
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    camera = Camera.kinect(*args.image_size)
    model = load_model(args.weights)  # before rendering: a bad file fails at once
    t0 = time.time()
    reals = real_maps() if args.real_frames > 0 else []
    test_maps = (
        generated_maps(EVAL_SEED_BASE, args.generated),
        reals,
        corridor_maps(CORRIDOR_EVAL_SEED_BASE, args.corridor),
    )
    rows = band_rows(camera)
    labelled: dict[str, list[tuple[np.ndarray, np.ndarray, np.ndarray]]] = {}
    t_inf, n_frames = 0.0, 0
    for draw in range(args.draws):
        for name, frames in render_draw(args, camera, test_maps, EVAL_SEED + DRAW_SEED_STEP * draw).items():
            t1 = time.time()
            pred, probs = label_frames(
                model,
                frames.rgb,
                camera,
                torch.device("cpu"),
                32,
                args.flip,
                args.rescale,
                probability_rows=rows,
            )
            if name in ("generated", "real"):
                t_inf += time.time() - t1
                n_frames += len(frames.rgb)
            labelled.setdefault(name, []).append((frames.labels, pred, probs))
    result: dict = {
        "weights": args.weights or "shipped",
        "flip": args.flip,
        "image_size": [camera.width, camera.height],
        "camera_height_m": args.camera_height,
        "rescale": args.rescale,
        "draws": args.draws,
    }
    pooled = {name: [np.concatenate(a) for a in zip(*draws, strict=True)] for name, draws in labelled.items()}
    if "real" in pooled:
        pooled["all"] = [np.concatenate(a) for a in zip(pooled["generated"], pooled["real"], strict=True)]
        labelled["all"] = [
            tuple(np.concatenate(a) for a in zip(g, r, strict=True))
            for g, r in zip(labelled["generated"], labelled["real"], strict=True)
        ]
        result["real_buildings"] = [name for name, _ in reals]
    # "all" is generated + real; the corridors and close-ups are scored apart, so that
    # "all" stays the same frames as before they existed
    for name in ("generated", "real", "all", "corridor", "door_closeups"):
        if name not in pooled:
            continue
        truth, pred, probs = pooled[name]
        result[name] = scores(truth, pred, camera)
        if name in ("all", "door_closeups"):
            result[name]["scanline_selective"] = selective_scanline_accuracy(
                truth, pred, probs, camera, CONFIDENCE_STEPS
            )
        if args.draws > 1:
            result[name]["per_draw"] = [per_draw_summary(t, p, camera) for t, p, _ in labelled[name]]
    if args.train_fit > 0:
        result["training_frames"] = train_fit(model, args.weights, args.train_fit, camera, args.flip)
    result["inference_ms_per_frame_batch32"] = round(1000 * t_inf / n_frames, 2)
    if args.colour_baseline:
        fit = render_set(generated_maps(TRAIN_SEED_BASE, 60), 12, EVAL_SEED + 2, camera)
        table = colour_classifier(fit)
        first = render_draw(args, camera, test_maps, EVAL_SEED)
        test_truth = np.concatenate([first[k].labels for k in ("generated", "real") if k in first])
        test_rgb = np.concatenate([first[k].rgb for k in ("generated", "real") if k in first])
        result["colour_only_baseline"] = scores(test_truth, colour_predict(table, test_rgb), camera)
    result["seconds"] = round(time.time() - t0, 1)
    text = json.dumps(result, indent=2)
    print(text)
    if args.json:
        with open(args.json, "w") as handle:
            handle.write(text + "\n")
    if args.confusion_yaml:
        write_confusion_yaml(args.confusion_yaml, result["all" if "all" in result else "generated"], result)
    print(f"evaluated {n_frames} frames in {result['seconds']} s", file=sys.stderr)
    return result


if __name__ == "__main__":
    run_main(main, "python -m segmentation.evaluate")
