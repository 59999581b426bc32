"""Run a scene from Python and print its summary.

    python examples/run_scene.py [SCENE] [--device cpu|cuda:0] [--out DIR] [--max-steps N]

SCENE is a TOML file (e.g. examples/vortex3d.toml) or a built-in name (default: vortex2d).
"""

import argparse
import json

from pntwrks_warp.scene import load_scene
from pntwrks_warp.simulation import Simulation


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("scene", nargs="?", default="vortex2d")
    ap.add_argument("--device", default=None)
    ap.add_argument("--out", default=None)
    ap.add_argument("--max-steps", type=int, default=None)
    args = ap.parse_args()
    scene = load_scene(args.scene)
    scene.time.max_steps = args.max_steps
    sim = Simulation(scene, device=args.device, out=args.out)
    print(f"{sim.particles.n} particles, dt = {sim.dt:.4g} s, {sim.steps_per_frame} steps per frame")
    print(json.dumps(sim.run(), indent=2))


if __name__ == "__main__":
    main()
