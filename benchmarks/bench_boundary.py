"""What boundary conditions cost in a heat-model step: Dirichlet walls (one pass) against Neumann
walls on three sides and Dirichlet on the fourth (``sweeps`` = 20 Jacobi passes, each one
``robin_values`` and one ``scatter_rows`` launch per field), ms/step and launches per step,
stepped directly and replayed as graphs.

    python benchmarks/bench_boundary.py [--device cpu|cuda:0] [--h 0.0078125] [--steps 20]

Writes benchmarks/results/boundary_<device>.json.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import warp as wp  # noqa: E402

from bench_step import counting  # noqa: E402
from common import machine, timed, write_json  # noqa: E402
from pntwrks_warp.runtime import init  # noqa: E402
from pntwrks_warp.scene import parse_scene  # noqa: E402
from pntwrks_warp.simulation import Simulation  # noqa: E402

SCENE = """
[scene]
model = "heat"
dim = 2
dtype = "float32"
[domain]
lo = [0.0, 0.0]
hi = [1.0, 1.0]
[particles]
method = "jittered"
spacing = {h}
boundary = true
[neighbors]
support = 3.1
[physics]
diffusivity = 0.1
[initial]
u = "sin(pi*x)*sin(pi*y)"
{bcs}
[time]
t_end = 1.0
[output]
frames = 1
fields = ["u"]
hdf5 = false
usd = false
"""
BCS = {
    "dirichlet": '[[boundary]]\ntags = ["boundary"]\nvalue = 0.0',
    "neumann": '[[boundary]]\ntags = ["xmin", "xmax", "ymax"]\ntype = "neumann"\nvalue = 0.0\n'
               '[[boundary]]\ntags = ["ymin"]\nvalue = 0.0',
}


def case(kind, h, device, steps, repeat):
    sim = Simulation(parse_scene(SCENE.format(h=h, bcs=BCS[kind])), device=device, out="/tmp/bench_boundary",
                     progress=False)
    m, dt = sim.model, sim.dt
    sync = lambda: wp.synchronize_device(device)  # noqa: E731
    m.step(dt)
    direct = timed(lambda: [m.step(dt) for _ in range(steps)], repeat=repeat, sync=sync)
    with counting() as c:
        m.step(dt)
    g = m.capture(dt)
    g.run(2 * g.period)
    replay = timed(lambda: g.run(steps), repeat=repeat, sync=sync)
    m.check()
    row = {"kind": kind, "n": sim.particles.n, "boundary_rows": int(sum(x["n"] for x in m.bcs.groups)),
           "sweeps": m.bcs.sweeps if kind == "neumann" else 1, "direct_ms_per_step": direct["median_s"] / steps * 1e3,
           "graph_ms_per_step": replay["median_s"] / steps * 1e3, "counts_per_step": c}
    print(f"{kind}: N={row['n']} ({row['boundary_rows']} boundary rows): {row['direct_ms_per_step']:.3f} ms/step "
          f"direct, {row['graph_ms_per_step']:.3f} replayed; {c['launches']} launches/step", flush=True)
    return row


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--h", type=float, default=1 / 128)
    ap.add_argument("--steps", type=int, default=20)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--out", default=None)
    a = ap.parse_args()
    init()
    record = {"benchmark": "boundary", "machine": machine(a.device), "h": a.h,
              "rows": [case(k, a.h, a.device, a.steps, a.repeat) for k in BCS]}
    dev = "cpu" if a.device == "cpu" else a.device.replace(":", "")
    print(f"wrote {write_json(f'boundary_{dev}', record, a.out)}")


if __name__ == "__main__":
    main()
