"""Decomposed heat run (2D box, Dirichlet, float64) on 1, 2 and 4 ranks sharing one device
against the single-domain Simulation: wall time of the steps and the max difference.

    python benchmarks/bench_decomposition.py [--h 0.0078125] [--steps 200] [--device cpu]

On one CPU device no speed-up is expected (the launches already use every core and the ranks
share them); the numbers show the exchange overhead and that the answers agree to round-off.
"""

import argparse
import time

import numpy as np

from pntwrks_warp.decomposition import DecomposedSimulation
from pntwrks_warp.scene import parse_scene
from pntwrks_warp.simulation import Simulation

SCENE = """
[scene]
name = "bench decomposition"
model = "heat"
dim = 2
dtype = "float64"
device = "{device}"
[domain]
lo = [0.0, 0.0]
hi = [1.0, 1.0]
[particles]
spacing = {h}
boundary = true
[neighbors]
support = 3.1
[physics]
diffusivity = 0.1
[initial]
u = "sin(pi*x)*sin(pi*y)"
[time]
t_end = 1.0
max_steps = {steps}
[output]
frames = 1
fields = ["u"]
hdf5 = false
usd = false
[[boundary]]
tags = ["boundary"]
type = "dirichlet"
value = 0.0
"""


def timed(make):
    sim = make()
    sim.model.step(sim.dt)  # warm: kernels loaded, AB history started
    t0 = time.perf_counter()
    for _ in range(sim.scene.time.max_steps):
        sim.model.step(sim.dt)
    sim.model.output(["u"])  # one host sync
    return sim, time.perf_counter() - t0


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--h", type=float, default=1 / 128)
    ap.add_argument("--steps", type=int, default=200)
    ap.add_argument("--device", default="cpu")
    a = ap.parse_args()
    text = SCENE.format(h=a.h, steps=a.steps, device=a.device)
    ref, t_ref = timed(lambda: Simulation(parse_scene(text), progress=False))
    u0 = ref.model.output(["u"])["u"]
    print(f"{ref.particles.n} points, {a.steps} steps, device {a.device}")
    print(f"single domain: {t_ref * 1e3 / a.steps:.2f} ms/step")
    for ranks in (1, 2, 4):
        sim, t = timed(lambda r=ranks: DecomposedSimulation(parse_scene(text), ranks=r, progress=False))
        u = sim.model.output(["u"])["u"]
        d = np.abs(u - u0).max()
        print(f"{ranks} ranks: {t * 1e3 / a.steps:.2f} ms/step, halo points {sum(sim.model.summary()['halo'])}, "
              f"max |diff| {d:.3g} (rel {d / np.abs(u0).max():.3g})")
        sim.model.close()


if __name__ == "__main__":
    main()
