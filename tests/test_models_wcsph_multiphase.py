"""The multiphase form of the wcsph model (``physics.densities``; kernels.wcsph_multiphase): scene
validation, the two-layer tank at rest against each layer's hydrostatic pressure (density ratios
1000 and 10), the two-phase dam break's surge front against Martin & Moyce (1952), and the
Rayleigh-Taylor instability's early growth against linear theory. The single-phase path is the
unchanged single-phase kernels (its numbers: tests/test_models_wcsph.py).

Coarse resolutions (about a minute in all on 2 CPU cores with a warm kernel cache); finer runs:
benchmarks/bench_wcsph_multiphase.py and the ``slow`` tests."""

import tempfile

import numpy as np
import pytest
import warp as wp

from pntwrks_warp.errors import InvalidSceneError
from pntwrks_warp.kernels.wcsph_multiphase import make_wcsph_multiphase_kernels
from pntwrks_warp.scene import load_scene
from pntwrks_warp.simulation import Simulation

from test_models_wcsph import MM_A225, MM_A1125

G = 9.81
A = 0.05715


def sim_of(name, *overrides):
    sc = load_scene(name, ["output.hdf5=false", "output.usd=false", *overrides])
    return Simulation(sc, device="cpu", progress=False)


def frames(sim, n):
    """Run ``n`` frames, yield after each (the model checked)."""
    m = sim.model
    for _ in range(n):
        for _ in range(sim.steps_per_frame):
            m.step(sim.dt)
        m.check()
        yield m


# ---------------------------------------------------------------- validation
@pytest.mark.parametrize("overrides, match", [
    (["physics.densities=[1000.0]"], "phase without a density"),
    (["physics.viscosities=[1e-6]"], "physics.viscosities: 1 value"),
    (["physics.sound_speeds=[10.0, -1.0]"], r"physics.sound_speeds\[1\]"),
    (["physics.gammas=[7.0, 0.5]"], r"physics.gammas\[1\]"),
    (["physics.shift=1.0"], "physics.shift with physics.densities"),
    (["physics.rho0=1000.0"], "physics.rho0 with physics.densities"),
    (['physics.walls=["xmin", "xmax", "ymin"]'], "physics.background_pressure > 0 needs a closed tank"),
    (["physics.densities=[1000.0, 0.0]"], r"physics.densities\[1\]"),
    (['physics.phase_expression="where(y > 0.5, 2, 0)"'], "physics.phase_expression and \\[\\[phases\\]\\]"),
])
def test_multiphase_scene_errors(overrides, match):
    """Bad multiphase input is refused naming the key."""
    with pytest.raises(InvalidSceneError, match=match):
        sim_of("two_layer_tank", "particles.spacing=0.1", *overrides)


def test_multiphase_keys_need_densities():
    """Multiphase keys and [[phases]] on a single-phase scene are refused, not ignored."""
    with pytest.raises(InvalidSceneError, match="physics.background_pressure needs physics.densities"):
        sim_of("hydrostatic", "particles.spacing=0.1", "physics.background_pressure=10.0")
    sc = load_scene("two_layer_tank", ["output.hdf5=false", "output.usd=false", "particles.spacing=0.1"])
    del sc.physics["densities"], sc.physics["gammas"], sc.physics["background_pressure"]
    with pytest.raises(InvalidSceneError, match=r"\[\[phases\]\]: the wcsph model reads phase regions only"):
        Simulation(sc, device="cpu", progress=False)


def test_single_phase_pays_nothing():
    """One fluid (no physics.densities) takes the single-phase kernels: no multiphase module
    built, no per-phase arrays."""
    sim = sim_of("hydrostatic", "particles.spacing=0.1", "time.t_end=0.01")
    assert sim.model.multiphase is False and not hasattr(sim.model, "KM")


