"""Saving and loading the network: a state_dict of small tensors plus a JSON sidecar.

``sedar_seg.pt`` is ``torch.save(state_dict)`` with floating tensors in fp16, or with
``storage="int8"`` every conv kernel as int8 with one fp32 scale per output channel
(:func:`quantise_kernel`; half the size again, for the wider networks) and the other
floating tensors in fp16. ``sedar_seg.json`` holds the :class:`SegConfig`, the storage
and how the weights were made.
"""

from __future__ import annotations

import json
from pathlib import Path

import torch

from sedar_jax.errors import InputError, run_main
from segmentation.model import SegConfig, UNet

DEFAULT_WEIGHTS = Path(__file__).resolve().parent / "weights" / "sedar_seg.pt"


#: Suffix of the per-output-channel scales of an int8 kernel in a stored state_dict.
SCALE_SUFFIX = ".int8_scale"
STORAGES = ("fp16", "int8")


def quantise_kernel(weight: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """f32[O, ...] kernel -> (i8[O, ...], f32[O] scale): symmetric, per output channel,
    ``weight ~= q * scale`` with ``|q| <= 127`` (error at most scale / 2 per weight)."""
    flat = weight.detach().float().reshape(weight.shape[0], -1)
    scale = flat.abs().amax(1).clamp_min(1e-12) / 127.0
    q = torch.round(flat / scale[:, None]).clamp(-127, 127).to(torch.int8)
    return q.reshape(weight.shape), scale


def _stored(state: dict[str, torch.Tensor], storage: str) -> dict[str, torch.Tensor]:
    out = {}
    for key, value in state.items():
        value = value.detach().cpu()
        if storage == "int8" and value.is_floating_point() and value.ndim == 4:
            out[key], out[key + SCALE_SUFFIX] = quantise_kernel(value)
        else:
            out[key] = value.half() if value.is_floating_point() else value
    return out


def _restored(stored: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    out = {}
    for key, value in stored.items():
        if key.endswith(SCALE_SUFFIX):
            continue
        scale = stored.get(key + SCALE_SUFFIX)
        if scale is not None:
            out[key] = value.float() * scale.float().reshape(-1, *([1] * (value.ndim - 1)))
        else:
            out[key] = value.float() if value.is_floating_point() else value
    return out


def save_weights(model: UNet, path: str | Path, info: dict | None = None, storage: str = "fp16") -> None:
    """Write ``path`` (state_dict in ``storage``: "fp16" or "int8", see the module) and
    ``path`` with suffix .json (config, storage and ``info``)."""
    if storage not in STORAGES:
        raise ValueError(f"storage must be one of {STORAGES}, got {storage!r}")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    torch.save(_stored(model.state_dict(), storage), path)
    meta = {"config": model.config.to_dict(), "storage": storage, **(info or {})}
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
        model.load_state_dict(_restored(state))
    except (RuntimeError, OSError, ValueError, AttributeError) as exc:
        hint = "" if sidecar.is_file() else f"; no {sidecar.name} beside it: the default config was assumed"
        raise InputError(
            path, "", f"not a state_dict for this network ({exc.__class__.__name__}{hint})"
        ) from None
    return model.to(device).eval()


def weights_record(path: str | Path) -> dict:
    """How the weights at ``path`` were made: their sidecar's record without the network
    config ({} when there is no sidecar)."""
    sidecar = Path(path).with_suffix(".json")
    record = json.loads(sidecar.read_text()) if sidecar.is_file() else {}
    record.pop("config", None)
    return record


def main(argv: list[str] | None = None) -> None:
    """``python -m segmentation.weights_io IN OUT --storage int8``: rewrite weights in
    another storage (the sidecar's record is kept, with the new storage and the source)."""
    import argparse

    ap = argparse.ArgumentParser(description=main.__doc__)
    ap.add_argument("source")
    ap.add_argument("out")
    ap.add_argument("--storage", choices=STORAGES, default="int8")
    args = ap.parse_args(argv)
    model = load_model(args.source)
    info = weights_record(args.source)
    info["converted_from"] = {"file": str(args.source), "storage": info.pop("storage", "fp16")}
    save_weights(model, args.out, info, storage=args.storage)
    print(f"wrote {args.out} ({Path(args.out).stat().st_size / 2**20:.2f} MiB, {args.storage})")


if __name__ == "__main__":
    run_main(main, "python -m segmentation.weights_io")
