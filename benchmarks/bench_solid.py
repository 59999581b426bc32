"""Total-Lagrangian SPH solid (model ``solid``): the oscillating plate of Gray, Monaghan & Swift
(2001) against thin-plate theory, run time against period error, energy drift of the undamped
vibration, hourglass control on and off, and ms per step at a given particle count.

Plate (scene ``oscillating_plate``, L = 0.2 m, H = 0.02 m, E = 2 MPa, nu = 0.3975, rho0 = 1000,
first clamped-free bending mode, kL = 1.875): for each resolution n = H / dx (``--resolutions``)
the plate runs ``--periods`` theoretical periods; the period is the least-squares slope of the
tip's zero crossings (t_k = t_0 + k T/2), the reference T = 2 pi / omega with
omega^2 = E H^2 k^4 / (12 rho0 (1 - nu^2)) (T = 0.2541 s). The time is the wall time of the steps
(kernels compiled by a warm-up). Energy: (E(t) - E(0)) / E(0) of kinetic + strain energy, largest
over the run and at its end (``--energy-periods`` at H/dx = ``--energy-resolution``).
``--hourglass-compare`` repeats the coarsest plate with
physics.hourglass = 0 and reports the non-affine residual (model.nonaffine_residual) of both.
``--supports`` runs the coarsest plate at other neighbors.support values (the period error is
set by R / H, the support radius over the thickness). ``--particles N`` times steps of a 3D cantilever block of about N particles (ms per step).
Records, does not assert.

    PYTHONPATH=$PWD python3 benchmarks/bench_solid.py [--device cpu] [--resolutions 6 8 10]
        [--periods 2] [--hourglass-compare] [--energy-periods 10 --energy-resolution 4]
        [--particles 100000]

Writes benchmarks/results/solid_<device>.json.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import warp as wp
from common import machine, write_json

from pntwrks_warp.runtime import cpu_threads, init
from pntwrks_warp.scene import load_scene, parse_scene
from pntwrks_warp.simulation import Simulation

E, NU, RHO, L, H = 2.0e6, 0.3975, 1000.0, 0.2, 0.02
K_MODE = 1.875 / L
T_THEORY = 2 * math.pi / math.sqrt(E * H**2 * K_MODE**4 / (12 * RHO * (1 - NU**2)))


def plate(n: int, device: str, periods: float, hourglass: float | None = None, dtype: str = "float32",
          samples_per_period: int = 400, energy_every: int = 16, support: float | None = None) -> dict:
    over = [f"particles.spacing={H / n!r}", f"scene.dtype='{dtype}'", "output.hdf5=false", "output.usd=false"]
    if hourglass is not None:
        over.append(f"physics.hourglass={hourglass!r}")
    if support is not None:
        over.append(f"neighbors.support={support!r}")
    sim = Simulation(load_scene("oscillating_plate", over), device=device, progress=False)
    m, p = sim.model, sim.particles
    X = m._f("_X").numpy().astype(np.float64)
    tip = int(np.argmin(np.hypot(X[:, 0] - X[:, 0].max(), X[:, 1])))  # internal index (lists never reorder again)
    steps = int(math.ceil(periods * T_THEORY / sim.dt))
    every = max(1, int(T_THEORY / sim.dt / samples_per_period))
    e0 = m.diagnostics()["energy"]
    ts, ys, energy = [0.0], [0.0], [(0.0, 0.0)]
    wall = 0.0
    for k in range(1, steps + 1):
        t0 = time.perf_counter()
        m.step(sim.dt)
        wall += time.perf_counter() - t0
        if k % every == 0:
            ts.append(m.t)
            ys.append(float(p.x.numpy()[tip, 1]) - X[tip, 1])
        if k % (every * energy_every) == 0:
            energy.append((m.t, m.diagnostics()["energy"] / e0 - 1))
    m.check()
    ts, ys = np.array(ts), np.array(ys)
    s = np.flatnonzero((np.sign(ys[1:]) != np.sign(ys[:-1])) & (np.arange(len(ys) - 1) > 0))
    cross = ts[s] - ys[s] * (ts[s + 1] - ts[s]) / (ys[s + 1] - ys[s])  # linear interpolation
    T = float(2 * np.polyfit(np.arange(len(cross)), cross, 1)[0]) if len(cross) >= 2 else float("nan")
    de = np.array([e for _, e in energy])
    return {"n_thickness": n, "spacing": H / n, "particles": p.n, "dt": sim.dt, "steps": steps, "wall_s": wall,
            "ms_per_step": 1e3 * wall / steps, "period": T, "period_theory": T_THEORY,
            "period_error": T / T_THEORY - 1, "zero_crossings": cross.tolist(),
            "tip_amplitude": float(np.abs(ys).max()), "energy_drift_max": float(np.abs(de).max()),
            "energy_drift_end": float(de[-1]), "energy_series": energy, "nonaffine_residual": m.nonaffine_residual(),
            "hourglass": m.params.hourglass, "support": sim.scene.neighbors.support,
            "support_over_thickness": m.R / H}


CANTILEVER = """
[scene]
model = "solid"
dim = 3
[domain]
lo = [0.0, 0.0, 0.0]
hi = [1.0, 1.0, 6.0]
[particles]
spacing = {dx!r}
[neighbors]
support = 2.6
[physics]
E = 1.7e7
poisson_ratio = 0.3
rho0 = 1100.0
gravity = [0.0, -9.81, 0.0]
clamp_lo = [0.0, 0.0, 0.0]
clamp_hi = [1.0, 1.0, {clamp!r}]
[time]
t_end = 1.0
[output]
usd = false
hdf5 = false
"""


def throughput(n_particles: int, device: str, steps: int = 20) -> dict:
    dx = (6.0 / n_particles) ** (1 / 3)
    sim = Simulation(parse_scene(CANTILEVER.format(dx=dx, clamp=3 * dx)), device=device, progress=False)
    m = sim.model
    m.step(sim.dt)
    wp.synchronize_device(device)
    t0 = time.perf_counter()
    for _ in range(steps):
        m.step(sim.dt)
    wp.synchronize_device(device)
    wall = time.perf_counter() - t0
    m.check()
    return {"particles": sim.particles.n, "steps": steps, "ms_per_step": 1e3 * wall / steps,
            "neighbours_per_particle": sim.model.neighbors.nnz / sim.particles.n}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--resolutions", type=int, nargs="+", default=[6, 8, 10])
    ap.add_argument("--periods", type=float, default=2.0)
    ap.add_argument("--energy-periods", type=float, default=0.0, help="also run a plate this many periods")
    ap.add_argument("--energy-resolution", type=int, default=4, help="H / dx of that plate")
    ap.add_argument("--hourglass-compare", action="store_true")
    ap.add_argument("--particles", type=int, nargs="*", default=[])
    ap.add_argument("--supports", type=float, nargs="*", default=[], help="also run the coarsest plate at these "
                    "neighbors.support values (the error against R / H)")
    args = ap.parse_args(argv)
    init()
    plate(4, args.device, 0.02)  # compile
    rec = {"benchmark": "solid", "machine": machine(args.device), "cpu_threads": cpu_threads(),
           "load_average_start": list(os.getloadavg()),
           "period_theory": T_THEORY, "plate": []}
    for n in args.resolutions:
        r = plate(n, args.device, args.periods)
        r.pop("energy_series")
        rec["plate"].append(r)
        print(f"H/dx = {n}: {r['particles']} particles, T = {r['period']:.5f} s "
              f"(error {100 * r['period_error']:+.2f} %), "
              f"{r['wall_s']:.1f} s, {r['ms_per_step']:.3f} ms/step, energy drift max {r['energy_drift_max']:.2e}",
              flush=True)
    n0 = min(args.resolutions)
    if args.energy_periods > 0:
        r = plate(args.energy_resolution, args.device, args.energy_periods)
        rec["energy"] = r
        print(f"energy over {args.energy_periods} periods (H/dx = {args.energy_resolution}): "
              f"max |dE/E| = {r['energy_drift_max']:.2e}, "
              f"end {r['energy_drift_end']:+.2e}, period error {100 * r['period_error']:+.2f} %", flush=True)
    if args.hourglass_compare:
        rec["hourglass_compare"] = []
        for a in (0.0, 1.0):
            r = plate(n0, args.device, args.periods, hourglass=a)
            r.pop("energy_series")
            rec["hourglass_compare"].append(r)
            print(f"hourglass {a}: non-affine residual {r['nonaffine_residual']:.3e}, period error "
                  f"{100 * r['period_error']:+.2f} %, energy drift max {r['energy_drift_max']:.2e}", flush=True)
    rec["supports"] = []
    for sup in args.supports:
        r = plate(n0, args.device, args.periods, support=sup)
        r.pop("energy_series")
        rec["supports"].append(r)
        print(f"support {sup} (R/H = {r['support_over_thickness']:.3f}): period error {100 * r['period_error']:+.2f} %",
              flush=True)
    rec["throughput"] = []
    for n in args.particles:
        r = throughput(n, args.device)
        rec["throughput"].append(r)
        print(f"3D cantilever, {r['particles']} particles: {r['ms_per_step']:.3f} ms/step", flush=True)
    rec["load_average_end"] = list(os.getloadavg())  # a shared machine: timings under load are slower
    dev = args.device.replace(":", "")
    print(write_json(f"solid_{dev}", rec))


if __name__ == "__main__":
    main()
