"""Transport models (advection-diffusion, reaction-diffusion, Burgers) against closed-form or
published references, stability stress tests at 0.9x / 1.5x the limit, parameter errors, and
smoke runs of the built-in scenes. Bounds are set from measured values (in the comments) with
margins; measured on the CPU, float64 unless said."""

import numpy as np
import pytest
import warp as wp

from pntwrks_warp.errors import InvalidSceneError, NonFiniteError, StabilityError
from pntwrks_warp.expressions import Expression
from pntwrks_warp.models.transport import gray_scott_reaction_norm, streamline_xi
from pntwrks_warp.scene import load_scene, parse_scene
from pntwrks_warp.simulation import Simulation
from pntwrks_warp.writers import list_frames, read_frame


def scene(model, h, physics, initial, *, lo=(0.0, 0.0), hi=(1.0, 1.0), periodic=None, boundary=(), motion="",
          t_end=1.0, frames=1, dtype="float64", method="jittered", extra=""):
    """TOML text of a small 2D scene (boundary: list of (field, value) Dirichlet conditions on all tags)."""
    per = f"periodic = {str(list(periodic)).lower()}" if periodic else ""
    bnd = "".join(f'[[boundary]]\nfield = "{f}"\nvalue = {_toml(v)}\n' for f, v in boundary)
    return f"""
[scene]
model = "{model}"
dtype = "{dtype}"
[domain]
lo = {list(lo)}
hi = {list(hi)}
{per}
[neighbors]
support = 3.0
[particles]
spacing = {h}
method = "{method}"
boundary = {str(bool(boundary)).lower()}
{motion}
[physics]
{_table(physics)}
[initial]
{_table(initial)}
{bnd}
[time]
t_end = {t_end}
{extra}
[output]
frames = {frames}
fields = [{", ".join(f'"{k}"' for k in initial)}]
usd = false
"""


def _toml(v):
    return f'"{v}"' if isinstance(v, str) else repr(v)


def _table(d):
    return "\n".join(f"{k} = {_toml(v)}" for k, v in d.items())


def run(text, device="cpu", out=None, **time):
    s = parse_scene(text)
    for k, v in time.items():
        setattr(s.time, k, v)
    sim = Simulation(s, device=device, out=out or "/tmp/pntwrks_transport_test", progress=False)
    sim.run()
    return sim


def error(sim, field, expr):
    m = sim.model
    x = m.particles.x.numpy().astype(np.float64)
    return np.abs(m.state[field].numpy() - Expression(expr)(x, m.t))


# ------------------------------------------------------------------ advection-diffusion
D_G, S_G, V_G, X_G = 0.005, 0.08, (0.5, 0.25), (0.3, 0.35)
# Free-space Gaussian: u = s^2/(s^2 + 2Dt) exp(-|x - x0 - V t|^2 / (2 (s^2 + 2Dt))) (2D heat kernel * u0)
GAUSS = (f"({S_G**2}/({S_G**2}+2*{D_G}*t))*exp(-((x-{X_G[0]}-{V_G[0]}*t)**2+(y-{X_G[1]}-{V_G[1]}*t)**2)"
         f"/(2*({S_G**2}+2*{D_G}*t)))")


def gaussian_scene(h, stabilization="none", form="linear"):
    return scene("advection_diffusion", h, {"diffusivity": D_G, "stabilization": stabilization, "form": form},
                 {"u": GAUSS}, boundary=[("u", GAUSS)], t_end=0.5,
                 motion=f'[motion]\nvelocity = "uniform"\nvalue = [{V_G[0]}, {V_G[1]}]')


