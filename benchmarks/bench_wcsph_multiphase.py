"""Multiphase WCSPH (``physics.densities``): run time against error at two or more resolutions.

Cases (the references of tests/test_models_wcsph_multiphase.py):
  tank   two_layer_tank, density ratio 1000, 0.3 s: largest hydrostatic pressure error of each
         layer [fraction of rho_w g 0.5] (averaged over t = 0.15-0.3 s), max |u| / sqrt(g H) and the
         interface drift [dx]; --tank dx values [m].
  dam    dam_break_two_phase (ratio 1000) to T = 2: largest surge-front deviation |Z - Z_exp| / a
         from Martin & Moyce (1952); --dam a/dx values.
  rt     rayleigh_taylor (periodic in x) from eta0 = 0.05 to t = 1: the growth rate fitted to
         eta0 cosh(sigma t) against linear theory 1.307 /s; --rt 1/dx values.
Records wall time, particles, steps and the error of each run; does not assert.

    PYTHONPATH=$PWD python3 benchmarks/bench_wcsph_multiphase.py [--tank 0.05 0.0333] [--dam 8 10] [--rt 30 45]

Writes benchmarks/results/wcsph_multiphase_<device>.json.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from common import machine, write_json


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tank", type=float, nargs="*", default=[0.05, 0.0333])
    ap.add_argument("--dam", type=int, nargs="*", default=[8, 10])
    ap.add_argument("--rt", type=int, nargs="*", default=[30, 45])
    args = ap.parse_args(argv)
    import test_models_wcsph_multiphase as T

    runs = []

    def record(case, res, fn):
        t0 = time.perf_counter()
        out = fn()
        wall = time.perf_counter() - t0
        runs.append({"case": case, "resolution": res, "wall_s": wall, **out})
        print(runs[-1], flush=True)

    for dx in args.tank:
        def tank(dx=dx):
            err_w, err_a, u, drift, m = T.two_layer(1000.0, 0.3, 8, dx=dx)
            return {"particles": m.particles.n, "steps": m.steps, "water_pressure_error": err_w,
                    "air_pressure_error": err_a, "max_speed_over_sqrt_gH": u, "interface_drift_dx": drift}
        record("tank_ratio_1000", f"dx={dx:g} m", tank)
    for nper in args.dam:
        def dam(nper=nper):
            dev, npts, _, _, sim = T.two_phase_front(nper, 2.0, 4)
            return {"particles": sim.particles.n, "steps": sim.model.steps, "front_deviation_over_a": dev,
                    "reference_points": npts}
        record("dam_break_two_phase", f"a/dx={nper}", dam)
    for inv in args.rt:
        def rt(inv=inv):
            Tt, E, sim = T.rt_growth(1.0 / inv, 0.05, 1.0, 2, *T.RT_PERIODIC)
            s = float(np.arccosh(E[-1] / E[0]) / Tt[-1])
            lin = T.rt_linear_rate()
            return {"particles": sim.particles.n, "steps": sim.model.steps, "sigma_fit": s, "sigma_linear": lin,
                    "relative_error": (s - lin) / lin}
        record("rayleigh_taylor_growth", f"1/dx={inv}", rt)
    path = write_json("wcsph_multiphase_cpu", {"machine": machine("cpu"), "runs": runs})
    print("wrote", path)


if __name__ == "__main__":
    main()
