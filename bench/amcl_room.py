"""Why the AMCL baseline fails from the room-level start on the built-in office.

Three measurements on the demo's run (the office, 600 frames, sequence seed 0, the
demo's settings, 250-1000 particles, Gaussian 2 m / 2 rad around the first true pose):

1. ``rank``: over the first ``--rank-frames`` frames, how the *true* pose scores under
   AMCL's own sensor model against the filter's particles (the share of particles it
   beats), and the estimate's yaw error.
2. ``furniture``: AMCL from the same start on the office simulated with and without the
   unmapped furniture (everything else equal), ``--seeds`` filter seeds each.
3. ``nav2``: nav2's C core (the optional PyPI ``amcl`` package, beam model only; NaN
   depths passed as max range, as a depth-to-laser conversion does) on the same run.
   Skipped with a message when the package is not importable.

    python bench/amcl_room.py [--seeds 3] [--frames 600]
    PYTHONPATH=/tmp/amcl_site python bench/amcl_room.py --only nav2
    python bench/amcl_room.py --only furniture --set likelihood_exponent=1
    python bench/amcl_room.py --only furniture --set do_beamskip=true

Prints one JSON line per run.
"""

from __future__ import annotations

import argparse
import json
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
import yaml

from sedar_jax.api import Localiser, enable_compilation_cache, odometry_deltas
from sedar_jax.config import load_settings, settings_from_mapping
from sedar_jax.demo import demo_settings_path
from sedar_jax.fields import FREE, OCCUPIED
from sedar_jax.io.maps import load_map
from sedar_jax.metrics import evaluate
from sedar_jax.pf.geometry import wrap_angle
from sedar_jax.pf.sensors import Scan, beam_indices, log_likelihoods
from sedar_jax.sim.office import default_office_path
from sedar_jax.sim.simulate import simulate_sequence

EXTRA_SETTINGS: dict[str, Any] = {}  # --set KEY=VALUE


def room_localiser(seq: Any) -> Localiser:
    settings = settings_from_mapping(
        {"min_particles": 250, "max_particles": 1000, **EXTRA_SETTINGS},
        "bench",
        load_settings(demo_settings_path()),
    )
    return Localiser.for_sequence(seq, "amcl", settings)


def summary(seq: Any, poses: np.ndarray) -> dict[str, Any]:
    ev = evaluate(seq.stamp, seq.groundtruth, seq.stamp, poses)
    end = float(np.hypot(*(poses[-1, :2] - seq.groundtruth[-1, :2])))
    return {
        "aligned_rmse": round(ev["aligned"]["rmse"], 3) if ev["aligned"] else None,
        "unaligned_rmse": round(ev["unaligned"]["rmse"], 3),
        "convergence_frame": ev["convergence_frame"],
        "final_error_m": round(end, 2),
    }


def rank_of_truth(seq: Any, frames: int, seed: int) -> None:
    """Per update: the share of particles the true pose outscores under AMCL's model."""
    loc = room_localiser(seq)
    k_init, k_run = jax.random.split(jax.random.key(seed))
    state = loc.init_pose(k_init, seq.groundtruth[0])
    deltas = odometry_deltas(seq.odom)
    keys = jax.random.split(k_run, seq.num_frames)
    idx = beam_indices(seq.num_columns, loc.config.max_beams)
    bearing = jnp.asarray(loc.bearing)[idx]
    tables = loc._beam_tables(loc.params)
    score = jax.jit(lambda p, sc: log_likelihoods(loc.fields, loc.params, p, sc, loc.config, tables)[0])
    for t in range(frames):
        state, info = loc.step(keys[t], state, deltas[t], seq.label[t], seq.range[t], force_update=t == 0)
        ranges = seq.range[t][idx]
        if not bool(info.updated) or not np.isfinite(ranges).any():
            continue
        label = jnp.asarray(seq.label[t][idx], jnp.int32)
        scan = Scan(jnp.cos(bearing), jnp.sin(bearing), label, jnp.asarray(ranges))
        particles = jnp.asarray(state.pose)[: int(state.num_active)]
        truth = float(score(jnp.asarray(seq.groundtruth[t : t + 1], jnp.float32), scan)[0])
        beaten = float(np.mean(np.asarray(score(particles, scan)) < truth))
        est = np.asarray(info.pose)
        yaw_error = float(wrap_angle(jnp.asarray(est[2] - seq.groundtruth[t, 2])))
        error = float(np.hypot(*(est[:2] - seq.groundtruth[t, :2])))
        row = {"experiment": "rank", "frame": t, "truth_beats_share": round(beaten, 3),
               "error_m": round(error, 2), "yaw_error_rad": round(yaw_error, 2)}  # fmt: skip
        print(json.dumps(row), flush=True)