def test_gaussian_advection_diffusion_converges(tmp_path, device):
    # Reference: the translated, spreading Gaussian above, with its values on the boundary.
    # Measured max errors at t = 0.5, h = 1/16, 1/32, 1/64: 0.252, 0.0894, 0.0234 (slopes 1.5, 1.93).
    errs = [error(run(gaussian_scene(h), device, tmp_path), "u", GAUSS).max() for h in (1 / 16, 1 / 32, 1 / 64)]
    slopes = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    assert errs[-1] < 0.03, errs
    assert slopes[-1] > 1.7 and slopes[0] > 1.2, (errs, slopes)


def test_streamline_diffusion_cost_and_conservative_form(tmp_path, device):
    # At cell Peclet 1.7 streamline diffusion adds (h|V|/2) xi(Pe) = 0.7 D along V: measured max
    # error 0.0953 vs 0.0894 without at h = 1/32. The conservative form differs only by u div V,
    # and the difference-form divergence of a uniform V is exactly zero.
    h = 1 / 32
    plain = run(gaussian_scene(h), device, tmp_path / "a")
    stab = run(gaussian_scene(h, "streamline"), device, tmp_path / "b")
    cons = run(gaussian_scene(h, form="conservative"), device, tmp_path / "c")
    e0, e1 = error(plain, "u", GAUSS).max(), error(stab, "u", GAUSS).max()
    assert e0 < e1 < 1.3 * e0, (e0, e1)
    np.testing.assert_allclose(cons.model.state["u"].numpy(), plain.model.state["u"].numpy(), rtol=0, atol=1e-13)
    assert streamline_xi(1e-3) == pytest.approx(1e-3 / 3, rel=1e-6) and streamline_xi(50.0) == pytest.approx(0.98)


def test_single_vortex_divergence_converges():
    # Rider-Kothe's single vortex is solenoidal; the conservative form's div V from the gradient
    # weights is its truncation error. Measured rms at h = 1/16, 1/32, 1/64: 0.0178, 0.0038,
    # 0.0009 (slopes 2.2, 2.1).
    rms = []
    for h in (1 / 16, 1 / 32, 1 / 64):
        text = scene("advection_diffusion", h, {"form": "conservative"}, {"u": 0.0},
                     motion='[motion]\nvelocity = "single_vortex"\nperiod = 2.0')
        sim = Simulation(parse_scene(text), device="cpu", out="/tmp/pntwrks_transport_test", progress=False)
        rms.append(np.sqrt(np.mean(sim.model.velocity_divergence(0.0) ** 2)))
        assert np.abs(sim.model.velocity_at(1.0).numpy()).max() < 1e-6  # the field reverses: V(T/2) = 0
    slopes = np.log2(np.array(rms[:-1]) / np.array(rms[1:]))
    assert rms[-1] < 2e-3 and slopes.min() > 1.8, (rms, slopes)


def test_variable_diffusivity_term():
    # Reference: u = ln(1 + x)/ln 2 solves div((1 + x) grad u) = 0, so the right-hand side at
    # the exact u is the discretisation residual, while D lap u and grad D . grad u are each
    # 0.7-1.44. Measured interior rms residual at h = 1/16, 1/32, 1/64: 0.0092, 0.0037, 0.0014.
    exact = "log(1 + x) / log(2)"
    res = []
    for h in (1 / 16, 1 / 32, 1 / 64):
        text = scene("advection_diffusion", h, {"diffusivity": "1 + x"}, {"u": exact}, boundary=[("u", exact)],
                     motion='[motion]\nvelocity = "uniform"\nvalue = [0.0, 0.0]')
        m = Simulation(parse_scene(text), device="cpu", out="/tmp/pntwrks_transport_test", progress=False).model
        out = wp.empty_like(m.integrator.y)
        m._rhs(0.0, m.integrator.y, out)
        res.append(np.sqrt(np.mean(out.numpy()[m.particles.tags.numpy() == 0] ** 2)))
    assert res[-1] < 3e-3 and res[0] / res[-1] > 4, res


