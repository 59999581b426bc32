"""The wcsph model (pntwrks_warp.models.wcsph): hydrostatic tank against rho0 g (H - y), 2D dam
break against Martin & Moyce (1952), free- against no-slip walls, mass and momentum conservation
of the fluid-fluid interaction, the laminar viscosity against a decaying shear wave, the time-step
limits (refused beyond, bounded at 0.9x, the per-step watch and the blow-up watch under
time.force_dt), 3D, restart, graph steps and the CUDA code generation of the kernels.

Coarse resolutions (the whole file runs in about a minute on 2 CPU cores with a warm kernel cache);
the finer dam break is the ``slow`` test and benchmarks/bench_wcsph_model.py."""

import tempfile

import numpy as np
import pytest
import warp as wp

from pntwrks_warp.errors import InvalidSceneError, NonFiniteError, StabilityError
from pntwrks_warp.kernels.wcsph_model import make_wcsph_model_kernels
from pntwrks_warp.scene import load_scene, parse_scene
from pntwrks_warp.simulation import Simulation

G = 9.81
A = 0.05715  # Martin & Moyce's column width a = 2.25 in [m]

# Martin & Moyce (1952), Phil. Trans. R. Soc. Lond. A 244:312-324, Fig. 3, n^2 = 2 (column a wide,
# 2a high): surge front Z/a against T = t sqrt(2 g / a), Z measured from the wall behind the column.
# Points as digitised in PySPH (pypr/pysph, pysph/examples/db_exp_data.py), up to Z/a = 4.5.
MM_A1125 = np.array([[0.849, 1.245], [1.212, 1.443], [1.602, 1.884], [2.283, 2.689], [2.950, 3.728],
                     [3.598, 4.528]])  # a = 1.125 in
MM_A225 = np.array([[0.832, 1.217], [1.219, 1.474], [1.997, 2.292], [2.547, 2.995], [3.345, 4.134]])  # a = 2.25 in


def sim_of(name, *overrides, **kw):
    sc = load_scene(name, ["output.hdf5=false", "output.usd=false", *overrides])
    return Simulation(sc, device="cpu", progress=False, **kw)


def fluid(sim):
    return sim.model.output(["tags"])["tags"] == 0


# ---------------------------------------------------------------- hydrostatic tank
INTEGRATORS = [[], ["physics.integrator='verlet'", "physics.diffusion='fourtakas'"]]  # KDK; Verlet as on GPUs


@pytest.mark.parametrize("integrator", INTEGRATORS, ids=["kdk", "verlet"])
def test_hydrostatic_tank_pressure_and_rest(integrator):
    """A 1 m deep tank at rest, 20 x 20 fluid particles, 1 s: against the hydrostatic pressure
    p = rho0 g (H - y) (H = 1 m, the free surface), averaged over the frames of t = 0.25-1 s (the
    column's acoustic breathing, period 4H/c0 = 0.13 s, and its first sloshing mode, 1.1 s, are
    excited by the free-surface layer's truncated kernel and hardly damped), and the particles stay
    put. Measured (CPU, float32): max |<p> - rho0 g (H - <y>)| = 5.3 % and mean 1.9 % of rho0 g H,
    max |v| = 0.022 sqrt(g H), largest displacement 0.30 dx, max |rho/rho0 - 1| = 1.0 % (the
    hydrostatic compression itself). The same bounds hold for the Verlet scheme (one neighbour walk
    a step, an Euler step every 40) with Fourtakas' diffusion: 1300 steps without drifting."""
    sim = sim_of("hydrostatic", "particles.spacing=0.05", "time.t_end=1.0", "output.frames=20", *integrator)
    m = sim.model
    x0 = sim.particles.positions()
    P, Y, speed = [], [], 0.0
    for k in range(20):
        for _ in range(sim.steps_per_frame):
            m.step(sim.dt)
        m.check()
        out = m.output(["pressure", "velocity", "tags"])
        f = out["tags"] == 0
        speed = max(speed, np.linalg.norm(out["velocity"][f], axis=1).max())
        if k >= 4:
            P.append(out["pressure"][f])
            Y.append(sim.particles.positions()[f, 1])
    err = (np.mean(P, axis=0) - 1000.0 * G * (1.0 - np.mean(Y, axis=0))) / (1000.0 * G * 1.0)
    assert np.abs(err).max() < 0.08 and abs(err.mean()) < 0.03, (np.abs(err).max(), err.mean())
    assert speed < 0.05 * np.sqrt(G * 1.0), speed
    x = sim.particles.positions()
    assert np.abs(x[f] - x0[f]).max() < 0.5 * 0.05  # within half the spacing
    d = m.diagnostics()
    assert d["max_density_deviation"] < 0.015
    assert d["mass"] == m.initial["mass"]  # constant particle masses: exact
    # the walls' first layer below the bottom holds Adami's extrapolated hydrostatic pressure
    bottom = ~f & (x[:, 1] < 0) & (x[:, 1] > -0.05) & (x[:, 0] > 0.2) & (x[:, 0] < 0.8)
    pw = m.output(["pressure"])["pressure"][bottom]
    assert np.abs(pw / (1000.0 * G * 1.025) - 1).max() < 0.1


