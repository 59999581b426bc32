"""Poisson solve on GFDM stencils: Warp (pntwrks_warp.linear) against scipy.sparse.linalg.

Problem: lap u = f in the unit square, u = sin(pi x) cos(pi y / 2) + y, Dirichlet data on every
boundary point; jittered lattice (0.25 h) with boundary points, GFDM Laplacian, r = 2.5 h
(~18 non-zeros a row). For each N, on the same float64 matrix:

* assembly: ``linear.assemble`` (CSR from the neighbour lists + Warp's native row sort) against
  writing triplets for ``warp.sparse.bsr_from_triplets``;
* Warp: ``linear.solve`` (BiCGSTAB, Jacobi, the default), iterations, wall time, ms/iteration,
  the true relative residual ``||b - A x|| / ||b||`` and the error against the exact solution;
* ms/iteration of Warp's BiCGSTAB with the stock CPU dot products (``cpu_dot_hook(False)``) and
  ``warp.sparse.bsr_mv``; with the hook and ``bsr_mv``; with the hook and the CSR product of
  ``kernels.sparse.csr_mv`` on 1 thread and on all threads (the default), each from a short
  run: (t(K) - t(2)) / (K - 2), set-up excluded;
* Warp and scipy short runs interleaved ``--interleave`` times: the minimum ms/iteration of each
  is the robust comparison on a shared machine;
* scipy: ``scipy.sparse.linalg.bicgstab`` with the same Jacobi preconditioner (a
  ``LinearOperator``), same relative tolerance, ``atol = 0``; its run is capped at
  ``--scipy-limit`` seconds (estimated from a short run; recorded if hit); ``spsolve`` for
  reference up to ``--spsolve-max-n``. scipy's CG is not run: the matrix is not symmetric (CG
  diverges on it, see tests/test_linear.py).

OpenBLAS is limited to one thread (``OPENBLAS_NUM_THREADS=1`` unless already set): on this
2-core shared machine its threaded ``dot`` took ~16 ms for 1e4 doubles under load, which would
make scipy look 10x slower than it is. The 1-minute load average is recorded before and after:
other jobs on the machine make absolute times noisy.

    python benchmarks/bench_poisson.py [--device cpu] [--quick] [--sizes 1e4,1e5,1e6] [--tol 1e-8]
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
from common import RESULTS, machine, pyplot, timed, write_json

from pntwrks_warp import linear as L
from pntwrks_warp.geometry import Box, generate
from pntwrks_warp.neighbors import NeighborList
from pntwrks_warp.operators.gfdm import OperatorGFDM
from pntwrks_warp.particles import ParticleSet
from pntwrks_warp.runtime import cpu_threads, init

K = math.pi


def exact(x):
    s = np.sin(K * x[:, 0]) * np.cos(0.5 * K * x[:, 1])
    return s + x[:, 1], -1.25 * K * K * s


def problem(n_target: int, device: str):
    h = 1.0 / (math.sqrt(n_target) - 1.0)
    t0 = time.perf_counter()
    cloud = generate(Box([0.0, 0.0], [1.0, 1.0]), h, method="jittered", boundary=True, seed=0)
    ps = ParticleSet.from_cloud(cloud, dtype="float64", device=device)
    op = OperatorGFDM(NeighborList(ps, 2.5 * h), ("laplacian",))
    wp.synchronize_device(device)
    build_s = time.perf_counter() - t0
    x = ps.x.numpy().astype(np.float64)
    u, lap = exact(x)
    rows = np.flatnonzero(ps.tags.numpy() != 0)
    return h, ps, op, u, rows, L.rhs(lap, rows, u[rows], device=device), build_s


def ms_per_iteration(A, b, k: int, **kw) -> float:
    """(t(k) - t(2)) / (k - 2) of solves stopped by maxiter: set-up and first checks excluded."""
    def run(m):
        t0 = time.perf_counter()
        L.solve(A, b, maxiter=m, check=False, check_every=m, **kw)
        return time.perf_counter() - t0
    run(2)
    return (run(k) - run(2)) / (k - 2) * 1e3


def jacobi(S):
    import scipy.sparse.linalg as spla

    d = S.diagonal()
    inv = np.where(d != 0, 1.0 / np.where(d != 0, d, 1.0), 1.0)
    return spla.LinearOperator(S.shape, matvec=lambda v: inv * v, dtype=np.float64)


def scipy_ms_per_iteration(S, b, k: int) -> float:
    """scipy's (t(k) - t(2)) / (k - 2), as :func:`ms_per_iteration`."""
    import scipy.sparse.linalg as spla

    M = jacobi(S)

    def run(m):
        t0 = time.perf_counter()
        spla.bicgstab(S, b, rtol=1e-30, atol=0.0, M=M, maxiter=m)
        return time.perf_counter() - t0
    run(2)
    return (run(k) - run(2)) / (k - 2) * 1e3


