"""Rendered data sets: many generated buildings for training, unseen ones for evaluation.

Training buildings are :func:`segmentation.floorplan.generate_building` seeds from
``TRAIN_SEED_BASE``; evaluation uses seeds from ``EVAL_SEED_BASE`` (never trained on) and
the real floorplans in ``shared/data/floorplans`` (non-commercial licences: read at run
time as unseen test buildings, never copied into the repository).
"""

from __future__ import annotations

import os
import sys
import time
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from sedar_jax.io.maps import SemanticMap, load_map
from segmentation.camera import Camera
from segmentation.floorplan import generate_building, generate_corridor_building
from segmentation.render import (
    aim_at_openings,
    along_corridors,
    approach_doors,
    augment_rgb,
    random_style,
    render_frame,
    sample_poses,
    solid_mask,
)

TRAIN_SEED_BASE = 0
EVAL_SEED_BASE = 1_000_000
# corridor buildings (generate_corridor_building) have their own seed ranges
CORRIDOR_TRAIN_SEED_BASE = 2_000_000
CORRIDOR_EVAL_SEED_BASE = 3_000_000


def floorplan_root() -> Path:
    """The shared real floorplans: ``$SEDAR_FLOORPLANS`` or ``<repo>/../shared/data/floorplans``."""
    env = os.environ.get("SEDAR_FLOORPLANS")
    if env:
        return Path(env)
    return Path(__file__).resolve().parents[2] / "shared" / "data" / "floorplans"


def real_floorplans(root: Path | None = None) -> list[Path]:
    """Sorted map.yaml paths of the real floorplans (empty if the folder is missing)."""
    root = floorplan_root() if root is None else root
    return sorted(root.glob("*/map.yaml")) if root.is_dir() else []


@dataclass(frozen=True)
class RenderedSet:
    """Frames rendered for training or evaluation.

    Attributes:
        rgb: u8[N, H, W, 3] augmented camera images.
        labels: u8[N, H, W] canonical class ids.
        depth: f32[N, H, W] true z-depth, metres (None when rendered ``with_depth=False``).
        building: i32[N] index of the building each frame came from.
        names: name of each building.
    """

    rgb: np.ndarray
    labels: np.ndarray
    depth: np.ndarray | None
    building: np.ndarray
    names: tuple[str, ...]


def render_set(
    maps: Iterable[tuple[str, SemanticMap]],
    frames_per_map: int,
    seed: int,
    camera: Camera | None = None,
    height_range: tuple[float, float] = (0.85, 1.2),
    styles_per_map: int = 2,
    aim_prob: float = 0.5,
    furniture: bool = True,
    progress: bool = False,
    along_corridor_prob: float = 0.0,
    with_depth: bool = True,
    door_closeup_prob: float = 0.0,
    look_variety: float = 0.0,
) -> RenderedSet:
    """Render ``frames_per_map`` augmented frames in each map, ``styles_per_map`` looks per map.

    Args:
        maps: (name, map) pairs.
        frames_per_map: frames per map.
        seed: seeds styles, poses, camera heights and camera effects.
        camera: intrinsics (default Kinect-like 160 x 120); its height is redrawn per style
            uniformly in ``height_range`` metres.
        height_range: camera heights, metres (pass (h, h) for a fixed height).
        styles_per_map: distinct appearances per building.
        aim_prob: fraction of frames turned towards a door or window.
        furniture: add furniture boxes.
        progress: print a line per 20 maps to stderr.
        along_corridor_prob: fraction of the frames of maps with corridors
            (``meta["corridors"]``) moved into a corridor, looking along it (after
            ``aim_prob``); maps without corridors draw the same frames as without it.
        with_depth: keep the depth images (training does not need them: 48,000 frames
            of 160 x 120 hold 3.7 GB of depth).
        door_closeup_prob: fraction of the frames moved to 0.1-0.9 m in front of a door,
            facing it (:func:`segmentation.render.approach_doors`, after the other two);
            0 draws the same frames as before it existed.
        look_variety: chance per style of the extra looks of
            :func:`segmentation.render.random_style` (0 draws the same frames as before).
    """
    rng = np.random.default_rng(seed)
    base = camera or Camera.kinect()
    rgbs, labs, deps, bidx, names = [], [], [], [], []
    t0 = time.time()
    for b, (name, m) in enumerate(maps):
        names.append(name)
        solid = solid_mask(m)
        counts = np.diff(np.linspace(0, frames_per_map, styles_per_map + 1).round().astype(int))
        for n in counts:
            if n == 0:
                continue
            h = float(rng.uniform(*height_range))
            cam = Camera(
                base.width,
                base.height,
                base.fx,
                base.fy,
                base.cx,
                base.cy,
                h,
                base.depth_scale,
                base.range_min,
                base.range_max,
            )
            style = random_style(m, rng, h, furniture=furniture, look_variety=look_variety)
            poses = aim_at_openings(m, sample_poses(m, rng, int(n)), rng, aim_prob)
            poses = along_corridors(m, poses, rng, along_corridor_prob)
            poses = approach_doors(m, poses, rng, door_closeup_prob)
            for pose in poses:
                f = render_frame(m, tuple(pose), cam, style, solid=solid)
                rgbs.append(augment_rgb(f.rgb, rng))
                labs.append(f.labels)
                if with_depth:
                    deps.append(f.depth)
                bidx.append(b)
        if progress and (b + 1) % 20 == 0:
            print(f"rendered {b + 1} maps, {len(rgbs)} frames, {time.time() - t0:.0f} s", file=sys.stderr)
    return RenderedSet(
        rgb=np.stack(rgbs),
        labels=np.stack(labs),
        depth=np.stack(deps) if with_depth else None,
        building=np.asarray(bidx, np.int32),
        names=tuple(names),
    )


def generated_maps(first_seed: int, count: int, wide_doors: float = 0.0) -> list[tuple[str, SemanticMap]]:
    """``count`` generated buildings with consecutive seeds (``wide_doors``: see generate_building)."""
    return [
        (f"generated_{s}", generate_building(s, wide_doors=wide_doors))
        for s in range(first_seed, first_seed + count)
    ]


def corridor_maps(first_seed: int, count: int) -> list[tuple[str, SemanticMap]]:
    """``count`` generated corridor buildings (office wings) with consecutive seeds."""
    return [(f"corridor_{s}", generate_corridor_building(s)) for s in range(first_seed, first_seed + count)]


def real_maps(root: Path | None = None) -> list[tuple[str, SemanticMap]]:
    """The real floorplans as (folder name, map)."""
    return [(p.parent.name, load_map(p)) for p in real_floorplans(root)]
