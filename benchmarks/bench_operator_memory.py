"""Bytes an operator keeps per point (``Operator.nbytes``): weights, the SELL-32 copy with its
indices, the build positions; beside the neighbour lists' CSR arrays. Per operator: with the
CSR layout and with the SELL-32 one (CUDA's default; the operator then keeps the SELL copy
only).

Jittered lattice in the unit box with boundary points, r = 2.5 h; GFDM and SPH by default (MLS
keeps what GFDM keeps, RBF what SPH keeps) with gradient + Laplacian (+ Hessian where the
method has one), float32 and float64 scenes. Memory is exact
(array sizes), so one small size says it: B/point scales with the neighbour count, not N.

    python benchmarks/bench_operator_memory.py [--device cpu|cuda:0] [--h 0.0333] [--dims 3 2]

Writes benchmarks/results/operator_memory_<device>.json.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import RESULTS, machine, write_json

from pntwrks_warp.geometry import Box, generate
from pntwrks_warp.neighbors import NeighborList
from pntwrks_warp.operators import OperatorGFDM, OperatorMLS, OperatorRBF, OperatorSPH
from pntwrks_warp.particles import ParticleSet
from pntwrks_warp.runtime import init

METHODS = {"gfdm": (OperatorGFDM, ("gradient", "laplacian", "hessian")),
           "mls": (OperatorMLS, ("gradient", "laplacian", "hessian")),
           "rbf": (OperatorRBF, ("gradient", "laplacian")),
           "sph": (OperatorSPH, ("gradient", "laplacian"))}


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--h", type=float, default=1 / 30)
    ap.add_argument("--dims", type=int, nargs="+", default=[3, 2])
    ap.add_argument("--methods", nargs="+", default=["gfdm", "sph"], choices=list(METHODS))
    ap.add_argument("--out", default=str(RESULTS))
    args = ap.parse_args()
    init()
    rows = []
    for dim in args.dims:
        h = args.h if dim == 3 else args.h / 4
        cloud = generate(Box([0.0] * dim, [1.0] * dim), h, method="jittered", boundary=True, seed=0)
        for dtype in ("float32", "float64"):
            ps = ParticleSet.from_cloud(cloud, dtype=dtype, device=args.device)
            nl = NeighborList(ps, 2.5 * h)
            lists = sum(a.capacity for a in (nl.offsets, nl.indices, nl.counts))
            for name in args.methods:
                cls, needs = METHODS[name]
                op = cls(nl, needs)
                op.layout = "csr"
                csr = op.nbytes
                op.layout = "sell"  # the weights move into the SELL copy
                row = {"dim": dim, "n": ps.n, "dtype": dtype, "method": name, "needs": list(needs),
                       "columns": len(op.components), "mean_neighbors": nl.nnz / ps.n,
                       "lists_B_per_point": lists / ps.n, "operator_csr_B_per_point": csr / ps.n,
                       "operator_sell_B_per_point": op.nbytes / ps.n, "sell_padding": op._sell.padding}
                rows.append(row)
                print(f"{dim}D N={ps.n} {dtype} {name} ({row['columns']} columns, {row['mean_neighbors']:.1f} "
                      f"neighbours): operator {row['operator_csr_B_per_point']:.0f} B/point CSR, "
                      f"{row['operator_sell_B_per_point']:.0f} SELL layout; lists {row['lists_B_per_point']:.0f}",
                      flush=True)
    dev = args.device.replace(":", "")
    path = write_json(f"operator_memory_{dev}", {"benchmark": "operator_memory", "machine": machine(args.device),
                                                 "radius_factor": 2.5, "rows": rows}, args.out)
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
