"""Neighbour-list build and one kernel-sum pass: pntwrks_warp against scipy's cKDTree.

Same points (uniform random in the unit box), same radius r = 2.4 h with h = N^(-1/dim).
pntwrks: ``NeighborList.build()`` (hash-grid build, reorder by cell, then the device's default
method: CUDA a count pass, scan and fill pass; CPU one padded query pass, scan, compaction into
CSR; both methods are timed, ``build_one_pass`` / ``build_two_pass``), then one pass over the CSR lists: the Shepard (normalised
cubic-spline) average of f = x, the library's ``shepard_average`` kernel.
cKDTree: tree build + ``query_ball_point(workers=-1)`` + conversion of its lists to CSR arrays
(what a CSR consumer needs), then the same average in vectorised NumPy over the CSR arrays.
cKDTree's lists include the point itself (one extra entry per row, which the average needs);
ours exclude it (the kernel adds the self term).

    python benchmarks/bench_neighbors.py [--device cpu|cuda:0] [--sizes 1e4 1e5 1e6] [--dims 2 3]

Writes benchmarks/results/neighbors_<device>.json and .png.
"""

from __future__ import annotations

import argparse
import itertools
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import RESULTS, machine, pyplot, timed, write_json  # noqa: E402

import warp as wp  # noqa: E402

from pntwrks_warp.kernels.smoothing import shepard_average  # noqa: E402
from pntwrks_warp.neighbors import NeighborList  # noqa: E402
from pntwrks_warp.particles import Domain, ParticleSet  # noqa: E402
from pntwrks_warp.runtime import cpu_threads, init, launch, scalar  # noqa: E402

FACTOR = 2.4


def cubic_numpy(r, R, dim):
    h = 0.5 * R
    q = r / h
    sigma = {2: 10.0 / (7.0 * np.pi * h * h), 3: 1.0 / (np.pi * h**3)}[dim]
    w = np.where(q < 1, 1 - 1.5 * q * q + 0.75 * q**3, np.where(q < 2, 0.25 * (2 - q) ** 3, 0.0))
    return sigma * w


def bench_ours(pts, r, device, dtype, repeat):
    dim = pts.shape[1]
    ps = ParticleSet.from_numpy(pts, domain=Domain((0.0,) * dim, (1.0,) * dim, (False,) * dim),
                                device=device, dtype=dtype)
    nl = NeighborList(ps, r)
    sync = lambda: wp.synchronize_device(device)  # noqa: E731
    build = timed(nl.build, repeat=repeat, warmup=3, sync=sync)  # 3: the first series ran 10-20 % slow (clocks)
    stages = build_stages(nl, repeat, sync)
    # both methods (the padded one pass, the count + fill passes) on the same lists
    default, by_method = nl.method, {}
    for m in ("one_pass", "two_pass"):
        nl.method = m
        by_method[m] = timed(nl.build, repeat=repeat, sync=sync)
    nl.method = default
    # the same build over the cell list (CellGrid: the hash grid's cells in fixed buffers,
    # 9 contiguous ranges per 3D query instead of 27 cells), then its grid build alone; and with
    # cells of half the radius (cell_split=2: 25 ranges covering 0.58x the volume in 3D)
    default_grid, default_split = nl.grid, nl.cell_split
    nl.grid = "hash"
    hashed = timed(nl.build, repeat=repeat, sync=sync)
    nl.grid, nl.cell_split = "cells", 1
    cells = timed(nl.build, repeat=repeat, sync=sync)
    cells_grid = timed(nl._build_grid, repeat=repeat, sync=sync)
    nl.cell_split = 2
    cells2 = timed(nl.build, repeat=repeat, sync=sync)
    nl.grid, nl.cell_split = default_grid, default_split
    nl.build()
    out = wp.empty(ps.n, dtype=ps.dtype, device=device)
    f = wp.array(ps.x.numpy()[:, 0], dtype=ps.dtype, device=device)
    args = [nl.offsets, nl.indices, ps.x, nl._period_wp, scalar(ps.dtype, r), dim, f, out]
    query = timed(lambda: launch(shepard_average, ps.n, args, device), repeat=repeat, sync=sync)
    s = ps.to_original(out)
    return {"build": build, "method": default, "grid": default_grid, "cell_split": default_split,
            "build_one_pass": by_method["one_pass"],
            "build_two_pass": by_method["two_pass"], "build_cells": cells, "grid_build_cells_s": cells_grid["median_s"],
            "build_cells_split2": cells2, "build_hash": hashed,
            "stages_s": stages, "kernel_sum": query, "nnz": int(nl.nnz),
            "mean_neighbors": nl.nnz / ps.n, "pairs_per_s": nl.nnz / build["median_s"],
            "pairs_per_s_one_pass": nl.nnz / by_method["one_pass"]["median_s"],
            "pairs_per_s_two_pass": nl.nnz / by_method["two_pass"]["median_s"]}, s


