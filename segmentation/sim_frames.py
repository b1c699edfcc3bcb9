"""Camera frames of a simulated sequence, rendered in the world the SeDAR scans came from.

``sedar simulate --rgb`` uses this module. It needs only numpy and OpenCV, never torch or
jax, so the ``sedar`` command can import it. :func:`sedar_jax.sim.simulate.simulate` drives
the robot in a :class:`~sedar_jax.sim.sensor.World`: the map upsampled, with its doors
moved along their walls and furniture boxes that are not in the map. Here that world
becomes a scene for :func:`segmentation.render.render_frame`:

* a semantic map at the world's fine resolution: walls, windows and unknown cells
  occupied, door cells (in their shifted places) free but labelled door, furniture cells
  free (the boxes are rendered as boxes);
* one renderer :class:`~segmentation.render.Box` per furniture box, with the same
  footprint. Its top is drawn above the camera, because the scan simulator's furniture
  blocks every column at the camera's height.

A frame is rendered at the camera pose of every ground-truth base pose (plus the
sequence's ``sensor_offset``). So the horizon row of ``labels/`` shows what the
simulator's noise-free scanline saw (``Scans.true_label``), wherever the bearings agree
and the surface is within the scanline's label range.
"""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from sedar_jax.errors import InputError
from sedar_jax.io.maps import FREE, OCCUPIED, SemanticMap
from segmentation.camera import Camera
from segmentation.render import M_FURN0, NUM_FURN_TEX, Box, Style, random_style, write_camera_frames


def world_scene(
    world: Any, rng: np.random.Generator, camera_h: float, max_furniture_top: float = 2.0
) -> tuple[SemanticMap, tuple[Box, ...]]:
    """A simulator world as (fine semantic map, furniture boxes) for the renderer.

    Args:
        world: a :class:`sedar_jax.sim.sensor.World` (solid, passable, label, furniture,
            semantic_map, upsample, resolution).
        rng: draws the furniture heights and textures.
        camera_h: camera height, metres. Every box is taller than this, by 0.1 m at least.
        max_furniture_top: the tallest a box can be, metres, unless the camera is higher.

    Returns:
        (map at the world's resolution, same origin and classes; boxes in the renderer's
        map-aligned metres).
    """
    base = world.semantic_map
    res = float(world.resolution)
    solid = np.asarray(world.solid, bool)
    passable = np.asarray(world.passable, bool)
    hf = solid.shape[0]
    furniture = np.zeros(solid.shape, bool)
    boxes = []
    lo = camera_h + 0.1
    hi = max(max_furniture_top, lo)
    for r0, r1, c0, c1 in np.asarray(world.furniture, np.int64).reshape(-1, 4):
        furniture[r0:r1, c0:c1] = True
        boxes.append(
            Box(
                u0=c0 * res,
                v0=(hf - r1) * res,
                u1=c1 * res,
                v1=(hf - r0) * res,
                top=float(rng.uniform(lo, hi)),
                material=M_FURN0 + int(rng.integers(NUM_FURN_TEX)),
            )
        )
    occupancy = np.where(solid & ~passable & ~furniture, OCCUPIED, FREE).astype(np.int8)
    labels = np.where(furniture, 0, np.asarray(world.label, np.uint8)).astype(np.uint8)
    fine = SemanticMap(
        occupancy=occupancy,
        labels=labels,
        classes=dict(base.classes),
        resolution=res,
        origin=tuple(base.origin),
        source=base.source,
    )
    return fine, tuple(boxes)


def camera_poses(groundtruth: np.ndarray, sensor_offset: np.ndarray, scale: float = 1.0) -> np.ndarray:
    """f64[T, 3]: camera poses (map frame) from base poses and the sensor's offset in the base frame.

    The offset is in world metres, as in :func:`sedar_jax.sim.sensor.simulate_scans`.
    """
    gt = np.asarray(groundtruth, np.float64).reshape(-1, 3)
    sx, sy, sth = (float(v) for v in np.asarray(sensor_offset, np.float64).reshape(3))
    c, s = np.cos(gt[:, 2]), np.sin(gt[:, 2])
    return np.stack(
        [gt[:, 0] + (c * sx - s * sy) / scale, gt[:, 1] + (s * sx + c * sy) / scale, gt[:, 2] + sth], axis=1
    )


def simulation_style(world: Any, camera: Camera, seed: int) -> tuple[SemanticMap, Style]:
    """The fine scene map and one random appearance (with the world's furniture) for ``world``."""
    rng = np.random.default_rng(np.random.SeedSequence([seed, 6]))
    fine, boxes = world_scene(world, rng, camera.height_m)
    style = random_style(fine, rng, camera.height_m, furniture=False)
    return fine, replace(style, boxes=boxes)


def write_simulation_frames(
    sequence_dir: str | Path,
    simulation: Any,
    camera: Camera | None = None,
    seed: int = 0,
    augment: bool = True,
) -> Camera:
    """Write ``rgb/``, ``depth/``, ``labels/`` and ``camera.yaml`` for a simulated sequence.

    Args:
        sequence_dir: the sequence's directory (normally already holding map.yaml and
            sequence.npz from :func:`sedar_jax.sim.simulate.write_sequence_dir`).
        simulation: a :class:`sedar_jax.sim.simulate.Simulation` (its world, its ground truth
            and its sensor offset).
        camera: intrinsics and height (default: Kinect-like 160 x 120 at 1.0 m).
        seed: appearance and camera noise.
        augment: apply camera effects and depth noise.

    Returns:
        The camera written to camera.yaml.
    """
    world = simulation.world
    if not math.isclose(float(world.scale), 1.0):
        raise InputError("argument", "scale_error", "camera frames need a world at the map's scale")
    seq = simulation.sequence
    camera = camera or Camera.kinect()
    fine, style = simulation_style(world, camera, seed)
    offset = seq.sensor_offset if seq.sensor_offset is not None else np.zeros(3)
    poses = camera_poses(seq.groundtruth, offset, float(world.scale))
    # the label ids come from the sequence's map (same classes as the fine scene map)
    return write_camera_frames(
        sequence_dir,
        fine,
        poses,
        camera=camera,
        seed=seed,
        style=style,
        augment=augment,
    )
