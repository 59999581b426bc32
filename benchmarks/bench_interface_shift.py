"""Interface-preserving particle shifting (lagrangian_ns ``physics.shift_interface``): the
interface thickness over a long run with the shift's normal component removed near the
interface where it points towards it ('away'), both ways ('tangential'), or not ('full'), on the static droplet (scene ``static_droplet``,
R = 0.25, sigma = 1, density ratio 10, to t = 2 s; the shift needs a velocity scale, here
``physics.velocity_scale`` = 0.1 m/s, about the spurious current's peak: at rest it is 0 and
nothing shifts) and on the rising bubble (scene ``rising_bubble``, to t = 3 s: shear along the
interface). Measures, at the end and on the way:

- ``mixed_width_h``: the width of the band where the colour, Shepard-smoothed over the support,
  is in (0.05, 0.95): (particles there) h^2 / P / h, P the 0.5 contour's perimeter
  (:func:`pntwrks_warp.interface.phase_contour_2d`); a sharp lattice interface has about 2.5 h
  at support 3 h (the smoothing alone);
- ``stray``: particles on the other phase's side of the 0.5 contour of the smoothed colour (a
  phase-1 particle with C < 0.5, or a phase-0 one with C > 0.5): particles carried across.

    PYTHONPATH=$PWD python3 benchmarks/bench_interface_shift.py [--inv-h 20 30] [--scenes ...] [--modes ...]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from common import RESULTS, machine, write_json  # noqa: E402


def thickness(m) -> dict:
    from pntwrks_warp.interface import InterfaceGeometry

    p = m.particles
    c = InterfaceGeometry(m.neighbors).compute()["colour"]
    ph = p.get("phase")
    top = ph == ph.max()
    per = m.phase_diagnostics()["perimeter"]
    return {"mixed_width_h": float(((c > 0.05) & (c < 0.95)).sum() * m.h**2 / per / m.h),
            "stray": int(((top & (c < 0.5)) | (~top & (c > 0.5))).sum()), "perimeter": per}


def run(scene, h, t_end, mode, v=0.1):
    from pntwrks_warp.scene import load_scene
    from pntwrks_warp.simulation import Simulation

    sc = load_scene(scene)
    sc.particles.spacing = h
    sc.time.t_end, sc.output.frames = t_end, 1
    sc.output.usd = sc.output.hdf5 = sc.output.png = False
    sc.physics.update(shift_interface=mode)
    if scene == "static_droplet":
        sc.physics["velocity_scale"] = v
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
    return {"scene": scene, "h": h, "R_over_h": 0.25 / h, "mode": mode, "velocity_scale": m._vscale, "steps": steps, "dt": sim.dt,
            "t_end": m.t, "wall_s": time.perf_counter() - t0, "start": start, "end": series[-1], "series": series}


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--inv-h", type=int, nargs="+", default=[20, 40])
    ap.add_argument("--scenes", nargs="+", default=["static_droplet", "rising_bubble"])
    ap.add_argument("--modes", nargs="+", default=["away", "tangential", "full"])
    ap.add_argument("--out", default=str(RESULTS))
    args = ap.parse_args()
    rec = {"machine": machine("cpu"), "runs": []}
    for scene, t_end in (("static_droplet", 2.0), ("rising_bubble", 3.0)):
        if scene not in args.scenes:
            continue
        for n in args.inv_h:
            for mode in args.modes:
                try:
                    r = run(scene, 1.0 / n, t_end, mode)
                except Exception as e:
                    r = {"scene": scene, "h": 1.0 / n, "mode": mode, "error": f"{type(e).__name__}: {e}"[:500]}
                print({k: v for k, v in r.items() if k != "series"}, flush=True)
                rec["runs"].append(r)
                path = write_json("interface_shift_cpu", rec, Path(args.out))
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
