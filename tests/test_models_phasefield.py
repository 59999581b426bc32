"""Phase-field models: Allen-Cahn curvature flow, Cahn-Hilliard mass and energy, the
mass-conserving Allen-Cahn forms, Kobayashi's anisotropic dendrite, stability limits, parameter
errors and the built-in scenes."""

import tempfile

import numpy as np
import pntwrks_warp.kernels.advect as KA
import pntwrks_warp.kernels.phasefield as KP
import pytest
import warp as wp

from pntwrks_warp.errors import InvalidSceneError, NonFiniteError, StabilityError
from pntwrks_warp.scene import load_scene, parse_scene
from pntwrks_warp.simulation import Simulation
from pntwrks_warp.writers import list_frames

SCENE = """
[scene]
model = "{model}"
dim = 2
dtype = "{dtype}"
[domain]
lo = [0.0, 0.0]
hi = [{L}, {L}]
periodic = [true, true]
[particles]
method = "{method}"
spacing = {h}
[physics]
{physics}
[initial]
{initial}
[time]
t_end = {t_end}
order = 2
{time}
[output]
frames = {frames}
fields = {fields}
hdf5 = false
usd = false
"""


def scene(model, physics="", initial="", *, h=1 / 32, L=1.0, t_end=0.01, frames=10, method="jittered",
          dtype="float64", time="", fields='["psi"]', motion=""):
    text = SCENE.format(model=model, physics=physics, initial=initial, h=h, L=L, t_end=t_end, frames=frames,
                        method=method, dtype=dtype, time=time, fields=fields)
    return parse_scene(text + motion)


def frames(sim, observe):
    """observe(model) at t = 0 and after every frame interval."""
    m = sim.model
    out = [observe(m)]
    for _ in range(sim.scene.output.frames):
        for _ in range(sim.steps_per_frame):
            m.step(sim.dt)
        out.append(observe(m))
    m.check()
    return out


def volume(m):
    return m.particles.volume.numpy().astype(np.float64)


def mass(m):
    return float((volume(m) * m.state["psi"].numpy().astype(np.float64)).sum())


def disc(radius, eps):
    return f'psi = "tanh(({radius} - r) / (sqrt(2) * {eps}))"'


# ---------------------------------------------------------------------------------------------- Allen-Cahn
def test_allen_cahn_circle_shrinks_by_mean_curvature(device):
    # Reference: sharp-interface limit of Allen-Cahn, V = -M kappa (Allen & Cahn 1979); a circle
    # of radius R(0) = R0 obeys dR/dt = -M / R, so R^2 = R0^2 - 2 M t. R^2 is measured as
    # area{psi > 0} / pi (points' volumes) and fitted by a line in t.
    # Measured (jittered h = 1/64, eps = 0.04 = 2.56 h, M = 1.5): slope / (-2M) = 1.003. With
    # eps = 1.28 h it was 0.945 and with eps = 0.64 h 0.25 (the interface pins to the points):
    # eps must span a few spacings.
    M, R0, eps = 1.5, 0.3, 0.04
    sim = Simulation(scene("allen_cahn", f"epsilon = {eps}\nmobility = {M}", disc(R0, eps), h=1 / 64, t_end=0.02),
                     device=device, progress=False)
    obs = frames(sim, lambda m: (m.t, volume(m)[m.state["psi"].numpy() > 0].sum() / np.pi))
    t, r2 = np.array(obs).T
    slope = np.polyfit(t, r2, 1)[0]
    assert slope / (-2 * M) == pytest.approx(1.0, abs=0.02), slope
    assert r2[-1] == pytest.approx(R0**2 - 2 * M * t[-1], abs=2e-3)


