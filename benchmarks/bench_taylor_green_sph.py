"""Taylor-Green vortex Re 100 on moving particles (model wcsph, scene ``taylor_green_sph``) to t = 2:
run time against the error of the decay, the issue-23 comparison with PySPH's EDAC (100 x 100
particles, 248 s on this 2-core machine, 1.46 % max error).

For each n (``--sizes``) the scene runs at n^2 particles to ``--t-end`` with ``--frames`` frames;
the error is the largest |X(t)/X(0) / exp(k b t) - 1| over the frames, b = -8 pi^2 nu, for
X = max |v| (k = 1) and the kinetic energy (k = 2). The time is the wall time of building the
model and stepping (kernels compiled beforehand by a short warm-up run). Records, does not assert.

    python benchmarks/bench_taylor_green_sph.py [--device cpu] [--sizes 25 50 75] [--t-end 2]

Writes benchmarks/results/taylor_green_sph_<device>.json.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import warp as wp
from common import machine, write_json

from pntwrks_warp.runtime import cpu_threads, init
from pntwrks_warp.scene import load_scene
from pntwrks_warp.simulation import Simulation

NU = 0.01


def run_size(n: int, device: str, t_end: float, frames: int) -> dict:
    sc = load_scene("taylor_green_sph", [f"particles.spacing={1.0 / n!r}", f"time.t_end={t_end!r}",
                                         f"output.frames={frames}", "output.hdf5=false", "output.usd=false"])
    t0 = time.perf_counter()
    sim = Simulation(sc, device=device, progress=False)
    m, b = sim.model, -8 * np.pi**2 * NU
    d0 = m.diagnostics()
    ev, ek, hist = 0.0, 0.0, []
    for _ in range(frames):
        for _ in range(sim.steps_per_frame):
            m.step(sim.dt)
        m.check()
        d = m.diagnostics()
        e_v = d["max_speed"] / d0["max_speed"] / np.exp(b * d["t"]) - 1
        e_k = d["kinetic_energy"] / d0["kinetic_energy"] / np.exp(2 * b * d["t"]) - 1
        ev, ek = max(ev, abs(e_v)), max(ek, abs(e_k))
        hist.append([d["t"], e_v, e_k])
    wp.synchronize_device(device)
    wall = time.perf_counter() - t0
    out = {"n": n, "particles": sim.particles.n, "dt_s": sim.dt, "steps": m.steps, "t_end": m.t, "run_s": wall,
           "ms_per_step": 1e3 * wall / m.steps, "max_speed_decay_error": ev, "kinetic_energy_decay_error": ek,
           "max_decay_error": max(ev, ek), "neighbor_builds": m.neighbors.n_builds,
           "max_density_deviation": d["max_density_deviation"], "frames_t_err_speed_err_energy": hist}
    print({k: v for k, v in out.items() if k != "frames_t_err_speed_err_energy"}, flush=True)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--sizes", type=int, nargs="+", default=[25, 50, 75])
    ap.add_argument("--t-end", type=float, default=2.0)
    ap.add_argument("--frames", type=int, default=20)
    args = ap.parse_args()
    init()
    run_size(20, args.device, 0.01, 1)  # compile the kernels outside the timings
    rows = [run_size(n, args.device, args.t_end, args.frames) for n in args.sizes]
    sc = load_scene("taylor_green_sph")
    record = {"benchmark": "taylor_green_sph", "device": args.device, "cpu_threads": cpu_threads(),
              "machine": machine(args.device), "physics": sc.physics, "support": sc.neighbors.support,
              "reference": "analytic decay exp(-8 pi^2 nu t) (max |v|), exp(-16 pi^2 nu t) (kinetic energy); "
                           "PySPH EDAC 100x100: 248 s, 1.46 % on this machine (issue 23)", "rows": rows}
    write_json("taylor_green_sph_" + args.device.replace(":", ""), record)


if __name__ == "__main__":
    main()
