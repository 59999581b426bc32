"""Linear elasticity on GFDM points (pntwrks_warp.models.elasticity), issue 25.

References: the patch test (a linear displacement field is an exact solution of Navier-Cauchy
with its own boundary data: reproduced to round-off); Kirsch (1898) for the plate with a hole
(stress concentration factor 3); Euler-Bernoulli thin-plate theory for the Gray, Monaghan &
Swift (2001) oscillating plate (omega^2 = E H^2 k^4 / (12 rho (1 - nu^2)), kL = 1.875); energy
conservation of the undamped equation; the velocity-Verlet limit omega_max dt <= 2.
Fine resolutions are in benchmarks/bench_elasticity.py.
"""

import math

import numpy as np
import pytest

from elastic_scenes import A, S, kirsch_scene, kirsch_stress, plate_period, plate_scene
from pntwrks_warp.errors import InvalidSceneError, NonFiniteError, StabilityError
from pntwrks_warp.scene import parse_scene
from pntwrks_warp.simulation import Simulation

E_, NU_ = 1.0e3, 0.3


def _patch_scene(method, solver, traction=True, dim=2, plane="strain"):
    """Unit square/cube, displacement u = G x + c on some faces, the matching traction sigma . n on
    xmax (constant stress), the same field as the initial state for the dynamic run."""
    mu = E_ / (2 * (1 + NU_))
    lam = E_ * NU_ / ((1 + NU_) * (1 - 2 * NU_))
    if plane == "stress":  # lam* = 2 lam mu / (lam + 2 mu)
        lam = 2 * lam * mu / (lam + 2 * mu)
    G = np.array([[1.0, 2.0, -0.5], [-0.5, 3.0, 1.0], [0.7, -1.2, 2.0]])[:dim, :dim] * 1e-3
    eps = 0.5 * (G + G.T)
    sig = lam * np.trace(eps) * np.eye(dim) + 2 * mu * eps
    xs = "xyz"[:dim]
    comps = ["ux", "uy", "uz"][:dim]
    expr = [" + ".join(f"{float(G[a, b])!r}*{xs[b]}" for b in range(dim)) + f" + {1e-4 * (a + 1)!r}" for a in range(dim)]
    tr = [" + ".join(f"{float(sig[a, b])!r}*n{xs[b]}" for b in range(dim)) for a in range(dim)]
    fixed = ["xmin", "ymin", "ymax"] + (["zmin", "zmax"] if dim == 3 else [])
    if not traction:
        fixed.append("xmax")
    bc = "".join(f'[[boundary]]\ntags = {fixed!r}\nfield = "{c}"\nvalue = "{e}"\n'.replace("'", '"')
                 for c, e in zip(comps, expr))
    if traction:
        bc += "".join(f'[[boundary]]\ntags = ["xmax"]\nfield = "{c}"\ntype = "neumann"\nvalue = "{t}"\n'
                      for c, t in zip(comps, tr))
    init = "".join(f'{c} = "{e}"\n' for c, e in zip(comps, expr)) if solver == "dynamic" else "vx = 0.0\n"
    one = [1.0] * dim
    src = f"""
[scene]
model = "elasticity"
dim = {dim}
dtype = "float64"
device = "cpu"
[domain]
lo = {[0.0] * dim}
hi = {one}
[particles]
method = "{method}"
spacing = {0.1 if dim == 2 else 0.2}
boundary = true
[physics]
E = {E_}
nu = {NU_}
rho = 1.0
solver = "{solver}"
{'plane = "stress"' if plane == "stress" else ""}
[initial]
{init}
{bc}
[time]
t_end = 0.01
[output]
frames = 1
hdf5 = false
usd = false
"""
    return parse_scene(src), G, expr


@pytest.mark.parametrize("method,solver,traction,dim,plane", [
    ("scattered", "static", True, 2, "strain"), ("jittered", "static", False, 2, "strain"),
    ("scattered", "dynamic", True, 2, "strain"), ("scattered", "static", True, 2, "stress"),
    ("jittered", "static", True, 3, "strain")])
