"""Level-set family (pntwrks_warp.models.levelset): transport, curvature motion, phase-field
forms, the conservative level set and reinitialisation, each against a closed-form or
well-known reference written beside the test; stability stress tests; parameter errors; scenes.

Geometry of the transport cases: Zalesak's disc (centre (0.5, 0.75), R = 0.15) in rigid rotation
about (0.5, 0.5) with omega = 2 pi (one revolution per second) on a jittered ball of points
(centre (0.5, 0.5), radius 0.5) with boundary points, so the flow is tangent to the edge of the
point set; the exact solution after one revolution is the initial field.
"""

import math
from pathlib import Path

import numpy as np
import pytest

from pntwrks_warp.errors import (
    InvalidInputError,
    InvalidSceneError,
    NonFiniteError,
    StabilityError,
)
from pntwrks_warp.scene import load_scene, parse_scene
from pntwrks_warp.simulation import Simulation

SCENES = sorted(p.stem for p in (Path(__file__).resolve().parents[1] / "pntwrks_warp" / "scenes").glob("level_set*.toml"))

DISC = "sqrt((x-0.5)**2 + (y-0.75)**2) - 0.15"  # signed distance, < 0 inside
CIRCLE = "sqrt((x-0.5)**2 + (y-0.5)**2) - 0.3"

HEAD = """
[scene]
model = "level_set"
dim = 2
dtype = "{dtype}"
[domain]
lo = [0.0, 0.0]
hi = [1.0, 1.0]
{periodic}
[particles]
{shape}
method = "jittered"
spacing = {h}
boundary = {boundary}
[neighbors]
support = {support}
[physics]
{physics}
[initial]
{field} = "{init}"
[time]
t_end = {t_end}
order = {order}
{time}
[output]
frames = {frames}
fields = ["{field}", "inside"]
hdf5 = false
usd = false
"""
BALL = 'shape = "ball"\ncenter = [0.5, 0.5]\nradius = 0.5'
ROTATION = '\n[motion]\nvelocity = "rigid_rotation"\nomega = 6.283185307179586\n'
PSI0 = "1/(1 + exp(({d})/{eps}))"
PSI_ZERO_WALL = '\n[[boundary]]\ntags = ["boundary"]\ntype = "dirichlet"\nvalue = 0.0\n'


def make(physics="", *, init=DISC, h=1 / 40, geometry="ball", t_end=1.0, order=2, time="", frames=1, support=3.0,
         dtype="float64", field="phi", extra=ROTATION):
    """A scene: 'ball' (rotation geometry), 'box' (unit square with boundary points) or 'periodic'."""
    periodic = "periodic = [true, true]" if geometry == "periodic" else ""
    text = HEAD.format(dtype=dtype, periodic=periodic, shape=BALL if geometry == "ball" else "", h=h,
                       boundary="false" if geometry == "periodic" else "true", support=support, physics=physics,
                       field=field, init=init, t_end=t_end, order=order, time=time, frames=frames)
    return parse_scene(text + extra)


def run(sc, tmp_path, device="cpu"):
    sim = Simulation(sc, device=device, out=tmp_path, progress=False)
    return sim, sim.run()


def band_error(sim, exact, width):
    """Max and mean |phi - exact| over the points within ``width`` of the zero contour of exact."""
    phi = sim.model.output(["phi"])["phi"].astype(np.float64)
    band = np.abs(exact) < width
    return np.abs(phi - exact)[band].max(), np.abs(phi - exact)[band].mean()


# ---------------------------------------------------------------------------- transport


def test_rotating_disc_keeps_area_and_shape(tmp_path, device):
    # Reference: rigid rotation returns the disc to its start after one revolution: area and the
    # indicator H(-phi) must come back. (A plain disc, not Zalesak's slotted one: that is
    # test_zalesak_slotted_disc below; these bounds are loose, upwind 1 passes them too.)
    _, s = run(make(), tmp_path, device)
    a = s["area"]
    assert s["steps"] > 500 and s["t"] == pytest.approx(1.0)
    # measured (h = 1/40, R = 6 h, 1323 points, 559 AB2 steps, upwind 0.25): area +7.3 %,
    # L1 of the indicator 21.7 % of the area, phi in [-0.087, 0.600] (dispersion of the
    # second-order gradient dominates: upwind 1 gives +4.3 % / 18.5 %; h = 1/64: +4.6 % / 10.3 %)
    assert abs(a["relative_change"]) < 0.10, a
    assert a["relative_shape_error"] < 0.28, a
    assert s["final"]["min_phi"] > -0.16 and s["final"]["max_phi"] < 0.62  # no over/undershoot beyond O(h)