@pytest.mark.parametrize("form", ["lagrange", "brassel_bretin"])
def test_allen_cahn_mass_conserving_forms(form, device):
    # Reference: the conserved forms keep sum V psi exactly (Rubinstein & Sternberg 1992;
    # Brassel & Bretin 2011): measured relative change <= 2e-16 in float64. A circle is stationary
    # under area-preserving curvature flow. Measured area{psi > 0}: Brassel-Bretin within 0.7 %;
    # the Lagrange multiplier shifts the bulk values (to +1.03 / -0.97) and the area settles
    # 5.8 % lower, then stays (0.4 % over the second half) -- the drawback Brassel & Bretin remove.
    eps = 0.04
    sim = Simulation(scene("allen_cahn", f'epsilon = {eps}\nconservation = "{form}"', disc(0.3, eps), t_end=0.02),
                     device=device, progress=False)
    obs = frames(sim, lambda m: (mass(m), volume(m)[m.state["psi"].numpy() > 0].sum()))
    masses, areas = np.array(obs).T
    scale = volume(sim.model).sum()  # sum V |psi| ~ the domain area
    assert np.abs(masses - masses[0]).max() / scale < 1e-12
    if form == "brassel_bretin":
        assert np.abs(areas / areas[0] - 1).max() < 0.015
    else:
        assert areas[-1] == pytest.approx(areas[0], rel=0.08)
        assert areas[-1] == pytest.approx(areas[5], rel=0.01)


SPHERE = """
[scene]
model = "allen_cahn"
dim = 3
dtype = "float64"
[domain]
lo = [0.0, 0.0, 0.0]
hi = [1.0, 1.0, 1.0]
periodic = [true, true, true]
[particles]
spacing = 0.041666666666666664
[physics]
epsilon = 0.08
[initial]
psi = "tanh((0.35 - r) / (sqrt(2) * 0.08))"
[time]
t_end = 0.015
[output]
frames = 6
fields = ["psi"]
hdf5 = false
usd = false
"""


def test_allen_cahn_sphere_shrinks_in_3d():
    # Reference: V = -M kappa with kappa = 2 / R for a sphere: R^2 = R0^2 - 4 M t. Jittered
    # h = 1/24, eps = 1.92 h; R from the volume of psi > 0. Measured slope / (-4M) = 1.006
    # (1.024 at h = 1/32).
    sim = Simulation(parse_scene(SPHERE), device="cpu", progress=False)
    obs = frames(sim, lambda m: (m.t, (volume(m)[m.state["psi"].numpy() > 0].sum() * 3 / (4 * np.pi)) ** (2 / 3)))
    t, r2 = np.array(obs).T
    assert np.polyfit(t, r2, 1)[0] / (-4.0) == pytest.approx(1.0, abs=0.04)


def test_allen_cahn_plain_form_does_not_conserve_mass():
    eps = 0.04
    sim = Simulation(scene("allen_cahn", f"epsilon = {eps}", disc(0.3, eps), t_end=0.02), device="cpu", progress=False)
    masses = frames(sim, mass)
    # the disc shrinks: measured mass change 0.24 (relative to sum V = 1)
    assert abs(masses[-1] - masses[0]) / volume(sim.model).sum() > 0.1


# ---------------------------------------------------------------------------------------------- Cahn-Hilliard
@pytest.mark.parametrize("mobility, variable", [("constant", "symmetric"), ("degenerate", "symmetric"),
                                                 ("degenerate", "concentration")])
def test_cahn_hilliard_mass_to_round_off_and_energy_decreases(mobility, variable, device):
    # Reference: div(M grad mu) integrates to zero on a periodic domain, so sum V psi is constant,
    # and E = int f + eps^2/2 |grad psi|^2 is a Lyapunov functional (Cahn & Hilliard 1958).
    # Spinodal decomposition from noise about the mean 0.2 (inside the spinodal |psi| < 1/sqrt 3;
    # for the concentration c in [0, 1] the mean 0.6, spinodal 0.21 < c < 0.79), checked at 40
    # frames. Measured: mass change <= 3e-16 relative; energy falls monotonically by 27 % (constant
    # M), 25 % (degenerate M) and, with M <= M0/4, 25 % by t = 0.08 (concentration).
    physics = f'epsilon = 0.02\nmobility_form = "{mobility}"\nvariable = "{variable}"'
    conc = variable == "concentration"
    initial = "0.6 + 0.05" if conc else "0.2 + 0.1"
    sim = Simulation(scene("cahn_hilliard", physics, f'psi = "{initial} * (2 * rand() - 1)"', t_end=0.08 if conc else 0.02,
                           frames=40), device=device, progress=False)
    obs = frames(sim, lambda m: (mass(m), m.energy()))
    masses, energy = np.array(obs).T
    assert np.abs(masses - masses[0]).max() / abs(masses[0]) < 1e-12
    assert np.all(np.diff(energy) <= 1e-12 * energy[0]), energy
    assert energy[-1] < 0.85 * energy[0]