def test_patch_test(method, solver, traction, dim, plane):
    """Patch test: a uniform strain field (u = G x + c) with its own displacement data and
    (with ``traction``) the matching constant traction sigma . n on one face is reproduced to
    round-off in float64 on irregular points: the static solve from u = 0 to the solver's
    tolerance (1e-10 relative), the dynamic run (started on the field) keeps it for 20 steps
    with accelerations at round-off (the GFDM Hessian is exact on linear fields). Plane stress:
    the traction of the same strain with lam* = 2 lam mu / (lam + 2 mu)."""
    sc, G, _ = _patch_scene(method, solver, traction, dim, plane)
    sim = Simulation(sc, out=None, progress=False)
    m = sim.model
    x = m.particles.x.numpy().astype(np.float64)[:, :dim]
    exact = np.concatenate([x @ G[a] + 1e-4 * (a + 1) for a in range(dim)])
    for _ in range(20):
        m.step(sim.dt if solver == "dynamic" else 1.0)
    u = m.integrator.y.numpy()[: m.m]
    scale = np.abs(exact).max()
    assert np.abs(u - exact).max() < 1e-9 * scale
    if solver == "dynamic":
        assert np.abs(m._acc.numpy()).max() < 1e-8 * E_ * np.abs(G).max()  # vs. stress/length scale E |G|
        assert np.abs(m.integrator.y.numpy()[m.m:]).max() < 1e-9 * scale / sim.dt
    assert m.traction_residual() < 1e-8 * E_ * np.abs(G).max()


def _kirsch(per_radius):
    sim = Simulation(kirsch_scene(per_radius, width=3.0), out=None, progress=False)
    m = sim.model
    m.step(1.0)
    x = m.particles.x.numpy().astype(np.float64)[:, :2]
    k = int(np.argmin(np.hypot(x[:, 0], x[:, 1] - A)))
    s = m.stress()
    ex = np.stack(kirsch_stress(x[:, 0], x[:, 1]), axis=1)
    return s[k, 0] / S, float(np.sqrt(np.mean((s - ex) ** 2)) / S), x[k], m


def test_kirsch_stress_concentration():
    """Kirsch (1898): a quarter plate [0, 3a]^2 with a hole of radius a, symmetry on x = 0 and
    y = 0, the exact Kirsch traction on the outer faces (so the analytic field is exact), static
    solve. sigma_xx at (0, a) -> 3 S. Measured (lattice): SCF 3.646 at a/h = 8, 3.161 at a/h = 16
    (errors 21.5 % and 5.4 %: slope 2.0), rms stress error over the points 2.3e-2 S and 4.4e-3 S
    at L = 4a; the test asserts the SCF within 25 % / 8 %, an observed slope above 1.5, and a
    falling rms error."""
    (scf1, rms1, x1, _), (scf2, rms2, x2, m) = _kirsch(8), _kirsch(16)
    assert np.allclose(x1, [0.0, A]) and np.allclose(x2, [0.0, A])
    e1, e2 = abs(scf1 - 3) / 3, abs(scf2 - 3) / 3
    assert e1 < 0.25 and e2 < 0.08, (scf1, scf2)
    assert math.log(e1 / e2, 2) > 1.5, (e1, e2)
    assert rms2 < rms1
    assert m.info.converged and m.traction_residual() < 1e-6 * S


def _tip_period(sim, periods):
    """Run ``periods`` thin-plate periods; the period from the tip's zero crossings, the energies."""
    m = sim.model
    x = m.particles.x.numpy().astype(np.float64)
    tip = int(np.argmin(np.hypot(x[:, 0] - 0.2, x[:, 1])))
    steps = int(round(sim.scene.time.t_end / sim.dt))
    ts, us, es = [0.0], [0.0], [m.energy()]
    for k in range(steps):
        m.step(sim.dt)
        ts.append(m.t)
        us.append(float(m.integrator.y.numpy()[m.n + tip]))
        if k % 50 == 49:
            es.append(m.energy())
    ts, us = np.array(ts), np.array(us)
    i = np.flatnonzero(np.sign(us[1:]) != np.sign(us[:-1]))
    i = i[us[i] != 0]
    tc = ts[i] - us[i] * (ts[i + 1] - ts[i]) / (us[i + 1] - us[i])
    return 2 * float(np.mean(np.diff(tc))), np.array(es), np.abs(us).max()


