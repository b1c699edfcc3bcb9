"""Does a learned per-column head read the scanline better than the band vote?

    python bench/column_head.py [--set validation test] [--buildings 700] [--epochs 16]

The "structured per-column outputs" lever of ``segmentation/MODEL_CARD.md``, tried on
the frozen shipped network: instead of the 7-row hard vote around ``cy``
(:func:`segmentation.scanline.extract_scanline`), a small 1-D convolutional head reads
each column's whole vertical profile and its neighbours' and names the column's label
(other, wall, door or window). Per column it sees the network's class probabilities
(with the mirror image, as ``sedar segment`` labels) averaged over 30 bins of 4 rows,
and the mean over the band, the mean and the max over the rows of the 24 channels the
network's last layer reads (half resolution, repeated to full width): 252 numbers.
Four dilated convolutions along the row (kernel 9, dilations 1, 2, 4, 8) give it the
whole 160-column width as context.

The head trains on training-style renders of buildings and office wings that no
training stage drew (generator seeds 400,000 and 2,400,000 on, 6 frames each, camera
at 0.4-1.6 m), ``--epochs`` passes with mirror flips, AdamW with a one-cycle learning
rate, a fixed seed. It is scored against the band vote on the frames of
``bench/scanline_rules.py``: the training script's validation buildings (``--set
validation``, the default) and/or ``segmentation.evaluate``'s test buildings (``--set
test``), at 1.0 m. Prints one JSON line per frame set: both scanline accuracies (the
truth is the 7-row vote on the ground-truth image, as in ``segmentation.evaluate``).
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np
import torch
from scanline_rules import VOTING_CLASSES, frame_sets, scanline_labels
from torch import nn

from segmentation.camera import Camera
from segmentation.data import (
    CORRIDOR_TRAIN_SEED_BASE,
    TRAIN_SEED_BASE,
    corridor_maps,
    generated_maps,
    render_set,
)
from segmentation.model import UNet, predict_classes
from segmentation.weights_io import load_model

#: training stages draw buildings from TRAIN_SEED_BASE + stage_seed * 100_000; 4 is one no stage used
HEAD_SEED = 4
PROFILE_BINS = 30


@torch.no_grad()
def column_features(model: UNet, rgb: np.ndarray, batch: int = 32) -> np.ndarray:
    """f16[N, F, W] per-column inputs of the head for u8[N, H, W, 3] frames (see the
    module docstring; F = 6 * 30 + 3 * 24 for the shipped network at 160 x 120)."""
    captured: dict[str, torch.Tensor] = {}
    hook = model.head.register_forward_hook(lambda _m, inputs, _o: captured.__setitem__("x", inputs[0]))
    out = []
    try:
        for start in range(0, len(rgb), batch):
            x = torch.from_numpy(np.ascontiguousarray(rgb[start : start + batch])).permute(0, 3, 1, 2).float()
            probs = model(x).softmax(1)
            feats = captured["x"]
            probs = (probs + model(x.flip(-1)).softmax(1).flip(-1)) / 2
            feats = (feats + captured["x"].flip(-1)) / 2
            n, c, h, w = probs.shape
            profile = probs.reshape(n, c, PROFILE_BINS, h // PROFILE_BINS, w).mean(3).reshape(n, -1, w)
            centre = feats.shape[2] // 2
            band = feats[:, :, centre - 2 : centre + 2].mean(2)
            summary = torch.cat([band, feats.mean(2), feats.amax(2)], 1)
            summary = summary.repeat_interleave(w // feats.shape[3], dim=2)
            out.append(torch.cat([profile, summary], 1).half().numpy())
    finally:
        hook.remove()
    return np.concatenate(out)


class ColumnHead(nn.Module):
    """f[N, F, W] column features -> logits f32[N, 4, W] (other, wall, door, window)."""

    def __init__(self, features: int, hidden: int = 128, kernel: int = 9) -> None:
        super().__init__()
        layers: list[nn.Module] = [nn.Conv1d(features, hidden, 1), nn.BatchNorm1d(hidden), nn.ReLU()]
        for dilation in (1, 2, 4, 8):
            pad = dilation * (kernel // 2)
            layers += [nn.Conv1d(hidden, hidden, kernel, padding=pad, dilation=dilation)]
            layers += [nn.BatchNorm1d(hidden), nn.ReLU()]
        layers.append(nn.Conv1d(hidden, VOTING_CLASSES, 1))
        self.net = nn.Sequential(*layers)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.net(x)


@torch.no_grad()
def head_labels(head: ColumnHead, feats: np.ndarray) -> np.ndarray:
    """u8[N, W]: the head's labels, its output averaged with that of the mirrored row."""
    head.eval()
    out = []
    for start in range(0, len(feats), 256):
        x = torch.from_numpy(feats[start : start + 256]).float()
        probs = head(x).softmax(1) + head(x.flip(-1)).softmax(1).flip(-1)
        out.append(probs.argmax(1).to(torch.uint8).numpy())
    return np.concatenate(out)


