"""Run time against error of the Navier-Stokes projection model (pntwrks_warp.models.navier_stokes).

Taylor-Green vortex at Re 100 on the periodic unit square to t = 2 (reference: the exact decay,
max |U| as exp(-8 pi^2 nu t) and the kinetic energy as exp(-16 pi^2 nu t); Taylor & Green 1937)
at several resolutions, on lattices and on jittered points (jitter 0.1 h), after a one-frame 8^2
run that loads (or compiles) the kernels, timed apart (``kernel_load_s``): the set-up time
(points, lists, weights, the pressure matrix, the stability limit), the stepping time, the step
count, the pressure-solve iterations, and the largest relative error of the decay over the
frames. The peer named in issue 23: PySPH's EDAC scheme at 100 x 100 particles, 248 s on this
2-core machine for a 1.46 % max error in the decay.

Optionally (``--cavity``) the lid-driven cavity at Re 100 / 1000 against Ghia, Ghia & Shin (1982)
Tables I and II: the largest deviation of u on x = 0.5 and v on y = 0.5 from the 17 published
points, as a fraction of the lid speed.

    python benchmarks/bench_navier_stokes.py [--quick] [--cavity 100 1000] [--cavity-h 0.03125] [--cavity-t T]
        [--no-taylor-green] [--device cuda:0] [--sides 32 64] [--name navier_stokes_cpu]

Writes benchmarks/results/NAME.json (+ NAME.png with matplotlib), NAME = navier_stokes_cpu by default.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import RESULTS, machine, pyplot, write_json  # noqa: E402

from pntwrks_warp.scene import load_scene  # noqa: E402
from pntwrks_warp.simulation import Simulation  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from test_navier_stokes import GHIA_U, GHIA_V, GHIA_X, GHIA_Y  # noqa: E402

NU = 0.01
PEER = {"tool": "PySPH EDAC", "particles": "100 x 100", "seconds": 248.0, "max_error_decay": 0.0146,
        "source": "issue 23 (measured on this 2-core machine)"}


def taylor_green(n: int, method: str, frames: int = 20, device: str = "cpu") -> dict:
    sc = load_scene("taylor_green")
    sc.particles.spacing, sc.particles.method = 1.0 / n, method
    sc.output.frames = frames
    sc.output.usd = sc.output.hdf5 = sc.output.png = False
    t0 = time.perf_counter()
    sim = Simulation(sc, device=device, progress=False)
    m = sim.model
    d0 = m.diagnostics()
    setup = time.perf_counter() - t0
    err_v = err_ke = 0.0
    stepping = 0.0
    iters = []
    for _ in range(frames):
        t1 = time.perf_counter()
        for _ in range(sim.steps_per_frame):
            m.step(sim.dt)
        stepping += time.perf_counter() - t1
        d = m.diagnostics()
        decay = math.exp(-8 * math.pi**2 * NU * m.t)
        err_v = max(err_v, abs(d["max_speed"] / d0["max_speed"] / decay - 1))
        err_ke = max(err_ke, abs(d["kinetic_energy"] / d0["kinetic_energy"] / decay**2 - 1))
        iters.append(d.get("pressure_iterations_mean", 0.0))
    s = m.summary()["pressure_solve"]
    return {"n_side": n, "points": m.n, "method": method, "dt": sim.dt, "steps": m.steps, "setup_s": setup,
            "stepping_s": stepping, "total_s": setup + stepping, "max_error_speed_decay": err_v,
            "max_error_kinetic_energy_decay": err_ke, "pressure_iterations_mean": s["iterations_mean"],
            "pressure_solve_s": s["seconds"], "final_divergence_relative": d["divergence_relative"],
            "projection": m.projection, "device": device}


def cavity(re: int, h: float, t_end: float) -> dict:
    from scipy.interpolate import griddata

    sc = load_scene("cavity" if re == 100 else "cavity_re1000")
    sc.particles.spacing, sc.time.t_end, sc.output.frames = h, t_end, 10
    sc.output.usd = sc.output.hdf5 = sc.output.png = False
    t0 = time.perf_counter()
    sim = Simulation(sc, device="cpu", progress=False)
    m = sim.model
    for _ in range(10):
        for _ in range(sim.steps_per_frame):
            m.step(sim.dt)
        m.check()
        d = m.diagnostics()
    x, vel = m.particles.positions(), m.output(["velocity"])["velocity"]
    u = griddata(x, vel[:, 0], np.stack([np.full(17, 0.5), GHIA_Y], 1), method="cubic")
    v = griddata(x, vel[:, 1], np.stack([GHIA_X, np.full(17, 0.5)], 1), method="cubic")
    return {"re": re, "h": h, "points": m.n, "t_end": t_end, "steps": m.steps, "seconds": time.perf_counter() - t0,
            "max_deviation_u": float(np.abs(u - GHIA_U[re]).max()), "max_deviation_v": float(np.abs(v - GHIA_V[re]).max()),
            "last_frame_max_change_u": d["max_change_u"], "u_centreline": u.tolist(), "v_centreline": v.tolist(),
            "projection": m.projection}


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="coarse resolutions only")
    ap.add_argument("--cavity", type=int, nargs="*", default=[], help="also the cavity at these Re (100, 1000)")
    ap.add_argument("--cavity-h", type=float, default=1 / 32)
    ap.add_argument("--cavity-t", type=float, default=None, help="cavity end time (default 15 at Re 100, 40 at 1000)")
    ap.add_argument("--no-taylor-green", action="store_true", help="only the cavity runs")
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--sides", type=int, nargs="*", default=None, help="Taylor-Green lattice sides (default 20 32 50 64 100)")
    ap.add_argument("--name", default="navier_stokes_cpu", help="results file name (benchmarks/results/NAME.json)")
    args = ap.parse_args()
    sides = [] if args.no_taylor_green else args.sides or ([16, 32] if args.quick else [20, 32, 50, 64, 100])
    runs = []
    load_s = None
    if sides:  # the kernels' compilation or loading, once per process, timed apart from the runs
        t0 = time.perf_counter()
        taylor_green(8, "lattice", frames=1, device=args.device)
        load_s = time.perf_counter() - t0
        print(f"kernels loaded by an 8^2 run of one frame: {load_s:.1f} s", flush=True)
    for method in ("lattice", "jittered"):
        for n in sides:
            r = taylor_green(n, method, device=args.device)
            print(f"taylor_green {method:8s} {n:3d}^2: {r['total_s']:7.1f} s, max error speed decay "
                  f"{100 * r['max_error_speed_decay']:.3f} %, KE decay {100 * r['max_error_kinetic_energy_decay']:.3f} %, "
                  f"{r['pressure_iterations_mean']:.1f} iterations/solve", flush=True)
            runs.append(r)
    cav = []
    for re in args.cavity:
        t_end = args.cavity_t or (15.0 if re == 100 else 40.0)
        c = cavity(re, args.cavity_h, t_end)
        print(f"cavity Re {re} h = {c['h']:.4g}: max deviation from Ghia u {c['max_deviation_u']:.4f}, "
              f"v {c['max_deviation_v']:.4f} (of the lid speed), {c['seconds']:.0f} s", flush=True)
        cav.append(c)
    record = {"benchmark": "navier_stokes", "machine": machine(args.device), "peer": PEER, "taylor_green": runs,
              "cavity": cav, "kernel_load_s": load_s,
              "notes": "Taylor-Green: errors are the largest over 20 frames of |X(t)/X(0) / exact decay - 1| for "
                       "X = max |U| and the kinetic energy; single runs with the kernels loaded (kernel_load_s: "
                       "their loading from the cache, or compilation, once per process, by an 8^2 run of one frame "
                       "before the timed runs)"}
    path = write_json(args.name, record)
    print("wrote", path)
    plt = pyplot()
    if plt is not None and runs:
        fig, ax = plt.subplots(figsize=(6, 4.5))
        for method, mk in (("lattice", "o-"), ("jittered", "s--")):
            rs = [r for r in runs if r["method"] == method]
            ax.loglog([r["total_s"] for r in rs], [100 * r["max_error_speed_decay"] for r in rs], mk,
                      label=f"pntwrks GFDM projection, {method}")
        ax.loglog([PEER["seconds"]], [100 * PEER["max_error_decay"]], "k*", ms=12, label="PySPH EDAC 100x100")
        ax.set_xlabel(f"run time on {args.device} [s], kernels loaded")
        ax.set_ylabel("max error of the decay of max|U| [%]")
        ax.set_title("Taylor-Green Re 100 to t = 2")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend()
        fig.tight_layout()
        fig.savefig(RESULTS / f"{args.name}.png", dpi=120)


if __name__ == "__main__":
    main()
