"""Natural convection in a differentially heated square cavity against de Vahl Davis (1983).

The built-in scene ``natural_convection`` (Boussinesq, Pr 0.71, free-fall scaling: nu =
sqrt(Pr / Ra), kappa = 1 / sqrt(Ra Pr), g beta = 1, dT = 1, L = 1) at Ra 1e3, 1e4, 1e5 on
lattices of several spacings, each run until it is steady: every ``--check`` time units the mean
Nusselt number may change by less than ``--tol`` (relative) and max |dT/dt| must be below
``--tol``, or ``--t-max`` is reached (recorded as not steady). Recorded per run: the mean Nusselt
numbers of the hot and cold walls, the largest u on the vertical midline and v on the
horizontal midline in units kappa / L (the model's diagnostics), their deviations from de Vahl
Davis's benchmark solution (Int. J. Numer. Methods Fluids 3:249-264, 1983; the values
below), steps, simulated time, set-up and stepping wall time, mean pressure iterations.

    python benchmarks/bench_natural_convection.py [--cases 1e3:16,32 1e4:16,32 1e5:32] [--name natural_convection_cpu]

A case is ``Ra:n1,n2,..`` with spacings 1/n. Cases already in the results file are kept unless
run again (so a long case can be run on its own). Writes benchmarks/results/NAME.json.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import RESULTS, machine, write_json  # noqa: E402

from pntwrks_warp.scene import load_scene  # noqa: E402
from pntwrks_warp.simulation import Simulation  # noqa: E402

PR = 0.71
# de Vahl Davis (1983), benchmark solution: mean Nusselt number, max u on x = 1/2 and max v on
# y = 1/2 in units kappa / L
DVD = {1e3: {"nusselt": 1.118, "u_max": 3.649, "v_max": 3.697},
       1e4: {"nusselt": 2.243, "u_max": 16.178, "v_max": 19.617},
       1e5: {"nusselt": 4.519, "u_max": 34.73, "v_max": 68.59}}


def run(ra: float, n: int, check: float, tol: float, t_max: float) -> dict:
    sc = load_scene("natural_convection")
    sc.particles.spacing = 1.0 / n
    sc.physics["nu"], sc.physics["kappa"] = math.sqrt(PR / ra), 1.0 / math.sqrt(ra * PR)
    sc.output.usd = sc.output.hdf5 = sc.output.png = False
    t0 = time.perf_counter()
    sim = Simulation(sc, device="cpu", progress=False)
    m = sim.model
    setup = time.perf_counter() - t0
    steps = max(1, round(check / sim.dt))
    nu_prev, steady, iters = None, False, []
    t1 = time.perf_counter()
    while m.t < t_max - 1e-12:
        for _ in range(steps):
            m.step(sim.dt)
        m.check()
        d = m.diagnostics()
        iters.append(d.get("pressure_iterations_mean", 0.0))
        rate = d["max_change_T"] / sim.dt
        if nu_prev is not None and abs(d["nusselt_hot"] - nu_prev) < tol * abs(nu_prev) and rate < tol:
            steady = True
            break
        nu_prev = d["nusselt_hot"]
    stepping = time.perf_counter() - t1
    ref = DVD[ra]
    out = {"Ra": ra, "h": 1.0 / n, "points": m.n, "dt": sim.dt, "t": m.t, "steps": m.steps, "steady": steady,
           "max_dT_dt": rate, "nusselt_hot": d["nusselt_hot"], "nusselt_cold": d["nusselt_cold"],
           "u_max": d["midline_u_max_nd"], "v_max": d["midline_v_max_nd"], "setup_s": setup, "stepping_s": stepping,
           "pressure_iterations_mean": sum(iters) / max(len(iters), 1), "stability": m.dt_limit()[1]}
    for k, key in (("nusselt", "nusselt_hot"), ("u_max", "u_max"), ("v_max", "v_max")):
        out[f"{k}_deviation"] = out[key] / ref[k] - 1.0
    print(f"Ra {ra:g} h 1/{n}: Nu {out['nusselt_hot']:.4f} ({out['nusselt_deviation']:+.2%}), u_max {out['u_max']:.3f} "
          f"({out['u_max_deviation']:+.2%}), v_max {out['v_max']:.3f} ({out['v_max_deviation']:+.2%}), t {m.t:.1f}, "
          f"{m.steps} steps, steady {steady}, {setup:.1f} + {stepping:.1f} s", flush=True)
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", nargs="+", default=["1e3:16,32", "1e4:16,32", "1e5:32"])
    ap.add_argument("--check", type=float, default=2.0, help="time between steadiness checks")
    ap.add_argument("--tol", type=float, default=1e-5)
    ap.add_argument("--t-max", type=float, default=200.0)
    ap.add_argument("--name", default="natural_convection_cpu")
    a = ap.parse_args(argv)
    path = RESULTS / f"{a.name}.json"
    runs = []
    if path.exists():
        import json

        runs = json.loads(path.read_text()).get("runs", [])
    for case in a.cases:
        ra_s, ns = case.split(":")
        ra = float(ra_s)
        for n in map(int, ns.split(",")):
            r = run(ra, n, a.check, a.tol, a.t_max)
            runs = [x for x in runs if not (x["Ra"] == ra and abs(x["h"] - 1.0 / n) < 1e-12)] + [r]
            runs.sort(key=lambda x: (x["Ra"], -x["h"]))
            write_json(a.name, {"benchmark": "natural convection, de Vahl Davis (1983)", "reference": DVD,
                                "Pr": PR, "steady_tol": a.tol, "check_interval": a.check, "t_max": a.t_max,
                                "machine": machine("cpu"), "runs": runs})


if __name__ == "__main__":
    main()
