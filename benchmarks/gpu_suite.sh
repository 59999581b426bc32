#!/usr/bin/env bash
# One GPU visit: the tests, then the GPU benchmarks, with logs, JSON and PNGs under $RES, packed
# into $OUT/results.tgz after every step (the device tool returns at most 8 files from $OUT, and
# what is there when a step runs past its limit), and a compact summary printed at the end (also
# $OUT/summary.txt). Expects warp-lang (and usd-core) on PYTHONPATH, e.g. /tmp/site. Set
# PNTWRKS_COMMIT to the commit that runs: the device's .git can lag the working tree.
# A visit in two calls (benchmarks/prepare_device_warp.sh first, here):
#   carry [".wc2/a"]:  mkdir -p /tmp/w && cp .wc2/a/* /tmp/w/
#   carry [".wc2/b"]:  bash .wc2/b/install.sh > /tmp/inst.log 2>&1; export PYTHONPATH=/tmp/site:$PWD
#                      PNTWRKS_COMMIT=<head> && SUITE_BUDGET=<s> OUT=$OUT bash benchmarks/gpu_suite.sh
#
# Tests: by default the CUDA-parametrised tests and the CUDA code-generation checks
# (PYTEST_SELECT="-k cuda"): the whole suite on a fresh machine (empty kernel cache) took 3.5 min
# of CPU time for its CPU half alone here, which with the benchmarks would not fit the budget.
# PYTEST_SELECT="" runs everything; PYTEST_ARGS adds further pytest arguments.
#
# Every step gets min(its own timeout, what is left of SUITE_BUDGET seconds), so the whole visit
# ends within SUITE_BUDGET (default 470 s) even when a step hangs; a step cut short leaves its
# partial log (rc 124 in the summary). Order: tests, then the benchmarks by priority.
set -uo pipefail
# A checkout run without an install (the device machines): pntwrks_warp.kernels is the top-level
# kernels/ folder (pyproject's package-dir), so map it with a link there.
python3 -c "import pntwrks_warp.kernels" 2>/dev/null || ln -sfn ../kernels pntwrks_warp/kernels
OUT=${OUT:-/tmp/out}
RES=${RES:-/tmp/suite_results}
mkdir -p "$OUT" "$RES"
export PYTHONUNBUFFERED=1 PYTHONPATH=${PYTHONPATH:-}:$PWD
BUDGET=${SUITE_BUDGET:-470}
T0=$SECONDS
: > "$RES/steps.txt"

left() {  # seconds for the next step: min(its own timeout, the budget left), at least 5
    local l=$(( BUDGET - (SECONDS - T0) ))
    (( l > $1 )) && l=$1
    (( l < 5 )) && l=5
    echo "$l"
}

step() {  # step NAME TIMEOUT CMD...: full output in $RES/NAME.log; STEPS="a b" runs only those
    local name=$1 t s rc
    if [[ -n "${STEPS:-}" && " $STEPS " != *" $name "* ]]; then return; fi
    t=$(left "$2")
    shift 2
    s=$SECONDS
    timeout "$t" "$@" > "$RES/$name.log" 2>&1
    rc=$?
    printf '%-16s rc=%-3s %4ss (limit %ss)\n' "$name" "$rc" "$(( SECONDS - s ))" "$t" | tee -a "$RES/steps.txt"
    tar czf "$OUT/results.tgz" -C "$RES" .
}

nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv > "$RES/gpu.txt" 2>&1
python3 -c "import warp as wp; wp.init(); print(wp.__version__, [str(d) for d in wp.get_devices()])" >> "$RES/gpu.txt" 2>&1

# No -x: one failing test must not hide the results behind it. PYTEST_LAST=1 runs the tests after
# the benchmarks (a visit cut short then keeps the figures).
run_pytest() { step pytest "${TEST_TIMEOUT:-210}" python3 -m pytest -q -p no:cacheprovider -rf ${PYTEST_SELECT--k cuda} ${PYTEST_ARGS:-}; }
[[ -z "${PYTEST_LAST:-}" ]] && run_pytest
step probe_graphs 60 python3 benchmarks/probe_graphs.py --device cuda:0 --out "$RES"
step probe_launch 40 python3 benchmarks/probe_launch.py --device cuda:0 --out "$RES"
step bench_sph_step 100 python3 benchmarks/bench_sph_step.py --device cuda:0 --out "$RES"
step bench_neighbors 80 python3 benchmarks/bench_neighbors.py --device cuda:0 --no-scipy \
    --sizes 1e5 1e6 4e6 1.6e7 --dims 3 2 --repeat 10 --out "$RES"
