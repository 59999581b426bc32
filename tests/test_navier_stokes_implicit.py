"""Semi-implicit (Crank-Nicolson) viscosity of the Navier-Stokes projection model
(``physics.viscosity``, pntwrks_warp.models.navier_stokes): the low-Re Poiseuille start-up beyond
the explicit viscous limit against the series solution, the measured order in time, the
incremental projection (Taylor-Green) and Neumann velocity rows (pressure outflow) under the
implicit step, and the 'auto' choice."""

import math

import numpy as np
import pytest

from pntwrks_warp.scene import load_scene, parse_scene
from pntwrks_warp.simulation import Simulation
from test_navier_stokes import CHANNEL, NU, _channel_exact, _run, _sim


def _poiseuille_error(h, viscosity, dt=None, t_end=0.5, frames=10):
    """Largest |u - series| over the frames of the scene poiseuille_stokes (nu = 1, f = 8: steady
    peak 1 m/s), and the Simulation."""
    sim = _sim("poiseuille_stokes", h, t_end, frames=frames, physics={"viscosity": viscosity},
               time={"dt": dt} if dt else None)
    m, err = sim.model, 0.0
    for _ in range(frames):
        for _ in range(sim.steps_per_frame):
            m.step(sim.dt)
        m.check()
        x, vel = m.particles.positions(), m.output(["velocity"])["velocity"]
        err = max(err, np.abs(vel[:, 0] - _channel_exact("poiseuille", x[:, 1], m.t, 1.0, 8.0)).max())
    return err, sim


def test_low_re_poiseuille_beyond_the_explicit_limit():
    """Poiseuille start-up at Re 1 (scene poiseuille_stokes, h = 1/30, to t = 0.5) against the
    series solution (Pozrikidis 2011, as in test_navier_stokes): the explicit run below its
    viscosity-bound limit 6.5e-4 (dt 5.8e-4, time.safety) and the Crank-Nicolson run at dt 7.1e-3,
    11x that limit (the CFL limit 8.3e-3, which alone remains). Measured largest error over 10
    frames: explicit 9.0e-4, implicit 7.5e-4 (the space error dominates both); 860 against 70
    steps, 4.4 BiCGSTAB iterations per viscous solve."""
    e_exp, s_exp = _poiseuille_error(1 / 30, "explicit")
    lim_exp = s_exp.dt_limit
    assert "viscosity" in s_exp.dt_limit_reason
    e_imp, s_imp = _poiseuille_error(1 / 30, "implicit")
    assert "viscosity" not in s_imp.dt_limit_reason and "CFL" in s_imp.dt_limit_reason
    assert s_imp.dt >= 10 * lim_exp, (s_imp.dt, lim_exp)
    assert e_imp <= 1.1 * e_exp, (e_imp, e_exp)
    assert s_imp.model.summary()["viscous_solve"]["iterations_mean"] < 20


def test_crank_nicolson_is_second_order_in_time():
    """Fixed points (poiseuille_stokes, h = 1/20), t = 0.1 (the start-up transient), against a
    run of 256 steps: steps of 0.0125 (the implicit limit, 8.7x the explicit one), 0.00625,
    0.003125. Measured differences 4.7e-4, 1.17e-4, 2.9e-5: slopes 2.01, 2.02 (CNAB2; the
    advection vanishes in this parallel flow, so this is the viscous step's order)."""
    T = 0.1

    def run(n):
        sim = _sim("poiseuille_stokes", 1 / 20, T, frames=1, time={"dt": T / n})
        for _ in range(sim.steps_per_frame):
            sim.model.step(sim.dt)
        return sim.model.output(["velocity"])["velocity"][:, 0]

    ref = run(256)
    errs = [np.abs(run(n) - ref).max() for n in (8, 16, 32)]
    slopes = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    assert np.all(slopes > 1.8), (errs, slopes)