def train_head(
    feats: np.ndarray, truth: np.ndarray, epochs: int, seed: int = 0, hidden: int = 128
) -> ColumnHead:
    """A :class:`ColumnHead` of ``hidden`` channels fitted to ``truth`` (u8[N, W], labels
    0-3) by cross-entropy on ``feats`` (f16[N, F, W])."""
    torch.manual_seed(seed)
    head = ColumnHead(feats.shape[1], hidden)
    batch = 64
    steps = epochs * (len(feats) // batch)
    opt = torch.optim.AdamW(head.parameters(), lr=2e-3, weight_decay=1e-3)
    schedule = torch.optim.lr_scheduler.OneCycleLR(opt, 2e-3, total_steps=steps)
    x_all = torch.from_numpy(feats)
    y_all = torch.from_numpy(truth.astype(np.int64))
    for epoch in range(epochs):
        head.train()
        order = torch.randperm(len(x_all))
        for i in range(len(x_all) // batch):
            idx = order[i * batch : (i + 1) * batch]
            x, y = x_all[idx].float(), y_all[idx]
            if torch.rand(()) < 0.5:
                x, y = x.flip(-1), y.flip(-1)
            loss = nn.functional.cross_entropy(head(x), y)
            opt.zero_grad()
            loss.backward()
            opt.step()
            schedule.step()
        print(f"epoch {epoch + 1}/{epochs}: loss {loss.item():.3f}", file=sys.stderr, flush=True)
    return head


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--set", choices=("validation", "test"), nargs="+", default=["validation"])
    ap.add_argument("--buildings", type=int, default=700, help="training buildings and as many office wings")
    ap.add_argument("--epochs", type=int, default=16)
    ap.add_argument("--threads", type=int, default=2)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    camera = Camera.kinect(160, 120)
    model = load_model(None)
    t0 = time.time()
    seed = HEAD_SEED * 100_000
    train_sets = [
        render_set(generated_maps(TRAIN_SEED_BASE + seed, args.buildings), 6, 40, camera, (0.4, 1.6)),
        render_set(
            corridor_maps(CORRIDOR_TRAIN_SEED_BASE + seed, args.buildings),
            6,
            41,
            camera,
            (0.4, 1.6),
            along_corridor_prob=0.5,
        ),
    ]
    feats = np.concatenate([column_features(model, s.rgb) for s in train_sets])
    truth = np.concatenate([scanline_labels(s.labels, camera, 7) for s in train_sets])
    print(f"{len(feats)} training frames in {time.time() - t0:.0f} s", file=sys.stderr)
    head = train_head(feats, truth, args.epochs)
    sets = [(which, name, frames) for which in args.set for name, frames in frame_sets(which, camera).items()]
    for which, name, frames in sets:
        scan_truth = scanline_labels(frames.labels, camera, 7)
        vote = scanline_labels(predict_classes(model, frames.rgb, flip=True), camera, 7)
        learned = head_labels(head, column_features(model, frames.rgb))
        line = {
            "set": which,
            "frames": name,
            "num_frames": len(frames.rgb),
            "band_vote": round(float((vote == scan_truth).mean()), 4),
            "column_head": round(float((learned == scan_truth).mean()), 4),
            "training_frames": len(feats),
            "epochs": args.epochs,
        }
        print(json.dumps(line), flush=True)
    print(f"done in {time.time() - t0:.0f} s", file=sys.stderr)


if __name__ == "__main__":
    main()
