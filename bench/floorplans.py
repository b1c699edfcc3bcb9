"""Simulate and localise on the real floorplans in shared/data (and Willow Garage).

For every floorplan: ``sedar simulate`` (the simulator's own sensor, world with
furniture and shifted doors) then ``sedar localise`` from room-level initialisation
with range-combined and rays (the demo's settings), and for the plain occupancy maps
(no labels) amcl. Prints one JSON line per run; the table goes into docs/RESULTS.md.

    python bench/floorplans.py [--frames 300] [--seed 0] [--out /tmp/floorplans]
        [--init room|global] [--config FILE|none] [--modes rays ...] [--maps NAME ...]
        [--doors-open [SHARE]] [--ray-doors closed|open|either|learn] [--ray-door-rate R]
        [--range-doors free|labelled|shut] [--label-noise] [--scan-outlier-share S]

``--doors-open`` simulates a building whose doors stand open (rays pass through
doorways), ``--doors-open 0.5`` one where each door stands open with probability 0.5;
``--ray-doors``, ``--ray-door-rate``, ``--range-doors`` and ``--scan-outlier-share``
override the filter's settings.

``--label-noise`` corrupts the simulated scanlines the way a segmentation network fails
(:func:`segmenter_noise`, seeded): doors called wall, walls called door or window
column by column, and on some frames a whole stretch of columns given one wrong class
(a surface the network misread).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
from pathlib import Path

import numpy as np
import yaml

from sedar_jax.cli import add_doors_open_argument, localise
from sedar_jax.config import RANGE_DOOR_MODELS, RAY_DOOR_MODELS
from sedar_jax.demo import demo_settings_path
from sedar_jax.io.maps import load_map
from sedar_jax.io.yaml_file import read_yaml_mapping
from sedar_jax.metrics import evaluate
from sedar_jax.sim.simulate import simulate_sequence, write_sequence_dir

SHARED = Path(__file__).resolve().parents[1].parent / "shared" / "data"


def segmenter_noise(
    label: np.ndarray,
    class_ids: dict[str, int],
    rng: np.random.Generator,
    door_as_wall: float = 0.3,
    wall_as_door: float = 0.08,
    wall_as_window: float = 0.05,
    bad_frames: float = 0.15,
) -> np.ndarray:
    """u8[T, K] scanlines ``label`` as a segmenter that fails now and then would give them.

    Column by column, a door is called wall with probability ``door_as_wall``, a wall door
    or window with ``wall_as_door`` and ``wall_as_window`` (the stage-6 network's test
    confusion is of this order, segmentation/MODEL_CARD.md). A share ``bad_frames`` of
    the frames also gets one stretch of a third to two thirds of its columns labelled
    with a single class drawn from wall, door and window: one surface read wrong, which
    a confusion matrix cannot express. Classes the map lacks are left out (id 0).
    """
    wall, door, window = (class_ids.get(name, 0) for name in ("wall", "door", "window"))
    out = label.copy()
    num_frames, num_columns = label.shape
    u = rng.random((num_frames, num_columns))
    if door and wall:
        out[(label == door) & (u < door_as_wall)] = wall
        out[(label == wall) & (u < wall_as_door)] = door
    if wall and window:
        out[(label == wall) & (u > 1.0 - wall_as_window)] = window
    for t in np.nonzero(rng.random(num_frames) < bad_frames)[0]:
        width = int(rng.integers(num_columns // 3, num_columns * 2 // 3))
        start = int(rng.integers(0, num_columns - width))
        out[t, start : start + width] = rng.choice([c for c in (wall, door, window) if c] or [0])
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--frames", type=int, default=300)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default="/tmp/floorplans")
    parser.add_argument("--maps", nargs="*", help="only these map folder names")
    parser.add_argument("--modes", nargs="*", help="only these modes (default: by map)")
    parser.add_argument("--init", choices=("room", "global"), default="room")
    parser.add_argument(
        "--config",
        default=str(demo_settings_path()),
        help="settings YAML (default: the demo's); 'none' for the CLI defaults",
    )
    add_doors_open_argument(parser)
    parser.add_argument("--ray-doors", choices=RAY_DOOR_MODELS, help="override the ray_doors setting")
    parser.add_argument("--ray-door-rate", type=float, help="override the ray_door_rate setting")
    parser.add_argument("--range-doors", choices=RANGE_DOOR_MODELS, help="override the range_doors setting")
    parser.add_argument("--scan-outlier-share", type=float, help="override the scan_outlier_share setting")
    parser.add_argument("--label-noise", action="store_true", help="corrupt the scanlines (segmenter_noise)")
    args = parser.parse_args()
    config_path = None if args.config == "none" else args.config
    overrides = {
        "ray_doors": args.ray_doors,
        "ray_door_rate": args.ray_door_rate,
        "range_doors": args.range_doors,
        "scan_outlier_share": args.scan_outlier_share,
    }
    overrides = {key: value for key, value in overrides.items() if value is not None}
    if overrides:
        settings = read_yaml_mapping(config_path) if config_path else {}
        config_path = Path(args.out) / "settings.yaml"
        config_path.parent.mkdir(parents=True, exist_ok=True)
        config_path.write_text(yaml.safe_dump({**settings, **overrides}))
    maps = sorted((SHARED / "floorplans").glob("*/map.yaml")) + sorted(
        (SHARED / "robot_maps").glob("*/map.yaml")
    )
    for map_path in maps:
        name = map_path.parent.name
        if args.maps and name not in args.maps:
            continue
        semantic = load_map(map_path)
        modes = ("range-combined", "rays") if semantic.classes else ("amcl",)
        if args.modes:
            modes = tuple(m for m in args.modes if semantic.classes or m == "amcl")
        seq_dir = Path(args.out) / name
        doors_open = True if args.doors_open == 1.0 else args.doors_open
        seq = simulate_sequence(semantic, seed=args.seed, num_frames=args.frames, doors_open=doors_open)
        if args.label_noise:
            class_ids = {name: cid for cid, name in semantic.classes.items()}
            noisy = segmenter_noise(seq.label, class_ids, np.random.default_rng(args.seed + 1))
            seq = dataclasses.replace(seq, label=noisy)
        write_sequence_dir(seq, seq_dir)
        for mode in modes:
            t0 = time.monotonic()
            summary = localise(
                seq_dir,
                mode,
                args.init,
                seq_dir / f"{mode}.tum",
                seed=args.seed,
                config_path=config_path,
                progress=False,
            )
            result = summary.pop("result")
            ev = evaluate(seq.stamp, seq.groundtruth, result.stamps, result.poses)
            print(
                json.dumps(
                    {
                        "map": name,
                        "mode": mode,
                        "init": args.init,
                        "config": args.config,
                        "doors_open": args.doors_open,
                        "ray_doors": args.ray_doors,
                        "ray_door_rate": args.ray_door_rate,
                        "range_doors": args.range_doors,
                        "scan_outlier_share": args.scan_outlier_share,
                        "label_noise": args.label_noise,
                        "frames": args.frames,
                        "seconds": round(time.monotonic() - t0, 1),
                        "aligned_rmse": None if ev["aligned"] is None else round(ev["aligned"]["rmse"], 3),
                        "unaligned_rmse": round(ev["unaligned"]["rmse"], 3),
                        "convergence_frame": ev["convergence_frame"],
                        "success_1m": ev["success_1m"],
                        "localised_at_end": summary["localised_at_end"],
                        "door_seen_at_end": summary["door_seen_at_end"],
                        "doors_not_shut_at_end": summary["doors_not_shut_at_end"],
                    }
                ),
                flush=True,
            )


if __name__ == "__main__":
    main()