def test_streamline_diffusion_keeps_high_peclet_bounded(tmp_path, device):
    # A slab of width 0.3 with tanh edges (width h) carried around a periodic square at cell
    # Peclet number 1.6e4. Measured up to t = 3: without stabilisation min/max reach -5.3/5.6
    # (growing x3.6 per 0.5 s); with streamline diffusion u stays in [0.0014, 0.76] (first-order
    # smearing: the slab spreads) and its mass by -0.63 % (meshfree sums do not conserve exactly).
    h = 1 / 32
    results = {}
    for stab in ("none", "streamline"):
        text = scene("advection_diffusion", h, {"diffusivity": 1e-6, "stabilization": stab},
                     {"u": f"0.5*(1+tanh((0.15-abs(x-0.5))/{h}))"}, periodic=(True, True), t_end=3.0, frames=6,
                     motion='[motion]\nvelocity = "uniform"\nvalue = [1.0, 0.0]')
        sim = Simulation(parse_scene(text), device=device, out=tmp_path / stab, progress=False)
        summary = sim.run()
        results[stab] = summary
    bad, good = results["none"]["final"], results["streamline"]["final"]
    assert bad["max_u"] > 2.0 and bad["min_u"] < -1.0, bad
    assert -1e-3 < good["min_u"] and good["max_u"] <= 1.0, good
    assert abs(results["streamline"]["mass_change_u"]) < 0.015 * results["streamline"]["initial"]["mass_u"]


# ------------------------------------------------------------------ reaction-diffusion
def test_fisher_kpp_front_speed(tmp_path, device):
    # Reference: fronts invade u = 0 at c* = 2 sqrt(D r) (KPP 1937), approached from below for
    # steep data: x(t) = sqrt(D/r) (2 r t - 3/2 ln(r t) - 3 sqrt(pi / (r t)) + ...) (Bramson 1983;
    # Ebert & van Saarloos 2000, Physica D 146:1). Two fronts leave a slab on a periodic strip;
    # their speed is d(mass)/dt / (2 W). Measured over r t in [30, 40] at h = 0.01:
    # 0.9858 c*, 1.0009 x the corrected value (h = 0.02: 0.9920 c*, 1.0071 x).
    D, r, L, W = 1e-3, 1.0, 6.0, 0.1
    text = scene("reaction_diffusion", 0.01, {"kind": "fisher_kpp", "diffusivity": D, "rate": r},
                 {"u": "where(abs(x - 0.5) < 0.2, 1.0, 0.0)"}, hi=(L, W), periodic=(True, True), t_end=40.0,
                 frames=4)
    s = parse_scene(text)
    s.output.hdf5 = True
    sim = Simulation(s, device=device, out=tmp_path, progress=False)
    sim.run()
    vol = sim.particles.volume.numpy().sum()
    frames = [read_frame(tmp_path / "run.h5", k) for k in range(len(list_frames(tmp_path / "run.h5")))]
    mass = {round(f.time): f.fields["u"].sum() * vol / sim.particles.n for f in frames}
    speed = (mass[40] - mass[30]) / 10.0 / (2 * W)
    c = 2 * np.sqrt(D * r)
    ell = np.sqrt(D / r)

    def x(t):
        return ell * (2 * r * t - 1.5 * np.log(r * t) - 3 * np.sqrt(np.pi / (r * t)))

    corrected = (x(40.0) - x(30.0)) / 10.0
    assert 0.97 * c < speed < c, speed / c
    assert speed == pytest.approx(corrected, rel=0.01)


