"""Total-Lagrangian SPH solid (model ``solid``, issue 25): patch test, objectivity, the zero-energy
mode and its control, the oscillating plate of Gray, Monaghan & Swift (2001) against thin-plate
theory with the energy of the undamped vibration, quasi-static traction by dynamic relaxation,
the wave-speed time-step limit under stress, bad input, and `pntwrks run` writing a USD file.
Finer plates and longer runs: benchmarks/bench_solid.py."""

import math
import re
import subprocess
import sys

import numpy as np
import pytest

from pntwrks_warp.errors import InvalidSceneError, NonFiniteError, StabilityError
from pntwrks_warp.models.solid import cauchy_stress, lame
from pntwrks_warp.scene import load_scene, parse_scene
from pntwrks_warp.simulation import Simulation

BLOCK = """
[scene]
model = "solid"
dim = {dim}
dtype = "float64"
[domain]
lo = {lo}
hi = {hi}
[particles]
spacing = {dx}
[neighbors]
support = 3.0
[physics]
material = "{material}"
E = 1.0e6
poisson_ratio = 0.3
perturb = {perturb}
correction = {correction}
hourglass = {hourglass}
[output]
usd = false
hdf5 = false
"""
E_Y, NU = 1.0e6, 0.3
LAM, MU = lame(E_Y, NU)


def block(dim=2, material="svk", perturb=0.0, correction="true", hourglass=0.0, dx=None, extra="", hi=None):
    lo, hi = ([0.0, 0.0], [1.0, 1.0]) if dim == 2 else ([0.0, 0.0, 0.0], hi or [1.0, 0.8, 0.6])
    dx = dx or (0.05 if dim == 2 else 0.2)
    text = BLOCK.format(dim=dim, lo=lo, hi=hi, dx=dx, material=material, perturb=perturb, correction=correction,
                        hourglass=hourglass) + extra
    return Simulation(parse_scene(text), device="cpu", progress=False).model


def place(m, x):
    """Current positions (internal order, (N, 3)) and the F, P, accelerations they give."""
    m.particles.x.assign(x)
    m._forces(0.0)
    return m._f("_F").numpy().copy(), m._f("_P").numpy().copy(), m._f("_accel").numpy().copy()


def piola(F, material):
    """First Piola-Kirchhoff stress of (3, 3) F, written out independently of the kernels."""
    if material == "svk":
        Eg = 0.5 * (F.T @ F - np.eye(3))
        return F @ (LAM * np.trace(Eg) * np.eye(3) + 2 * MU * Eg)
    Fit = np.linalg.inv(F).T
    return MU * (F - Fit) + LAM * math.log(np.linalg.det(F)) * Fit