# ---------------------------------------------------------------- two-layer tank at rest
def two_layer(ratio, t_end, frames_n, *extra, dx=0.05):
    """Run the tank (dx = 0.05 m: 20 x 20 fluid particles) and return the largest hydrostatic
    pressure error of the water layer and of the air layer (each against its own head, the
    pressures and heights averaged over the frames of the run's second half: the column's acoustic
    breathing, period 4 H / c, is hardly damped), the largest speed / sqrt(g H), and the largest
    interface drift of either phase [dx]."""
    sim = sim_of("two_layer_tank", f"particles.spacing={dx!r}", f"time.t_end={t_end}", f"output.frames={frames_n}",
                 f"physics.densities=[1000.0, {1000.0 / ratio}]", *extra)
    rw, ra = 1000.0, 1000.0 / ratio
    y0 = sim.particles.positions()[:, 1]
    ph = sim.model.output(["phase"])["phase"]
    speed, P, Y = 0.0, [], []
    for k, m in enumerate(frames(sim, frames_n)):
        out = m.output(["pressure", "velocity", "tags"])
        f = out["tags"] == 0
        speed = max(speed, float(np.linalg.norm(out["velocity"][f], axis=1).max()))
        if 2 * k >= frames_n:
            P.append(out["pressure"])
            Y.append(sim.particles.positions()[:, 1])
    p, y = np.mean(P, axis=0), np.mean(Y, axis=0)
    exact = np.where(y > 0.5, ra * G * (1.0 - y), ra * G * 0.5 + rw * G * (0.5 - y))
    d = (p - exact)[f]
    air = ph[f] == 1
    d -= d[air].mean()  # a closed tank's pressure level is set by its fluid's total volume, not by the EOS
    err_w = float(np.abs(d[~air]).max() / (rw * G * 0.5))
    err_a = float(np.abs(d[air]).max() / (rw * G * 0.5))
    y = sim.particles.positions()[:, 1]
    drift = max(abs(y[f & (ph == 0)].max() - y0[f & (ph == 0)].max()),
                abs(y[f & (ph == 1)].min() - y0[f & (ph == 1)].min())) / dx
    return err_w, err_a, speed / np.sqrt(G * 1.0), drift, sim.model


def test_two_layer_tank_ratio_1000():
    """Water under air (1000 : 1, air gamma 1.4, one Tait B; the scene's alpha = 0.1), closed 1 m
    tank, 0.3 s (sqrt(H/g) = 0.32 s), pressures averaged over t = 0.15-0.3 s: against p = p_0 +
    rho_a g (1 - y) in the air and p_0 + rho_a g 0.5 + rho_w g (0.5 - y) in the water (p_0 the
    level), and at rest. Measured (CPU, float32): water error 3.8 % of rho_w g 0.5, the air's
    0.005 % (5 % of its own head rho_a g 0.5, which is 0.1 % of the water's), max |u| = 0.0026
    sqrt(g H), interface drift 0.02 dx; each phase's mass exact. (To t = 1 s: 4.0 %, 0.0044.)"""
    err_w, err_a, u, drift, m = two_layer(1000.0, 0.3, 8)
    assert err_w < 0.06, err_w
    assert err_a < 0.0003, err_a
    assert u < 0.01, u
    assert drift < 0.25, drift
    d = m.diagnostics()
    assert d["phase_mass"] == m.initial["phase_mass"]


def test_two_layer_tank_ratio_10():
    """The same at density ratio 10, 0.6 s, averaged over t = 0.3-0.6 s. Measured (CPU, float32):
    water error 4.8 %, air 0.18 % of rho_w g 0.5 (1.8 % of its own head), max |u| = 0.0019
    sqrt(g H), drift 0.011 dx (to t = 2 s: 4.2 %, 0.0047). With alpha = 0.02 instead this tank
    overturned by t = 1.2 s (max |u| = 1.1 sqrt(g H)); with both gammas 7 it stayed still."""
    err_w, err_a, u, drift, _ = two_layer(10.0, 0.6, 8)
    assert err_w < 0.07, err_w
    assert err_a < 0.005, err_a
    assert u < 0.01, u
    assert drift < 0.25, drift


# ---------------------------------------------------------------- two-phase dam break
def two_phase_front(nper, t_T, n_frames):
    fac = float(np.sqrt(2 * G / A))
    sim = sim_of("dam_break_two_phase", f"particles.spacing={A / nper!r}", f"time.t_end={t_T / fac!r}",
                 f"output.frames={n_frames}")
    T, Z = [0.0], [1.0]
    for m in frames(sim, n_frames):
        out = m.output(["tags", "phase"])
        water = (out["tags"] == 0) & (out["phase"] == 0)
        T.append(m.t * fac)
        Z.append((sim.particles.positions()[water, 0].max() + 0.5 * A / nper) / A)
    pts = np.concatenate([MM_A1125, MM_A225])
    pts = pts[pts[:, 0] <= T[-1]]
    return float(np.abs(np.interp(pts[:, 0], T, Z) - pts[:, 1]).max()), len(pts), np.array(T), np.array(Z), sim