def build_stages(nl, repeat, sync):
    """Median seconds of each stage of ``NeighborList.build`` (synchronised after each, so the
    sum exceeds the build a little): where the time of a build goes."""
    p, dev = nl.particles, nl.device
    order, rank = (wp.empty(p.n, dtype=wp.int32, device=dev) for _ in range(2))
    nl._build_grid()

    # as build() runs them: one grid of the (already sorted) points, its cell order and rank, the
    # query writing rows in that numbering, the gather that sorts the points by it
    parts = {"grid_build": nl._build_grid,
             "cell_order_and_rank": lambda: nl._cell_order(order, rank),
             "query_scan_compact": lambda: nl._query(p.x, nl._q, nl.list_radius, self_query=True, renumber=rank),
             "reorder": lambda: p.reorder(order),
             "clone_positions": lambda: wp.clone(p.x)}
    return {k: timed(f, repeat=repeat, sync=sync)["median_s"] for k, f in parts.items()}


def bench_ckdtree(pts, r, repeat):
    from scipy.spatial import cKDTree

    n, dim = pts.shape
    state = {}

    def build():
        tree = cKDTree(pts)
        lists = tree.query_ball_point(pts, r, workers=-1)
        counts = np.fromiter(map(len, lists), dtype=np.int64, count=n)
        offsets = np.zeros(n + 1, dtype=np.int64)
        np.cumsum(counts, out=offsets[1:])
        indices = np.fromiter(itertools.chain.from_iterable(lists), dtype=np.int64, count=int(offsets[-1]))
        state.update(offsets=offsets, indices=indices, counts=counts)

    def count_only():
        cKDTree(pts).query_ball_point(pts, r, workers=-1, return_length=True)

    def kernel_sum():
        off, idx, counts = state["offsets"], state["indices"], state["counts"]
        d = np.linalg.norm(pts[idx] - np.repeat(pts, counts, axis=0), axis=1)
        w = cubic_numpy(d, r, dim)
        state["sum"] = np.add.reduceat(w * pts[idx, 0], off[:-1]) / np.add.reduceat(w, off[:-1])

    t_build = timed(build, repeat=repeat, warmup=0)
    t_count = timed(count_only, repeat=repeat, warmup=0)
    t_sum = timed(kernel_sum, repeat=repeat, warmup=0)
    return {"build_csr": t_build, "count_only": t_count, "kernel_sum": t_sum,
            "nnz_incl_self": int(state["offsets"][-1])}, state["sum"]


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--dtype", default="float32")
    ap.add_argument("--sizes", type=float, nargs="+", default=[1e4, 1e5, 1e6])
    ap.add_argument("--dims", type=int, nargs="+", default=[2, 3])
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--no-scipy", action="store_true")
    ap.add_argument("--out", default=str(RESULTS))
    args = ap.parse_args()
    init()
    rng = np.random.default_rng(0)
    rows = []
    dev = args.device.replace(":", "")
    record = {"benchmark": "neighbors", "machine": machine(args.device), "cpu_threads": cpu_threads(),
              "dtype": args.dtype, "radius_factor": FACTOR, "rows": rows}
    for dim in args.dims:
        for n in (int(s) for s in args.sizes):
            pts = rng.random((n, dim))
            r = FACTOR * n ** (-1.0 / dim)
            ours, s_ours = bench_ours(pts, r, args.device, args.dtype, args.repeat)
            row = {"dim": dim, "n": n, "radius": r, "ours": ours}
            if not args.no_scipy:
                ref, s_ref = bench_ckdtree(pts, r, max(1, min(args.repeat, 3 if n < 5e5 else 2)))
                row["ckdtree"] = ref
                row["build_speedup"] = ref["build_csr"]["median_s"] / ours["build"]["median_s"]
                row["count_only_ratio"] = ref["count_only"]["median_s"] / ours["build"]["median_s"]
                row["kernel_sum_speedup"] = ref["kernel_sum"]["median_s"] / ours["kernel_sum"]["median_s"]
                row["kernel_sum_max_rel_diff"] = float(np.max(np.abs(s_ours - s_ref) / np.maximum(np.abs(s_ref), 1e-30)))
            rows.append(row)
            msg = f"{dim}D N={n:>8d}: build ({ours['method']}) {ours['build']['median_s']*1e3:9.2f} ms " \
                  f"({ours['pairs_per_s']:.3g} pairs/s), one-pass {ours['build_one_pass']['median_s']*1e3:.2f} ms, " \
                  f"two-pass {ours['build_two_pass']['median_s']*1e3:.2f} ms, cells {ours['build_cells']['median_s']*1e3:.2f} ms "\
                  f"(grid {ours['grid_build_cells_s']*1e3:.2f}; split 2 {ours['build_cells_split2']['median_s']*1e3:.2f}), " \
                  f"hash grid {ours['build_hash']['median_s']*1e3:.2f} ms, kernel sum " \
                  f"{ours['kernel_sum']['median_s']*1e3:8.2f} ms; stages " + \
                  ", ".join(f"{k} {v * 1e3:.2f}" for k, v in ours["stages_s"].items())
            if "ckdtree" in row:
                msg += f" | cKDTree CSR {row['ckdtree']['build_csr']['median_s']*1e3:9.1f} ms " \
                       f"(x{row['build_speedup']:.1f}), count-only x{row['count_only_ratio']:.1f}, sum x{row['kernel_sum_speedup']:.1f}"
            print(msg, flush=True)
            path = write_json(f"neighbors_{dev}", record, args.out)  # after each row: a cut-short run keeps it
    plot(record, Path(args.out) / f"neighbors_{dev}.png")
    print(f"wrote {path}")


