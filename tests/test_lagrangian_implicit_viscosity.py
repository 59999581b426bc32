"""The semi-implicit viscous step of the moving-particle projection (pntwrks_warp.models.lagrangian_ns
with physics.viscosity = 'implicit': one Helmholtz solve per velocity component and step, its matrix
assembled on every step's stencils): the Poiseuille start-up against the series solution (as the
explicit step, and at 7.5x the explicit viscous limit), the two-layer Couette profile of two
viscosities reached as the explicit operator's steady state, the temporal convergence order of the
theta scheme (measured slopes), a bit-exact restart, and what stays refused.

References: the start-up series of plane Poiseuille flow (Pozrikidis 2011, sec. 6.13;
tests/test_navier_stokes.py ``_channel_exact``); the exact two-layer Couette profile (piecewise
linear, u and mu du/dy continuous; tests/test_two_phase.py)."""

import sys
from pathlib import Path

import numpy as np
import pytest
import warp as wp

from pntwrks_warp.errors import InvalidSceneError
from pntwrks_warp.scene import PhaseRegion, load_scene
from pntwrks_warp.simulation import Simulation

sys.path.insert(0, str(Path(__file__).parent))

from test_lagrangian_ns import _sim  # noqa: E402
from test_navier_stokes import _channel_exact  # noqa: E402

H = 1 / 30  # the Poiseuille start-up's spacing (tests/test_lagrangian_ns.py)


