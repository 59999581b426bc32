"""The rising bubble of Hysing et al. (2009), case 1 or 2, and its 3D counterpart of Adelsberger et
al. (2014), test case 1 (``tests/two_phase_references.py``), on the built-in scenes
``rising_bubble``, ``rising_bubble_case2`` and ``rising_bubble_3d`` (lagrangian_ns), shared by
``tests/test_rising_bubble.py``, ``tests/test_rising_bubble_case2.py``,
``tests/test_rising_bubble_3d.py`` and ``benchmarks/bench_rising_bubble.py``: run to ``t_end`` at
spacing h and sample the benchmark quantities of :meth:`ModelLagrangianNS.phase_diagnostics`
(centroid height y_c, z_c in 3D, rise velocity V_c, the marching-squares circularity or, in 3D,
the marching-cubes sphericity) every ``sample`` s; the maximum of V_c and the minimum of the
circularity are those of the samples (their parabola vertex through the three samples around
the extreme)."""

from __future__ import annotations

import numpy as np
from sampled_runs import sampled_run
from two_phase_references import ADELSBERGER_2014, HYSING_2009


def _vertex(t, f, k):
    """Extreme of the parabola through samples k-1, k, k+1 (value, time); the sample at the ends."""
    if 0 < k < len(f) - 1:
        den = f[k - 1] - 2 * f[k] + f[k + 1]
        if den != 0:
            s = 0.5 * (f[k - 1] - f[k + 1]) / den
            dt = t[k + 1] - t[k]
            return float(f[k] - 0.25 * (f[k - 1] - f[k + 1]) * s), float(t[k] + s * dt)
    return float(f[k]), float(t[k])


SCENES = {1: "rising_bubble", 2: "rising_bubble_case2", "3d": "rising_bubble_3d"}


def run_bubble(h: float, t_end: float = 3.0, sample: float = 0.05, case: int = 1, dt: float | None = None,
               device: str = "cpu", **physics) -> dict:
    from pntwrks_warp.scene import load_scene

    scene = load_scene(SCENES[case])
    scene.time.dt = dt  # None: from the stability limits
    sim, rows, cost = sampled_run(scene, h, t_end, sample,
                                  lambda s: (s.model.t, s.model.phase_diagnostics()), device=device, **physics)
    m, d = sim.model, rows[-1][1]
    ts = [t for t, _ in rows]
    yc, vc = [r["phase_centroid"][-1] for _, r in rows], [r["phase_velocity"][-1] for _, r in rows]
    shape = "sphericity" if case == "3d" else "circularity"  # 3D: of the marching-cubes surface
    circ = [r[shape] for _, r in rows]
    area = [r["contour_volume" if case == "3d" else "contour_area"] for _, r in rows]
    vmax, tv = _vertex(ts, vc, int(np.argmax(vc)))
    neg = [-c for c in circ]
    cmin, tc = _vertex(ts, neg, int(np.argmax(neg)))
    ref = ADELSBERGER_2014["case1"] if case == "3d" else HYSING_2009[f"case{case}"]
    height = "centroid_z_at_t3" if case == "3d" else "centroid_y_at_t3"
    out = {"h": h, "inv_h": round(1 / h), "particles": m.n, **cost,
           "max_rise_velocity": vmax, "t_max_rise_velocity": tv, f"min_{shape}": -cmin, f"t_min_{shape}": tc,
           "centroid_y_end": yc[-1], "case": case, "phase_area": d["phase_area"],
           "series": {"t": ts, "y_c": yc, "V_c": vc, shape: circ, "area": area,
                      "top": [r["phase_hi"][-1] for _, r in rows], "rear": [r["phase_lo"][-1] for _, r in rows]}}
    if m.implicit:  # the semi-implicit viscous step's solves (physics.viscosity)
        out["viscous_solve"] = m.summary()["viscous_solve"]
    if abs(m.t - HYSING_2009["setup"]["t_end"]) < 1e-9:
        out["rel_error"] = {k: v / ref[k] - 1 for k, v in (("max_rise_velocity", vmax), (height, yc[-1]),
                                                           ("min_circularity", -cmin)) if k in ref}
    if case == "3d":
        out["curve_error"] = curve_error(ts, vc, yc, {**ref, "curve_y_c": ref["curve_z_c"],
                                                      "curve_t_y": ref["curve_t_z"]})
    if case == 2:  # the first maximum (t < 1.1; the reference's is at 0.75, its trough at 1.5), the second, the curve
        k1 = int(np.argmax([v if t < 1.1 else -np.inf for t, v in zip(ts, vc)]))
        out["max_rise_velocity_1"], out["t_max_rise_velocity_1"] = _vertex(ts, vc, k1)
        late = [k for k, t in enumerate(ts) if t > 1.5]
        if late and ts[-1] > 2.3:
            k2 = late[int(np.argmax([vc[k] for k in late]))]
            out["max_rise_velocity_2"], out["t_max_rise_velocity_2"] = _vertex(ts, vc, k2)
        out["curve_error"] = curve_error(ts, vc, yc, ref)
        for n in (1, 2):
            key = f"max_rise_velocity_{n}"
            if key in ref and key in out and m.t > (1.1 if n == 1 else 2.3):
                out.setdefault("rel_error", {})[key] = out[key] / ref[key] - 1
    return out


def curve_error(ts, vc, yc, ref) -> dict:
    """The run's V_c and y_c, interpolated linearly between its samples, at the reference curve's
    times up to the run's end: the largest absolute difference [m/s, m] and the largest relative
    V_c difference where the reference V_c is above 0.05 m/s."""
    t_ref, v_ref, ty_ref, y_ref = (np.asarray(ref[k], dtype=np.float64)
                                   for k in ("curve_t", "curve_V_c", "curve_t_y", "curve_y_c"))
    sel, sy = (t_ref > 0) & (t_ref <= ts[-1] + 1e-9), (ty_ref > 0.01) & (ty_ref <= ts[-1] + 1e-9)
    v, y = np.interp(t_ref[sel], ts, vc), np.interp(ty_ref[sy], ts, yc)
    big = v_ref[sel] > 0.05
    return {"t": t_ref[sel].tolist(), "V_c": v.tolist(), "V_c_ref": v_ref[sel].tolist(),
            "max_abs_V_c": float(np.max(np.abs(v - v_ref[sel]))) if sel.any() else None,
            "max_rel_V_c": float(np.max(np.abs(v[big] / v_ref[sel][big] - 1))) if big.any() else None,
            "max_abs_y_c": float(np.max(np.abs(y - y_ref[sy]))) if sy.any() else None}