def test_gray_scott_forms_a_pattern(tmp_path, device):
    # Pearson's seed (a square at u = 1/2, v = 1/4 with 1 % noise in u = 1, v = 0; F = 0.04,
    # k = 0.06) with D doubled in length (Du = 8e-5, Dv = 4e-5, so h = 0.02 resolves what
    # h = 0.01 does at Pearson's D). The seed splits into rings: measured (float32) variance of v
    # 2.40e-3 -> 1.59e-2 at t = 450 and the area with v > 0.1 4.0 % -> 28 %; v in [0, 0.376],
    # u in [0.288, 0.99992].
    text = scene("reaction_diffusion", 0.02,
                 {"kind": "gray_scott", "diffusivity_u": 8e-5, "diffusivity_v": 4e-5, "feed": 0.04, "kill": 0.06},
                 {"u": "where((abs(x-0.5) < 0.1) & (abs(y-0.5) < 0.1), 0.5, 1.0) * (1 + 0.01*(2*rand()-1))",
                  "v": "where((abs(x-0.5) < 0.1) & (abs(y-0.5) < 0.1), 0.25, 0.0) * (1 + 0.01*(2*rand()-1))"},
                 periodic=(True, True), t_end=450.0, dtype="float32")
    s = parse_scene(text)
    sim = Simulation(s, device=device, out=tmp_path, progress=False)
    v0 = sim.model.state["v"].numpy().copy()
    sim.run()
    v = sim.model.state["v"].numpy()
    u = sim.model.state["u"].numpy()
    assert v.var() > 4 * v0.var(), (v0.var(), v.var())
    assert (v > 0.1).mean() > 4 * (v0 > 0.1).mean()
    assert v.min() >= -1e-6 and v.max() < 0.5 and u.min() > 0.2 and u.max() < 1.001


def test_gray_scott_reaction_bound():
    # Largest 2-norm of the reaction Jacobian on the triangle u, v >= 0, u + v <= 1: at u = 0, v = 1
    # it is [[-1 - F, 0], [1, -F - k]].
    F, k = 0.04, 0.06
    corner = np.linalg.norm(np.array([[-1 - F, 0.0], [1.0, -F - k]]), 2)
    assert gray_scott_reaction_norm(F, k) == pytest.approx(corner, rel=1e-9)


# ------------------------------------------------------------------ Burgers
def cole_hopf(Re, c):
    # Fletcher (1983): u = 3/4 - 1/(4 (1 + exp((-4x + 4y - t) Re / 32))), v = 3/4 + (same)
    return f"0.75 {'-+'[c]} 1/(4*(1+exp((-4*x+4*y-t)*{Re}/32)))"


def test_cole_hopf_solution_satisfies_burgers():
    # central differences of the exact solution: residual of u_t + u u_x + v u_y - (u_xx + u_yy)/Re
    Re, d = 100.0, 1e-4
    rng = np.random.default_rng(0)
    p = np.c_[rng.uniform(0, 1, (500, 2)), np.zeros(500)]
    t = 0.3
    U = [Expression(cole_hopf(Re, c)) for c in (0, 1)]
    ex, ey = np.array([d, 0, 0]), np.array([0, d, 0])
    for f in U:
        ft = (f(p, t + d) - f(p, t - d)) / (2 * d)
        fx, fy = (f(p + ex, t) - f(p - ex, t)) / (2 * d), (f(p + ey, t) - f(p - ey, t)) / (2 * d)
        lap = (f(p + ex, t) + f(p - ex, t) + f(p + ey, t) + f(p - ey, t) - 4 * f(p, t)) / d**2
        res = ft + U[0](p, t) * fx + U[1](p, t) * fy - lap / Re
        assert np.abs(res).max() < 1e-5 * np.abs(fx).max()


def test_burgers_cole_hopf_converges(tmp_path, device):
    # Measured max |u - u_exact| (= |v - v_exact|) at t = 0.5, Re = 100, h = 1/16, 1/32, 1/64:
    # 0.0257, 0.0051, 0.00081 (slopes 2.3, 2.7; Re = 50: 3.3e-3, 5.2e-4, 1.3e-4; Re = 200: 1.7, 2.2).
    Re = 100
    errs = []
    for h in (1 / 16, 1 / 32, 1 / 64):
        text = scene("burgers", h, {"viscosity": 1.0 / Re}, {"u": cole_hopf(Re, 0), "v": cole_hopf(Re, 1)},
                     boundary=[("u", cole_hopf(Re, 0)), ("v", cole_hopf(Re, 1))], t_end=0.5)
        sim = run(text, device, tmp_path)
        errs.append(max(error(sim, "u", cole_hopf(Re, 0)).max(), error(sim, "v", cole_hopf(Re, 1)).max()))
    slopes = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    assert errs[-1] < 1.5e-3 and slopes.min() > 1.6, (errs, slopes)


