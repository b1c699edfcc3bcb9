"""A compact U-Net (Ronneberger et al. 2015) for the six image classes of SeDAR.

The paper used a SegNet-style encoder-decoder; this is the same family made small
enough for a CPU: ``depth`` stride-2 stages of two 3x3 conv + BatchNorm + ReLU blocks,
bilinear upsampling and skip concatenation on the way back. Input is u8-range RGB
(float, 0..255) in NCHW; output is per-pixel logits f32[N, num_classes, H, W] at the
input size (any H, W; sizes not divisible by 2**depth are padded internally).
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import asdict, dataclass

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn


@dataclass(frozen=True)
class SegConfig:
    """Shape-changing knobs of the network.

    Attributes:
        num_classes: output classes (0 other, 1 wall, 2 door, 3 window, 4 floor, 5 ceiling).
        base: channels of the first stage; stage i has base * 2**i.
        depth: number of stride-2 downsampling stages.
        in_channels: 3 for RGB.
        stem_stride: 2 runs the whole network at half resolution (a strided first conv,
            logits upsampled bilinearly at the end): about 4x cheaper, edges within a pixel.
        column_context: give every decoder stage a per-column summary (mean and max over
            the rows, mixed along the row by a 1 x 5 conv) broadcast back over the column.
            The camera's axis is horizontal and every map surface vertical, so a column is
            one surface seen from floor to ceiling: door or window is a property of the
            whole column, which this lets the network vote on.
    """

    num_classes: int = 6
    base: int = 16
    depth: int = 4
    in_channels: int = 3
    stem_stride: int = 2
    column_context: bool = False

    def to_dict(self) -> dict:
        return asdict(self)


def _block(cin: int, cout: int, stride: int = 1) -> nn.Sequential:
    return nn.Sequential(
        nn.Conv2d(cin, cout, 3, stride=stride, padding=1, bias=False),
        nn.BatchNorm2d(cout),
        nn.ReLU(inplace=True),
        nn.Conv2d(cout, cout, 3, padding=1, bias=False),
        nn.BatchNorm2d(cout),
        nn.ReLU(inplace=True),
    )


class ColumnContext(nn.Module):
    """x -> cat(x, broadcast(f(mean_rows(x), max_rows(x)))) with ``cout`` extra channels."""

    def __init__(self, cin: int, cout: int) -> None:
        super().__init__()
        self.mix = nn.Sequential(
            nn.Conv2d(2 * cin, cout, (1, 5), padding=(0, 2), bias=False),
            nn.BatchNorm2d(cout),
            nn.ReLU(inplace=True),
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        col = torch.cat([x.mean(2, keepdim=True), x.amax(2, keepdim=True)], dim=1)
        return torch.cat([x, self.mix(col).expand(-1, -1, x.shape[2], -1)], dim=1)


class UNet(nn.Module):
    """Encoder-decoder with skips; ``forward(rgb) -> logits``.

    Args:
        config: the network's shape.
    """

    def __init__(self, config: SegConfig = SegConfig()) -> None:
        super().__init__()
        self.config = config
        widths = [config.base * 2**i for i in range(config.depth + 1)]
        self.stem = _block(config.in_channels, widths[0], config.stem_stride)
        self.down = nn.ModuleList(_block(widths[i], widths[i + 1]) for i in range(config.depth))
        ctx = [widths[i + 1] // 2 if config.column_context else 0 for i in range(config.depth)]
        self.context = nn.ModuleList(
            ColumnContext(widths[i + 1], ctx[i]) if config.column_context else nn.Identity()
            for i in reversed(range(config.depth))
        )
        self.up = nn.ModuleList(
            _block(widths[i + 1] + ctx[i] + widths[i], widths[i]) for i in reversed(range(config.depth))
        )
        self.head = nn.Conv2d(widths[0], config.num_classes, 1)
        self.register_buffer("mean", torch.tensor([0.45, 0.45, 0.45]).view(1, 3, 1, 1) * 255.0)
        self.register_buffer("std", torch.tensor([0.25, 0.25, 0.25]).view(1, 3, 1, 1) * 255.0)

    def forward(self, rgb: torch.Tensor) -> torch.Tensor:
        """rgb: f32[N, 3, H, W] in 0..255 -> logits f32[N, num_classes, H, W]."""
        _n, _, h, w = rgb.shape
        mult = 2**self.config.depth * self.config.stem_stride
        ph, pw = (-h) % mult, (-w) % mult
        x = (rgb - self.mean) / self.std
        if ph or pw:
            x = F.pad(x, (0, pw, 0, ph), mode="replicate")
        skips = []
        x = self.stem(x)
        for down in self.down:
            skips.append(x)
            x = down(F.max_pool2d(x, 2))
        for context, up in zip(self.context, self.up, strict=True):
            skip = skips.pop()
            x = F.interpolate(context(x), size=skip.shape[-2:], mode="bilinear", align_corners=False)
            x = up(torch.cat([x, skip], dim=1))
        logits = self.head(x)
        if self.config.stem_stride != 1:
            logits = F.interpolate(
                logits, scale_factor=self.config.stem_stride, mode="bilinear", align_corners=False
            )
        return logits[:, :, :h, :w]


def num_parameters(model: nn.Module) -> int:
    """Number of trainable parameters."""
    return sum(p.numel() for p in model.parameters() if p.requires_grad)


def class_scores(model: nn.Module, rgb: torch.Tensor, flip: bool = False) -> torch.Tensor:
    """f32[N, C, H, W] per-pixel class scores whose argmax is the label: the logits, or
    with ``flip`` the sum of the softmax outputs on ``rgb`` and on its mirror image
    (mirrored back)."""
    if not flip:
        return model(rgb)
    return model(rgb).softmax(1) + model(rgb.flip(-1)).softmax(1).flip(-1)


def _batched_scores(
    model: nn.Module, rgb: np.ndarray, device: torch.device | None, batch_size: int, flip: bool
) -> Iterator[torch.Tensor]:
    """:func:`class_scores` of u8[N, H, W, 3] images, ``batch_size`` at a time, in eval mode
    on ``device`` (default: where the weights are)."""
    model.eval()
    device = next(model.parameters()).device if device is None else device
    for start in range(0, len(rgb), batch_size):
        chunk = np.ascontiguousarray(rgb[start : start + batch_size])
        x = torch.from_numpy(chunk).to(device).permute(0, 3, 1, 2).float()
        yield class_scores(model, x, flip)


@torch.no_grad()
def predict_probabilities(
    model: UNet,
    rgb: np.ndarray,
    device: torch.device | None = None,
    batch_size: int = 32,
    flip: bool = False,
) -> np.ndarray:
    """f32[N, C, H, W] per-pixel class probabilities (softmax; with ``flip`` the mean of
    the frame's and its mirror image's) of u8[N, H, W, 3] RGB images. Their argmax is
    :func:`predict_classes`'s label."""
    out = [
        (scores / 2 if flip else scores.softmax(1)).float().cpu().numpy()
        for scores in _batched_scores(model, rgb, device, batch_size, flip)
    ]
    if not out:
        return np.zeros((0, model.config.num_classes, *rgb.shape[1:3]), np.float32)
    return np.concatenate(out)


@torch.no_grad()
def predict_classes(
    model: nn.Module,
    rgb: np.ndarray,
    device: torch.device | None = None,
    batch_size: int = 32,
    flip: bool = False,
) -> np.ndarray:
    """u8[N, H, W] most likely class per pixel of u8[N, H, W, 3] RGB images.

    Runs ``model`` in eval mode on ``device`` (default: where its weights are) in batches
    of ``batch_size``. ``flip`` also labels each image mirrored left to right and
    averages the two softmax outputs (test-time augmentation: twice the work; the
    scenes have no handedness, and on the test renders it raised the mean IoU and the
    scanline accuracy by 1-2 points, segmentation/MODEL_CARD.md).
    """
    out = [
        scores.argmax(1).to(torch.uint8).cpu().numpy()
        for scores in _batched_scores(model, rgb, device, batch_size, flip)
    ]
    if not out:
        return np.zeros((0, *rgb.shape[1:3]), np.uint8)
    return np.concatenate(out)
