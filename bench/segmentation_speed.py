"""Segmentation network speed: frames per second at the default 160 x 120, batch 1 and batched.

    python bench/segmentation_speed.py [--threads 1] [--weights W] [--device cpu]

Prints one JSON line per batch size, labelling each frame once and, as ``sedar segment``
does by default, with its mirror image too (a figure, never pass/fail). The SeDAR paper's
network took about 120 ms per frame on a GPU.
"""

from __future__ import annotations

import argparse
import json
import platform
import time

import torch

from segmentation.model import class_scores, num_parameters
from segmentation.segment import pick_device
from segmentation.weights_io import load_model


def time_batch(
    model: torch.nn.Module,
    batch: int,
    height: int,
    width: int,
    device: torch.device,
    repeats: int,
    warmup: int = 3,
    flip: bool = False,
) -> float:
    """Median seconds to label a u8-range batch (argmax included; ``flip``: also the
    mirrored batch, softmax outputs averaged, as ``sedar segment`` does by default)."""
    x = (torch.rand(batch, 3, height, width, device=device) * 255).floor()
    times = []
    with torch.no_grad():
        for i in range(warmup + repeats):
            if device.type == "cuda":
                torch.cuda.synchronize()
            t = time.perf_counter()
            class_scores(model, x, flip).argmax(1)
            if device.type == "cuda":
                torch.cuda.synchronize()
            if i >= warmup:
                times.append(time.perf_counter() - t)
    return sorted(times)[len(times) // 2]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--weights", default=None)
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--width", type=int, default=160)
    ap.add_argument("--height", type=int, default=120)
    ap.add_argument("--batches", default="1,16")
    ap.add_argument("--repeats", type=int, default=20)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    device = pick_device(args.device)
    model = load_model(args.weights, device)
    for batch, flip in ((int(b), f) for b in args.batches.split(",") for f in (False, True)):
        sec = time_batch(model, batch, args.height, args.width, device, args.repeats, flip=flip)
        print(
            json.dumps(
                {
                    "bench": "segmentation_speed",
                    "batch": batch,
                    "flip": flip,
                    "width": args.width,
                    "height": args.height,
                    "ms_per_frame": round(1000 * sec / batch, 2),
                    "fps": round(batch / sec, 1),
                    "threads": args.threads,
                    "device": str(device),
                    "cpu": platform.processor() or platform.machine(),
                    "parameters": num_parameters(model),
                    "torch": torch.__version__,
                }
            ),
            flush=True,
        )


if __name__ == "__main__":
    main()