def _poiseuille(dt, t_end, samples=0, **physics):
    """The ``poiseuille`` scene on moving, unshifted particles stepped at ``dt`` to ``t_end``: the
    model, the final u (internal order) and the largest error against the series at ``samples``
    evenly spaced times."""
    sim = _sim(H, t_end, 1, name="poiseuille", shift=0.0, **physics)
    m = sim.model
    dt = dt or sim.dt
    n = int(round(t_end / dt))
    err = 0.0
    for k in range(1, n + 1):
        m.step(t_end / n)
        if samples and k % (n // samples) == 0:
            x, vel = m.particles.positions(), m.output(["velocity"])["velocity"]
            err = max(err, np.abs(vel[:, 0] - _channel_exact("poiseuille", x[:, 1], m.t, 0.1, 0.8)).max())
    return m, m.views(m.integrator.y)["u"].numpy().copy(), err


def test_poiseuille_start_up_implicit_as_accurate_as_explicit():
    """h = 1/30 to t = 0.5, errors against the series every 0.1 s. Measured: explicit (dt 5.95e-3,
    below its viscous limit 6.64e-3) 6.68e-4; implicit Crank-Nicolson at its own limit (the CFL
    one, 8.33e-3: the viscous rate has left dt_limit) 6.86e-4; at dt = 0.05 = 7.5x the explicit
    limit 6.74e-4 (the space error dominates); backward Euler at 0.05 7.6e-3 (first order).
    'auto' keeps the explicit step here (its limit 6.6e-3 is not below 1/10 of 8.3e-3)."""
    m_e, _, err_e = _poiseuille(None, 0.5, 5)
    m_i, _, err_i = _poiseuille(None, 0.5, 5, viscosity="implicit")
    explicit_limit = m_e.dt_limit()[0]
    assert m_i.implicit and m_i.summary()["viscosity"] == "implicit"
    assert "CFL" in m_i.dt_limit()[1] and m_i.dt_limit()[0] > explicit_limit
    vs = m_i.summary()["viscous_solve"]
    assert vs["solves"] == 2 * m_i.steps and 0 < vs["iterations_mean"] < 30
    m_b, _, err_b = _poiseuille(0.05, 0.5, 5, viscosity="implicit")
    _, _, err_be = _poiseuille(0.05, 0.5, 5, viscosity="implicit", viscous_theta=1.0)
    print("errors: explicit", err_e, "implicit", err_i, "at 0.05 CN", err_b, "BE", err_be, "explicit limit",
          explicit_limit)
    assert 0.05 > 7 * explicit_limit
    assert err_e < 1.5e-3 and err_i < 1.1 * err_e and err_b < 1.1 * err_e
    assert err_be > 3 * err_b  # first order: visibly worse at the large step
    assert m_b.neighbors.n_builds > 3  # the particles moved: the matrix followed them
    assert not _sim(H, 0.5, 1, name="poiseuille", viscosity="auto").model.implicit  # limits 6.6e-3 vs 8.3e-3


def test_temporal_convergence_of_the_theta_scheme():
    """Poiseuille start-up on moving particles (h = 1/30, t = 0.4, dt = 0.05, 0.025, 0.0125: 7.5x
    to 1.9x the explicit viscous limit) against a Crank-Nicolson run at dt = 0.4/128 on the same
    points (the time error alone: the flow is parallel, the rows keep their y and no pressure
    acts, so the viscous step's error dominates). Measured slopes: theta = 0.5 2.03, 2.08;
    theta = 1 0.98, 0.99."""
    t_end = 0.4
    ref = _poiseuille(t_end / 128, t_end, viscosity="implicit")[1]
    for theta, order in ((0.5, 2.0), (1.0, 1.0)):
        e = np.array([np.abs(_poiseuille(t_end / n, t_end, viscosity="implicit", viscous_theta=theta)[1] - ref).max()
                      for n in (8, 16, 32)])
        slopes = np.log2(e[:-1] / e[1:])
        print("theta", theta, "errors", e, "slopes", slopes)
        assert np.all(np.abs(slopes - order) < 0.25), (theta, e, slopes)


def test_two_layer_couette_reaches_the_explicit_steady_state():
    """Two layers (mu 0.02 / 0.1 Pa s, rho 0.1 kg/m^3 both, interface at y = 0.525, h = 1/20)
    between a wall at rest and one at U = 0.01 m/s, started from rest, the particles moving
    (unshifted): backward Euler (theta = 1: L-stable, the start is a velocity jump) at dt = 0.1 s,
    67x the viscous rate's limit 1 / (max mu_kl / rho_k rho(L)) = 1.5e-3 s, 50 steps to t = 5. The end state is the explicit
    operator's steady state: its pairwise viscous term (kernel viscous_pairwise) there is 3.4e-7
    of one row's flux mu_0 a_0 / h (measured), and u is within 6.3e-3 U of the exact piecewise
    linear profile (measured; the interface rows' discrete residual, tests/test_two_phase.py)."""
    h, mu0, mu1, U, rho = 0.05, 0.02, 0.1, 0.01, 0.1
    sc = load_scene("couette")
    sc.scene.model = "lagrangian_ns"
    sc.particles.spacing, sc.domain.hi = h, [1.0, 1.0]
    yi = 0.5 + h / 2
    a0 = U / (yi + (mu0 / mu1) * (1 - yi))
    a1, ui = a0 * mu0 / mu1, a0 * yi
    sc.phases = [PhaseRegion(phase=1, shape="box", lo=[0.0, yi], hi=[1.0, 1.0])]
    assert sc.boundary[1].tags == ["ymax"] and sc.boundary[1].field == "u"
    sc.boundary[1].value = U
    sc.physics = {"densities": [rho, rho], "viscosities": [mu0, mu1], "velocity_scale": U, "shift": 0.0,
                  "viscosity": "implicit", "viscous_theta": 1.0}
    sc.output.usd = sc.output.hdf5 = sc.output.png = False
    m = Simulation(sc, device="cpu", progress=False).model
    explicit_limit = 1 / (m._viscous_rate_nu()[0] * m.laplacian_radius())
    assert 0.1 > 60 * explicit_limit and m.dt_limit()[0] > 0.1
    for _ in range(50):
        m.step(0.1)
    x, u = m.particles.positions(), m.output(["velocity"])["velocity"][:, 0]
    exact = np.minimum(a0 * x[:, 1], ui + a1 * (x[:, 1] - yi))
    vu = wp.zeros(m.n, dtype=wp.float64)
    m._viscous_explicit(m.integrator.y, "u", vu)  # the explicit step's viscous term on the end state
    mov = m._moving.numpy() == 1
    resid = np.abs(vu.numpy()[mov]).max() * rho / (mu0 * a0 / h)
    err = np.abs(u - exact).max() / U
    print("residual / flux", resid, "error / U", err)
    assert resid < 1e-5 and err < 1e-2
    sc.physics["viscosity"] = "auto"  # the explicit limit far below the CFL one: auto takes the implicit step
    sc.physics.pop("viscous_theta")
    assert Simulation(sc, device="cpu", progress=False).model.implicit


def test_what_stays_refused(tmp_path):
    """Decomposed runs and free-surface tanks keep the explicit viscous step, with a message naming
    physics.viscosity."""
    from pntwrks_warp.decomposition import DecomposedSimulation

    sc = load_scene("taylor_green_lagrangian", ["physics.viscosity=implicit"])
    with pytest.raises(InvalidSceneError, match="'lagrangian_ns' cannot run decomposed.*physics.viscosity"):
        DecomposedSimulation(sc, ranks=2, out=tmp_path, progress=False)
    from test_lagrangian_ns import STILL_WATER

    from pntwrks_warp.scene import parse_scene

    tank = parse_scene(STILL_WATER.format(h=0.02), "tank.toml", ["physics.viscosity=auto"])
    with pytest.raises(InvalidSceneError, match="physics.viscosity = 'auto' with a free surface"):
        Simulation(tank, device="cpu", progress=False)


def test_restart_with_implicit_viscosity_is_bit_exact(tmp_path):
    """A run with the implicit viscous step cut at frame 2 and restarted ends bit for bit as the
    uninterrupted one (the viscous matrices are assembled again on the restored stencils)."""
    from test_restart import _assert_identical_runs, _interrupted_and_restarted

    def make():
        s = load_scene("taylor_green_lagrangian")
        s.particles.spacing = 1 / 16
        s.time.t_end, s.output.frames = 0.3, 4
        s.output.png = s.output.usd = False
        s.physics["viscosity"] = "implicit"
        return s

    full, part, whole, again = _interrupted_and_restarted(make, tmp_path, "cpu", stop_frame=2)
    for s in (whole, again):
        s["pressure_solve"].pop("seconds")
        s["viscous_solve"].pop("seconds")
    assert whole["viscosity"] == "implicit" and whole["viscous_solve"]["solves"] > 0
    _assert_identical_runs(full, part, whole, again)