# Zalesak (1979, J. Comput. Phys. 31:335): a disc of radius 0.15 centred (0.5, 0.75) with a slot
# 0.05 wide reaching 0.25 up from its bottom (x in [0.475, 0.525], y < 0.85), in rigid rotation
# about (0.5, 0.5) once a second; after one revolution the exact solution is the initial shape.
# Its area: pi R^2 - [0.05 * 0.1 + a sqrt(R^2 - a^2) + R^2 asin(a / R)], a = 0.025 (the slot's
# part inside the disc: a rectangle above y = 0.75 and a circular segment below).
ZALESAK_AREA = math.pi * 0.15**2 - (0.05 * 0.1 + 0.025 * math.sqrt(0.15**2 - 0.025**2)
                                    + 0.15**2 * math.asin(0.025 / 0.15))


def _zalesak_inside(x):
    disc = np.hypot(x[:, 0] - 0.5, x[:, 1] - 0.75) < 0.15
    return disc & ~((np.abs(x[:, 0] - 0.5) < 0.025) & (x[:, 1] < 0.85))


def _zalesak(tmp_path, h, **physics):
    """The shipped level_set_rotation scene at spacing h: (area error, symmetric difference)
    after one revolution against the exact slotted disc, both relative to its exact area; the
    symmetric difference is sum_i V_i |1[phi_i < 0] - 1[x_i in disc]| (0 at t = 0: phi_0 is the
    exact signed distance)."""
    sc = load_scene("level_set_rotation")
    sc.particles.spacing = h
    sc.output.hdf5 = sc.output.usd = False
    sc.output.frames = 1
    sc.physics.update(physics)
    sim = Simulation(sc, device="cpu", out=tmp_path, progress=False)
    sim.run()
    m = sim.model
    x = sim.particles.x.numpy()[:, :2].astype(np.float64)
    vol = sim.particles.volume.numpy().astype(np.float64)
    phi = m.state["phi"].numpy()
    sym = float((vol * ((phi < 0) != _zalesak_inside(x))).sum()) / ZALESAK_AREA
    return (m.area() - ZALESAK_AREA) / ZALESAK_AREA, sym


def test_zalesak_slotted_disc(tmp_path):
    """Issue 21: the slotted disc against its exact area and shape after one revolution, with the
    shipped settings at h = 1/64 (3320 jittered points, 894 AB2 steps). Measured: area -9.6 %,
    symmetric difference 54 % of the area (the slot closes and the shape lags: the dispersion of
    the central GFDM gradient; h = 1/128: +6.2 % / 40 %, h = 1/32: -6.4 % / 36 %). The bounds must
    fail for a clearly worse setting: first-order upwinding everywhere (measured -100 % / 101 %:
    the disc is gone) and 4x coarser (h = 1/16, the slot narrower than h: -14 % / 90 %)."""
    area, sym = _zalesak(tmp_path / "shipped", 1 / 64)
    assert abs(area) < 0.15 and sym < 0.65, (area, sym)
    for name, h, physics in (("first-order", 1 / 64, {"upwind": 1.0, "upwind_order": 1}), ("4x coarser", 1 / 16, {})):
        a, d = _zalesak(tmp_path / name, h, **physics)
        assert not (abs(a) < 0.15 and d < 0.65), (name, a, d)


@pytest.mark.slow
def test_zalesak_slotted_disc_fine(tmp_path):
    """The same at h = 1/128 (13071 points, 1788 steps); measured area +6.2 %, symmetric
    difference 40 %."""
    area, sym = _zalesak(tmp_path, 1 / 128)
    assert abs(area) < 0.1 and sym < 0.5, (area, sym)


