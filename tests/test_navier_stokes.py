"""The incompressible Navier-Stokes model on fixed points (pntwrks_warp.models.navier_stokes):
Taylor-Green decay and its convergence in h, the lid-driven cavity against Ghia, Ghia & Shin
(1982), divergence after projection, the pure-Neumann pressure, the time-step limit, bad input."""

import math

import numpy as np
import pytest

from pntwrks_warp.errors import InvalidSceneError, StabilityError
from pntwrks_warp.scene import load_scene, parse_scene
from pntwrks_warp.simulation import Simulation

NU = 0.01

# Ghia, Ghia & Shin (1982), J. Comput. Phys. 48:387-411, Table I (u along the vertical centreline
# x = 0.5) and Table II (v along the horizontal centreline y = 0.5), Re = 100 and 1000.
GHIA_Y = np.array([1.0000, 0.9766, 0.9688, 0.9609, 0.9531, 0.8516, 0.7344, 0.6172, 0.5000, 0.4531, 0.2813,
                   0.1719, 0.1016, 0.0703, 0.0625, 0.0547, 0.0000])
GHIA_U = {100: np.array([1.00000, 0.84123, 0.78871, 0.73722, 0.68717, 0.23151, 0.00332, -0.13641, -0.20581,
                         -0.21090, -0.15662, -0.10150, -0.06434, -0.04775, -0.04192, -0.03717, 0.00000]),
          1000: np.array([1.00000, 0.65928, 0.57492, 0.51117, 0.46604, 0.33304, 0.18719, 0.05702, -0.06080,
                          -0.10648, -0.27805, -0.38289, -0.29730, -0.22220, -0.20196, -0.18109, 0.00000])}
GHIA_X = np.array([1.0000, 0.9688, 0.9609, 0.9531, 0.9453, 0.9063, 0.8594, 0.8047, 0.5000, 0.2344, 0.2266,
                   0.1563, 0.0938, 0.0781, 0.0703, 0.0625, 0.0000])
GHIA_V = {100: np.array([0.00000, -0.05906, -0.07391, -0.08864, -0.10313, -0.16914, -0.22445, -0.24533, 0.05454,
                         0.17527, 0.17507, 0.16077, 0.12317, 0.10890, 0.10091, 0.09233, 0.00000]),
          1000: np.array([0.00000, -0.21388, -0.27669, -0.33714, -0.39188, -0.51550, -0.42665, -0.31966, 0.02526,
                          0.32235, 0.33075, 0.37095, 0.32627, 0.30353, 0.29012, 0.27485, 0.00000])}


def _sim(name, h, t_end, frames=5, physics=None, time=None, method=None):
    sc = load_scene(name)
    sc.particles.spacing = h
    if method:
        sc.particles.method = method
    sc.time.t_end, sc.output.frames = t_end, frames
    sc.output.usd = sc.output.hdf5 = sc.output.png = False
    sc.physics.update(physics or {})
    for k, v in (time or {}).items():
        setattr(sc.time, k, v)
    return Simulation(sc, device="cpu", progress=False)


def _run(sim):
    """Step to t_end; the diagnostics of every frame."""
    m, out = sim.model, []
    for _ in range(sim.scene.output.frames):
        for _ in range(sim.steps_per_frame):
            m.step(sim.dt)
        m.check()
        out.append(m.diagnostics())
    return out


def _taylor_green_error(h, t_end=1.0, **kw):
    """|KE(t)/KE(0) / exp(-16 pi^2 nu t) - 1| at t_end, and the run's last diagnostics."""
    sim = _sim("taylor_green", h, t_end, method="lattice", **kw)
    ke0 = sim.model.diagnostics()["kinetic_energy"]
    d = _run(sim)[-1]
    return abs(d["kinetic_energy"] / ke0 / math.exp(-16 * math.pi**2 * NU * sim.model.t) - 1), d


def test_taylor_green_decay_converges_at_second_order():
    """Taylor-Green vortex at Re 100 on the periodic unit square (Taylor & Green 1937): the
    kinetic energy decays as exp(-16 pi^2 nu t) exactly. Measured on lattices of h = 1/16, 1/24,
    1/32 at t = 1 without the upwind term (the error is the viscous term's, which the upwind term
    partly cancels at coarse h, so the slope is pre-asymptotic with it): errors 7.8e-2, 3.4e-2,
    1.9e-2, slopes 2.04 and 2.01."""
    hs = [1 / 16, 1 / 24, 1 / 32]
    errs = [_taylor_green_error(h, physics={"upwind": 0.0})[0] for h in hs]
    slopes = np.diff(np.log(errs)) / np.diff(np.log(hs))
    assert np.all(slopes > 1.8), (errs, slopes)
    assert errs[-1] < 0.025


