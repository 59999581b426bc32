"""Run time against error of the Lagrangian projection (pntwrks_warp.models.lagrangian_ns): the
Taylor-Green vortex at Re 100 on particles that move with the fluid, to t = 2 (reference: the
exact decay, max |U| as exp(-8 pi^2 nu t), kinetic energy as exp(-16 pi^2 nu t); Taylor & Green
1937), as benchmarks/bench_navier_stokes.py measures the Eulerian projection: the largest
relative error of the decay over 20 frames, set-up and stepping time, and the step's time split
between the neighbour lists, the stencil rebuild and matrix assembly, the pressure solve and the
rest. The peer named in issue 23: PySPH's EDAC scheme at 100 x 100 particles, 248 s on this
2-core machine for a 1.46 % max error in the decay.

    python benchmarks/bench_lagrangian_ns.py [--sides 20 40 60 80] [--shift 4] [--device cpu] [--name lagrangian_ns_cpu]

Writes benchmarks/results/NAME.json (+ NAME.png with matplotlib).
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import machine, pyplot, write_json  # noqa: E402

import warp as wp  # noqa: E402

from pntwrks_warp.scene import load_scene  # noqa: E402
from pntwrks_warp.simulation import Simulation  # noqa: E402

NU = 0.01
PEER = {"tool": "PySPH EDAC", "particles": "100 x 100", "seconds": 248.0, "max_error_decay": 0.0146,
        "source": "issue 23 (measured on this 2-core machine)"}


class _Split:
    """Wall time of the model's phases (lists + stencils + matrix, pressure solve), by wrapping
    its methods; synchronised so device work is counted where it is launched."""

    def __init__(self, m):
        self.t = {"lists_stencils_matrix": 0.0, "pressure_solve": 0.0}
        for name, key in (("_moved", "lists_stencils_matrix"), ("_solve", "pressure_solve")):
            f = getattr(m, name)
            setattr(m, name, self._timed(f, key))

    def _timed(self, f, key):
        def g(*a, **k):
            wp.synchronize()
            t0 = time.perf_counter()
            out = f(*a, **k)
            wp.synchronize()
            self.t[key] += time.perf_counter() - t0
            return out
        return g


def taylor_green(n: int, shift: float, device: str, frames: int = 20) -> dict:
    sc = load_scene("taylor_green_lagrangian")
    sc.particles.spacing = 1.0 / n
    sc.physics["shift"] = shift
    sc.output.frames = frames
    sc.output.usd = sc.output.hdf5 = sc.output.png = False
    t0 = time.perf_counter()
    sim = Simulation(sc, device=device, progress=False)
    m = sim.model
    d0 = m.diagnostics()
    setup = time.perf_counter() - t0
    split = _Split(m)
    err_v = err_ke = stepping = 0.0
    for _ in range(frames):
        wp.synchronize()
        t1 = time.perf_counter()
        for _ in range(sim.steps_per_frame):
            m.step(sim.dt)
        wp.synchronize()
        stepping += time.perf_counter() - t1
        m.check()
        d = m.diagnostics()
        decay = math.exp(-8 * math.pi**2 * NU * m.t)
        err_v = max(err_v, abs(d["max_speed"] / d0["max_speed"] / decay - 1))
        err_ke = max(err_ke, abs(d["kinetic_energy"] / d0["kinetic_energy"] / decay**2 - 1))
    s = m.summary()
    rest = stepping - sum(split.t.values())
    return {"n_side": n, "particles": m.n, "shift": shift, "dt": sim.dt, "steps": m.steps, "setup_s": setup,
            "stepping_s": stepping, "total_s": setup + stepping, "max_error_speed_decay": err_v,
            "max_error_kinetic_energy_decay": err_ke, "ms_per_step": 1e3 * stepping / m.steps,
            "split_s": {**split.t, "rest": rest}, "neighbor_builds": s["neighbor_builds"],
            "pressure_iterations_mean": s["pressure_solve"]["iterations_mean"],
            "final_divergence_relative": d["divergence_relative"], "device": device}


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sides", type=int, nargs="+", default=[20, 40, 60, 80])
    ap.add_argument("--shift", type=float, default=4.0)
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--name", default="lagrangian_ns_cpu", help="results file name (benchmarks/results/NAME.json)")
    args = ap.parse_args()
    runs = []
    for n in args.sides:
        r = taylor_green(n, args.shift, args.device)
        print(f"taylor_green lagrangian {n:3d}^2: {r['total_s']:7.1f} s ({r['ms_per_step']:.2f} ms/step: "
              + ", ".join(f"{k} {v:.1f} s" for k, v in r["split_s"].items())
              + f"), max error speed decay {100 * r['max_error_speed_decay']:.3f} %, KE decay "
              f"{100 * r['max_error_kinetic_energy_decay']:.3f} %", flush=True)
        runs.append(r)
        record = {"benchmark": "lagrangian_ns", "machine": machine(args.device), "peer": PEER, "taylor_green": runs,
                  "notes": "Taylor-Green Re 100 to t = 2 on moving particles (GFDM projection, Fickian shift A); errors "
                           "are the largest over 20 frames of |X(t)/X(0) / exact decay - 1|, X = max |U| and the kinetic "
                           "energy; single runs, warm kernel cache"}
        path = write_json(args.name, record)  # after every run: an interrupted benchmark keeps what it measured
    print("wrote", path)
    plt = pyplot()
    if plt is not None and runs:
        fig, ax = plt.subplots(figsize=(6, 4.5))
        ax.loglog([r["total_s"] for r in runs], [100 * r["max_error_speed_decay"] for r in runs], "o-",
                  label=f"pntwrks lagrangian_ns (moving particles), {args.device}")
        ax.loglog([PEER["seconds"]], [100 * PEER["max_error_decay"]], "k*", ms=12, label="PySPH EDAC 100x100")
        ax.set_xlabel("run time [s]")
        ax.set_ylabel("max error of the decay of max|U| [%]")
        ax.set_title("Taylor-Green Re 100 to t = 2, moving particles")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend()
        fig.tight_layout()
        fig.savefig(path.with_suffix(".png"), dpi=120)


if __name__ == "__main__":
    main()
