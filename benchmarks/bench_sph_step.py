"""WCSPH fluid-fluid interaction (continuity + momentum, Tait EOS, Monaghan viscosity): every variant.

Points: uniform random in the unit box, support radius R = 2.4 x the mean spacing N^(-1/dim)
(~58 neighbours in 3D, ~18 in 2D), sorted by hash cell (``NeighborList`` reorders at build).
Cubic spline, rho0 = 1000, c0 = 10, alpha = 0.1, random velocities, density rho0 (1 +- 1 %).
Variants (pntwrks_warp.wcsph): stored CSR lists or on-the-fly hash-grid queries, continuity and
momentum fused in one pass or split in two, pressure stored (an EOS launch) or evaluated inline;
on CUDA also the fused CSR step captured in a CUDA graph. Grid variants are timed without and
with the hash-grid build their step needs. Times exclude compilation (a warm-up call first),
are bracketed by ``wp.synchronize_device`` and are medians of ``--repeat`` timings of
``--inner`` back-to-back calls. pairs/s = directed pairs within R (CSR entries) / time.
On the CPU also NumPy vectorised over the same CSR lists (what a CPU user would write).

    python benchmarks/bench_sph_step.py [--device cpu|cuda:0] [--sizes 1e6] [--sizes-2d 4e6]
        [--dtypes float32 float64]

Defaults: CUDA 3D 1e6 and 2D 4e6; CPU 3D 1e5 and 2D 4e5. Writes benchmarks/results/sph_step_<device>.json/.png.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import warp as wp
from common import RESULTS, machine, timed, write_json

from pntwrks_warp.neighbors import NeighborList
from pntwrks_warp.particles import Domain, ParticleSet
from pntwrks_warp.runtime import cpu_threads, init
from pntwrks_warp.wcsph import VARIANTS, WCSPHInteraction

FACTOR = 2.4
RHO0, C0, ALPHA = 1000.0, 10.0, 0.1


def make_case(dim, n, dtype, device, seed=0):
    rng = np.random.default_rng(seed)
    pts = rng.random((n, dim))
    R = FACTOR * n ** (-1.0 / dim)
    ps = ParticleSet.from_numpy(pts, domain=Domain((0.0,) * dim, (1.0,) * dim, (False,) * dim), mass=RHO0 / n,
                                device=device, dtype=dtype)
    sync = lambda: wp.synchronize_device(device)
    nl = NeighborList(ps, R, build=False)
    build = timed(nl.build, repeat=3, sync=sync)  # the first build (warm-up) compiles and sizes the buffer
    npf = np.float64 if dtype == "float64" else np.float32
    v = np.zeros((n, 3), dtype=npf)
    v[:, :dim] = rng.normal(scale=0.1 * C0, size=(n, dim))
    rho = (RHO0 * (1.0 + 0.01 * rng.normal(size=n))).astype(npf)
    g = np.zeros(dim)
    g[-1] = -9.81
    state = (wp.array(v, dtype=ps.x.dtype, device=device), wp.array(rho, dtype=ps.dtype, device=device))
    return ps, nl, R, g, state, build


def bench_variant(ps, nl, R, g, state, variant, eos, device, repeat, inner, fast_math=False):
    sph = WCSPHInteraction(ps, R, neighbors=nl, variant=variant, eos=eos, rho0=RHO0, c0=C0, alpha=ALPHA, gravity=g,
                           fast_math=fast_math)
    sync = lambda: wp.synchronize_device(device)

    def run(rebuild):
        for _ in range(inner):
            sph.compute(*state, rebuild_grid=rebuild)

    rows = []
    t = timed(lambda: run(True), repeat=repeat, sync=sync)
    rows.append(("", t))
    if variant.startswith("grid"):
        rows.insert(0, ("query only", timed(lambda: run(False), repeat=repeat, sync=sync)))
    if variant.startswith("csr") and wp.get_device(device).is_cuda:
        with wp.ScopedCapture(device=device) as cap:
            sph.compute(*state)
        rows.append(("graph", timed(lambda: [wp.capture_launch(cap.graph) for _ in range(inner)],
                                    repeat=repeat, sync=sync)))
    out = sph.compute(*state)
    sync()
    return sph, rows, (out[0].numpy().astype(np.float64), out[1].numpy().astype(np.float64))


def numpy_csr(ps, nl, R, g, state):
    """The same rates in vectorised NumPy over the CSR lists (float64)."""
    dim = ps.dim
    off, idx = nl.to_numpy(original=False)
    x = ps.x.numpy().astype(np.float64)
    v = state[0].numpy().astype(np.float64)
    rho = state[1].numpy().astype(np.float64)
    m = ps.mass.numpy().astype(np.float64)
    n = x.shape[0]
    i = np.repeat(np.arange(n), np.diff(off))
    j = idx
    x_ij, v_ij = x[i] - x[j], v[i] - v[j]
    r2 = np.einsum("ka,ka->k", x_ij, x_ij)
    r = np.sqrt(r2)
    h = 0.5 * R
    q = r / h
    sigma = {2: 10.0 / (7.0 * np.pi * h * h), 3: 1.0 / (np.pi * h**3)}[dim]
    dwdr = sigma / h * np.where(q < 1, -3 * q + 2.25 * q * q, np.where(q < 2, -0.75 * (2 - q) ** 2, 0.0))
    gw = x_ij * (dwdr / r)[:, None]
    B = C0**2 * RHO0 / 7.0
    p = B * ((rho / RHO0) ** 7 - 1.0)
    vx = np.minimum(np.einsum("ka,ka->k", v_ij, x_ij), 0.0)
    visc = -ALPHA * C0 * h * vx / ((r2 + 0.01 * h * h) * 0.5 * (rho[i] + rho[j]))
    drho = np.bincount(i, m[j] * np.einsum("ka,ka->k", v_ij, gw), minlength=n)
    coef = m[j] * (p[i] / rho[i] ** 2 + p[j] / rho[j] ** 2 + visc)
    gg = np.zeros(3)
    gg[:dim] = g
    dv = np.stack([-np.bincount(i, coef * gw[:, a], minlength=n) for a in range(3)], axis=1) + gg
    return drho, dv


def rel_diff(a, b):
    return float(np.max(np.abs(a - b)) / max(np.max(np.abs(b)), 1e-300))


def run_case(dim, n, dtype, args, repeat, inner, cuda):
    ps, nl, R, g, state, build = make_case(dim, n, dtype, args.device)
    nnz = nl.nnz
    case = {"dim": dim, "n": n, "dtype": dtype, "radius": R, "nnz": nnz, "mean_neighbors": nnz / n,
            "neighbor_build": build, "variants": []}
    print(f"{dim}D N={n} {dtype}: {nnz / n:.1f} neighbours, list build "
          f"{build['median_s'] * 1e3:.2f} ms", flush=True)
    base = None
    runs = [(variant, eos, False) for variant in args.variants for eos in ("stored", "inline")]
    if cuda and dtype == "float32":  # fast math changes CUDA float32 code only
        runs += [(variant, "inline", True) for variant in ("csr_fused", "csr_packed") if variant in args.variants]
    for variant, eos, fm in runs:
        sph, timings, out = bench_variant(ps, nl, R, g, state, variant, eos, args.device, repeat, inner, fm)
        base = base or out
        for mode, t in timings:
            s = t["median_s"] / inner
            name = f"{variant}/{eos}" + (" fast-math" if fm else "") + (f" ({mode})" if mode else "")
            case["variants"].append({
                "name": name, "variant": variant, "eos": eos, "fast_math": fm, "mode": mode or "step",
                "launches": sph.launches, "ms": s * 1e3, "pairs_per_s": nnz / s,
                "particles_per_s": n / s, "timing": t, "inner": inner,
                "max_rel_diff_drho": rel_diff(out[0], base[0]),
                "max_rel_diff_dv": rel_diff(out[1], base[1])})
            print(f"  {name:34s} {s * 1e3:9.3f} ms  {nnz / s:9.3g} pairs/s  "
                  f"({sph.launches} launches)", flush=True)
    if not cuda and not args.no_numpy:
        t = timed(lambda: numpy_csr(ps, nl, R, g, state), repeat=1, warmup=0)
        ref = numpy_csr(ps, nl, R, g, state)
        case["numpy_csr"] = {"ms": t["median_s"] * 1e3, "pairs_per_s": nnz / t["median_s"], "timing": t,
                             "max_rel_diff_drho": rel_diff(base[0], ref[0]),
                             "max_rel_diff_dv": rel_diff(base[1], ref[1])}
        print(f"  {'NumPy over CSR (float64)':34s} {t['median_s'] * 1e3:9.1f} ms  "
              f"{nnz / t['median_s']:9.3g} pairs/s; max rel diff drho "
              f"{case['numpy_csr']['max_rel_diff_drho']:.1e}, dv {case['numpy_csr']['max_rel_diff_dv']:.1e}",
              flush=True)
    best = min(case["variants"], key=lambda r: r["ms"])
    case["best"] = {"name": best["name"], "ms": best["ms"], "pairs_per_s": best["pairs_per_s"]}
    return case


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--sizes", type=float, nargs="*", default=None, help="3D sizes (default 1e6 CUDA, 1e5 CPU)")
    ap.add_argument("--sizes-2d", type=float, nargs="*", default=None, help="2D sizes (default 4e6 CUDA, 4e5 CPU)")
    ap.add_argument("--dtypes", nargs="+", default=["float32", "float64"])
    ap.add_argument("--variants", nargs="+", default=list(VARIANTS))
    ap.add_argument("--repeat", type=int, default=None)
    ap.add_argument("--inner", type=int, default=None, help="calls per timing (default 10 CUDA, 1 CPU)")
    ap.add_argument("--no-numpy", action="store_true")
    ap.add_argument("--out", default=str(RESULTS))
    args = ap.parse_args()
    init()
    load0 = os.getloadavg()
    cuda = wp.get_device(args.device).is_cuda
    sizes3 = args.sizes if args.sizes is not None else ([1e6] if cuda else [1e5])
    sizes2 = args.sizes_2d if args.sizes_2d is not None else ([4e6] if cuda else [4e5])
    repeat = args.repeat or (10 if cuda else 3)
    inner = args.inner or (10 if cuda else 1)
    dev = args.device.replace(":", "")
    record = {"benchmark": "sph_step", "machine": machine(args.device), "cpu_threads": cpu_threads(),
              "radius_factor": FACTOR, "kernel": "cubic_spline", "rho0": RHO0, "c0": C0, "alpha": ALPHA,
              "targets": {"3D 1e6 float32 H100 ms": 2.0, "published best 3D 1e6 H100 ms (fp32/fp64)": [2.906, 5.087],
                          "published 2D 4e6 H100 ms": 1.652},
              "rows": []}
    for dim, sizes in ((3, sizes3), (2, sizes2)):
        for n in (int(s) for s in sizes):
            for dtype in args.dtypes:
                record["rows"].append(run_case(dim, n, dtype, args, repeat, inner, cuda))
                record["loadavg_start_end"] = [load0, os.getloadavg()]
                path = write_json(f"sph_step_{dev}", record, args.out)  # after each case: a cut-short run keeps it
    plot(record, Path(args.out) / f"sph_step_{dev}.png")
    print(f"wrote {path}")


def plot(record, path):
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
        import matplotlib.ticker
    except ImportError:
        return
    cases = record["rows"]
    if not cases:
        return
    fig, axes = plt.subplots(1, len(cases), figsize=(4.5 * len(cases), 4.5), squeeze=False)
    for ax, c in zip(axes[0], cases):
        names = [v["name"] for v in c["variants"]]
        ms = [v["ms"] for v in c["variants"]]
        ax.barh(range(len(ms)), ms, color=["C0" if v["variant"].startswith("csr") else "C1" for v in c["variants"]])
        if "numpy_csr" in c:
            names.append("NumPy over CSR")
            ax.barh(len(ms), c["numpy_csr"]["ms"], color="C2")
        ax.set_yticks(range(len(names)))
        ax.set_yticklabels(names, fontsize=7)
        ax.set_xscale("log")
        ax.xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
        ax.invert_yaxis()
        ax.set_xlabel("ms per interaction (median)")
        ax.set_title(f"{c['dim']}D N={c['n']:.0e} {c['dtype']}\n{c['mean_neighbors']:.0f} nbrs, "
                     f"best {c['best']['pairs_per_s']:.2g} pairs/s", fontsize=8)
        ax.grid(True, axis="x", which="both", alpha=0.3)
    fig.suptitle(f"WCSPH interaction, {record['machine'].get('device_name', '')}", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=120)


if __name__ == "__main__":
    main()