def test_oscillating_plate_period():
    """Gray, Monaghan & Swift 2001 plate (L = 0.2 m, H = 0.02 m, E = 2 MPa, nu = 0.3975, plane
    strain, clamped at x = 0, first-mode velocity, tip deflection ~2 mm = 1 % L), thin-plate
    periods at H/h = 4 and 5 (1.1 periods: the zero crossings at T/2 and T). Reference: Euler-Bernoulli thin-plate period 2 pi / omega, omega^2 =
    E H^2 k^4 / (12 rho (1 - nu^2)), kL = 1.875 (0.2541 s; it neglects shear and rotary inertia,
    which lengthen the true period: a first-order Timoshenko estimate gives 1 + (kH)^2 (1 + E'/(kappa
    G)) / 24 = 1.007 at H/L = 0.1). Measured period / theory: 0.925 (H/4), 0.970 (H/5); the
    benchmark (benchmarks/bench_elasticity.py) gives 0.990, 1.003, 1.007 at H/6, H/8, H/10.
    Asserted: within 10 %, the finer closer to the theory."""
    ratios = []
    for cells in (4, 5):
        sim = Simulation(plate_scene(cells, periods=1.1), out=None, progress=False)
        T, _, amp = _tip_period(sim, 1.1)
        ratios.append(T / plate_period())
        assert 1e-3 < amp < 3e-3  # the small-amplitude regime of the theory
    assert all(abs(r - 1) < 0.1 for r in ratios), ratios
    assert abs(ratios[1] - 1) < abs(ratios[0] - 1), ratios


def test_energy_free_vibration():
    """Undamped (physics.damping = 0) free vibration of the plate at H/4 over 3 periods: the
    total energy (kinetic + strain, 1/2 sum rho V |v|^2 + sum V sigma:eps/2) stays within 6 % of
    its start and drifts down by the default stiffness damping (beta = 0.1 x 2/omega_max, needed:
    the collocated operator has complex eigenvalue pairs whose modes grow without it, module
    docstring). Measured: the energy sampled every 50 steps never exceeds E0 and ends at -3.6 % of
    it after 3 periods (the benchmark: -5.0 % after 10 periods); with beta = 0 the run blows up
    within a period (tested below)."""
    sim = Simulation(plate_scene(4, periods=3.0), out=None, progress=False)
    _, es, _ = _tip_period(sim, 3.0)
    rel = (es - es[0]) / es[0]
    assert np.all(np.abs(rel) < 0.06), rel
    assert rel[-1] < 0.0  # the damping takes energy out, never in


def test_no_stiffness_damping_is_unstable():
    """With physics.rayleigh_beta = 0 the undamped collocation grows (complex eigenvalues of the
    non-symmetric GFDM operator with traction rows: at H/4 the largest growth rate measured by a
    dense eigen-decomposition is 65 1/s): the run is stopped with NonFiniteError naming the dt
    within its limit, not a silent wrong answer."""
    sim = Simulation(plate_scene(4, periods=1.0, extra="rayleigh_beta = 0.0"), out=None, progress=False)
    m = sim.model
    with pytest.raises((NonFiniteError, StabilityError), match="rayleigh_beta"):
        for k in range(int(round(sim.scene.time.t_end / sim.dt))):
            m.step(sim.dt)
            if k % 100 == 99:
                m.check()


def test_stability_at_0_9x_and_beyond():
    """0.9x the velocity-Verlet limit (omega_max dt <= 2, omega_max by power iteration) stays
    bounded over 600 steps; time.dt at 1.5x is refused with a StabilityError naming the limit;
    forced (time.force_dt) at 1.5x the run is stopped (measured: NonFiniteError at step 14, the
    growth watch's two-step signature not yet met) with the message naming dt as 1.5x the limit."""
    sim = Simulation(plate_scene(4, periods=0.5), out=None, progress=False)
    lim, why = sim.dt_limit, sim.dt_limit_reason
    assert "omega dt <= 2" in why and "c_p" in why
    m = sim.model
    e0 = m.energy()
    for k in range(600):
        m.step(0.9 * lim)
    m.check()
    assert m.energy() < 1.01 * e0
    with pytest.raises(StabilityError, match="exceeds the stability limit"):
        Simulation(plate_scene(4, periods=0.5, time=f"dt = {1.5 * lim!r}"), out=None, progress=False)
    sim = Simulation(plate_scene(4, periods=0.5, time=f"dt = {1.5 * lim!r}\nforce_dt = true"), out=None,
                     progress=False)
    with pytest.raises((StabilityError, NonFiniteError), match="1.5x the stability limit"):
        for k in range(400):
            sim.model.step(sim.dt)
            if k % 20 == 19:
                sim.model.check()


