#!/usr/bin/env bash
# One GPU visit: the whole test suite (CPU and CUDA parameters) and the GPU benchmarks, with
# logs and JSON under $OUT. Expects warp-lang (and usd-core) on PYTHONPATH, e.g. /tmp/site.
set -uo pipefail
OUT=${OUT:-/tmp/out}
mkdir -p "$OUT"
export PYTHONUNBUFFERED=1 PYTHONPATH=${PYTHONPATH:-}:$PWD
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv > "$OUT/gpu.txt" 2>&1
python3 -c "import warp as wp; wp.init(); print([str(d) for d in wp.get_devices()])" >> "$OUT/gpu.txt" 2>&1
timeout ${TEST_TIMEOUT:-300} python3 -m pytest -q -x -p no:cacheprovider ${PYTEST_ARGS:-} 2>&1 | tail -40 > "$OUT/pytest.log"
timeout ${BENCH_TIMEOUT:-240} python3 benchmarks/bench_neighbors.py --device cuda:0 --no-scipy \
    --sizes 1e5 1e6 4e6 1.6e7 --dims 3 2 --repeat 10 --out "$OUT" 2>&1 | tail -20 > "$OUT/bench_neighbors.log"
cat "$OUT/gpu.txt" "$OUT/pytest.log" "$OUT/bench_neighbors.log"
