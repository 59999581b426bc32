"""The 2D dam break on moving particles (pntwrks_warp.models.lagrangian_ns) at finer resolutions
than tests/test_lagrangian_ns.py: the scene dam_break_lagrangian (the WCSPH scene dam_break's
column and tank) to T = t sqrt(2 g / a) (default 3.2: through the front's arrival at the far
wall). Records, per resolution
and pressure Laplacian, the surge front Z/a against Martin & Moyce (1952) Fig. 3 (the largest
deviation over their points with T within the run; the front is the foremost particle's far edge, as
in tests/test_models_wcsph.py), the fluid's energy sum V (|U|^2/2 + g y) relative to the start
(it should not grow), the run time, and where a run stopped.

    python benchmarks/bench_lagrangian_dam_break.py [--nper 10 20] [--laplacian sph gfdm] [--thresholds 1.7 1.5] [--t-end 3.2]

Writes benchmarks/results/lagrangian_dam_break_cpu.json.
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
from common import machine, write_json  # noqa: E402
from test_models_wcsph import MM_A225, MM_A1125, A, G  # noqa: E402

from pntwrks_warp.errors import NonFiniteError, StabilityError  # noqa: E402
from pntwrks_warp.scene import load_scene  # noqa: E402
from pntwrks_warp.simulation import Simulation  # noqa: E402


def run(nper: int, laplacian: str, t_end: float, device: str, threshold: float = 1.7) -> dict:
    fac = math.sqrt(2 * G / A)
    sc = load_scene("dam_break_lagrangian",
                    ["output.hdf5=false", "output.usd=false", f"particles.spacing={A / nper!r}",
                     f"physics.pressure_laplacian={laplacian!r}", f"time.t_end={t_end / fac!r}",
                     f"output.frames={round(10 * t_end)}", f"physics.surface_threshold={threshold!r}"])
    t0 = time.perf_counter()
    sim = Simulation(sc, device=device, progress=False)
    m = sim.model
    mv = m.particles.to_original(m._moving.numpy()) == 1
    vol = (A / nper) ** 2

    def energy():
        o, x = m.output(["u", "v"]), m.particles.positions()
        return float((0.5 * (o["u"] ** 2 + o["v"] ** 2) + G * x[:, 1])[mv].sum() * vol)

    e0, T, Z, E, stop = energy(), [0.0], [1.0], [0.0], None
    try:
        for _ in range(sc.output.frames):
            for _ in range(sim.steps_per_frame):
                m.step(sim.dt)
            m.check()
            T.append(m.t * fac)
            Z.append((m.particles.positions()[mv, 0].max() + 0.5 * A / nper) / A)
            E.append(energy() / e0 - 1.0)
    except (StabilityError, NonFiniteError) as e:
        stop = f"T = {m.t * fac:.3f}: {str(e)[:200]}"
    pts = np.concatenate([MM_A1125, MM_A225])
    pts = pts[pts[:, 0] <= T[-1]]
    dev = float(np.abs(np.interp(pts[:, 0], T, Z) - pts[:, 1]).max()) if len(pts) else None
    return {"nper": nper, "particles": int(mv.sum()), "pressure_laplacian": laplacian, "surface_threshold": threshold,
            "reached_T": T[-1],
            "stopped": stop, "front_max_deviation_a": dev, "mm_points": int(len(pts)),
            "energy_gain_max": float(max(E)), "energy_gain_end": E[-1], "seconds": time.perf_counter() - t0,
            "T": T, "Z": Z, "energy_gain": E}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--nper", type=int, nargs="+", default=[10, 20])
    ap.add_argument("--laplacian", nargs="+", default=["sph", "gfdm"])
    ap.add_argument("--t-end", type=float, default=3.2)
    ap.add_argument("--thresholds", type=float, nargs="+", default=[1.7, 1.5],
                    help="physics.surface_threshold values (the scene's 1.7, the model's default 1.5)")
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--name", default="lagrangian_dam_break_cpu")
    a = ap.parse_args()
    rows = []
    for n in a.nper:
        for lap, thr in [(lap, thr) for thr in a.thresholds for lap in a.laplacian]:
            r = run(n, lap, a.t_end, a.device, thr)
            rows.append(r)
            print(f"a = {n:3d} h  {lap:4s}  threshold {thr:g}  reached T = {r['reached_T']:.2f}  front dev {r['front_max_deviation_a']}  "
                  f"energy gain max {r['energy_gain_max']:+.3f}  {r['seconds']:.0f} s  {r['stopped'] or ''}", flush=True)
    write_json(a.name, {"benchmark": "lagrangian_dam_break", "reference": "Martin & Moyce (1952) Fig. 3",
                        "machine": machine(a.device), "runs": rows})


if __name__ == "__main__":
    main()
