"""Run time against error for every operator method x {gradient, Laplacian} x N, 2D and 3D.

Test function u = sin(2x) cos(y) (+ sin z in 3D) on jittered points (jitter 0.25 h) with
boundary points in the unit box; errors are max and RMS over points at least 0.2 from the
walls, against the exact derivatives. Timed separately (median of repeats, after a warm-up):
the neighbour list, the weight build, and one apply. Methods whose module is not present are
skipped, so the script grows with the library.

    python benchmarks/bench_operators.py [--device cpu|cuda:0] [--quick]
"""

from __future__ import annotations

import argparse
import importlib
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import RESULTS, machine, pyplot, timed, write_json  # noqa: E402

import warp as wp  # noqa: E402

from pntwrks_warp.geometry import Box, generate  # noqa: E402
from pntwrks_warp.neighbors import NeighborList  # noqa: E402
from pntwrks_warp.particles import ParticleSet  # noqa: E402
from pntwrks_warp.runtime import init  # noqa: E402

# method -> (module, class, constructor options, support radius / h in 2D, 3D)
METHODS = {
    "sph": ("pntwrks_warp.operators.sph", "OperatorSPH", {}, (3.0, 2.6)),
    "gfdm": ("pntwrks_warp.operators.gfdm", "OperatorGFDM", {}, (2.5, 2.2)),
    "mls": ("pntwrks_warp.operators.mls", "OperatorMLS", {"method": "mls", "order": 2}, (3.0, 2.6)),
    "wls": ("pntwrks_warp.operators.mls", "OperatorMLS", {"method": "wls", "order": 2}, (3.0, 2.6)),
    "ls": ("pntwrks_warp.operators.mls", "OperatorMLS", {"method": "ls", "order": 2}, (2.5, 2.2)),
    "rbf": ("pntwrks_warp.operators.rbf", "OperatorRBF", {}, (2.5, 2.2)),
}


def exact(x, dim):
    u = np.sin(2 * x[:, 0]) * np.cos(x[:, 1])
    gx = 2 * np.cos(2 * x[:, 0]) * np.cos(x[:, 1])
    lap = -5 * u
    if dim == 3:
        u = u + np.sin(x[:, 2])
        lap = lap - np.sin(x[:, 2])
    return u, gx, lap


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--dtype", default="float32")
    ap.add_argument("--quick", action="store_true", help="two resolutions per dimension")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--out", default=str(RESULTS))
    args = ap.parse_args()
    init()
    sizes = {2: [1 / 32, 1 / 64, 1 / 128, 1 / 256, 1 / 512], 3: [1 / 10, 1 / 16, 1 / 25, 1 / 40]}
    if args.quick:
        sizes = {2: [1 / 32, 1 / 64], 3: [1 / 10, 1 / 16]}
    available = {}
    for name, (mod, cls, opts, factors) in METHODS.items():
        try:
            available[name] = (getattr(importlib.import_module(mod), cls), opts, factors)
        except (ImportError, AttributeError):
            print(f"skipping {name}: {mod}.{cls} not present")
    sync = lambda: wp.synchronize_device(args.device)  # noqa: E731
    rows = []
    for dim in (2, 3):
        for h in sizes[dim]:
            cloud = generate(Box([0.0] * dim, [1.0] * dim), h, method="jittered", boundary=True, seed=0)
            for name, (cls, opts, factors) in available.items():
                ps = ParticleSet.from_cloud(cloud, dtype=args.dtype, device=args.device)
                radius = factors[dim - 2] * h
                t_nl = timed(lambda: NeighborList(ps, radius), repeat=args.repeat, sync=sync)
                nl = NeighborList(ps, radius)
                x = ps.x.numpy().astype(np.float64)
                u, gx, lap = exact(x, dim)
                f = ps.internal_array(u)  # made from ps.x: the internal order
                inner = np.all((x[:, :dim] > 0.2) & (x[:, :dim] < 0.8), axis=1)
                for kind in ("gradient", "laplacian"):
                    op = cls(nl, kind, **opts)
                    t_build = timed(op.build, repeat=args.repeat, sync=sync)
                    apply = op.gradient if kind == "gradient" else op.laplacian
                    t_apply = timed(lambda: apply(f), repeat=args.repeat, sync=sync)
                    val = apply(f).numpy()
                    err = np.abs((val[:, 0] - gx) if kind == "gradient" else (val - lap))[inner]
                    scale = np.abs(gx if kind == "gradient" else lap)[inner].max()
                    row = {"method": name, "dim": dim, "h": h, "n": ps.n, "kind": kind, "radius": radius,
                           "mean_neighbors": nl.nnz / ps.n, "neighbors_s": t_nl["median_s"],
                           "build_s": t_build["median_s"], "apply_s": t_apply["median_s"],
                           "error_max": float(err.max()), "error_rms": float(np.sqrt(np.mean(err**2))),
                           "rel_error_max": float(err.max() / scale)}
                    rows.append(row)
                    print(f"{dim}D {name:5s} {kind:9s} N={ps.n:7d}: build {row['build_s'] * 1e3:8.2f} ms, "
                          f"apply {row['apply_s'] * 1e3:7.3f} ms, max err {row['error_max']:.2e} "
                          f"(rel {row['rel_error_max']:.1e})", flush=True)
    dev = args.device.replace(":", "")
    rec = {"benchmark": "operators", "machine": machine(args.device), "dtype": args.dtype,
           "points": "jittered lattice (0.25 h) + boundary points, unit box",
           "function": "sin(2x) cos(y) (+ sin z)", "rows": rows}
    write_json(f"operators_{dev}", rec, args.out)
    plot(rec, Path(args.out) / f"operators_{dev}.png")


def plot(rec, path):
    plt = pyplot()
    if plt is None:  # plots are optional
        return
    fig, axes = plt.subplots(2, 2, figsize=(11, 8))
    for ci, kind in enumerate(("gradient", "laplacian")):
        for ri, dim in enumerate((2, 3)):
            ax = axes[ri, ci]
            for m in sorted({r["method"] for r in rec["rows"]}):
                rr = [r for r in rec["rows"] if r["method"] == m and r["dim"] == dim and r["kind"] == kind]
                if rr:
                    ax.loglog([r["build_s"] + r["apply_s"] for r in rr], [r["error_max"] for r in rr], "o-", label=m)
            ax.set_title(f"{kind}, {dim}D")
            ax.set_xlabel("build + apply time [s]")
            ax.set_ylabel("max error (interior)")
            ax.grid(True, which="both", alpha=0.3)
            ax.legend(fontsize=8)
    fig.suptitle(f"work-precision, {rec['machine'].get('device')}, {rec['dtype']}")
    fig.tight_layout()
    fig.savefig(path, dpi=110)


if __name__ == "__main__":
    main()