@pytest.mark.parametrize("form", ["expanded", "flux"])
def test_cahn_hilliard_rhs_converges_on_a_lattice(form):
    # Reference: psi = A sin(theta), theta = k (x + y), constant M: dpsi/dt = M lap mu =
    # 2 k^2 M mu''(theta), mu'' = A^3 (9 sin 3theta - 3 sin theta) / 4 + A sin theta
    # - 2 eps^2 k^2 A sin theta. Measured relative RMS error at h = 1/16, 1/32, 1/64 (lattice):
    # expanded 0.21, 0.058, 0.015 (slope 1.96), flux 0.51, 0.17, 0.047 (slope 1.88). On jittered
    # points the expanded form does not converge (0.22, 0.13, 0.22; the flux form 0.52, 0.17,
    # 0.055) -- see ModelCahnHilliard for why it is still the default there.
    A, eps, k = 0.6, 0.05, 2 * np.pi
    errs = []
    for h in (1 / 16, 1 / 32, 1 / 64):
        sim = Simulation(scene("cahn_hilliard", f'epsilon = {eps}\ndivergence = "{form}"\nconserve = false',
                               f'psi = "{A} * sin({k} * (x + y))"', h=h, method="lattice"), device="cpu", progress=False)
        m = sim.model
        x = m.particles.x.numpy().astype(np.float64)
        th = k * (x[:, 0] + x[:, 1])
        mu2 = A**3 * (9 * np.sin(3 * th) - 3 * np.sin(th)) / 4 + A * np.sin(th) - 2 * eps**2 * k**2 * A * np.sin(th)
        exact = 2 * k**2 * mu2
        du = wp.zeros(m.n, dtype=wp.float64)
        m._rhs(0.0, m.integrator.y, du)
        errs.append(np.sqrt(np.mean((du.numpy() - exact) ** 2) / np.mean(exact**2)))
    assert np.log2(errs[1] / errs[2]) > 1.7, errs
    assert errs[2] < (0.02 if form == "expanded" else 0.06), errs


def test_cahn_hilliard_mass_drifts_without_the_correction():
    # Meshfree divergences on jittered points are not conservative: without removing the mean
    # of dpsi/dt the mass drifts. Measured relative drift over this run (40 frames): 1.6e-2 with
    # constant M (5.3e-2 degenerate), against 2.7e-16 with it (test above).
    sim = Simulation(scene("cahn_hilliard", "epsilon = 0.02\nconserve = false", 'psi = "0.2 + 0.1 * (2 * rand() - 1)"',
                           t_end=0.02, frames=40), device="cpu", progress=False)
    masses = np.array(frames(sim, mass))
    assert np.abs(masses - masses[0]).max() / abs(masses[0]) > 2e-3


def test_cahn_hilliard_advection_moves_the_centroid(device):
    # Reference: CH is translation invariant, so with a uniform velocity v a (near-steady) disc is
    # carried rigidly: its centroid moves by v t. Measured error (0.6e-3, 0.8e-3) after a
    # displacement of (0.1, 0.05) with M = 0.01 (h = 1/32). With M = 1 (eps ~ h) the disc lagged
    # 17 %: the discrete interface pins to the points when relaxation dominates transport.
    eps = 0.03
    motion = '\n[motion]\nvelocity = "uniform"\nvalue = [1.0, 0.5]\n'
    sim = Simulation(scene("cahn_hilliard", f"epsilon = {eps}\nmobility = 0.01\nadvection = true", disc(0.2, eps),
                           t_end=0.1, frames=2, motion=motion), device=device, progress=False)

    def centroid(m):
        w = volume(m) * 0.5 * (1 + m.state["psi"].numpy())
        return (w[:, None] * m.particles.x.numpy()[:, :2]).sum(0) / w.sum()

    c = frames(sim, centroid)
    np.testing.assert_allclose(c[-1] - c[0], [0.1, 0.05], atol=3e-3)


