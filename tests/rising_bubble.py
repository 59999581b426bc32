"""The rising bubble of Hysing et al. (2009), case 1 (``tests/two_phase_references.py``), on the
built-in scene ``rising_bubble`` (lagrangian_ns), shared by ``tests/test_rising_bubble.py`` and
``benchmarks/bench_rising_bubble.py``: run to ``t_end`` at spacing h and sample the benchmark
quantities of :meth:`ModelLagrangianNS.phase_diagnostics` (centroid y_c, rise velocity V_c, the
marching-squares circularity) every ``sample`` s; the maximum of V_c and the minimum of the
circularity are those of the samples (their parabola vertex through the three samples around
the extreme)."""

from __future__ import annotations

import time

import numpy as np
from two_phase_references import HYSING_2009


def _vertex(t, f, k):
    """Extreme of the parabola through samples k-1, k, k+1 (value, time); the sample at the ends."""
    if 0 < k < len(f) - 1:
        den = f[k - 1] - 2 * f[k] + f[k + 1]
        if den != 0:
            s = 0.5 * (f[k - 1] - f[k + 1]) / den
            dt = t[k + 1] - t[k]
            return float(f[k] - 0.25 * (f[k - 1] - f[k + 1]) * s), float(t[k] + s * dt)
    return float(f[k]), float(t[k])


def run_bubble(h: float, t_end: float = 3.0, sample: float = 0.05, **physics) -> dict:
    from pntwrks_warp.scene import load_scene
    from pntwrks_warp.simulation import Simulation

    sc = load_scene("rising_bubble")
    sc.particles.spacing = h
    sc.time.t_end, sc.output.frames = t_end, 1
    sc.output.usd = sc.output.hdf5 = sc.output.png = False
    sc.physics.update(physics)
    t0 = time.perf_counter()
    sim = Simulation(sc, device="cpu", progress=False)
    m = sim.model
    steps = int(round(t_end / sim.dt))
    every = max(1, int(round(sample / sim.dt)))
    t1 = time.perf_counter()
    ts, yc, vc, circ = [0.0], [], [], []
    d = m.phase_diagnostics()
    yc.append(d["phase_centroid"][1]), vc.append(d["phase_velocity"][1]), circ.append(d["circularity"])
    for k in range(1, steps + 1):
        m.step(sim.dt)
        if k % every == 0 or k == steps:
            m.check()
            d = m.phase_diagnostics()
            ts.append(m.t), yc.append(d["phase_centroid"][1]), vc.append(d["phase_velocity"][1])
            circ.append(d["circularity"])
    wall = time.perf_counter() - t1
    vmax, tv = _vertex(ts, vc, int(np.argmax(vc)))
    neg = [-c for c in circ]
    cmin, tc = _vertex(ts, neg, int(np.argmax(neg)))
    ref = HYSING_2009["case1"]
    out = {"h": h, "inv_h": round(1 / h), "particles": m.n, "dt": sim.dt, "dt_limit_reason": sim.dt_limit_reason,
           "steps": steps, "t_end": m.t, "wall_s": wall, "setup_s": t1 - t0, "step_ms": 1e3 * wall / max(steps, 1),
           "max_rise_velocity": vmax, "t_max_rise_velocity": tv, "min_circularity": -cmin, "t_min_circularity": tc,
           "centroid_y_end": yc[-1], "series": {"t": ts, "y_c": yc, "V_c": vc, "circularity": circ}}
    if abs(m.t - HYSING_2009["setup"]["t_end"]) < 1e-9:
        out["rel_error"] = {"max_rise_velocity": vmax / ref["max_rise_velocity"] - 1,
                            "centroid_y_at_t3": yc[-1] / ref["centroid_y_at_t3"] - 1,
                            "min_circularity": -cmin / ref["min_circularity"] - 1}
    return out