def test_hydrostatic_tank_3d():
    """The same in 3D (the one code path): a 0.4 m deep, 0.4 x 0.4 m tank, 8^3 fluid particles,
    walls on five sides, 0.3 s, pressure averaged over the frames of t = 0.05-0.3 s against
    rho0 g (H - z). Measured (CPU, float32): max 3.9 % and mean 1.8 % of rho0 g H, max |v| =
    0.008 sqrt(g H)."""
    sim = sim_of("hydrostatic", "scene.dim=3", "domain.lo=[0.0, 0.0, 0.0]", "domain.hi=[0.4, 0.4, 0.5]",
                 "physics.fluid_hi=[0.4, 0.4, 0.4]", "particles.spacing=0.05", "time.t_end=0.3", "output.frames=6")
    m = sim.model
    P, Z, speed = [], [], 0.0
    for k in range(6):
        for _ in range(sim.steps_per_frame):
            m.step(sim.dt)
        m.check()
        out = m.output(["pressure", "velocity", "tags"])
        f = out["tags"] == 0
        speed = max(speed, np.linalg.norm(out["velocity"][f], axis=1).max())
        if k >= 1:
            P.append(out["pressure"][f])
            Z.append(sim.particles.positions()[f, 2])
    err = (np.mean(P, axis=0) - 1000.0 * G * (0.4 - np.mean(Z, axis=0))) / (1000.0 * G * 0.4)
    assert np.abs(err).max() < 0.07 and abs(err.mean()) < 0.03, (np.abs(err).max(), err.mean())
    assert speed < 0.03 * np.sqrt(G * 0.4), speed
    assert m.n_fluid == 512


# ---------------------------------------------------------------- dam break
def dam_break_front(nper, t_T=3.0, *extra):
    """Front Z/a (the foremost fluid particle's far edge) at the frame times T of a run to T = t_T."""
    fac = float(np.sqrt(2 * G / A))
    sim = sim_of("dam_break", f"particles.spacing={A / nper!r}", f"time.t_end={t_T / fac!r}", "output.frames=30",
                 *extra)
    m = sim.model
    T, Z = [0.0], [1.0]
    for _ in range(30):
        for _ in range(sim.steps_per_frame):
            m.step(sim.dt)
        m.check()
        x = sim.particles.x.numpy()[m._fluid_mask()]
        T.append(m.t * fac)
        Z.append((x[:, 0].max() + 0.5 * A / nper) / A)
    return np.array(T), np.array(Z), sim


def front_deviation(T, Z):
    """Largest |Z_sim - Z_exp| / a over Martin & Moyce's points with T within the run."""
    pts = np.concatenate([MM_A1125, MM_A225])
    pts = pts[pts[:, 0] <= T[-1]]
    return float(np.abs(np.interp(pts[:, 0], T, Z) - pts[:, 1]).max()), len(pts)


