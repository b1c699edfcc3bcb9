"""``sedar demo``: the paper's two experiments on the built-in office.

Simulates (or reuses) a run through the default office, then localises it with every
approach of the paper's tables -- AMCL, Range (label only), Range (combined), Rays
(eps_g = 3) and Rays (eps_g = 7), plus AMCL with the doors as obstacles (not in the
paper: the office's doors are shut, its map draws doorways free) -- from room-level
(250-1000 particles, Gaussian 2 m / 2 rad around the first true pose) and global
(15k-50k particles, uniform over the building) initialisation, over several seeds.
The protocol follows the paper: Range rows use eps_g = 7 at room level and 3
globally; every run starts at its maximum particle count; statistics cover every
frame, before convergence too.

Writes ``report.json``, ``report.md``, the estimates and the figures into the output
directory, and prints both tables beside the paper's published RMSE.
"""

from __future__ import annotations

import json
import platform
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from sedar_jax import __version__

PAPER_RMSE = {
    "room": {"amcl": 0.24, "range-label": 0.19, "range-combined": 0.22, "rays-eps3": 0.40, "rays-eps7": 0.58},
    "global": {
        "amcl": 7.31,
        "range-label": 6.71,
        "range-combined": 4.78,
        "rays-eps3": 7.74,
        "rays-eps7": 8.09,
    },
}
STATS = ("rmse", "mean", "median", "std", "min", "max")


@dataclass(frozen=True)
class Approach:
    """One row of the tables: the paper's, or ours where ``settings`` changes the
    demo's settings (keys and values of :class:`~sedar_jax.config.Settings`)."""

    name: str
    title: str
    mode: str
    ghost_factor: dict[str, float]
    settings: tuple[tuple[str, object], ...] = ()


APPROACHES = (
    Approach("amcl", "AMCL", "amcl", {"room": 0.0, "global": 0.0}),
    # Not in the paper: the office's doors are shut, and a range that ends on a door
    # leaf finds no obstacle in the map, which draws doorways free (range_doors).
    Approach(
        "amcl-doors-shut",
        "AMCL, doors as obstacles",
        "amcl",
        {"room": 0.0, "global": 0.0},
        (("range_doors", "shut"),),
    ),
    Approach("range-label", "Range (label only)", "range-label", {"room": 7.0, "global": 3.0}),
    Approach("range-combined", "Range (combined)", "range-combined", {"room": 7.0, "global": 3.0}),
    Approach("rays-eps3", "Rays (eps_g = 3)", "rays", {"room": 3.0, "global": 3.0}),
    Approach("rays-eps7", "Rays (eps_g = 7)", "rays", {"room": 7.0, "global": 7.0}),
)


@dataclass(frozen=True)
class DemoPlan:
    """Sizes of a demo run."""

    frames: int
    seeds_room: int
    seeds_global: int
    particles_room: tuple[int, int]
    particles_global: tuple[int, int]
    sequence_seed: int = 0


FULL = DemoPlan(
    frames=600, seeds_room=3, seeds_global=2, particles_room=(250, 1000), particles_global=(15000, 50000)
)
QUICK = DemoPlan(
    frames=200, seeds_room=1, seeds_global=1, particles_room=(250, 1000), particles_global=(2000, 5000)
)


def demo_settings_path() -> Path:
    """The YAML settings the demo uses (shipped with the package)."""
    return Path(__file__).resolve().parent / "configs" / "demo.yaml"


def prepare_sequence(out: Path, plan: DemoPlan) -> Any:
    """Simulate the office run into ``out/sequence`` (reused when it already matches)."""
    from sedar_jax.errors import InputError
    from sedar_jax.io.maps import load_map
    from sedar_jax.io.sequence import load_sequence
    from sedar_jax.sim.office import default_office_path
    from sedar_jax.sim.simulate import simulate_sequence, write_sequence_dir

    directory = out / "sequence"
    stamp_file = directory / "demo_plan.json"
    wanted = {"frames": plan.frames, "seed": plan.sequence_seed, "version": __version__}
    if stamp_file.exists():
        try:
            if json.loads(stamp_file.read_text()) == wanted:
                return load_sequence(directory)
        except (json.JSONDecodeError, InputError):
            pass
    seq = simulate_sequence(load_map(default_office_path()), seed=plan.sequence_seed, num_frames=plan.frames)
    write_sequence_dir(seq, directory)
    from sedar_jax.io.atomic import atomic_write_text

    atomic_write_text(stamp_file, json.dumps(wanted))
    return load_sequence(directory)