def plot(record, path):
    plt = pyplot()
    if plt is None:  # plots are optional
        return
    fig, axes = plt.subplots(1, 2, figsize=(10, 4), sharey=True)
    for ax, dim in zip(axes, (2, 3)):
        rows = [r for r in record["rows"] if r["dim"] == dim]
        if not rows:
            continue
        n = [r["n"] for r in rows]
        ax.loglog(n, [r["ours"]["build"]["median_s"] for r in rows], "o-", label="pntwrks CSR build")
        ax.loglog(n, [r["ours"]["kernel_sum"]["median_s"] for r in rows], "o--", label="pntwrks kernel sum")
        if "ckdtree" in rows[0]:
            ax.loglog(n, [r["ckdtree"]["build_csr"]["median_s"] for r in rows], "s-", label="cKDTree lists -> CSR")
            ax.loglog(n, [r["ckdtree"]["count_only"]["median_s"] for r in rows], "s:", label="cKDTree count only")
            ax.loglog(n, [r["ckdtree"]["kernel_sum"]["median_s"] for r in rows], "s--", label="NumPy kernel sum")
        ax.set_title(f"{dim}D, r = {record['radius_factor']} h, {record['machine'].get('device', '')}")
        ax.set_xlabel("N")
        ax.grid(True, which="both", alpha=0.3)
    axes[0].set_ylabel("time [s] (median)")
    axes[0].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)


if __name__ == "__main__":
    main()