@pytest.mark.parametrize("integrator", INTEGRATORS, ids=["kdk", "verlet"])
def test_dam_break_front_against_martin_moyce(integrator):
    """2D dam break, n^2 = 2 (a x 2a column, a = 20 dx), to T = t sqrt(2 g / a) = 3 (the front
    nears the far wall at Z = 4a), against Martin & Moyce (1952) Fig. 3 (both column sizes, 9
    points with T <= 3). The simulation runs ahead of the measured front at every point, as
    inviscid simulations of this experiment commonly do (the measured release was not
    instantaneous). Measured (CPU, float32): largest |Z/a - Z_exp/a| = 0.26 at a = 20 dx and 0.29
    at 40 dx (the slow test): converged in resolution, the offset is the model's against the
    experiment. Mass exact, density within 1 % of rho0, energy not gained. The Verlet scheme with
    Fourtakas' diffusion (the GPU configuration): 0.28 at 20 dx (KDK with it: 0.28), 0.30 at 40 dx."""
    T, Z, sim = dam_break_front(20, 3.0, *integrator)
    dev, npts = front_deviation(T, Z)
    assert npts == 9
    assert dev < 0.4, dev
    pts = np.concatenate([MM_A1125, MM_A225])
    assert np.all(np.interp(pts[pts[:, 0] <= 3, 0], T, Z) > pts[pts[:, 0] <= 3, 1] - 0.05)
    assert 3.3 < Z[-1] < 4.0  # moved, and not through the wall at 4a
    d = sim.model.diagnostics()
    assert d["mass"] == sim.model.initial["mass"]
    assert d["max_density_deviation"] < 0.02
    assert d["energy"] < sim.model.initial["energy"]  # dissipative: no energy gained


def test_free_slip_walls_let_the_front_run_ahead_of_no_slip():
    """Adami's no-slip wall (viscous terms with the extrapolated wall velocity 2 v_w - v_f) holds
    the surge back against the bottom; a free-slip wall (no viscous wall terms) does not. Coarse
    (a = 10 dx, alpha = 0.1) to T = 2: the free-slip front is ahead, both within 4a. Measured (CPU,
    float32): Z/a = 2.38 no-slip, 2.52 free-slip."""
    fronts = {}
    for slip in ("no_slip", "free_slip"):
        T, Z, _ = dam_break_front(10, 2.0, f"physics.slip='{slip}'", "physics.alpha=0.1")
        fronts[slip] = Z[-1]
    assert fronts["no_slip"] < fronts["free_slip"] < 4.0, fronts


@pytest.mark.slow
def test_dam_break_front_fine():
    """As above at a = 40 dx (3200 fluid particles), same reference and bound."""
    T, Z, sim = dam_break_front(40)
    dev, _ = front_deviation(T, Z)
    assert dev < 0.4, dev


# ---------------------------------------------------------------- conservation
PERIODIC = """
[scene]
model = "wcsph"
dtype = "float64"
[domain]
lo = [0.0, 0.0]
hi = [1.0, 1.0]
periodic = [true, true]
[particles]
spacing = 0.05
[physics]
gravity = [0.0, 0.0]
c0 = 10.0
nu = 0.01
alpha = 0.1
delta = 0.1
[time]
t_end = 0.05
[output]
hdf5 = false
usd = false
frames = 1
"""


@pytest.mark.parametrize("diffusion", ["antuono", "fourtakas"])
def test_momentum_and_mass_conserved_without_walls(diffusion):
    """Periodic box, no walls, no gravity, random velocities (1 m/s) and densities (1 %): every
    pair term of the momentum equation (pressure, Monaghan's Pi_ij, Morris' laminar term) is
    antisymmetric, so sum_i m_i a_i = 0 to round-off and the total momentum stays at its start
    to round-off over the steps (float64, measured: |sum m a| = 8e-18 of sum m |a|, the momentum's
    change after 40 steps 1.2e-16 (antuono) and 2e-17 (fourtakas) of sum m |v|); masses are
    constant, so the total mass is exact."""
    sc = parse_scene(PERIODIC.replace("delta = 0.1", f"delta = 0.1\ndiffusion = '{diffusion}'"))
    sim = Simulation(sc, device="cpu", progress=False)
    m, p = sim.model, sim.particles
    rng = np.random.default_rng(0)
    v = np.zeros((p.n, 3))
    v[:, :2] = rng.normal(size=(p.n, 2))
    m._f("velocity").assign(v)
    m._f("density").assign(1000.0 * (1 + 0.01 * rng.normal(size=p.n)))
    m._momentum()
    limit, what = m.dt_limit()  # for the speeds just given
    dt = 0.9 * limit
    m.set_step(dt, limit, what)
    mass = p.mass.numpy()
    a = m._f("_accel").numpy()
    scale = (mass[:, None] * np.abs(a)).sum()
    assert np.abs((mass[:, None] * a).sum(axis=0)).max() < 1e-13 * scale
    mom0 = (mass[:, None] * m._f("velocity").numpy()).sum(axis=0)
    ref = (mass * np.linalg.norm(v, axis=1)).sum()
    ke0 = 0.5 * (mass * (v * v).sum(axis=1)).sum()
    for _ in range(40):
        m.step(dt)
    m.check()
    mom = (mass[:, None] * m._f("velocity").numpy()).sum(axis=0)
    assert np.abs(mom - mom0).max() < 1e-12 * ref, (mom - mom0, ref)
    assert m.diagnostics()["mass"] == m.initial["mass"]
    assert m.diagnostics()["kinetic_energy"] < ke0  # viscous decay


