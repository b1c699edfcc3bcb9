"""Sweep throughput: batched (one vmapped program over params x seeds) vs one by one.

Both paths run the same cells (ghost factor x seed) on the built-in office from a
room-level start and are timed warm: the one-by-one baseline is
``Localiser.run_sequence`` with its compiled scan reused for every cell; the batched
path is :class:`sedar_jax.sweep.GroupRunner` (one compiled program per batch size).
Metrics (``evaluate``) are left out of both. Prints one JSON line per configuration.

    python bench/sweep_throughput.py --frames 100 --particles 250 1000 --cells 64
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from pathlib import Path

import jax
import numpy as np

from sedar_jax.api import Localiser, enable_compilation_cache
from sedar_jax.config import load_settings, make_config, settings_from_mapping
from sedar_jax.demo import DemoPlan, demo_settings_path, prepare_sequence
from sedar_jax.sweep import Cell, GroupRunner


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=100)
    ap.add_argument("--particles", type=int, nargs="+", default=[250, 1000])
    ap.add_argument("--modes", nargs="+", default=["range-label"])
    ap.add_argument("--cells", type=int, default=64, help="cells = ghost factors x seeds (batch size)")
    ap.add_argument("--baseline-cells", type=int, default=16, help="cells timed one by one")
    ap.add_argument("--cache", default="bench_out/sweep_throughput")
    args = ap.parse_args()

    enable_compilation_cache()
    plan = DemoPlan(args.frames, 1, 1, (250, 1000), (15000, 50000))
    seq = prepare_sequence(Path(args.cache), plan)
    base = load_settings(demo_settings_path())
    load = os.getloadavg()
    for mode in args.modes:
        for n in args.particles:
            settings = settings_from_mapping({"min_particles": n, "max_particles": n}, "bench", base)
            config = make_config(settings, mode, fixed_particles=True)
            ghosts = np.linspace(0.0, 7.0, 8)
            cells = []
            for i in range(args.cells):
                s = settings_from_mapping({"ghost_factor": float(ghosts[i % 8])}, "bench", settings)
                combo = (("ghost_factor", s.ghost_factor),)
                cells.append(Cell(f"c{i}", 0, mode, "room", i // 8, combo, s, config))

            # One by one: the Localiser's compiled scan, reused (warm-up run first).
            loc = Localiser.for_sequence(seq, mode, settings, fixed_particles=True)
            params = [loc.with_params(ghost_factor=c.settings.ghost_factor) for c in cells]
            loc.run_sequence(jax.random.key(0), seq, init="room", params=params[0])
            t0 = time.perf_counter()
            single_poses = []
            for c, p in zip(cells[: args.baseline_cells], params, strict=False):
                result = loc.run_sequence(jax.random.key(c.seed), seq, init="room", params=p)
                single_poses.append(result.poses)
            single_s = time.perf_counter() - t0
            single_rate = len(single_poses) / single_s

            runner = GroupRunner(seq, mode, "room", settings, config, cells, fixed=True)
            t0 = time.perf_counter()
            runner.run(cells, len(cells))  # compile + first run
            compile_s = time.perf_counter() - t0
            best = float("inf")
            for _ in range(2):
                outs, seconds = runner.run(cells, len(cells))
                best = min(best, seconds)
            batched_rate = len(cells) / best
            diff = max(
                float(np.max(np.abs(o["poses"][:, :2] - p[:, :2])))
                for o, p in zip(outs, single_poses, strict=False)
            )
            print(
                json.dumps(
                    {
                        "bench": "sweep_throughput",
                        "mode": mode,
                        "particles": n,
                        "frames": args.frames,
                        "batch": len(cells),
                        "one_by_one_runs_per_s": round(single_rate, 2),
                        "batched_runs_per_s": round(batched_rate, 2),
                        "speedup": round(batched_rate / single_rate, 1),
                        "batched_first_call_s": round(compile_s, 1),
                        "max_xy_diff_batched_vs_single_m": diff,
                        "device": str(jax.devices()[0]),
                        "num_devices": len(jax.devices()),
                        "machine": platform.machine(),
                        "cpus": os.cpu_count(),
                        "loadavg_at_start": [round(x, 2) for x in load],
                    }
                ),
                flush=True,
            )


if __name__ == "__main__":
    main()
