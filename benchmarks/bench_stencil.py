"""Stencil application with stored weights: the GFDM Laplacian, bandwidth against a plain copy.

Points: jittered lattice with boundary points in the unit box (``geometry.generate``), GFDM
radius 2.5 h (2D) / 2.2 h (3D) as in bench_operators.py, weights built once in float64 for
the Laplacian only (one column, contiguous). Apply: ``kernels.stencil.apply_scalar`` in the
difference form ``L f_i = sum_k W_k (f_{j_k} - f_i)`` (what ``Operator.laplacian`` launches),
into a preallocated output. float32 runs narrow the same weights (same matrix, same lists).

Byte model per apply (s = bytes per scalar, N rows, nnz stored neighbours; self weights are not
read in the difference form):
    offsets 4 (N + 1) + indices 4 nnz + weights s nnz + output s N + field:
    ideal       field read once per particle:   s N
    per-access  field read once per access:     s N (f_i) + s nnz (f_j)
The ideal figure is what DRAM must deliver if every gathered value hits in cache; per-access
counts every load. Achieved GB/s = bytes / median time; compared with the device-to-device
copy bandwidth measured in the same run (``wp.copy`` of a large array, read + write counted).
Also the same weights in the sliced-ELL layout (``operators.base.SlicedEll``, SELL-32, kernel
``apply_scalar_sell``, up to ``--sell-max`` points; built on the device from the lists): bytes
counted with its stored (padded) entries; the layout build is timed too (``sell.build_s``).
Gradient and Jacobian (``Operator.gradient`` / ``.jacobian``, float32 GFDM gradient weights,
the Jacobian's output allocated per call as in use), CSR against SELL-32, in each size's first row.
On the CPU also scipy.sparse CSR matvec of the same matrix (diagonal -sum_k W_k added,
``nnz + N`` entries; one thread), with the same byte model.

    python benchmarks/bench_stencil.py [--device cpu|cuda:0] [--sizes 1e6 4e6] [--dims 2 3]
        [--dtypes float32 float64]

Writes benchmarks/results/stencil_<device>.json and .png.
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

from pntwrks_warp.geometry import Box, generate
from pntwrks_warp.neighbors import NeighborList
from pntwrks_warp.operators.base import SlicedEll
from pntwrks_warp.operators.gfdm import OperatorGFDM
from pntwrks_warp.particles import ParticleSet
from pntwrks_warp.runtime import cpu_threads, init, launch

FACTORS = {2: 2.5, 3: 2.2}


def copy_bandwidth(device, nbytes, repeat, inner):
    a = wp.zeros(nbytes // 4, dtype=wp.float32, device=device)
    b = wp.empty_like(a)
    t = timed(lambda: [wp.copy(b, a) for _ in range(inner)], repeat=repeat,
              sync=lambda: wp.synchronize_device(device))
    s = t["median_s"] / inner
    return {"bytes": 2 * a.size * 4, "s": s, "GB_per_s": 2 * a.size * 4 / s / 1e9, "timing": t}


def time_apply(n, args, device, repeat, inner):
    """``args`` of apply_scalar after ``start`` (difference form)."""
    return timed(lambda: [launch(KS.apply_scalar, n, args, device) for _ in range(inner)], repeat=repeat,
                 sync=lambda: wp.synchronize_device(device))


def byte_model(n, nnz, size):
    common = 4 * (n + 1) + 4 * nnz + size * nnz + size * n
    return {"ideal": common + size * n, "per_access": common + size * n + size * nnz}


def run_case(dim, n_target, dtypes, device, repeat, inner, copy_bw, scipy_on, sell_max=2e7):
    h = n_target ** (-1.0 / dim)
    cloud = generate(Box([0.0] * dim, [1.0] * dim), h, method="jittered", boundary=True, seed=0)
    ps = ParticleSet.from_cloud(cloud, dtype="float64", device=device)
    nl = NeighborList(ps, FACTORS[dim] * h)
    op = OperatorGFDM(nl, needs=("laplacian",))
    n, nnz = ps.n, nl.nnz
    x = ps.x.numpy()
    f64 = np.sin(2 * x[:, 0]) * np.cos(x[:, 1]) + (np.sin(x[:, 2]) if dim == 3 else 0.0)
    w64 = op.W.numpy()[:, 0]
    print(f"{dim}D N={n}: {nnz / n:.1f} neighbours", flush=True)
    rows = []
    for dtype in dtypes:
        npf = np.float64 if dtype == "float64" else np.float32
        wt = wp.float64 if dtype == "float64" else wp.float32
        size = np.dtype(npf).itemsize
        W = wp.array(w64.astype(npf), dtype=wt, device=device)
        Ws = wp.zeros(n, dtype=wt, device=device)  # not read in the difference form
        f = wp.array(f64.astype(npf), dtype=wt, device=device)
        out = wp.empty(n, dtype=wt, device=device)
        t = time_apply(n, [nl.offsets, nl.indices, W, Ws, 1, f, out], device, repeat, inner)
        s = t["median_s"] / inner
        model = byte_model(n, nnz, size)
        row = {"dim": dim, "n": n, "nnz": nnz, "mean_neighbors": nnz / n, "dtype": dtype, "apply_s": s,
               "timing": t, "inner": inner, "bytes": model,
               "GB_per_s": {k: v / s / 1e9 for k, v in model.items()},
               "fraction_of_copy": {k: v / s / 1e9 / copy_bw["GB_per_s"] for k, v in model.items()}}
        msg = (f"  {dtype}: apply {s * 1e3:8.3f} ms, {row['GB_per_s']['ideal']:7.1f} GB/s ideal "
               f"({row['fraction_of_copy']['ideal'] * 100:.0f} % of copy), {row['GB_per_s']['per_access']:7.1f} "
               f"GB/s per-access ({row['fraction_of_copy']['per_access'] * 100:.0f} %)")
        if n > sell_max:
            print(msg, flush=True)
            rows.append(row)
            continue
        tb = timed(lambda: SlicedEll(nl.offsets, nl.indices).values(W), repeat=3,
                   sync=lambda: wp.synchronize_device(device))
        ell = SlicedEll(nl.offsets, nl.indices)
        vals = ell.values(W)
        out_ell = wp.empty_like(out)
        te = timed(lambda: [ell.apply(vals, f, out_ell) for _ in range(inner)], repeat=repeat,
                   sync=lambda: wp.synchronize_device(device))
        se = te["median_s"] / inner
        me = {k: v - (4 + size) * nnz + (4 + size) * ell.stored - 4 * (n + 1) + 4 * (ell.slice_ptr.shape[0])
              for k, v in byte_model(n, nnz, size).items()}
        row["sell"] = {"apply_s": se, "timing": te, "build_s": tb["median_s"], "stored": ell.stored, "padding": ell.padding, "bytes": me,
                       "GB_per_s": {k: v / se / 1e9 for k, v in me.items()},
                       "GB_per_s_useful": {k: v / se / 1e9 for k, v in model.items()},
                       "fraction_of_copy": {k: v / se / 1e9 / copy_bw["GB_per_s"] for k, v in me.items()},
                       "max_abs_diff_to_csr": float(np.abs(out_ell.numpy() - out.numpy()).max())}
        msg += (f" | SELL-32 (padding x{ell.padding:.2f}) {se * 1e3:8.3f} ms, "
                f"{row['sell']['fraction_of_copy']['ideal'] * 100:.0f} % of copy")
        if wp.get_device(device).is_cuda:
            # the same applies replayed as one graph: no host time between kernels, so a gap
            # between this and the row above is launch cost, not the kernel's
            with wp.ScopedCapture(device=device) as cap:
                for _ in range(inner):
                    ell.apply(vals, f, out_ell)
            tg = timed(lambda: wp.capture_launch(cap.graph), repeat=repeat, sync=lambda: wp.synchronize_device(device))
            sg = tg["median_s"] / inner
            row["sell"]["graph"] = {"apply_s": sg, "timing": tg,
                                    "fraction_of_copy": {k: v / sg / 1e9 / copy_bw["GB_per_s"] for k, v in me.items()}}
            msg += f" (as a graph {sg * 1e3:.3f} ms, {row['sell']['graph']['fraction_of_copy']['ideal'] * 100:.0f} %)"
        if scipy_on:
            row["scipy"] = bench_scipy(nl, w64, f64, npf, out.numpy(), repeat)
            msg += (f" | scipy CSR {row['scipy']['s'] * 1e3:8.3f} ms, {row['scipy']['GB_per_s']['ideal']:6.1f} GB/s "
                    f"ideal, ours x{row['scipy']['s'] / s:.2f}")
        print(msg, flush=True)
        rows.append(row)
    if rows and n <= sell_max:
        rows[0]["gradient"] = gradient_case(nl, f64, device, repeat, inner)
    return rows


def gradient_case(nl, f64, device, repeat, inner):
    """``Operator.gradient`` and ``.jacobian`` (float32, GFDM gradient weights) through the CSR
    lists and the SELL-32 copy (``Operator.rows``): ms per apply and the largest difference."""
    ps = ParticleSet.from_numpy(nl.particles.x.numpy()[:, :nl.particles.dim], dtype="float32", device=device)
    op = OperatorGFDM(NeighborList(ps, nl.radius, reorder=False), needs=("gradient",))
    f = ps.internal_array(f64.astype(np.float32))  # reorder=False: the internal order stays the given one
    v = ps.internal_array(np.stack([f64, 2 * f64, -f64], axis=1))
    g, J = wp.empty(ps.n, dtype=wp.vec3f, device=device), None
    res, ref = {}, {}
    for layout in ("csr", "sell"):
        op.layout = layout
        op.gradient(f, out=g)  # warm-up (setting the layout made the SELL copy)
        tg = timed(lambda: [op.gradient(f, out=g) for _ in range(inner)], repeat=repeat,
                   sync=lambda: wp.synchronize_device(device))
        tj = timed(lambda: [op.jacobian(v) for _ in range(inner)], repeat=repeat,
                   sync=lambda: wp.synchronize_device(device))
        J = op.jacobian(v)
        ref.setdefault("g", g.numpy().copy())
        ref.setdefault("J", J.numpy())
        res[layout] = {"gradient_s": tg["median_s"] / inner, "jacobian_s": tj["median_s"] / inner,
                       "max_abs_diff_to_csr": max(float(np.abs(g.numpy() - ref["g"]).max()),
                                                  float(np.abs(J.numpy() - ref["J"]).max()))}
    # what the operator keeps (float32 weights, SELL copy and its indices, build positions)
    res["operator_bytes_per_point"] = op.nbytes / ps.n
    print(f"  float32 gradient CSR {res['csr']['gradient_s'] * 1e3:.3f} / SELL {res['sell']['gradient_s'] * 1e3:.3f} ms,"
          f" Jacobian CSR {res['csr']['jacobian_s'] * 1e3:.3f} / SELL {res['sell']['jacobian_s'] * 1e3:.3f} ms "
          f"(max diff {res['sell']['max_abs_diff_to_csr']:.1e}; operator keeps {op.nbytes / ps.n:.0f} B/point)", flush=True)
    return res


def bench_scipy(nl, w64, f64, npf, ours, repeat):
    import scipy.sparse as sp

    off, idx = nl.to_numpy(original=False)
    n = off.size - 1
    rows = np.repeat(np.arange(n), np.diff(off))
    diag = -np.bincount(rows, w64, minlength=n)
    A = sp.csr_matrix((np.concatenate([w64, diag]).astype(npf),
                       (np.concatenate([rows, np.arange(n)]), np.concatenate([idx, np.arange(n)]))), shape=(n, n))
    A.sum_duplicates()
    A.indices = A.indices.astype(np.int32)
    A.indptr = A.indptr.astype(np.int32)
    f = f64.astype(npf)
    t = timed(lambda: A @ f, repeat=repeat, warmup=1)
    y = A @ f
    size = np.dtype(npf).itemsize
    model = byte_model(n, A.nnz, size)
    return {"s": t["median_s"], "timing": t, "nnz": int(A.nnz), "bytes": model,
            "GB_per_s": {k: v / t["median_s"] / 1e9 for k, v in model.items()},
            "max_rel_diff": float(np.max(np.abs(y - ours)) / np.max(np.abs(y)))}


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--sizes", type=float, nargs="+", default=None, help="default 1e6 4e6 (CUDA), 1e6 (CPU)")
    ap.add_argument("--dims", type=int, nargs="+", default=[2, 3])
    ap.add_argument("--dtypes", nargs="+", default=["float32", "float64"])
    ap.add_argument("--repeat", type=int, default=None)
    ap.add_argument("--inner", type=int, default=None, help="applies per timing (default 20 CUDA, 2 CPU)")
    ap.add_argument("--no-scipy", action="store_true")
    ap.add_argument("--sell-max", type=float, default=2e7, help="time the SELL-32 layout up to this many points")
    ap.add_argument("--out", default=str(RESULTS))
    args = ap.parse_args()
    init()
    load0 = os.getloadavg()
    cuda = wp.get_device(args.device).is_cuda
    sizes = args.sizes or ([1e6, 4e6] if cuda else [1e6])
    repeat = args.repeat or (10 if cuda else 3)
    inner = args.inner or (20 if cuda else 2)
    copy_bw = copy_bandwidth(args.device, (1 << 30) if cuda else (1 << 28), repeat, 10 if cuda else 2)
    print(f"wp.copy of {copy_bw['bytes'] / 2 / 2**20:.0f} MiB: {copy_bw['GB_per_s']:.1f} GB/s (read + write)", flush=True)
    dev = args.device.replace(":", "")
    record = {"benchmark": "stencil", "machine": machine(args.device), "cpu_threads": cpu_threads(),
              "operator": "GFDM Laplacian (order 2, quartic weight), difference form",
              "radius_factors": FACTORS, "copy": copy_bw, "target_fraction_of_copy": 0.7, "rows": []}
    for dim in args.dims:
        for n in sizes:
            record["rows"] += run_case(dim, n, args.dtypes, args.device, repeat, inner, copy_bw,
                                       scipy_on=not cuda and not args.no_scipy, sell_max=args.sell_max)
            record["loadavg_start_end"] = [load0, os.getloadavg()]
            path = write_json(f"stencil_{dev}", record, args.out)  # after each case: a cut-short run keeps it
    plot(record, Path(args.out) / f"stencil_{dev}.png")
    print(f"wrote {path}")


def plot(record, path):
    plt = pyplot()
    if plt is None:  # plots are optional
        return
    rows = record["rows"]
    labels = [f"{r['dim']}D {r['n']:.1e}\n{r['dtype']}" for r in rows]
    xs = np.arange(len(rows))
    fig, ax = plt.subplots(figsize=(max(6, 1.3 * len(rows)), 4))
    ax.bar(xs - 0.2, [r["GB_per_s"]["ideal"] for r in rows], 0.4, label="ours, ideal bytes")
    ax.bar(xs + 0.2, [r["GB_per_s"]["per_access"] for r in rows], 0.4, label="ours, per-access bytes")
    if rows and "scipy" in rows[0]:
        ax.plot(xs, [r["scipy"]["GB_per_s"]["ideal"] for r in rows], "ks", label="scipy CSR, ideal bytes")
    bw = record["copy"]["GB_per_s"]
    ax.axhline(bw, color="k", ls="--", lw=1, label=f"wp.copy {bw:.0f} GB/s")
    ax.axhline(0.7 * bw, color="r", ls=":", lw=1, label="70 % of copy")
    ax.set_xticks(xs)
    ax.set_xticklabels(labels, fontsize=7)
    ax.set_ylabel("GB/s")
    ax.set_title(f"GFDM Laplacian apply, {record['machine'].get('device_name', '')}", fontsize=9)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)


if __name__ == "__main__":
    main()
