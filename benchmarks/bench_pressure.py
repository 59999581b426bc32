"""Pressure-type Poisson solve: AMG-preconditioned Krylov (pntwrks_warp.amg) against Jacobi, scipy and pyamg.

Problem: the one of ``bench_poisson.py`` (lap u = f in the unit square, u = sin(pi x) cos(pi y/2) + y,
Dirichlet data on every boundary point; jittered lattice + boundary points, GFDM Laplacian
r = 2.5 h, ~20 non-zeros a row, float64). For each N, on the same matrix, tolerance ``--tol`` on
the true relative residual ``||b - A x|| / ||b||``:

* ``warp_jacobi``: ``linear.solve`` BiCGSTAB + Jacobi (today's default);
* ``warp_amg``: ``linear.make_preconditioner(A, "amg")`` (theta 0.05, the default; set-up timed
  apart: a model that keeps its matrix builds it once) then ``linear.solve(..., preconditioner=amg)`` with BiCGSTAB (two
  V-cycles an iteration) and with GMRES(20) (one); the hierarchy's sizes and complexities, the
  time of one V-cycle and of one product with A; ``warp_amg_theta0``: the same with theta 0
  (pyamg's default: larger aggregates, sparser coarse levels, more iterations);
* ``scipy_bicgstab``: ``scipy.sparse.linalg.bicgstab`` + Jacobi (capped at ``--scipy-limit`` s);
* ``pyamg``: ``pyamg.smoothed_aggregation_solver`` with its defaults (the CPU reference: symmetric
  Gauss-Seidel smoothing, which has no parallel form), ``accel="bicgstab"``;
* warm start, a time-step analogue: the previous "step" solves for u shifted by ``--shift`` in x
  (a pressure field advected by |V| dt = shift), and its solution starts the current solve.
  Iterations cold and warm for Warp AMG, pyamg and Warp Jacobi (Jacobi up to ``--jacobi-warm-max-n``).

Iterations: Warp solves check every iteration (``check_every=1``) for AMG, every 10 for Jacobi
(counts rounded up to 10); scipy/pyamg count callbacks/residuals. Each BiCGSTAB iteration applies
the preconditioner twice. OpenBLAS is limited to one thread; the load average is recorded before
and after each size (the machine is shared: trust ratios more than absolute times).

    python benchmarks/bench_pressure.py [--sizes 1e4,1e5,3e5] [--tol 1e-8] [--quick]
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import warp as wp
from bench_poisson import problem, scipy_bicgstab
from common import RESULTS, machine, pyplot, write_json

from pntwrks_warp import linear as L
from pntwrks_warp.runtime import cpu_threads, init

K = math.pi


def shifted(x, s):
    """u and lap u for the solution shifted by s in x (the warm-start "previous step")."""
    v = np.sin(K * (x[:, 0] - s)) * np.cos(0.5 * K * x[:, 1])
    return v + x[:, 1], -1.25 * K * K * v


def warp_solve(A, b, pre, x0=None, **kw):
    x, info = L.solve(A, b, x0=x0, tol=kw.pop("tol"), preconditioner=pre, maxiter=100_000, check=False, **kw)
    return x, {"iterations": info.iterations, "time_s": info.time_s,
               "ms_per_iteration": info.time_s / max(info.iterations, 1) * 1e3, "residual": info.residual,
               "converged": info.converged, "method": info.method}


def pyamg_solve(ml, S, b, tol, x0=None):
    res = []
    t0 = time.perf_counter()
    x = ml.solve(b, x0=x0, tol=tol, accel="bicgstab", residuals=res, maxiter=1000)
    wall = time.perf_counter() - t0
    it = len(res) - 1
    rel = float(np.linalg.norm(b - S @ x) / np.linalg.norm(b))
    return x, {"iterations": it, "time_s": wall, "ms_per_iteration": wall / max(it, 1) * 1e3, "residual": rel,
               "converged": bool(rel <= 10 * tol)}


def per_call_ms(fn, k=5):
    fn()
    t0 = time.perf_counter()
    for _ in range(k):
        fn()
    return (time.perf_counter() - t0) / k * 1e3


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--sizes", default="1e4,1e5,3e5")
    ap.add_argument("--quick", action="store_true", help="sizes 1e4 and 3e4")
    ap.add_argument("--tol", type=float, default=1e-8)
    ap.add_argument("--shift", type=float, default=0.01, help="warm start: shift of the previous step's field")
    ap.add_argument("--scipy-limit", type=float, default=120.0, help="seconds allowed per scipy solve")
    ap.add_argument("--jacobi-max-n", type=float, default=3.5e5, help="largest N for Warp Jacobi-BiCGSTAB")
    ap.add_argument("--jacobi-warm-max-n", type=float, default=1.2e5)
    ap.add_argument("--append", action="store_true",
                    help="keep the rows of other sizes already in the JSON (a large size run on its own)")
    ap.add_argument("--out", default=str(RESULTS))
    args = ap.parse_args()
    init()
    import pyamg

    sizes = [1e4, 3e4] if args.quick else [float(s) for s in args.sizes.split(",")]
    dev, tol = args.device, args.tol
    load0 = os.getloadavg()[0]
    # warm-up: compile every kernel outside the timed regions
    _, _, op, _, rows, b, _ = problem(900, dev)
    A = L.assemble(op, bc_rows=rows)
    for pre in ("diag", L.make_preconditioner(A, "amg")):
        L.solve(A, b, preconditioner=pre, maxiter=3, check=False)
        L.solve(A, b, preconditioner=pre, maxiter=3, check=False, method="gmres", restart=3)

    out = []
    for n_target in sizes:
        h, ps, op, u, bc, b, build_s = problem(int(n_target), dev)
        A = L.assemble(op, bc_rows=bc)
        S = L.to_scipy(A)
        bn = b.numpy()
        n = ps.n
        x = ps.x.numpy().astype(np.float64)
        up, lp = shifted(x, -args.shift)
        b_prev = L.rhs(lp, bc, up[bc], device=dev)
        row = {"n": n, "h": h, "nnz": int(S.nnz), "date": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
               "loadavg_1min_start": os.getloadavg()[0]}
        print(f"N={n:8d} nnz={S.nnz:9d}", flush=True)

        if n <= args.jacobi_max_n:
            _, row["warp_jacobi"] = warp_solve(A, b, "diag", tol=tol)
            print(f"    warp jacobi-bicgstab: {row['warp_jacobi']['iterations']} it, "
                  f"{row['warp_jacobi']['time_s']:.2f} s", flush=True)

        t0 = time.perf_counter()
        M = L.make_preconditioner(A, "amg")
        setup = time.perf_counter() - t0
        st = M.stats()
        vcyc = per_call_ms(lambda: M.vcycle(b))  # noqa: B023
        opA = L._threaded_operator(A, cpu_threads() if A.nnz >= L._THREAD_MIN_NNZ else 1) if dev == "cpu" else A
        y = wp.zeros_like(b)
        prod = per_call_ms(lambda: L.wl.aslinearoperator(opA).matvec(b, y, y, 1.0, 0.0))  # noqa: B023
        xa, ra = warp_solve(A, b, M, tol=tol, check_every=1)
        _, rg = warp_solve(A, b, M, tol=tol, check_every=1, method="gmres", restart=20)
        err = float(np.abs(xa.numpy() - u).max())
        xp, _ = warp_solve(A, b_prev, M, tol=tol, check_every=1)
        _, rw = warp_solve(A, b, M, x0=xp, tol=tol, check_every=1)
        row["warp_amg"] = {"setup_s": setup, "hierarchy": st, "vcycle_ms": vcyc, "matvec_ms": prod,
                           "bicgstab": ra, "gmres20": rg, "bicgstab_warm": rw, "error_max": err,
                           "total_s": setup + ra["time_s"]}
        print(f"    warp amg: setup {setup:.2f} s, levels {st['n']}, op. complexity {st['operator_complexity']:.2f}, "
              f"V-cycle {vcyc:.1f} ms, A x {prod:.1f} ms", flush=True)
        print(f"      bicgstab {ra['iterations']} it {ra['time_s']:.2f} s ({ra['ms_per_iteration']:.1f} ms/it), "
              f"gmres(20) {rg['iterations']} it {rg['time_s']:.2f} s, warm bicgstab {rw['iterations']} it "
              f"{rw['time_s']:.2f} s, max error {err:.2e}", flush=True)
        t0 = time.perf_counter()
        M0 = L.make_preconditioner(A, "amg", theta=0.0)
        setup0 = time.perf_counter() - t0
        _, r0 = warp_solve(A, b, M0, tol=tol, check_every=1)
        row["warp_amg_theta0"] = {"setup_s": setup0, "hierarchy": M0.stats(), "bicgstab": r0,
                                  "total_s": setup0 + r0["time_s"]}
        del M0
        print(f"    warp amg theta 0 (pyamg's): setup {setup0:.2f} s, bicgstab {r0['iterations']} it "
              f"{r0['time_s']:.2f} s", flush=True)
        if n <= args.jacobi_warm_max_n and "warp_jacobi" in row:
            xj, _ = warp_solve(A, b_prev, "diag", tol=tol)
            _, row["warp_jacobi_warm"] = warp_solve(A, b, "diag", x0=xj, tol=tol)

        t0 = time.perf_counter()
        ml = pyamg.smoothed_aggregation_solver(S)
        psetup = time.perf_counter() - t0
        _, rp = pyamg_solve(ml, S, bn, tol)
        xpp, _ = pyamg_solve(ml, S, b_prev.numpy(), tol)
        _, rpw = pyamg_solve(ml, S, bn, tol, x0=xpp)
        row["pyamg"] = {"setup_s": psetup, "levels": [int(lv.A.shape[0]) for lv in ml.levels],
                        "operator_complexity": float(ml.operator_complexity()), "bicgstab": rp, "bicgstab_warm": rpw,
                        "total_s": psetup + rp["time_s"]}
        print(f"    pyamg: setup {psetup:.2f} s, levels {row['pyamg']['levels']}, bicgstab {rp['iterations']} it "
              f"{rp['time_s']:.2f} s, warm {rpw['iterations']} it", flush=True)

        sc, _ = scipy_bicgstab(S, bn, tol, args.scipy_limit)
        row["scipy_bicgstab"] = sc
        print(f"    scipy jacobi-bicgstab: {sc['iterations']} it {sc['time_s']:.2f} s"
              f"{' (time limit hit)' if sc['hit_time_limit'] else ''}", flush=True)
        row["loadavg_1min_end"] = os.getloadavg()[0]
        out.append(row)

    devname = dev.replace(":", "")
    path = Path(args.out) / f"pressure_{devname}.json"
    if args.append and path.exists():
        import json

        old = json.loads(path.read_text())
        mine = {r["n"] for r in out}
        out = sorted([r for r in old["rows"] if r["n"] not in mine] + out, key=lambda r: r["n"])
    growth = {}
    ns = np.array([r["n"] for r in out], float)
    if len(ns) >= 2:
        for key, get in (("warp_amg_bicgstab", lambda r: r["warp_amg"]["bicgstab"]["iterations"]),
                         ("pyamg_bicgstab", lambda r: r["pyamg"]["bicgstab"]["iterations"]),
                         ("scipy_jacobi_bicgstab", lambda r: r["scipy_bicgstab"]["iterations"]),
                         ("warp_jacobi_bicgstab", lambda r: r.get("warp_jacobi", {}).get("iterations"))):
            pts = [(r["n"], get(r)) for r in out if get(r)]
            if len(pts) >= 2:
                a = np.array(pts, float)
                growth[key] = float(np.polyfit(np.log(a[:, 0]), np.log(a[:, 1]), 1)[0])
    rec = {"benchmark": "pressure", "machine": machine(dev), "cpu_threads": cpu_threads(),
           "openblas_threads": os.environ.get("OPENBLAS_NUM_THREADS"), "tol": tol, "shift": args.shift,
           "loadavg_1min_start": load0, "loadavg_1min_end": os.getloadavg()[0],
           "problem": "lap u = f, u = sin(pi x) cos(pi y/2) + y, Dirichlet on all boundary points; jittered lattice "
                      "(0.25 h) + boundary points, unit square, GFDM Laplacian r = 2.5 h, float64",
           "pyamg": pyamg.__version__, "iteration_growth_exponent": growth, "rows": out}
    write_json(f"pressure_{devname}", rec, args.out)
    plot(rec, Path(args.out) / f"pressure_{devname}.png")


def plot(rec, path):
    plt = pyplot()
    if plt is None:
        return
    rows = rec["rows"]
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.5))
    series = [("Warp BiCGSTAB+Jacobi", lambda r: r.get("warp_jacobi")),
              ("Warp BiCGSTAB+AMG", lambda r: r["warp_amg"]["bicgstab"]),
              ("Warp BiCGSTAB+AMG, warm start", lambda r: r["warp_amg"]["bicgstab_warm"]),
              ("Warp GMRES(20)+AMG", lambda r: r["warp_amg"]["gmres20"]),
              ("Warp BiCGSTAB+AMG theta 0", lambda r: r["warp_amg_theta0"]["bicgstab"]),
              ("scipy BiCGSTAB+Jacobi", lambda r: r["scipy_bicgstab"]),
              ("pyamg SA + BiCGSTAB", lambda r: r["pyamg"]["bicgstab"]),
              ("pyamg SA + BiCGSTAB, warm start", lambda r: r["pyamg"]["bicgstab_warm"])]
    for lab, get in series:
        pts = [(r["n"], get(r)) for r in rows if get(r)]
        if not pts:
            continue
        n = [p[0] for p in pts]
        style = "--" if "warm" in lab else "-"
        axes[0].loglog(n, [p[1]["iterations"] for p in pts], "o" + style, label=lab)
        if "warm" not in lab:
            axes[1].loglog(n, [p[1]["time_s"] for p in pts], "o" + style, label=lab + " (solve)")
    for lab, get in (("Warp AMG set-up", lambda r: r["warp_amg"]["setup_s"]),
                     ("pyamg set-up", lambda r: r["pyamg"]["setup_s"])):
        axes[1].loglog([r["n"] for r in rows], [get(r) for r in rows], "x:", label=lab)
    axes[0].set_ylabel("iterations to rtol %g" % rec["tol"])
    axes[1].set_ylabel("time [s]")
    ax = axes[2]
    ax.loglog([r["n"] for r in rows], [r["warp_amg"]["vcycle_ms"] for r in rows], "o-", label="Warp V-cycle")
    ax.loglog([r["n"] for r in rows], [r["warp_amg"]["matvec_ms"] for r in rows], "s-", label="Warp A x")
    ax.loglog([r["n"] for r in rows], [r["warp_amg"]["bicgstab"]["ms_per_iteration"] for r in rows], "^-",
              label="Warp BiCGSTAB+AMG per iteration")
    ax.loglog([r["n"] for r in rows], [r["pyamg"]["bicgstab"]["ms_per_iteration"] for r in rows], "v-",
              label="pyamg BiCGSTAB per iteration")
    ax.set_ylabel("ms")
    for ax in axes:
        ax.set_xlabel("N")
        ax.legend(fontsize=7)
    m = rec["machine"]
    fig.suptitle(f"Pressure-type Poisson (GFDM, 2D) on {m.get('cpu')}, {rec['cpu_threads']} threads; load "
                 f"{rec['loadavg_1min_start']:.1f}-{rec['loadavg_1min_end']:.1f}")
    fig.tight_layout()
    fig.savefig(path, dpi=110)


if __name__ == "__main__":
    main()