def test_stabilisation_is_needed(tmp_path):
    """Central differences alone blow up (the unstable boundary-edge modes); the upwind
    dissipation keeps the same run bounded; the streamline diffusion of the textbook size
    tau = h / (2 |V|) is stable but dissolves the disc."""
    t3 = {"t_end": 3.0}
    # measured: central differences pass 1e3 at step 1216 of 1677 (after two revolutions phi is
    # in [-143, 252]); the upwind run stays in [-0.063, 0.600] with area +2.2 % after three
    with pytest.raises(NonFiniteError, match="field 'phi'"):
        run(make("upwind = 0.0", **t3), tmp_path / "central")
    _, s = run(make(**t3), tmp_path / "upwind")
    assert s["final"]["min_phi"] > -0.16 and s["final"]["max_phi"] < 0.62, s["final"]
    _, s2 = run(make("upwind = 0.0\nstreamline = 0.5"), tmp_path / "streamline")
    # measured: 99 % of the area gone after one revolution (the diffusivity h |V| / 2 moves the
    # interface inwards at |V| h kappa / 2 = 0.13 m/s)
    assert s2["area"]["relative_change"] < -0.9, s2["area"]


def test_reinitialisation_keeps_the_rotating_disc_in_shape(tmp_path):
    # Same case with Sussman-Smereka-Osher every 10 steps: the centre kink of the distance
    # function is restored instead of smeared. Measured: area -5.5 %, L1 9.2 % (21.7 % without).
    _, s = run(make("reinit_every = 10\nreinit_iterations = 5"), tmp_path)
    assert s["reinitializations"] == 55
    assert abs(s["area"]["relative_change"]) < 0.08 and s["area"]["relative_shape_error"] < 0.13, s["area"]


@pytest.mark.slow
def test_single_vortex_area_loss(tmp_path):
    """Rider & Kothe (1998, J. Comput. Phys. 141:112) time-reversed single vortex on the unit
    square, h = 1/64: the flow returns the disc at t = T, so the area and shape
    errors at T are the scheme's; at T = 8 the spiral gets thinner than h and a level set loses
    it (the known weakness that particle level sets and the conservative form address)."""
    def vortex(T, physics="", **kw):
        sc = make(physics, h=1 / 64, geometry="box", t_end=T, extra=f'\n[motion]\nvelocity = "single_vortex"\n'
                  f'period = {T}\n' + kw.pop("extra", ""), **kw)
        return run(sc, tmp_path / f"{T}{len(physics)}")[1]

    s2 = vortex(2.0)["area"]
    # measured: T = 2: area +1.6 %, L1 3.1 %
    assert abs(s2["relative_change"]) < 0.04 and s2["relative_shape_error"] < 0.06, s2
    s8 = vortex(8.0)["area"]
    # measured: T = 8: area -81 % (upwind 0.25; -100 % with upwind 1, -51 % with 0.1); L1 85 %
    assert -0.95 < s8["relative_change"] < -0.6, s8
    c8 = vortex(8.0, 'form = "conservative"\nreinit_every = 5\nreinit_iterations = 3', field="psi",
                init=PSI0.format(d=DISC, eps=0.75 / 64), extra=PSI_ZERO_WALL)
    # the conservative form keeps the mass to round-off (measured 2e-16) but not the shape
    # (the spiral breaks into blobs: L1 1.6 of the area)
    assert abs(c8["mass_change_psi"]) < 1e-12 * c8["initial"]["mass_psi"]


def test_normal_speed_moves_a_circle_outward(tmp_path, device):
    # Reference: phi_t + V_n |grad phi| = 0 moves every level set of a signed distance outward
    # at V_n: phi(x, t) = r - R0 - V_n t exactly, R(t) = R0 + V_n t.
    sc = make("advect = false\nnormal_speed = 0.1", init="sqrt((x-0.5)**2 + (y-0.5)**2) - 0.2", geometry="periodic",
              t_end=1.0, extra="")
    sim, s = run(sc, tmp_path, device)
    x = sim.particles.positions()
    exact = np.hypot(x[:, 0] - 0.5, x[:, 1] - 0.5) - 0.3
    emax, emean = band_error(sim, exact, 3 * sim.particles.spacing)
    r_area = math.sqrt(s["area"]["final"] / math.pi)
    # measured: band max 8.3e-4, mean 3.7e-4 (h = 1/40, 18 steps); radius from the area 0.3005
    assert emax < 2e-3 and emean < 1e-3, (emax, emean)
    assert r_area == pytest.approx(0.3, abs=0.2 * sim.particles.spacing)