def affine(dim):
    F = np.eye(3)
    if dim == 2:
        F[:2, :2] = [[1.12, 0.23], [-0.08, 0.91]]
    else:
        F[:] = [[1.12, 0.23, -0.05], [-0.08, 0.91, 0.14], [0.06, -0.11, 1.07]]
    return F


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("material", ["svk", "neo_hookean"])
@pytest.mark.parametrize("perturb", [0.0, 0.3])
def test_patch_test_affine_motion_to_round_off(dim, material, perturb):
    """Patch test (Bonet & Lok 1999, eq. 20: the corrected gradient integrates linear fields
    exactly): x = F X + b gives every particle, free-surface ones included, F_i = F and
    P_i = P(F) to round-off (float64), on the lattice and 0.3 dx off it; without the correction
    the free-surface particles' F is off by O(1). On the lattice a uniform stress leaves the
    interior particles (2R from the faces) unforced (sum_j grad W_ij = 0 there)."""
    m = block(dim, material, perturb)
    X = m._f("_X").numpy()
    Fe = affine(dim)
    Fh, Ph, acc = place(m, X @ Fe.T + np.array([0.3, -0.2, 0.1 if dim == 3 else 0.0]))
    assert np.abs(Fh - Fe).max() < 1e-12
    Pe = piola(Fe, material)
    assert np.abs(Ph - Pe).max() < 1e-12 * np.abs(Pe).max() * 100
    sig = cauchy_stress(Fh, Ph)
    assert np.abs(sig - Pe @ Fe.T / np.linalg.det(Fe)).max() < 1e-9 * np.abs(Pe).max()
    if perturb == 0 and dim == 2:
        d = np.min(np.concatenate([X[:, :2] - [0.0, 0.0], [1.0, 1.0] - X[:, :2]], axis=1), axis=1)
        inner = d > 2 * m.R
        assert inner.sum() >= 2
        scale = np.abs(Pe).max() / (m.params.rho0 * m.particles.spacing)
        assert np.abs(acc[inner]).max() < 1e-10 * scale
    plain = block(dim, material, perturb, correction="false")
    Fp, _, _ = place(plain, X @ Fe.T)
    assert np.abs(Fp - Fe).max() > 0.05


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("material", ["svk", "neo_hookean"])
def test_rigid_rotation_is_stress_free_and_stress_rotates(dim, material):
    """Objectivity (frame indifference, e.g. Bonet & Wood 2008 sec. 5.x): a large rigid rotation
    (70 deg) and translation gives zero stress to round-off on every particle (a small-strain
    law sigma = lambda tr(eps) I + 2 mu eps, eps = sym(F) - I, would give |sigma| ~ E here); a
    rotation after a stretch rotates the Cauchy stress, sigma(Q F) = Q sigma(F) Q^T."""
    m = block(dim, material, 0.2)
    X = m._f("_X").numpy()
    a = math.radians(70.0)
    Q = np.array([[math.cos(a), -math.sin(a), 0], [math.sin(a), math.cos(a), 0], [0, 0, 1.0]])
    if dim == 3:
        b = math.radians(40.0)
        Q = Q @ np.array([[1, 0, 0], [0, math.cos(b), -math.sin(b)], [0, math.sin(b), math.cos(b)]])
    F, P, _ = place(m, X @ Q.T + 5.0)
    assert np.abs(P).max() < 1e-9 * E_Y
    assert np.abs(cauchy_stress(F, P)).max() < 1e-9 * E_Y
    eps = 0.5 * (Q + Q.T) - np.eye(3)
    assert np.abs(LAM * np.trace(eps) * np.eye(3) + 2 * MU * eps).max() > 0.3 * E_Y  # what a linear law gives
    Fe = affine(dim)
    F0, P0, _ = place(m, X @ Fe.T)
    F1, P1, _ = place(m, X @ (Q @ Fe).T)
    s0, s1 = cauchy_stress(F0, P0), cauchy_stress(F1, P1)
    assert np.abs(s1 - Q @ s0 @ Q.T).max() < 1e-9 * np.abs(s0).max()


@pytest.mark.parametrize("dim", [2, 3])
def test_zigzag_is_a_zero_energy_mode_that_hourglass_control_resists(dim):
    """The zero-energy mode (Ganzenmueller 2015, sec. 3; Swegle et al. 1995): on a lattice a
    particle-scale zigzag x = X + delta (-1)^(i+j(+k)) e_x leaves F_i = I exactly wherever the
    stencil is whole, so the interior particles (2R from the faces) feel no force at all and the
    mode would persist; with physics.hourglass = 1 every one of them is pushed back against its
    displacement, and an affine motion still gets no hourglass force (the penalty vanishes on it)."""
    dx = 0.05
    kw = dict(dim=dim, dx=dx, hi=[0.8, 0.8, 0.8])
    lo, hi = (np.zeros(2), np.array([1.0, 1.0])) if dim == 2 else (np.zeros(3), np.array([0.8, 0.8, 0.8]))
    off = block(hourglass=0.0, **kw)
    X = off._f("_X").numpy()
    idx = np.rint((X[:, :dim] - lo) / dx - 0.5).astype(int)
    delta = np.zeros_like(X)
    delta[:, 0] = 1e-3 * dx * (-1.0) ** idx.sum(axis=1)
    d = np.min(np.concatenate([X[:, :dim] - lo, hi - X[:, :dim]], axis=1), axis=1)
    inner = d > 2 * off.R
    assert inner.sum() >= 4
    F, _, acc = place(off, X + delta)
    assert np.abs(F[inner] - np.eye(3)).max() < 1e-12
    scale = E_Y * 1e-3 / (off.params.rho0 * dx)  # E delta / (rho dx^2)
    assert np.abs(acc[inner]).max() < 1e-9 * scale
    on = block(hourglass=1.0, **kw)
    _, _, acc = place(on, X + delta)
    push = (acc[inner] * delta[inner]).sum(axis=1)
    assert np.all(push < 0) and np.abs(acc[inner, 0]).min() > 0.1 * scale  # measured 0.46 scale (2D)
    _, _, acc_aff = place(on, X @ affine(dim).T)
    _, _, acc_aff0 = place(off, X @ affine(dim).T)
    assert np.abs(acc_aff - acc_aff0).max() < 1e-9 * np.abs(acc_aff0).max()


