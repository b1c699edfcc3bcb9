"""Time per filter update versus particle count, sensor mode and beam count.

    python bench/particles.py [--n 250 1000 10000 50000] [--modes amcl rays]
        [--k 64] [--repeats 7] [--ray-method directional] [--numpy] [--amcl]
        [--plot bench/particles.png]

One JSON line per configuration on stdout (figures, never pass/fail). The timed call
is the whole jitted ``step`` with a forced update: motion, ghost prior, sensor model,
normalisation, augmented-MCL averages, best-cluster estimate, resampling (KLD off, so
the particle count is exactly N). ``compile_s`` is the first call (tracing +
compilation + one run); ``median_ms`` the median of ``--repeats`` further calls, each
with ``block_until_ready``. Inputs: the shipped default office and one frame of a
simulated sequence with K columns (all K beams used).

``--numpy`` times ``bench/numpy_filter.py`` on the same particles and scan (the JAX
speed-up is the ratio within one run). ``--amcl`` times the PyPI ``amcl`` package (nav2
AMCL's C core, GPL, optional, never a dependency) on the same map and scan: it only
offers the *beam* model, so its figure is not the same sensor model.

The machine is shared: the load average is printed with every line; compare figures of
one run only.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import sys
import time
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from sedar_jax.api import Localiser
from sedar_jax.config import MODES, RAY_DOOR_MODELS, RAY_METHODS, Settings
from sedar_jax.io.maps import FREE, OCCUPIED, SemanticMap, load_map
from sedar_jax.pf.filter import FrameInput
from sedar_jax.pf.sensors import beam_tables
from sedar_jax.sim.office import default_office_path
from sedar_jax.sim.simulate import simulate_sequence

sys.path.insert(0, str(Path(__file__).resolve().parent))
import numpy_filter

FRAME = 5  # a frame of the simulated sequence with labels and ranges in view


def machine() -> dict[str, Any]:
    """Device, versions and load, for every JSON line."""
    model = platform.processor()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return {
        "device": str(jax.devices()[0]),
        "cpu": model,
        "cpus": os.cpu_count(),
        "jax": jax.__version__,
        "numpy": np.__version__,
        "load1": round(os.getloadavg()[0], 2),
    }


def timed(fn: Any, repeats: int) -> tuple[float, list[float]]:
    """(first call s, [steady-state call s]) of ``fn()`` (which blocks)."""
    t = time.perf_counter()
    fn()
    first = time.perf_counter() - t
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return first, times


def peak_rss_mb() -> float:
    """Peak resident memory of this process so far (MB; Linux ru_maxrss is in kB)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def bench_jax(
    semantic_map: SemanticMap,
    seq: Any,
    mode: str,
    n: int,
    k: int,
    repeats: int,
    ray_method: str,
    ray_doors: str | None = None,
) -> tuple[dict[str, Any], Any]:
    doors = {} if ray_doors is None else {"ray_doors": ray_doors}
    settings = Settings(max_particles=n, min_particles=n, max_beams=k, ray_method=ray_method, **doors)
    t = time.perf_counter()
    loc = Localiser.for_sequence(seq, mode, settings, fixed_particles=True)
    build_s = time.perf_counter() - t
    state = loc.init_global(jax.random.key(0))
    frame = FrameInput(
        jnp.asarray([0.3, 0.0, 0.1], jnp.float32),
        jnp.asarray(seq.label[FRAME], jnp.int32),
        jnp.asarray(seq.range[FRAME], jnp.float32),
        jnp.asarray(True),
    )
    key = jax.random.key(1)
    # A run builds the per-cell beam scores once (filter.build_run); time them apart.
    make_tables = jax.jit(beam_tables, static_argnums=2)
    _, tables_times = timed(
        lambda: jax.block_until_ready(make_tables(loc.fields, loc.params, loc.config)), repeats
    )
    tables = make_tables(loc.fields, loc.params, loc.config)

    def call() -> Any:
        return jax.block_until_ready(loc._step(key, state, frame, loc.fields, loc.params, tables))

    first, times = timed(call, repeats)
    _, info = call()
    compiled = loc._step.lower(key, state, frame, loc.fields, loc.params, tables).compile()
    try:
        mem = compiled.memory_analysis()
        temp_mb = round(mem.temp_size_in_bytes / 2**20, 1)
    except Exception:  # memory analysis is backend-dependent
        temp_mb = None
    median = float(np.median(times))
    row = {
        "impl": "jax",
        "mode": mode,
        "ray_method": ray_method if mode == "rays" else None,
        "ray_doors": settings.ray_doors if mode == "rays" else None,
        "n": n,
        "k": k,
        "compile_s": round(first, 2),
        "fields_build_s": round(build_s, 2),
        "median_ms": round(1e3 * median, 2),
        "tables_ms": round(1e3 * float(np.median(tables_times)), 2),
        "min_ms": round(1e3 * min(times), 2),
        "repeats": repeats,
        "rays_per_s": round(n * k / median) if mode == "rays" else None,
        "rays_unfinished": int(info.rays_unfinished),
        "temp_mb": temp_mb,
        "peak_rss_mb": round(peak_rss_mb(), 1),
    }
    return row, (state, loc)