# ---------------------------------------------------------------------------- curvature motion


def _radius_squared(sc, tmp_path):
    sim = Simulation(sc, device="cpu", out=tmp_path, progress=False)
    m = sim.model
    t, r2 = [0.0], [m.area() / math.pi]
    for _ in range(sc.output.frames):
        for _ in range(sim.steps_per_frame):
            m.step(sim.dt)
        m.check()
        t.append(m.t)
        r2.append(m.area() / math.pi)
    return sim, np.array(t), np.array(r2)


def test_curvature_flow_shrinks_circle(tmp_path):
    # Reference: mean-curvature motion V = -b kappa of a circle: R^2 = R0^2 - 2 b t
    # (Osher & Sethian 1988; Osher & Fedkiw 2003, sec. 4.1).
    b = 0.01
    sc = make(f"advect = false\ncurvature = {b}", init=CIRCLE, geometry="periodic", t_end=2.0, frames=4, extra="")
    _, t, r2 = _radius_squared(sc, tmp_path)
    slope = np.polyfit(t, r2, 1)[0]
    assert slope == pytest.approx(-2 * b, rel=0.03), slope  # measured -0.02009 (0.45 %)


def test_reaction_diffusion_moves_by_curvature(tmp_path):
    # Reference: Allen-Cahn interfaces move with V = -b kappa in the sharp-interface limit
    # (Allen & Cahn 1979; Rubinstein, Sternberg & Keller 1989): R^2 = R0^2 - 2 b t.
    b, w = 0.01, 2 * (1 / 40)
    init = f"tanh(({CIRCLE})/(sqrt(2)*{w}))"
    sc = make(f'form = "reaction_diffusion"\nadvect = false\ncurvature = {b}', init=init, geometry="periodic",
              t_end=2.0, frames=4, extra="")
    _, t, r2 = _radius_squared(sc, tmp_path)
    slope = np.polyfit(t[1:], r2[1:], 1)[0]  # after the profile's start-up
    # measured -0.01959 (2 %) with w = 2 h; w = h gives -0.0143 (the profile is pinned by the points)
    assert slope == pytest.approx(-2 * b, rel=0.06), slope


def test_ginzburg_landau_cancels_curvature_motion(tmp_path):
    # Reference: Sun & Beckermann (2007), eq. 10: the counter term -b kappa |grad phi| removes the
    # Allen-Cahn curvature motion, so a circle at rest keeps its radius.
    b, w = 0.01, 2 * (1 / 40)
    init = f"tanh(({CIRCLE})/(sqrt(2)*{w}))"
    sc = make(f'form = "ginzburg_landau"\nadvect = false\ncurvature = {b}', init=init, geometry="periodic",
              t_end=2.0, frames=4, extra="")
    sim, t, r2 = _radius_squared(sc, tmp_path)
    slope = np.polyfit(t[1:], r2[1:], 1)[0]
    # measured +5.7e-4 (3 % of the Allen-Cahn rate 2 b = 0.02 it cancels)
    assert abs(slope) < 0.1 * 2 * b, slope
    assert np.abs(sim.model.state["phi"].numpy()).max() < 1.05  # the profile stays in [-1, 1]


# ---------------------------------------------------------------------------- reinitialisation