def scipy_bicgstab(S, b, tol, limit_s):
    import scipy.sparse.linalg as spla

    M = jacobi(S)
    count = [0]

    def cb(xk):
        count[0] += 1

    t0 = time.perf_counter()
    spla.bicgstab(S, b, rtol=tol, atol=0.0, M=M, maxiter=12, callback=cb)
    per_it = (time.perf_counter() - t0) / max(count[0], 1)
    cap = max(20, int(limit_s / per_it))
    count[0] = 0
    t0 = time.perf_counter()
    x, flag = spla.bicgstab(S, b, rtol=tol, atol=0.0, M=M, maxiter=cap, callback=cb)
    wall = time.perf_counter() - t0
    res = float(np.linalg.norm(b - S @ x) / np.linalg.norm(b))
    return {"time_s": wall, "iterations": count[0], "ms_per_iteration": wall / max(count[0], 1) * 1e3,
            "residual": res, "converged": bool(flag == 0 and res <= 10 * tol), "maxiter_cap": cap,
            "hit_time_limit": bool(flag != 0 and count[0] >= cap)}, x


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--sizes", default="1e4,3e4,1e5,3e5,1e6", help="comma-separated target point counts")
    ap.add_argument("--quick", action="store_true", help="sizes 1e4 and 3e4, short limits")
    ap.add_argument("--tol", type=float, default=1e-8)
    ap.add_argument("--repeat", type=int, default=3, help="Warp solves per size up to 1e5 (1 above)")
    ap.add_argument("--iters", type=int, default=22, help="K of the ms/iteration runs")
    ap.add_argument("--interleave", type=int, default=3, help="interleaved Warp/scipy short runs per size")
    ap.add_argument("--stock-max-n", type=float, default=3.5e5, help="largest N for the stock-dot ms/iteration")
    ap.add_argument("--stock-iters", type=int, default=3, help="K of the stock ms/iteration runs (slow)")
    ap.add_argument("--scipy-limit", type=float, default=300.0, help="seconds allowed per scipy solve")
    ap.add_argument("--spsolve-max-n", type=float, default=3.5e4)
    ap.add_argument("--out", default=str(RESULTS))
    args = ap.parse_args()
    init()
    sizes = [1e4, 3e4] if args.quick else [float(s) for s in args.sizes.split(",")]
    if args.quick:
        args.scipy_limit, args.iters = min(args.scipy_limit, 30.0), min(args.iters, 12)
    dev = args.device
    sync = lambda: wp.synchronize_device(dev)
    load0 = os.getloadavg()[0]
    # warm-up: compile every kernel outside the timed regions
    _, _, op, _, rows, b, _ = problem(400, dev)
    A = L.assemble(op, bc_rows=rows)
    L.assemble(op, bc_rows=rows, _via="triplets")
    for kw in ({"threads": 1}, {"threads": 2}, {"product": "bsr_mv"}):
        L.solve(A, b, maxiter=3, check=False, **kw)
    with L.cpu_dot_hook(False):
        L.solve(A, b, maxiter=3, check=False, product="bsr_mv")

    import scipy.sparse.linalg as spla

    rows_out = []
    for n_target in sizes:
        h, ps, op, u, bc, b, build_s = problem(int(n_target), dev)
        n = ps.n
        rep = args.repeat if n <= 1.2e5 else 1
        t_csr = timed(lambda: L.assemble(op, bc_rows=bc), repeat=rep, sync=sync)  # noqa: B023
        t_tri = timed(lambda: L.assemble(op, bc_rows=bc, _via="triplets"), repeat=rep, sync=sync)  # noqa: B023
        A = L.assemble(op, bc_rows=bc)
        S = L.to_scipy(A)
        row = {"n": n, "h": h, "nnz": int(S.nnz), "nnz_per_row": S.nnz / n, "build_points_weights_s": build_s,
               "assemble_csr_s": t_csr["median_s"], "assemble_triplets_s": t_tri["median_s"]}
        print(f"N={n:8d} nnz={S.nnz:9d}: build {build_s:.2f} s, assemble csr {t_csr['median_s'] * 1e3:.1f} ms / "
              f"triplets {t_tri['median_s'] * 1e3:.1f} ms", flush=True)

        walls, info, x = [], None, None
        for _ in range(rep):
            x, info = L.solve(A, b, tol=args.tol, maxiter=100_000, check=False)
            walls.append(info.time_s)
        err = np.abs(x.numpy() - u)
        row["warp"] = {"method": "bicgstab", "preconditioner": "diag", "threads": cpu_threads(),
                       "time_s": float(np.median(walls)), "times_s": walls, "iterations": info.iterations,
                       "ms_per_iteration": float(np.median(walls)) / max(info.iterations, 1) * 1e3,
                       "residual": info.residual, "solver_residual": info.solver_residual,
                       "converged": info.converged, "error_max": float(err.max()),
                       "error_rms": float(np.sqrt(np.mean(err**2)))}
        print(f"    warp  bicgstab: {info.iterations:5d} it, {row['warp']['time_s']:.3f} s, "
              f"{row['warp']['ms_per_iteration']:.2f} ms/it, true residual {info.residual:.2e}, "
              f"max error {err.max():.2e}", flush=True)

        mpi = {"hooked_csr_threaded": ms_per_iteration(A, b, args.iters),
               "hooked_csr_1thread": ms_per_iteration(A, b, args.iters, threads=1),
               "hooked_bsr_mv": ms_per_iteration(A, b, args.iters, product="bsr_mv")}
        if n <= args.stock_max_n:
            with L.cpu_dot_hook(False):
                mpi["stock_bsr_mv"] = ms_per_iteration(A, b, args.stock_iters, product="bsr_mv")
        row["warp_ms_per_iteration"] = mpi
        print("    ms/it: " + ", ".join(f"{k} {v:.2f}" for k, v in mpi.items()), flush=True)

        # the same short runs, Warp and scipy interleaved: min over repeats is the robust figure
        # on a shared machine (other jobs inflate single runs, unevenly)
        inter = {"warp": [], "scipy": []}
        for _ in range(args.interleave):
            inter["warp"].append(ms_per_iteration(A, b, args.iters))
            inter["scipy"].append(scipy_ms_per_iteration(S, b.numpy(), args.iters))
        row["interleaved_ms_per_iteration"] = {k: {"min": min(v), "median": float(np.median(v)), "all": v}
                                               for k, v in inter.items()}
        row["ms_per_iteration_ratio_min"] = min(inter["warp"]) / min(inter["scipy"])
        row["goal_1p5x_met_per_iteration_min"] = bool(row["ms_per_iteration_ratio_min"] <= 1.5)
        print(f"    interleaved ms/it (min of {args.interleave}): warp {min(inter['warp']):.2f}, "
              f"scipy {min(inter['scipy']):.2f}, ratio {row['ms_per_iteration_ratio_min']:.2f}", flush=True)

        sc, xs = scipy_bicgstab(S, b.numpy(), args.tol, args.scipy_limit)
        row["scipy_bicgstab"] = sc
        row["scipy_bicgstab"]["error_max"] = float(np.abs(xs - u).max())
        print(f"    scipy bicgstab: {sc['iterations']:5d} it, {sc['time_s']:.3f} s, {sc['ms_per_iteration']:.2f} ms/it, "
              f"residual {sc['residual']:.2e}{' (time limit hit)' if sc['hit_time_limit'] else ''}", flush=True)
        row["time_ratio_warp_over_scipy"] = row["warp"]["time_s"] / sc["time_s"]
        row["ms_per_iteration_ratio"] = row["warp"]["ms_per_iteration"] / sc["ms_per_iteration"]
        row["goal_1p5x_met"] = bool(row["time_ratio_warp_over_scipy"] <= 1.5)
        if n <= args.spsolve_max_n:
            t0 = time.perf_counter()
            xd = spla.spsolve(S.tocsc(), b.numpy())
            row["scipy_spsolve"] = {"time_s": time.perf_counter() - t0,
                                    "rel_diff_to_warp": float(np.linalg.norm(xd - x.numpy()) / np.linalg.norm(xd))}
            print(f"    scipy spsolve: {row['scipy_spsolve']['time_s']:.3f} s", flush=True)
        print(f"    warp / scipy: time {row['time_ratio_warp_over_scipy']:.2f}, ms/it {row['ms_per_iteration_ratio']:.2f}",
              flush=True)
        rows_out.append(row)

    devname = dev.replace(":", "")
    rec = {"benchmark": "poisson", "machine": machine(dev), "cpu_threads": cpu_threads(),
           "openblas_threads": os.environ.get("OPENBLAS_NUM_THREADS"), "tol": args.tol,
           "loadavg_1min_start": load0, "loadavg_1min_end": os.getloadavg()[0],
           "problem": "lap u = f, u = sin(pi x) cos(pi y/2) + y, Dirichlet on all boundary points; jittered lattice "
                      "(0.25 h) + boundary points, unit square, GFDM Laplacian r = 2.5 h, float64",
           "cpu_hook": L.cpu_dot_hook_status(), "rows": rows_out}
    write_json(f"poisson_{devname}", rec, args.out)
    plot(rec, Path(args.out) / f"poisson_{devname}.png")


