"""Where a model's step spends its host time: cProfile of ``--steps`` steps of a built-in scene
after ``--warm`` steps (kernels loaded), the top functions by own time, and the wall time per
step. For a GPU visit, where the navier_stokes Taylor-Green step costs ~7 ms at every size up to
100^2 on an H100 (host-bound: benchmarks/NOTES.md). Prints, records nothing.

    PYTHONPATH=$PWD python3 benchmarks/profile_step.py --device cuda:0 [--scene taylor_green]
        [--spacing 0.03125] [--steps 100] [--top 30]
"""

import argparse
import cProfile
import pstats
import time

import warp as wp

from pntwrks_warp.scene import load_scene
from pntwrks_warp.simulation import Simulation


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--scene", default="taylor_green")
    ap.add_argument("--spacing", type=float, default=1 / 32)
    ap.add_argument("--warm", type=int, default=10)
    ap.add_argument("--steps", type=int, default=100)
    ap.add_argument("--top", type=int, default=30)
    a = ap.parse_args()
    sc = load_scene(a.scene, [f"particles.spacing={a.spacing!r}", "output.usd=false", "output.hdf5=false",
                              "output.frames=1"])
    sim = Simulation(sc, device=a.device, progress=False)
    m = sim.model
    for _ in range(a.warm):
        m.step(sim.dt)
    wp.synchronize_device(a.device)
    t0 = time.perf_counter()
    for _ in range(a.steps):
        m.step(sim.dt)
    wp.synchronize_device(a.device)
    plain = (time.perf_counter() - t0) / a.steps
    prof = cProfile.Profile()
    prof.enable()
    for _ in range(a.steps):
        m.step(sim.dt)
    wp.synchronize_device(a.device)
    prof.disable()
    print(f"{a.scene} on {a.device}: {m.n} points, {1e3 * plain:.3f} ms a step unprofiled")
    pstats.Stats(prof).sort_stats("tottime").print_stats(a.top)


if __name__ == "__main__":
    main()
