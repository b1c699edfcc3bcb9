"""An exact ray traversal over 4 x 4 blocks of cells: a measured design that was not kept.

    python bench/block_traversal.py [--rays 3200000] [--check 20000]

The idea (session 7, issue #5): fewer, cheaper table reads than the march of
``sedar_jax.pf.raycast``. The stopping cells of each 4 x 4 block are a 16-bit mask,
packed in one u32 per block with the block's clearance (the smallest ``ray_dist`` of its
cells, in 1/8 cells): 60 KB for the office, small enough to stay in cache. Each
iteration reads one word per ray; in an empty block the ray jumps by the clearance (or
to the block's exit, whichever is further); in a non-empty block it walks the at most 7
cells it crosses there with an unrolled DDA on the mask bits, stopping at the first set
bit. Every traversed cell is tested, so the hit is the exact grid traversal's.

Rays: ``--rays`` random rays from free cells of the default office, no range limit.
Prints the time of a fixed number of iterations and the share of rays finished after it
(JSON lines), then the share of the exact DDA oracle's hits (``tests/oracle.py``, first
``--check`` rays) that 64 iterations end in the same cell. Not used by the filter: per
iteration it is ALU-bound (about 140 vector operations per ray), and it needs more
iterations than the directional march, so it loses to it (docs/PERFORMANCE.md).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from collections.abc import Callable
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
from jax import Array

from sedar_jax.fields import build_fields
from sedar_jax.io.maps import load_map
from sedar_jax.sim.office import default_office_path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from oracle import dda

BLOCK = 4
NUDGE = 1e-3  # cells: step just past a boundary


def block_table(ray_dist: np.ndarray) -> tuple[np.ndarray, int]:
    """u32[HB * WB] per block (v-up block rows): stop mask in bits 0-15 (bit 4 ly + lx),
    clearance x 8 in bits 16-31; and WB."""
    stop_v = (ray_dist < 0)[::-1]
    clear_v = np.where(ray_dist < 0, 0.0, ray_dist)[::-1]
    height, width = stop_v.shape
    hb, wb = -(-height // BLOCK), -(-width // BLOCK)
    stop = np.zeros((hb * BLOCK, wb * BLOCK), bool)
    stop[:height, :width] = stop_v
    clear = np.full(stop.shape, 1e6, np.float32)
    clear[:height, :width] = clear_v
    blocks = stop.reshape(hb, BLOCK, wb, BLOCK).transpose(0, 2, 1, 3)
    bits = (1 << np.arange(BLOCK * BLOCK)).reshape(BLOCK, BLOCK)
    mask = (blocks * bits).sum(axis=(2, 3)).astype(np.uint32)
    block_clear = clear.reshape(hb, BLOCK, wb, BLOCK).transpose(0, 2, 1, 3).min(axis=(2, 3))
    block_clear = np.where(mask > 0, 0.0, block_clear)
    quantised = np.minimum(np.floor(block_clear * 8), 65535).astype(np.uint32)
    return (mask | (quantised << 16)).reshape(-1), wb


def make_caster(table: Array, height: int, width: int, wb: int) -> Callable[..., tuple[Array, ...]]:
    """cast(u0, v0, du, dv, iterations) -> (t, flat cell, hit, finished), all [R]."""

    def word_at(ix: Array, iy: Array, inside: Array) -> Array:
        return table[jnp.where(inside, (iy >> 2) * wb + (ix >> 2), 0)]

    def cast(u0: Array, v0: Array, du: Array, dv: Array, iterations: int) -> tuple[Array, ...]:
        step_x, step_y = jnp.where(du > 0, 1, -1), jnp.where(dv > 0, 1, -1)
        inv_u = jnp.where(du != 0, 1.0 / jnp.where(du != 0, jnp.abs(du), 1.0), jnp.inf)
        inv_v = jnp.where(dv != 0, 1.0 / jnp.where(dv != 0, jnp.abs(dv), 1.0), jnp.inf)

        def iterate(_: int, t: Array) -> Array:
            u, v = u0 + t * du, v0 + t * dv
            fu, fv = jnp.floor(u), jnp.floor(v)
            ix, iy = fu.astype(jnp.int32), fv.astype(jnp.int32)
            inside = (ix >= 0) & (ix < width) & (iy >= 0) & (iy < height)
            word = word_at(ix, iy, inside)
            mask, clearance = word & 0xFFFF, (word >> 16).astype(jnp.float32) * 0.125
            bx, by = ix >> 2, iy >> 2
            lx, ly = ix - (bx << 2), iy - (by << 2)
            t_x = t + jnp.where(du > 0, fu + 1 - u, u - fu) * inv_u
            t_y = t + jnp.where(dv > 0, fv + 1 - v, v - fv) * inv_v
            exit_x = jnp.where(du > 0, (4 * bx + 4).astype(jnp.float32) - u, u - (4 * bx).astype(jnp.float32))
            exit_y = jnp.where(dv > 0, (4 * by + 4).astype(jnp.float32) - v, v - (4 * by).astype(jnp.float32))
            t_exit = t + jnp.minimum(exit_x * inv_u, exit_y * inv_v)
            found, t_found, t_cell = jnp.zeros_like(inside), t, t
            for _cell in range(2 * BLOCK - 1):  # a ray crosses at most 7 cells of a 4 x 4 block
                in_block = (lx >= 0) & (lx < BLOCK) & (ly >= 0) & (ly < BLOCK)
                bit = (mask >> jnp.clip(ly * BLOCK + lx, 0, 15).astype(jnp.uint32)) & 1
                now = in_block & (bit == 1) & ~found
                t_found, found = jnp.where(now, t_cell, t_found), found | now
                along_x = t_x < t_y
                t_cell = jnp.where(along_x, t_x, t_y)
                lx, ly = lx + jnp.where(along_x, step_x, 0), ly + jnp.where(along_x, 0, step_y)
                t_x, t_y = t_x + jnp.where(along_x, inv_u, 0.0), t_y + jnp.where(along_x, 0.0, inv_v)
            t_found = jnp.where(t_found > t, t_found + NUDGE, t_found)
            t_empty = t + jnp.maximum(clearance, t_exit - t + NUDGE)
            t_new = jnp.where(found, t_found, jnp.where(mask == 0, t_empty, t_exit + NUDGE))
            return jnp.where(inside, t_new, t)

        t = jax.lax.fori_loop(0, iterations, iterate, jnp.zeros_like(u0))
        ix, iy = jnp.floor(u0 + t * du).astype(jnp.int32), jnp.floor(v0 + t * dv).astype(jnp.int32)
        inside = (ix >= 0) & (ix < width) & (iy >= 0) & (iy < height)
        bit = ((word_at(ix, iy, inside) & 0xFFFF) >> ((iy & 3) * 4 + (ix & 3)).astype(jnp.uint32)) & 1
        hit = inside & (bit == 1)
        return t, (height - 1 - iy) * width + ix, hit, hit | ~inside

    return jax.jit(cast, static_argnums=4)


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rays", type=int, default=3_200_000)
    ap.add_argument("--check", type=int, default=20_000)
    ap.add_argument("--iterations", type=int, nargs="*", default=[1, 2, 4, 8, 16, 32])
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args(argv)
    fields, _ = build_fields(load_map(default_office_path()))
    ray_dist = np.asarray(fields.ray_dist)
    height, width = ray_dist.shape
    table, wb = block_table(ray_dist)
    cast = make_caster(jnp.asarray(table), height, width, wb)
    rng = np.random.default_rng(0)
    rows, cols = np.nonzero(ray_dist >= 0)
    pick = rng.integers(0, len(rows), args.rays)
    u0 = (cols[pick] + rng.uniform(0, 1, args.rays)).astype(np.float32)
    v0 = (height - 1 - rows[pick] + rng.uniform(0, 1, args.rays)).astype(np.float32)
    angle = rng.uniform(-math.pi, math.pi, args.rays)
    du, dv = np.cos(angle).astype(np.float32), np.sin(angle).astype(np.float32)
    rays = [jnp.asarray(a) for a in (u0, v0, du, dv)]
    common = {"rays": args.rays, "table_kb": round(table.nbytes / 1e3, 1), "jax": jax.__version__}
    for iterations in args.iterations:
        out = jax.block_until_ready(cast(*rays, iterations))
        times = []
        for _ in range(args.repeats):
            start = time.perf_counter()
            jax.block_until_ready(cast(*rays, iterations))
            times.append(time.perf_counter() - start)
        print(
            json.dumps(
                {
                    "iterations": iterations,
                    "median_ms": round(float(np.median(times)) * 1e3, 1),
                    "finished": round(float(np.mean(np.asarray(out[3]))), 5),
                    **common,
                    "load": round(os.getloadavg()[0], 2),
                }
            ),
            flush=True,
        )
    _, flat, hit, _ = (np.asarray(a) for a in cast(*rays, 64))
    stop = ray_dist < 0
    same = oracle_hits = 0
    for i in range(min(args.check, args.rays)):
        ref = dda(stop, float(u0[i]), float(v0[i]), float(du[i]), float(dv[i]), math.inf)
        if ref.kind == "hit":
            oracle_hits += 1
            same += bool(hit[i] and flat[i] == ref.row * width + ref.col)
    print(
        json.dumps(
            {
                "iterations": 64,
                "oracle_hits": oracle_hits,
                "same_cell": round(same / max(oracle_hits, 1), 5),
                **common,
            }
        ),
        flush=True,
    )


if __name__ == "__main__":
    main()