def test_two_phase_dam_break_front():
    """Water column (a = 8 dx) collapsing in an air-filled closed tank (Colagrossi & Landrini 2003,
    density ratio 1000), to T = t sqrt(2 g / a) = 2, against Martin & Moyce (1952) Fig. 3 (6 points
    with T <= 2). Measured (CPU, float32): largest |Z/a - Z_exp/a| = 0.17, max |rho/rho0_k - 1| =
    1.0 % (a = 10 dx to T = 3: 0.27 over 9 points; the single-phase model at a = 20 dx: 0.26);
    each phase's mass exact."""
    dev, npts, T, Z, sim = two_phase_front(8, 2.0, 4)
    assert npts == 6
    assert dev < 0.4, dev
    assert np.all(np.diff(Z) >= -0.05)  # the front advances
    d = sim.model.diagnostics()
    assert d["phase_mass"] == sim.model.initial["phase_mass"]
    assert d["max_density_deviation"] < 0.05


@pytest.mark.slow
def test_two_phase_dam_break_front_fine():
    """The same at a = 15 dx to T = 3 (9 points)."""
    dev, npts, _, _, _ = two_phase_front(15, 3.0, 6)
    assert npts == 9 and dev < 0.4, dev


# ---------------------------------------------------------------- Rayleigh-Taylor
RT_A = 0.8 / 2.8  # Atwood number (1.8 - 1) / (1.8 + 1)
RT_K = 2.0 * np.pi  # one wavelength across the unit-wide box
RT_NU = 8.418e-4  # Re = sqrt((L/2)^3 g) / nu = 420, L = 1, g = 1


def rt_linear_rate(nu=RT_NU, atwood=RT_A, k=RT_K, g=1.0):
    """Linear growth rate of a viscous Rayleigh-Taylor mode with equal kinematic viscosities, the
    usual approximation sigma = sqrt(A g k + nu^2 k^4) - nu k^2 (Chandrasekhar 1961, ch. X; as
    used by Mikaelian 1993, Phys. Rev. E 47:375): 1.307 /s here (inviscid sqrt(A g k) = 1.340)."""
    return float(np.sqrt(atwood * g * k + nu**2 * k**4) - nu * k**2)


def rt_amplitude(sim):
    """Interface amplitude: per column of width dx, the midpoint between the lowest heavy and the
    highest light particle, projected on the mode -sin(2 pi x) (the initial y = 1 - eta sin(2 pi x))."""
    m = sim.model
    x = sim.particles.positions()
    out = m.output(["tags", "phase"])
    f = out["tags"] == 0
    heavy, light = f & (out["phase"] == 1), f & (out["phase"] == 0)
    dx = sim.particles.spacing
    nb = int(round(1.0 / dx))
    col = np.clip((x[:, 0] / dx).astype(int), 0, nb - 1)
    h = np.array([0.5 * (x[heavy & (col == c), 1].min() + x[light & (col == c), 1].max()) for c in range(nb)])
    xc = (np.arange(nb) + 0.5) * dx
    return float(-2.0 * np.mean((h - h.mean()) * np.sin(2 * np.pi * xc)))


def rt_growth(dx, eta0, t_end, n_frames, *extra):
    """Amplitudes eta(t) at the frames of a run from eta(0)."""
    sim = sim_of("rayleigh_taylor", f"particles.spacing={dx!r}", f"time.t_end={t_end!r}", f"output.frames={n_frames}",
                 f'physics.phase_expression="where(y > 1 - {eta0!r}*sin(2*pi*x), 1, 0)"', *extra)
    T, E = [0.0], [rt_amplitude(sim)]
    for m in frames(sim, n_frames):
        T.append(m.t)
        E.append(rt_amplitude(sim))
    return np.array(T), np.array(E), sim


RT_PERIODIC = ("domain.periodic=[true, false]", 'physics.walls=["ymin", "ymax"]')
"""The scene made periodic in x: a single mode sin(2 pi x) is then an eigenmode of linear theory (in
the walled box of the standard set-up it is not: the side walls stop the mode's horizontal flow
u ~ cos(2 pi x) at x = 0, 1, and the box's own modes are cos(n pi x))."""