@pytest.mark.parametrize("init,name", [
    (f"({DISC})*(0.1 + (x-0.3)**2 + (y-0.4)**2)*5", "exp-scaled"),
    ("(x-0.5)**2 + (y-0.75)**2 - 0.15**2", "r2-R2"),
])
def test_reinitialisation_gives_a_signed_distance(tmp_path, init, name):
    # Reference: Sussman, Smereka & Osher (1994): the steady state of phi_tau = S(phi0)(1 - |grad phi|)
    # is the signed distance d = r - R with the same zero contour.
    sc = make("advect = false", init=init, extra="")  # no [motion]: with advect = false it would be ignored
    sim = Simulation(sc, device="cpu", out=tmp_path, progress=False)
    m, h = sim.model, sim.particles.spacing
    x = m.particles.x.numpy()[:, :2].astype(np.float64)  # internal order, as the state
    d = np.hypot(x[:, 0] - 0.5, x[:, 1] - 0.75) - 0.15
    band = np.abs(d) < 3 * h

    def grad_dev():
        g = np.linalg.norm(m.op.gradient(m.state["phi"]).numpy()[:, :2].astype(np.float64), axis=1)
        return np.abs(g[band] - 1).mean(), np.abs(g[band] - 1).max()

    before = grad_dev()
    m.reinitialize(20)
    mean_dev, max_dev = grad_dev()
    phi = m.state["phi"].numpy().astype(np.float64)
    shift = np.mean((phi - d)[np.abs(d) < h])  # offset of the zero contour from the true circle
    # measured (20 iterations of 0.5 h): exp-scaled: |grad| - 1 mean 1.0e-2, max 7.8e-2 (from
    # 0.57 / 1.86), shift -0.023 h, max |phi - d| 0.12 h; r2-R2: mean 2.5e-2, max 3.9e-2 (from
    # 0.67 / 0.85), shift +0.002 h, max |phi - d| 0.05 h
    assert before[0] > 0.5
    assert mean_dev < 0.04 and max_dev < 0.12, (mean_dev, max_dev)
    assert abs(shift) < 0.05 * h, shift / h
    assert np.abs(phi - d)[band].max() < 0.2 * h


def test_reinitialisation_without_upwind_drifts(tmp_path):
    # Same start, central gradients only: after 40 iterations |grad phi| - 1 reached 0.53 (max),
    # the zero contour moved 0.13 h and |phi - d| 2.0 h (measured), against 0.076, 0.026 h and
    # 0.13 h with the upwind term.
    sc = make("advect = false\nreinit_upwind = 0.0", init=f"({DISC})*(0.1 + (x-0.3)**2 + (y-0.4)**2)*5", extra="")
    sim = Simulation(sc, device="cpu", out=tmp_path, progress=False)
    m, h = sim.model, sim.particles.spacing
    x = m.particles.x.numpy()[:, :2].astype(np.float64)
    d = np.hypot(x[:, 0] - 0.5, x[:, 1] - 0.75) - 0.15
    m.reinitialize(40)
    g = np.linalg.norm(m.op.gradient(m.state["phi"]).numpy()[:, :2].astype(np.float64), axis=1)
    assert np.abs(g[np.abs(d) < 3 * h] - 1).max() > 0.3


def test_reinitialisation_every_n_steps_runs(tmp_path, device):
    sc = make("reinit_every = 5\nreinit_iterations = 2", time="max_steps = 20")
    _, s = run(sc, tmp_path, device)
    assert s["reinitializations"] == 4 and s["steps"] == 20


# ---------------------------------------------------------------------------- conservative level set


def _conservative(physics, tmp_path, *, t_end=1.0, dtype="float64", device="cpu"):
    h = 1 / 40
    sc = make('form = "conservative"\nreinit_every = 5\nreinit_iterations = 3\n' + physics, field="psi",
              init=PSI0.format(d=DISC, eps=0.75 * h), t_end=t_end, dtype=dtype, extra=ROTATION + PSI_ZERO_WALL)
    return run(sc, tmp_path, device)


@pytest.mark.parametrize("fix", ["interface", "mean"])
def test_conservative_level_set_conserves_mass(tmp_path, fix, device):
    # Reference: Olsson & Kreiss (2005): sum_i V_i psi_i is invariant under the conservative
    # transport and the compression step; with the mean removed it holds to round-off.
    _, s = _conservative(f'mass_fix = "{fix}"', tmp_path, device=device)
    m0 = s["initial"]["mass_psi"]
    # measured |change| / mass: 3.7e-16 (interface), 2.2e-15 (mean) after 559 steps, 111 compressions
    assert abs(s["mass_change_psi"]) < 1e-12 * m0, s["mass_change_psi"] / m0
    # measured L1 of psi against its start after one revolution: 22 % (interface), 24 % (mean);
    # psi in [-0.007, 1.011]
    assert s["area"]["relative_shape_error"] < 0.3
    assert s["final"]["min_psi"] > -0.05 and s["final"]["max_psi"] < 1.05


