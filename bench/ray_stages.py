"""Where the exact ``directional`` caster spends its time: ``cast_rays`` alone over the
rays of a 50k-particle global cloud in the built-in office (64 beams, 3.2 M rays), with
only the first stage's steps and with the default stages, for several heading-bin counts.

    python bench/ray_stages.py [--n 50000] [--k 64] [--bins 32 128] [--repeats 5]

Prints one JSON line per (bins, stages): median ms, the rays left unfinished and the
table's build time. A figure, never pass/fail (docs/PERFORMANCE.md).
"""

from __future__ import annotations

import argparse
import json
import os
import time
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from sedar_jax.api import Localiser
from sedar_jax.config import Settings
from sedar_jax.fields import directional_clearance
from sedar_jax.io.maps import load_map
from sedar_jax.pf import sensors
from sedar_jax.pf.raycast import cast_rays, default_stages, heading_bins
from sedar_jax.sim.office import default_office_path
from sedar_jax.sim.simulate import simulate_sequence


def median_ms(fn: Any, repeats: int, *inputs: Any) -> float:
    jax.block_until_ready(fn(*inputs))  # compile
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        jax.block_until_ready(fn(*inputs))
        times.append(time.perf_counter() - start)
    return 1e3 * float(np.median(times))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n", type=int, default=50000)
    ap.add_argument("--k", type=int, default=64)
    ap.add_argument("--bins", type=int, nargs="+", default=[32, 128])
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()

    semantic_map = load_map(default_office_path())
    seq = simulate_sequence(semantic_map, 0, num_frames=3, num_columns=args.k)
    settings = Settings(
        max_particles=args.n, min_particles=args.n, max_beams=args.k, ray_method="directional"
    )
    loc = Localiser.for_sequence(seq, "rays", settings, fixed_particles=True)
    poses = loc.init_global(jax.random.key(0)).pose
    scan = sensors.make_scan(
        jnp.asarray(seq.bearing),
        jnp.asarray(seq.label[1]),
        jnp.asarray(seq.range[1]),
        sensors.beam_indices(args.k, args.k),
    )
    u0p, v0p, c, s, heading = sensors._sensor_frames(loc.fields, loc.params, poses)
    du, dv = sensors._beam_grid(c, s, scan)
    angle = (heading[:, None] + jnp.arctan2(scan.sin_bearing, scan.cos_bearing)[None, :]).reshape(-1)
    u0 = jnp.broadcast_to(u0p[:, None], du.shape).reshape(-1)
    v0 = jnp.broadcast_to(v0p[:, None], du.shape).reshape(-1)
    du, dv = du.reshape(-1), dv.reshape(-1)
    stop = np.asarray(loc.fields.ray_dist) < 0
    no_limit = jnp.float32(1e9)
    print(json.dumps({"rays": int(u0.shape[0]), "map_cells": list(stop.shape), "jax": jax.__version__}))
    for bins in args.bins:
        start = time.perf_counter()
        table = jnp.asarray(directional_clearance(stop, bins))
        build_s = time.perf_counter() - start
        ray_bin = heading_bins(angle, bins)
        plans = [((1, 1.0),), ((3, 1.0),), ((6, 1.0),), default_stages(settings.ray_max_steps, "directional")]
        for stages in plans:

            def cast(table: Any, ray_bin: Any, stages: tuple = stages) -> Any:
                return cast_rays(loc.fields, u0, v0, du, dv, no_limit, stages, table, ray_bin)

            run = jax.jit(cast)
            ms = median_ms(run, args.repeats, table, ray_bin)
            unfinished = int(run(table, ray_bin).num_unfinished)
            row = {
                "bins": bins,
                "table_mb": round(table.nbytes / 2**20, 1),
                "build_s": round(build_s, 2),
                "stages": [list(stage) for stage in stages],
                "median_ms": round(ms, 1),
                "unfinished": unfinished,
                "unfinished_share": round(unfinished / u0.shape[0], 5),
                "load1": round(os.getloadavg()[0], 2),
            }
            print(json.dumps(row), flush=True)


if __name__ == "__main__":
    main()