def entropy_solution(x, t):
    """Inviscid Burgers, u0 = sin(2 pi x), periodic: u = sin(2 pi xi) with xi + t sin(2 pi xi) = x
    on the branch through xi = 0 (bisection), antisymmetric about the shock at x = 1/2."""
    x = np.mod(x, 1.0)
    s = np.where(x > 0.5, -1.0, 1.0)
    xx = np.where(x > 0.5, 1.0 - x, x)
    top = np.arccos(-1 / (2 * np.pi * t)) / (2 * np.pi) if t > 1 / (2 * np.pi) else 0.5
    a, b = np.zeros_like(xx), np.full_like(xx, top)
    for _ in range(60):
        m = 0.5 * (a + b)
        left = m + t * np.sin(2 * np.pi * m) < xx
        a, b = np.where(left, m, a), np.where(left, b, m)
    return s * np.sin(np.pi * (a + b))


def shock_scene(c, h=1 / 32, t_end=0.48, frames=6):
    return scene("burgers", h, {"viscosity": 0.0, "shock_viscosity": c}, {"u": "sin(2*pi*x)", "v": 0.0},
                 periodic=(True, True), t_end=t_end, frames=frames)


def test_inviscid_burgers_shock(tmp_path, device):
    # t* = 1/max|du0/dx| = 1/(2 pi) = 0.159; run to 3 t*. Measured at h = 1/32: with C = 4,
    # max|u| over the frames 1.0250 (at t = 0.24; max|u0| = 0.9987), mean |u - u_entropy| at
    # t = 0.48 0.057 (0.028 at h = 1/64: first order, as at any captured shock; 0.0067 and 0.0016
    # farther than 0.1 from it); without shock viscosity the watch fires at step 37 (t = 0.247)
    # and names the field.
    s = parse_scene(shock_scene(4.0))
    assert s.output.hdf5 and not s.output.usd  # a writer (HDF5), so diagnostics.jsonl is written
    sim = Simulation(s, device=device, out=tmp_path / "c4", progress=False)
    summary = sim.run()
    peaks = [max(abs(d["min_u"]), abs(d["max_u"])) for d in _diagnostics(tmp_path / "c4")]
    assert summary["t"] == pytest.approx(0.48) and np.all(np.isfinite(sim.model.state["u"].numpy()))
    assert max(peaks) < 1.05 * peaks[0], peaks
    x = sim.model.particles.x.numpy()[:, 0].astype(np.float64)
    l1 = np.abs(sim.model.state["u"].numpy() - entropy_solution(x, sim.model.t)).mean()
    assert l1 < 0.07, l1
    with pytest.raises(NonFiniteError, match=r"field 'u'.* at step \d+ \(t = 0\.2"):
        run(shock_scene(0.0), device, tmp_path / "c0")


def _diagnostics(path):
    import json

    return [json.loads(line) for line in open(path / "diagnostics.jsonl")]


