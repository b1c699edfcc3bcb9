"""Segmentation network speed: frames per second at the default 160 x 120, batch 1 and batched.

    python bench/segmentation_speed.py [--threads 1] [--weights W] [--device cpu]
    python bench/segmentation_speed.py --train-step --threads 2 [--bases 16,24]

Prints one JSON line per batch size, labelling each frame once and, as ``sedar segment``
does by default, with its mirror image too (a figure, never pass/fail). The SeDAR paper's
network took about 120 ms per frame on a GPU. ``--train-step`` instead times one
training step of ``segmentation.train`` (batch 16: forward, cross-entropy, backward,
AdamW) of freshly initialised networks of each ``--bases`` width, in fp32 and under
bfloat16 autocast (``--bf16``).
"""

from __future__ import annotations

import argparse
import json
import platform
import time

import torch

from segmentation.model import SegConfig, UNet, class_scores, num_parameters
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


def time_train_step(
    base: int, bf16: bool, device: torch.device, repeats: int, batch: int = 16, warmup: int = 2
) -> float:
    """Median seconds of one training step on random 160 x 120 frames and labels."""
    torch.manual_seed(0)
    model = UNet(SegConfig(base=base, depth=4, column_context=True)).to(
        device, memory_format=torch.channels_last
    )
    opt = torch.optim.AdamW(model.parameters(), lr=1e-4)
    x = (torch.rand(batch, 3, 120, 160, device=device) * 255).contiguous(memory_format=torch.channels_last)
    y = torch.randint(0, 6, (batch, 120, 160), device=device)
    times = []
    for i in range(warmup + repeats):
        t = time.perf_counter()
        with torch.autocast(device.type, dtype=torch.bfloat16, enabled=bf16):
            logits = model(x)
        loss = torch.nn.functional.cross_entropy(logits.float(), y)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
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
    ap.add_argument("--train-step", action="store_true", help="time training steps instead (see above)")
    ap.add_argument("--bases", default="16,24", help="network widths for --train-step")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    device = pick_device(args.device)
    if args.train_step:
        for base, bf16 in ((int(b), f) for b in args.bases.split(",") for f in (False, True)):
            sec = time_train_step(base, bf16, device, max(3, args.repeats // 4))
            row = {"bench": "segmentation_train_step", "base": base, "bf16": bf16, "batch": 16}
            row |= {"s_per_step": round(sec, 3), "threads": args.threads, "device": str(device)}
            row |= {"cpu": platform.processor() or platform.machine(), "torch": torch.__version__}
            print(json.dumps(row), flush=True)
        return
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
