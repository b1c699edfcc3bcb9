"""Simulate and localise on the real floorplans in shared/data (and Willow Garage).

For every floorplan: ``sedar simulate`` (the simulator's own sensor, world with
furniture and shifted doors) then ``sedar localise`` from room-level initialisation
with range-combined and rays (the demo's settings), and for the plain occupancy maps
(no labels) amcl. Prints one JSON line per run; the table goes into docs/RESULTS.md.

    python bench/floorplans.py [--frames 300] [--seed 0] [--out /tmp/floorplans]
        [--init room|global] [--config FILE|none] [--modes rays ...] [--maps NAME ...]
        [--doors-open [SHARE]] [--ray-doors closed|open|either|learn] [--ray-door-rate R]
        [--range-doors free|labelled|shut]

``--doors-open`` simulates a building whose doors stand open (rays pass through
doorways), ``--doors-open 0.5`` one where each door stands open with probability 0.5;
``--ray-doors``, ``--ray-door-rate`` and ``--range-doors`` override the filter's
settings.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import yaml

from sedar_jax.cli import add_doors_open_argument, localise
from sedar_jax.config import RANGE_DOOR_MODELS, RAY_DOOR_MODELS
from sedar_jax.demo import demo_settings_path
from sedar_jax.io.maps import load_map
from sedar_jax.io.yaml_file import read_yaml_mapping
from sedar_jax.metrics import evaluate
from sedar_jax.sim.simulate import simulate_sequence, write_sequence_dir

SHARED = Path(__file__).resolve().parents[1].parent / "shared" / "data"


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
    args = parser.parse_args()
    config_path = None if args.config == "none" else args.config
    overrides = {
        "ray_doors": args.ray_doors,
        "ray_door_rate": args.ray_door_rate,
        "range_doors": args.range_doors,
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
