"""Stability stress of the fluid models (issue 23): for the Navier-Stokes projection model
(Taylor-Green, periodic; the lid-driven cavity, walls; with explicit and implicit viscosity) and
WCSPH (a small dam break), a run at 0.9x the Simulation's stability limit stays within the
physical bound of its kinetic energy; a time.dt beyond the limit is refused with a
StabilityError naming the limit; with time.force_dt a blow-up is stopped with a StabilityError
or NonFiniteError naming the dt, the limit and force_dt, never a crash inside a kernel or a
silent wrong answer.

Measured margins (coarse points as here): both models' limits are conservative. Forced runs at
3x and 5x the limit stay bounded (Taylor-Green h = 1/16 to t = 2: KE decay error 7.3 % at 0.9x,
8.3 % at 3x, 10.2 % at 5x, 13 % at 7x; the growth watch stops 8x; the cavity alike; the WCSPH dam
break bounded to 5x, stopped by the density watch at 8x), so the runs that must be stopped are
taken at 10x and 20x. The implicit Poiseuille start-up (no advection in a parallel flow) stays
bounded at 30x its CFL limit: Crank-Nicolson is unconditionally stable there."""

import math

import numpy as np
import pytest

from pntwrks_warp.errors import NonFiniteError, StabilityError
from test_models_wcsph import sim_of
from test_navier_stokes import NU, _sim

H = 1 / 16


def _limit(name, viscosity="explicit", h=H):
    sim = _sim(name, h, 0.1, physics={"viscosity": viscosity})
    return sim.dt_limit, sim.dt_limit_reason


def _frames(name, k, steps, frames=4, viscosity="explicit", h=H):
    """Run ``steps`` steps at ``k`` x the limit (time.force_dt where k > 1), checking at each of
    ``frames`` frames; the diagnostics of the start and of every frame."""
    lim, _ = _limit(name, viscosity, h)
    dt = k * lim
    sim = _sim(name, h, steps * dt, frames=frames, physics={"viscosity": viscosity},
               time={"dt": dt, **({"force_dt": True} if k > 1 else {})})
    m = sim.model
    out = [m.diagnostics()]
    for _ in range(frames):
        for _ in range(sim.steps_per_frame):
            m.step(sim.dt)
        m.check()
        out.append(m.diagnostics())
    return out, sim


@pytest.mark.parametrize("viscosity", ["explicit", "implicit"])
def test_taylor_green_at_0_9x_decays(viscosity):
    """Taylor-Green Re 100 (Taylor & Green 1937), 60 steps at 0.9x the limit (t = 0.86): the
    kinetic energy decays at every frame (the energy inequality of unforced periodic flow,
    dKE/dt = -nu ||grad U||^2), and follows exp(-16 pi^2 nu t) to the coarse points' error
    (measured KE / exact 1.000, 1.003, 1.008, 1.015 at the frames: jittered h = 1/16
    under-dissipates slightly)."""
    ds, sim = _frames("taylor_green", 0.9, 60, viscosity=viscosity)
    ke = np.array([d["kinetic_energy"] for d in ds])
    assert np.all(np.diff(ke) < 0), ke
    exact = ke[0] * np.exp(-16 * math.pi**2 * NU * np.array([d["t"] for d in ds]))
    assert np.all(np.abs(ke / exact - 1) < 0.05), ke / exact


def test_cavity_at_0_9x_stays_within_the_lid_speed():
    """Re 100 cavity (h = 1/16), 60 steps at 0.9x the limit (t = 0.84, the spin-up): max |U| never
    passes the lid speed 1 m/s (the flow is driven by the lid alone) and the kinetic energy stays
    below 1/2 |Omega| U_lid^2 = 0.5; finite divergence-free fields (measured max |U| = 1 on the
    lid, KE 0.0155 -> 0.028)."""
    ds, _ = _frames("cavity", 0.9, 60)
    for d in ds:
        assert d["max_speed"] <= 1.0 + 1e-9 and d["kinetic_energy"] < 0.5, d


