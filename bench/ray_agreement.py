"""Hit-cell agreement of each ray method with the exact DDA traversal (tests/oracle.py).

    python bench/ray_agreement.py [--rays 20000] [--bins 32] [--lut-bins 64 128 256]

Random rays from free cells of the default office (10 m range): the share of the
oracle's hits that each method ends in the same cell (and within one cell, and on a
cell of the same class), its steps budget use (unfinished rays) and the table's size
and build time. One JSON line per method (and per bin count of the first-hit table).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from sedar_jax.fields import build_fields
from sedar_jax.io.maps import load_map
from sedar_jax.pf.ray_lut import build_first_hit_table, lookup_rays
from sedar_jax.pf.raycast import cast_rays, default_stages
from sedar_jax.sim.office import default_office_path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from oracle import dda, oracle_fields


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rays", type=int, default=20000)
    ap.add_argument("--bins", type=int, default=32)
    ap.add_argument("--steps", type=int, default=64)
    ap.add_argument("--lut-bins", type=int, nargs="*", default=[64, 128, 256])
    args = ap.parse_args(argv)
    semantic_map = load_map(default_office_path())
    t = time.perf_counter()
    fields_np, _ = build_fields(semantic_map)
    base_s = time.perf_counter() - t
    t = time.perf_counter()
    with_table, _ = build_fields(semantic_map, ray_bins=args.bins)
    table_s = time.perf_counter() - t - base_s
    fields = jax.device_put(with_table)
    stop = oracle_fields(semantic_map).stop if semantic_map.height * semantic_map.width < 10**4 else None
    if stop is None:  # the brute-force oracle fields are too slow here; the stop mask is cheap
        stop = with_table.ray_dist < 0
    rng = np.random.default_rng(0)
    rows, cols = np.nonzero(~stop)
    pick = rng.integers(0, len(rows), args.rays)
    height, width = stop.shape
    u0 = (cols[pick] + rng.uniform(0, 1, args.rays)).astype(np.float32)
    v0 = (height - 1 - rows[pick] + rng.uniform(0, 1, args.rays)).astype(np.float32)
    angle = rng.uniform(-math.pi, math.pi, args.rays)
    du, dv = np.cos(angle).astype(np.float32), np.sin(angle).astype(np.float32)
    max_cells = 10.0 / float(semantic_map.resolution)
    ref = [
        dda(stop, float(a), float(b), float(c), float(d), max_cells)
        for a, b, c, d in zip(u0, v0, du, dv, strict=True)
    ]
    is_hit = np.array([r.kind == "hit" for r in ref])
    cell = np.array([r.row * width + r.col for r in ref])
    cast = jax.jit(cast_rays, static_argnums=6)
    labels = semantic_map.labels.reshape(-1)

    def report(method: str, hit: np.ndarray, flat: np.ndarray, extra: dict) -> None:
        same = is_hit & hit & (flat == cell)
        rows_apart = np.abs(flat // width - cell // width)
        cols_apart = np.abs(flat % width - cell % width)
        near = is_hit & hit & (rows_apart <= 1) & (cols_apart <= 1)
        same_label = is_hit & hit & (labels[flat] == labels[np.clip(cell, 0, labels.size - 1)])
        print(
            json.dumps(
                {
                    "method": method,
                    "rays": args.rays,
                    "oracle_hits": int(is_hit.sum()),
                    "same_cell": int(same.sum()),
                    "agreement": round(same.sum() / is_hit.sum(), 5),
                    "within_1_cell": round(near.sum() / is_hit.sum(), 5),
                    "same_label": round(same_label.sum() / is_hit.sum(), 5),
                    "false_hits": int((hit & ~is_hit).sum()),
                    "missed_hits": int((is_hit & ~hit).sum()),
                    **extra,
                    "load1": round(os.getloadavg()[0], 2),
                }
            ),
            flush=True,
        )

    for method, table, mem in (
        ("march", None, fields_np.ray_dist.nbytes),
        ("directional", fields.ray_dir, with_table.ray_dir.nbytes),
    ):
        hits = cast(
            fields,
            jnp.asarray(u0),
            jnp.asarray(v0),
            jnp.asarray(du),
            jnp.asarray(dv),
            jnp.float32(max_cells),
            default_stages(args.steps, method),
            table,
        )
        extra = {
            "unfinished": int(hits.num_unfinished),
            "stages": default_stages(args.steps, method),
            "table_mb": round(mem / 2**20, 2),
            "table_build_s": round(table_s, 2) if table is not None else None,
        }
        report(method, np.asarray(hits.hit), np.asarray(hits.flat_index), extra)
    for bins in args.lut_bins:
        t = time.perf_counter()
        lut, unfinished = build_first_hit_table(fields, bins)
        build_s = time.perf_counter() - t
        flat, hit, _ = jax.jit(lookup_rays)(
            jnp.asarray(lut), jnp.asarray(u0), jnp.asarray(v0), jnp.asarray(angle, jnp.float32),
            jnp.float32(max_cells),
        )  # fmt: skip
        extra = {"bins": bins, "unfinished": unfinished, "table_mb": round(lut.nbytes / 2**20, 2),
                 "table_build_s": round(build_s, 2)}  # fmt: skip
        report("lut", np.asarray(hit), np.asarray(flat), extra)


if __name__ == "__main__":
    main()
