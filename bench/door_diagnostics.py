"""Where does the network miss doors: how wide are the doors, and how far away?

    python bench/door_diagnostics.py [--weights W] [--draws 1 2] [--no-network] [--threads 2]

Part 1 (no network, seconds): the width of every door in the real floorplans
(``shared/data/floorplans``) and in the generated test buildings, with and without
``generate_building(wide_doors=0.3)``, the option the training script's
``--wide-doors`` sets. Part 2: renders ``segmentation.evaluate``'s real and generated
test buildings in the given appearance draws (draw k as ``evaluate --draws``: seeds of
draw 0 plus 1000 k), labels them with the network as ``sedar segment`` does (with the
mirror image), and bins the scanline columns whose true label is door, wall or window
by the true range of the column (metres, planar, from the depth image): the share
labelled right, and the share called wall. Prints one JSON line per building set and
part.
"""

from __future__ import annotations

import argparse
import itertools
import json

import cv2
import numpy as np
import torch

from segmentation.camera import Camera
from segmentation.data import EVAL_SEED_BASE, generated_maps, real_maps
from segmentation.evaluate import DRAW_SEED_STEP, EVAL_SEED, render_draw
from segmentation.render import CEILING, DOOR, FLOOR, WALL, WINDOW
from segmentation.scanline import extract_scanline
from segmentation.segment import label_frames
from segmentation.weights_io import load_model

#: range bins of part 2, metres (2.65 m: nearer than this a 2.1 m door top is above a
#: 1.0 m camera's 45 degree vertical field of view)
RANGE_BINS_M = (0.0, 1.0, 1.5, 2.0, 2.65, 3.5, 5.0, 8.0, 100.0)


def class_id(semantic_map, name: str) -> int:
    """The map's id of class ``name`` (-1 when the map has no such class)."""
    return next((i for i, n in semantic_map.classes.items() if n == name), -1)


def door_widths_m(labels: np.ndarray, resolution: float, door_id: int) -> np.ndarray:
    """f[K]: the long side of each 8-connected region of ``door_id`` in a label grid, metres."""
    doors = (labels == door_id).astype(np.uint8)
    count, _comp, stats, _ = cv2.connectedComponentsWithStats(doors, connectivity=8)
    return np.maximum(stats[1:count, cv2.CC_STAT_WIDTH], stats[1:count, cv2.CC_STAT_HEIGHT]) * resolution


def width_summary(maps: list) -> dict:
    """Door count, median and 90th percentile width (m), share over 1.4 m, door / wall cells
    (classes found by name in each map)."""
    widths = np.concatenate([door_widths_m(m.labels, m.resolution, class_id(m, "door")) for _, m in maps])
    ratio = [
        np.sum(m.labels == class_id(m, "door")) / max(np.sum(m.labels == class_id(m, "wall")), 1)
        for _, m in maps
    ]
    return {
        "doors": int(widths.size),
        "median_m": round(float(np.median(widths)), 2),
        "p90_m": round(float(np.percentile(widths, 90)), 2),
        "over_1.4m": round(float(np.mean(widths > 1.4 + 1e-9)), 3),
        "door_per_wall_cell": round(float(np.mean(ratio)), 3),
    }


def range_binned(truth: np.ndarray, pred: np.ndarray, ranges: np.ndarray) -> dict:
    """Per true class (door, wall, window) and range bin: columns, share right, share called wall."""
    out = {}
    for cls, name in ((DOOR, "door"), (WALL, "wall"), (WINDOW, "window")):
        rows = []
        for lo, hi in itertools.pairwise(RANGE_BINS_M):
            sel = (truth == cls) & (ranges >= lo) & (ranges < hi)
            n = int(sel.sum())
            right = round(float(np.mean(pred[sel] == cls)), 3) if n else None
            wall = round(float(np.mean(pred[sel] == WALL)), 3) if n else None
            rows.append({"range_m": [lo, hi], "columns": n, "right": right, "called_wall": wall})
        out[name] = rows
    return out


def scanline_columns(frames, pred: np.ndarray, camera: Camera) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(true label, predicted label, true range m) of every scanline column of a rendered set."""
    truth, guess, ranges = [], [], []
    for labels, labelled, depth in zip(frames.labels, pred, frames.depth, strict=True):
        lt, _, rt = extract_scanline(labels, camera, depth=depth, ignore=(FLOOR, CEILING))
        lp, _, _ = extract_scanline(labelled, camera, ignore=(FLOOR, CEILING))
        truth.append(lt)
        guess.append(lp)
        ranges.append(rt)
    return np.concatenate(truth), np.concatenate(guess), np.concatenate(ranges)


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--weights", default=None, help="network weights (default: the shipped ones)")
    ap.add_argument("--draws", type=int, nargs="+", default=[1, 2], help="appearance draws of part 2")
    ap.add_argument("--generated", type=int, default=24, help="generated test buildings")
    ap.add_argument("--no-network", action="store_true", help="part 1 only")
    ap.add_argument("--threads", type=int, default=2)
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)

    real = real_maps()
    generated = generated_maps(EVAL_SEED_BASE, args.generated)
    for name, maps in (
        ("real", real),
        ("generated", generated),
        ("generated, wide_doors 0.3", generated_maps(EVAL_SEED_BASE, args.generated, wide_doors=0.3)),
    ):
        print(json.dumps({"part": "door widths", "set": name, **width_summary(maps)}), flush=True)
    if args.no_network:
        return

    camera = Camera.kinect()
    model = load_model(args.weights)
    # the test sets exactly as segmentation.evaluate renders them (its seeds, frames and 1.0 m camera)
    as_evaluate = argparse.Namespace(camera_height=1.0, frames=12, real_frames=24, door_closeups=0)
    columns: dict[str, list] = {"real": [], "generated": []}
    for draw in args.draws:
        drawn = render_draw(as_evaluate, camera, (generated, real, []), EVAL_SEED + DRAW_SEED_STEP * draw)
        for name, frames in drawn.items():
            pred = label_frames(model, frames.rgb, camera, torch.device("cpu"), 32, True)
            columns[name].append(scanline_columns(frames, pred, camera))
    for name, parts in columns.items():
        truth, guess, ranges = (np.concatenate(p) for p in zip(*parts, strict=True))
        door_share = round(float(np.mean(truth == DOOR)), 3)
        record = {"part": "by range", "set": name, "draws": args.draws, "door_share": door_share}
        print(json.dumps({**record, **range_binned(truth, guess, ranges)}), flush=True)


if __name__ == "__main__":
    main()
