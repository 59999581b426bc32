"""Decomposed runs on one device (thread ranks sharing it, the decomposition code every transport
uses) against the single-domain Simulation on the same device: for a GPU visit, where no
decomposed path has run yet (mpi4py is not staged there). Built-in scenes coarsened as the tests
coarsen them, float64, the same dt for both, a few steps; the largest difference over max |field|
per field, 1 and 2 ranks (``--ranks``), and the wall time of the steps (elasticity with the single
run's Rayleigh beta).

    PYTHONPATH=$PWD python3 benchmarks/check_decomposed_device.py [--device cuda:0] [--ranks 1 2]

Records, does not assert; writes benchmarks/results/decomposed_device_<device>.json. On the CPU
the same scenes give round-off (tests/test_decomposition.py); navier_stokes agrees to its pressure
solver's tolerance (physics.tol, set to 1e-11 here).
"""

import argparse
import sys
import time
import traceback
from pathlib import Path

import numpy as np
from common import machine, write_json

from pntwrks_warp.decomposition import DecomposedSimulation
from pntwrks_warp.simulation import Simulation

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from test_scene_limits import _coarse  # noqa: E402  (the tests' coarsening of a built-in scene)

SCENES = ("heat", "level_set_rotation", "allen_cahn_circle", "cavity_ac", "taylor_green", "cantilever_plate",
          "dam_break_two_phase")


GRAPH = None  # --graph: time.graph of every run (default: the scene's)


def scene(name, device, steps, dt, beta=None):
    """The built-in scene at about 2000 points (as the tests coarsen it), float64, no outputs."""
    sc = _coarse(name)
    if GRAPH is not None:
        sc.time.graph = GRAPH
    sc.scene.dtype, sc.scene.device = "float64", device
    sc.time.max_steps, sc.output.frames = steps, 1
    if sc.scene.model == "navier_stokes":
        sc.physics = {**(sc.physics or {}), "tol": 1e-11}
    if beta is not None:  # elasticity: the single run's damping (the default comes from per-rank estimates)
        sc.physics = {**(sc.physics or {}), "rayleigh_beta": beta}
    if dt:
        sc.time.dt = dt
    return sc


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--device", default="cuda:0")
    ap.add_argument("--ranks", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--steps", type=int, default=30)
    ap.add_argument("--scenes", nargs="+", default=list(SCENES))
    ap.add_argument("--graph", choices=("auto", "on", "off"), default=None, help="time.graph of every run")
    a = ap.parse_args()
    global GRAPH
    GRAPH = a.graph
    rows = []
    for name in a.scenes:
        try:
            first = Simulation(scene(name, a.device, 1, None), progress=False)
            dt = 0.5 * first.dt
            beta = first.model.beta if first.scene.scene.model == "elasticity" else None
            ref = Simulation(scene(name, a.device, a.steps, dt, beta), progress=False)
            fields = list(ref.model.state_fields)
            t0 = time.perf_counter()
            ref.run()
            row = {"scene": name, "model": ref.scene.scene.model, "points": ref.particles.n, "steps": a.steps,
                   "dt": dt, "single_s": time.perf_counter() - t0, "ranks": {}}
            y0 = ref.model.output(fields)
            for R in a.ranks:
                sim = DecomposedSimulation(scene(name, a.device, a.steps, dt, beta), ranks=R, progress=False)
                t0 = time.perf_counter()
                sim.run()
                t = time.perf_counter() - t0
                y = sim.model.output(fields)
                row["ranks"][R] = {"seconds": t, "max_rel_diff": {
                    f: float(np.abs(np.asarray(y[f], float) - np.asarray(y0[f], float)).max()
                             / max(float(np.abs(np.asarray(y0[f], float)).max()), 1e-300)) for f in fields}}
                sim.model.close()
        except Exception as e:  # noqa: BLE001 - a record of what failed, the next scene still runs
            row = {"scene": name, "error": f"{type(e).__name__}: {e}"[:500], "trace": traceback.format_exc()[-1500:]}
        print(row if "error" in row else {k: row[k] for k in ("scene", "points", "ranks")}, flush=True)
        rows.append(row)
    write_json(f"decomposed_device_{a.device.replace(':', '')}",
               {"machine": machine(a.device), "device": a.device, "rows": rows})


if __name__ == "__main__":
    main()
