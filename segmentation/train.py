"""Train the segmentation network on renders of generated buildings (fixed seed; CPU, or
a GPU when torch sees one).

    python -m segmentation.train --out segmentation/weights/sedar_seg.pt

Renders a pool of frames from ``--buildings`` generated floorplans (seeds from
``TRAIN_SEED_BASE``) and ``--corridor-buildings`` office wings (seeds from
``CORRIDOR_TRAIN_SEED_BASE``), then runs ``--steps`` AdamW steps of class-weighted cross-entropy
with random horizontal flips and a one-cycle learning rate. Validation uses buildings
from ``EVAL_SEED_BASE + 500_000`` (neither trained on nor in ``evaluate``'s set), plus
half as many office wings from ``CORRIDOR_EVAL_SEED_BASE + 500_000`` when corridor
buildings are trained on.
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np
import torch
import torch.nn.functional as F

from sedar_jax.errors import run_main
from segmentation.camera import Camera
from segmentation.data import (
    CORRIDOR_EVAL_SEED_BASE,
    CORRIDOR_TRAIN_SEED_BASE,
    EVAL_SEED_BASE,
    TRAIN_SEED_BASE,
    corridor_maps,
    generated_maps,
    render_set,
)
from segmentation.metrics import SEMANTIC, confusion, iou, scanline_accuracy
from segmentation.model import SegConfig, UNet, num_parameters, predict_classes
from segmentation.render import (
    CLASS_NAMES,
    DOOR,
    MAX_CAMERA_HEIGHT_M,
    MIN_CAMERA_HEIGHT_M,
    NUM_CLASSES,
    OTHER,
    WALL,
    WINDOW,
)
from segmentation.segment import pick_device
from segmentation.weights_io import DEFAULT_WEIGHTS, STORAGES, load_model, save_weights
from segmentation.widen import widen_into


def soft_dice_loss(logits: torch.Tensor, target: torch.Tensor, classes: tuple[int, ...]) -> torch.Tensor:
    """Mean over ``classes`` of 1 - soft Dice, pooled over the batch (a differentiable IoU proxy
    that does not let a rare class drown in the frequent ones)."""
    prob = logits.softmax(1)
    losses = []
    for c in classes:
        p = prob[:, c]
        t = (target == c).float()
        inter = (p * t).sum()
        losses.append(1.0 - (2.0 * inter + 1.0) / (p.sum() + t.sum() + 1.0))
    return torch.stack(losses).mean()


def lr_factor(progress: float, warmup: float = 0.05) -> float:
    """Linear warm-up over ``warmup`` of the run, then cosine decay to 1 % (progress in [0, 1])."""
    progress = min(max(progress, 0.0), 1.0)
    if progress < warmup:
        return 0.01 + 0.99 * progress / warmup
    q = (progress - warmup) / (1.0 - warmup)
    return 0.01 + 0.99 * 0.5 * (1.0 + float(np.cos(np.pi * q)))


def class_weights(labels: np.ndarray, power: float = 0.5) -> torch.Tensor:
    """f32[C]: (median frequency / frequency) ** power, clipped to [0.2, 10]."""
    freq = np.zeros(NUM_CLASSES, np.float64)
    for start in range(0, len(labels), 1024):  # bincount widens to int64: 8 bytes a pixel at once
        freq += np.bincount(labels[start : start + 1024].ravel(), minlength=NUM_CLASSES)
    freq = np.maximum(freq / freq.sum(), 1e-6)
    w = (np.median(freq) / freq) ** power
    return torch.tensor(np.clip(w, 0.2, 10.0), dtype=torch.float32)


@torch.no_grad()
def warm_start(model: UNet, old: UNet) -> None:
    """Copy ``old``'s weights into ``model`` (same depth), preserving its function.

    A wider ``model`` (larger ``base``) gets ``old`` in its first channels
    (:func:`segmentation.widen.widen_into`). Otherwise tensors of equal shape are
    copied. A decoder conv that takes extra column-context channels
    (``column_context``) gets the old kernel for the upsampled and skip inputs and
    zeros for the context inputs, so the new network starts as the old one.
    """
    if model.config.base != old.config.base:
        widen_into(model, old)
        return
    old_state = old.state_dict()
    new_state = model.state_dict()
    for key, value in new_state.items():
        if key not in old_state:
            continue
        src = old_state[key]
        if src.shape == value.shape:
            value.copy_(src)
        elif key.startswith("up.") and key.endswith(".0.weight") and src.shape[1] < value.shape[1]:
            stage = int(key.split(".")[1])
            w_up = model.config.base * 2 ** (model.config.depth - stage)
            extra = value.shape[1] - src.shape[1]
            value.zero_()
            value[:, :w_up] = src[:, :w_up]
            value[:, w_up + extra :] = src[:, w_up:]
        else:
            raise ValueError(f"cannot warm start {key}: {tuple(src.shape)} -> {tuple(value.shape)}")


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", default=str(DEFAULT_WEIGHTS))
    ap.add_argument("--buildings", type=int, default=300)
    ap.add_argument("--frames-per-building", type=int, default=16)
    ap.add_argument(
        "--corridor-buildings",
        type=int,
        default=0,
        help="also render this many corridor buildings (office wings, floorplan.generate_corridor_building)",
    )
    ap.add_argument(
        "--along-corridor",
        type=float,
        default=0.5,
        help="share of a corridor building's frames taken in a corridor, looking along it",
    )
    ap.add_argument(
        "--height-range",
        type=float,
        nargs=2,
        default=(0.85, 1.2),
        metavar=("LO", "HI"),
        help="camera heights of the training (and validation) frames, metres, drawn uniformly per "
        "appearance (default 0.85 1.2)",
    )
    ap.add_argument("--steps", type=int, default=1500)
    ap.add_argument("--batch", type=int, default=16)
    ap.add_argument("--lr", type=float, default=3e-3)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument(
        "--base", type=int, default=None, help="channels of the first stage (default: --init's, else 16)"
    )
    ap.add_argument("--depth", type=int, default=None, help="downsampling stages (default: --init's, else 4)")
    ap.add_argument(
        "--column-context",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="SegConfig.column_context (default: --init's, else off)",
    )
    ap.add_argument("--val-buildings", type=int, default=10)
    ap.add_argument("--log-every", type=int, default=100)
    ap.add_argument(
        "--init", default=None, help="warm start from these weights (same depth; a smaller base is widened)"
    )
    ap.add_argument(
        "--storage",
        choices=STORAGES,
        default="fp16",
        help="how the saved kernels are stored (int8: per-channel, half the size; weights_io)",
    )
    ap.add_argument(
        "--bf16",
        action="store_true",
        help="forward pass in bfloat16 autocast (CPUs with AMX or AVX-512 BF16, GPUs): 1.8x faster "
        "at base 24 on an AMX Xeon; weights, optimiser and loss stay fp32",
    )
    ap.add_argument("--max-minutes", type=float, default=60.0, help="stop early (and save) after this long")
    ap.add_argument("--weight-power", type=float, default=0.5, help="class weights (median freq / freq) ** p")
    ap.add_argument("--dice", type=float, default=0.0, help="soft-Dice weight (other/wall/door/window)")
    ap.add_argument(
        "--time-schedule",
        action="store_true",
        help="warm-up + cosine LR over --max-minutes of wall time (instead of one-cycle over --steps), so a "
        "run cut by the time cap still ends annealed; --steps is then only an upper bound",
    )
    ap.add_argument(
        "--door-closeups",
        type=float,
        default=0.0,
        help="share of the training frames taken 0.1-0.9 m in front of a door, facing it "
        "(render.approach_doors; validation frames never are)",
    )
    ap.add_argument(
        "--look-variety",
        type=float,
        default=0.0,
        help="share of the training styles with the extra looks of render.random_style (glowing "
        "windows, wall textures changing at corners only, more doors without a frame, half of them "
        "in everyday looks; validation frames never have them)",
    )
    ap.add_argument(
        "--wide-doors",
        type=float,
        default=0.0,
        help="chance per interior wall of the generated buildings that its doors are 1.4-4 m wide "
        "(double, sliding, patio doors; floorplan.generate_building); validation buildings never have them",
    )
    ap.add_argument(
        "--device", default=None, help="torch device (default: CUDA when torch sees a GPU, else CPU)"
    )
    args = ap.parse_args(argv)

    if not 0.0 <= args.door_closeups <= 1.0:
        ap.error(f"--door-closeups {args.door_closeups}: expected a share in [0, 1]")
    if not 0.0 <= args.look_variety <= 1.0:
        ap.error(f"--look-variety {args.look_variety}: expected a share in [0, 1]")
    if not 0.0 <= args.wide_doors <= 1.0:
        ap.error(f"--wide-doors {args.wide_doors}: expected a share in [0, 1]")
    lo, hi = args.height_range
    if not MIN_CAMERA_HEIGHT_M <= lo <= hi <= MAX_CAMERA_HEIGHT_M:
        ap.error(
            f"--height-range {lo} {hi}: expected {MIN_CAMERA_HEIGHT_M} <= LO <= HI <= {MAX_CAMERA_HEIGHT_M} m"
        )
    device = pick_device(args.device)
    old = load_model(args.init) if args.init else None  # before rendering: a bad file fails at once
    args.base = args.base or (old.config.base if old else 16)
    args.depth = args.depth or (old.config.depth if old else 4)
    if args.column_context is None:
        args.column_context = old.config.column_context if old else False
    torch.set_num_threads(args.threads)
    torch.manual_seed(args.seed)
    rng = np.random.default_rng(args.seed)
    t0 = time.time()
    maps = generated_maps(TRAIN_SEED_BASE + args.seed * 100_000, args.buildings, args.wide_doors)
    maps += corridor_maps(CORRIDOR_TRAIN_SEED_BASE + args.seed * 100_000, args.corridor_buildings)
    heights = tuple(args.height_range)
    train = render_set(
        maps,
        args.frames_per_building,
        seed=args.seed,
        height_range=heights,
        progress=True,
        along_corridor_prob=args.along_corridor,
        with_depth=False,
        door_closeup_prob=args.door_closeups,
        look_variety=args.look_variety,
    )
    val_maps = generated_maps(EVAL_SEED_BASE + 500_000, args.val_buildings)
    if args.corridor_buildings:
        val_maps += corridor_maps(CORRIDOR_EVAL_SEED_BASE + 500_000, max(1, args.val_buildings // 2))
    val = render_set(
        val_maps, 8, seed=args.seed + 1, height_range=heights, along_corridor_prob=args.along_corridor
    )
    t_render = time.time() - t0
    print(f"rendered {len(train.rgb)} train / {len(val.rgb)} val frames in {t_render:.0f} s", file=sys.stderr)

    config = SegConfig(base=args.base, depth=args.depth, column_context=args.column_context)
    model = UNet(config)
    if old is not None:
        warm_start(model, old)
    model = model.to(device, memory_format=torch.channels_last)
    weights = class_weights(train.labels, args.weight_power).to(device)
    print(f"class weights {[round(float(w), 3) for w in weights]}", file=sys.stderr)
    opt = torch.optim.AdamW(model.parameters(), lr=args.lr, weight_decay=1e-4)
    sched = (
        None
        if args.time_schedule
        else torch.optim.lr_scheduler.OneCycleLR(opt, max_lr=args.lr, total_steps=args.steps, pct_start=0.1)
    )
    n = len(train.rgb)
    t1 = time.time()
    running = 0.0
    step = 0
    for step in range(1, args.steps + 1):
        model.train()
        idx = rng.integers(n, size=args.batch)
        x = torch.from_numpy(train.rgb[idx]).permute(0, 3, 1, 2).float()
        y = torch.from_numpy(train.labels[idx]).long()
        flip = torch.from_numpy(rng.random(args.batch) < 0.5)
        x[flip] = x[flip].flip(-1)
        y[flip] = y[flip].flip(-1)
        x, y = x.to(device), y.to(device)
        if sched is None:
            for group in opt.param_groups:
                group["lr"] = args.lr * lr_factor((time.time() - t1) / 60 / args.max_minutes)
        with torch.autocast(device.type, dtype=torch.bfloat16, enabled=args.bf16):
            logits = model(x.contiguous(memory_format=torch.channels_last))
        logits = logits.float()
        loss = F.cross_entropy(logits, y, weight=weights)
        if args.dice > 0:
            loss = loss + args.dice * soft_dice_loss(logits, y, (OTHER, WALL, DOOR, WINDOW))
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        if sched is not None:
            sched.step()
        running += float(loss.detach())
        if step % args.log_every == 0 or step == args.steps:
            pred = predict_classes(model, val.rgb, device)
            ious = iou(confusion(val.labels, pred))
            miou = float(np.nanmean(ious[list(SEMANTIC)]))
            scan_acc, _ = scanline_accuracy(val.labels, pred, Camera.kinect())
            print(
                json.dumps(
                    {
                        "step": step,
                        "loss": round(running / args.log_every, 4),
                        "val_miou_wdw": round(miou, 4),
                        "val_scanline_acc": round(scan_acc, 4),
                        "lr": float(f"{opt.param_groups[0]['lr']:.3g}"),
                        "val_iou": {CLASS_NAMES[c]: round(float(ious[c]), 3) for c in range(NUM_CLASSES)},
                        "minutes": round((time.time() - t1) / 60, 2),
                    }
                ),
                flush=True,
            )
            running = 0.0
            save_weights(
                model, args.out, {"trained_steps": step, "partial": True, "args": vars(args)}, args.storage
            )
        if (time.time() - t1) / 60 > args.max_minutes:
            print(f"stopping at step {step}: --max-minutes {args.max_minutes} reached", file=sys.stderr)
            break
    t_train = time.time() - t1
    info = {
        "trained_steps": step,
        "init": args.init,
        "args": vars(args),
        "train_frames": int(n),
        "render_seconds": round(t_render, 1),
        "train_seconds": round(t_train, 1),
        "torch": torch.__version__,
        "device": str(device),
        "parameters": num_parameters(model),
    }
    save_weights(model, args.out, info, args.storage)
    print(json.dumps({"saved": args.out, **info}), flush=True)


if __name__ == "__main__":
    run_main(main, "python -m segmentation.train")
