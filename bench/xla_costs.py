"""What the primitives of a ray caster cost under XLA on this machine.

    python bench/xla_costs.py [--n 3200000] [--repeats 10]

The exact ray casters are built from a few primitives applied to every ray: elementwise
arithmetic, a gather from a per-cell table, and the prefix sum that compacts the
unfinished rays between stages. This times each one alone on ``--n`` elements (3.2M =
50k particles x 64 beams), so that a design can be costed before it is written: a
gather's cost depends on whether its table stays in cache, which the table sizes
below span (0.4 MB to 120 MB). One JSON line per primitive (median of ``--repeats``
calls, each with ``block_until_ready``).
"""

from __future__ import annotations

import argparse
import json
import os
import time
from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np


def median_ms(fn: Callable[..., jax.Array], *args: jax.Array, repeats: int) -> float:
    """Median wall time (ms) of the jitted ``fn`` after one warm-up call."""
    jitted = jax.jit(fn)
    jax.block_until_ready(jitted(*args))
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        jax.block_until_ready(jitted(*args))
        times.append(time.perf_counter() - start)
    return float(np.median(times)) * 1e3


def blocked_cumsum(flag: jax.Array, block: int) -> jax.Array:
    """Inclusive prefix sum of a bool vector (length divisible by ``block``) as a
    within-block cumsum plus a cumsum of the block totals."""
    inner = jnp.cumsum(flag.astype(jnp.int32).reshape(-1, block), axis=1)
    offset = jnp.cumsum(inner[:, -1]) - inner[:, -1]
    return (inner + offset[:, None]).reshape(-1)


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n", type=int, default=3_200_000)
    ap.add_argument("--repeats", type=int, default=10)
    args = ap.parse_args(argv)
    n, repeats = args.n - args.n % 1024, args.repeats
    rng = np.random.default_rng(0)
    common = {"n": n, "jax": jax.__version__, "device": jax.devices()[0].device_kind}

    def emit(name: str, ms: float, **extra: object) -> None:
        print(
            json.dumps(
                {
                    "primitive": name,
                    "median_ms": round(ms, 2),
                    **extra,
                    **common,
                    "load": round(os.getloadavg()[0], 2),
                }
            ),
            flush=True,
        )

    x = jnp.asarray(rng.random(n, dtype=np.float32))
    emit("elementwise f32 x*2", median_ms(lambda a: a * 2.0, x, repeats=repeats))
    for entries in (100_000, 1_000_000, 8_000_000, 30_000_000):
        table = jnp.asarray(rng.random(entries, dtype=np.float32))
        index = jnp.asarray(rng.integers(0, entries, n).astype(np.int32))
        megabytes = round(entries * 4 / 1e6, 1)
        emit(
            "gather f32, random index",
            median_ms(lambda t, i: t[i], table, index, repeats=repeats),
            table_mb=megabytes,
        )
        emit(
            "gather f32, sorted index",
            median_ms(lambda t, i: t[i], table, jnp.sort(index), repeats=repeats),
            table_mb=megabytes,
        )
        rows = table.reshape(-1, 4)
        emit(
            "gather rows of 4 x f32, random index",
            median_ms(lambda t, i: t[i // 4], rows, index, repeats=repeats),
            table_mb=megabytes,
        )
    flag = jnp.asarray(rng.random(n) < 0.03)
    reference = np.cumsum(np.asarray(flag, dtype=np.int64))
    emit(
        "cumsum (compaction), jnp.cumsum",
        median_ms(lambda f: jnp.cumsum(f.astype(jnp.int32)), flag, repeats=repeats),
    )
    for block in (64, 1024):
        result = np.asarray(jax.jit(lambda f, b=block: blocked_cumsum(f, b))(flag))
        if not np.array_equal(result, reference):
            raise SystemExit(f"blocked cumsum (block {block}) disagrees with numpy")
        emit(
            "cumsum (compaction), two-level",
            median_ms(lambda f, b=block: blocked_cumsum(f, b), flag, repeats=repeats),
            block=block,
        )
    emit("sum (reduction)", median_ms(lambda f: jnp.sum(f.astype(jnp.int32)), flag, repeats=repeats))


if __name__ == "__main__":
    main()