def test_conservative_level_set_drifts_without_the_mass_fix(tmp_path):
    _, s = _conservative('mass_fix = "none"', tmp_path)
    rel = s["mass_change_psi"] / s["initial"]["mass_psi"]
    assert rel > 0.02, rel  # measured +6.3 % per revolution (transport alone, no compression: -6e-4)


def test_conservative_float32_mass_to_round_off(tmp_path):
    _, s = _conservative("", tmp_path, dtype="float32", t_end=0.25)
    rel = abs(s["mass_change_psi"]) / s["initial"]["mass_psi"]
    assert rel < 1e-7, rel  # measured 1.3e-9 after 140 steps (float64 sums, float32 state)


# ---------------------------------------------------------------------------- stability


def _stress_scene(form, order, dt=None, force=False, steps=400):
    b = 0.01
    init = CIRCLE if form == "standard" else f"tanh(({CIRCLE})/(sqrt(2)*0.05))"
    phys = f'form = "{form}"\nadvect = false\ncurvature = {b}'
    time = "" if dt is None else f"dt = {dt!r}\nforce_dt = {'true' if force else 'false'}"
    return make(phys, init=init, geometry="periodic", order=order, t_end=steps * (dt or 1.0), time=time, extra="")


@pytest.mark.parametrize("form", ["reaction_diffusion", "ginzburg_landau"])
@pytest.mark.parametrize("order", [1, 2])
def test_stability_limit_sharp(tmp_path, form, order):
    """0.9x the limit stays bounded; 1.5x is refused; forced, the blow-up is caught and named."""
    limit = Simulation(_stress_scene(form, order), device="cpu", out=tmp_path / "p", progress=False).dt_limit
    _, s = run(_stress_scene(form, order, 0.9 * limit), tmp_path / "ok")
    assert max(abs(s["final"]["min_phi"]), abs(s["final"]["max_phi"])) <= 1.0 + 1e-6
    with pytest.raises(StabilityError, match="exceeds the stability limit"):
        Simulation(_stress_scene(form, order, 1.5 * limit), device="cpu", out=tmp_path / "bad", progress=False)
    # measured: NaN / beyond 1e3 after 15 (RD, AB1) to 30 (GL, AB2) steps; 0.9x: max|phi| = 1.0000
    with pytest.raises(NonFiniteError, match=r"level_set: field 'phi' became .* likely cause: dt = .* is 1.5x"):
        run(_stress_scene(form, order, 1.5 * limit, force=True), tmp_path / "forced")


def test_stability_limit_of_curvature_flow(tmp_path):
    """Standard form (curvature flow): 0.9x bounded, 1.5x refused; forced, the field is wrecked
    but saturates below the blow-up limit (the curvature term is homogeneous of degree 1 and its
    normals follow the oscillation): measured max|phi| 0.19 at 0.9x, 2.1 forced at 1.5x (AB2).
    That wrecked run used to end normally; the growth watch of forced runs (kernels.watch) stops
    it at the onset of the oscillation (measured: steps 9-11 of 400)."""
    limit = Simulation(_stress_scene("standard", 2), device="cpu", out=tmp_path / "p", progress=False).dt_limit
    _, ok = run(_stress_scene("standard", 2, 0.9 * limit), tmp_path / "ok")
    assert ok["final"]["max_phi"] < 0.45
    with pytest.raises(StabilityError):
        Simulation(_stress_scene("standard", 2, 1.5 * limit), device="cpu", out=tmp_path / "bad", progress=False)
    with pytest.raises(StabilityError, match=r"is 1.5x the stability limit .* reversed direction and grew"):
        run(_stress_scene("standard", 2, 1.5 * limit, force=True), tmp_path / "forced")