# ---------------------------------------------------------------- oscillating plate
E_P, NU_P, RHO_P, L_P, H_P = 2.0e6, 0.3975, 1000.0, 0.2, 0.02
T_PLATE = 2 * math.pi / math.sqrt(E_P * H_P**2 * (1.875 / L_P) ** 4 / (12 * RHO_P * (1 - NU_P**2)))


def plate_run(n, periods, *overrides):
    sim = Simulation(load_scene("oscillating_plate", [f"particles.spacing={H_P / n!r}", "output.usd=false",
                                                      "output.hdf5=false", *overrides]), device="cpu", progress=False)
    m = sim.model
    X = m._f("_X").numpy()
    tip = int(np.argmin(np.hypot(X[:, 0] - X[:, 0].max(), X[:, 1])))
    e0 = m.diagnostics()["energy"]
    ts, ys, de = [0.0], [0.0], []
    every = 20
    for k in range(1, int(periods * T_PLATE / sim.dt) + 1):
        m.step(sim.dt)
        if k % every == 0:
            ts.append(m.t)
            ys.append(float(m.particles.x.numpy()[tip, 1] - X[tip, 1]))
        if k % (every * 40) == 0:
            de.append(m.diagnostics()["energy"] / e0 - 1)
    m.check()
    ts, ys = np.array(ts), np.array(ys)
    s = np.flatnonzero((np.sign(ys[1:]) != np.sign(ys[:-1])) & (np.arange(len(ys) - 1) > 0))
    cross = ts[s] - ys[s] * (ts[s + 1] - ts[s]) / (ys[s + 1] - ys[s])
    return sim, cross, np.array(de), np.abs(ys).max()


def test_oscillating_plate_period_and_energy():
    """Oscillating plate of Gray, Monaghan & Swift (2001, CMAME 190:6641, sec. 6.1): L = 0.2 m,
    H = 0.02 m, E = 2 MPa, nu = 0.3975, first clamped-free bending mode (kL = 1.875). At the
    coarse H/dx = 6 over 1.25 theoretical periods at 0.9x the wave-speed limit (the default
    dt): the period from the tip's zero crossings (T/2 and T) against thin-plate theory
    omega^2 = E H^2 k^4 / (12 rho (1 - nu^2)), T = 0.2541 s; measured T = 0.2892 s (+13.8 %
    with the scene's support R = 2.6 dx = 0.43 H: the error is set by R / H and falls with
    resolution, benchmarks/bench_solid.py). The total energy (kinetic + strain + hourglass
    penalty) of the undamped vibration: measured |dE/E| <= 2.0e-3 with the default hourglass
    control (not derived from a potential); without it the discrete energy is conserved (the
    forces are its exact gradient, the step symplectic): measured 7.2e-5 over 0.4 periods."""
    sim, cross, de, amp = plate_run(6, 1.25)
    assert len(cross) == 2 and 0.1 * H_P < amp < 2 * H_P
    T = 2 * (cross[1] - cross[0])
    assert abs(cross[0] - T / 2) < 0.05 * T  # starts at zero displacement: a sine
    assert abs(T / T_PLATE - 1) < 0.18, T
    assert np.abs(de).max() < 1e-2, de
    _, _, de0, _ = plate_run(6, 0.4, "physics.hourglass=0.0")
    assert np.abs(de0).max() < 5e-4, de0


