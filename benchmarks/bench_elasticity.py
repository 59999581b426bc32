"""Run time against error of the linear-elasticity model (pntwrks_warp.models.elasticity):

- the Gray, Monaghan & Swift (2001) oscillating plate (L = 0.2 m, H = 0.02 m, clamped at x = 0,
  plane strain, first-mode velocity), its period from the tip's zero crossings over 1.1 periods
  against Euler-Bernoulli thin-plate theory T = 2 pi / omega, omega^2 = E H^2 k^4 / (12 rho (1 -
  nu^2)), kL = 1.875 (which neglects shear and rotary inertia: a ~1 % longer true period at
  H/L = 0.1), at H/h = cells; the total energy over the run; ms per step;
- the Kirsch plate with a hole (static solve, quarter plate [0, 4a]^2, exact Kirsch traction
  outside): the stress concentration factor sigma_xx(0, a) / S against 3 and the rms stress
  error, at a/h = per-radius;
- optionally (--energy-periods) a long undamped free vibration at H/4: the energy drift;
- optionally (--modes) the dense eigen-analysis of the semi-discrete plate: the growth rate of
  its fastest-growing mode without and with the Rayleigh stiffness damping;
- optionally (--throughput) ms per step of a float32 plate of about N points (the issue asks for
  1e6 on an H100: ``--device cuda:0 --cells --per-radius --throughput 1000000``).

    python benchmarks/bench_elasticity.py [--cells 4 6 8 10] [--per-radius 8 16 32] [--device cpu]
        [--energy-periods 10] [--modes 4 6 8] [--throughput 100000 1000000] [--name elasticity_cpu]

Writes benchmarks/results/NAME.json (records, no assertions).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(ROOT / "tests"))
from common import machine, write_json  # noqa: E402

import numpy as np  # noqa: E402
import warp as wp  # noqa: E402

from elastic_scenes import A, S, kirsch_scene, kirsch_stress, plate_period, plate_scene  # noqa: E402
from pntwrks_warp.simulation import Simulation  # noqa: E402


def plate(cells: int, periods: float, device: str, samples_per_period: int = 400) -> dict:
    t0 = time.perf_counter()
    sim = Simulation(plate_scene(cells, periods=periods), device=device, out=None, progress=False)
    m = sim.model
    setup = time.perf_counter() - t0
    x = m.particles.x.numpy().astype(np.float64)
    tip = int(np.argmin(np.hypot(x[:, 0] - 0.2, x[:, 1])))
    steps = int(round(sim.scene.time.t_end / sim.dt))
    graph = m.capture(sim.dt, strict=False) if wp.get_device(device).is_cuda else None
    every = max(2, int(plate_period() / sim.dt / samples_per_period) // 2 * 2)
    ts, us, es = [0.0], [0.0], [m.energy()]
    run_s, done = 0.0, 0
    while done < steps:
        k = min(every, steps - done)
        t1 = time.perf_counter()
        if graph is not None:
            graph.run(k)
        else:
            for _ in range(k):
                m.step(sim.dt)
        wp.synchronize_device(device)
        run_s += time.perf_counter() - t1
        done += k
        ts.append(m.t)
        us.append(float(m.integrator.y.numpy()[m.n + tip]))
        es.append(m.energy())
    m.check()
    ts, us, es = np.array(ts), np.array(us), np.array(es)
    i = np.flatnonzero(np.sign(us[1:]) != np.sign(us[:-1]))
    i = i[us[i] != 0]
    tc = ts[i] - us[i] * (ts[i + 1] - ts[i]) / (us[i + 1] - us[i])
    T = 2 * float(np.mean(np.diff(tc)))
    ref = plate_period()
    rel = (es - es[0]) / es[0]
    return {"cells_across_H": cells, "points": m.n, "dt": sim.dt, "dt_limit": sim.dt_limit, "steps": steps,
            "period": T, "period_theory": ref, "period_ratio": T / ref, "period_error": abs(T / ref - 1),
            "tip_amplitude_m": float(np.abs(us).max()), "energy_change_final": float(rel[-1]),
            "energy_range": float(rel.max() - rel.min()), "rayleigh_beta_s": m.beta, "setup_s": setup,
            "run_s": run_s, "ms_per_step": 1e3 * run_s / steps, "graph": graph is not None}


def kirsch(per_radius: int, device: str) -> dict:
    t0 = time.perf_counter()
    sim = Simulation(kirsch_scene(per_radius), device=device, out=None, progress=False)
    m = sim.model
    t1 = time.perf_counter()
    m.step(1.0)
    solve = time.perf_counter() - t1
    x = m.particles.x.numpy().astype(np.float64)[:, :2]
    k = int(np.argmin(np.hypot(x[:, 0], x[:, 1] - A)))
    s = m.stress()
    ex = np.stack(kirsch_stress(x[:, 0], x[:, 1]), axis=1)
    scf = float(s[k, 0] / S)
    return {"a_over_h": per_radius, "points": m.n, "unknowns": m.m, "scf": scf, "scf_error": abs(scf - 3) / 3,
            "rms_stress_error": float(np.sqrt(np.mean((s - ex) ** 2)) / S),
            "max_stress_error": float(np.abs(s - ex).max() / S), "iterations": m.info.iterations,
            "residual": m.info.residual, "setup_s": t1 - t0, "solve_s": solve, "total_s": time.perf_counter() - t0}


def throughput(points: int, device: str, steps: int = 40) -> dict:
    """ms per step of the plate with about ``points`` points (H/h = sqrt(points / 10): the
    plate is 10 H long), float32, replayed as graphs on CUDA; set-up (lists, weights, the
    power iteration of the dt limit) timed apart."""
    cells = max(4, int(round((points / 10) ** 0.5)))
    t0 = time.perf_counter()
    sim = Simulation(plate_scene(cells, periods=1.0, dtype="float32"), device=device, out=None, progress=False)
    m = sim.model
    setup = time.perf_counter() - t0
    graph = m.capture(sim.dt, strict=False) if wp.get_device(device).is_cuda else None

    def run(k):
        if graph is not None:
            graph.run(k)
        else:
            for _ in range(k):
                m.step(sim.dt)
        wp.synchronize_device(device)

    run(4)
    t1 = time.perf_counter()
    run(steps)
    dt = time.perf_counter() - t1
    m.check()
    return {"points": m.n, "cells_across_H": cells, "setup_s": setup, "steps": steps, "ms_per_step": 1e3 * dt / steps,
            "graph": graph is not None, "sweeps": m.params.sweeps}


def modes(cells: int) -> dict:
    """The semi-discrete plate's eigenvalues (dense: the static matrix, boundary rows eliminated
    exactly, divided by rho), and the largest growth rate Re s of u'' = lam (u + beta u'), s^2 -
    lam beta s - lam = 0, for beta = 0, the default and fractions of it: > 0 means a growing mode."""
    from pntwrks_warp import linear

    sim = Simulation(plate_scene(cells), device="cpu", out=None, progress=False)
    m = sim.model
    A, _ = m.assemble()
    K = linear.to_scipy(A).toarray()
    bc = np.zeros(m.m, bool)
    for a in range(m.particles.dim):
        bc[a * m.n + m._rows_np] = True
    i, b = np.flatnonzero(~bc), np.flatnonzero(bc)
    lam = np.linalg.eigvals((K[np.ix_(i, i)] - K[np.ix_(i, b)] @ np.linalg.solve(K[np.ix_(b, b)], K[np.ix_(b, i)]))
                            / m.params.rho)

    def growth(beta):
        d = np.sqrt((lam * beta) ** 2 + 4 * lam + 0j)
        return float(max(((lam * beta + d) / 2).real.max(), ((lam * beta - d) / 2).real.max()))

    return {"cells_across_H": cells, "unknowns": int(i.size), "lam_abs_max": float(np.abs(lam).max()),
            "omega2_power_iteration": m.omega2(), "lam_real_max": float(lam.real.max()),
            "lam_imag_abs_max": float(np.abs(lam.imag).max()), "beta_default_s": m.beta,
            "growth_rate": {"0": growth(0.0), "default": growth(m.beta), "default/4": growth(m.beta / 4),
                            "default/10": growth(m.beta / 10)}}


def slopes(rows, key, h_key, inverse=True):
    out = []
    for a, b in zip(rows, rows[1:]):
        r = b[h_key] / a[h_key] if inverse else a[h_key] / b[h_key]
        out.append(float(np.log(a[key] / b[key]) / np.log(r)) if a[key] > 0 and b[key] > 0 else None)
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--cells", type=int, nargs="*", default=[4, 6, 8, 10])
    ap.add_argument("--per-radius", type=int, nargs="*", default=[8, 16, 32])
    ap.add_argument("--periods", type=float, default=1.1)
    ap.add_argument("--energy-periods", type=float, default=0.0)
    ap.add_argument("--modes", type=int, nargs="*", default=[], help="cells across H of the dense eigen-analysis")
    ap.add_argument("--throughput", type=int, nargs="*", default=[], help="point counts of the ms-per-step runs")
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--name", default=None)
    a = ap.parse_args()
    wp.init()
    name = a.name or f"elasticity_{a.device.replace(':', '')}"
    rec = {"machine": machine(a.device), "plate": [], "kirsch": []}
    for c in a.cells:
        r = plate(c, a.periods, a.device)
        rec["plate"].append(r)
        print(f"plate H/{c}: {r['points']} points, T/T_theory = {r['period_ratio']:.4f}, {r['ms_per_step']:.2f} ms/step, "
              f"{r['run_s']:.1f} s, energy {r['energy_change_final']:+.2e}", flush=True)
    rec["plate_period_error_slopes"] = slopes(rec["plate"], "period_error", "cells_across_H")
    for n in a.per_radius:
        r = kirsch(n, a.device)
        rec["kirsch"].append(r)
        print(f"kirsch a/h = {n}: {r['points']} points, SCF {r['scf']:.4f} (error {r['scf_error']:.2e}), rms "
              f"{r['rms_stress_error']:.2e}, {r['iterations']} iterations, {r['total_s']:.1f} s", flush=True)
    rec["kirsch_scf_error_slopes"] = slopes(rec["kirsch"], "scf_error", "a_over_h")
    rec["kirsch_rms_error_slopes"] = slopes(rec["kirsch"], "rms_stress_error", "a_over_h")
    if a.energy_periods > 0:
        r = plate(4, a.energy_periods, a.device)
        rec["energy_long_run"] = r
        print(f"energy over {a.energy_periods:g} periods at H/4: final {r['energy_change_final']:+.3e}, range "
              f"{r['energy_range']:.3e}", flush=True)
    rec["modes"] = []
    for c in a.modes:
        r = modes(c)
        rec["modes"].append(r)
        print(f"modes H/{c}: growth rate beta = 0: {r['growth_rate']['0']:.3g} 1/s, default beta: "
              f"{r['growth_rate']['default']:.3g}, /4: {r['growth_rate']['default/4']:.3g}, /10: "
              f"{r['growth_rate']['default/10']:.3g}", flush=True)
    rec["throughput"] = []
    for n in a.throughput:
        r = throughput(n, a.device)
        rec["throughput"].append(r)
        print(f"throughput: {r['points']} points, {r['ms_per_step']:.3f} ms/step (set-up {r['setup_s']:.1f} s)", flush=True)
    print(write_json(name, rec))


if __name__ == "__main__":
    main()