# ---------------------------------------------------------------------------- errors, 3D, scenes


@pytest.mark.parametrize("physics,match", [
    ('form = "levelset"', r"physics.form: 'levelset' is not one of"),
    ('form = "ginzburg_landau"', r"physics.curvature: the ginzburg_landau form needs a mobility b > 0"),
    ('form = "reaction_diffusion"\ncurvature = 0.1\nreinit_every = 5', r"physics.reinit_every"),
    ('form = "conservative"\nnormal_speed = 1.0', r"physics.normal_speed: the conservative form"),
    ('mass_fix = "mean"', r"physics.mass_fix: only the conservative form"),
    ("upwnd = 1.0", r"unknown key 'physics.upwnd' \(did you mean 'upwind'\?\)"),
    ("upwind = -1.0", r"physics.upwind: -1.0 is below the minimum"),
    ("reinit_dtau = 0.8", r"physics.reinit_dtau: 0.8 is above the maximum"),
])
def test_bad_params_name_the_key(tmp_path, physics, match):
    field = "psi" if "conservative" in physics else "phi"
    with pytest.raises(InvalidSceneError, match=match):
        Simulation(make(physics, field=field), device="cpu", out=tmp_path, progress=False)


def test_phase_field_forms_have_no_reinitialisation(tmp_path):
    sc = make('form = "ginzburg_landau"\ncurvature = 0.01', init=f"tanh(({DISC})/0.07)")
    sim = Simulation(sc, device="cpu", out=tmp_path, progress=False)
    with pytest.raises(InvalidInputError, match="no reinitialisation"):
        sim.model.reinitialize(3)


def test_three_dimensional_sphere_runs(tmp_path, device):
    # 3D code paths (Hessian z terms, 3D upwind weights): a sphere in LeVeque's 3D deformation
    # field (divergence-free) keeps its volume over the first steps; measured -2.2 % after 26
    # steps on 1331 points (h = 0.1).
    text = """
[scene]
model = "level_set"
dim = 3
[domain]
lo = [0.0, 0.0, 0.0]
hi = [1.0, 1.0, 1.0]
[particles]
spacing = 0.1
boundary = true
[neighbors]
support = 3.0
[motion]
velocity = "deformation_3d"
period = 3.0
[physics]
curvature = 0.001
[initial]
phi = "sqrt((x-0.35)**2 + (y-0.35)**2 + (z-0.35)**2) - 0.25"
[time]
t_end = 0.3
[output]
frames = 1
fields = ["phi", "inside"]
hdf5 = false
usd = false
"""
    _, s = run(parse_scene(text), tmp_path, device)
    assert s["steps"] > 10
    assert abs(s["area"]["relative_change"]) < 0.1, s["area"]


def test_summary_and_inside_output(tmp_path):
    sim, s = run(make(time="max_steps = 3"), tmp_path)
    inside = sim.model.output(["inside"])["inside"]
    assert inside.min() >= 0.0 and inside.max() <= 1.0
    assert s["area"]["initial"] == pytest.approx(math.pi * 0.15**2, rel=0.02)  # smoothed Heaviside quadrature
    assert set(s["area"]) >= {"initial", "final", "change", "relative_change", "shape_error_l1"}


@pytest.mark.parametrize("name", SCENES)
def test_scenes_smoke(tmp_path, name):
    sc = load_scene(name)
    sc.particles.spacing = max(sc.particles.spacing, 1 / 40)
    sc.time.max_steps = 3
    sc.output.usd = False  # the USD writer has its own tests
    sim = Simulation(sc, device="cpu", out=tmp_path, progress=False)
    s = sim.run()
    assert s["steps"] == 3 and s["frames_written"] == 2
    assert (tmp_path / "summary.json").exists() and "area" in s


# ---------------------------------------------------------------------------- irregular points