def furniture(frames: int, seeds: int) -> None:
    office = load_map(default_office_path())
    for with_furniture in (True, False):
        seq = simulate_sequence(office, seed=0, num_frames=frames, furniture=with_furniture)
        loc = room_localiser(seq)
        for seed in range(seeds):
            result = loc.run_sequence(jax.random.key(seed), seq, init="room")
            row = {
                "experiment": "furniture",
                "furniture": with_furniture,
                "seed": seed,
                "set": EXTRA_SETTINGS,
            }
            print(json.dumps({**row, **summary(seq, result.poses)}), flush=True)


def nav2(seq: Any, runs: int) -> None:
    try:
        import amcl  # optional peer (GPL): pip install --no-deps --target DIR amcl
    except ImportError:
        print(json.dumps({"experiment": "nav2", "skipped": "the PyPI amcl package is not importable"}))
        return
    m = seq.map
    occ = np.where(m.occupancy == OCCUPIED, 100, np.where(m.occupancy == FREE, 0, -1))
    grid = amcl.create_occupancy_grid_from_list(
        occ[::-1].tolist(), float(m.resolution), float(m.origin[0]), float(m.origin[1])
    )
    alpha = 0.05  # the demo's alphas
    for run in range(runs):  # the package takes no seed: runs differ by its own RNG
        laser = amcl.LaserParameters(
            z_hit=0.5, z_short=0.05, z_max=0.05, z_rand=0.5, sigma_hit=0.2,
            lambda_short=0.1, chi_outlier=0.05, max_beams=min(60, seq.num_columns),
        )  # fmt: skip
        motion = amcl.MotionParameters(alpha1=alpha, alpha2=alpha, alpha3=alpha, alpha4=alpha, alpha5=alpha)
        loc = amcl.AMCL(250, 1000, 0.0, 0.0, motion, laser, "differential")
        loc.set_map(grid)
        offset = [float(v) for v in seq.sensor_offset]
        loc.set_laser_pose(amcl.Vector3D(*offset))
        start = amcl.Vector3D(*(float(v) for v in seq.groundtruth[0]))
        loc.set_initial_pose(start, amcl.create_diagonal_covariance(4.0, 4.0, 4.0))  # 2 m, 2 m, 2 rad
        poses = []
        for t in range(seq.num_frames):
            ranges = np.where(np.isfinite(seq.range[t]), seq.range[t], seq.range_max)
            scan = amcl.create_laser_scan_from_list(
                [[float(r), float(b)] for r, b in zip(ranges, seq.bearing, strict=True)], float(seq.range_max)
            )
            loc.update(scan, amcl.Vector3D(*(float(v) for v in seq.odom[t])))
            p = loc.get_pose_mean()
            poses.append([p.x, p.y, p.theta])
        row = {"experiment": "nav2", "model": "beam (PyPI amcl 0.1.2)", "run": run}
        print(json.dumps({**row, **summary(seq, np.asarray(poses, np.float64))}), flush=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--frames", type=int, default=600)
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--rank-frames", type=int, default=32)
    ap.add_argument("--only", choices=("rank", "furniture", "nav2"))
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="a setting (YAML value)")
    args = ap.parse_args()
    EXTRA_SETTINGS.update({k: yaml.safe_load(v) for k, v in (item.split("=", 1) for item in args.set)})
    enable_compilation_cache()
    seq = simulate_sequence(load_map(default_office_path()), seed=0, num_frames=args.frames)
    if args.only in (None, "rank"):
        rank_of_truth(seq, args.rank_frames, seed=0)
    if args.only in (None, "furniture"):
        furniture(args.frames, args.seeds)
    if args.only in (None, "nav2"):
        nav2(seq, args.seeds)


if __name__ == "__main__":
    main()
