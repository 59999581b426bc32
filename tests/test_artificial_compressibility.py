"""The artificial-compressibility Navier-Stokes model (pntwrks_warp.models.artificial_compressibility):
the Re 100 lid-driven cavity solved in pseudo-time against Ghia, Ghia & Shin (1982), the
Taylor-Green decay and its convergence in h, the divergence against beta, the acoustic time-step
limit, bad input, 3D and restart."""

import math

import numpy as np
import pytest

from pntwrks_warp.errors import InvalidSceneError, StabilityError
from pntwrks_warp.scene import load_scene, parse_scene
from pntwrks_warp.simulation import Simulation

from test_navier_stokes import GHIA_U, GHIA_V, _centrelines, _run

NU = 0.01


def _sim(name, h, t_end, frames=5, physics=None, time=None):
    sc = load_scene(name)
    sc.particles.spacing = h
    sc.time.t_end, sc.output.frames = t_end, frames
    sc.output.usd = sc.output.hdf5 = sc.output.png = False
    sc.physics.update(physics or {})
    for k, v in (time or {}).items():
        setattr(sc.time, k, v)
    return Simulation(sc, device="cpu", progress=False)


def _taylor_green(n, t_end, **physics):
    """Largest |max|U|(t) / max|U|(0) / exp(-8 pi^2 nu t) - 1| over the frames (the measure of
    benchmarks/bench_navier_stokes.py), and the last diagnostics."""
    sim = _sim("taylor_green_ac", 1.0 / n, t_end, frames=4, physics=physics)
    s0 = sim.model.diagnostics()["max_speed"]
    err, d = 0.0, None
    for d in _run(sim):
        err = max(err, abs(d["max_speed"] / s0 / math.exp(-8 * math.pi**2 * NU * d["t"]) - 1))
    return err, d


def test_cavity_re100_steady_matches_ghia():
    """Lid-driven cavity at Re 100 in pseudo-time (physics.steady) against Ghia, Ghia & Shin
    (1982), Tables I and II (u on x = 0.5, v on y = 0.5, 17 points each). Lattice h = 1/16
    (289 points), beta 3, pressure_dissipation 0.25, time.cfl 0.5, steady_tol 3e-3: measured
    converged at step 2840 (t = 19.9); largest deviation as a fraction of the lid speed u 0.0182,
    v 0.0206 (the
    projection at this h: 0.0172, 0.0154; h = 1/32: benchmarks/bench_artificial_compressibility.py);
    bounds 1.5x the measured values."""
    sim = _sim("cavity_ac", 1 / 16, 30.0, frames=15, physics={"steady_tol": 3e-3})
    m = sim.model
    _run(sim)
    assert m.converged_at is not None
    u, v = _centrelines(m)
    du, dv = np.abs(u - GHIA_U[100]).max(), np.abs(v - GHIA_V[100]).max()
    assert du < 0.028 and dv < 0.031, (du, dv)
    s = m.summary()["steady"]
    assert s["converged"] and max(s["residual_history"][-1][2:]) < 3e-3
    assert m.diagnostics()["max_change_u"] == 0.0  # after convergence the steps keep the state


def test_taylor_green_converges_at_second_order():
    """Taylor-Green vortex at Re 100 (Taylor & Green 1937; max |U| decays as exp(-8 pi^2 nu t)),
    t = 1, lattices h = 1/16 and 1/24, no upwind term (as the projection's convergence test).
    beta = 20 so that the compressibility error stays below the spatial one: at h = 1/32, t = 0.5
    the error fell from 6.0e-3 (beta 5) to 3.1e-3 (beta 10), a floor of about 0.094 / beta^2
    (2.4e-4 at beta 20). Measured errors 3.68e-2 and 1.69e-2, slope 1.92 (h = 1/32: 9.6e-3 with time.cfl 0.25)."""
    e1, _ = _taylor_green(16, 1.0, beta=20.0, upwind=0.0)
    e2, _ = _taylor_green(24, 1.0, beta=20.0, upwind=0.0)
    slope = math.log(e1 / e2) / math.log(24 / 16)
    assert slope > 1.6, (e1, e2, slope)
    assert e2 < 0.025


