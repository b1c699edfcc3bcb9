#!/usr/bin/env bash
# The GPU measurements of docs/PERFORMANCE.md and docs/SWEEPS.md in one prepared run
# (about 8 minutes on an H100), for a machine that has jax with CUDA, numpy, scipy,
# opencv-python-headless, pyyaml and matplotlib installed but no package registry.
# Nothing is installed: the repository runs from its checkout (PYTHONPATH).
#
#     OUT=/some/dir bash bench/gpu.sh        # JSON lines and logs land in $OUT
#     PYTHON=.venv/bin/python bash bench/gpu.sh   # another interpreter (e.g. a CPU dry run)
#
# Each step has its own time limit, so an over-long step costs only itself and the
# figures of the steps before it are already written.
set -u
cd "$(dirname "$0")/.."
OUT="${OUT:-bench_out/gpu}"
mkdir -p "$OUT"
export PYTHONPATH="$PWD${PYTHONPATH:+:$PYTHONPATH}" PYTHONUNBUFFERED=1
export SEDAR_JAX_CACHE="${SEDAR_JAX_CACHE:-/tmp/sedar_jax_cache}"
PYTHON="${PYTHON:-python}"

step() {  # step NAME SECONDS COMMAND...
    local name=$1 limit=$2
    shift 2
    echo "== $name (limit ${limit}s): $*"
    local t0=$SECONDS
    timeout "$limit" "$@" >"$OUT/$name.jsonl" 2>"$OUT/$name.log"
    echo "   exit $? after $((SECONDS - t0)) s"
}

{ nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader || true; } >"$OUT/machine.txt" 2>&1
"$PYTHON" -c "import jax; print(jax.__version__, jax.devices())" >>"$OUT/machine.txt" 2>&1
cat "$OUT/machine.txt"

# Issue targets on an H100: 50k x 640 rays <= 5 ms, 1M x 64 <= 20 ms.
step particles 240 "$PYTHON" bench/particles.py --n 1000 50000 1000000 \
    --modes amcl range-label range-combined rays --k 64 640 --repeats 5 --ray-method lut
step rays_exact 90 "$PYTHON" bench/particles.py --n 50000 --modes rays --k 64 640 --repeats 5 \
    --ray-method directional
step sweep_throughput 150 "$PYTHON" bench/sweep_throughput.py --frames 100 --particles 250 1000 \
    --cells 256 --baseline-cells 16