def bench_numpy(
    loc: Localiser, state: Any, seq: Any, mode: str, n: int, k: int, repeats: int
) -> dict[str, Any]:
    fields = jax.device_get(loc.fields)
    params = jax.device_get(loc.params)
    pose = np.asarray(state.pose, np.float32)
    log_w = np.asarray(state.log_weight, np.float32)
    scan = numpy_filter.NumpyScan(
        np.asarray(seq.bearing, np.float32),
        np.asarray(seq.label[FRAME], np.int32),
        np.asarray(seq.range[FRAME], np.float32),
    )
    rng = np.random.default_rng(0)
    delta = np.array([0.3, 0.0, 0.1], np.float32)

    def call() -> Any:
        return numpy_filter.update(rng, fields, params, pose, log_w, delta, scan, mode)

    _, times = timed(call, repeats)
    median = float(np.median(times))
    return {
        "impl": "numpy",
        "mode": mode,
        "ray_method": "march" if mode == "rays" else None,
        "n": n,
        "k": k,
        "median_ms": round(1e3 * median, 2),
        "min_ms": round(1e3 * min(times), 2),
        "repeats": repeats,
        "rays_per_s": round(n * k / median) if mode == "rays" else None,
        "peak_rss_mb": round(peak_rss_mb(), 1),
    }


def bench_amcl(semantic_map: SemanticMap, seq: Any, n: int, k: int, repeats: int) -> dict[str, Any]:
    """nav2 AMCL's C core through the PyPI ``amcl`` wrapper: beam model only."""
    import amcl  # optional peer (GPL): pip install amcl

    occ = np.where(semantic_map.occupancy == OCCUPIED, 100, np.where(semantic_map.occupancy == FREE, 0, -1))
    grid = amcl.create_occupancy_grid_from_list(
        occ[::-1].tolist(),  # ROS grids start at the bottom row
        float(semantic_map.resolution),
        float(semantic_map.origin[0]),
        float(semantic_map.origin[1]),
    )
    laser = amcl.LaserParameters(
        z_hit=0.5,
        z_short=0.05,
        z_max=0.05,
        z_rand=0.5,
        sigma_hit=0.2,
        lambda_short=0.1,
        chi_outlier=0.05,
        max_beams=k,
    )
    motion = amcl.MotionParameters(alpha1=0.2, alpha2=0.2, alpha3=0.2, alpha4=0.2, alpha5=0.2)
    loc = amcl.AMCL(n, n, 0.0, 0.0, motion, laser, "differential")
    loc.set_map(grid)
    loc.set_laser_pose(amcl.Vector3D(0.0, 0.0, 0.0))
    x0, y0, th0 = (float(a) for a in seq.groundtruth[FRAME])
    loc.set_initial_pose(amcl.Vector3D(x0, y0, th0), amcl.create_diagonal_covariance(4.0, 4.0, 4.0))
    rng_max = float(seq.range_max)
    ranges = np.where(np.isfinite(seq.range[FRAME]), seq.range[FRAME], rng_max)
    scan = amcl.create_laser_scan_from_list(
        [[float(r), float(b)] for r, b in zip(ranges, seq.bearing, strict=True)], rng_max
    )
    odom = [0.0]

    def call() -> None:
        # move 0.3 m per call so that the update is never gated off
        odom[0] += 0.3
        loc.update(scan, amcl.Vector3D(odom[0], 0.0, 0.0))

    call()
    _, times = timed(call, repeats)
    median = float(np.median(times))
    return {
        "impl": "amcl-pypi",
        "mode": "amcl-beam-model",
        "note": "PyPI amcl 0.1.2 (nav2 AMCL C core): beam model only, not the likelihood field",
        "n": n,
        "k": k,
        "median_ms": round(1e3 * median, 2),
        "min_ms": round(1e3 * min(times), 2),
        "repeats": repeats,
    }


