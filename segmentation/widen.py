"""Widen a trained network (more channels per stage) without changing what it computes.

A wider U-Net learns more, but training one from scratch on a CPU throws away every
hour spent on the narrow one. :func:`widen_into` copies the narrow network into the
first channels of each layer of a wider one (same depth, same column context) and sets
every weight *from* a new channel *into* an old one to zero, so the old channels compute
exactly what they did and the output is unchanged. The new channels start from the
wide network's own random initialisation; their outgoing weights start at zero and get
gradients from the first step on, so training grows them into use.

Channel layout of each feature tensor (old index -> new index): a stage's own channels
keep their index; where tensors are concatenated (the decoder input is upsampled +
column context + skip, the column summary is mean + max) each part moves to where that
part starts in the wider network.
"""

from __future__ import annotations

import torch
from torch import nn

from segmentation.model import UNet


def _prefix(count: int) -> list[int]:
    return list(range(count))


def _parts(old_sizes: list[int], new_sizes: list[int]) -> list[int]:
    """Old -> new channel indices of a concatenation of parts (sizes old and new)."""
    out, start = [], 0
    for old, new in zip(old_sizes, new_sizes, strict=True):
        out += [start + j for j in range(old)]
        start += new
    return out


@torch.no_grad()
def _copy_conv(new: nn.Conv2d, old: nn.Conv2d, in_map: list[int], out_map: list[int]) -> None:
    """Old kernel into ``new`` at (out_map, in_map); zero from new inputs to old outputs."""
    rows = torch.tensor(out_map)
    new.weight[rows] = 0.0
    new.weight[rows[:, None], torch.tensor(in_map)[None, :]] = old.weight
    if old.bias is not None:
        new.bias[rows] = old.bias


@torch.no_grad()
def _copy_norm(new: nn.BatchNorm2d, old: nn.BatchNorm2d, out_map: list[int]) -> None:
    rows = torch.tensor(out_map)
    for name in ("weight", "bias", "running_mean", "running_var"):
        getattr(new, name)[rows] = getattr(old, name)
    new.num_batches_tracked.copy_(old.num_batches_tracked)


def _copy_block(new: nn.Sequential, old: nn.Sequential, in_map: list[int], out_map: list[int]) -> None:
    """A conv-BN-ReLU-conv-BN-ReLU block (:func:`segmentation.model._block`)."""
    _copy_conv(new[0], old[0], in_map, out_map)
    _copy_norm(new[1], old[1], out_map)
    _copy_conv(new[3], old[3], out_map, out_map)
    _copy_norm(new[4], old[4], out_map)


def _widths(model: UNet) -> list[int]:
    return [model.config.base * 2**i for i in range(model.config.depth + 1)]


def widen_into(wide: UNet, narrow: UNet) -> None:
    """Copy ``narrow`` into ``wide`` (in place) so that ``wide`` computes the same logits.

    Raises:
        ValueError: the two differ in anything but ``base`` (or ``wide`` is narrower).
    """
    a, b = narrow.config, wide.config
    same = (a.depth, a.num_classes, a.in_channels, a.stem_stride, a.column_context)
    if same != (b.depth, b.num_classes, b.in_channels, b.stem_stride, b.column_context) or b.base < a.base:
        raise ValueError(f"cannot widen {a} into {b}: only base may grow")
    w_old, w_new = _widths(narrow), _widths(wide)
    depth = a.depth
    _copy_block(wide.stem, narrow.stem, _prefix(a.in_channels), _prefix(w_old[0]))
    for i in range(depth):
        _copy_block(wide.down[i], narrow.down[i], _prefix(w_old[i]), _prefix(w_old[i + 1]))
    for k, i in enumerate(reversed(range(depth))):
        ctx_old = w_old[i + 1] // 2 if a.column_context else 0
        ctx_new = w_new[i + 1] // 2 if b.column_context else 0
        if a.column_context:
            mix_old, mix_new = narrow.context[k].mix, wide.context[k].mix
            summary = _parts([w_old[i + 1]] * 2, [w_new[i + 1]] * 2)  # mean, max
            _copy_conv(mix_new[0], mix_old[0], summary, _prefix(ctx_old))
            _copy_norm(mix_new[1], mix_old[1], _prefix(ctx_old))
        up_in = _parts([w_old[i + 1], ctx_old, w_old[i]], [w_new[i + 1], ctx_new, w_new[i]])
        _copy_block(wide.up[k], narrow.up[k], up_in, _prefix(w_old[i]))
    _copy_conv(wide.head, narrow.head, _prefix(w_old[0]), _prefix(a.num_classes))
