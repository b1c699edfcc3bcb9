"""`rays` in the built-in office with its doors shut and standing open, per `ray_doors`.

For each door model: simulate the office (seed 0, 400 frames) with the doors shut and
with them open (`doors_open`), then localise with `rays` from a room-level start (1000
particles) and from a global one (20000), fixed counts, the demo's settings. Prints one
JSON line per run: mean and final position error, and the share of rays meeting a door
that saw one (`door_seen`, learnt by `ray_doors: learn`) at a few frames and its
minimum. The figures are in docs/RELIABILITY.md section 5.

    python bench/doors_office.py [--models closed learn open either] [--rate 0.1]
"""

from __future__ import annotations

import argparse
import dataclasses
import json

import jax
import numpy as np

from sedar_jax.api import Localiser, enable_compilation_cache
from sedar_jax.config import RAY_DOOR_MODELS, load_settings
from sedar_jax.demo import demo_settings_path
from sedar_jax.io.maps import load_map
from sedar_jax.sim.office import default_office_path
from sedar_jax.sim.simulate import simulate_sequence

STARTS = (("room", 1000), ("global", 20000))
SHOWN_FRAMES = (0, 5, 10, 20, 40, 80, 150, 250, 399)


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--models", nargs="+", default=list(RAY_DOOR_MODELS), choices=RAY_DOOR_MODELS)
    parser.add_argument("--rate", type=float, default=0.1, help="ray_door_rate")
    parser.add_argument("--frames", type=int, default=400)
    args = parser.parse_args()
    enable_compilation_cache()
    office = load_map(default_office_path())
    door_id = office.class_id("door")
    base = load_settings(demo_settings_path())
    for doors_open in (False, True):
        seq = simulate_sequence(office, 0, args.frames, doors_open=doors_open)
        labelled = seq.label > 0
        door_columns = float((seq.label == door_id).sum() / max(labelled.sum(), 1))
        for model in args.models:
            for init, particles in STARTS:
                settings = dataclasses.replace(
                    base,
                    ray_doors=model,
                    ray_door_rate=args.rate,
                    min_particles=particles,
                    max_particles=particles,
                )
                loc = Localiser.for_sequence(seq, "rays", settings, fixed_particles=True)
                result = loc.run_sequence(jax.random.key(0), seq, init=init)
                error = np.hypot(*(result.poses[:, :2] - seq.groundtruth[:, :2]).T)
                share = result.info["door_seen"]
                shown = [f for f in SHOWN_FRAMES if f < len(share)]
                row = {
                    "doors_open": doors_open,
                    "door_columns_share": round(door_columns, 3),
                    "ray_doors": model,
                    "ray_door_rate": args.rate,
                    "init": init,
                    "particles": particles,
                    "frames": args.frames,
                    "mean_error_m": round(float(error.mean()), 2),
                    "final_error_m": round(float(error[-1]), 2),
                    "door_seen_at": {f: round(float(share[f]), 2) for f in shown},
                    "door_seen_min": round(float(share[1:].min()), 3),
                }
                print(json.dumps(row), flush=True)


if __name__ == "__main__":
    main()