def _min_distance_sim(tmp_path, h, radius, seed, dtype="float64", **physics):
    """The shipped level_set_rotation scene (GFDM, support 2.5 h, upwind 0.25, AB2, CFL 0.25, dt at
    0.9x its limit) on a ball of minimum-distance random points (tests/point_sets.py), not the
    library's own generator."""
    from point_sets import TAG_NAMES, min_distance

    from pntwrks_warp.particles import Domain, ParticleSet

    sc = load_scene("level_set_rotation")
    sc.particles.spacing, sc.scene.dtype = h, dtype
    sc.output.hdf5 = sc.output.usd = False
    sc.output.frames = 1
    sc.physics.update(physics)
    x, nrm, tags, _ = min_distance("ball", h, radius=radius, seed=seed)
    p = ParticleSet.from_numpy(x, normals=nrm, tags=tags, tag_names=TAG_NAMES, spacing=h,
                               domain=Domain((0.0, 0.0), (1.0, 1.0), (False, False)), device="cpu", dtype=dtype)
    return Simulation(sc, device="cpu", out=tmp_path, progress=False, particles=p)


def _transport_matrix(model):
    """The model's right-hand side at t = 0 as a dense matrix, column by column (for the standard
    form without curvature or normal speed it is linear in phi: -V . grad phi + upwind)."""
    import warp as wp

    n = model.n
    y = wp.zeros(n, dtype=wp.float64, device="cpu")
    out = wp.zeros_like(y)
    A = np.empty((n, n))
    e = np.zeros(n)
    for j in range(n):
        e[j] = 1.0
        y.assign(e)
        e[j] = 0.0
        model._rhs(0.0, y, out)
        A[:, j] = out.numpy()
    return A


def _ab2_growth(eigenvalues, dt, t):
    """Largest amplification over time t of AB2, y_{n+1} = y_n + dt (3/2 f_n - 1/2 f_{n-1}), on the
    modes of the given eigenvalues: the larger root of z^2 - (1 + 3/2 w) z + w/2 = 0, w = lambda dt,
    raised to the number of steps."""
    w = np.asarray(eigenvalues) * dt
    q = np.sqrt((1 + 1.5 * w) ** 2 - 2 * w)
    z = np.maximum(np.abs(0.5 * (1 + 1.5 * w + q)), np.abs(0.5 * (1 + 1.5 * w - q)))
    return float(z.max()) ** math.ceil(t / dt)


def test_transport_has_no_growing_modes_on_min_distance_points(tmp_path):
    """Issue 21: with the shipped settings the slotted disc blew up on uniform random points with
    a minimum distance of 0.55 h (isolated real eigenvalues up to +0.115 |V|/h). Reference: a
    linear semi-discretisation is stable for a run of length T when every eigenvalue of its
    operator, times dt, gives an AB2 amplification whose T/dt-th power stays O(1) (Hairer & Wanner,
    Solving ODEs II, V.1). The operator is the model's own right-hand side, measured as a matrix on
    four independent point sets (h = 1/64 on a ball of radius 0.25, 855 points each)."""
    growth = []
    for seed in range(4):
        sim = _min_distance_sim(tmp_path / str(seed), 1 / 64, 0.25, seed)
        ev = np.linalg.eigvals(_transport_matrix(sim.model))
        growth.append((seed, ev.real.max(), _ab2_growth(ev, 0.9 * sim.dt_limit, 1.0)))
    # measured before the per-point alpha (uniform 0.25): Re max 0.13 / 1.8 / 0.008 / 4.5 1/s, growth
    # per revolution 1.13 / 6.0 / 1.008 / 91; after: Re max <= 0.011 1/s, growth <= 1.011 (seeds 0-5)
    assert all(g < 1.05 for _, _, g in growth), growth


def test_slotted_disc_runs_on_min_distance_points(tmp_path):
    """The reproduction of issue 21 at h = 1/64 (3317 points): before the per-point alpha the
    shipped scene blew up at step 697 of 896 (t = 0.78 s); it must finish the revolution with
    the area of the slotted disc kept to the bound the jittered points meet (test below)."""
    sim = _min_distance_sim(tmp_path, 1 / 64, 0.5, 0, dtype="float32")
    s = sim.run()
    assert s["t"] == pytest.approx(1.0) and sim.model.upwind_raised > 0
    assert abs(s["area"]["relative_change"]) < 0.2, s["area"]
