"""Pressure solves as in a time-stepping model: one AMG hierarchy, a solve every "step", warm starts.

The matrix of ``bench_poisson.py`` / ``bench_pressure.py`` (2D GFDM Poisson, Dirichlet rows) stays
fixed, as in an Eulerian projection on fixed points; the field moves: step k solves for
u_k = sin(pi (x - k d)) cos(pi y / 2) + y (a pressure field advected by |V| dt = d a step). For
each N and each shift d, ``--steps`` solves with BiCGSTAB + AMG (``linear.make_preconditioner``
once), each started from the previous step's solution, and the same solves cold (x0 = 0); pyamg
(smoothed aggregation, ``accel="bicgstab"``) the same way for reference. Records iterations and
time per step, and the set-up time once. Relative tolerance ``--tol`` on ``||b - A x|| / ||b||``.

    python benchmarks/bench_pressure_steps.py [--sizes 1e4,1e5,3e5] [--shifts 0.001,0.01] [--steps 5]
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_poisson import problem
from bench_pressure import pyamg_solve, shifted, warp_solve
from common import RESULTS, machine, write_json

from pntwrks_warp import linear as L
from pntwrks_warp.runtime import cpu_threads, init


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--sizes", default="1e4,1e5,3e5")
    ap.add_argument("--shifts", default="0.001,0.01")
    ap.add_argument("--steps", type=int, default=5)
    ap.add_argument("--tol", type=float, default=1e-8)
    ap.add_argument("--out", default=str(RESULTS))
    args = ap.parse_args()
    init()
    import pyamg

    dev, tol = args.device, args.tol
    load0 = os.getloadavg()[0]
    _, _, op, _, rows, b, _ = problem(900, dev)
    A = L.assemble(op, bc_rows=rows)
    L.solve(A, b, preconditioner=L.make_preconditioner(A, "amg"), maxiter=3, check=False)
    out = []
    for n_target in [float(s) for s in args.sizes.split(",")]:
        h, ps, op, u, bc, b, _ = problem(int(n_target), dev)
        A = L.assemble(op, bc_rows=bc)
        S = L.to_scipy(A)
        x = ps.x.numpy().astype(np.float64)
        t0 = time.perf_counter()
        M = L.make_preconditioner(A, "amg")
        setup = time.perf_counter() - t0
        t0 = time.perf_counter()
        ml = pyamg.smoothed_aggregation_solver(S)
        psetup = time.perf_counter() - t0
        row = {"n": ps.n, "h": h, "amg_setup_s": setup, "pyamg_setup_s": psetup, "amg_levels": M.stats()["n"],
               "loadavg_1min_start": os.getloadavg()[0], "shifts": {}}
        print(f"N={ps.n}: set-up warp {setup:.2f} s, pyamg {psetup:.2f} s", flush=True)
        for d in [float(s) for s in args.shifts.split(",")]:
            rec = {"warp_warm": [], "warp_cold": [], "pyamg_warm": [], "pyamg_cold": []}
            xw = xp = None
            for k in range(args.steps + 1):
                uk, lk = shifted(x, k * d)
                bk = L.rhs(lk, bc, uk[bc], device=dev)
                xw_new, rw = warp_solve(A, bk, M, x0=xw, tol=tol, check_every=1)
                xp_new, rp = pyamg_solve(ml, S, bk.numpy(), tol, x0=xp)
                if k > 0:  # step 0 has no previous solution: it is the cold start of the run
                    rec["warp_warm"].append(rw)
                    rec["pyamg_warm"].append(rp)
                    rec["warp_cold"].append(warp_solve(A, bk, M, tol=tol, check_every=1)[1])
                    rec["pyamg_cold"].append(pyamg_solve(ml, S, bk.numpy(), tol)[1])
                xw, xp = xw_new, xp_new
            summ = {key: {"iterations": [r["iterations"] for r in v],
                          "mean_time_s": float(np.mean([r["time_s"] for r in v])),
                          "all_converged": all(r["converged"] for r in v)} for key, v in rec.items()}
            row["shifts"][str(d)] = summ
            print(f"    shift {d}: warp warm {summ['warp_warm']['iterations']} cold {summ['warp_cold']['iterations']} "
                  f"({summ['warp_warm']['mean_time_s']:.2f} / {summ['warp_cold']['mean_time_s']:.2f} s); pyamg warm "
                  f"{summ['pyamg_warm']['iterations']} cold {summ['pyamg_cold']['iterations']}", flush=True)
        row["loadavg_1min_end"] = os.getloadavg()[0]
        out.append(row)
    write_json(f"pressure_steps_{dev.replace(':', '')}",
               {"benchmark": "pressure_steps", "machine": machine(dev), "cpu_threads": cpu_threads(), "tol": tol,
                "steps": args.steps, "loadavg_1min_start": load0, "loadavg_1min_end": os.getloadavg()[0],
                "pyamg": pyamg.__version__, "rows": out}, args.out)


if __name__ == "__main__":
    main()