# the same with CUDA's default pool (freed memory handed back at every sync): before/after
step bench_neighbors_pool0 80 env PNTWRKS_MEMPOOL_RELEASE=0 python3 benchmarks/bench_neighbors.py --device cuda:0 \
    --no-scipy --sizes 1e6 4e6 --dims 3 --repeat 10 --out "$RES/pool0"
step bench_step 110 python3 benchmarks/bench_step.py --device cuda:0 --out "$RES"
step bench_fused 120 python3 benchmarks/bench_fused.py --device cuda:0 --out "$RES"
step bench_stencil 90 python3 benchmarks/bench_stencil.py --device cuda:0 --out "$RES"
step bench_scaling 80 python3 benchmarks/bench_scaling.py --device cuda:0 --out "$RES"
[[ -n "${PYTEST_LAST:-}" ]] && run_pytest

{
    echo "== GPU"; cat "$RES/gpu.txt"
    echo "== steps (total $(( SECONDS - T0 )) s of budget $BUDGET s)"; cat "$RES/steps.txt"
    [[ -f "$RES/pytest.log" ]] && { echo "== pytest"; tail -n 15 "$RES/pytest.log"; }
    python3 - "$RES" <<'PY'
import json, sys
from pathlib import Path

out = Path(sys.argv[1])


def load(name, sub="."):
    p = out / sub / f"{name}_cuda0.json"
    return json.loads(p.read_text()) if p.exists() else None


if (r := load("probe_graphs")):
    print("== graph probe (conditional nodes)")
    for row in r["rows"]:
        print(("ok   " if row["ok"] else "FAIL ") + row["case"] + (f": {row['error']}" if "error" in row else ""))
if (r := load("fused")):
    print("== fused model kernels, CSR vs SELL-32 (ms/step direct, replayed)")
    for row in r["rows"]:
        print(f"{row['model']} {row['dim']}D {row['layout']}: " + (row["error"] if "error" in row else
              f"N={row['n']:.2e} {row['columns']} cols: {row['ms_per_step']:.3f} / {row['graph_ms_per_step']:.3f}"
              + (f" (padding x{row['sell_padding']:.2f}, same as CSR: {row.get('same_as_csr')})" if "sell_padding" in row else "")))
if (r := load("sph_step")):
    print("== SPH interaction (ms, pairs/s; target 3D 1e6 float32 <= 2.0 ms on H100)")
    for c in r["rows"]:
        v = {x["name"]: x for x in c["variants"]}
        pick = [k for k in ("csr_fused/inline", "csr_fused/inline (graph)", "csr_fused/stored", "csr_split/stored",
                            "grid_fused/inline", "grid_fused/inline (query only)") if k in v]
        print(f"{c['dim']}D N={c['n']:.0e} {c['dtype']} ({c['mean_neighbors']:.1f} nbrs): " +
              ", ".join(f"{k} {v[k]['ms']:.3f}" for k in pick) + f" | best {c['best']['name']} {c['best']['ms']:.3f} ms "
              f"{c['best']['pairs_per_s']:.2e} pairs/s")
for sub, label in ((".", ""), ("pool0", " with PNTWRKS_MEMPOOL_RELEASE=0")):
    if not (r := load("neighbors", sub)):
        continue
    print(f"== neighbour build{label} (hash grid + reorder + query + scan + CSR; target >= 1e10 pairs/s in 3D)")
    for row in r["rows"]:
        o = row["ours"]
        print(f"{row['dim']}D N={row['n']:.1e}: build ({o.get('method', 'one_pass')}) {o['build']['median_s'] * 1e3:.3f} ms, "
              f"{o['pairs_per_s']:.2e} pairs/s"
              + (f"; one-pass {o['build_one_pass']['median_s'] * 1e3:.3f}" if "build_one_pass" in o else "")
              + (f"; cells {o['build_cells']['median_s'] * 1e3:.3f} (grid {o['grid_build_cells_s'] * 1e3:.3f})"
                 if "build_cells" in o else "")
              + (f"; two-pass {o['build_two_pass']['median_s'] * 1e3:.3f} ms; stages " +
                 ", ".join(f"{k} {v * 1e3:.3f}" for k, v in o["stages_s"].items()) if "stages_s" in o else ""))
if (r := load("stencil")):
    print(f"== stencil apply (copy {r['copy']['GB_per_s']:.0f} GB/s; target >= 70 % of copy)")
    for row in r["rows"]:
        print(f"{row['dim']}D N={row['n']:.1e} {row['dtype']}: {row['apply_s'] * 1e3:.3f} ms, ideal "
              f"{row['GB_per_s']['ideal']:.0f} GB/s ({row['fraction_of_copy']['ideal'] * 100:.0f} %), per-access "
              f"{row['GB_per_s']['per_access']:.0f} GB/s ({row['fraction_of_copy']['per_access'] * 100:.0f} %)"
              + (f"; SELL-32 {row['sell']['apply_s'] * 1e3:.3f} ms (x{row['sell']['padding']:.2f} padding, "
                 f"{row['sell']['fraction_of_copy']['ideal'] * 100:.0f} % of copy)" if "sell" in row else "")
              + (f"; as a graph {row['sell']['graph']['apply_s'] * 1e3:.3f} ms "
                 f"({row['sell']['graph']['fraction_of_copy']['ideal'] * 100:.0f} %)" if "graph" in row.get("sell", {}) else ""))
if (r := load("step")):
    print("== whole steps (ms/step)")
    for h in r["heat"]:
        print(f"heat {h['dim']}D N={h['n']:.1e}: euler {h['euler_ms_per_step']:.3f} (apply {h['apply_ms_per_step']:.3f}, "
              f"update {h['update_ms_per_step']:.3f}), graph {h.get('graph_ms_per_step', float('nan')):.3f} (AB2 {h.get('integrator_graph_ms_per_step', float('nan')):.3f}), "
              f"IntegratorAB2 {h['integrator_ms_per_step']:.3f}, heat model {h.get('model_ms_per_step') or float('nan'):.3f}"
              f" (as graphs {h.get('model_graph_ms_per_step') or float('nan'):.3f})")
        mm = h.get("model_manufactured") or {}
        if "ms_per_step" in mm:
            print(f"  walls and source of t: {mm['ms_per_step']:.3f} ms/step, as graphs {mm['graph_ms_per_step']:.3f}; "
                  f"source evaluation device {mm['source_eval_device']['median_s'] * 1e3:.3f} ms vs host + upload "
                  f"{mm['source_eval_host']['median_s'] * 1e3:.3f} ms")
        elif mm:
            print(f"  walls and source of t: {mm.get('error')}")
    for m in r["moving"]:
        nr, rb = m["counts_no_rebuild_step"] or {}, m["counts_rebuild_step"] or {}
        print(f"moving {m['dim']}D N={m['n']:.1e}: {m['step_ms_mean']:.3f} mean ({m['rebuilds']} rebuilds/{m['steps']}); "
              f"advection {m['advection_ms']:.3f}, skin check {m['skin_check_ms']:.3f}, rebuild {m['rebuild_ms']:.3f}; "
              f"host reads/step {nr.get('host_reads')} (rebuild step {rb.get('host_reads')})")
        for mode, v in m.get("sync_free", {}).items():
            print(f"  sync-free {mode}: " + (v["error"] if "error" in v else
                  f"{v['step_ms_mean']:.3f} ms/step mean ({v['rebuilds']} rebuilds/{v['steps']}, "
                  f"{v['host_reads_per_step']:.2f} host reads/step, captured {v['captured']}"
                  + (f", capture error {v['capture_error']}" if v.get("capture_error") else "") + ")"))
if (r := load("launch")):
    print("== host time per launch (us): " + "; ".join(
        f"{k}: wp.launch {v['wp_launch_us']:.1f}, runtime.launch {v['runtime_launch_us']:.1f}, recorded {v['recorded_launch_us']:.1f}"
        for k, v in r["launch"].items()))
    for b in r["build"]:
        print(f"  build {b['dim']}D N={b['n']} {b['grid']} {b.get('method', '')}: {b['launches']} launches, "
              f"{b['host_reads']} host reads, {b['synchronize']} synchronisations, {b['build_ms']:.3f} ms")
if (r := load("scaling")):
    print("== scaling slopes (all N / N >= 1e5): " + ", ".join(
        f"{k} {v['all']:.2f}/{v['n_ge_1e5'] or float('nan'):.2f}" for k, v in r["slopes"].items()))
PY
} 2>&1 | tee "$OUT/summary.txt"