# ---------------------------------------------------------------------------------------------- dendrite
def tip_radii(m, j, theta0, center):
    """Largest distance from the centre of a solid point (phi > 1/2) within 0.08 rad of each of the
    2j rays theta0 + k pi / j (even k: preferred directions, odd k: between them)."""
    x = m.particles.x.numpy()[:, :2].astype(np.float64) - center
    solid = m.state["phi"].numpy() > 0.5
    r, ang = np.linalg.norm(x, axis=1), np.arctan2(x[:, 1], x[:, 0])
    out = []
    for k in range(2 * j):
        near = np.abs(np.angle(np.exp(1j * (ang - theta0 - k * np.pi / j)))) < 0.08
        out.append(r[near & solid].max())
    return np.array(out[0::2]), np.array(out[1::2])


def test_dendrite_grows_along_the_anisotropy_directions():
    # Reference: Kobayashi (1993): with eps = eps_bar (1 + delta cos(4 (theta - theta0))) the
    # crystal grows fastest along theta0 + k pi/2. Defaults of the paper (dx = 0.03) on a 2 x 2
    # periodic box; at t = 0.06 measured tips 0.656-0.675 along the preferred rays vs 0.496-0.523
    # between them (ratio >= 1.25); with delta = 0 the ratios are 0.97-1.04.
    ratios = {}
    for delta in (0.02, 0.0):
        sim = Simulation(scene("dendrite", f"delta = {delta}", 'phi = "where(r < 0.1, 1.0, 0.0)"', h=0.03, L=2.0,
                               t_end=0.06, frames=1, dtype="float32", fields='["phi", "T"]'), device="cpu",
                         progress=False)
        frames(sim, lambda m: None)
        preferred, between = tip_radii(sim.model, 4, 0.2, np.array([1.0, 1.0]))
        assert preferred.max() < 0.95  # still inside the box
        ratios[delta] = (preferred.min() / between.max(), preferred.max() / between.min())
        if delta:
            assert preferred.max() / preferred.min() < 1.08  # the four arms grow alike
    assert ratios[0.02][0] > 1.12, ratios
    assert 0.9 < ratios[0.0][0] and ratios[0.0][1] < 1.1, ratios


# ---------------------------------------------------------------------------------------------- stability
STRESS = {
    # model, physics, initial: separated phases (f'' = 2 in the bulk, where the bound is attained)
    "cahn_hilliard": ("epsilon = 0.03", disc(0.3, 0.03)),
    "allen_cahn": ("epsilon = 0.03", disc(0.3, 0.03)),
}


@pytest.mark.parametrize("model", sorted(STRESS))
def test_stability_limit_is_tight(model, tmp_path):
    # Measured (300 steps, AB2, jittered h = 1/32): 0.9x stays within max|psi| 1.02; 1.1x already
    # grows to 1.3; 1.5x overflows near step 25 for both models.
    physics, initial = STRESS[model]
    limit = Simulation(scene(model, physics, initial), device="cpu", progress=False).dt_limit
    steps = 300

    def make(factor, force=False):
        dt = factor * limit
        return scene(model, physics, initial, t_end=steps * dt, frames=1,
                     time=f"dt = {dt!r}\nforce_dt = {str(force).lower()}")

    sim = Simulation(make(0.9), device="cpu", out=tmp_path, progress=False)
    sim.run()
    assert sim.model.steps == steps and np.abs(sim.model.state["psi"].numpy()).max() < 1.1
    with pytest.raises(StabilityError, match="exceeds the stability limit"):
        Simulation(make(1.5), device="cpu", out=tmp_path, progress=False)
    with pytest.raises(NonFiniteError, match=r"field 'psi' became NaN.*1\.5x the stability limit"):
        Simulation(make(1.5, force=True), device="cpu", out=tmp_path, progress=False).run()