def test_divergence_falls_with_beta():
    """div U = -(dp/dt) / C^2: the part driven by the slowly decaying pressure falls as 1/beta^2,
    the acoustic waves radiated by the discrete initial imbalance (O(h^2) forces, velocity
    amplitude ~ force / C) as 1/beta. Taylor-Green h = 1/16 to t = 1, beta 5, 10, 20: the largest
    max |div U| h / max |U| over 10 frames measured 6.75e-3, 3.58e-3, 1.51e-3 (ratios 1.89,
    2.37: the acoustic part dominates at this h; at h = 1/32, time.cfl 0.25, 3.18e-3, 8.70e-4,
    3.15e-4, ratios 3.7 and 2.8). The Mach-like number max |U| / C starts at 1/beta."""
    divs = []
    for beta in (5.0, 10.0, 20.0):
        sim = _sim("taylor_green_ac", 1 / 16, 1.0, frames=10, physics={"beta": beta})
        assert sim.model.diagnostics()["mach"] == pytest.approx(1 / beta, rel=1e-6)
        divs.append(max(d["divergence_relative"] for d in _run(sim)))
    ratios = np.array(divs[:-1]) / np.array(divs[1:])
    assert np.all(ratios > 1.7), (divs, ratios)


def test_acoustic_time_step_limit():
    """The step is limited by the acoustic CFL h / (V + C): dt = 0.9x the limit runs bounded,
    1.1x is refused naming the limit."""
    sim = _sim("taylor_green_ac", 1 / 16, 0.1)
    lim, why = sim.dt_limit, sim.dt_limit_reason
    v = sim.model.diagnostics()["max_speed"]  # the velocity scale: max |U| of the initial lattice values
    assert "acoustic" in why and lim == pytest.approx(sim.scene.time.cfl / 16 / ((1 + 5.0) * v))
    ok = _sim("taylor_green_ac", 1 / 16, 40 * 0.9 * lim, frames=1, time={"dt": 0.9 * lim})
    d = _run(ok)[-1]
    assert d["max_speed"] <= 1.0 and np.isfinite(d["kinetic_energy"])
    with pytest.raises(StabilityError, match=r"time.dt .* exceeds the stability limit .*acoustic speed"):
        _sim("taylor_green_ac", 1 / 16, 0.1, time={"dt": 1.1 * lim})


BOX = """
[scene]
model = "artificial_compressibility"
[particles]
method = "lattice"
spacing = 0.125
boundary = true
[[boundary]]
tags = ["boundary"]
field = "u"
[[boundary]]
tags = ["boundary"]
field = "v"
"""


@pytest.mark.parametrize("extra,key", [
    ('[physics]\nbeta = 0.0\n', "physics.beta"),
    ('[physics]\nbeta = -2.0\n', "physics.beta"),
    ('[physics]\nsteady = true\nvelocity_scale = 1.0\n', "physics.steady"),
    ('', "physics.velocity_scale"),
    ('[physics]\nsteady_tol = 0.0\nvelocity_scale = 1.0\n', "physics.steady_tol"),
])
def test_bad_input_is_refused(extra, key):
    """beta <= 0, a steady run with nothing driving the flow, a flow at rest without a velocity
    scale (C would be 0), a zero tolerance: InvalidSceneError naming the key."""
    with pytest.raises(InvalidSceneError, match=key.replace(".", r"\.")):
        Simulation(parse_scene(BOX + extra), device="cpu", progress=False)


def test_taylor_green_3d():
    """The same code in 3D: the Taylor-Green vortex extruded along z (w = 0 exactly), h = 1/12
    (1728 points), t = 0.25: the decay error of max |U| measured 3.1e-3 (2D at this h: 4.6e-3),
    bound 2e-2; w stays 0."""
    sc = parse_scene("""
[scene]
model = "artificial_compressibility"
dim = 3
dtype = "float64"
[domain]
hi = [1.0, 1.0, 1.0]
periodic = [true, true, true]
[particles]
method = "lattice"
spacing = 0.08333333333333333
[neighbors]
support = 2.5
[initial]
u = "sin(2*pi*x)*cos(2*pi*y)"
v = "-cos(2*pi*x)*sin(2*pi*y)"
pressure = "0.25*(cos(4*pi*x) + cos(4*pi*y))"
[time]
t_end = 0.25
[output]
frames = 1
hdf5 = false
usd = false
""")
    sim = Simulation(sc, device="cpu", progress=False)
    s0 = sim.model.diagnostics()["max_speed"]
    d = _run(sim)[-1]
    err = abs(d["max_speed"] / s0 / math.exp(-8 * math.pi**2 * NU * sim.model.t) - 1)
    assert err < 0.02
    assert np.abs(sim.model.state["w"].numpy()).max() < 1e-12


