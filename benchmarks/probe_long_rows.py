"""Probe: what a pressure matrix's long rows cost in ``warp.sparse.bsr_mv`` on a device.

The pure-Neumann (periodic, walled) pressure systems are bordered (navier_stokes
``_bordered``): their last row holds the N volumes, a dense row that Warp's one-thread-per-row
product walks in one thread. This takes the matrix of a Taylor-Green scene after a few steps
(``taylor_green_lagrangian`` or the fixed-point ``taylor_green``) and times, per product:
Warp's default ``bsr_mv``, its tiled variant (``tile_size=64``), the same matrix with the long
rows emptied (``short``) and the long rows alone, and ``linear.solve`` as the model calls it
(iterations, ms per iteration). Records, does not assert.

    PYTHONPATH=$PWD python3 benchmarks/probe_long_rows.py --device cuda:0 [--sides 50 100 200]

Writes benchmarks/results/long_rows_<device>.json.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import warp as wp
import warp.sparse as wsp
from common import machine, write_json

from pntwrks_warp import linear
from pntwrks_warp.runtime import init
from pntwrks_warp.scene import load_scene
from pntwrks_warp.simulation import Simulation


def _timed(f, device, reps: int) -> float:
    f()
    wp.synchronize_device(device)
    t0 = time.perf_counter()
    for _ in range(reps):
        f()
    wp.synchronize_device(device)
    return 1e3 * (time.perf_counter() - t0) / reps


def _rows(A, keep, device):
    """``A`` with only the rows where ``keep`` is true (the others emptied)."""
    nnz = A.nnz_sync()
    off = A.offsets.numpy()[: A.nrow + 1]
    r = np.repeat(np.arange(A.nrow, dtype=np.int32), np.diff(off))
    c = A.columns.numpy()[:nnz]
    v = A.values.numpy()[:nnz].reshape(-1)
    s = keep[r]
    return wsp.bsr_from_triplets(A.nrow, A.ncol, wp.array(r[s], dtype=wp.int32, device=device),
                                 wp.array(c[s], dtype=wp.int32, device=device),
                                 wp.array(v[s], dtype=wp.float64, device=device))


def probe(scene: str, n: int, device: str, reps: int) -> dict:
    sc = load_scene(scene, [f"particles.spacing={1.0 / n!r}", "output.usd=false", "output.hdf5=false"])
    sim = Simulation(sc, device=device, progress=False)
    m = sim.model
    for _ in range(3):
        m.step(sim.dt)
    A, b = m._A, m._b
    lens = np.diff(A.offsets.numpy()[: A.nrow + 1])
    long = lens > max(256, 16 * lens.mean())
    x = wp.array(np.random.default_rng(0).standard_normal(A.ncol), dtype=wp.float64, device=device)
    y = wp.zeros(A.nrow, dtype=wp.float64, device=device)
    out = {"scene": scene, "n_side": n, "rows": A.nrow, "nnz": int(lens.sum()), "longest_row": int(lens.max()),
           "mean_row": float(lens.mean()), "long_rows": int(long.sum())}
    out["mv_default_ms"] = _timed(lambda: wsp.bsr_mv(A, x, y), device, reps)
    out["mv_tiled64_ms"] = _timed(lambda: wsp.bsr_mv(A, x, y, tile_size=64), device, reps)
    if long.any():
        S, L = _rows(A, ~long, device), _rows(A, long, device)
        out["mv_short_rows_ms"] = _timed(lambda: wsp.bsr_mv(S, x, y), device, reps)
        out["mv_long_rows_tiled_ms"] = _timed(lambda: wsp.bsr_mv(L, x, y, tile_size=256), device, reps)
    t0 = time.perf_counter()
    _, info = linear.solve(A, b, None, method=m.solver, preconditioner="diag", tol=m.params.tol, maxiter=5000,
                           check=False, check_every=2)
    out["solve"] = {"method": m.solver, "iterations": info.iterations, "seconds": time.perf_counter() - t0,
                    "ms_per_iteration": 1e3 * (time.perf_counter() - t0) / max(info.iterations, 1),
                    "residual": info.residual}
    print(out, flush=True)
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--sides", type=int, nargs="+", default=[50, 100])
    ap.add_argument("--reps", type=int, default=100)
    args = ap.parse_args()
    init()
    rows = []
    for scene in ("taylor_green_lagrangian", "taylor_green"):
        for n in args.sides:
            try:
                rows.append(probe(scene, n, args.device, args.reps))
            except Exception as e:  # a failure is a result
                rows.append({"scene": scene, "n_side": n, "error": f"{type(e).__name__}: {e}"[:400]})
                print(rows[-1], flush=True)
            write_json("long_rows_" + args.device.replace(":", ""),
                       {"benchmark": "long_rows", "machine": machine(args.device), "rows": rows})


if __name__ == "__main__":
    main()
