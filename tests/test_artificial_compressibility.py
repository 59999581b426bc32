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
    (1982), Tables I and II (u on x = 0.5, v on y = 0.5, 17 points each). Lattice h = 1/16,
    beta 3, steady_tol 2e-3: converged at step MEASURED; largest deviation as a fraction of the
    lid speed u MEASURED, v MEASURED (the projection at this h: 0.0172, 0.0154); bounds 1.5x."""
    sim = _sim("cavity_ac", 1 / 16, 30.0, frames=15, physics={"steady_tol": 2e-3})
    m = sim.model
    _run(sim)
    assert m.converged_at is not None
    u, v = _centrelines(m)
    du, dv = np.abs(u - GHIA_U[100]).max(), np.abs(v - GHIA_V[100]).max()
    assert du < 0.032 and dv < 0.037, (du, dv)
    s = m.summary()["steady"]
    assert s["converged"] and s["residual_history"][-1][2] < 2e-3 and s["residual_history"][-1][3] < 2e-3


def test_taylor_green_converges_at_second_order():
    """Taylor-Green vortex at Re 100 (Taylor & Green 1937; max |U| decays as exp(-8 pi^2 nu t)),
    t = 1, lattices h = 1/16 and 1/24, beta = 20 so that the O(1/beta^2) compressibility error
    stays below the spatial one, no upwind term (as the projection's convergence test). Measured
    errors MEASURED, slope MEASURED."""
    e1, _ = _taylor_green(16, 1.0, beta=20.0, upwind=0.0)
    e2, _ = _taylor_green(24, 1.0, beta=20.0, upwind=0.0)
    slope = math.log(e1 / e2) / math.log(24 / 16)
    assert slope > 1.6, (e1, e2, slope)
    assert e2 < 0.025


def test_divergence_falls_as_inverse_beta_squared():
    """In a transient flow div U = -(dp/dt) / C^2, so at fixed h the divergence falls as
    1/beta^2: Taylor-Green h = 1/16, t = 0.5, beta 5 and 10: max |div U| h / max |U| measured
    MEASURED and MEASURED (ratio MEASURED against 4), and the Mach-like number max |U| / C is
    1/beta at the start."""
    _, d5 = _taylor_green(16, 0.5, beta=5.0)
    _, d10 = _taylor_green(16, 0.5, beta=10.0)
    ratio = d5["divergence_relative"] / d10["divergence_relative"]
    assert 3.0 < ratio < 5.0, ratio
    assert d10["mach"] < 0.1 + 1e-9


def test_acoustic_time_step_limit():
    """The step is limited by the acoustic CFL h / (V + C): dt = 0.9x the limit runs bounded,
    1.1x is refused naming the limit."""
    sim = _sim("taylor_green_ac", 1 / 16, 0.1)
    lim, why = sim.dt_limit, sim.dt_limit_reason
    assert "acoustic" in why and lim == pytest.approx(0.25 / 16 / (1 + 5.0))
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
    """The same code in 3D: the Taylor-Green vortex extruded along z (w = 0 exactly), h = 1/8,
    t = 0.25: the decay of max |U| within 2 % and w stays 0."""
    sc = parse_scene("""
[scene]
model = "artificial_compressibility"
dim = 3
dtype = "float64"
[domain]
hi = [1.0, 1.0, 0.25]
periodic = [true, true, true]
[particles]
method = "lattice"
spacing = 0.125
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
    assert abs(d["max_speed"] / s0 / math.exp(-8 * math.pi**2 * NU * sim.model.t) - 1) < 0.02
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
