"""Long-run drift of the Navier-Stokes projection model: the lid-driven cavity at Re 100 (scene
``cavity``, lattice h = 1/16, the default standard projection and dt = time.safety x the stability
limit) stepped far past its steady state, recording every ``--every`` steps the kinetic energy,
max |div U| (over all points, where the two lid corners, the velocity's discontinuities,
dominate, and over the interior points), the pressure range and the largest deviation of the
centreline velocities from Ghia, Ghia & Shin (1982, J. Comput. Phys. 48:387), Tables I and II, as
a fraction of the lid speed. A stable scheme settles to its discrete steady state and stays
there: the records after the transient should agree to the solver tolerance, not drift.

    python benchmarks/bench_cavity_drift.py [--steps 100000] [--every 10000] [--h 0.0625] [--name cavity_drift_cpu]

The recorded run (results/cavity_drift_cpu.json, NOTES.md) used ``--steps 30000 --every 3000``:
1e5 steps would take ~1.5 h on the shared 2-core CPU.

Writes benchmarks/results/NAME.json (records, not assertions).
"""

from __future__ import annotations

import argparse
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


def ghia_deviation(m) -> tuple[float, float]:
    from scipy.interpolate import griddata

    x, vel = m.particles.positions(), m.output(["velocity"])["velocity"]
    u = griddata(x, vel[:, 0], np.stack([np.full(GHIA_Y.size, 0.5), GHIA_Y], 1), method="cubic")
    v = griddata(x, vel[:, 1], np.stack([GHIA_X, np.full(GHIA_X.size, 0.5)], 1), method="cubic")
    return float(np.abs(u - GHIA_U[100]).max()), float(np.abs(v - GHIA_V[100]).max())


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=100_000)
    ap.add_argument("--every", type=int, default=10_000)
    ap.add_argument("--h", type=float, default=1 / 16)
    ap.add_argument("--name", default="cavity_drift_cpu")
    args = ap.parse_args()
    sc = load_scene("cavity")
    sc.particles.spacing = args.h
    sc.output.usd = sc.output.hdf5 = sc.output.png = False
    sim = Simulation(sc, device="cpu", progress=False)
    m, dt = sim.model, sim.dt
    records = []
    t0 = time.perf_counter()

    def record():
        m.check()
        d = m.diagnostics()
        du, dv = ghia_deviation(m)
        pr = m.state["pressure"].numpy()
        inner = m.particles.tags.numpy() == m.particles.tag_names["interior"]
        div_in = float(np.abs(m.divergence()[inner]).max())
        r = {"step": m.steps, "t": m.t, "kinetic_energy": d["kinetic_energy"], "max_speed": d["max_speed"],
             "max_divergence": d["max_divergence"], "divergence_relative": d["divergence_relative"],
             "max_divergence_interior": div_in,
             "pressure_range": float(pr.max() - pr.min()), "max_change_u_last_step": d["max_change_u"],
             "ghia_deviation_u": du, "ghia_deviation_v": dv,
             "pressure_iterations_mean": d.get("pressure_iterations_mean", 0.0),
             "elapsed_s": time.perf_counter() - t0}
        records.append(r)
        print(f"step {r['step']:7d} t {r['t']:8.2f}: KE {r['kinetic_energy']:.10e}, max|div U| "
              f"{r['max_divergence']:.3e} (interior {div_in:.3e}), "
              f"Ghia u {du:.5f} v {dv:.5f}, {r['pressure_iterations_mean']:.1f} it/solve, {r['elapsed_s']:.0f} s",
              flush=True)

    record()
    while m.steps < args.steps:
        for _ in range(min(args.every, args.steps - m.steps)):
            m.step(dt)
        record()
        write_json(args.name, {"benchmark": "cavity_drift", "machine": machine("cpu"), "scene": "cavity", "re": 100,
                               "h": args.h, "points": m.n, "dt": dt, "dt_limit": sim.dt_limit,
                               "dt_limit_reason": sim.dt_limit_reason, "projection": m.projection,
                               "steps_planned": args.steps, "records": records,
                               "notes": "records every --every steps; the Ghia deviation is the largest over the 17 "
                                        "published points of each centreline, as a fraction of the lid speed"})
    late = [r for r in records if r["t"] >= 20.0]
    if len(late) >= 2:
        ke = [r["kinetic_energy"] for r in late]
        print(f"after t = 20: KE range {min(ke):.10e} .. {max(ke):.10e} (relative spread "
              f"{(max(ke) - min(ke)) / max(ke):.2e})")
    print("wrote", Path(__file__).resolve().parent / "results" / f"{args.name}.json")


if __name__ == "__main__":
    main()
