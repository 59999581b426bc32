"""A scene run on the CPU to ``t_end`` at spacing h, sampled every ``every`` s of simulated time
by a function of the simulation (shared by the rising-bubble and Rayleigh-Taylor cases,
``tests/rising_bubble.py`` and ``tests/rayleigh_taylor.py``)."""

from __future__ import annotations

import time


def sampled_run(scene, h: float, t_end: float, every: float, sample, device: str = "cpu", **physics):
    """``(sim, rows, cost)``: ``rows`` the samples ``sample(sim)`` at the start, every ``every`` s
    and at the end (the step watch read at each); ``cost`` the dt, its limit, the steps, and the
    set-up and stepping wall times [s]."""
    from pntwrks_warp.simulation import Simulation

    scene.particles.spacing = h
    scene.time.t_end, scene.output.frames = t_end, 1
    scene.output.usd = scene.output.hdf5 = scene.output.png = False
    scene.physics.update(physics)
    t0 = time.perf_counter()
    sim = Simulation(scene, device=device, progress=False)
    m = sim.model
    steps = int(round(t_end / sim.dt))
    per = max(1, int(round(every / sim.dt)))
    t1 = time.perf_counter()
    rows = [sample(sim)]
    for k in range(1, steps + 1):
        m.step(sim.dt)
        if k % per == 0 or k == steps:
            m.check()
            rows.append(sample(sim))
    wall = time.perf_counter() - t1
    cost = {"dt": sim.dt, "dt_limit_reason": sim.dt_limit_reason, "steps": steps, "t_end": m.t, "wall_s": wall,
            "setup_s": t1 - t0, "step_ms": 1e3 * wall / max(steps, 1)}
    return sim, rows, cost