@pytest.mark.parametrize("name,viscosity,h", [("taylor_green", "explicit", H), ("cavity", "explicit", H),
                                              ("taylor_green", "implicit", H),
                                              ("poiseuille_stokes", "implicit", 1 / 20)])
def test_beyond_the_limit_is_refused_naming_it(name, viscosity, h):
    """time.dt = 1.1x the limit without time.force_dt: StabilityError before any step, naming
    the limit and what sets it (implicit viscosity: the CFL number, not the viscosity)."""
    lim, why = _limit(name, viscosity, h)
    with pytest.raises(StabilityError, match="exceeds the stability limit") as e:
        _sim(name, h, 0.1, physics={"viscosity": viscosity}, time={"dt": 1.1 * lim})
    assert why.split(":")[0] in str(e.value)
    if viscosity == "implicit":
        assert "viscosity nu" not in why


@pytest.mark.parametrize("name,viscosity,k", [("taylor_green", "explicit", 10), ("taylor_green", "explicit", 20),
                                              ("cavity", "explicit", 10), ("cavity", "explicit", 20),
                                              ("taylor_green", "implicit", 40), ("cavity", "implicit", 20)])
def test_forced_blow_up_is_detected_and_named(name, viscosity, k):
    """time.force_dt far beyond the limit: the growth watch (StabilityError) or the blow-up watch
    (NonFiniteError) stops the run within 40 steps, the message naming the dt's multiple of the
    limit and force_dt (measured: stopped at steps 5-10). With implicit viscosity only the
    advection is explicit and the runs go further before they break: Taylor-Green stays bounded
    at 10x and 20x (but see test_forced_implicit_taylor_green_is_wrong_not_stopped), the cavity at
    10x (KE 0.038 at t = 6 against 0.0366 steady)."""
    with pytest.raises((StabilityError, NonFiniteError)) as e:
        _frames(name, k, 40, frames=8, viscosity=viscosity)
    msg = str(e.value)
    assert "x the stability limit" in msg and ("force_dt" in msg or "likely cause" in msg), msg


def test_forced_3x_stays_bounded_and_decaying():
    """Not every forced run blows up (the limit is conservative, module docstring): Taylor-Green
    at 3x the limit for 40 steps is neither stopped nor growing (KE decays at every frame)."""
    ds, _ = _frames("taylor_green", 3, 40)
    ke = np.array([d["kinetic_energy"] for d in ds])
    assert np.all(np.diff(ke) < 0), ke


def test_implicit_start_up_far_beyond_its_cfl_limit():
    """poiseuille_stokes (implicit viscosity, a parallel flow without advection) at 30x its CFL
    limit (dt = 0.375 s, the whole transient in a step) for 40 steps: bounded under both weights.
    Backward Euler (viscous_theta = 1, L-stable) approaches the steady peak f H^2 / (8 nu) = 1 m/s
    from below as the exact start-up does; Crank-Nicolson overshoots it (measured max |u| =
    1.0074 at the first frame, then 1.0010, 0.9997: its amplification -> -1 on the stiff modes),
    which is why viscous_theta exists."""
    ds, sim = _frames("poiseuille_stokes", 30, 40, viscosity="implicit", h=1 / 20)
    cn = [d["max_speed"] for d in ds]
    assert max(cn) < 1.05 and abs(cn[-1] - 1) < 2e-3, cn
    lim = sim.dt_limit
    be = _sim("poiseuille_stokes", 1 / 20, 40 * 30 * lim, frames=4, physics={"viscous_theta": 1.0},
              time={"dt": 30 * lim, "force_dt": True})
    for _ in range(4):
        for _ in range(be.steps_per_frame):
            be.model.step(be.dt)
        be.model.check()
        assert be.model.diagnostics()["max_speed"] <= 1.0 + 1e-9


def _dam(*extra):
    return sim_of("dam_break", "particles.spacing=0.005715", "time.t_end=0.1", "output.frames=4", *extra)


