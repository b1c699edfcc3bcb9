"""Reliability figures: kidnapped-robot recovery and map-vs-world errors, per sensor mode.

    python bench/reliability.py kidnap [--seeds 8] [--particles 2000] [--modes range-combined,rays]
                                       [--recovery 0.001:0.1,0:0]
    python bench/reliability.py map-errors [--seeds 4] [--particles 1000] [--ghost 3,1,0.3]

Prints one JSON line per run and one ``"summary": true`` line per group (figures, never
pass/fail); ``docs/RELIABILITY.md`` quotes them. CPU-only is fine (2 cores: minutes).

* ``kidnap``: the small building (``generate_small_building(0)``, 24 x 14 m of look-alike
  rooms), ``simulate(..., kidnap_at=K)``: the robot is carried to another room at frame
  K. Room-level start (2 m / 2 rad around the true start), fixed particle count, the
  tracking settings below. A run *relocalises* at the first frame f >= K from which the
  position error stays below 0.5 m for 10 frames (2 s at 5 Hz); the figure is f - K.
* ``map-errors``: the same building with one map/world difference at a time (doors moved
  along their walls, furniture, windows missing from the map, a scale error), tracked
  from a room-level start; reports the mean position error and the fraction of frames
  within 0.5 m, per mode and ghost factor eps_g.

Tracking settings (both experiments): alpha1..4 = 0.05 (the simulator's odometry noise is
far below nav2's 0.2 default), ``likelihood_exponent`` 0.3.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
from typing import Any

import jax
import numpy as np

from sedar_jax.api import Localiser, enable_compilation_cache
from sedar_jax.config import RANGE_DOOR_MODELS, RAY_DOOR_MODELS, Settings, make_params
from sedar_jax.io.maps import SemanticMap
from sedar_jax.io.sequence import Sequence
from sedar_jax.sim.office import generate_small_building
from sedar_jax.sim.simulate import simulate_sequence

MODES = ("amcl", "range-label", "range-combined", "rays")
RELOC_TOL_M = 0.5
RELOC_HOLD = 10
TRACKING = {"alpha1": 0.05, "alpha2": 0.05, "alpha3": 0.05, "alpha4": 0.05, "likelihood_exponent": 0.3}


def tracking_settings(num_particles: int, **changes: Any) -> Settings:
    """The tracking settings with a fixed particle count (KLD off)."""
    values = {**TRACKING, "min_particles": num_particles, "max_particles": num_particles, "kld": False}
    return Settings(**{**values, **changes})


def position_error(poses: np.ndarray, groundtruth: np.ndarray) -> np.ndarray:
    """f64[T] Euclidean position error, metres."""
    return np.hypot(poses[:, 0] - groundtruth[:, 0], poses[:, 1] - groundtruth[:, 1])


def relocalised_after(error: np.ndarray, kidnap_at: int) -> int | None:
    """Frames from the kidnapping to the first frame whose error stays below
    ``RELOC_TOL_M`` for ``RELOC_HOLD`` frames; None if that never happens."""
    ok = error < RELOC_TOL_M
    for f in range(kidnap_at, len(error) - RELOC_HOLD + 1):
        if ok[f : f + RELOC_HOLD].all():
            return f - kidnap_at
    return None


class Runner:
    """One compiled Localiser per (mode, map); the settings swept here are all params,
    so a new value never recompiles."""

    def __init__(self, num_particles: int) -> None:
        self.num_particles = num_particles
        self._cache: dict[tuple[str, int], Localiser] = {}

    def run(
        self, mode: str, settings: Settings, seq: Sequence, seed: int
    ) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        """Position error per frame (and the per-frame info) of one room-level run."""
        key = (mode, id(seq.map))
        if key not in self._cache:
            self._cache[key] = Localiser.for_sequence(seq, mode, settings, fixed_particles=True)
        loc = self._cache[key]
        params = jax.device_put(
            make_params(settings, loc.report.class_names, float(seq.range_max), seq.sensor_offset, mode)
        )
        result = loc.run_sequence(jax.random.key(seed), seq, init="room", params=params)
        return position_error(result.poses, seq.groundtruth), result.info


def _parse_recovery(text: str) -> list[tuple[float, float]]:
    pairs = []
    for item in text.split(","):
        slow, fast = item.split(":")
        pairs.append((float(slow), float(fast)))
    return pairs


def kidnap(args: argparse.Namespace) -> None:
    """Relocalisation after a kidnapping, recovery on and off."""
    semantic_map = generate_small_building(0)
    seqs = [
        simulate_sequence(semantic_map, seed, args.frames, kidnap_at=args.kidnap_at)
        for seed in range(args.seeds)
    ]
    runner = Runner(args.particles)
    for mode in args.modes.split(","):
        for slow, fast in _parse_recovery(args.recovery):
            settings = tracking_settings(
                args.particles,
                recovery_alpha_slow=slow,
                recovery_alpha_fast=fast,
                recovery_max_inject=args.max_inject,
                likelihood_exponent=args.exponent,
            )
            frames = []
            t0 = time.perf_counter()
            for seed, seq in enumerate(seqs):
                error, info = runner.run(mode, settings, seq, seed)
                tracked = bool(error[args.kidnap_at - RELOC_HOLD : args.kidnap_at].max() < RELOC_TOL_M)
                after = relocalised_after(error, args.kidnap_at)
                frames.append(after)
                print(
                    json.dumps(
                        {
                            "experiment": "kidnap",
                            "mode": mode,
                            "alpha_slow": slow,
                            "alpha_fast": fast,
                            "seed": seed,
                            "tracked_before": tracked,
                            "relocalised_after_frames": after,
                            "max_inject_prob": round(float(info["inject_prob"].max()), 3),
                        }
                    ),
                    flush=True,
                )
            done = sorted(f for f in frames if f is not None)
            print(
                json.dumps(
                    {
                        "summary": True,
                        "experiment": "kidnap",
                        "mode": mode,
                        "alpha_slow": slow,
                        "alpha_fast": fast,
                        "max_inject": args.max_inject,
                        "exponent": args.exponent,
                        "particles": args.particles,
                        "seeds": args.seeds,
                        "frames": args.frames,
                        "kidnap_at": args.kidnap_at,
                        "relocalised": len(done),
                        "median_frames": float(np.median(done)) if done else None,
                        "max_frames": max(done) if done else None,
                        "seconds": round(time.perf_counter() - t0, 1),
                    }
                ),
                flush=True,
            )


def without_windows(semantic_map: SemanticMap) -> SemanticMap:
    """The map with its windows drawn as walls (a floorplan that forgot them)."""
    labels = semantic_map.labels.copy()
    wall, window = semantic_map.class_id("wall"), semantic_map.class_id("window")
    labels[labels == window] = wall
    return dataclasses.replace(semantic_map, labels=labels)


CONDITIONS: dict[str, dict[str, Any]] = {
    "exact": {"furniture": False, "door_shift_m": 0.0},
    "doors_0.3-0.6m": {"furniture": False, "door_shift_m": (0.3, 0.6)},
    "furniture": {"furniture": True, "door_shift_m": 0.0},
    "windows_missing": {"furniture": False, "door_shift_m": 0.0},
    "scale_+3%": {"furniture": False, "door_shift_m": 0.0, "scale_error": 0.03},
    "doors_open": {"furniture": False, "door_shift_m": 0.0, "doors_open": True},
    "doors_half_open": {"furniture": False, "door_shift_m": 0.0, "doors_open": 0.5},
    "all": {"furniture": True, "door_shift_m": (0.3, 0.6), "scale_error": 0.03},
}


def map_errors(args: argparse.Namespace) -> None:
    """Tracking error per mode and ghost factor when the world differs from the map."""
    semantic_map = generate_small_building(0)
    no_windows = without_windows(semantic_map)
    for condition in args.conditions.split(","):
        options = CONDITIONS[condition]
        seqs = []
        for seed in range(args.seeds):
            seq = simulate_sequence(semantic_map, seed, args.frames, **options)
            if condition in ("windows_missing", "all"):
                seq = dataclasses.replace(seq, map=no_windows)
            seqs.append(seq)
        runner = Runner(args.particles)
        for mode in args.modes.split(","):
            ghosts = [float(g) for g in args.ghost.split(",")] if mode != "amcl" else [0.0]
            for ghost in ghosts:
                cap = {} if args.ray_max_range is None else {"ray_max_range": args.ray_max_range}
                if args.ray_doors is not None:
                    cap["ray_doors"] = args.ray_doors
                if args.ray_door_rate is not None:
                    cap["ray_door_rate"] = args.ray_door_rate
                if args.range_doors is not None:
                    cap["range_doors"] = args.range_doors
                settings = tracking_settings(args.particles, ghost_factor=ghost, **cap)
                mean_err, within = [], []
                for seed, seq in enumerate(seqs):
                    error, _ = runner.run(mode, settings, seq, seed)
                    mean_err.append(float(error.mean()))
                    within.append(float(np.mean(error < RELOC_TOL_M)))
                print(
                    json.dumps(
                        {
                            "summary": True,
                            "experiment": "map-errors",
                            "condition": condition,
                            "mode": mode,
                            "ghost_factor": ghost,
                            "ray_max_range": settings.ray_max_range,
                            "ray_doors": settings.ray_doors,
                            "ray_door_rate": settings.ray_door_rate,
                            "range_doors": settings.range_doors,
                            "particles": args.particles,
                            "seeds": args.seeds,
                            "frames": args.frames,
                            "mean_error_m": round(float(np.mean(mean_err)), 3),
                            "worst_seed_mean_error_m": round(float(np.max(mean_err)), 3),
                            "frames_within_0.5m": round(float(np.mean(within)), 3),
                            "seed_mean_errors_m": [round(e, 3) for e in mean_err],
                        }
                    ),
                    flush=True,
                )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="experiment", required=True)
    k = sub.add_parser("kidnap")
    k.add_argument("--seeds", type=int, default=8)
    k.add_argument("--particles", type=int, default=2000)
    k.add_argument("--frames", type=int, default=360)
    k.add_argument("--kidnap-at", type=int, default=60)
    k.add_argument("--modes", default="range-combined,rays")
    k.add_argument("--recovery", default="0.001:0.1,0:0", help="alpha_slow:alpha_fast pairs")
    k.add_argument("--exponent", type=float, default=TRACKING["likelihood_exponent"])
    k.add_argument("--max-inject", type=float, default=1.0, help="recovery_max_inject")
    m = sub.add_parser("map-errors")
    m.add_argument("--seeds", type=int, default=4)
    m.add_argument("--particles", type=int, default=1000)
    m.add_argument("--frames", type=int, default=300)
    m.add_argument("--modes", default=",".join(MODES))
    m.add_argument("--ghost", default="3,1,0.3", help="eps_g values (SeDAR modes)")
    m.add_argument("--conditions", default=",".join(CONDITIONS))
    m.add_argument("--ray-max-range", type=float, default=None, help="m; default: the setting's default")
    m.add_argument("--ray-doors", choices=RAY_DOOR_MODELS, help="rays at doors (default: the setting)")
    m.add_argument("--ray-door-rate", type=float, help="ray_door_rate (default: the setting)")
    m.add_argument("--range-doors", choices=RANGE_DOOR_MODELS, help="range_doors (default: the setting)")
    args = ap.parse_args()
    enable_compilation_cache()
    {"kidnap": kidnap, "map-errors": map_errors}[args.experiment](args)


if __name__ == "__main__":
    main()
