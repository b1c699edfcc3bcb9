"""Score the segmentation network on sequences that carry labelled camera frames.

    python -m segmentation.score_sequences SEQ [SEQ ...] [--weights W] [--json OUT]

Each SEQ is a sequence directory with ``camera.yaml``, ``rgb/`` and ``labels/`` (the
optional ground truth of ``shared/spec/dataset-format.md``): frames from your own robot
or from another renderer than the one the network learnt from. Every frame is labelled
as ``sedar segment`` labels it (resized to the training pixel size, averaged with its
mirror image; ``--native-size`` and ``--no-flip`` as there), the ``labels/`` ids are read
by name (the map's wall/door/window, camera.yaml's ``image_classes`` floor/ceiling,
everything else "other"), and the scores of :mod:`segmentation.evaluate` are printed as
JSON: per sequence and pooled over all of them (``all``: pixel and scanline confusions
summed). ``--frames N`` scores every k-th frame so that about N of each sequence count.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import torch

from sedar_jax.errors import InputError, run_main
from segmentation.camera import load_camera
from segmentation.evaluate import scores_from_confusions
from segmentation.metrics import confusion, scanline_accuracy
from segmentation.render import CLASS_NAMES, NUM_CLASSES, OTHER
from segmentation.segment import label_frames, map_classes, pick_device, read_label_frame, read_rgb
from segmentation.weights_io import load_model

_NETWORK_CLASS = {name: cid for cid, name in enumerate(CLASS_NAMES)}


def truth_lut(map_classes_: dict[int, str], image_classes: dict[int, str]) -> np.ndarray:
    """u8[256]: a ``labels/`` id -> the network's class (by name; unnamed ids are other)."""
    lut = np.full(256, OTHER, np.uint8)
    for cid, name in {**map_classes_, **image_classes}.items():
        lut[cid] = _NETWORK_CLASS.get(name, OTHER)
    return lut


def frame_indices(num_frames: int, wanted: int | None) -> np.ndarray:
    """i64[n]: every frame, or evenly strided ones, about ``wanted`` of them."""
    if wanted is None or wanted >= num_frames:
        return np.arange(num_frames)
    return np.arange(0, num_frames, max(1, num_frames // max(wanted, 1)))


def score_sequence(
    model: torch.nn.Module,
    sequence: Path,
    device: torch.device,
    frames: int | None = None,
    flip: bool = True,
    rescale: bool = True,
    batch_size: int = 16,
) -> tuple[np.ndarray, np.ndarray, int]:
    """Pixel and scanline confusions (i64[C, C] each, network class ids) and the number
    of frames scored in one sequence directory."""
    camera, image_classes = load_camera(sequence / "camera.yaml")
    lut = truth_lut(map_classes(sequence / "map.yaml"), image_classes)
    rgb_dir, label_dir = sequence / "rgb", sequence / "labels"
    for folder in (rgb_dir, label_dir):
        if not folder.is_dir():
            raise InputError(sequence, folder.name, "missing: scoring needs rgb/ and labels/ frames")
    names = sorted(p.name for p in rgb_dir.glob("*.png"))
    if not names:
        raise InputError(rgb_dir, "", "no PNG frames")
    conf = np.zeros((NUM_CLASSES, NUM_CLASSES), np.int64)
    scan = np.zeros_like(conf)
    chosen = [names[i] for i in frame_indices(len(names), frames)]
    for start in range(0, len(chosen), batch_size):
        part = chosen[start : start + batch_size]
        rgb = np.stack([read_rgb(rgb_dir / name, camera) for name in part])
        truth = np.stack([lut[read_label_frame(label_dir / name, camera)] for name in part])
        pred = label_frames(model, rgb, camera, device, batch_size, flip=flip, rescale=rescale)
        conf += confusion(truth, pred)
        scan += scanline_accuracy(truth, pred, camera)[1]
    return conf, scan, len(chosen)


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("sequences", nargs="+", type=Path, metavar="SEQ")
    ap.add_argument("--weights", default=None, help="state_dict (default: the shipped weights)")
    ap.add_argument("--frames", type=int, default=None, metavar="N", help="about N frames per sequence")
    ap.add_argument("--no-flip", dest="flip", action="store_false", help="label each frame once")
    ap.add_argument("--native-size", dest="rescale", action="store_false", help="feed frames as they are")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--json", default=None, help="also write the results here")
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    model = load_model(args.weights)
    device = pick_device(None)
    model.to(device)
    result: dict = {"weights": args.weights or "shipped", "sequences": {}}
    total = np.zeros((NUM_CLASSES, NUM_CLASSES), np.int64)
    total_scan = np.zeros_like(total)
    count = 0
    for seq in args.sequences:
        conf, scan, n = score_sequence(model, seq, device, args.frames, args.flip, args.rescale)
        result["sequences"][str(seq)] = scores_from_confusions(conf, scan, n)
        total, total_scan, count = total + conf, total_scan + scan, count + n
        print(f"{seq}: {n} frames", file=sys.stderr)
    result["all"] = scores_from_confusions(total, total_scan, count)
    result["classes"] = list(CLASS_NAMES)
    text = json.dumps(result, indent=1)
    print(text)
    if args.json:
        Path(args.json).write_text(text + "\n")
    return result


if __name__ == "__main__":
    run_main(main, "python -m segmentation.score_sequences")
