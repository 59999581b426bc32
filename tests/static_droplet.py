"""The static droplet case of ``tests/test_two_phase.py`` and ``benchmarks/bench_static_droplet.py``:
the built-in scene ``static_droplet`` (2D periodic unit box, droplet of phase 1, radius R = 0.25,
in phase 0, no gravity) run to a fixed time, with the measures of the benchmark:

- Laplace jump: mean pressure of the particles with r < R - 3 h minus that of r > R + 3 h (away
  from the band, where the smoothed colour varies), against Young-Laplace sigma / R;
- spurious current: max |U| over the particles, as the capillary number Ca = mu_0 max|U| / sigma
  (mu_0 = rho_0 nu, the outer phase's dynamic viscosity: one kinematic viscosity nu in both);
- each phase's area (particle volumes; exact: the particles keep theirs) and how far the
  droplet's particles moved (max displacement / h).
"""

from __future__ import annotations

import time

import numpy as np

R, CENTER = 0.25, 0.5


def run_droplet(h: float, densities, t_end: float, sigma: float = 1.0, nu: float = 0.01, **physics) -> dict:
    from pntwrks_warp.scene import load_scene
    from pntwrks_warp.simulation import Simulation

    sc = load_scene("static_droplet")
    sc.particles.spacing = h
    sc.time.t_end, sc.output.frames = t_end, 1
    sc.output.usd = sc.output.hdf5 = sc.output.png = False
    sc.physics.update(densities=list(densities), sigma=sigma, nu=nu, **physics)
    t0 = time.perf_counter()
    sim = Simulation(sc, device="cpu", progress=False)
    m = sim.model
    x0 = m.particles.positions().copy()
    steps = int(round(t_end / sim.dt))
    t1 = time.perf_counter()
    for _ in range(steps):
        m.step(sim.dt)
    m.check()
    wall = time.perf_counter() - t1
    x = m.particles.positions()
    p = m.output(["pressure"])["pressure"].astype(np.float64)
    ph = m.particles.get("phase")
    r = np.linalg.norm(x - CENTER, axis=1)
    jump = float(p[r < R - 3 * h].mean() - p[r > R + 3 * h].mean())
    exact = sigma / R
    umax = float(m.speed().max())
    d = x - x0
    d -= np.round(d)  # periodic unit box
    return {"h": h, "R_over_h": R / h, "densities": list(densities), "sigma": sigma, "nu": nu, "t_end": steps * sim.dt,
            "dt": sim.dt, "dt_limit_reason": sim.dt_limit_reason, "steps": steps, "jump": jump, "jump_exact": exact,
            "jump_rel_error": jump / exact - 1.0, "max_speed": umax, "capillary_number": densities[0] * nu * umax / sigma,
            "max_displacement_h": float(np.linalg.norm(d, axis=1).max() / h),
            "phase1_particles": int((ph == 1).sum()), "step_ms": 1e3 * wall / max(steps, 1),
            "setup_s": t1 - t0, **{f"physics_{k}": v for k, v in physics.items()}}