# ---------------------------------------------------------------------------------------------- errors, scenes
@pytest.mark.parametrize("model, physics, key", [
    ("cahn_hilliard", "epsilon = -0.1", "physics.epsilon"),
    ("cahn_hilliard", 'mobility_form = "variable"', "physics.mobility_form"),
    ("cahn_hilliard", 'variable = "c"', "physics.variable"),
    ("cahn_hilliard", 'divergence = "weak"', "physics.divergence"),
    ("cahn_hilliard", "epsilom = 0.1", "physics.epsilom"),
    ("allen_cahn", 'conservation = "yes"', "physics.conservation"),
    ("allen_cahn", "mobility = 0", "physics.mobility"),
    ("dendrite", "j = 5", "physics.j"),
    ("dendrite", "alpha = 1.2", "physics.alpha"),
    ("dendrite", "delta = 1.0", "physics.delta"),
    ("dendrite", "tau = 0.0", "physics.tau"),
    ("dendrite", 'form = "weak"', "physics.form"),
])
def test_bad_parameters_name_the_key(model, physics, key):
    with pytest.raises(InvalidSceneError, match=key.replace(".", r"\.")):
        Simulation(scene(model, physics, fields='["phi"]' if model == "dendrite" else '["psi"]'), device="cpu",
                   progress=False)


def test_dendrite_is_2d_only():
    s = scene("dendrite", fields='["phi"]')
    s.scene.dim = 3
    s.domain.lo, s.domain.hi, s.domain.periodic = [0.0] * 3, [1.0] * 3, [True] * 3
    s.motion.velocity = "uniform"
    s.motion.value = [0.0, 0.0, 0.0]
    s.particles.spacing = 0.25
    with pytest.raises(InvalidSceneError, match="scene.dim"):
        Simulation(s, device="cpu", progress=False)


@pytest.mark.parametrize("name", ["spinodal", "allen_cahn_circle", "dendrite", "dendrite_hex"])
def test_scenes_run_a_few_steps(name, tmp_path, device):
    s = load_scene(name)
    s.time.max_steps = 3
    s.output.usd = False  # the USD writer has its own tests (test_writers, test_simulation)
    summary = Simulation(s, device=device, out=tmp_path, progress=False).run()
    assert summary["steps"] == 3 and summary["frames_written"] == 2
    assert len(list_frames(tmp_path / "run.h5")) == 2


@pytest.mark.parametrize("dtype", ["float32", "float64"])
def test_kernels_compile_for_cuda(dtype):
    # CUDA code generation (sm_90 PTX through NVRTC) without a GPU, as in test_cuda_codegen.py.
    s = wp.float64 if dtype == "float64" else wp.float32
    for module in (KP, KP.make_advection_term(KA.uniform(1.0, 0.5), s).module):
        with tempfile.TemporaryDirectory() as d:
            assert wp.compile_aot_module(module, arch=90, use_ptx=True, module_dir=d)


def test_dendrite_stability_limit_is_a_safe_bound(tmp_path):
    # The dendrite's limit bounds the coupled phi-T Jacobian with the pointwise coupling K m'(T)
    # counted as if it were as stiff as the Laplacians, so it is conservative. Measured (300 AB2
    # steps, h = 0.03, 1.2 x 1.2 periodic box): 0.9x, 1.1x, 1.5x and 2.0x stay bounded; 3.0x blows
    # up in T at step 40. So: 0.9x runs, 1.5x is refused, and a forced 3x is caught and named.
    init = 'phi = "where(r < 0.1, 1.0, 0.0)"'
    base = dict(h=0.03, L=1.2, frames=1, fields='["phi", "T"]')
    limit = Simulation(scene("dendrite", "", init, **base), device="cpu", progress=False).dt_limit

    def make(factor, force=False):
        dt = factor * limit
        return scene("dendrite", "", init, t_end=300 * dt, time=f"dt = {dt!r}\nforce_dt = {str(force).lower()}",
                     **base)

    sim = Simulation(make(0.9), device="cpu", out=tmp_path, progress=False)
    sim.run()
    assert sim.model.steps == 300 and np.abs(sim.model.state["T"].numpy()).max() < 1.5
    with pytest.raises(StabilityError, match="exceeds the stability limit"):
        Simulation(make(1.5), device="cpu", out=tmp_path, progress=False)
    with pytest.raises(NonFiniteError, match=r"dendrite: field .*'T'.* 3x the stability limit"):
        Simulation(make(3.0, force=True), device="cpu", out=tmp_path, progress=False).run()
