"""A whole simulated sequence end to end: frames per second with AMCL's update gating.

    python bench/sequence.py [--modes range-combined rays] [--n 2000] [--frames 300]
        [--k 64] [--ray-method lut|directional|march] [--init global|room]

One JSON line per mode: the filter runs over every frame of a simulated sequence in
the shipped default office (``Localiser.run``, one ``lax.scan``); frames without enough
motion (``update_min_d`` 0.25 m / ``update_min_a`` 0.2 rad) skip the sensor update, as
AMCL does. ``fps`` counts all frames, ``ms_per_update`` divides by the updates that
ran. Compile time is reported separately (the first run of the scan); the steady figure
is the median of ``--repeats`` further runs. KLD sampling is on (``min_particles`` to
``n``), so the live count shrinks as the filter converges.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import jax
import numpy as np

from sedar_jax.api import Localiser
from sedar_jax.config import MODES, RAY_METHODS, Settings
from sedar_jax.io.maps import load_map
from sedar_jax.sim.office import default_office_path
from sedar_jax.sim.simulate import simulate_sequence

sys.path.insert(0, str(Path(__file__).resolve().parent))
from particles import machine


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--modes", nargs="+", default=["amcl", "range-combined", "rays"], choices=MODES)
    ap.add_argument("--n", type=int, default=2000, help="max_particles (KLD capacity)")
    ap.add_argument("--min-particles", type=int, default=500)
    ap.add_argument("--frames", type=int, default=300)
    ap.add_argument("--k", type=int, default=64)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--ray-method", default="lut", choices=RAY_METHODS)
    ap.add_argument("--init", default="room", choices=["room", "global"])
    args = ap.parse_args(argv)

    semantic_map = load_map(default_office_path())
    seq = simulate_sequence(semantic_map, 0, num_frames=args.frames, num_columns=args.k)
    print(json.dumps({"machine": machine(), "argv": sys.argv[1:]}), flush=True)
    for mode in args.modes:
        settings = Settings(
            max_particles=args.n, min_particles=min(args.min_particles, args.n), ray_method=args.ray_method
        )
        loc = Localiser.for_sequence(seq, mode, settings)
        key = jax.random.key(0)
        frames = loc.frames(seq.odom, seq.label, seq.range)
        state = loc.initial_state(key, args.init, groundtruth=seq.groundtruth)

        def run(
            loc: Localiser = loc, frames: object = frames, state: object = state, key: object = key
        ) -> object:
            return jax.block_until_ready(loc.run(key, state, frames))

        t = time.perf_counter()
        _, infos = run()
        compile_s = time.perf_counter() - t
        times = []
        for _ in range(args.repeats):
            t = time.perf_counter()
            run()
            times.append(time.perf_counter() - t)
        median = float(np.median(times))
        updates = int(np.asarray(infos.updated).sum())
        err = np.hypot(*(np.asarray(infos.pose)[:, :2] - seq.groundtruth[:, :2]).T)
        row = {
            "mode": mode,
            "ray_method": args.ray_method if mode == "rays" else None,
            "n": args.n,
            "k": args.k,
            "init": args.init,
            "frames": args.frames,
            "updates": updates,
            "compile_s": round(compile_s, 2),
            "median_s": round(median, 3),
            "fps": round(args.frames / median, 1),
            "ms_per_update": round(1e3 * median / max(updates, 1), 2),
            "mean_active": round(float(np.asarray(infos.num_active).mean()), 1),
            "final_error_m": round(float(err[-1]), 3),
            "load1": round(os.getloadavg()[0], 2),
        }
        print(json.dumps(row), flush=True)


if __name__ == "__main__":
    main()