def test_laminar_viscosity_decays_a_shear_wave_at_the_analytic_rate():
    """Morris et al. (1997) laminar term alone (alpha = 0): a periodic shear wave
    u = U sin(k y), k = 2 pi, decays as U exp(-nu k^2 t) (the Navier-Stokes solution; its
    advection term vanishes). nu = 0.05 m^2/s to t = 0.25 s (amplitude 0.61 U), 20 x 20
    particles, float64. The effective viscosity ln(A/U) / (-k^2 t) against nu, measured (CPU):
    -4.7 % at 20 particles per wavelength, -3.9 % at 40 and -3.8 % at 80: the fixed h/dx = 1.3
    kernel's own error, which refining at fixed h/dx does not remove."""
    sc = parse_scene(PERIODIC.replace("nu = 0.01", "nu = 0.05").replace("alpha = 0.1", "alpha = 0.0")
                     .replace("t_end = 0.05", "t_end = 0.25"))
    sim = Simulation(sc, device="cpu", progress=False)
    m, p = sim.model, sim.particles
    k, U, nu, t_end = 2 * np.pi, 0.1, 0.05, 0.25
    v = np.zeros((p.n, 3))
    v[:, 0] = U * np.sin(k * p.x.numpy()[:, 1])
    m._f("velocity").assign(v)
    m._momentum()
    limit, what = m.dt_limit()
    n = int(np.ceil(t_end / (0.9 * limit)))
    m.set_step(t_end / n, limit, what)
    for _ in range(n):
        m.step(t_end / n)
    m.check()
    amp = 2 * np.mean(m._f("velocity").numpy()[:, 0] * np.sin(k * p.x.numpy()[:, 1]))
    nu_eff = np.log(amp / U) / (-k * k * t_end)
    assert abs(nu_eff / nu - 1) < 0.08, nu_eff / nu


# ---------------------------------------------------------------- time-step limits
def hydro(*extra):
    return sim_of("hydrostatic", "particles.spacing=0.05", "time.t_end=0.2", "output.frames=2", *extra)


@pytest.mark.parametrize("integrator", INTEGRATORS, ids=["kdk", "verlet"])
def test_time_step_beyond_the_limit_is_refused_and_0_9x_stays_bounded(integrator):
    """The acoustic limit time.cfl h / (c0 + |v|max) with |v|max >= 2 sqrt(g H): 1.1x is refused
    before any step; 0.9x runs with the density within the hydrostatic 1 % and no motion."""
    limit = hydro(*integrator).dt_limit
    with pytest.raises(StabilityError, match="exceeds the stability limit"):
        hydro(f"time.dt={1.1 * limit!r}", *integrator)
    sim = hydro(f"time.dt={0.9 * limit!r}", *integrator)
    s = sim.run()
    assert s["max_density_deviation"] < 0.015 and s["final"]["max_speed"] < 0.05


