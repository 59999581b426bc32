"""Cost growth with N: neighbour-list build, stencil apply and the WCSPH interaction, log-log slope.

Uniform random points in the unit box (3D by default), R = 2.4 x the mean spacing (~58
neighbours in 3D, ~18 in 2D), float32. Per N: ``NeighborList.build()`` (grid, reorder by cell,
query, scan, CSR), one ``apply_scalar`` over the lists with stored weights (synthetic values:
the cost does not depend on them, and it spares a GFDM build at 1e7), one WCSPH interaction
(``csr_fused``, inline EOS: one launch). Medians after a warm-up, synchronised; fast calls are
repeated ``inner`` times per timing. The slope of log t against log N is fitted over every N and
over N >= 1e5 (below that a GPU is launch-bound and t flattens) and N >= 1e6 (below that the
lists of a GPU run fit its L2 cache). The stencil apply is timed on the CSR lists and on their
SELL-32 copy (what ``Operator.apply`` reads on CUDA).

    python benchmarks/bench_scaling.py [--device cpu|cuda:0] [--sizes 1e4 ... 1e7] [--dim 3]

Defaults: CUDA 1e4 .. 1e7, CPU 1e4 .. 1e6. Writes benchmarks/results/scaling_<device>.json/.png.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import warp as wp
from common import RESULTS, machine, pyplot, timed, write_json
from pntwrks_warp.kernels import stencil as KS

from pntwrks_warp.neighbors import NeighborList
from pntwrks_warp.operators.base import SlicedEll
from pntwrks_warp.particles import Domain, ParticleSet
from pntwrks_warp.runtime import cpu_threads, init, launch
from pntwrks_warp.wcsph import WCSPHInteraction

FACTOR = 2.4
PARTS = ("neighbor_build", "stencil_apply", "stencil_apply_sell", "sph_interaction")


def one_size(dim, n, device, cuda):
    sync = lambda: wp.synchronize_device(device)
    rng = np.random.default_rng(0)
    ps = ParticleSet.from_numpy(rng.random((n, dim)), domain=Domain((0.0,) * dim, (1.0,) * dim, (False,) * dim),
                                mass=1000.0 / n, device=device, dtype="float32")
    R = FACTOR * n ** (-1.0 / dim)
    nl = NeighborList(ps, R, build=False)
    repeat = 10 if cuda else (3 if n < 5e5 else 2)
    inner = (20 if n <= 1e6 else 5) if cuda else 1
    row = {"n": n, "dim": dim, "radius": R}
    row["neighbor_build"] = timed(nl.build, repeat=repeat, sync=sync)
    row["nnz"] = nl.nnz
    # memory the lists keep: CSR offsets/indices/counts and the padded buffer reused by rebuilds
    kept = [nl.offsets, nl.indices, nl.counts, nl._padded]
    row["list_bytes"] = int(sum(a.capacity for a in kept if a is not None))
    row["list_bytes_csr"] = int(sum(a.capacity for a in kept[:3]))
    if cuda:
        row["mempool_used_bytes"] = int(wp.get_mempool_used_mem_current(device))
    W = wp.full(nl.nnz, 0.5, dtype=wp.float32, device=device)  # values do not change the memory traffic
    Ws = wp.zeros(n, dtype=wp.float32, device=device)
    f = wp.array(rng.random(n).astype(np.float32), dtype=wp.float32, device=device)
    out = wp.empty_like(f)
    args = [nl.offsets, nl.indices, W, Ws, 1, f, out]
    t = timed(lambda: [launch(KS.apply_scalar, n, args, device) for _ in range(inner)], repeat=repeat, sync=sync)
    row["stencil_apply"] = _per_call(t, inner)
    # the same weights in the SELL-32 layout: what Operator.apply reads on CUDA (layout "auto")
    ell = SlicedEll(nl.offsets, nl.indices)
    vals = ell.values(W)
    t = timed(lambda: [ell.apply(vals, f, out) for _ in range(inner)], repeat=repeat, sync=sync)
    row["stencil_apply_sell"] = {**_per_call(t, inner), "padding": ell.padding}
    v = np.zeros((n, 3), dtype=np.float32)
    v[:, :dim] = rng.normal(size=(n, dim))
    v = wp.array(v, dtype=wp.vec3f, device=device)
    rho = wp.array((1000.0 * (1 + 0.01 * rng.normal(size=n))).astype(np.float32), dtype=wp.float32, device=device)
    sph = WCSPHInteraction(ps, R, neighbors=nl, variant="csr_fused", eos="inline", alpha=0.1)
    t = timed(lambda: [sph.compute(v, rho) for _ in range(inner)], repeat=repeat, sync=sync)
    row["sph_interaction"] = _per_call(t, inner)
    print(f"{dim}D N={n:>9d}: build {row['neighbor_build']['median_s'] * 1e3:9.3f} ms, apply "
          f"{row['stencil_apply']['median_s'] * 1e3:8.3f} ms (SELL-32 {row['stencil_apply_sell']['median_s'] * 1e3:8.3f}), SPH {row['sph_interaction']['median_s'] * 1e3:8.3f} ms "
          f"({nl.nnz / n:.1f} neighbours; lists keep {row['list_bytes'] / n:.0f} B/particle, "
          f"{row['list_bytes_csr'] / n:.0f} of them CSR)", flush=True)
    return row


def _per_call(t, inner):
    return {"median_s": t["median_s"] / inner, "min_s": t["min_s"] / inner, "inner": inner, "timing": t}


def slope(ns, ts, n_min=0):
    ns, ts = np.asarray(ns, float), np.asarray(ts, float)
    keep = ns >= n_min
    if keep.sum() < 2:
        return None
    return float(np.polyfit(np.log(ns[keep]), np.log(ts[keep]), 1)[0])


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--sizes", type=float, nargs="+", default=None)
    ap.add_argument("--dim", type=int, default=3)
    ap.add_argument("--out", default=str(RESULTS))
    args = ap.parse_args()
    init()
    cuda = wp.get_device(args.device).is_cuda
    sizes = args.sizes or ([1e4, 3e4, 1e5, 3e5, 1e6, 3e6, 1e7] if cuda else [1e4, 3e4, 1e5, 3e5, 1e6])
    load0 = os.getloadavg()
    dev = args.device.replace(":", "")
    rows = []
    for n in sizes:  # rows saved as they come: a cut-short run keeps them (slopes come at the end)
        rows.append(one_size(args.dim, int(n), args.device, cuda))
        write_json(f"scaling_{dev}", {"benchmark": "scaling", "machine": machine(args.device), "dtype": "float32",
                                      "dim": args.dim, "radius_factor": FACTOR, "rows": rows, "slopes": {}}, args.out)
    ns = [r["n"] for r in rows]
    # fits over every N, N >= 1e5 (past launch-bound sizes) and N >= 1e6 (past the sizes whose
    # lists fit a GPU's L2 cache, 50 MB on an H100: 1e5 points x 57 neighbours x 8 B)
    fits = lambda ys: {"all": slope(ns, ys), "n_ge_1e5": slope(ns, ys, 1e5), "n_ge_1e6": slope(ns, ys, 1e6)}
    slopes = {p: fits([r[p]["median_s"] for r in rows]) for p in PARTS}
    slopes["list_bytes"] = fits([r["list_bytes"] for r in rows])
    for p, s in slopes.items():
        print(f"slope {p}: all N {s['all']:.3f}" + (f", N >= 1e5 {s['n_ge_1e5']:.3f}" if s["n_ge_1e5"] else "")
              + (f", N >= 1e6 {s['n_ge_1e6']:.3f}" if s["n_ge_1e6"] else ""))
    record = {"benchmark": "scaling", "machine": machine(args.device), "cpu_threads": cpu_threads(),
              "loadavg_start_end": [load0, os.getloadavg()], "dtype": "float32", "dim": args.dim,
              "radius_factor": FACTOR, "rows": rows, "slopes": slopes}
    path = write_json(f"scaling_{dev}", record, args.out)
    plot(record, Path(args.out) / f"scaling_{dev}.png")
    print(f"wrote {path}")


def plot(record, path):
    plt = pyplot()
    if plt is None:  # plots are optional
        return
    rows = record["rows"]
    ns = np.array([r["n"] for r in rows], float)
    fig, ax = plt.subplots(figsize=(6, 4.5))
    for p, mk in zip(PARTS, "osd^"):
        t = np.array([r[p]["median_s"] for r in rows])
        s = record["slopes"][p]
        lab = f"{p.replace('_', ' ')} (slope {s['all']:.2f}" + (f"; N>=1e5 {s['n_ge_1e5']:.2f})" if s["n_ge_1e5"] else ")")
        ax.loglog(ns, t, mk + "-", label=lab)
    ax.loglog(ns, rows[0]["sph_interaction"]["median_s"] * ns / ns[0], "k:", lw=1, label="slope 1")
    ax.set_xlabel("N")
    ax.set_ylabel("time per call [s] (median)")
    ax.set_title(f"{record['dim']}D, float32, {record['machine'].get('device_name', '')}", fontsize=9)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)


if __name__ == "__main__":
    main()