def test_taylor_green_default_run_divergence_and_null_space():
    """The shipped settings (upwind 0.25, incremental projection, pure-Neumann periodic pressure):
    KE decay error at t = 1 below 1.5 % at h = 1/32 (measured 1.18 %); after each projection
    max |div U| h / max |U| stays below 1e-4 (measured 4e-6); the bordered system's mean-value row
    keeps the mean pressure at its initial value, zero on the lattice, to the solves' tolerance
    (measured |mean p| = 2.4e-6 against a pressure range of 0.21 at t = 1: no drift along the
    constant null vector), and its compatibility constant lambda small (measured 2.9e-6)."""
    err, d = _taylor_green_error(1 / 32)
    assert err < 0.015
    assert d["divergence_relative"] < 1e-4
    assert abs(d["mean_pressure"]) < 1e-4 * (d["max_pressure"] - d["min_pressure"])
    assert abs(d["pressure_compatibility"]) < 1e-3
    assert d["pressure_iterations"] >= 1 and d["pressure_residual"] < 1e-2


def _centrelines(model):
    from scipy.interpolate import griddata

    x = model.particles.positions()
    vel = model.output(["velocity"])["velocity"]
    u = griddata(x, vel[:, 0], np.stack([np.full(GHIA_Y.size, 0.5), GHIA_Y], 1), method="cubic")
    v = griddata(x, vel[:, 1], np.stack([GHIA_X, np.full(GHIA_X.size, 0.5)], 1), method="cubic")
    return u, v


def test_cavity_re100_matches_ghia():
    """Lid-driven cavity at Re 100 against Ghia, Ghia & Shin (1982), Tables I and II (u on x = 0.5,
    v on y = 0.5, the 17 published points each). Lattice of h = 1/16 (289 points), standard
    projection (the default with walls), t = 10 (steady to 1e-5 per frame). Measured largest
    deviation, as a fraction of the lid speed: u 0.0172, v 0.0154 (0.0057 and 0.0019 at h = 1/32,
    t = 12: benchmarks/bench_navier_stokes.py); the bound 0.025 leaves a margin of 1.5x."""
    sim = _sim("cavity", 1 / 16, 10.0, frames=4)
    _run(sim)
    u, v = _centrelines(sim.model)
    du, dv = np.abs(u - GHIA_U[100]).max(), np.abs(v - GHIA_V[100]).max()
    assert du < 0.025 and dv < 0.025, (du, dv)


def test_stability_limit_is_enforced():
    """dt = 0.9x the measured limit runs bounded; 1.1x is refused (StabilityError) unless
    time.force_dt, which then runs under the blow-up watch."""
    sim = _sim("taylor_green", 1 / 16, 0.1)
    lim = sim.dt_limit
    ok = _sim("taylor_green", 1 / 16, 40 * 0.9 * lim, frames=1, time={"dt": 0.9 * lim})
    d = _run(ok)[-1]
    assert d["max_speed"] <= 1.0 and np.isfinite(d["kinetic_energy"])
    with pytest.raises(StabilityError, match="stability limit"):
        _sim("taylor_green", 1 / 16, 0.1, time={"dt": 1.1 * lim})
    forced = _sim("taylor_green", 1 / 16, 20 * 1.1 * lim, frames=1, time={"dt": 1.1 * lim, "force_dt": True})
    assert forced.dt == pytest.approx(1.1 * lim)


def test_bad_boundary_input_is_refused():
    """A boundary point without a velocity condition, and a Neumann pressure condition, are
    refused naming the key."""
    base = """
[scene]
model = "navier_stokes"
[particles]
method = "lattice"
spacing = 0.125
boundary = true
[[boundary]]
tags = ["boundary"]
field = "u"
"""
    with pytest.raises(InvalidSceneError, match="condition on 'v'"):
        Simulation(parse_scene(base), device="cpu", progress=False)
    bad = base + '[[boundary]]\ntags = ["boundary"]\nfield = "v"\n[[boundary]]\ntags = ["ymax"]\nfield = "pressure"\n' \
        'type = "neumann"\n'
    with pytest.raises(InvalidSceneError, match="Dirichlet conditions only"):
        Simulation(parse_scene(bad), device="cpu", progress=False)