@pytest.mark.parametrize("integrator, bounded, blows", [([], 6, 10), (INTEGRATORS[1], 3, 6)], ids=["kdk", "verlet"])
def test_force_dt_beyond_the_limit_is_stopped_by_the_blowup_watch_naming_the_cause(integrator, bounded, blows):
    """time.force_dt beyond the acoustic limit: the run stays bounded at 6x (cfl 1.5) with the
    kick-drift-kick (velocity Verlet's own limit is omega dt < 2) and at 3x with the Verlet scheme
    (a central step over 2 dt: omega dt < 1; measured: 3x bounded, 4x blows up), and blows up at
    10x and 6x: the watch stops it, naming the dt, the limit and force_dt."""
    limit = hydro(*integrator).dt_limit
    assert hydro(f"time.dt={bounded * limit!r}", "time.force_dt=true", *integrator).run()["max_density_deviation"] < 0.015
    sim = hydro(f"time.dt={blows * limit!r}", "time.force_dt=true", *integrator)
    with pytest.raises((StabilityError, NonFiniteError)) as e:
        sim.run()
    msg = str(e.value)
    assert "x the stability limit" in msg and "force_dt" in msg, msg


@pytest.mark.parametrize("integrator", INTEGRATORS, ids=["kdk", "verlet"])
@pytest.mark.parametrize("change, what", [("physics.delta=20", "density diffusion"), ("physics.nu=10.0", "viscous")],
                         ids=["diffusion", "viscous"])
def test_dissipative_limits_are_enforced_and_real(change, what, integrator):
    """delta-SPH is a density diffusion with D = delta h c0, and the laminar term a diffusion of
    momentum, both explicit in the step: a large delta (or nu) makes 0.125 h / (delta c0) (or
    0.125 h^2 / nu) the limit (named); 0.9x stays within the hydrostatic 1 %, and with
    time.force_dt at 4x it blows up, so the limit is the diffusion's and not a formality.
    Measured, kick-drift-kick: 2x bounded, 4x blows up (both); Verlet, whose dissipative parts are
    lagged a step (forward Euler over 2 dt): 0.9x bounded, 2x blows up (both; without the lag it
    blew up at 0.5x the viscous and 0.2x the diffusion limit)."""
    base = hydro(change, "time.t_end=0.02", *integrator)  # 1,500 steps at 0.9x (diffusion)
    assert what in base.model.dt_limit()[1]
    assert base.dt_limit < 0.2 * hydro(*integrator).dt_limit
    s = hydro(change, "time.t_end=0.02", f"time.dt={0.9 * base.dt_limit!r}", *integrator).run()
    assert s["max_density_deviation"] < 0.015 and s["final"]["max_speed"] < 0.05
    with pytest.raises((StabilityError, NonFiniteError), match=what):
        hydro(change, "time.t_end=0.02", f"time.dt={4 * base.dt_limit!r}", "time.force_dt=true", *integrator).run()


FALL = """
[scene]
model = "wcsph"
[domain]
lo = [0.0, 0.0]
hi = [0.4, 1.6]
[particles]
spacing = 0.02
[physics]
fluid_lo = [0.1, 1.4]
fluid_hi = [0.3, 1.5]
[time]
t_end = 0.5
[output]
hdf5 = false
usd = false
frames = 10
"""


def test_a_flow_faster_than_the_step_allows_is_stopped_by_the_speed_watch():
    """A 0.1 m block falling 1.4 m: its free-fall speed (5 m/s) passes what the fixed dt allows
    (dt was set for 2 sqrt(g H) = 2 m/s and c0 = 10 sqrt(g H) = 9.9 m/s): StabilityError naming
    the speed, before the block lands."""
    sim = Simulation(parse_scene(FALL), device="cpu", progress=False)
    with pytest.raises(StabilityError, match="speed passed") as e:
        sim.run()
    assert "acoustic limit" in str(e.value)


# ---------------------------------------------------------------- scene checks, 3D, restart, CUDA
@pytest.mark.parametrize("change, key", [
    ("physics.wall_layers=2", "physics.wall_layers"),
    ("physics.fluid_hi=[2.0, 1.0]", "physics.fluid_lo/fluid_hi"),
    ("physics.walls=['xmin', 'top']", "physics.walls[1]"),
    ("physics.gravity=[0.0, 0.0]", "physics.c0"),
])
def test_bad_scenes_name_the_key(change, key):
    with pytest.raises(InvalidSceneError) as e:
        hydro(change)
    assert key in str(e.value)


