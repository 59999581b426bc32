"""CUDA: the Verlet scheme's rates walk (``kernels.wcsph_model.rates``) of dam_break_3d at a/dx =
``--size`` timed at several thread-block sizes (Warp's default is 256), after ``--warm`` steps
(the column collapsing). Each block size is one more compilation of the module. Prints ms per
launch (CUDA events, the median of ``--repeat`` launches); records nothing.

    PYTHONPATH=$PWD python3 benchmarks/probe_rates_block.py [--size 62] [--blocks 64 128 256 512]
"""

import argparse
import statistics

import warp as wp

from pntwrks_warp.scene import load_scene
from pntwrks_warp.simulation import Simulation

A = 0.05715


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--size", type=int, default=62)
    ap.add_argument("--warm", type=int, default=300)
    ap.add_argument("--repeat", type=int, default=30)
    ap.add_argument("--blocks", type=int, nargs="+", default=[64, 128, 256, 512])
    a = ap.parse_args()
    sc = load_scene("dam_break_3d", [f"particles.spacing={A / a.size!r}", "output.usd=false", "output.hdf5=false"])
    sim = Simulation(sc, device="cuda:0", progress=False)
    m = sim.model
    for _ in range(a.warm):
        m.step(sim.dt)
    m._rates()
    args, n = [0, *m._rates_inputs()], m.particles.n
    print(f"{n} particles ({m.n_fluid} fluid), {m.neighbors.nnz / n:.1f} list entries a particle")
    for bd in a.blocks:
        wp.launch(m.K.rates, dim=n, inputs=args, block_dim=bd, device="cuda:0")  # loads this variant
        times = []
        for _ in range(a.repeat):
            e0, e1 = wp.Event(enable_timing=True), wp.Event(enable_timing=True)
            wp.record_event(e0)
            wp.launch(m.K.rates, dim=n, inputs=args, block_dim=bd, device="cuda:0")
            wp.record_event(e1)
            wp.synchronize_device("cuda:0")
            times.append(wp.get_event_elapsed_time(e0, e1))
        print(f"block_dim {bd:4d}: {statistics.median(times):.4f} ms (min {min(times):.4f})", flush=True)


if __name__ == "__main__":
    main()
