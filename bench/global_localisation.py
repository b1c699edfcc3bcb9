"""Global localisation on the small building (or the office): how many seeds converge, and when.

The measurement behind tests/test_global.py and docs/RESULTS.md section 2, for any
mode. Prints one JSON line per seed.

    python bench/global_localisation.py --mode rays --seeds 10 --frames 400 [--labels random]
        [--set ray_max_range=10] [--label-range 30]
    python bench/global_localisation.py --building office --mode rays --seeds 5 --frames 600

``--building small`` (default): ten look-alike rooms, one simulated sequence per seed
(sequence seed 100 + seed), as tests/test_global.py. ``--building office``: the
built-in office and the demo's protocol, one sequence (seed 0) and the seed picks the
filter's start and noise only. ``--label-range`` is how far the simulated camera sees
labels (m; 10 by default, label 0 beyond).
"""

from __future__ import annotations

import argparse
import json
import time

import jax
import numpy as np
import yaml

from sedar_jax.api import Localiser, enable_compilation_cache
from sedar_jax.config import Settings, settings_from_mapping
from sedar_jax.io.maps import load_map
from sedar_jax.metrics import convergence_frame
from sedar_jax.sim.office import default_office_path, generate_small_building
from sedar_jax.sim.sensor import SedarCamera
from sedar_jax.sim.simulate import simulate_sequence


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--mode", default="range-combined")
    parser.add_argument("--seeds", type=int, default=10)
    parser.add_argument("--frames", type=int, default=400)
    parser.add_argument("--particles", default="15000:50000")
    parser.add_argument("--exponent", type=float, default=0.1, help="likelihood_exponent")
    parser.add_argument("--labels", choices=("true", "random", "time-shuffled"), default="true")
    parser.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="any other setting (YAML value), e.g. --set resample_ess_ratio=0.5",
    )
    parser.add_argument("--first-seed", type=int, default=0)
    parser.add_argument("--building", choices=("small", "office"), default="small")
    parser.add_argument("--label-range", type=float, default=None, help="camera label range, m")
    args = parser.parse_args()
    enable_compilation_cache()
    lo, hi = (int(v) for v in args.particles.split(":"))
    settings = Settings(
        min_particles=lo,
        max_particles=hi,
        alpha1=0.05,
        alpha2=0.05,
        alpha3=0.05,
        alpha4=0.05,
        likelihood_exponent=args.exponent,
    )
    extra = {k: yaml.safe_load(v) for k, v in (item.split("=", 1) for item in args.set)}
    settings = settings_from_mapping(extra, "--set", settings)
    building = generate_small_building(0) if args.building == "small" else load_map(default_office_path())
    classes = np.array(sorted(building.classes), np.uint8)
    options = {} if args.label_range is None else {"camera": SedarCamera(label_max_m=args.label_range)}
    loc = None
    for seed in range(args.first_seed, args.first_seed + args.seeds):
        sequence_seed = 100 + seed if args.building == "small" else 0
        seq = simulate_sequence(building, seed=sequence_seed, num_frames=args.frames, **options)
        labels = seq.label
        rng = np.random.default_rng(seed)
        if args.labels == "random":
            labels = np.where(labels > 0, rng.choice(classes, labels.shape), 0).astype(np.uint8)
        elif args.labels == "time-shuffled":
            labels = rng.permutation(labels, axis=0)
        if loc is None:
            loc = Localiser.for_sequence(seq, args.mode, settings)
        start = time.monotonic()
        state = loc.init_global(jax.random.key(seed))
        _, info = loc.run(jax.random.key(1000 + seed), state, loc.frames(seq.odom, labels, seq.range))
        poses = np.asarray(info.pose, np.float64)
        error = np.hypot(*(poses[:, :2] - seq.groundtruth[:, :2]).T)
        frame = convergence_frame(error)
        updates = np.cumsum(np.asarray(info.updated))
        print(
            json.dumps(
                {
                    "mode": args.mode,
                    "building": args.building,
                    "label_range": args.label_range,
                    "seed": seed,
                    "labels": args.labels,
                    "set": extra,
                    "convergence_frame": frame,
                    "convergence_update": None if frame is None else int(updates[frame]),
                    "final_error_m": round(float(error[-1]), 3),
                    "seconds": round(time.monotonic() - start, 1),
                }
            ),
            flush=True,
        )


if __name__ == "__main__":
    main()