def test_wcsph_dam_break_limits():
    """WCSPH dam break (a = 10 dx; the hydrostatic tank's own cases are in test_models_wcsph):
    at 0.9x the acoustic limit to t = 0.1 the mechanical energy KE + PE does not grow by more than
    the elastic energy the weakly-compressible column starts with (the hydrostatic compression,
    sum p^2 / (2 rho0 c0^2) V = rho0 g^2 H^3 a / (6 c0^2) = 0.012 J/m, released as the column
    falls; measured growth at most 0.0014 J/m at the first frame, then dissipated), and the
    kinetic energy stays below the potential energy released plus that; 1.1x is refused naming
    the acoustic limit; force_dt at 10x is stopped by the density watch naming the multiple of
    the limit (measured at 8x: step 27; at 3x and 5x it stays bounded)."""
    lim = _dam().dt_limit
    sim = _dam(f"time.dt={0.9 * lim!r}")
    m = sim.model
    d0 = m.diagnostics()
    g, rho0, c0, H, a = 9.81, 1000.0, m.c0, 2 * 0.05715, 0.05715
    elastic = rho0 * g**2 * H**3 * a / (6 * c0**2)
    for _ in range(4):
        for _ in range(sim.steps_per_frame):
            m.step(sim.dt)
        m.check()
        d = m.diagnostics()
        assert d["energy"] <= d0["energy"] + elastic, (d["energy"] - d0["energy"], elastic)
        assert d["kinetic_energy"] <= d0["potential_energy"] - d["potential_energy"] + elastic, d
    with pytest.raises(StabilityError, match="exceeds the stability limit .*acoustic"):
        _dam(f"time.dt={1.1 * lim!r}")
    sim = _dam(f"time.dt={10 * lim!r}", "time.force_dt=true")
    with pytest.raises((StabilityError, NonFiniteError)) as e:
        sim.run()
    assert "x the stability limit" in str(e.value) and "force_dt" in str(e.value), str(e.value)


def _taylor_green_jittered(k, t_end, projection="auto", h=H, frames=8):
    lim = _limit("taylor_green", h=h)[0]
    sim = _sim("taylor_green", h, t_end, frames=frames, physics={"projection": projection}, time={"dt": k * lim})
    for _ in range(frames):
        for _ in range(sim.steps_per_frame):
            sim.model.step(sim.dt)
        sim.model.check()
    return sim


def test_incremental_projection_on_jittered_points_is_stopped_not_silent():
    """A finding of this stress test: the shipped taylor_green scene (jittered points, 'auto' ->
    the incremental projection) is stable only at large steps. Below the limit the pressure
    iteration p += phi amplifies (per step, so the smaller dt, the sooner): measured at h = 1/16
    to t = 2, KE decay error 7.3 % at 0.9x the limit, 8.2 % at 0.7x, 36 % at 0.5x, and at 0.3x max
    |U| = 3.9 m/s by t = 1.6 (NaN by t = 5.6 unchecked); h = 1/32 at 0.3x grows from t = 1.2; the
    default 0.9x run grows from t = 4 on. The standard projection at 0.3x stays bounded (5.0 %).
    This is the increment form's known weakness with approximate projections (the module
    docstring, Almgren et al. 2000), not a time-step limit: the watch now names it (the kinetic
    energy of an unforced flow may not grow; the speed watch's message) instead of blaming dt."""
    with pytest.raises(StabilityError, match="incremental pressure correction") as e:
        _taylor_green_jittered(0.3, 1.6)
    assert "within the stability limit" in str(e.value) and "projection = 'standard'" in str(e.value)
    sim = _taylor_green_jittered(0.3, 1.6, projection="standard")  # the same steps, bounded and decaying
    assert sim.model.diagnostics()["kinetic_energy"] < sim.model.initial["kinetic_energy"]


@pytest.mark.slow
@pytest.mark.xfail(strict=True, reason="the incremental projection amplifies on jittered points (see above)")
def test_incremental_projection_on_jittered_points_stays_bounded_at_small_dt():
    """What should hold and does not yet: Taylor-Green on the scene's jittered points at 0.3x the
    limit to t = 2 (strict xfail: remove the mark once the projection is fixed)."""
    _taylor_green_jittered(0.3, 2.0, frames=10)