def rt_rate(dx, t_fit=1.0):
    """Growth rate fitted to eta(t) = eta0 cosh(sigma t) (linear theory from rest) at t = t_fit,
    from eta0 = 0.05 (k eta0 = 0.31: the early, nearly linear phase), periodic in x."""
    T, E, _ = rt_growth(dx, 0.05, t_fit, 2, *RT_PERIODIC)
    return float(np.arccosh(E[-1] / E[0]) / T[-1])


def test_rayleigh_taylor_early_growth():
    """Rayleigh-Taylor (rayleigh_taylor scene: density ratio 1.8, Re 420; periodic in x, walls at
    y = 0, 2) from a small mode eta0 = 0.05 at dx = 1/30: the amplitude grows as eta0 cosh(sigma t)
    with sigma against linear theory sqrt(A g k + nu^2 k^4) - nu k^2 = 1.307 /s. Measured (CPU,
    float32): sigma = 0.97 /s at t = 1 (26 % low), 1.03 /s at dx = 1/45 (21 % low, the slow test):
    approaching linear theory slowly as the interface, smeared over the kernel's support R =
    2.6 dx (kR = 0.55 at dx = 1/30), sharpens."""
    s_lin = rt_linear_rate()
    assert abs(s_lin - 1.307) < 1e-3
    s = rt_rate(1.0 / 30.0)
    assert 0.6 * s_lin < s < 1.05 * s_lin, (s, s_lin)


@pytest.mark.slow
def test_rayleigh_taylor_growth_converges():
    """The fitted rate moves towards linear theory as dx shrinks (1/30 -> 1/45)."""
    s_lin = rt_linear_rate()
    coarse, fine = rt_rate(1.0 / 30.0), rt_rate(1.0 / 45.0)
    assert abs(fine - s_lin) < abs(coarse - s_lin), (coarse, fine, s_lin)


# ---------------------------------------------------------------- CUDA code generation
@pytest.mark.parametrize("dim, dtype", [(2, wp.float32), (3, wp.float64)])
def test_multiphase_kernels_compile_for_cuda(dim, dtype):
    """CUDA code generation (sm_90 PTX through NVRTC) without a GPU, as tests/test_cuda_codegen.py."""
    module = make_wcsph_multiphase_kernels(dim, dtype, "wendland_c2").module
    with tempfile.TemporaryDirectory() as d:
        assert wp.compile_aot_module(module, arch=90, use_ptx=True, module_dir=d)


def test_multiphase_3d_builds_and_steps():
    """The one code path in 3D: a coarse two-layer box builds, starts hydrostatic per layer and steps."""
    sim = sim_of("two_layer_tank", "scene.dim=3", "domain.lo=[0.0, 0.0, 0.0]", "domain.hi=[0.4, 0.4, 0.4]",
                 "particles.spacing=0.1", "time.t_end=0.002", "output.frames=1",
                 'physics.walls=["xmin", "xmax", "ymin", "ymax", "zmin", "zmax"]', "physics.gravity=[0.0, 0.0, -9.81]",
                 "phases[0].lo=[0.0, 0.0, 0.2]", "phases[0].hi=[0.4, 0.4, 0.4]")
    ph = sim.model.output(["phase", "tags"])
    assert set(np.unique(ph["phase"][ph["tags"] == 0])) == {0, 1}
    for _ in frames(sim, 1):
        pass
    d = sim.model.diagnostics()
    assert d["phase_mass"] == sim.model.initial["phase_mass"] and np.isfinite(d["energy"])


def test_multiphase_graph_steps_match():
    """time.graph = 'on' (sync-free steps; on the CPU launched one by one) gives the plain run's
    numbers bit for bit with several phases."""
    ov = ("particles.spacing=0.1", "time.max_steps=100", "output.frames=2")
    a, b = sim_of("two_layer_tank", *ov), sim_of("two_layer_tank", *ov, "time.graph='on'")
    a.run()
    b.run()
    np.testing.assert_array_equal(a.particles.positions(), b.particles.positions())
    np.testing.assert_array_equal(a.model.output(["pressure"])["pressure"], b.model.output(["pressure"])["pressure"])