def test_traction_by_dynamic_relaxation():
    """Quasi-static bar in tension by dynamic relaxation (physics.damping): a 2D plane-strain bar
    clamped at x = 0 with a nominal traction t = 1e3 Pa on its free end reaches rest with the
    uniform axial stress sigma_xx = t away from its ends (equilibrium; small strain t/E = 1e-3)
    and the end displacement of a plane-strain bar with free sides, t L (1 - nu^2) / E over the
    free length L = 0.85 m (measured: sigma_xx mid-bar 1000.3-1001.7 Pa, end displacement
    7.736e-4 m against 7.735e-4 m; kinetic energy 1e-17 J/m at the end)."""
    text = BLOCK.format(dim=2, lo=[0.0, 0.0], hi=[1.0, 0.2], dx=0.05, material="svk", perturb=0.0,
                        correction="true", hourglass=1.0)
    text = text.replace("E = 1.0e6", "E = 1.0e6\nclamp_lo = [0.0, 0.0]\nclamp_hi = [0.15, 0.2]\n"
                        "traction = [1000.0, 0.0]\ntraction_side = \"xmax\"\ndamping = 300.0")
    sim = Simulation(parse_scene(text), device="cpu", progress=False)
    m = sim.model
    for _ in range(4000):
        m.step(sim.dt)
    m.check()
    d = m.diagnostics()
    assert d["kinetic_energy"] < 1e-6 * d["strain_energy"]
    X = m._f("_X").numpy()
    sig = cauchy_stress(m._f("_F").numpy(), m._f("_P").numpy())
    mid = (np.abs(X[:, 0] - 0.6) < 0.11) & (np.abs(X[:, 1] - 0.1) < 0.06)
    assert np.abs(sig[mid, 0, 0] / 1000.0 - 1).max() < 0.02, sig[mid, 0, 0]
    assert np.abs(sig[mid, 0, 1]).max() < 20.0
    u_end = (m.particles.x.numpy() - X)[X[:, 0] > 0.97, 0].mean()
    assert abs(u_end / (1000.0 * 0.85 * (1 - NU**2) / E_Y) - 1) < 0.01, u_end


def test_prescribed_clamp_displacement_moves_the_free_body_rigidly():
    """A clamp displaced by u_c = (0.02, -0.01) m over physics.ramp, with damping: the rest of
    the (otherwise free) bar follows as a rigid body, ending displaced by u_c everywhere with no
    stress, after the slowest (bending) mode of the cantilever, omega = 6.4 rad/s, has decayed
    (damping 15 1/s ~ 2 omega; measured after 2.7 s: displacement error 3.5e-6 m, von Mises
    0.84 Pa, E = 1 MPa)."""
    text = BLOCK.format(dim=2, lo=[0.0, 0.0], hi=[1.0, 0.2], dx=0.05, material="neo_hookean", perturb=0.0,
                        correction="true", hourglass=0.1)
    text = text.replace("E = 1.0e6", "E = 1.0e6\nclamp_lo = [0.0, 0.0]\nclamp_hi = [0.15, 0.2]\n"
                        "clamp_displacement = [0.02, -0.01]\nramp = 0.02\ndamping = 15.0")
    sim = Simulation(parse_scene(text), device="cpu", progress=False)
    m = sim.model
    for _ in range(6000):
        m.step(sim.dt)
    m.check()
    u = m.output(["displacement", "von_mises"])
    assert np.abs(u["displacement"] - [0.02, -0.01]).max() < 2e-5
    assert u["von_mises"].max() < 5.0


