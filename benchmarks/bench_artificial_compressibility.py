"""Run time against error of the artificial-compressibility model
(pntwrks_warp.models.artificial_compressibility), beside the projection's figures.

Taylor-Green vortex at Re 100 on the periodic unit square to t = 2 (reference: the exact decay,
max |U| as exp(-8 pi^2 nu t), Taylor & Green 1937), the built-in scene ``taylor_green_ac``
(lattice, beta 5, upwind 0.25) at 32^2, 64^2 and 100^2 (and jittered points, jitter 0.1 h, up to
64^2), with the error measure of
benchmarks/bench_navier_stokes.py (the largest relative error of the decay of max |U| and of the
kinetic energy over 20 frames), so the rows sit beside benchmarks/results/navier_stokes_cpu.json.
Extra runs at other beta (``--sweep SIDE:BETA``) show the O(1/beta^2) compressibility floor of the error and of
div U.

The lid-driven cavity at Re 100 in pseudo-time (``cavity_ac``, physics.steady) at h = 1/32:
steps and wall time until the residuals fall below steady_tol, and the largest deviation of u on
x = 0.5 and v on y = 0.5 from Ghia, Ghia & Shin (1982) Tables I and II, as a fraction of the lid
speed.

    python benchmarks/bench_artificial_compressibility.py [--quick] [--sides 32 64 100] [--no-cavity]
        [--sweep 32:10 32:20 64:20] [--cavity-h 0.03125] [--cavity-tol 1e-4] [--name artificial_compressibility_cpu]

Writes benchmarks/results/NAME.json.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import machine, write_json  # noqa: E402

from pntwrks_warp.scene import load_scene  # noqa: E402
from pntwrks_warp.simulation import Simulation  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from test_navier_stokes import GHIA_U, GHIA_V, GHIA_X, GHIA_Y  # noqa: E402

NU = 0.01


def taylor_green(n: int, beta: float | None = None, frames: int = 20, method: str = "lattice") -> dict:
    sc = load_scene("taylor_green_ac")
    sc.particles.spacing, sc.particles.method = 1.0 / n, method
    sc.output.frames = frames
    sc.output.usd = sc.output.hdf5 = sc.output.png = False
    if beta is not None:
        sc.physics["beta"] = beta
    t0 = time.perf_counter()
    sim = Simulation(sc, device="cpu", progress=False)
    m = sim.model
    d0 = m.diagnostics()
    setup = time.perf_counter() - t0
    err_v = err_ke = div = 0.0
    stepping = 0.0
    for _ in range(frames):
        t1 = time.perf_counter()
        for _ in range(sim.steps_per_frame):
            m.step(sim.dt)
        stepping += time.perf_counter() - t1
        m.check()
        d = m.diagnostics()
        decay = math.exp(-8 * math.pi**2 * NU * m.t)
        err_v = max(err_v, abs(d["max_speed"] / d0["max_speed"] / decay - 1))
        err_ke = max(err_ke, abs(d["kinetic_energy"] / d0["kinetic_energy"] / decay**2 - 1))
        div = max(div, d["divergence_relative"])
    return {"n_side": n, "points": m.n, "method": method, "beta": m.params.beta, "dt": sim.dt, "steps": m.steps,
            "setup_s": setup, "stepping_s": stepping, "total_s": setup + stepping, "max_error_speed_decay": err_v,
            "max_error_kinetic_energy_decay": err_ke, "max_divergence_relative": div,
            "final_divergence_relative": d["divergence_relative"], "final_mach": d["mach"]}


def cavity(h: float, tol: float, t_end: float, beta: float | None = None) -> dict:
    from scipy.interpolate import griddata

    sc = load_scene("cavity_ac")
    sc.particles.spacing, sc.time.t_end, sc.output.frames = h, t_end, 40
    sc.physics["steady_tol"] = tol
    if beta is not None:
        sc.physics["beta"] = beta
    sc.output.usd = sc.output.hdf5 = sc.output.png = False
    t0 = time.perf_counter()
    sim = Simulation(sc, device="cpu", progress=False)
    m = sim.model
    for _ in range(40):
        for _ in range(sim.steps_per_frame):
            m.step(sim.dt)
        m.check()
        d = m.diagnostics()
        if m.converged_at is not None:
            break
    seconds = time.perf_counter() - t0
    x, vel = m.particles.positions(), m.output(["velocity"])["velocity"]
    u = griddata(x, vel[:, 0], np.stack([np.full(17, 0.5), GHIA_Y], 1), method="cubic")
    v = griddata(x, vel[:, 1], np.stack([GHIA_X, np.full(17, 0.5)], 1), method="cubic")
    hist = m.residuals
    return {"re": 100, "h": h, "points": m.n, "beta": m.params.beta, "steady_tol": tol, "dt": sim.dt,
            "converged_step": m.converged_at, "converged_t": m.converged_at * sim.dt if m.converged_at else None,
            "steps": m.steps, "seconds": seconds, "max_deviation_u": float(np.abs(u - GHIA_U[100]).max()),
            "max_deviation_v": float(np.abs(v - GHIA_V[100]).max()), "kinetic_energy": d["kinetic_energy"],
            "max_divergence": d["max_divergence"], "pressure_drift": d.get("pressure_drift"),
            "residual_history": hist[:: max(1, len(hist) // 100)], "u_centreline": u.tolist(),
            "v_centreline": v.tolist()}


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="coarse resolutions only")
    ap.add_argument("--sides", type=int, nargs="*", default=None, help="Taylor-Green sides (default 32 64 100)")
    ap.add_argument("--sweep", nargs="*", default=["32:10", "32:20", "64:20"],
                    help="extra Taylor-Green runs SIDE:BETA (the compressibility floor against beta)")
    ap.add_argument("--jittered-max", type=int, default=64, help="also jittered points (0.1 h) up to this side")
    ap.add_argument("--no-cavity", action="store_true")
    ap.add_argument("--cavity-h", type=float, default=1 / 32)
    ap.add_argument("--cavity-tol", type=float, default=1e-4)
    ap.add_argument("--cavity-t", type=float, default=80.0, help="pseudo-time limit of the cavity")
    ap.add_argument("--name", default="artificial_compressibility_cpu")
    args = ap.parse_args()
    sides = args.sides if args.sides is not None else [16, 32] if args.quick else [32, 64, 100]
    runs = []
    for n, method in [(n, "lattice") for n in sides] + [(n, "jittered") for n in sides if n <= args.jittered_max]:
        r = taylor_green(n, method=method)
        runs.append(r)
        print(f"taylor_green_ac {method} {n:3d}^2 beta {r['beta']:g}: {r['total_s']:7.1f} s, {r['steps']} steps, "
              f"max error speed decay {100 * r['max_error_speed_decay']:.3f} %, "
              f"KE {100 * r['max_error_kinetic_energy_decay']:.3f} %, max div h/|U| {r['max_divergence_relative']:.3g}",
              flush=True)
    sweep = []
    for item in [] if args.quick else args.sweep:
        n, beta = int(item.split(":")[0]), float(item.split(":")[1])
        r = taylor_green(n, beta)
        sweep.append(r)
        print(f"taylor_green_ac {n:3d}^2 beta {beta:g}: {r['total_s']:7.1f} s, {r['steps']} steps, max error speed "
              f"decay {100 * r['max_error_speed_decay']:.3f} %, max div h/|U| {r['max_divergence_relative']:.3g}",
              flush=True)
    cav = []
    if not args.no_cavity:
        c = cavity(args.cavity_h, args.cavity_tol, args.cavity_t)
        cav.append(c)
        print(f"cavity_ac Re 100 h = {c['h']:.4g}: converged at step {c['converged_step']} (t = {c['converged_t']}), "
              f"{c['seconds']:.0f} s; max deviation from Ghia u {c['max_deviation_u']:.4f}, "
              f"v {c['max_deviation_v']:.4f}", flush=True)
    record = {"benchmark": "artificial_compressibility", "machine": machine("cpu"), "taylor_green": runs,
              "taylor_green_beta_sweep": sweep, "cavity": cav,
              "notes": "Taylor-Green: errors are the largest over 20 frames of |X(t)/X(0) / exact decay - 1| for "
                       "X = max |U| and the kinetic energy (the measure of bench_navier_stokes.py); cavity: run until "
                       "both steady residuals < steady_tol; times on the shared CPU, single runs, warm kernel cache"}
    print("wrote", write_json(args.name, record))


if __name__ == "__main__":
    main()