# ------------------------------------------------------------------ stability stress tests
STRESS = {
    # diffusion-dominated problems (the real-axis limit is sharp) seeded with all modes
    "advection_diffusion": lambda h: scene(
        "advection_diffusion", h, {"diffusivity": 0.01}, {"u": "rand()"}, boundary=[("u", 0.0)],
        motion='[motion]\nvelocity = "uniform"\nvalue = [0.01, 0.0]'),
    "fisher_kpp": lambda h: scene(
        "reaction_diffusion", h, {"kind": "fisher_kpp", "diffusivity": 0.01, "rate": 1.0},
        {"u": "0.5 + 0.2 * (rand() - 0.5)"}, periodic=(True, True)),
    "gray_scott": lambda h: scene(
        "reaction_diffusion", h, {"kind": "gray_scott", "diffusivity_u": 0.01, "diffusivity_v": 0.01},
        {"u": "1 - 0.1 * rand()", "v": "0.1 * rand()"}, periodic=(True, True)),
    "burgers": lambda h: scene(
        "burgers", h, {"viscosity": 0.05}, {"u": "0.1 * sin(2*pi*x) + 0.01 * rand()", "v": "0.01 * rand()"},
        periodic=(True, True)),
}


@pytest.mark.parametrize("case", sorted(STRESS))
def test_stability_limit_is_sharp(case, tmp_path, device):
    # 0.9x the limit: bounded for 300 steps; 1.5x: refused; forced 1.5x: the watch names the field
    # (AB2 at lambda dt = -1.5 amplifies by 1.69 per step: blow-up within ~60 steps).
    text = STRESS[case](1 / 32)
    limit = Simulation(parse_scene(text), device=device, out=tmp_path, progress=False).dt_limit
    s = parse_scene(text)
    s.time.dt, s.time.t_end = 0.9 * limit, 300 * 0.9 * limit
    sim = Simulation(s, device=device, out=tmp_path, progress=False)
    sim.run()
    y0 = max(abs(v) for k, v in sim.model.initial.items() if k.startswith(("min_", "max_")))
    y1 = max(abs(v) for k, v in sim.model.diagnostics().items() if k.startswith(("min_", "max_")))
    assert sim.step_index == 300 and y1 <= 1.01 * max(1.0, y0), (y0, y1)  # reaction models tend to u = 1
    s = parse_scene(text)
    s.time.dt = 1.5 * limit
    with pytest.raises(StabilityError, match="exceeds the stability limit"):
        Simulation(s, device=device, out=tmp_path, progress=False)
    s.time.force_dt, s.time.t_end = True, 300 * 1.5 * limit
    with pytest.raises(NonFiniteError, match=r"field '(u|v)'.*1\.5x the stability limit"):
        Simulation(s, device=device, out=tmp_path, progress=False).run()


# ------------------------------------------------------------------ parameter errors
BAD = [
    ("advection_diffusion", {"form": "upwind"}, "physics.form"),
    ("advection_diffusion", {"stabilization": "supg"}, "physics.stabilization"),
    ("advection_diffusion", {"diffusivity": -1.0}, "physics.diffusivity"),
    ("advection_diffusion", {"diffusivity": "0.5 - x"}, "physics.diffusivity.*negative"),
    ("advection_diffusion", {"diffusivity": "1 + t"}, "physics.diffusivity.*no t"),
    ("advection_diffusion", {"source": "sin(q)"}, "physics.source"),
    ("advection_diffusion", {"velocity": 1.0}, "physics.velocity"),
    ("reaction_diffusion", {"kind": "brusselator"}, "physics.kind"),
    ("reaction_diffusion", {"kind": "fisher_kpp", "feed": 0.03}, "physics.feed.*fisher_kpp"),
    ("reaction_diffusion", {"kind": "gray_scott", "rate": 2.0}, "physics.rate.*gray_scott"),
    ("reaction_diffusion", {"kind": "gray_scott", "diffusivity_v": -1e-5}, "physics.diffusivity_v"),
    ("burgers", {"viscosity": -0.1}, "physics.viscosity"),
    ("burgers", {"shock_viscosity_cap": 0.0}, "physics.shock_viscosity_cap"),
]


@pytest.mark.parametrize("model,physics,match", BAD, ids=[f"{k}-{b[0]}" for k, b in enumerate(BAD)])
def test_bad_parameters_name_the_key(model, physics, match, tmp_path):
    init = {"u": 0.0, "v": 0.0} if model == "burgers" else {"u": 0.0}
    with pytest.raises(InvalidSceneError, match=match):
        run(scene(model, 0.1, physics, init), out=tmp_path)