def test_twisting_column_3d_conserves_energy():
    """The 3D scene (twisting_column, coarse: 4 x 4 x 25 particles) through large rotations:
    the clamp does no work, so kinetic + strain (+ hourglass penalty) energy stays put
    (measured |dE/E| 1.1e-3 over 0.1 s, 200 steps, largest displacement 0.90 m)."""
    sim = Simulation(load_scene("twisting_column", ["particles.spacing=0.25", "output.usd=false",
                                                    "output.hdf5=false"]), device="cpu", progress=False)
    m = sim.model
    e0 = m.diagnostics()["energy"]
    for _ in range(int(0.1 / sim.dt)):
        m.step(sim.dt)
    m.check()
    d = m.diagnostics()
    assert d["max_displacement"] > 0.2 and abs(d["energy"] / e0 - 1) < 5e-3, d


# ---------------------------------------------------------------- stability stress
def _plate(*extra):
    return Simulation(load_scene("oscillating_plate", [f"particles.spacing={H_P / 6!r}", "output.usd=false",
                                                       "output.hdf5=false", *extra]), device="cpu", progress=False)


def test_wave_speed_limit_refused_beyond_and_blow_up_named():
    """dt <= cfl h / c, c = sqrt((lambda + 2 mu) / rho0) (the default run takes 0.9x of it and
    stays bounded: test_oscillating_plate_period_and_energy): time.dt = 1.1x is refused naming
    the wave-speed limit; with time.force_dt at 10x the watch stops the run within 50 steps
    naming the multiple and force_dt (measured over 0.05 s: 2x and 3x bounded, 4x inverted at
    step 45, 6x at step 7, 10x at step 5)."""
    sim = _plate()
    lim, why = sim.dt_limit, sim.dt_limit_reason
    assert why.startswith("wave speed") and abs(sim.dt / lim - 0.9) < 0.05
    c = math.sqrt((sim.model.lam + 2 * sim.model.mu) / 1000.0)
    assert abs(lim - 0.25 * 0.5 * sim.model.R / c) < 1e-12 and sim.model.R == 2.6 * H_P / 6
    with pytest.raises(StabilityError, match="exceeds the stability limit") as e:
        _plate(f"time.dt={1.1 * lim!r}")
    assert "wave speed" in str(e.value)
    sim = _plate(f"time.dt={10 * lim!r}", "time.force_dt=true")
    with pytest.raises((StabilityError, NonFiniteError)) as e:
        for _ in range(50):
            sim.model.step(sim.dt)
        sim.model.check()
    assert re.search(r"is (9\.\d+|10)x the stability limit", str(e.value)) and "force_dt" in str(e.value), str(e.value)


@pytest.mark.parametrize("key, value, named", [
    ("physics.poisson_ratio", "0.5", "physics.poisson_ratio"),
    ("physics.E", "-1.0", "physics.E"),
    ("physics.material", "'rubber'", "physics.material"),
    ("physics.clamp_lo", "[0.0]", "physics.clamp_lo"),
    ("physics.gravity", "[0.0, 1.0, 2.0]", "physics.gravity"),
    ("physics.traction", "[1.0, 0.0]", "physics.traction"),
    ("physics.clamp_hi", "[-0.02, 0.01]", "physics.clamp_hi"),
    ("initial.p", "1.0", "initial.p"),
    ("physics.hourglas", "1.0", "hourglass"),
    ("domain.periodic", "[true, false]", "domain.periodic"),
])
def test_bad_input_names_the_key(key, value, named):
    with pytest.raises(InvalidSceneError, match=named.replace(".", r"\.")):
        _plate(f"{key}={value}")


