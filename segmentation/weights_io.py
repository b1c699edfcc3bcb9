"""Saving and loading the network: a plain fp16 state_dict plus a JSON sidecar.

``sedar_seg.pt`` is ``torch.save(state_dict)`` with floating tensors in fp16 (a few MB);
``sedar_seg.json`` holds the :class:`SegConfig` and how the weights were made.
"""

from __future__ import annotations

import json
from pathlib import Path

import torch

from sedar_jax.errors import InputError
from segmentation.model import SegConfig, UNet

DEFAULT_WEIGHTS = Path(__file__).resolve().parent / "weights" / "sedar_seg.pt"


def save_weights(model: UNet, path: str | Path, info: dict | None = None) -> None:
    """Write ``path`` (fp16 state_dict) and ``path`` with suffix .json (config + info)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    state = {k: (v.half() if v.is_floating_point() else v).cpu() for k, v in model.state_dict().items()}
    torch.save(state, path)
    meta = {"config": model.config.to_dict(), **(info or {})}
    path.with_suffix(".json").write_text(json.dumps(meta, indent=2) + "\n")


def load_model(weights: str | Path | None = None, device: str | torch.device = "cpu") -> UNet:
    """The network with ``weights`` (default: the shipped ones), in eval mode, fp32.

    Raises:
        InputError: the weights file is missing or does not fit the config.
    """
    path = Path(weights) if weights is not None else DEFAULT_WEIGHTS
    if not path.is_file():
        raise InputError(path, "", "weights file not found")
    sidecar = path.with_suffix(".json")
    config = SegConfig()
    if sidecar.is_file():
        try:
            config = SegConfig(**json.loads(sidecar.read_text())["config"])
        except (ValueError, KeyError, TypeError) as exc:
            raise InputError(sidecar, "config", f"cannot read network config ({exc})") from None
    model = UNet(config)
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
        model.load_state_dict({k: v.float() if v.is_floating_point() else v for k, v in state.items()})
    except (RuntimeError, OSError, ValueError, AttributeError) as exc:
        raise InputError(path, "", f"not a state_dict for this network ({exc.__class__.__name__})") from None
    return model.to(device).eval()