def test_taylor_green_incremental_projection_with_implicit_viscosity():
    """Taylor-Green Re 100 (Taylor & Green 1937: KE decays as exp(-16 pi^2 nu t)), lattice
    h = 1/16, t = 0.5, incremental projection (grad p^n in the Helmholtz right-hand side): the
    implicit run's decay error within 1.5x the explicit run's (measured 5.75e-3 and 5.68e-3, the
    same CFL-bound dt) and the projection as divergence-free as the explicit one (max |div U| h /
    max |U| measured 1.72e-4 for both at this coarse h)."""
    errs, div = {}, {}
    for visc in ("explicit", "implicit"):
        sim = _sim("taylor_green", 1 / 16, 0.5, frames=2, physics={"viscosity": visc}, method="lattice")
        assert sim.model.projection == "incremental"
        ke0 = sim.model.diagnostics()["kinetic_energy"]
        d = _run(sim)[-1]
        errs[visc] = abs(d["kinetic_energy"] / ke0 / math.exp(-16 * math.pi**2 * NU * sim.model.t) - 1)
        div[visc] = d["divergence_relative"]
    assert errs["implicit"] < 1.5 * errs["explicit"], errs
    assert div["implicit"] < 1.1 * div["explicit"] and d["viscous_iterations_mean"] >= 1, div


def test_implicit_channel_with_neumann_outflow_rows():
    """The inflow / pressure-outflow channel of test_navier_stokes (parabola in, du/dn = 0 and
    p = 0 out: the Helmholtz matrix carries the velocity's Neumann rows) with implicit viscosity:
    exact steady solution u = 4 y (1 - y), dp/dx = -8 nu. Measured at t = 0.5 (45 steps of the
    CFL-bound dt): dp/dx = -0.3986, interior |u - parabola| <= 8.5e-3 (explicit: -0.4001, 7.2e-3)."""
    sc = parse_scene(CHANNEL.replace("nu = 0.05", 'nu = 0.05\nviscosity = "implicit"'))
    sim = Simulation(sc, device="cpu", progress=False)
    m = sim.model
    assert m.implicit
    _run(sim)
    x, p = m.particles.positions(), m.output(["pressure"])["pressure"]
    u = m.output(["velocity"])["velocity"][:, 0]
    inner = (x[:, 0] > 0.2) & (x[:, 0] < 1.8)
    assert np.polyfit(x[inner, 0], p[inner], 1)[0] == pytest.approx(-8 * 0.05, rel=0.01)
    assert np.abs(u - 4 * x[:, 1] * (1 - x[:, 1]))[m.particles.get("tags") == 0].max() < 1.5e-2


@pytest.mark.parametrize("name,h,expected", [("poiseuille_stokes", 1 / 40, "implicit"), ("poiseuille_stokes", 1 / 20, "explicit"),
                                             ("cavity", 1 / 16, "explicit"),
                                             ("taylor_green", 1 / 16, "explicit")])
def test_auto_viscosity_choice(name, h, expected):
    """'auto' takes the implicit step where the explicit limit is below 1/10 of the implicit one
    (poiseuille_stokes at h = 1/40: 3.7e-4 against 6.25e-3, 17x), else the explicit one
    (poiseuille_stokes at h = 1/20: 1.44e-3 against 1.25e-2, 8.7x, where the two runs took the
    same time, 1.4 and 1.5 s; the Re 100 cavity and Taylor-Green, whose limits are set by the CFL
    number and the upwind term either way)."""
    sc = load_scene(name)
    sc.particles.spacing = h
    sc.physics["viscosity"] = "auto"
    sc.output.usd = sc.output.hdf5 = sc.output.png = False
    m = Simulation(sc, device="cpu", progress=False).model
    assert m.viscosity == expected
    assert m.summary()["viscosity"] == expected


def test_implicit_restart_is_bit_exact(tmp_path):
    """A poiseuille_stokes run cut at frame 2 and restarted from its file ends bit for bit as the
    uninterrupted run (the viscous solves warm-start from the state itself, their counters are
    restart state)."""
    from test_restart import _assert_identical_runs, _interrupted_and_restarted

    def make():
        s = load_scene("poiseuille_stokes")
        s.particles.spacing = 1 / 20
        s.time.t_end, s.output.frames = 0.1, 4
        s.output.png = s.output.usd = False
        return s

    full, part, whole, again = _interrupted_and_restarted(make, tmp_path, "cpu", stop_frame=2)
    for s in (whole, again):  # measured times, not results
        s["pressure_solve"].pop("seconds")
        s["viscous_solve"].pop("seconds")
    _assert_identical_runs(full, part, whole, again)


def test_implicit_keys_with_explicit_viscosity_are_refused():
    """physics.viscous_theta / viscous_tol would be silently ignored by the explicit step: refused
    naming the key."""
    from pntwrks_warp.errors import InvalidSceneError

    for key, value in (("viscous_theta", 1.0), ("viscous_tol", 1e-6)):
        with pytest.raises(InvalidSceneError, match=f"physics.{key} is used by the implicit"):
            _sim("poiseuille", 1 / 20, 0.1, physics={key: value})
