"""Run time against error of the PDE models' verification cases, for each operator method.

Each case is a scene with a closed-form answer (the reference is named in the case); it runs at
several resolutions with every operator method that applies, and records the set-up time
(points, neighbour lists, weights, stability limit), the time-stepping time, the step count
and the error against the reference. Cases whose model module is absent are skipped.

    python benchmarks/bench_models.py [--device cpu|cuda:0] [--quick] [--cases heat ...]
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import RESULTS, machine, write_json  # noqa: E402

from pntwrks_warp.scene import load_scene, parse_scene  # noqa: E402
from pntwrks_warp.simulation import Simulation  # noqa: E402

METHODS = {  # operator table and support radius / h for each method
    "gfdm": ('method = "gfdm"', 3.1),
    "mls": ('method = "mls"', 3.5),
    "wls": ('method = "wls"', 3.5),
    "ls": ('method = "ls"', 3.1),
    "rbf": ('method = "rbf"', 3.1),
    "sph": ('method = "sph"', 3.5),
}

HEAT = """
[scene]
model = "heat"
dtype = "float64"
[domain]
lo = [0.0, 0.0]
hi = [1.0, 1.0]
[particles]
method = "jittered"
spacing = {h}
boundary = true
[neighbors]
support = {support}
[operator]
{operator}
[physics]
diffusivity = 0.1
[initial]
u = "sin(pi*x)*sin(pi*y)"
[[boundary]]
tags = ["boundary"]
value = 0.0
[time]
t_end = 0.1
[output]
frames = 1
fields = ["u"]
hdf5 = false
usd = false
"""


def heat_error(sim):
    x = sim.particles.positions()
    u = sim.model.output(["u"])["u"]
    exact = np.sin(np.pi * x[:, 0]) * np.sin(np.pi * x[:, 1]) * math.exp(-2 * np.pi**2 * 0.1 * 0.1)
    return float(np.abs(u - exact).max())


POISSON = """
[scene]
model = "poisson"
dtype = "float64"
[domain]
lo = [0.0, 0.0]
hi = [1.0, 1.0]
[particles]
method = "scattered"
spacing = {h}
boundary = true
[neighbors]
support = {support}
[operator]
{operator}
[physics]
source = "-5*pi**2*sin(pi*x)*sin(2*pi*y) + 2"
exact = "sin(pi*x)*sin(2*pi*y) + x**2"
[[boundary]]
tags = ["boundary"]
value = "sin(pi*x)*sin(2*pi*y) + x**2"
[time]
t_end = 1.0
[output]
frames = 1
fields = ["u"]
hdf5 = false
usd = false
"""


def poisson_error(sim):
    return float(np.abs(sim.model.derived_field("error")).max())


BURGERS_U = "0.75 - 1 / (4 * (1 + exp((-4 * x + 4 * y - t) * 100 / 32)))"


def burgers_error(sim):
    from pntwrks_warp.expressions import Expression

    x = np.zeros((sim.particles.n, 3))
    x[:, :2] = sim.particles.positions()
    u = sim.model.output(["u"])["u"]
    return float(np.abs(u - Expression(BURGERS_U)(x, sim.model.t)).max())


def allen_cahn_error(sim):
    """|R^2(t) - (R0^2 - 2 M t)| / R0^2 for the scene's circle (R0 = 0.35, M = 1): the area of
    {psi > 0} gives R^2 (sharp-interface limit, Allen & Cahn 1979)."""
    m = sim.model
    area = (m.particles.volume.numpy() * (m.state["psi"].numpy() > 0)).sum()
    return float(abs(area / np.pi - (0.35**2 - 2 * 1.0 * m.t)) / 0.35**2)


# name -> (scene template, error function, resolutions, quick resolutions, reference)
CASES = {
    "heat": (HEAT, heat_error, [1 / 16, 1 / 32, 1 / 64, 1 / 128], [1 / 16, 1 / 32],
             "eigenmode decay exp(-2 pi^2 beta t) sin(pi x) sin(pi y), Dirichlet u = 0, t = 0.1"),
    "burgers": (None, burgers_error, [1 / 16, 1 / 32, 1 / 64], [1 / 16, 1 / 32],
                "2D Burgers against the Cole-Hopf solution (Fletcher 1983), Re = 100, t = 0.5"),
    "allen_cahn_circle": (None, allen_cahn_error, [1 / 64, 1 / 96, 1 / 128], [1 / 64, 1 / 96],
                          "Allen-Cahn shrinking circle R^2 = R0^2 - 2 M t (eps = 0.02), relative error of R^2"),
    "poisson": (POISSON, poisson_error, [1 / 16, 1 / 32, 1 / 64, 1 / 128], [1 / 16, 1 / 32],
                "manufactured u = sin(pi x) sin(2 pi y) + x^2, Dirichlet, scattered points, BiCGSTAB + Jacobi"),
}


def run_case(name, template, error, h, method, device):
    op, support = METHODS[method]
    if template is None:  # a built-in scene of that name, with this spacing, support and method
        scene = load_scene(name)
        scene.particles.spacing, scene.neighbors.support, scene.operator.method = h, support, method
    else:
        scene = parse_scene(template.format(h=h, support=support, operator=op))
    scene.output.png = scene.output.usd = scene.output.hdf5 = False
    scene.output.frames = 1
    t0 = time.perf_counter()
    sim = Simulation(scene, device=device, out="/tmp/bench_models", progress=False)
    setup = time.perf_counter() - t0
    t0 = time.perf_counter()
    summary = sim.run()
    run = time.perf_counter() - t0
    return {"case": name, "method": method, "h": h, "points": sim.particles.n, "steps": summary["steps"],
            "dt": summary["dt"], "setup_s": setup, "run_s": run, "error_max": error(sim)}


def plot(records, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cases = sorted({r["case"] for r in records})
    fig, axes = plt.subplots(1, len(cases), figsize=(5 * len(cases), 4), squeeze=False)
    for ax, case in zip(axes[0], cases):
        for m in METHODS:
            rs = [r for r in records if r["case"] == case and r["method"] == m and "error_max" in r]
            if rs:
                ax.loglog([r["setup_s"] + r["run_s"] for r in rs], [r["error_max"] for r in rs], "o-", label=m)
        ax.set_xlabel("wall time [s] (set-up + run)")
        ax.set_ylabel("max error")
        ax.set_title(case)
        ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--cases", nargs="+", default=list(CASES))
    ap.add_argument("--methods", nargs="+", default=list(METHODS))
    ap.add_argument("--out", default=str(RESULTS))
    args = ap.parse_args()
    records = []
    for name in args.cases:
        template, error, hs, quick, ref = CASES[name]
        for method in args.methods:
            try:  # warm-up: compile this method's kernels outside the timed runs
                run_case(name, template, error, max(hs), method, args.device)
            except Exception:
                pass
            for h in quick if args.quick else hs:
                try:
                    r = run_case(name, template, error, h, method, args.device)
                except Exception as e:  # a method that cannot do this case: recorded, not fatal
                    r = {"case": name, "method": method, "h": h, "failed": f"{type(e).__name__}: {e}"[:300]}
                records.append(r)
                print({k: (f"{v:.3g}" if isinstance(v, float) else v) for k, v in r.items()}, flush=True)
    dev = "cpu" if args.device == "cpu" else "gpu"
    rec = {"machine": machine(args.device), "cases": {n: CASES[n][4] for n in args.cases}, "records": records}
    path = write_json(f"models_{dev}", rec, Path(args.out))
    plot(records, Path(args.out) / f"models_{dev}.png")
    print(path)


if __name__ == "__main__":
    main()