@pytest.mark.parametrize("change,key", [
    ("nu = 0.5", "physics.nu"), ("nu = 0.7", "physics.nu"), ("E = 0.0", "physics.E"), ("E = -1.0", "physics.E"),
    ("rho = 0.0", "physics.rho"), ("damping = -1.0", "physics.damping"), ("body_force = [1.0, 2.0, 3.0]",
                                                                          "physics.body_force"),
    ("solver = 'static'\ndamping = 1.0", "physics.damping"), ("plane = 'strange'", "physics.plane"),
    ("bogus = 1", "physics.bogus")])
def test_bad_physics(change, key):
    """Bad material and options are refused with an InvalidSceneError naming the key."""
    lines = plate_scene(4).source.split("\n")
    for item in change.split("\n"):
        k = item.split(" = ")[0]
        hit = [n for n, ln in enumerate(lines) if ln.startswith(f"{k} = ")]
        if hit:
            lines[hit[0]] = item
        else:
            lines.insert(lines.index("[physics]") + 1, item)
    with pytest.raises(InvalidSceneError, match=key.replace(".", r"\.")):
        Simulation(parse_scene("\n".join(lines)), out=None, progress=False)


@pytest.mark.parametrize("bc,key", [
    ('[[boundary]]\ntags = ["top"]\nfield = "ux"\n', "boundary[2].tags"),
    ('[[boundary]]\ntags = ["xmax"]\nfield = "vx"\n', "boundary[2].field"),
    ('[[boundary]]\ntags = ["xmax"]\nfield = "ux"\ntype = "robin"\n', "boundary[2].type"),
    ('[[boundary]]\ntags = ["xmax"]\nfield = "ux"\ntype = "sideways"\n', "boundary[2].type")])
def test_bad_boundary(bc, key):
    """An unknown side (tag), a condition on a velocity, or an unsupported type names the key."""
    sc = plate_scene(4)
    src = sc.source.replace("[time]", bc + "[time]")
    with pytest.raises(InvalidSceneError, match=key.replace(".", r"\.").replace("[", r"\[").replace("]", r"\]")):
        Simulation(parse_scene(src), out=None, progress=False)


@pytest.mark.usd
def test_outputs_deformed_points(tmp_path):
    """HDF5 and USD frames hold the deformed points x0 + u and the stress fields: a static
    uniform stretch u = (eps x, 0) moves the xmax face by eps."""
    from pntwrks_warp.writers import read_frame

    sc, G, expr = _patch_scene("jittered", "static", traction=False)
    sc.output.hdf5 = sc.output.usd = True
    sc.output.fields = ["displacement", "velocity", "stress", "von_mises"]
    sim = Simulation(sc, out=tmp_path, progress=False)
    sim.run()
    f = read_frame(tmp_path / "run.h5", -1)
    x0 = sim.particles.positions()
    u = f.fields["displacement"]
    assert np.allclose(f.positions, x0 + u, atol=1e-12)
    assert np.allclose(u[:, 0], x0 @ G[0] + 1e-4, atol=1e-9)
    assert f.fields["stress"].shape == (len(x0), 3) and f.fields["von_mises"].shape == (len(x0),)
    from test_usd_output import open_points

    _, pts = open_points(tmp_path / "run.usd")
    attr = pts.GetPointsAttr()
    last = np.array(attr.Get(max(attr.GetTimeSamples())))
    assert np.allclose(last[:, :2], f.positions, atol=1e-6)
    assert pts.GetPrim().GetAttribute("primvars:von_mises")