def plot(rec, path):
    plt = pyplot()
    if plt is None:  # plots are optional
        return
    rows = rec["rows"]
    n = [r["n"] for r in rows]
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.5))
    ax = axes[0]
    ax.loglog(n, [r["warp"]["time_s"] for r in rows], "o-", label="Warp BiCGSTAB+Jacobi")
    ax.loglog(n, [r["scipy_bicgstab"]["time_s"] for r in rows], "s-", label="scipy BiCGSTAB+Jacobi")
    sp = [(r["n"], r["scipy_spsolve"]["time_s"]) for r in rows if "scipy_spsolve" in r]
    if sp:
        ax.loglog(*zip(*sp), "^-", label="scipy spsolve")
    ax.loglog(n, [r["assemble_csr_s"] for r in rows], "--", label="Warp assembly (CSR)")
    ax.set_xlabel("N")
    ax.set_ylabel("time [s]")
    ax.set_title(f"solve to rtol {rec['tol']:g}")
    ax.legend(fontsize=8)
    ax = axes[1]
    for key, lab in (("stock_bsr_mv", "Warp stock dots, bsr_mv"), ("hooked_bsr_mv", "hooked dots, bsr_mv"),
                     ("hooked_csr_1thread", "hooked dots, CSR product, 1 thread"),
                     ("hooked_csr_threaded", f"hooked dots, CSR product, {rec['cpu_threads']} threads")):
        pts = [(r["n"], r["warp_ms_per_iteration"][key]) for r in rows if key in r["warp_ms_per_iteration"]]
        if pts:
            ax.loglog(*zip(*pts), "o-", label=lab)
    ax.loglog(n, [r["scipy_bicgstab"]["ms_per_iteration"] for r in rows], "s-", label="scipy")
    ax.set_xlabel("N")
    ax.set_ylabel("ms / BiCGSTAB iteration")
    ax.legend(fontsize=8)
    ax = axes[2]
    ax.semilogx(n, [r["time_ratio_warp_over_scipy"] for r in rows], "o-", label="solve time")
    ax.semilogx(n, [r["ms_per_iteration_ratio"] for r in rows], "s-", label="ms / iteration (full solves)")
    ax.semilogx(n, [r["ms_per_iteration_ratio_min"] for r in rows], "^-", label="ms / iteration (interleaved, min)")
    ax.axhline(1.5, color="k", ls="--", lw=0.8, label="goal 1.5")
    ax.set_xlabel("N")
    ax.set_ylabel("Warp / scipy")
    ax.legend(fontsize=8)
    m = rec["machine"]
    fig.suptitle(f"Poisson (GFDM, 2D) on {m.get('cpu')}, {rec['cpu_threads']} threads; load "
                 f"{rec['loadavg_1min_start']:.1f}-{rec['loadavg_1min_end']:.1f}")
    fig.tight_layout()
    fig.savefig(path, dpi=110)


if __name__ == "__main__":
    main()