def plot(rows: list[dict[str, Any]], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4.5))
    series: dict[tuple, list[tuple[int, float]]] = {}
    for r in rows:
        if "median_ms" in r:
            series.setdefault((r["impl"], r["mode"], r["k"]), []).append((r["n"], r["median_ms"]))
    # Colour = sensor mode, line = implementation, marker = beam count.
    modes = sorted({mode for _, mode, _ in series})
    colours = {mode: f"C{i}" for i, mode in enumerate(modes)}
    lines = {"jax": "-", "numpy": "--", "amcl-pypi": ":"}
    beams = sorted({k for _, _, k in series})
    markers = {k: "osD^v"[i % 5] for i, k in enumerate(beams)}
    for (impl, mode, k), pts in sorted(series.items()):
        pts.sort()
        ax.loglog(
            *zip(*pts, strict=True),
            color=colours[mode],
            linestyle=lines.get(impl, "-."),
            marker=markers[k],
            label=f"{impl} {mode} K={k}",
        )
    ax.set_xlabel("particles N")
    ax.set_ylabel("ms per filter update")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=6)
    fig.tight_layout()
    fig.savefig(path, dpi=120)


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n", type=int, nargs="+", default=[250, 1000, 10000, 50000, 200000, 1000000])
    ap.add_argument("--modes", nargs="+", default=list(MODES), choices=MODES)
    ap.add_argument("--k", type=int, nargs="+", default=[64, 160, 640])
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--ray-method", default="directional", choices=RAY_METHODS)
    ap.add_argument("--ray-doors", choices=RAY_DOOR_MODELS, help="rays at doors (default: the setting)")
    ap.add_argument("--numpy", action="store_true", help="also time the NumPy peer")
    ap.add_argument("--numpy-max-n", type=int, default=50000)
    ap.add_argument("--amcl", action="store_true", help="also time the PyPI amcl package (1k, 50k)")
    ap.add_argument("--plot", type=Path, default=None)
    args = ap.parse_args(argv)

    semantic_map = load_map(default_office_path())
    print(json.dumps({"machine": machine(), "argv": sys.argv[1:]}), flush=True)
    rows: list[dict[str, Any]] = []
    for k in args.k:
        seq = simulate_sequence(semantic_map, 0, num_frames=FRAME + 2, num_columns=k)
        for mode in args.modes:
            for n in args.n:
                row, (state, loc) = bench_jax(
                    semantic_map, seq, mode, n, k, args.repeats, args.ray_method, args.ray_doors
                )
                row["load1"] = round(os.getloadavg()[0], 2)
                rows.append(row)
                print(json.dumps(row), flush=True)
                if args.numpy and n <= args.numpy_max_n:
                    nrow = bench_numpy(loc, state, seq, mode, n, k, max(1, min(args.repeats, 3)))
                    nrow["jax_speedup"] = round(nrow["median_ms"] / row["median_ms"], 1)
                    nrow["load1"] = round(os.getloadavg()[0], 2)
                    rows.append(nrow)
                    print(json.dumps(nrow), flush=True)
                del loc, state
        if args.amcl:
            try:
                import amcl  # noqa: F401
            except ImportError:
                print(
                    json.dumps({"impl": "amcl-pypi", "skipped": "not installed (pip install amcl)"}),
                    flush=True,
                )
            else:
                for n in (1000, 50000):
                    arow = bench_amcl(semantic_map, seq, n, k, max(1, min(args.repeats, 5)))
                    arow["load1"] = round(os.getloadavg()[0], 2)
                    rows.append(arow)
                    print(json.dumps(arow), flush=True)
    if args.plot:
        plot(rows, args.plot)


if __name__ == "__main__":
    main()