def test_burgers_3d_has_three_fields(tmp_path):
    text = scene("burgers", 0.1, {"viscosity": 0.01}, {"u": "sin(2*pi*x)", "v": 0.0, "w": "cos(2*pi*z)"},
                 lo=(0.0, 0.0, 0.0), hi=(1.0, 1.0, 1.0), periodic=(True, True, True), t_end=0.05)
    text = text.replace('dtype = "float64"', 'dtype = "float64"\ndim = 3')
    sim = run(text, out=tmp_path)
    assert sim.model.fields == ("u", "v", "w") and np.isfinite(sim.model.state["w"].numpy()).all()
    with pytest.raises(InvalidSceneError, match="initial.w"):
        run(scene("burgers", 0.1, {}, {"u": 0.0, "w": 0.0}), out=tmp_path)


# ------------------------------------------------------------------ built-in scenes
SCENES = ["advection_diffusion", "fisher_kpp", "gray_scott", "burgers", "burgers_inviscid"]


@pytest.mark.parametrize("name", SCENES)
def test_scene_smoke(name, tmp_path, device):
    s = load_scene(name)
    s.time.max_steps = 3
    s.output.png_pixels = 32  # the snapshot path runs; a 512-pixel picture costs seconds on the CPU
    summary = Simulation(s, device=device, out=tmp_path, progress=False).run()
    assert summary["steps"] == 3 and summary["frames_written"] == 2
    assert (tmp_path / "run.h5").exists()
    if s.output.png:
        assert (tmp_path / "png" / "frame_0001.png").exists()


def test_transport_kernels_compile_for_cuda(tmp_path):
    # CUDA code generation (sm_90 PTX through NVRTC) works without a GPU: catches CUDA-only errors
    import pntwrks_warp.kernels.transport as KT

    assert wp.compile_aot_module(KT, arch=90, use_ptx=True, module_dir=str(tmp_path))


@pytest.mark.slow
def test_scene_inviscid_burgers_overshoot(tmp_path):
    # The built-in scene (h = 1/64, C = 8): measured max|u| 1.0247 at t = 0.24 (max|u0| = 0.9997),
    # energy 0.0818 at t = 0.48 against the entropy solution's 0.0984 (the shock viscosity also
    # damps the smooth part), mean |u - u_entropy| 0.037 (C = 4 gave 0.028 but 9 % overshoot). ~15 s.
    s = load_scene("burgers_inviscid")
    s.output.png = False
    sim = Simulation(s, device="cpu", out=tmp_path, progress=False)
    sim.run()
    d = _diagnostics(tmp_path)
    peaks = [max(abs(r["min_u"]), abs(r["max_u"])) for r in d]
    x = sim.model.particles.x.numpy()[:, 0].astype(np.float64)
    l1 = np.abs(sim.model.state["u"].numpy() - entropy_solution(x, sim.model.t)).mean()
    assert max(peaks) < 1.04 * peaks[0] and 0.07 < d[-1]["energy"] < 0.0984 and l1 < 0.05, (max(peaks), d[-1], l1)


@pytest.mark.slow
def test_scene_rotating_gaussian_error(tmp_path):
    # The built-in advection_diffusion scene (h = 1/64, one revolution): measured max error 0.046,
    # rms 0.0078 against the exact rotating, spreading Gaussian (its boundary expression). ~30 s.
    s = load_scene("advection_diffusion")
    s.output.png = False
    sim = Simulation(s, device="cpu", out=tmp_path, progress=False)
    sim.run()
    e = error(sim, "u", s.boundary[0].value)
    assert e.max() < 0.06 and np.sqrt(np.mean(e**2)) < 0.01, (e.max(), np.sqrt(np.mean(e**2)))
