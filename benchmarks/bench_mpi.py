"""MPI ranks (one process each, ``mpiexec``) against thread ranks (one process) and the single
process: heat on a 2D box (Dirichlet, float64) on the CPU.

- strong scaling: a fixed point set on R = 1, 2, 4 ranks (4 oversubscribes a 2-core machine);
- weak scaling: a fixed number of points per rank, the strip [0, R] x [0, 1] cut along x;
- message volume: halo bytes sent per step (all ranks together) against N at R = 2.

    python benchmarks/bench_mpi.py [--steps 100] [--h 0.0078125] [--weak-h 0.015625] [--repeat 3] [--quick]

Each case runs ``mpiexec -n R python benchmarks/bench_mpi.py --worker ...`` (threads and the single
process: ``-n 1``); rank 0 of a worker prints one JSON line. Times are the steps alone (the first
step, which loads the kernels, is left out), ended by a gather of the field to rank 0. The
machine's 2 cores are shared with other work, so each case runs ``--repeat`` times, the cases of
a table interleaved, and the table gives the median and the minimum. The record goes to
benchmarks/results/mpi_cpu.json; it records, it does not assert.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(HERE.parent))

SCENE = """
[scene]
name = "bench mpi"
model = "heat"
dim = 2
dtype = "float64"
device = "cpu"
[domain]
lo = [0.0, 0.0]
hi = [{L}, 1.0]
[particles]
spacing = {h}
boundary = true
[neighbors]
support = 3.1
[physics]
diffusivity = 0.1
[initial]
u = "sin(pi*x/{L})*sin(pi*y)"
[time]
t_end = 1.0
dt = {dt}
max_steps = {steps}
[output]
frames = 1
fields = ["u"]
hdf5 = false
usd = false
[[boundary]]
tags = ["boundary"]
type = "dirichlet"
value = 0.0
"""


def worker(a) -> None:
    from pntwrks_warp.decomposition import DecomposedSimulation
    from pntwrks_warp.scene import parse_scene
    from pntwrks_warp.simulation import Simulation

    # dt fixed at 2 h^2 (about 0.4 x the stability limit 5.4 h^2 measured): each rank's own
    # estimate of the limit differs from the single process's by < 1 %, which could change
    # the number of steps per frame and so dt
    text = SCENE.format(L=a.L, h=a.h, steps=a.steps, dt=2 * a.h * a.h)
    if a.transport == "single":
        sim = Simulation(parse_scene(text), progress=False)
        ranks, root = [], True
    else:
        sim = DecomposedSimulation(parse_scene(text), ranks=a.ranks if a.transport == "thread" else None,
                                   transport=a.transport, progress=False)
        tr = sim.model.transport
        ranks, root = sim.model.ranks, tr.is_root
    sim.model.step(sim.dt)  # warm: kernels loaded, AB history started
    sim.model.output(["u"])
    b0 = sum(r.bytes_sent for r in ranks)
    t0 = time.perf_counter()
    for _ in range(a.steps):
        sim.model.step(sim.dt)
    u = sim.model.output(["u"])  # the gather to rank 0 ends the timing
    wall = time.perf_counter() - t0
    sent = (sum(r.bytes_sent for r in ranks) - b0) / a.steps
    if a.transport == "mpi":
        sent = tr.allreduce([sent], "sum")
        wall = tr.allreduce([wall], "max")
    s = sim.model.summary() if a.transport != "single" else None  # collective: every rank
    if not root:
        return
    u = u["u"]
    rec = {"transport": a.transport, "ranks": a.ranks, "points": sim.particles.n, "steps": a.steps,
           "ms_per_step": 1e3 * wall / a.steps, "halo_bytes_per_step": sent, "dt": sim.dt}
    if a.transport != "single":
        rec["halo_points"] = int(sum(s["halo"]))
        rec["exchanges_per_step"] = 1 + sim.model.sweeps
    if a.reference:
        ref = np.load(a.reference)
        rec["max_rel_diff_vs_single"] = float(np.abs(u - ref).max() / np.abs(ref).max())
    else:
        np.save(a.save, u)
    print("RESULT " + json.dumps(rec), flush=True)


def run_case(transport, ranks, h, L, steps, reference=None, save=None, quiet=False) -> dict:
    n = ranks if transport == "mpi" else 1
    cmd = ["mpiexec", "-n", str(n)] if transport == "mpi" else []
    cmd += [sys.executable, __file__, "--worker", "--transport", transport, "--ranks", str(ranks), "--h", repr(h),
            "--L", repr(L), "--steps", str(steps)]
    cmd += ["--reference", reference] if reference else ["--save", save]
    env = dict(os.environ, PYTHONPATH=str(HERE.parent))
    r = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=1800)
    line = [ln for ln in r.stdout.splitlines() if ln.startswith("RESULT ")]
    if r.returncode or not line:
        raise RuntimeError(f"{' '.join(cmd)} failed ({r.returncode}): {r.stderr[-2000:]}")
    return json.loads(line[0][7:])


def table(cases, h_of, L_of, steps, repeat) -> list:
    """Each (transport, ranks) case ``repeat`` times, interleaved; the single process first in
    each round gives the reference field of its size."""
    recs = {c: [] for c in cases}
    tmp = Path(tempfile.mkdtemp(prefix="bench_mpi_"))
    ref = tmp / "ref_{}.npy"
    for _ in range(repeat):
        for c in cases:
            t, R = c
            path = str(ref).format(f"{h_of(R):.6g}_{L_of(R):g}")
            if t == "single":
                recs[c].append(run_case(t, R, h_of(R), L_of(R), steps, save=path))
            else:
                if not Path(path).exists():
                    run_case("single", 1, h_of(R), L_of(R), steps, save=path)
                recs[c].append(run_case(t, R, h_of(R), L_of(R), steps, reference=path))
    shutil.rmtree(tmp)
    out = []
    for c, rs in recs.items():
        ms = [x["ms_per_step"] for x in rs]
        rec = {k: v for k, v in rs[0].items() if k != "ms_per_step"}
        rec.update(ms_per_step_median=float(np.median(ms)), ms_per_step_min=float(np.min(ms)), ms_per_step_all=ms)
        rec["max_rel_diff_vs_single"] = max(x.get("max_rel_diff_vs_single", 0.0) for x in rs)
        print(f"  {c[0]:6s} R={c[1]} N={rec['points']:7d}: {rec['ms_per_step_median']:8.2f} ms/step median "
              f"({rec['ms_per_step_min']:.2f} min), halo {rec['halo_bytes_per_step'] / 1e3:8.1f} kB/step, "
              f"diff {rec['max_rel_diff_vs_single']:.2g}", flush=True)
        out.append(rec)
    return out


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--worker", action="store_true")
    ap.add_argument("--transport", default="mpi")
    ap.add_argument("--ranks", type=int, default=1)
    ap.add_argument("--h", type=float, default=1 / 128)
    ap.add_argument("--weak-h", type=float, default=1 / 64)
    ap.add_argument("--L", type=float, default=1.0)
    ap.add_argument("--steps", type=int, default=100)
    ap.add_argument("--reference", default=None)
    ap.add_argument("--save", default=None)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--quick", action="store_true", help="coarse sizes, few steps (a check that it runs)")
    a = ap.parse_args()
    if a.worker:
        return worker(a)
    from common import machine, write_json

    if a.quick:
        a.h, a.weak_h, a.steps, a.repeat = 1 / 32, 1 / 32, 10, 1
    rec = {"machine": machine("cpu"), "load_average_start": os.getloadavg(), "steps": a.steps, "repeat": a.repeat,
           "scene": "heat 2D box, Dirichlet, float64, support 3.1 h, AB2, dt = 2 h^2",
           "note": "2 cores shared with other work: R = 4 oversubscribes; see the median and the minimum"}
    print(f"strong scaling, h = {a.h:g}")
    cases = [("single", 1)] + [(t, R) for t in ("thread", "mpi") for R in (1, 2, 4)]
    rec["strong"] = table(cases, lambda R: a.h, lambda R: 1.0, a.steps, a.repeat)
    print(f"weak scaling, h = {a.weak_h:g}, strip [0, R] x [0, 1]")
    cases = [(t, R) for R in (1, 2, 4) for t in ("thread", "mpi")]
    rec["weak"] = table(cases, lambda R: a.weak_h, lambda R: float(R), a.steps, a.repeat)
    big = a.h / 2
    print(f"2 ranks, threads against processes, h = {big:g}")
    rec["thread_vs_mpi_2"] = table([("single", 1), ("thread", 2), ("mpi", 2)], lambda R: big, lambda R: 1.0,
                                   a.steps, a.repeat + 2)
    print("halo bytes per step against N, 2 MPI ranks")
    rec["volume"] = []
    for h in ((1 / 16, 1 / 32, 1 / 64) if a.quick else (1 / 32, 1 / 64, 1 / 128, 1 / 256)):
        rec["volume"] += table([("mpi", 2)], lambda R, h=h: h, lambda R: 1.0, 3, 1)
    rec["load_average_end"] = os.getloadavg()
    if not a.quick:
        print(write_json("mpi_cpu", rec))


if __name__ == "__main__":
    main()
