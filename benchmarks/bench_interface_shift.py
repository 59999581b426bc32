"""Interface-preserving particle shifting (lagrangian_ns ``physics.shift_interface``): the
interface thickness of the static droplet (scene ``static_droplet``, R = 0.25, sigma = 1, density
ratio 10) over a long run with the shift's normal component removed near the interface
('tangential') and without ('full'). The shift needs a velocity scale (``physics.velocity_scale``
V; at rest it is 0 and nothing shifts), here V = 0.1 m/s (about the spurious current's peak).
Measures, at the end:

- ``mixed_width_h``: the width of the band where the colour, Shepard-smoothed over the support,
  is in (0.05, 0.95): (particles there) h^2 / (2 pi R) / h; a sharp lattice interface has about
  4 h at support 3 h (the smoothing alone);
- ``misplaced``: particles of one phase on the other's side of the circle of the droplet's area
  (centre: its centroid) and ``misplaced_depth_h``: the largest such distance from that circle, in h.

    PYTHONPATH=$PWD python3 benchmarks/bench_interface_shift.py [--inv-h 20 40] [--t-end 2]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from common import RESULTS, machine, write_json  # noqa: E402


def thickness(m) -> dict:
    from pntwrks_warp.interface import InterfaceGeometry

    p = m.particles
    ifc = InterfaceGeometry(m.neighbors)
    c = ifc.compute()["colour"]
    x = p.positions()[:, :2]
    ph = p.get("phase")
    h = m.h
    inside = ph == 1
    xc = x[inside].mean(axis=0)
    R = np.sqrt(inside.sum() * h * h / np.pi)
    r = np.linalg.norm(x - xc, axis=1)
    wrong = (inside & (r > R)) | (~inside & (r < R))
    return {"mixed_width_h": float(((c > 0.05) & (c < 0.95)).sum() * h * h / (2 * np.pi * R) / h),
            "misplaced": int(wrong.sum()), "misplaced_depth_h": float(np.abs(r - R)[wrong].max() / h) if wrong.any() else 0.0}


def run(h, t_end, mode, v=0.1):
    from pntwrks_warp.scene import load_scene
    from pntwrks_warp.simulation import Simulation

    sc = load_scene("static_droplet")
    sc.particles.spacing = h
    sc.time.t_end, sc.output.frames = t_end, 1
    sc.output.usd = sc.output.hdf5 = sc.output.png = False
    sc.physics.update(velocity_scale=v, shift_interface=mode)
    sim = Simulation(sc, device="cpu", progress=False)
    m = sim.model
    start = thickness(m)
    steps = int(round(t_end / sim.dt))
    t0 = time.perf_counter()
    series = []
    for k in range(1, steps + 1):
        m.step(sim.dt)
        if k % max(1, steps // 10) == 0:
            m.check()
            series.append({"t": m.t, **thickness(m), "max_speed": float(m.speed().max())})
    return {"h": h, "R_over_h": 0.25 / h, "mode": mode, "velocity_scale": v, "steps": steps, "dt": sim.dt,
            "t_end": m.t, "wall_s": time.perf_counter() - t0, "start": start, "end": series[-1], "series": series}


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--inv-h", type=int, nargs="+", default=[20, 40])
    ap.add_argument("--t-end", type=float, default=2.0)
    ap.add_argument("--out", default=str(RESULTS))
    args = ap.parse_args()
    rec = {"machine": machine("cpu"), "runs": []}
    for n in args.inv_h:
        for mode in ("tangential", "full"):
            try:
                r = run(1.0 / n, args.t_end, mode)
            except Exception as e:
                r = {"h": 1.0 / n, "mode": mode, "error": f"{type(e).__name__}: {e}"[:500]}
            print({k: v for k, v in r.items() if k != "series"}, flush=True)
            rec["runs"].append(r)
            path = write_json("interface_shift_cpu", rec, Path(args.out))
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