def test_restart_is_bit_exact(tmp_path):
    """A steady-mode cavity run cut at frame 2 and restarted from its file ends bit for bit as the
    uninterrupted run (the residual history is restart state)."""
    from test_restart import _assert_identical_runs, _interrupted_and_restarted

    def make():
        s = load_scene("cavity_ac")
        s.particles.spacing = 1 / 8
        s.time.t_end, s.output.frames = 0.2, 4
        s.physics["steady_every"] = 5
        s.output.png = s.output.usd = False
        return s

    _assert_identical_runs(*_interrupted_and_restarted(make, tmp_path, "cpu", stop_frame=2))


def test_channel_velocity_inflow_pressure_outflow():
    """The projection test's channel (tests/test_navier_stokes.py CHANNEL): Poiseuille inflow
    u = 4 y (1 - y) at x = 0, no-slip walls, pressure outflow p = 0 with du/dn = 0 at x = 2, whose
    exact steady solution is the parabola with dp/dx = -8 nu (plane Poiseuille flow), solved in
    pseudo-time (steady_tol 5e-3; the outflow's Dirichlet pressure reflects the acoustic waves, so
    they decay slowly). Measured at h = 1/20: converged at step 3000 (t = 8.4), dp/dx = -0.3964
    against -0.4 (-0.4014 at t = 10 with the residuals at 4.5e-3), interior |u - parabola| <=
    5.8e-3 (the projection: 6.9e-3); bounds 2 % and 1.5e-2."""
    from test_navier_stokes import CHANNEL

    src = (CHANNEL.replace('model = "navier_stokes"', 'model = "artificial_compressibility"')
           .replace("nu = 0.05", "nu = 0.05\nsteady = true\nsteady_tol = 5e-3")
           .replace("t_end = 0.5", "t_end = 12.0").replace("frames = 1", "frames = 6"))
    sim = Simulation(parse_scene(src), device="cpu", progress=False)
    m = sim.model
    assert m._drift is None  # the outflow's Dirichlet rows fix the constant
    _run(sim)
    assert m.converged_at is not None
    x, p = m.particles.positions(), m.output(["pressure"])["pressure"]
    u = m.output(["velocity"])["velocity"][:, 0]
    tags = m.particles.get("tags")
    inner = (x[:, 0] > 0.2) & (x[:, 0] < 1.8)
    slope = np.polyfit(x[inner, 0], p[inner], 1)[0]
    dev = np.abs(u - 4 * x[:, 1] * (1 - x[:, 1]))[tags == 0].max()
    assert slope == pytest.approx(-8 * 0.05, rel=0.02)
    assert dev < 1.5e-2
    assert np.all(p[tags == m.particles.tag_names["xmax"]] == 0.0)


def test_graph_replay_is_identical():
    """The transient step has no host work (no linear solve, the drift removal a device
    reduction): replayed as recorded graphs (Warp records CPU graphs too) it gives the direct
    steps' state bit for bit. The steady mode's residual check blocks replay, and says so."""
    a = _sim("taylor_green_ac", 1 / 16, 0.1, frames=1)
    b = _sim("taylor_green_ac", 1 / 16, 0.1, frames=1, time={"graph": "on"})
    for _ in range(a.steps_per_frame):
        a.model.step(a.dt)
    b.graph.run(b.steps_per_frame)
    assert b.graph.replays > 0 and b.graph.blocked is None
    assert np.array_equal(a.model.integrator.y.numpy(), b.model.integrator.y.numpy())
    with pytest.raises(InvalidSceneError, match="physics.steady"):
        _sim("cavity_ac", 1 / 8, 0.1, frames=1, time={"graph": "on"})
