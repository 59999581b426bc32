#!/usr/bin/env bash
# One GPU visit for the fluid models (issue 23) and the solids (issue 25): the CUDA tests, then the WCSPH step at scale, the
# AMG pressure solve, the Navier-Stokes projection and the Lagrangian projection on the GPU. Logs and JSON are packed into
# $OUT/results.tgz after every step (the device tool returns few files). Each step gets
# min(its timeout, what is left of SUITE_BUDGET seconds). Needs warp-lang on PYTHONPATH (/tmp/site);
# the two-call staging is in benchmarks/prepare_device_warp.sh.
set -uo pipefail
python3 -c "import pntwrks_warp.kernels" 2>/dev/null || ln -sfn ../kernels pntwrks_warp/kernels
[[ -d /tmp/w/wheels ]] && python3 -m pip install -q --no-index --no-deps --target /tmp/site /tmp/w/wheels/*.whl \
    > /dev/null 2>&1  # pyamg, meshio (benchmarks/prepare_device_warp.sh)
export PYTHONUNBUFFERED=1 PYTHONPATH=${PYTHONPATH:-}:$PWD
OUT=${OUT:-/tmp/out}
RES=${RES:-/tmp/fluids_results}
mkdir -p "$OUT" "$RES"
BUDGET=${SUITE_BUDGET:-540}
T0=$SECONDS

step() {  # step NAME TIMEOUT CMD...   (ONLY="name ..." runs just those steps: a visit split over calls)
    local name=$1 t=$2 s rc l
    shift 2
    [[ -n "${ONLY:-}" && " $ONLY " != *" $name "* ]] && return 0
    l=$(( BUDGET - (SECONDS - T0) )); (( l < t )) && t=$l; (( t < 5 )) && t=5
    s=$SECONDS
    timeout "$t" "$@" > "$RES/$name.log" 2>&1
    rc=$?
    printf '%-14s rc=%-3s %4ss (limit %ss)\n' "$name" "$rc" "$(( SECONDS - s ))" "$t" | tee -a "$RES/steps.txt"
    cp benchmarks/results/*cuda* "$RES/" 2>/dev/null
    tar czf "$OUT/results.tgz" -C "$RES" .
}

nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv > "$RES/gpu.txt" 2>&1
step wcsph_3d 150 python3 benchmarks/bench_wcsph_model.py --device cuda:0 --scene dam_break_3d --sizes 20 48 --graph
step wcsph_2ph_3d 90 python3 benchmarks/bench_wcsph_model.py --device cuda:0 --scene dam_break_two_phase_3d --sizes 20 44 \
    --warm 0.05 --steps 200 --graph
step decomposed 90 python3 benchmarks/check_decomposed_device.py --device cuda:0  # thread ranks on one GPU vs single
step pressure 100 python3 benchmarks/bench_pressure.py --device cuda:0 --sizes 1e5,1e6 --out "$RES"
[[ -f benchmarks/bench_navier_stokes.py ]] && \
    step navier_stokes 100 python3 benchmarks/bench_navier_stokes.py --device cuda:0 --sides 32 64 100 200 --name navier_stokes_cuda0
[[ -f benchmarks/bench_lagrangian_ns.py ]] && \
    step lagrangian 120 python3 benchmarks/bench_lagrangian_ns.py --device cuda:0 --sides 50 100 200 --name lagrangian_ns_cuda0
[[ -f benchmarks/bench_solid.py ]] && \
    step solid 90 python3 benchmarks/bench_solid.py --device cuda:0 --resolutions 6 --periods 1.25 --particles 100000 1000000
[[ -f benchmarks/bench_elasticity.py ]] && \
    step elasticity 90 python3 benchmarks/bench_elasticity.py --device cuda:0 --cells 6 --per-radius 8 --throughput 100000 1000000 --name elasticity_cuda0
# issue 23: the bordered pressure matrix's dense row in bsr_mv; issue 25: the plate period at 4 resolutions;
# issue 24: the two-phase 1M step by kernel, the rising bubble's time against error; issue 23: the 1M one-phase step
step long_rows 120 python3 benchmarks/probe_long_rows.py --device cuda:0 --sides 50 100 200
step plate 150 python3 benchmarks/bench_solid.py --device cuda:0 --resolutions 6 8 10 14 --periods 2
step wcsph_2ph_1m 120 python3 benchmarks/bench_wcsph_model.py --device cuda:0 --scene dam_break_two_phase_3d --sizes 44 \
    --warm 0.05 --steps 200 --graph --kernels 10
step wcsph_1m 120 python3 benchmarks/bench_wcsph_model.py --device cuda:0 --scene dam_break_3d --sizes 59 --graph --kernels 10
step bubble 300 python3 benchmarks/bench_rising_bubble.py --device cuda:0 --inv-h 20 30 40
# the long-row product (linear._LongRowProduct) against Warp's bsr_mv (PNTWRKS_LONG_ROW=0) on the same card, and the
# "unknown stream" capture failure after thread ranks
step lagrangian_bsrmv 120 env PNTWRKS_LONG_ROW=0 python3 benchmarks/bench_lagrangian_ns.py --device cuda:0 --sides 100 \
    --name lagrangian_ns_bsrmv_cuda0
step lagrangian_long 120 python3 benchmarks/bench_lagrangian_ns.py --device cuda:0 --sides 50 100 200 --name lagrangian_ns_cuda0
step ns_bsrmv 100 env PNTWRKS_LONG_ROW=0 python3 benchmarks/bench_navier_stokes.py --device cuda:0 --sides 32 64 100 \
    --name navier_stokes_bsrmv_cuda0
step ns_long 100 python3 benchmarks/bench_navier_stokes.py --device cuda:0 --sides 32 64 100 --name navier_stokes_cuda0
step bubble_long 200 python3 benchmarks/bench_rising_bubble.py --device cuda:0 --inv-h 20 30 40 60
step lagrangian_200 100 python3 benchmarks/bench_lagrangian_ns.py --device cuda:0 --sides 200 --name lagrangian_ns_200_cuda0
step ns_nograph 100 env PNTWRKS_SOLVER_GRAPH=0 python3 benchmarks/bench_navier_stokes.py --device cuda:0 --sides 32 64 100 \
    --name navier_stokes_nograph_cuda0
step ns_profile 60 python3 benchmarks/profile_step.py --device cuda:0 --steps 100
# issue 23: the 1M one-phase step at a/dx = 62 (about 1.0M particles) by density diffusion form (the Antuono form's
# gradient pass against Fourtakas' hydrostatic correction, no extra pass)
step wcsph_62 120 python3 benchmarks/bench_wcsph_model.py --device cuda:0 --scene dam_break_3d --sizes 62 --graph \
    --kernels 10 --set physics.integrator=kdk --set physics.diffusion=antuono --set physics.fast_math=false \
    --name wcsph_model_3d_62_cuda0
step wcsph_62_fourtakas 120 python3 benchmarks/bench_wcsph_model.py --device cuda:0 --scene dam_break_3d --sizes 62 \
    --graph --kernels 10 --set physics.integrator=kdk --set physics.diffusion=fourtakas --set physics.fast_math=false \
    --name wcsph_model_3d_62_fourtakas_cuda0
step wcsph_62_verlet 120 python3 benchmarks/bench_wcsph_model.py --device cuda:0 --scene dam_break_3d --sizes 62 \
    --graph --kernels 33 --set physics.diffusion=fourtakas --set physics.integrator=verlet --set physics.fast_math=false \
    --name wcsph_model_3d_62_verlet_cuda0
# the same with CUDA fast math (physics.fast_math), and the 2D dam-break front against Martin & Moyce on the GPU with
# and without it (the accuracy check of fast math)
step wcsph_62_verlet_fast 120 python3 benchmarks/bench_wcsph_model.py --device cuda:0 --scene dam_break_3d --sizes 62 \
    --graph --kernels 33 --set physics.diffusion=fourtakas --set physics.integrator=verlet --set physics.fast_math=true \
    --name wcsph_model_3d_62_verlet_fast_cuda0
step wcsph_62_fast 120 python3 benchmarks/bench_wcsph_model.py --device cuda:0 --scene dam_break_3d --sizes 62 \
    --graph --kernels 10 --set physics.integrator=kdk --set physics.diffusion=antuono --set physics.fast_math=true \
    --name wcsph_model_3d_62_fast_cuda0
step front_verlet 120 python3 benchmarks/bench_wcsph_model.py --device cuda:0 --sizes 20 40 --front --set \
    physics.diffusion=fourtakas --set physics.integrator=verlet --name wcsph_model_front_verlet_cuda0
step front_verlet_fast 120 python3 benchmarks/bench_wcsph_model.py --device cuda:0 --sizes 20 40 --front --set \
    physics.diffusion=fourtakas --set physics.integrator=verlet --set physics.fast_math=true \
    --name wcsph_model_front_verlet_fast_cuda0
step rates_block 90 python3 benchmarks/probe_rates_block.py --size 62
step streams 200 python3 benchmarks/probe_streams.py
step pytest "${TEST_TIMEOUT:-240}" python3 -m pytest -q -p no:cacheprovider -rf --continue-on-collection-errors \
    -k "${PYTEST_K:-cuda}" -m "not slow" tests
cat "$RES/gpu.txt" "$RES/steps.txt"
tail -n 25 "$RES/pytest.log"
for f in wcsph_3d wcsph_2ph_3d decomposed pressure navier_stokes lagrangian solid elasticity long_rows plate wcsph_2ph_1m wcsph_1m bubble lagrangian_bsrmv lagrangian_long ns_bsrmv ns_long bubble_long lagrangian_200 ns_nograph ns_profile wcsph_62 wcsph_62_fourtakas wcsph_62_verlet wcsph_62_verlet_fast wcsph_62_fast front_verlet front_verlet_fast rates_block streams; do [[ -f "$RES/$f.log" ]] && { echo "== $f"; tail -n 12 "$RES/$f.log"; }; done
