"""The ``sedar`` command line: localise, evaluate, plot, check-map, simulate, segment, demo.

User mistakes (bad files, bad values) are one line ``FILE: FIELD: problem`` on stderr and
exit code 2; any other exception is a bug and keeps its traceback (exit 1).
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import os
import sys
import warnings
from collections.abc import Sequence as SequenceABC
from pathlib import Path
from typing import Any

import numpy as np

from sedar_jax import __version__
from sedar_jax.errors import InputError

MODES = ("amcl", "range-label", "range-combined", "rays")
DEFAULT_PARTICLES = {"room": (250, 1000), "global": (15000, 50000)}
INFO_COLUMNS = (
    "frame",
    "stamp",
    "updated",
    "resampled",
    "num_active",
    "ess",
    "cluster_weight",
    "localised",
    "fallback",
    "odom_jump",
    "no_terms",
    "cov_xx",
    "cov_xy",
    "cov_yy",
    "cov_tt",
    "rays_unfinished",
    "exponent",
    "stamp_gap",
    "door_seen",
)
#: A frame whose stamp step exceeds this many times the median step follows dropped frames.
STAMP_GAP_FACTOR = 1.5


def parse_particles(text: str | None, init: str) -> tuple[int, int, bool]:
    """``N`` (fixed, KLD off) or ``MIN:MAX`` (KLD-adaptive) -> (min, max, fixed)."""
    if text is None:
        lo, hi = DEFAULT_PARTICLES[init]
        return lo, hi, False
    try:
        if ":" in text:
            lo_s, hi_s = text.split(":", 1)
            lo, hi = int(lo_s), int(hi_s)
            fixed = False
        else:
            lo = hi = int(text)
            fixed = True
    except ValueError:
        raise InputError("argument", "--particles", f"expected N or MIN:MAX, got {text!r}") from None
    if lo < 1 or hi < lo:
        raise InputError("argument", "--particles", f"need 1 <= MIN <= MAX, got {text!r}")
    return lo, hi, fixed


def parse_pose(text: str) -> tuple[float, float, float]:
    """``x,y,theta`` -> floats (finite)."""
    try:
        values = tuple(float(v) for v in text.split(","))
    except ValueError:
        raise InputError("argument", "--init-pose", f"expected x,y,theta, got {text!r}") from None
    if len(values) != 3 or not all(np.isfinite(values)):
        raise InputError("argument", "--init-pose", f"expected three finite numbers x,y,theta, got {text!r}")
    return values  # type: ignore[return-value]


def stamp_gaps(stamps: np.ndarray) -> np.ndarray:
    """bool[T]: frames whose step from the previous stamp is more than
    ``STAMP_GAP_FACTOR`` times the median step (frames were dropped before them)."""
    stamps = np.asarray(stamps, np.float64)
    gaps = np.zeros(stamps.shape[0], bool)
    if stamps.shape[0] > 2:
        step = np.diff(stamps)
        gaps[1:] = step > STAMP_GAP_FACTOR * np.median(step)
    return gaps


def format_info_csv(
    stamps: np.ndarray, info: dict[str, np.ndarray], covariance: np.ndarray, learns_doors: bool = False
) -> str:
    """The per-frame ``EST.info.csv`` text; ``door_seen`` is filled only when the run
    learns it (``ray_doors: learn``)."""
    out = io.StringIO()
    writer = csv.writer(out)
    writer.writerow(INFO_COLUMNS)
    gaps = stamp_gaps(stamps)
    unfinished = info.get("rays_unfinished", np.zeros(len(stamps), np.int32))
    exponent = info.get("exponent", np.zeros(len(stamps), np.float32))
    for t in range(len(stamps)):
        c = covariance[t]
        writer.writerow(
            [
                t,
                f"{stamps[t]:.9f}",
                int(info["updated"][t]),
                int(info["resampled"][t]),
                int(info["num_active"][t]),
                f"{info['ess'][t]:.3f}",
                f"{info['cluster_weight'][t]:.6f}",
                int(info["localised"][t]),
                int(info["fallback"][t]),
                int(info["odom_jump"][t]),
                int(info["no_terms"][t]),
                f"{c[0, 0]:.6g}",
                f"{c[0, 1]:.6g}",
                f"{c[1, 1]:.6g}",
                f"{c[2, 2]:.6g}",
                int(unfinished[t]),
                f"{exponent[t]:.4g}",
                int(gaps[t]),
                f"{info['door_seen'][t]:.4f}" if learns_doors else "",
            ]
        )
    return out.getvalue()


def build_settings(config_path: str | None, overrides: dict[str, Any]) -> Any:
    """Defaults < config file < CLI overrides."""
    from sedar_jax.config import Settings, load_settings, settings_from_mapping

    settings = load_settings(config_path) if config_path else Settings()
    return settings_from_mapping(overrides, "command line", settings) if overrides else settings


def localise(
    sequence_dir: str | Path,
    mode: str,
    init: str,
    out: str | Path,
    particles: str | None = None,
    ghost_factor: float | None = None,
    seed: int = 0,
    config_path: str | None = None,
    init_pose: tuple[float, float, float] | None = None,
    progress: bool = True,
    sequence: Any = None,
) -> dict[str, Any]:
    """Run the filter on a sequence directory and write ``out`` (+ ``.info.csv``, ``.config.yaml``).

    Returns a small summary dict (frames, updates, fallbacks, localised at the end).
    """
    import jax
    import yaml

    from sedar_jax.api import Localiser, enable_compilation_cache
    from sedar_jax.config import settings_to_dict
    from sedar_jax.io.atomic import atomic_write_text, check_writable
    from sedar_jax.io.sequence import load_sequence
    from sedar_jax.io.tum import write_tum
    from sedar_jax.progress import Progress

    if mode not in MODES:
        raise InputError("argument", "--mode", f"expected one of {', '.join(MODES)}, got {mode!r}")
    if init not in DEFAULT_PARTICLES:
        raise InputError("argument", "--init", f"expected global or room, got {init!r}")
    if Path(out).is_dir():
        raise InputError("argument", "--out", f"{out} is a directory; expected the estimate's TUM file name")
    problem = check_writable(out)
    if problem is not None:
        raise InputError("argument", "--out", f"cannot write {out}: {problem}")
    enable_compilation_cache()
    seq = sequence if sequence is not None else load_sequence(sequence_dir)
    lo, hi, fixed = parse_particles(particles, init)
    overrides: dict[str, Any] = {"min_particles": lo, "max_particles": hi}
    if ghost_factor is not None:
        overrides["ghost_factor"] = ghost_factor
    settings = build_settings(config_path, overrides)
    if mode != "amcl" and not np.any(seq.label):
        # range-combined keeps its range terms on unlabelled columns; the others have none.
        alone = "range alone" if mode == "range-combined" else "odometry alone"
        warnings.warn(f"{sequence_dir}: label: every label is 0; mode {mode} runs on {alone}", stacklevel=2)
    if mode != "rays" and not np.any(np.isfinite(seq.range)):
        warnings.warn(
            f"{sequence_dir}: range: no finite range; mode {mode} runs on odometry alone", stacklevel=2
        )
    loc = Localiser.for_sequence(seq, mode, settings, fixed_particles=fixed)
    with Progress(seq.num_frames, "frames", f"localise {mode}", enabled=progress) as bar:
        result = loc.run_sequence(
            jax.random.key(seed), seq, init=init, init_pose=init_pose, chunk=64, progress=bar
        )
    if not np.all(np.isfinite(result.poses)):
        raise RuntimeError("the filter produced a non-finite pose (this is a bug)")
    out = Path(out)
    write_tum(out, seq.stamp, result.poses)
    stem = out.with_suffix("")
    learns_doors = mode == "rays" and loc.config.ray_doors == "learn"
    info_csv = format_info_csv(seq.stamp, result.info, result.covariance, learns_doors)
    atomic_write_text(f"{stem}.info.csv", info_csv)
    effective = {
        "sedar_jax_version": __version__,
        "sequence": str(sequence_dir),
        "mode": mode,
        "init": init,
        "init_pose": list(init_pose) if init_pose else None,
        "seed": seed,
        "particles": {"min": lo, "max": hi, "kld": not fixed},
        "settings": settings_to_dict(loc.settings),  # with the mode's values filled in
        "fields": {
            "classes": list(loc.report.class_names),
            "priors": list(loc.report.priors),
            "init_region": loc.report.init_region,
            "init_cells": loc.report.num_init_cells,
        },
    }
    atomic_write_text(f"{stem}.config.yaml", yaml.safe_dump(effective, sort_keys=False))
    info = result.info
    doors_not_shut = doors_open = None
    if learns_doors:
        from sedar_jax.pf.ray_doors import DOOR_SEEN_OPEN, DOOR_SEEN_SHUT, door_shares, shut_share

        shares = np.asarray(shut_share(door_shares(result.final_state.door_counts), loc.fields, loc.params))
        doors_not_shut = int(np.sum(shares < DOOR_SEEN_SHUT))
        doors_open = int(np.sum(shares < DOOR_SEEN_OPEN))
    return {
        "frames": int(seq.num_frames),
        "updates": int(info["updated"].sum()),
        "fallbacks": int(info["fallback"].sum()),
        "odom_jumps": int(info["odom_jump"].sum()),
        "updates_without_terms": int(info["no_terms"].sum()),
        "rays_unfinished": int(info["rays_unfinished"].sum()),
        "stamp_gaps": int(stamp_gaps(seq.stamp).sum()),
        "localised_at_end": bool(info["localised"][-1]),
        "door_seen_at_end": float(info["door_seen"][-1]) if learns_doors else None,
        # doors that ray_doors "learn" no longer takes for shut (it reads beyond them):
        # those it takes for open, plus the undecided ones it scores either way
        "doors_not_shut_at_end": doors_not_shut,
        "doors_open_at_end": doors_open,
        "final_pose": [float(v) for v in result.poses[-1]],
        "result": result,
    }


def _cmd_localise(args: argparse.Namespace) -> int:
    init_pose = parse_pose(args.init_pose) if args.init_pose else None
    summary = localise(
        args.sequence,
        args.mode,
        args.init,
        args.out,
        args.particles,
        args.ghost_factor,
        args.seed,
        args.config,
        init_pose,
        progress=not args.quiet,
    )
    summary.pop("result")
    print(json.dumps(summary))
    return 0


def _cmd_evaluate(args: argparse.Namespace) -> int:
    from sedar_jax.metrics import evaluate_files

    report = evaluate_files(args.groundtruth, args.estimate)
    matched, total = report["num_matched"], report["num_groundtruth"]
    if matched < total:
        warnings.warn(
            f"{args.estimate}: {total - matched} of the {total} ground-truth poses have no estimate; "
            "the figures cover the matched ones only",
            stacklevel=1,
        )
    if args.json:
        print(json.dumps(report))
        return 0
    print(f"matched poses: {matched}" + (f" of {total} ground-truth poses" if matched < total else ""))
    for kind in ("aligned", "unaligned"):
        stats = report[kind]
        if stats is None:
            print(f"{kind:>9}: degenerate alignment (straight or static trajectory)")
            continue
        print(f"{kind:>9}: " + "  ".join(f"{k} {v:.4f}" for k, v in stats.items()))
    print(f"convergence frame (error below 1 m from there to the end): {report['convergence_frame']}")
    print(f"success 1 m: {report['success_1m']}  success 0.5 m: {report['success_0_5m']}")
    print(f"yaw RMSE: {report['yaw_rmse_deg']:.2f} deg")
    return 0


def _near_threshold_problem(grey: dict[str, Any], meta: dict[str, Any]) -> str:
    """One check-map line for a grey level that sits next to a threshold."""
    name, p = grey["threshold"], grey["occupancy"]
    move = "below" if name == "free_thresh" else "above"
    return (
        f"{grey['pixels']} pixels ({grey['share']:.0%}) have grey {grey['grey']:g}: occupancy {p:.3f}, "
        f"just {'under' if move == 'below' else 'over'} {name} {meta[name]:g}, so they read as "
        f"{grey['reads_as']}; if they mean unknown, set {name} {move} {p:.3f} (map_server's unknown "
        "grey is 205, occupancy 0.196)"
    )


def check_map_report(path: str | Path) -> dict[str, Any]:
    """What a map holds and what looks wrong with it."""
    from scipy import ndimage

    from sedar_jax.config import Settings
    from sedar_jax.fields import build_fields
    from sedar_jax.io.maps import FREE, OCCUPIED, UNKNOWN, greys_near_thresholds, load_map

    m = load_map(path)
    _, report = build_fields(m)
    sigma_hit = Settings().sigma_hit
    classes = []
    for name, cid, count, prior in zip(
        report.class_names, report.class_ids, report.cell_counts, report.priors, strict=True
    ):
        classes.append(
            {
                "id": cid,
                "name": name,
                "cells": count,
                "prior": round(prior, 5),
                "sigma_m": round(sigma_hit / np.sqrt(prior), 4) if prior > 0 else None,
            }
        )
    problems = []
    for c in classes:
        if c["cells"] == 0:
            problems.append(f"class {c['name']} has no cells: its observations add no term")
    if m.class_id("door") is None or not m.mask("door").any():
        problems.append("no door cells: the ghost prior then forbids crossing any wall")
    door = m.mask("door")
    if door.any() and np.any(m.occupancy[door] == OCCUPIED):
        problems.append(
            f"{int(np.sum(m.occupancy[door] == OCCUPIED))} door cells are occupied (doors should be passable)"
        )
    doors_found = int(ndimage.label(door, structure=np.ones((3, 3)))[1]) if door.any() else 0
    if not report.init_region.startswith("free cells enclosed"):
        problems.append(f"no enclosed building found: global init uses {report.init_region}")
    for grey in greys_near_thresholds(m):
        problems.append(_near_threshold_problem(grey, m.meta))
    res = m.resolution
    return {
        "map": str(path),
        "size_px": [m.width, m.height],
        "size_m": [round(m.width * res, 3), round(m.height * res, 3)],
        "resolution": res,
        "origin": list(m.origin),
        "cells": {
            "free": int(np.sum(m.occupancy == FREE)),
            "occupied": int(np.sum(m.occupancy == OCCUPIED)),
            "unknown": int(np.sum(m.occupancy == UNKNOWN)),
        },
        "classes": classes,
        "doors_found": doors_found,
        "free_interior_m2": round(report.num_init_cells * res * res, 2),
        "init_region": report.init_region,
        "problems": problems,
    }


def _cmd_check_map(args: argparse.Namespace) -> int:
    report = check_map_report(args.map)
    if args.json:
        print(json.dumps(report))
        return 0
    print(
        f"{report['map']}: {report['size_px'][0]} x {report['size_px'][1]} px, "
        f"{report['size_m'][0]} x {report['size_m'][1]} m at {report['resolution']} m/px, "
        f"origin [{', '.join(f'{v:g}' for v in report['origin'])}]"
    )
    print(f"cells: {report['cells']}")
    for c in report["classes"]:
        print(
            f"  class {c['id']} {c['name']}: {c['cells']} cells, prior {c['prior']}, sigma {c['sigma_m']} m"
        )
    print(
        f"doors found: {report['doors_found']}; free interior area {report['free_interior_m2']} m^2 "
        f"({report['init_region']})"
    )
    for p in report["problems"]:
        print(f"  problem: {p}")
    if not report["problems"]:
        print("  no problems found")
    return 0


def _cmd_plot(args: argparse.Namespace) -> int:
    from sedar_jax.io.sequence import load_sequence
    from sedar_jax.io.tum import read_tum
    from sedar_jax.metrics import MAX_STAMP_DIFF, associate, convergence_frame, per_frame_errors
    from sedar_jax.plots import plot_errors, plot_paths

    seq = load_sequence(args.sequence)
    estimates, conv, errors = {}, {}, {}
    for path in args.estimates:
        stamps, poses = read_tum(path)
        name = Path(path).stem
        estimates[name] = poses
        if seq.groundtruth is not None:
            if len(associate(seq.stamp, stamps)[0]) == 0:
                raise InputError(path, "", f"no stamp is within {MAX_STAMP_DIFF} s of the sequence's stamps")
            err = per_frame_errors(seq.stamp, seq.groundtruth, stamps, poses)
            errors[name] = err
            conv[name] = convergence_frame(err)
        else:
            conv[name] = None
    out = Path(args.out)
    gt = seq.groundtruth if seq.groundtruth is not None else np.zeros((0, 3))
    plot_paths(out, seq.map, gt, estimates, conv, title=str(args.sequence))
    if errors:
        plot_errors(out.with_name(out.stem + "_errors.png"), errors, title=str(args.sequence))
    print(f"wrote {out}")
    return 0


def _cmd_simulate(args: argparse.Namespace) -> int:
    from sedar_jax.io.maps import load_map
    from sedar_jax.sim.office import default_office_path
    from sedar_jax.sim.simulate import simulate, write_sequence_dir

    size = None
    if args.camera_height != 1.0 and not args.rgb:
        raise InputError("argument", "--camera-height", "only with --rgb (the camera frames' height)")
    if args.rgb:
        # numpy/yaml only: segmentation.camera loads neither torch nor jax
        from segmentation.camera import parse_image_size

        size = parse_image_size(args.image_size)
        from segmentation.render import MAX_CAMERA_HEIGHT_M, MIN_CAMERA_HEIGHT_M

        if not MIN_CAMERA_HEIGHT_M <= args.camera_height <= MAX_CAMERA_HEIGHT_M:
            raise InputError(
                "argument",
                "--camera-height",
                f"{args.camera_height} m is outside {MIN_CAMERA_HEIGHT_M}-{MAX_CAMERA_HEIGHT_M} m",
            )
    map_path = Path(args.map) if args.map else default_office_path()
    semantic_map = load_map(map_path)
    if args.columns < 1:
        raise InputError("argument", "--columns", f"must be >= 1, got {args.columns}")
    if args.frames is not None and args.frames < 2:
        raise InputError(
            "argument", "--frames", f"must be >= 2 (leave it out for the whole route), got {args.frames}"
        )
    kwargs: dict[str, Any] = {"num_columns": args.columns}
    if args.frames is not None:
        kwargs["num_frames"] = args.frames
    if args.no_range:
        kwargs["range_mode"] = "none"
    if not 0.0 <= args.doors_open <= 1.0:
        raise InputError("argument", "--doors-open", f"SHARE must be in [0, 1], got {args.doors_open}")
    if args.doors_open > 0:
        if args.rgb:
            raise InputError("argument", "--doors-open", "not with --rgb: the renderer draws every door shut")
        kwargs["doors_open"] = True if args.doors_open == 1.0 else args.doors_open
    sim = simulate(semantic_map, seed=args.seed, **kwargs)
    seq = sim.sequence
    write_sequence_dir(seq, args.out)
    summary: dict[str, Any] = {
        "sequence": str(args.out),
        "frames": int(seq.num_frames),
        "columns": int(seq.num_columns),
    }
    if size is not None:
        # numpy/OpenCV only: the renderer loads neither torch nor jax
        from segmentation.camera import Camera
        from segmentation.sim_frames import write_simulation_frames

        camera = Camera.kinect(*size, height_m=args.camera_height)
        camera = write_simulation_frames(args.out, sim, camera=camera, seed=args.seed)
        summary["camera"] = {"width": camera.width, "height": camera.height}
    print(json.dumps(summary))
    return 0


def _cmd_segment(args: argparse.Namespace) -> int:
    import segmentation  # torch is loaded only here

    summary = segmentation.segment_sequence(
        args.sequence,
        weights=args.weights,
        batch_size=args.batch_size,
        progress=not args.quiet,
        floor_range_max=args.floor_range,
        from_labels=args.from_labels,
        flip=args.flip,
        rescale=args.rescale,
        **({} if args.min_confidence is None else {"min_confidence": args.min_confidence}),
    )
    print(json.dumps(summary))
    return 0


def _cmd_demo(args: argparse.Namespace) -> int:
    from sedar_jax.demo import run_demo

    run_demo(Path(args.out), quick=args.quick, seeds=args.seeds, progress=not args.quiet)
    return 0


def _cmd_sweep(args: argparse.Namespace) -> int:
    from sedar_jax.sweep import main as sweep_main

    return sweep_main(args)


def add_doors_open_argument(parser: argparse.ArgumentParser) -> None:
    """``--doors-open [SHARE]`` of the simulator (also used by bench scripts): 0 (the
    default) shut, 1 (the flag alone) all open, in between each door with that
    probability."""
    parser.add_argument(
        "--doors-open",
        nargs="?",
        type=float,
        const=1.0,
        default=0.0,
        metavar="SHARE",
        help="the world's doors stand open: columns see through doorways; with SHARE in (0, 1) each "
        "door opens with that probability (docs/RELIABILITY.md section 5)",
    )


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="sedar", description="SeDAR semantic floorplan localisation (JAX)")
    parser.add_argument("--version", action="version", version=f"sedar-jax {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("localise", help="run the filter on a sequence directory")
    p.add_argument("sequence", help="sequence directory (map.yaml, sequence.npz, [groundtruth.tum])")
    p.add_argument("--mode", required=True, choices=MODES, help="sensor model")
    p.add_argument("--init", required=True, choices=("global", "room"), help="initialisation")
    p.add_argument(
        "--particles", help="N (fixed) or MIN:MAX (KLD-adaptive); default 250:1000 room, 15000:50000 global"
    )
    p.add_argument(
        "--ghost-factor", type=float, help="eps_g of the ghost prior (default 3; not used by amcl)"
    )
    p.add_argument("--seed", type=int, default=0, help="PRNG seed (same seed, same result)")
    p.add_argument("--config", help="YAML settings (ours or a nav2 amcl params file)")
    p.add_argument(
        "--init-pose", help="x,y,theta centre of the room-level start (default: first ground truth)"
    )
    p.add_argument("--out", required=True, help="estimate TUM file; .info.csv and .config.yaml go beside it")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_localise)

    p = sub.add_parser("evaluate", help="ATE of an estimate against ground truth (TUM files)")
    p.add_argument("groundtruth")
    p.add_argument("estimate")
    p.add_argument("--json", action="store_true", help="print one JSON object only")
    p.set_defaults(func=_cmd_evaluate)

    p = sub.add_parser("plot", help="floorplan with ground truth and estimated paths, error vs frame")
    p.add_argument("sequence")
    p.add_argument("estimates", nargs="+", help="TUM estimate files")
    p.add_argument("--out", required=True, help="PNG path (an _errors.png goes beside it)")
    p.set_defaults(func=_cmd_plot)

    p = sub.add_parser("check-map", help="what a map holds and what is wrong with it")
    p.add_argument("map", help="map.yaml")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=_cmd_check_map)

    p = sub.add_parser("simulate", help="simulate a sequence on a map (default: the built-in office)")
    p.add_argument("--map", help="map.yaml (default: the built-in office)")
    p.add_argument("--out", required=True, help="sequence directory to write")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--frames", type=int, help="number of frames (default: the whole planned route)")
    p.add_argument("--columns", type=int, default=64, help="scanline columns K")
    p.add_argument("--no-range", action="store_true", help="RGB-only: every range NaN")
    add_doors_open_argument(p)
    p.add_argument(
        "--rgb",
        action="store_true",
        help="also render camera frames (rgb/, depth/, labels/, camera.yaml) along the ground truth, "
        "in the simulated world (shifted doors, furniture); `sedar segment` labels them",
    )
    p.add_argument("--image-size", default="160x120", help="camera frames' WxH with --rgb (58 deg HFOV)")
    p.add_argument(
        "--camera-height",
        type=float,
        default=1.0,
        metavar="M",
        help="camera height above the floor with --rgb, metres (optical axis horizontal; default 1.0)",
    )
    p.set_defaults(func=_cmd_simulate)

    p = sub.add_parser("segment", help="label a sequence's RGB frames with the CNN (loads torch)")
    p.add_argument("sequence")
    p.add_argument("--weights", help="state_dict file (default: the shipped weights)")
    p.add_argument("--batch-size", type=int, default=16)
    p.add_argument(
        "--floor-range",
        type=float,
        nargs="?",
        const=8.0,
        default=None,
        metavar="MAX_M",
        help="ranges from where the network's floor ends (camera.yaml's height_m, horizontal axis) "
        "for columns without depth, up to MAX_M (default 8 m): range modes from RGB alone",
    )
    p.add_argument(
        "--from-labels",
        action="store_true",
        help="use the ground-truth labels/ images instead of the network (a perfect segmenter)",
    )
    p.add_argument(
        "--no-flip",
        dest="flip",
        action="store_false",
        help="label each frame once (default: average the network's output with that of the mirrored "
        "frame, twice the work)",
    )
    p.add_argument(
        "--native-size",
        dest="rescale",
        action="store_false",
        help="feed the frames at their own size (default: resized so that a pixel spans the angle it "
        "did in training, 160 x 120 at 58 degrees, and the labels resized back)",
    )
    p.add_argument(
        "--min-confidence",
        type=float,
        default=None,
        metavar="P",
        help="a column whose label holds less than this share of the network's probability in the "
        "horizon band becomes 0, unknown (default: segmentation.segment.DEFAULT_MIN_CONFIDENCE, 0.6, "
        "chosen on unseen test buildings; 0 keeps every label)",
    )
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=_cmd_segment)

    p = sub.add_parser("demo", help="the paper's experiments on the built-in office")
    p.add_argument("--out", default="demo_out", help="output directory")
    p.add_argument("--quick", action="store_true", help="short run with fewer particles (smoke test)")
    p.add_argument("--seeds", type=int, help="seeds per approach")
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=_cmd_demo)

    # Everything after `sweep` goes to sedar_jax.sweep's own parser (SWEEP.yaml [--out DIR]
    # [--executor local|ray] [--address ADDR] [--batch-size N], or `report DIR`).
    p = sub.add_parser(
        "sweep",
        help="batched ablation sweeps: sedar sweep SWEEP.yaml [--out DIR] | sedar sweep report DIR",
        add_help=False,
    )
    p.add_argument("args", nargs=argparse.REMAINDER)
    p.set_defaults(func=_cmd_sweep)
    return parser


def _one_line_warning(
    message: Warning | str, category: type[Warning], filename: str, lineno: int, line: str | None = None
) -> str:
    """A warning as one line, like the errors (Python's default adds the source line)."""
    return f"sedar: warning: {message}\n"


def main(argv: SequenceABC[str] | None = None) -> int:
    """Entry point of the ``sedar`` console script."""
    argv = list(sys.argv[1:] if argv is None else argv)
    default_format = warnings.formatwarning
    warnings.formatwarning = _one_line_warning
    try:
        if argv and argv[0] == "sweep":
            # argparse's REMAINDER will not take a leading option (``sedar sweep --help``),
            # so the sweep's own parser gets everything after the word.
            from sedar_jax.sweep import main as sweep_main

            return int(sweep_main(argv[1:]) or 0)
        args = build_parser().parse_args(argv)
        return int(args.func(args) or 0)
    except InputError as exc:
        print(f"sedar: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        # Every command writes its outputs atomically (a sweep row by row), so what is
        # on disk is whole; a traceback would only hide that.
        print("sedar: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        # The reader went away (``sedar evaluate --json ... | head``): nothing left to say,
        # and the interpreter's final flush must not print a traceback either.
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 1
    finally:
        warnings.formatwarning = default_format


if __name__ == "__main__":
    sys.exit(main())
