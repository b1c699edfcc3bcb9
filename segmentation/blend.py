"""Blend two networks in weight space: ``(1 - alpha) * A + alpha * B`` per tensor.

    python -m segmentation.blend A.pt B.pt --alpha 0.5 OUT.pt [--storage int8]

When B was fine-tuned from A (a warm start), the two lie in one basin of the loss and
the weights on the line between them are networks too. Fine-tuning on a shifted data
set tends to gain on that set and lose on the old one; points between often keep most
of both (Wortsman et al., "Robust fine-tuning of zero-shot models", CVPR 2022, which
calls it WiSE-FT). Every floating tensor is blended, BatchNorm's running mean and
variance included; integer tensors (BatchNorm's step counter) are taken from A. Both
files must hold the same network (config and tensor shapes).

Blended BatchNorm statistics are not those of the blended network: its activations
have other means and variances than either end's (Jordan et al., "REPAIR", ICLR 2023).
``--recalibrate N`` therefore recomputes them, as one cumulative average over renders
of ``N`` generated training-range buildings and ``N`` office wings (8 frames each, camera
at 0.4-1.6 m; seeds that no training stage drew, see ``RECALIBRATION_SEED``), with
``--look-variety`` of their styles in the extra looks of training.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch
from torch import nn

from sedar_jax.errors import InputError, run_main
from segmentation.data import (
    CORRIDOR_TRAIN_SEED_BASE,
    TRAIN_SEED_BASE,
    corridor_maps,
    generated_maps,
    render_set,
)
from segmentation.model import UNet
from segmentation.weights_io import STORAGES, load_model, save_weights, weights_record

#: Training stages draw buildings from ``TRAIN_SEED_BASE + stage_seed * 100_000``; stages
#: 1-12 used stage seeds up to 16 (10 and 15 fall on the test and validation seeds).
RECALIBRATION_SEED = 19


def blend_state(
    a: dict[str, torch.Tensor], b: dict[str, torch.Tensor], alpha: float
) -> dict[str, torch.Tensor]:
    """The state_dict ``(1 - alpha) * a + alpha * b`` over floating tensors (integer ones from ``a``).

    Raises:
        ValueError: the two hold different keys or shapes, or ``alpha`` is outside [0, 1].
    """
    if not 0.0 <= alpha <= 1.0:
        raise ValueError(f"alpha must lie in [0, 1], got {alpha}")
    if a.keys() != b.keys():
        raise ValueError(f"the networks hold different tensors: {sorted(a.keys() ^ b.keys())[:3]}")
    out = {}
    for key, va in a.items():
        vb = b[key]
        if va.shape != vb.shape:
            raise ValueError(f"{key}: shapes {tuple(va.shape)} and {tuple(vb.shape)} differ")
        out[key] = torch.lerp(va.float(), vb.float(), alpha) if va.is_floating_point() else va.clone()
    return out


def blend_models(a: UNet, b: UNet, alpha: float) -> UNet:
    """A new network (eval mode) with ``a``'s config and the blended weights."""
    if a.config != b.config:
        raise ValueError(f"configs differ: {a.config} and {b.config}")
    model = UNet(a.config)
    model.load_state_dict(blend_state(a.state_dict(), b.state_dict(), alpha))
    return model.eval()


def recalibrate_batchnorm(model: nn.Module, rgb: np.ndarray, batch_size: int = 32) -> nn.Module:
    """Recompute every BatchNorm's running mean and variance of ``model`` (in place) as
    the plain average over the frames u8[N, H, W, 3] and their mirror images (the
    network labels both); the learnt weights are untouched. Returns ``model`` in eval mode."""
    norms = [m for m in model.modules() if isinstance(m, nn.modules.batchnorm._BatchNorm)]
    momenta = [m.momentum for m in norms]
    for m in norms:
        m.reset_running_stats()
        m.momentum = None  # cumulative average over the batches
    model.eval()
    for m in norms:
        m.train()
    try:
        with torch.no_grad():
            for start in range(0, len(rgb), batch_size):
                x = torch.from_numpy(np.ascontiguousarray(rgb[start : start + batch_size]))
                x = x.permute(0, 3, 1, 2).float()
                model(torch.cat([x, x.flip(-1)]))
    finally:
        for m, momentum in zip(norms, momenta, strict=True):
            m.momentum = momentum
    return model.eval()


def recalibration_frames(buildings: int, look_variety: float) -> np.ndarray:
    """u8[16 * buildings, 120, 160, 3]: training-style renders for :func:`recalibrate_batchnorm`."""
    seed = RECALIBRATION_SEED * 100_000
    maps = generated_maps(TRAIN_SEED_BASE + seed, buildings)
    maps += corridor_maps(CORRIDOR_TRAIN_SEED_BASE + seed, buildings)
    frames = render_set(
        maps,
        8,
        seed=RECALIBRATION_SEED + 1,
        height_range=(0.4, 1.6),
        along_corridor_prob=0.5,
        with_depth=False,
        look_variety=look_variety,
    )
    return frames.rgb


def main(argv: list[str] | None = None) -> None:
    """Write the blend of two weight files (sidecar records both sources and alpha)."""
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("a", help="first weights file (alpha 0)")
    ap.add_argument("b", help="second weights file (alpha 1)")
    ap.add_argument("out")
    ap.add_argument("--alpha", type=float, required=True, help="share of B, in [0, 1]")
    ap.add_argument("--storage", choices=STORAGES, default="int8")
    ap.add_argument(
        "--recalibrate",
        type=int,
        default=0,
        metavar="N",
        help="recompute BatchNorm statistics on renders of N buildings and N office wings "
        "(0: keep the blended ones)",
    )
    ap.add_argument(
        "--look-variety", type=float, default=0.0, help="share of the --recalibrate styles in the extra looks"
    )
    ap.add_argument("--threads", type=int, default=2)
    args = ap.parse_args(argv)
    if not 0.0 <= args.alpha <= 1.0:
        ap.error(f"--alpha must lie in [0, 1], got {args.alpha}")
    if args.recalibrate < 0:
        ap.error(f"--recalibrate must be 0 or more buildings, got {args.recalibrate}")
    torch.set_num_threads(args.threads)
    model_a, model_b = load_model(args.a), load_model(args.b)
    try:
        model = blend_models(model_a, model_b, args.alpha)
    except ValueError as exc:
        raise InputError(Path(args.b), "", str(exc)) from None
    info = {"blend": {"a": str(args.a), "b": str(args.b), "alpha": args.alpha}}
    if args.recalibrate > 0:
        recalibrate_batchnorm(model, recalibration_frames(args.recalibrate, args.look_variety))
        info["blend"]["batchnorm_recalibrated_on"] = {
            "buildings": args.recalibrate,
            "office_wings": args.recalibrate,
            "seed": RECALIBRATION_SEED,
            "look_variety": args.look_variety,
        }
    info["a_record"], info["b_record"] = weights_record(args.a), weights_record(args.b)
    save_weights(model, args.out, info, storage=args.storage)
    recal = f", BatchNorm recalibrated on {2 * args.recalibrate} buildings" if args.recalibrate else ""
    print(f"wrote {args.out} (alpha {args.alpha}, {args.storage}{recal})")


if __name__ == "__main__":
    run_main(main, "python -m segmentation.blend")