def test_3d_dam_break_runs_bounded():
    """The 3D scene, coarse (a = 6 dx): 100 steps, density within 2 %, mass exact; the column
    spreads along x."""
    sim = sim_of("dam_break_3d", f"particles.spacing={A / 6!r}", "time.max_steps=100", "output.frames=2")
    x0 = sim.particles.positions()[fluid(sim)]
    s = sim.run()
    x = sim.particles.positions()[fluid(sim)]
    assert s["max_density_deviation"] < 0.02 and s["mass_change"] == 0.0
    assert x[:, 0].max() > x0[:, 0].max()


@pytest.mark.parametrize("integrator", INTEGRATORS, ids=["kdk", "verlet"])
def test_restart_is_bit_exact(tmp_path, integrator):
    """A run stopped at frame 2 and restarted from its HDF5 file ends bit for bit like the
    uninterrupted run (positions, velocity, density, pressure); Verlet: its previous step kept."""
    args = ["particles.spacing=0.01143", "time.t_end=0.03", "output.frames=4", "output.usd=false", *integrator]
    full = Simulation(load_scene("dam_break", args), device="cpu", progress=False, out=tmp_path / "a")
    full.run()
    part = Simulation(load_scene("dam_break", args + ["time.max_steps=" + str(2 * full.steps_per_frame)]),
                      device="cpu", progress=False, out=tmp_path / "b")
    part.run()
    again = Simulation.restart(tmp_path / "b" / "run.h5", progress=False)
    again.resume()
    names = ["velocity", "density", "pressure"]
    a, b = full.model.output(names), again.model.output(names)
    np.testing.assert_array_equal(full.particles.positions(), again.particles.positions())
    for n in names:
        np.testing.assert_array_equal(a[n], b[n])


@pytest.mark.parametrize("integrator", INTEGRATORS, ids=["kdk", "verlet"])
def test_graph_steps_match_direct_steps(integrator):
    """The sync-free steps of time.graph (a CUDA graph on a GPU; the same launches on the CPU)
    give the particles of the direct steps, rebuilds included."""
    a = sim_of("dam_break", f"particles.spacing={A / 10!r}", "time.max_steps=200", "output.frames=2", *integrator)
    b = sim_of("dam_break", f"particles.spacing={A / 10!r}", "time.max_steps=200", "output.frames=2", "time.graph='on'",
               *integrator)
    a.run()
    b.run()
    assert b.model.neighbors.n_builds > 1 and b.graph.replays == 0  # (CPU: launched directly)
    np.testing.assert_array_equal(a.particles.positions(), b.particles.positions())
    # after the sync-free rebuilds each wall row holds its fluid neighbours first, n_fluid of them
    # (what wall_state walks), and every row the particles within the support radius
    nl, tags = b.model.neighbors, b.particles.tags.numpy()
    off, idx, nf = nl.offsets.numpy(), nl.indices.numpy(), b.model._n_fluid.numpy()
    x = b.particles.x.numpy()
    for i in np.flatnonzero(tags == 1)[::7]:
        row = idx[off[i]:off[i + 1]]
        assert np.all(tags[row[:nf[i]]] != 1) and np.all(tags[row[nf[i]:]] == 1), i
        near = np.flatnonzero(np.linalg.norm(x - x[i], axis=1) < nl.radius)
        assert set(near) - {i} <= set(row), i
    np.testing.assert_array_equal(a.model.output(["density"])["density"], b.model.output(["density"])["density"])


@pytest.mark.parametrize("diffusion", ["antuono", "fourtakas"])
def test_verlet_rates_are_the_two_walks_at_one_state(diffusion):
    """The Verlet scheme's one walk (``rates``) gives the continuity's and the momentum's rates of
    the same state, as the two walks of the kick-drift-kick compute them: a dam break mid-collapse."""
    sim = sim_of("dam_break", f"particles.spacing={A / 10!r}", "output.frames=2", "physics.integrator='verlet'",
                 f"physics.diffusion='{diffusion}'")
    m = sim.model
    for _ in range(150):
        m.step(sim.dt)
    m._continuity()
    m._momentum()
    a2, d2 = m._f("_accel").numpy().copy(), m._f("_drho").numpy().copy()
    m._rates()
    a1, d1 = m._f("_accel").numpy() + m._accel_d.numpy(), m._f("_drho").numpy() + m._drho_d.numpy()
    assert np.abs(d2).max() > 1 and np.abs(a2 - a2.mean(axis=0)).max() > 1  # a flow, not rest
    np.testing.assert_allclose(a1, a2, rtol=0, atol=1e-5 * np.abs(a2).max())
    np.testing.assert_allclose(d1, d2, rtol=0, atol=1e-5 * np.abs(d2).max())


