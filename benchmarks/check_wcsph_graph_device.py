"""CUDA: a 2D dam break stepped directly and replayed from one recorded step (time.graph, the
rebuilds in a conditional node) ends at the same positions, for both integrators. Prints.

    PYTHONPATH=$PWD python3 benchmarks/check_wcsph_graph_device.py
"""

import numpy as np

from pntwrks_warp.scene import load_scene
from pntwrks_warp.simulation import Simulation
A = 0.05715
def sim(*o):
    sc = load_scene("dam_break", ["output.hdf5=false", "output.usd=false", f"particles.spacing={A/20!r}", "time.max_steps=600", "output.frames=3", *o])
    return Simulation(sc, device="cuda:0", progress=False)
for integ in ([], ["physics.integrator='verlet'", "physics.diffusion='fourtakas'"]):
    a, b = sim(*integ), sim(*integ, "time.graph='on'")
    a.run(); b.run()
    dx = np.abs(a.particles.positions() - b.particles.positions()).max()
    print(integ, "builds", a.model.neighbors.n_builds, b.model.neighbors.n_builds, "replays", b.graph.replays, "max |x_graph - x_direct|", dx, flush=True)
