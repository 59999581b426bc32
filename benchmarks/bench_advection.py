"""Run time against error for moving particles: Euler and AB2 in the time-reversed single vortex.

Reference: the exact flow map of Rider & Kothe's field returns every particle to its start at
t = T, so the error is max_i |x_i(T) - x_i(0)|. For each scheme, precision and step count the
whole run (advection, plus one neighbour-list update per frame of 20 as the tracer scene does)
is timed.

    python benchmarks/bench_advection.py [--device cpu] [--n 1e5]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import RESULTS, machine, pyplot, write_json  # noqa: E402

import warp as wp  # noqa: E402

from pntwrks_warp.kernels.advect import single_vortex  # noqa: E402
from pntwrks_warp.motion import Advection  # noqa: E402
from pntwrks_warp.neighbors import NeighborList  # noqa: E402
from pntwrks_warp.particles import Domain, ParticleSet  # noqa: E402
from pntwrks_warp.runtime import init  # noqa: E402


def run(pts, scheme, dtype, steps, device, velocity, T, h):
    warm = ParticleSet.from_numpy(pts[:64], device=device, dtype=dtype)
    NeighborList(warm, 0.5, skin=0.1)  # compile outside the timed region
    Advection(warm, velocity, scheme=scheme).step(T / steps)
    ps = ParticleSet.from_numpy(pts, domain=Domain((0.0, 0.0), (1.0, 1.0), (False, False)), device=device, dtype=dtype)
    nl = NeighborList(ps, 2 * h, skin=h)
    adv = Advection(ps, velocity, scheme=scheme)
    wp.synchronize_device(device)
    t0 = time.perf_counter()
    every = max(1, steps // 20)
    for k in range(steps):
        adv.step(T / steps)
        if (k + 1) % every == 0:
            nl.update()
    wp.synchronize_device(device)
    wall = time.perf_counter() - t0
    err = np.linalg.norm(ps.positions() - pts, axis=1)
    return wall, float(err.max()), float(err.mean())


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--n", type=float, default=1e5)
    ap.add_argument("--period", type=float, default=2.0)
    ap.add_argument("--out", default=str(RESULTS))
    args = ap.parse_args()
    init()
    n = int(args.n)
    pts = np.random.default_rng(0).random((n, 2))
    h = n ** -0.5
    rows = []
    velocity = single_vortex(args.period)
    for dtype in ("float32", "float64"):
        for scheme in ("euler", "ab2"):
            for steps in (50, 100, 200, 400, 800, 1600):
                wall, emax, emean = run(pts, scheme, dtype, steps, args.device, velocity, args.period, h)
                rows.append({"dtype": dtype, "scheme": scheme, "steps": steps, "dt": args.period / steps,
                             "wall_s": wall, "error_max": emax, "error_mean": emean})
                print(f"{dtype} {scheme:5s} steps {steps:5d}: {wall:7.3f} s, max error {emax:.3e}", flush=True)
    dev = args.device.replace(":", "")
    for dtype in ("float32", "float64"):
        for scheme in ("euler", "ab2"):
            r = [x for x in rows if x["dtype"] == dtype and x["scheme"] == scheme]
            e = np.array([x["error_max"] for x in r])
            s = np.array([x["steps"] for x in r])
            slope = np.polyfit(np.log(s[:4]), np.log(e[:4]), 1)[0]
            print(f"{dtype} {scheme}: observed order {-slope:.2f} (first four step counts)")
    record = {"benchmark": "advection", "machine": machine(args.device), "n": n, "period": args.period,
              "reference": "Rider & Kothe (1998) single vortex, exact return at t = T", "rows": rows}
    write_json(f"advection_{dev}", record, args.out)
    plt = pyplot()
    if plt is None:  # plots are optional
        return
    fig, ax = plt.subplots(figsize=(6, 4.5))
    for dtype, ls in (("float32", "--"), ("float64", "-")):
        for scheme, mk in (("euler", "s"), ("ab2", "o")):
            r = [x for x in rows if x["dtype"] == dtype and x["scheme"] == scheme]
            ax.loglog([x["wall_s"] for x in r], [x["error_max"] for x in r], mk + ls, label=f"{scheme} {dtype}")
    ax.set_xlabel("run time [s]")
    ax.set_ylabel("max return error [m]")
    ax.set_title(f"single vortex, N = {n}, {record['machine'].get('device')}")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(Path(args.out) / f"advection_{dev}.png", dpi=120)


if __name__ == "__main__":
    main()