def test_restart_is_bit_exact(tmp_path):
    """A plate run stopped at frame 2 and restarted from its HDF5 file ends bit for bit like the
    uninterrupted run (the reference lists and corrections rebuilt from the stored start)."""
    args = [f"particles.spacing={H_P / 4!r}", "time.t_end=0.004", "output.frames=4", "output.usd=false"]
    full = Simulation(load_scene("oscillating_plate", args), device="cpu", progress=False, out=tmp_path / "a")
    full.run()
    part = Simulation(load_scene("oscillating_plate", args + ["time.max_steps=" + str(2 * full.steps_per_frame)]),
                      device="cpu", progress=False, out=tmp_path / "b")
    part.run()
    again = Simulation.restart(tmp_path / "b" / "run.h5", progress=False)
    again.resume()
    names = ["velocity", "displacement", "stress"]
    a, b = full.model.output(names), again.model.output(names)
    np.testing.assert_array_equal(full.particles.positions(), again.particles.positions())
    for n in names:
        np.testing.assert_array_equal(a[n], b[n])


def test_graph_steps_match_direct_steps():
    """time.graph = 'on': the recorded step (a CUDA graph on a GPU; on the CPU the same sync-free
    launches) gives the particles of the direct steps bit for bit; physics.ramp refuses it."""
    args = [f"particles.spacing={H_P / 4!r}", "time.max_steps=60", "output.frames=3", "output.usd=false",
            "output.hdf5=false"]
    a = Simulation(load_scene("oscillating_plate", args), device="cpu", progress=False)
    b = Simulation(load_scene("oscillating_plate", args + ["time.graph='on'"]), device="cpu", progress=False)
    a.run()
    b.run()
    assert b.model.steps == a.model.steps == 60
    np.testing.assert_array_equal(a.particles.positions(), b.particles.positions())
    with pytest.raises(InvalidSceneError, match="physics.ramp"):
        Simulation(load_scene("oscillating_plate", args + ["time.graph='on'", "physics.ramp=0.1"]), device="cpu",
                   progress=False)


@pytest.mark.usd
def test_pntwrks_run_writes_a_usd_animation_of_the_deforming_body(tmp_path):
    """`pntwrks run oscillating_plate` (shortened) writes run.h5 and a run.usd that opens: an
    animated UsdGeom.Points whose positions are the deformed ones (X + displacement of the HDF5
    frame) with the stress and von Mises primvars."""
    import h5py
    from pxr import Usd, UsdGeom

    out = tmp_path / "plate"
    cmd = [sys.executable, "-m", "pntwrks_warp", "run", "oscillating_plate", "--out", str(out), "--quiet",
           "--device", "cpu", "--set", f"particles.spacing={H_P / 4!r}", "--set", "time.t_end=0.01",
           "--set", "output.frames=2"]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    stage = Usd.Stage.Open(str(out / "run.usd"))
    pts = UsdGeom.Points(stage.GetPrimAtPath("/World/particles"))
    api = UsdGeom.PrimvarsAPI(pts)
    names = {p.GetPrimvarName() for p in api.GetPrimvars()}
    assert {"displacement", "von_mises", "stress", "velocity"} <= names
    with h5py.File(out / "run.h5", "r") as f:
        frames = sorted(f["frames"])
        g0, g2 = f["frames"][frames[0]], f["frames"][frames[-1]]
        x0, x2, u2 = g0["positions"][()], g2["positions"][()], g2["displacement"][()]
    assert np.abs(u2).max() > 1e-4
    np.testing.assert_allclose(x2, x0 + u2, atol=1e-6)
    p2 = np.array(pts.GetPointsAttr().Get(Usd.TimeCode(stage.GetEndTimeCode())))[:, :2]
    np.testing.assert_allclose(p2, x2, atol=1e-6)


@pytest.mark.parametrize("dim, dtype", [(2, "float32"), (3, "float64")])
def test_kernels_compile_for_cuda(dim, dtype):
    """One code path for CPU and CUDA: the module compiles to sm_90 PTX (NVRTC) without a GPU."""
    import tempfile

    import warp as wp

    from pntwrks_warp.kernels.solid import make_solid_kernels

    k = make_solid_kernels(dim, getattr(wp, dtype))
    with tempfile.TemporaryDirectory() as d:
        assert wp.compile_aot_module(k.forces.module, arch=90, use_ptx=True, module_dir=d)