def _channel_exact(kind, y, t, nu, f=0.0):
    """Start-up of plane Poiseuille (body force f) and Couette (top wall at U = 1) flow between
    walls y = 0 and y = H = 1, fluid at rest at t = 0: the separation-of-variables series
    (e.g. Pozrikidis, Introduction to Theoretical and Computational Fluid Dynamics, 2nd ed. 2011,
    sec. 6.13)."""
    if kind == "poiseuille":
        n = np.arange(1, 400, 2)[:, None]
        return f / (2 * nu) * y * (1 - y) - (4 * f / (nu * np.pi**3 * n**3) * np.sin(n * np.pi * y)
                                             * np.exp(-n**2 * np.pi**2 * nu * t)).sum(0)
    n = np.arange(1, 4000)[:, None]
    return y - (2 * (-1.0) ** (n + 1) / (n * np.pi) * np.sin(n * np.pi * y) * np.exp(-n**2 * np.pi**2 * nu * t)).sum(0)


def _channel_error(kind, h):
    sim = _sim(kind, h, 2.0, frames=10)
    m, err = sim.model, 0.0
    prm = sim.scene.physics
    for _ in range(10):
        for _ in range(sim.steps_per_frame):
            m.step(sim.dt)
        x, vel = m.particles.positions(), m.output(["velocity"])["velocity"]
        err = max(err, np.abs(vel[:, 0] - _channel_exact(kind, x[:, 1], m.t, prm["nu"], (prm.get("force") or [0])[0])).max())
        assert np.abs(vel[:, 1]).max() < 1e-12  # the flow stays parallel
    return err


def test_poiseuille_start_up_against_the_series_solution():
    """Poiseuille start-up (body force, walls at y = 0 and 1, periodic x) against the series
    solution, every 0.2 s to t = 2 (steady peak 1 m/s): largest error measured 1.86e-3 at
    h = 1/20 and 5.16e-4 at h = 1/40 (slope 1.85; GFDM is exact on the steady parabola, so this is
    the transient's space and time error)."""
    e1, e2 = _channel_error("poiseuille", 1 / 20), _channel_error("poiseuille", 1 / 40)
    assert e1 < 3e-3 and e2 < 1e-3
    assert math.log(e1 / e2) / math.log(2) > 1.5


def test_couette_start_up_against_the_series_solution():
    """Couette start-up (top wall at 1 m/s from t = 0) against the series solution, every 0.2 s to
    t = 2: largest error measured 4.1e-3 at h = 1/20 (at t = 0.2, next to the wall that started
    moving: the initial jump)."""
    assert _channel_error("couette", 1 / 20) < 6e-3


@pytest.mark.parametrize("dim,dtype", [(3, "float64"), (2, "float32")])
def test_taylor_green_3d_and_float32(dim, dtype):
    """The same code in 3D and in float32: the 2D Taylor-Green vortex extruded along z is an exact
    3D solution (w = 0, decay exp(-16 pi^2 nu t) of the kinetic energy). Coarse lattice of
    h = 1/16 (2048 points in 3D), t = 0.5: measured KE decay error 3.7e-3 (3D), w below 1e-16,
    max |div U| h / max |U| 1.8e-4."""
    box = "hi = [1.0, 1.0, 0.5]\nperiodic = [true, true, true]" if dim == 3 else "hi = [1.0, 1.0]\nperiodic = [true, true]"
    sc = parse_scene(f"""
[scene]
model = "navier_stokes"
dim = {dim}
dtype = "{dtype}"
[domain]
{box}
[particles]
method = "lattice"
spacing = 0.0625
[neighbors]
support = 2.5
[initial]
u = "sin(2*pi*x)*cos(2*pi*y)"
v = "-cos(2*pi*x)*sin(2*pi*y)"
pressure = "0.25*(cos(4*pi*x) + cos(4*pi*y))"
[time]
t_end = 0.5
[output]
frames = 2
hdf5 = false
usd = false
""")
    sim = Simulation(sc, device="cpu", progress=False)
    ke0 = sim.model.diagnostics()["kinetic_energy"]
    d = _run(sim)[-1]
    assert abs(d["kinetic_energy"] / ke0 / math.exp(-16 * math.pi**2 * NU * sim.model.t) - 1) < 1e-2
    assert d["divergence_relative"] < 1e-3
    if dim == 3:
        assert np.abs(sim.model.state["w"].numpy()).max() < 1e-12


def _restart_scene(name):
    def make():
        s = load_scene(name)
        s.particles.spacing = 1 / 16
        s.time.t_end, s.output.frames = 0.2, 4
        s.output.png = s.output.usd = False
        return s
    return make