@pytest.mark.parametrize("change", ["physics.shift=1.0", "physics.densities=[1000.0, 1.0]"])
def test_verlet_refuses_what_it_does_not_cover(change):
    with pytest.raises(InvalidSceneError, match="physics.integrator = 'verlet'"):
        hydro("physics.integrator='verlet'", change)


@pytest.mark.parametrize("dim,dtype", [(3, wp.float32), (2, wp.float64)])
def test_model_kernels_compile_for_cuda(dim, dtype):
    """CUDA code generation (sm_90 PTX through NVRTC) without a GPU, as tests/test_cuda_codegen.py."""
    module = make_wcsph_model_kernels(dim, dtype, "wendland_c2").module
    with tempfile.TemporaryDirectory() as d:
        assert wp.compile_aot_module(module, arch=90, use_ptx=True, module_dir=d)


# ---------------------------------------------------------------- Taylor-Green vortex, Re 100
def taylor_green_errors(n, t_end=0.5, frames=10):
    """Largest |X(t)/X(0) / exp(k b t) - 1| over the frames of scene taylor_green_sph at n^2
    particles, for X = max |v| (k = 1) and the kinetic energy (k = 2), b = -8 pi^2 nu."""
    sim = sim_of("taylor_green_sph", f"particles.spacing={1.0 / n!r}", f"time.t_end={t_end!r}",
                 f"output.frames={frames}")
    m, b = sim.model, -8 * np.pi**2 * 0.01
    d0, ev, ek = m.diagnostics(), 0.0, 0.0
    for _ in range(frames):
        for _ in range(sim.steps_per_frame):
            m.step(sim.dt)
        m.check()
        d = m.diagnostics()
        ev = max(ev, abs(d["max_speed"] / d0["max_speed"] / np.exp(b * d["t"]) - 1))
        ek = max(ek, abs(d["kinetic_energy"] / d0["kinetic_energy"] / np.exp(2 * b * d["t"]) - 1))
    return ev, ek


def test_taylor_green_decay_converges():
    """Periodic Taylor-Green vortex at Re = 100 (scene taylor_green_sph: PySPH's taylor_green
    set-up, c0 = 10 U, Morris viscosity, shifting A = 8, particles perturbed by up to 0.1 dx) to
    t = 0.5 at 20^2, 30^2, 40^2 particles against the analytic decay exp(-8 pi^2 nu t) of max |v|
    and exp(-16 pi^2 nu t) of the kinetic energy. Measured (CPU, float32): max-speed error 8.8 %,
    1.6 %, 0.82 %; kinetic-energy error 12.7 %, 5.2 %, 3.6 % (a fitted slope of 1.8 in n; the
    energy error grows about linearly in time: numerical dissipation of the disordered particles)."""
    errs = np.array([taylor_green_errors(n) for n in (20, 30, 40)])
    assert np.all(np.diff(errs, axis=0) < 0), errs  # both fall with every refinement
    assert errs[-1, 0] < 0.015 and errs[-1, 1] < 0.05, errs
    slope = -np.polyfit(np.log([20, 30, 40]), np.log(errs[:, 1]), 1)[0]
    assert slope > 1.2, (slope, errs)


def test_initial_table_keys_are_checked():
    """[initial] takes u, v (, w) and pressure only; a pressure below -B has no Tait density."""
    with pytest.raises(InvalidSceneError, match="initial.velocity"):
        sim_of("taylor_green_sph", "particles.spacing=0.1", "initial.velocity=1.0")
    with pytest.raises(InvalidSceneError, match="initial.pressure"):
        sim_of("taylor_green_sph", "particles.spacing=0.1", "initial.pressure=-1e3")
