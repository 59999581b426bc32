"""Curvature error of a circle (2D, kappa = 1/R) and a sphere (3D, kappa = 2/R) from the
particles' phases against the resolution R/h, with the normals' angle error, the CSF's Laplace
jump (against sigma (dim - 1)/R) and the time of one evaluation (colour, smoothing, gradient,
normals, band, curvature, CSF; operators built outside the timing).

Point sets and measures: ``tests/interface_cases.py`` (lattice off the centre, or jittered by
+-0.25 h). Series: method ``gfdm`` (first-order GFDM gradient weights, B^-1 G corrected band
divergence), ``sph`` (renormalised SPH gradient, same divergence), ``adami`` (Adami, Hu & Adams
2010: pair colour gradient, reproducing divergence); support 3 h and 4 h fixed, and for gfdm a
support growing as 4 h sqrt(R/h / 8) (3D: up to 5 h), and gfdm at 4 h with 4 passes of the
curvature averaging (``smooth_curvature``). Slopes: -d log(error) / d log(R/h) over the
series (positive: the error falls under refinement). Also: the band divergence alone (exact
normals), and the Laplace jump from a pressure Poisson solve lap p = div F.

    PYTHONPATH=$PWD python3 benchmarks/bench_interface.py [--device cpu] [--quick]
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(HERE.parent / "tests"))
from common import RESULTS, machine, write_json  # noqa: E402

import warp as wp  # noqa: E402
from interface_cases import curvature_errors, droplet, laplace_jump, normal_errors, poisson_jump  # noqa: E402

from pntwrks_warp.errors import ConvergenceError  # noqa: E402
from pntwrks_warp.runtime import init  # noqa: E402


def one(dim, r_h, jitter, method, support, smooth, device, dtype, smooth_curvature=0):
    geo, x, h = droplet(dim, r_h, jitter=jitter, support=support, method=method, smooth=smooth, device=device,
                        dtype=dtype, smooth_curvature=smooth_curvature)
    out = geo.compute(sigma=1.0)
    wp.synchronize_device(device)
    t0 = time.perf_counter()
    for _ in range(3):
        geo._compute()
        geo._csf(1.0)
    wp.synchronize_device(device)
    wall = (time.perf_counter() - t0) / 3
    jump, spread = laplace_jump(out["force"], x, h, dim)
    return {"dim": dim, "R_over_h": r_h, "jitter": jitter, "method": method, "support_h": support, "smooth": smooth,
            "smooth_curvature": smooth_curvature,
            "particles": len(x), "neighbors_per_particle": geo.neighbors.nnz / len(x) if hasattr(geo.neighbors, "nnz")
            else None, "curvature": curvature_errors(out, x, h, dim), "normals": normal_errors(out, x, h),
            "laplace_jump_rel": jump / (dim - 1) - 1.0, "laplace_jump_direction_spread": spread,
            "evaluate_s": wall}


def exact_normals(dim, r_h, jitter, support, device, dtype):
    """The band divergence alone: curvature from the exact normals -x/|x| on the band (its error
    against (dim - 1)/R is the operator's and the band's, O(h/R) at a fixed support/h)."""
    geo, x, h = droplet(dim, r_h, jitter=jitter, support=support, device=device, dtype=dtype)
    geo._compute()
    p = geo.particles
    xi = p.x.numpy().astype(np.float64)
    n = -xi / np.linalg.norm(xi, axis=1, keepdims=True) * geo.valid.numpy()[:, None]
    geo.n.assign(wp.array(n, dtype=p.x.dtype, device=p.device))
    geo._curvature()
    geo.check()
    sel = (geo.band.numpy() > 0) & (geo.valid.numpy() > 0)
    e = geo.kappa.numpy()[sel] / (dim - 1) - 1.0
    return {"dim": dim, "R_over_h": r_h, "jitter": jitter, "support_h": support,
            "curvature": {"max": float(np.abs(e).max()), "rms": float(np.sqrt(np.mean(e**2)))}}


def slope(rows, key, group="curvature"):
    r = np.array([row["R_over_h"] for row in rows], float)
    e = np.array([abs(row[group][key]) for row in rows], float)
    return float(-np.polyfit(np.log(r), np.log(e), 1)[0]) if len(r) > 1 else None


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--dtype", default="float64")
    ap.add_argument("--quick", action="store_true", help="two resolutions per series")
    ap.add_argument("--out", default=str(RESULTS))
    args = ap.parse_args()
    init()
    res = {2: [8, 16, 32, 64], 3: [6, 8, 12, 16]}
    if args.quick:
        res = {2: [8, 16], 3: [6, 8]}
    series = []
    for dim in (2, 3):
        for jitter in (0.0, 0.25):
            for method in ("gfdm", "sph", "adami"):
                for support in (3.0, 4.0):
                    series.append((dim, jitter, method, support, [(r, support) for r in res[dim]], 0))
            series.append((dim, jitter, "gfdm", 4.0, [(r, 4.0) for r in res[dim]], 4))
            series.append((dim, jitter, "gfdm", "growing", [(r, 4.0 * math.sqrt(r / 8.0)) for r in res[dim]
                                                             if dim == 2 or 4.0 * math.sqrt(r / 8.0) <= 5.0], 0))
    record = {"benchmark": "interface curvature of a circle / sphere from phases",
              "reference": "kappa = (dim - 1)/R; normal -x/|x|; Young-Laplace jump sigma (dim - 1)/R",
              "machine": machine(args.device), "dtype": args.dtype, "smooth_passes": 1, "series": []}
    for dim, jitter, method, support, points, passes in series:
        rows = []
        for r_h, sup in points:
            row = one(dim, r_h, jitter, method, sup, 1, args.device, args.dtype, passes)
            rows.append(row)
            c = row["curvature"]
            print(f"{dim}D {'jittered' if jitter else 'lattice '} {method:5s}{'+kappa x%d' % passes if passes else ''} "
                  f"support {sup:5.2f} h R/h {r_h:3d}: "
                  f"kappa err band max {c['max']:.3f} rms {c['rms']:.3f} | near max {c['near_max']:.3f} "
                  f"rms {c['near_rms']:.3f} | weighted mean {c['weighted_mean_rel']:+.4f} | normal near mean "
                  f"{row['normals']['near_mean_deg']:.2f} deg | Laplace {row['laplace_jump_rel']:+.4f} | "
                  f"{row['evaluate_s'] * 1e3:.1f} ms", flush=True)
        record["series"].append({"dim": dim, "jitter": jitter, "method": method, "support_h": support,
                                 "smooth_curvature": passes, "rows": rows,
                                 "slope_rms": slope(rows, "rms"), "slope_max": slope(rows, "max"),
                                 "slope_near_rms": slope(rows, "near_rms")})
        s = record["series"][-1]
        print(f"   slopes (positive = converging): rms {s['slope_rms']:+.2f} max {s['slope_max']:+.2f} "
              f"near rms {s['slope_near_rms']:+.2f}", flush=True)
    dev = "cpu" if args.device == "cpu" else "cuda"
    write_json(f"interface_{dev}", record, Path(args.out))  # kept if a later part fails
    record["exact_normals"] = []
    for dim in (2, 3):
        for jitter in (0.0, 0.25):
            rows = [exact_normals(dim, r, jitter, 4.0, args.device, args.dtype) for r in res[dim]]
            record["exact_normals"].append({"dim": dim, "jitter": jitter, "support_h": 4.0, "rows": rows,
                                            "slope_rms": slope(rows, "rms"), "slope_max": slope(rows, "max")})
            print(f"exact normals {dim}D jitter {jitter}: rms " + ", ".join(f"{r['curvature']['rms']:.4f}" for r in rows)
                  + f" slope {record['exact_normals'][-1]['slope_rms']:+.2f}", flush=True)
    record["poisson_jump"] = []
    pres = {2: [8, 16, 32, 64], 3: [6, 8, 12]} if not args.quick else {2: [8, 16], 3: [6]}
    for dim, jitter, passes in [(d, j, k) for d in (2, 3) for j in (0.0, 0.25) for k in (0, 4)]:
        rows = []
        for r_h in pres[dim]:
            t0 = time.perf_counter()
            try:
                jump, spread, info = poisson_jump(dim, r_h, jitter=jitter, support=4.0 if dim == 2 else 3.0,
                                                  smooth_curvature=passes)
            except ConvergenceError as e:  # recorded, not fatal
                rows.append({"R_over_h": r_h, "error": str(e)})
                print(f"Poisson jump {dim}D jitter {jitter} kappa passes {passes} R/h {r_h}: {e}", flush=True)
                continue
            rows.append({"R_over_h": r_h, "jump_rel": jump / (dim - 1) - 1.0, "inside_rms_rel": spread,
                         "iterations": getattr(info, "iterations", None), "wall_s": time.perf_counter() - t0})
            print(f"Poisson jump {dim}D jitter {jitter} kappa passes {passes} R/h {r_h}: p_in - p_out = sigma kappa x "
                  f"{1 + rows[-1]['jump_rel']:.4f}, p inside rms {spread:.4f}", flush=True)
        record["poisson_jump"].append({"dim": dim, "jitter": jitter, "support_h": 4.0 if dim == 2 else 3.0,
                                       "smooth_curvature": passes, "rows": rows})
    path = write_json(f"interface_{dev}", record, Path(args.out))
    print("wrote", path)


if __name__ == "__main__":
    main()