@pytest.mark.parametrize("name", ["taylor_green", "cavity"])
def test_restart_is_bit_exact(tmp_path, name):
    """A run cut at frame 2 and restarted from its file ends bit for bit as the uninterrupted run
    (the warm start of the pressure solve and the solver choice are restart state)."""
    from test_restart import _assert_identical_runs, _interrupted_and_restarted

    full, part, whole, again = _interrupted_and_restarted(_restart_scene(name), tmp_path, "cpu", stop_frame=2)
    for s in (whole, again):  # measured times, not results
        s["pressure_solve"].pop("seconds")
    _assert_identical_runs(full, part, whole, again)


CHANNEL = """
[scene]
model = "navier_stokes"
dtype = "float64"
[domain]
hi = [2.0, 1.0]
[particles]
method = "lattice"
spacing = 0.05
boundary = true
[neighbors]
support = 3.1
[physics]
nu = 0.05
[initial]
u = "4*y*(1-y)"
[[boundary]]
tags = ["xmin", "ymin", "ymax"]
field = "u"
value = "4*y*(1-y)"
[[boundary]]
tags = ["xmin", "ymin", "ymax"]
field = "v"
[[boundary]]
tags = ["xmax"]
field = "u"
type = "neumann"
[[boundary]]
tags = ["xmax"]
field = "v"
[[boundary]]
tags = ["xmax"]
field = "pressure"
[time]
t_end = 0.5
[output]
frames = 1
hdf5 = false
usd = false
"""


def test_channel_velocity_inflow_pressure_outflow():
    """Velocity inflow (the Poiseuille parabola u = 4 y (1 - y) at x = 0), no-slip walls, pressure
    outflow p = 0 with du/dn = 0 at x = 2: the parabola is the exact steady solution with
    dp/dx = -8 nu (plane Poiseuille flow). Measured at h = 1/20, t = 0.5 (and unchanged to t = 2): dp/dx = -0.4001 against
    -0.4, interior |u - parabola| <= 6.9e-3 (the two outflow corner points, no-slip wall and
    outflow at once, take the outflow's du/dn = 0 and are off by 0.075)."""
    sim = Simulation(parse_scene(CHANNEL), device="cpu", progress=False)
    m = sim.model
    assert m.projection == "standard" and not m.bordered  # the outflow's Dirichlet rows fix the constant
    _run(sim)
    x, p = m.particles.positions(), m.output(["pressure"])["pressure"]
    u = m.output(["velocity"])["velocity"][:, 0]
    tags = m.particles.get("tags")
    inner = (x[:, 0] > 0.2) & (x[:, 0] < 1.8)
    slope = np.polyfit(x[inner, 0], p[inner], 1)[0]
    assert slope == pytest.approx(-8 * 0.05, rel=0.01)
    assert np.abs(u - 4 * x[:, 1] * (1 - x[:, 1]))[tags == 0].max() < 1.5e-2
    assert np.all(p[tags == m.particles.tag_names["xmax"]] == 0.0)


@pytest.mark.parametrize("scene", ["taylor_green", "taylor_green_lagrangian"])
def test_bordered_system_is_the_matrix_with_its_border(scene, device):
    # the pure-Neumann pressure system [[A, e], [c^T, 0]], built on the device, against scipy's
    # block matrix of the same A: e = 1 on interior rows, c = the volumes over their mean
    import scipy.sparse as sp
    import warp as wp

    from pntwrks_warp import linear

    sim = Simulation(load_scene(scene, ["particles.spacing=0.05", "output.usd=false", "output.hdf5=false"]),
                     device=device, progress=False)
    m, seen = sim.model, {}
    border = m._bordered

    def spy(A):
        seen["A"] = linear.to_scipy(A)
        return border(A)

    m._bordered = spy
    m._assemble_pressure()
    assert m.bordered and seen["A"].shape == (m.n, m.n)
    vol = sim.particles.volume.numpy().astype(np.float64)
    e = (m._kind_np == 0).astype(np.float64)[:, None]
    ref = sp.bmat([[seen["A"], sp.csr_matrix(e)], [sp.csr_matrix(vol / vol.mean()), None]]).toarray()
    got = linear.to_scipy(m._A).toarray()
    assert got.shape == (m.n + 1, m.n + 1) and np.array_equal(got, ref)
    x = np.random.default_rng(0).standard_normal(m.n + 1)  # the solvers' product agrees
    y = wp.zeros(m.n + 1, dtype=wp.float64, device=device)
    op = linear._threaded_operator(m._A, 1) if device == "cpu" else linear._device_operator(m._A)
    op.matvec(wp.array(x, dtype=wp.float64, device=device), y, y, 1.0, 0.0)
    np.testing.assert_allclose(y.numpy(), ref @ x, rtol=1e-12, atol=1e-12 * np.abs(ref @ x).max())