def test_dynamic_relaxation_reaches_the_static_solve_3d():
    """3D cantilever block (1 x 0.4 x 0.4 m, E = 10 kPa, nu = 0.3, clamped at x = 0, body force
    -10 N/m^3 along z, traction-free elsewhere): velocity Verlet with physics.damping = 20 1/s
    (about 0.25 of critical for the first mode, omega ~ 40 1/s) relaxes to the static solve of the
    same discrete equations (float64 warp.sparse + BiCGSTAB). Measured at t = 1 s: static tip
    deflection 1.021e-2 m (Euler-Bernoulli q L^4 / (8 E I) = 9.4e-3 m, without shear: a short
    block), the dynamic and static displacements agree to 3.4e-5 of it (asserted: 1e-3)."""
    src = """
[scene]
model = "elasticity"
dim = 3
dtype = "float64"
device = "cpu"
[domain]
lo = [0.0, 0.0, 0.0]
hi = [1.0, 0.4, 0.4]
[particles]
method = "lattice"
spacing = 0.1
boundary = true
[physics]
E = 1.0e4
nu = 0.3
rho = 1.0
body_force = [0.0, 0.0, -10.0]
{extra}
[[boundary]]
tags = ["xmin"]
field = "ux"
[[boundary]]
tags = ["xmin"]
field = "uy"
[[boundary]]
tags = ["xmin"]
field = "uz"
[time]
t_end = 1.0
[output]
frames = 1
hdf5 = false
usd = false
"""
    dyn = Simulation(parse_scene(src.format(extra="damping = 20.0")), out=None, progress=False)
    for _ in range(int(round(1.0 / dyn.dt))):
        dyn.model.step(dyn.dt)
    dyn.model.check()
    st = Simulation(parse_scene(src.format(extra='solver = "static"')), out=None, progress=False)
    st.model.step(1.0)
    ud, us = dyn.model.derived_field("displacement"), st.model.derived_field("displacement")
    tip = np.abs(us[:, 2]).max()
    assert 8e-3 < tip < 1.2e-2
    assert np.abs(ud - us).max() < 1e-3 * tip


def _plate_run(graph="auto"):
    s = plate_scene(4, periods=0.2)
    s.output.hdf5, s.output.frames, s.time.graph = True, 4, graph
    return s


@pytest.mark.parametrize("graph", ["auto", "on"])
def test_restart_is_bit_exact(tmp_path, graph):
    """A run stopped at frame 2 and restarted from its HDF5 file gives the uninterrupted run's
    frames (deformed points, fields), diagnostics and summary bit for bit, stepping directly
    and replaying recorded steps (time.graph = 'on', ModelGraph: CPU graphs too)."""
    from test_restart import _assert_identical_runs, _interrupted_and_restarted

    _assert_identical_runs(*_interrupted_and_restarted(lambda: _plate_run(graph), tmp_path, "cpu", stop_frame=2))


def test_static_restart_is_bit_exact(tmp_path):
    """The static solve (Kirsch, a/h = 4) is solved once; a restart keeps it and its record."""
    from test_restart import _assert_identical_runs, _interrupted_and_restarted

    def make():
        s = kirsch_scene(4, width=3.0)
        s.output.hdf5, s.output.frames, s.time.t_end = True, 3, 3.0
        return s

    _assert_identical_runs(*_interrupted_and_restarted(make, tmp_path, "cpu", stop_frame=1))


def test_kernels_compile_for_cuda():
    """kernels/elasticity.py compiles for CUDA (sm_90 PTX through NVRTC) without a GPU."""
    import pntwrks_warp.kernels.elasticity as KEL
    from test_cuda_codegen import _compile

    assert _compile(KEL)


def test_float32_follows_float64():
    """A float32 run (weights built in float64, stored in float32) follows the float64 one: the
    plate at H/4 over 0.3 periods, tip deflections agree to 1e-3 of their amplitude (measured on
    the period at H/6 over 1.1 periods: 0.98942 against 0.98948 x theory)."""
    tips = []
    for dtype in ("float64", "float32"):
        sim = Simulation(plate_scene(4, periods=0.3, dtype=dtype), out=None, progress=False)
        for _ in range(int(round(sim.scene.time.t_end / sim.dt))):
            sim.model.step(sim.dt)
        tips.append(sim.model.derived_field("displacement").astype(np.float64))
    assert np.abs(tips[1] - tips[0]).max() < 1e-3 * np.abs(tips[0]).max()
