#!/usr/bin/env bash
# The CUDA-parametrized tests only (ids containing cuda:0), for a short GPU visit; log under $OUT.
# Expects warp-lang on PYTHONPATH (e.g. /tmp/site). Modules that need a missing package (usd-core,
# h5py) are reported as collection errors and the rest still runs.
set -uo pipefail
# A checkout without an install: pntwrks_warp.kernels is the top-level kernels/ folder (see gpu_suite.sh).
python3 -c "import pntwrks_warp.kernels" 2>/dev/null || ln -sfn ../kernels pntwrks_warp/kernels
OUT=${OUT:-/tmp/out}
mkdir -p "$OUT"
export PYTHONUNBUFFERED=1 PYTHONPATH=${PYTHONPATH:-}:$PWD
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv > "$OUT/gpu.txt" 2>&1
python3 - >> "$OUT/gpu.txt" 2>&1 <<'PY'
import importlib, sys
print(sys.version.split()[0])
for m in ("numpy", "scipy", "h5py", "pytest", "pxr", "matplotlib"):
    try:
        importlib.import_module(m); print(m, "ok")
    except Exception as e:
        print(m, "MISSING", e)
PY
timeout ${TEST_TIMEOUT:-300} python3 -m pytest -q -p no:cacheprovider --continue-on-collection-errors -k "cuda" \
    -m "not slow" ${PYTEST_ARGS:-} tests 2>&1 | tail -60 > "$OUT/pytest_cuda.log"
cat "$OUT/gpu.txt" "$OUT/pytest_cuda.log"
