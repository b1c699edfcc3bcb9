"""SeDAR's segmentation stage (torch only; never imports jax).

Camera frames -> per-pixel classes (a compact U-Net) -> the horizon scanline of the
SeDAR sensor (label, bearing, range per column). Also renders first-person training
and test frames from semantic floorplans.

Public API (loaded lazily, so ``import segmentation`` is cheap and loads no torch):

* :func:`segment_sequence` (``segmentation.segment``): label a sequence's ``rgb/``
  frames and rewrite ``label``/``bearing``/``range`` of its ``sequence.npz``.
* :func:`extract_scanline` (``segmentation.scanline``).
* :func:`write_camera_frames`, :func:`render_frame`, :func:`random_style`
  (``segmentation.render``), :class:`Camera` (``segmentation.camera``).
* :func:`write_simulation_frames` (``segmentation.sim_frames``): the camera frames of a
  simulated sequence, rendered in its world (``sedar simulate --rgb``).
* :class:`UNet`, :class:`SegConfig` (``segmentation.model``), :func:`load_model`.
"""

from __future__ import annotations

import importlib
from typing import Any

_EXPORTS = {
    "segment_sequence": "segmentation.segment",
    "extract_scanline": "segmentation.scanline",
    "write_camera_frames": "segmentation.render",
    "write_simulation_frames": "segmentation.sim_frames",
    "render_frame": "segmentation.render",
    "random_style": "segmentation.render",
    "sample_poses": "segmentation.render",
    "Camera": "segmentation.camera",
    "load_camera": "segmentation.camera",
    "UNet": "segmentation.model",
    "SegConfig": "segmentation.model",
    "load_model": "segmentation.weights_io",
    "generate_building": "segmentation.floorplan",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    if name in _EXPORTS:
        return getattr(importlib.import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module 'segmentation' has no attribute {name!r}")