def _summarise(runs: list[dict]) -> dict[str, Any]:
    """Mean and spread over seeds of each statistic."""
    out: dict[str, Any] = {}
    for kind in ("aligned", "unaligned"):
        for stat in STATS:
            values = [r[kind][stat] for r in runs if r[kind] is not None]
            out[f"{kind}_{stat}"] = float(np.mean(values)) if values else None
            out[f"{kind}_{stat}_sd"] = float(np.std(values)) if values else None
    conv = [r["convergence_frame"] for r in runs]
    converged = [c for c in conv if c is not None]
    out["convergence_frames"] = conv
    out["convergence_median"] = float(np.median(converged)) if converged else None
    out["converged_runs"] = len(converged)
    out["success_1m"] = sum(bool(r["success_1m"]) for r in runs)
    out["localised_at_end"] = sum(bool(r["localised_at_end"]) for r in runs)
    out["runs"] = len(runs)
    return out


def _fmt(value: float | None, sd: float | None = None) -> str:
    if value is None:
        return "-"
    return f"{value:.2f}" if sd is None else f"{value:.2f} ± {sd:.2f}"


def format_table(init: str, summary: dict[str, dict]) -> str:
    """Markdown table of one initialisation, ours beside the paper's RMSE."""
    title = "Room-level initialisation" if init == "room" else "Global initialisation"
    lines = [
        f"### {title}",
        "",
        "| approach | paper RMSE | RMSE | mean | median | std | min | max | unaligned RMSE "
        "| converged (median frame) | success 1 m |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for approach in APPROACHES:
        s = summary[approach.name]
        conv = f"{s['converged_runs']}/{s['runs']} ({_fmt(s['convergence_median'])})"
        lines.append(
            f"| {approach.title} | {_fmt(PAPER_RMSE[init].get(approach.name))} "
            f"| {_fmt(s['aligned_rmse'], s['aligned_rmse_sd'])} | {_fmt(s['aligned_mean'])} "
            f"| {_fmt(s['aligned_median'])} | {_fmt(s['aligned_std'])} | {_fmt(s['aligned_min'])} "
            f"| {_fmt(s['aligned_max'])} | {_fmt(s['unaligned_rmse'], s['unaligned_rmse_sd'])} "
            f"| {conv} | {s['success_1m']}/{s['runs']} |"
        )
    return "\n".join(lines)


def _cloud_sample(state: Any, num: int = 4000) -> tuple[np.ndarray, np.ndarray]:
    """A weighted subsample of the live particles (for the cloud figure)."""
    n = int(state.num_active)
    pose = np.asarray(state.pose)[:n]
    w = np.exp(np.asarray(state.log_weight)[:n].astype(np.float64))
    step = max(1, n // num)
    return pose[::step], w[::step] / max(w[::step].sum(), 1e-300)


def run_demo(out: Path, quick: bool = False, seeds: int | None = None, progress: bool = True) -> dict:
    """Run the demo; returns the report dict (also written to ``out/report.json``)."""
    import jax

    from sedar_jax.api import Localiser, enable_compilation_cache
    from sedar_jax.config import load_settings, settings_from_mapping, settings_to_dict
    from sedar_jax.io.atomic import atomic_write_text
    from sedar_jax.io.tum import write_tum
    from sedar_jax.metrics import evaluate, per_frame_errors
    from sedar_jax.plots import plot_clouds, plot_errors, plot_paths
    from sedar_jax.progress import Progress

    enable_compilation_cache()
    plan = QUICK if quick else FULL
    if seeds is not None:
        plan = DemoPlan(plan.frames, seeds, seeds, plan.particles_room, plan.particles_global)
    out.mkdir(parents=True, exist_ok=True)
    started = time.monotonic()
    seq = prepare_sequence(out, plan)
    base = load_settings(demo_settings_path())
    gt = seq.groundtruth
    report: dict[str, Any] = {
        "sedar_jax_version": __version__,
        "jax_version": jax.__version__,
        "device": str(jax.devices()[0]),
        "machine": f"{platform.machine()} {platform.processor() or ''}".strip(),
        "plan": plan.__dict__,
        "settings": settings_to_dict(base),
        "runs": {"room": {}, "global": {}},
        "summary": {"room": {}, "global": {}},
    }
    total_runs = len(APPROACHES) * (plan.seeds_room + plan.seeds_global)
    clouds: list[tuple[int, tuple[np.ndarray, np.ndarray]]] = []
    with Progress(total_runs, "runs", "demo", enabled=progress) as bar:
        for init in ("room", "global"):
            lo, hi = plan.particles_room if init == "room" else plan.particles_global
            num_seeds = plan.seeds_room if init == "room" else plan.seeds_global
            settings = settings_from_mapping({"min_particles": lo, "max_particles": hi}, "demo", base)
            localisers: dict[tuple, Localiser] = {}
            estimates: dict[str, np.ndarray] = {}
            errors: dict[str, np.ndarray] = {}
            convergence: dict[str, int | None] = {}
            for approach in APPROACHES:
                key = (approach.mode, approach.settings)
                if key not in localisers:
                    own = settings_from_mapping(dict(approach.settings), "demo", settings)
                    localisers[key] = Localiser.for_sequence(seq, approach.mode, own)
                loc = localisers[key]
                params = loc.with_params(ghost_factor=approach.ghost_factor[init])
                runs = []
                for seed in range(num_seeds):
                    keep_clouds = init == "global" and approach.name == "rays-eps3" and seed == 0

                    def remember(done: int, state: Any, keep: bool = keep_clouds) -> None:
                        if keep:
                            clouds.append((done, _cloud_sample(state)))

                    t0 = time.monotonic()
                    result = loc.run_sequence(
                        jax.random.key(seed),
                        seq,
                        init=init,
                        params=params,
                        chunk=16,
                        on_chunk=remember if keep_clouds else None,
                    )
                    elapsed = time.monotonic() - t0
                    write_tum(
                        out / "estimates" / init / f"{approach.name}-seed{seed}.tum", seq.stamp, result.poses
                    )
                    ev = evaluate(seq.stamp, gt, result.stamps, result.poses)
                    ev["localised_at_end"] = bool(result.info["localised"][-1])
                    ev["seconds"] = round(elapsed, 2)
                    ev["updates"] = int(result.info["updated"].sum())
                    ev["fallbacks"] = int(result.info["fallback"].sum())
                    runs.append(ev)
                    if seed == 0:
                        estimates[approach.title] = result.poses
                        errors[approach.title] = per_frame_errors(seq.stamp, gt, result.stamps, result.poses)
                        convergence[approach.title] = ev["convergence_frame"]
                    bar.advance()
                report["runs"][init][approach.name] = runs
                report["summary"][init][approach.name] = _summarise(runs)
            title = "room-level" if init == "room" else "global"
            plot_paths(
                out / f"paths_{init}.png",
                seq.map,
                gt,
                estimates,
                convergence,
                title=f"Built-in office, {title} initialisation (seed 0)",
            )
            plot_errors(
                out / f"errors_{init}.png", errors, title=f"Error per frame, {title} initialisation (seed 0)"
            )
    if clouds:
        _plot_cloud_figure(out / "clouds_global.png", seq, clouds, report, plot_clouds)
    report["seconds"] = round(time.monotonic() - started, 1)
    markdown = "\n\n".join(
        [
            "# sedar demo: the paper's experiments on the built-in office",
            f"{plan.frames} frames, seeds: room {plan.seeds_room}, global {plan.seeds_global}; "
            f"particles room {plan.particles_room}, global {plan.particles_global}; "
            f"settings {demo_settings_path().name}; {report['seconds']} s on {report['device']}.",
            "ATE in metres, Horn-aligned unless marked unaligned; RMSE as mean ± sd over seeds.",
            format_table("room", report["summary"]["room"]),
            format_table("global", report["summary"]["global"]),
        ]
    )
    atomic_write_text(out / "report.md", markdown + "\n")
    atomic_write_text(out / "report.json", json.dumps(report, indent=1))
    print(markdown)
    return report


def _plot_cloud_figure(path: Path, seq: Any, clouds: list, report: dict, plot_clouds: Any) -> None:
    """Particle clouds of the global Rays (eps_g = 3) run: start, mid-convergence, converged."""
    conv = report["runs"]["global"]["rays-eps3"][0]["convergence_frame"]
    frames = [done for done, _ in clouds]
    if conv is None:
        picks = [frames[0], frames[len(frames) // 2], frames[-1]]
        names = ["start", "middle", "end (not converged)"]
    else:
        after = [f for f in frames if f >= conv] or [frames[-1]]
        mid = [f for f in frames if 0 < f < conv] or [frames[0]]
        picks = [frames[0], mid[len(mid) // 2], after[0]]
        names = ["start", "mid-convergence", "converged"]
    by_frame = dict(clouds)
    gt = seq.groundtruth
    panels = [(f"{n} (frame {f})", by_frame[f][0], by_frame[f][1]) for n, f in zip(names, picks, strict=True)]
    plot_clouds(path, seq.map, panels, [gt[min(max(f - 1, 0), len(gt) - 1)] for f in picks])
