"""Energy and species transport in the Navier-Stokes projection model (physics.energy,
physics.species, Boussinesq buoyancy; pntwrks_warp.models.navier_stokes): conduction across a
slab against its exact solution (steady Nu = 1 and the transient's second-order convergence),
a species advected and diffused by a uniform flow against the exact solution (measured slope),
the differentially heated cavity at Ra 1e3 against de Vahl Davis (1983), restart, bad input."""

import math

import numpy as np
import pytest

from pntwrks_warp.errors import InvalidSceneError
from pntwrks_warp.scene import load_scene, parse_scene
from pntwrks_warp.simulation import Simulation


def _cavity(h, t_end, frames=1, physics=None, initial=None, safety=None):
    sc = load_scene("natural_convection")
    if safety:
        sc.time.safety = safety
    sc.particles.spacing = h
    sc.time.t_end, sc.output.frames = t_end, frames
    sc.output.usd = sc.output.hdf5 = sc.output.png = False
    sc.physics.update(physics or {})
    if initial:
        sc.initial = initial
    return Simulation(sc, device="cpu", progress=False)


def _run(sim):
    m = sim.model
    for _ in range(sim.scene.output.frames):
        for _ in range(sim.steps_per_frame):
            m.step(sim.dt)
        m.check()
    return m.diagnostics()


# conduction across the slab 0 <= x <= 1 (walls T = +-1/2 at x = 0, 1, adiabatic y = 0, 1, no
# buoyancy so U = 0): T = 1/2 - x + A sin(2 pi x) exp(-4 pi^2 kappa t) exactly, and the Nusselt
# number of either wall, -dT/dx at the wall, 1 - 2 pi A exp(-4 pi^2 kappa t)
A, KAPPA = 0.2, 0.1
SLAB = {"buoyancy": [0.0, 0.0], "kappa": KAPPA}
SLAB_T0 = {"T": f"0.5 - x + {A}*sin(2*pi*x)"}


def _slab_exact(x, t):
    return 0.5 - x + A * np.sin(2 * np.pi * x) * math.exp(-4 * math.pi**2 * KAPPA * t)


def test_conduction_reaches_the_linear_profile_with_nusselt_one():
    """Pure conduction (no buoyancy, U = 0): the steady state is the linear profile T = 1/2 - x
    and Nu = 1 on both walls (the analytic slab solution). h = 1/16 to t = 5 (the transient
    decayed to A exp(-4 pi^2 kappa t) = 5e-10): measured |T - (1/2 - x)| 9.9e-10 and |Nu - 1| 6.2e-9
    (GFDM is exact on linear fields, so what is left is the transient); the velocity stays 0."""
    sim = _cavity(1 / 16, 5.0, physics=SLAB, initial=SLAB_T0)
    d = _run(sim)
    m = sim.model
    x, T = m.particles.positions(), m.output(["T"])["T"]
    assert np.abs(T - (0.5 - x[:, 0])).max() < 1e-6
    assert abs(d["nusselt_hot"] - 1) < 1e-6 and abs(d["nusselt_cold"] - 1) < 1e-6
    assert d["max_speed"] == 0.0


def test_conduction_transient_converges_at_second_order():
    """The slab's transient against its exact solution at t = 0.25 (the sin mode decayed to
    exp(-pi^2 / 10) = 0.37 of its start) on lattices h = 1/8, 1/16, 1/32, time.safety = 0.3
    (the time error, O(dt^2) = O(h^4), kept below the space error): measured largest
    |T - exact| 9.0e-3, 2.4e-3, 6.4e-4 (slopes 1.93, 1.89) and |Nu_hot - exact| 7.2e-2,
    1.3e-2, 3.0e-3 (the one-sided wall gradient; slopes 2.47, 2.11)."""
    hs = [1 / 8, 1 / 16, 1 / 32]
    et, en = [], []
    for h in hs:
        sim = _cavity(h, 0.25, physics=SLAB, initial=SLAB_T0, safety=0.3)
        d = _run(sim)
        m = sim.model
        x, T = m.particles.positions(), m.output(["T"])["T"]
        et.append(np.abs(T - _slab_exact(x[:, 0], m.t)).max())
        en.append(abs(d["nusselt_hot"] - (1 - 2 * math.pi * A * math.exp(-4 * math.pi**2 * KAPPA * m.t))))
    st = np.diff(np.log(et)) / np.diff(np.log(hs))
    sn = np.diff(np.log(en)) / np.diff(np.log(hs))
    assert np.all(st > 1.8), (et, st)
    assert np.all(sn > 1.8), (en, sn)


SPECIES = """
[scene]
model = "navier_stokes"
dtype = "float64"
[domain]
hi = [1.0, 1.0]
periodic = [true, true]
[particles]
method = "lattice"
spacing = {h}
[neighbors]
support = 3.1
[physics]
nu = 0.01
species = ["dye"]
diffusivity = 0.01
[initial]
u = 1.0
v = 0.5
dye = "sin(2*pi*(x + y))"
[time]
t_end = 0.5
[output]
frames = 1
hdf5 = false
usd = false
"""


def test_species_advected_and_diffused_converges_at_second_order():
    """A passive species in the uniform flow U = (1, 1/2) of a periodic box (itself an exact
    Navier-Stokes solution): c = exp(-8 pi^2 D t) sin(2 pi (x - t + y - t/2)) exactly. The
    advection, its upwind term (alpha 0.25) and the diffusion at t = 0.5 on lattices h = 1/16,
    1/24, 1/32: measured largest error 0.326, 0.151, 0.086 (slopes 1.90, 1.95; the wave has 11
    points per wavelength at h = 1/16 and travels 0.8 wavelengths: the central gradient's phase
    error dominates)."""
    hs = [1 / 16, 1 / 24, 1 / 32]
    errs = []
    for h in hs:
        sim = Simulation(parse_scene(SPECIES.format(h=h)), device="cpu", progress=False)
        m = sim.model
        assert m.fields == ("u", "v", "dye", "pressure")
        _run(sim)
        x, c = m.particles.positions(), m.output(["dye"])["dye"]
        t = m.t
        exact = math.exp(-8 * math.pi**2 * 0.01 * t) * np.sin(2 * np.pi * (x[:, 0] - t + x[:, 1] - 0.5 * t))
        errs.append(np.abs(c - exact).max())
    slopes = np.diff(np.log(errs)) / np.diff(np.log(hs))
    assert np.all(slopes > 1.8), (errs, slopes)


def test_natural_convection_ra1e3_against_de_vahl_davis():
    """The differentially heated cavity at Ra 1e3, Pr 0.71 (the natural_convection scene)
    against de Vahl Davis (1983, Int. J. Numer. Methods Fluids 3:249), benchmark solution: mean
    Nu 1.118, max u on x = 1/2 3.649, max v on y = 1/2 3.697 (units kappa / L). Lattice h = 1/16
    (289 points) to t = 10 (Nu steady to 1e-4): measured Nu 1.1275 on both walls (+0.85 %),
    u_max 3.663 (+0.38 %), v_max 3.728 (+0.84 %). At h = 1/32 the benchmark
    (benchmarks/bench_natural_convection.py) measured Nu 1.1195 (+0.13 %), u_max 3.651
    (+0.04 %), v_max 3.699 (+0.06 %), at h = 1/64 1.1181, 3.649, 3.696 (within 0.02 %): the
    deviation falls by 6.5x, 9x, 14x from h = 1/16 to 1/32, so at h = 1/16 it is the discretisation
    error, and the bounds 1.5 % / 1 % / 1.5 % are those measured deviations with margins of
    1.8x, 2.6x, 1.8x (run-to-run the result is deterministic; the margin is for changes of the
    scheme that keep its accuracy), not the tolerance the method reaches on finer points.
    The centro-symmetry of the problem makes Nu_hot = Nu_cold at every time."""
    sim = _cavity(1 / 16, 10.0, frames=2)
    d = _run(sim)
    assert abs(d["nusselt_hot"] / 1.118 - 1) < 0.015, d["nusselt_hot"]
    assert abs(d["nusselt_cold"] - d["nusselt_hot"]) < 1e-3 * d["nusselt_hot"]
    assert abs(d["midline_u_max_nd"] / 3.649 - 1) < 0.01, d["midline_u_max_nd"]
    assert abs(d["midline_v_max_nd"] / 3.697 - 1) < 0.015, d["midline_v_max_nd"]
    assert d["max_change_T"] / sim.dt < 1e-3  # close to steady


def test_natural_convection_restart_is_bit_exact(tmp_path):
    """A natural-convection run cut at frame 2 and restarted ends bit for bit as the uninterrupted
    run (T is state; the Nusselt diagnostics agree)."""
    from test_restart import _assert_identical_runs, _interrupted_and_restarted

    def make():
        s = load_scene("natural_convection")
        s.particles.spacing = 1 / 16
        s.time.t_end, s.output.frames = 0.4, 4
        s.output.png = s.output.usd = False
        return s

    full, part, whole, again = _interrupted_and_restarted(make, tmp_path, "cpu", stop_frame=2)
    for s in (whole, again):
        s["pressure_solve"].pop("seconds")
    _assert_identical_runs(full, part, whole, again)
    assert whole["nusselt_hot"] == again["nusselt_hot"]


def _scene(physics: str = "", boundary: str = "") -> str:
    return f"""
[scene]
model = "navier_stokes"
[particles]
method = "lattice"
spacing = 0.125
boundary = true
[physics]
{physics}
[[boundary]]
tags = ["boundary"]
field = "u"
[[boundary]]
tags = ["boundary"]
field = "v"
{boundary}
"""


T_WALLS = '[[boundary]]\ntags = ["boundary"]\nfield = "T"\n'


@pytest.mark.parametrize("physics,boundary,match", [
    ("energy = true", "", "condition on 'T'"),
    ("energy = true\nkappa = -1.0", T_WALLS, "physics.kappa"),
    ("kappa = 0.1", "", "physics.kappa is given but physics.energy is off"),
    ("buoyancy = [0.0, -1.0]", "", "physics.buoyancy is given but physics.energy is off"),
    ("energy = true\ngravity = [0.0, -9.81]", T_WALLS, "gravity and physics.expansion go together"),
    ("energy = true\nbuoyancy = [0.0, -1.0]\ngravity = [0.0, -9.81]\nexpansion = 1e-3", T_WALLS, "both given"),
    ("energy = true\nbuoyancy = [0.0, -1.0, 0.0]", T_WALLS, "3 values for a 2D scene"),
    ("species = [\"a\", \"b\"]\ndiffusivity = [0.1]", "", "1 values for 2 species"),
    ("species = [\"pressure\"]", "", "not a free field name"),
    ("species = true", "", "condition on 'c'"),
    ("energy = true\nbuoyancy = [0.0, -1.0]", T_WALLS, "velocity_scale"),
])
def test_bad_input_is_refused(physics, boundary, match):
    """Energy or species without a boundary condition on the scalar, a negative diffusivity,
    scalar keys without their switch, inconsistent buoyancy keys, clashing species names, and
    buoyancy with no temperature difference to set the velocity scale: refused naming the key."""
    with pytest.raises(InvalidSceneError, match=match):
        Simulation(parse_scene(_scene(physics, boundary)), device="cpu", progress=False)


def test_no_scalar_kernels_without_energy_or_species():
    """Skip what a scene doesn't need: the cavity's state has no scalar fields and its step runs
    no scalar or buoyancy kernel
    (test_scalar_advection_can_be_switched_off)."""
    from pntwrks_warp.kernels import navier_stokes as KN
    from pntwrks_warp.models import navier_stokes as NS

    sc = load_scene("cavity")
    sc.particles.spacing = 1 / 8
    m = Simulation(sc, device="cpu", progress=False).model
    assert m.fields == ("u", "v", "pressure") and m.scalars == () and m._gb is None
    called = []
    real = NS.launch
    NS.launch = lambda k, *a, **kw: (called.append(k), real(k, *a, **kw))
    try:
        m.step(1e-3)
    finally:
        NS.launch = real
    assert KN.scalar_rhs not in called and KN.add_buoyancy not in called


def test_scalar_advection_can_be_switched_off():
    """With ``advect = False`` (what a model whose points move with the flow sets) the species
    only diffuses in place although U = (1, 1/2): the run gives the dye bit for bit the values of
    the same run with U = 0, and against c = exp(-8 pi^2 D t) sin(2 pi (x + y)) (h = 1/16, t =
    0.5) the error is the Laplacian's, measured 1.95e-2 (4.97e-3 at h = 1/32), where the
    advected dye would be off by O(1)."""
    runs, dt = [], None
    for u, v, advect in ((1.0, 0.5, False), (0.0, 0.0, True)):
        sc = parse_scene(SPECIES.format(h=1 / 16).replace("u = 1.0\nv = 0.5", f"u = {u}\nv = {v}"))
        sc.time.dt = dt  # the same steps (at rest no CFL limit)
        sim = Simulation(sc, device="cpu", progress=False)
        dt = sim.dt
        sim.model.advect = advect
        _run(sim)
        runs.append(sim.model)
    m = runs[0]
    assert np.abs(m.state["u"].numpy() - 1.0).max() < 1e-12  # the flow did move
    c, c0 = (r.output(["dye"])["dye"] for r in runs)
    assert np.array_equal(c, c0)
    x = m.particles.positions()
    exact = math.exp(-8 * math.pi**2 * 0.01 * m.t) * np.sin(2 * np.pi * (x[:, 0] + x[:, 1]))
    assert np.abs(c - exact).max() < 0.04


SLOT = """
[scene]
model = "navier_stokes"
dim = {dim}
dtype = "float64"
[domain]
hi = {hi}
periodic = {periodic}
[particles]
method = "lattice"
spacing = {h}
boundary = true
[neighbors]
support = {support}
[physics]
nu = 1.0
energy = true
kappa = 1.0
buoyancy = {gb}
[initial]
T = "0.5 - x"
[[boundary]]
tags = ["boundary"]
field = "u"
[[boundary]]
tags = ["boundary"]
field = "v"
{w}
[[boundary]]
tags = ["xmin"]
field = "T"
value = 0.5
[[boundary]]
tags = ["xmax"]
field = "T"
value = -0.5
[time]
t_end = 1.5
[output]
frames = 1
hdf5 = false
usd = false
"""


def _slot(dim, h):
    """Largest |v - exact| / max |v|, |Nu_hot - 1|, |Nu_cold - 1| of the slot at t = 1.5."""
    periodic = "[" + ", ".join(["false"] + ["true"] * (dim - 1)) + "]"
    w = '[[boundary]]\ntags = ["boundary"]\nfield = "w"' if dim == 3 else ""
    sc = parse_scene(SLOT.format(dim=dim, h=h, hi=[1.0, 2.0] + [1.0] * (dim - 2), periodic=periodic,
                                 support=3.1 if dim == 2 else 2.5, gb=[0.0, -12.0] + [0.0] * (dim - 2), w=w))
    sim = Simulation(sc, device="cpu", progress=False)
    d = _run(sim)
    m = sim.model
    x, vel = m.particles.positions(), m.output(["velocity"])["velocity"]
    exact = x[:, 0] * (2 * x[:, 0] - 1) * (x[:, 0] - 1)
    return np.abs(vel[:, 1] - exact).max() / np.abs(exact).max(), abs(d["nusselt_hot"] - 1), abs(d["nusselt_cold"] - 1)


def test_vertical_slot_conduction_regime():
    """The differentially heated vertical slot (walls x = 0, 1 at T = +-1/2, periodic along the
    vertical y (length 2) and in 3D along z, g beta = 12 along -y, nu = kappa = 1, from rest):
    the steady state of the conduction regime (Batchelor 1954, Q. Appl. Math. 12:209) is exact
    for the Boussinesq equations, T = 1/2 - x (Nu = 1: U . grad T = 0) and the cubic
    v = x (2x - 1)(x - 1) (g beta / 12 nu), u = w = 0: the buoyancy coupling, in 2D and 3D from
    one code path. t = 1.5 (the slowest transient mode decayed to exp(-pi^2 t) = 4e-7): measured
    largest |v - exact| / max |v| in 2D 5.2e-2 (h = 1/8) and 7.1e-3 (h = 1/16), slope 2.85 (GFDM
    is exact on quadratics, not on the cubic), in 3D 1.04e-2 (h = 1/8, support 2.5 h; the bound
    0.02 is 2x that); |Nu - 1| measured 3e-15 (T stays linear, on which GFDM is exact)."""
    e8, e16, e3 = _slot(2, 1 / 8), _slot(2, 1 / 16), _slot(3, 1 / 8)
    assert math.log2(e8[0] / e16[0]) > 1.8, (e8, e16)
    assert e3[0] < 0.02, e3
    assert max(e8[1:] + e16[1:] + e3[1:]) < 1e-10


@pytest.mark.parametrize("dtype,tol", [("float64", 1e-8), ("float32", 1e-6)])
def test_heat_source_gives_the_parabolic_profile(dtype, tol):
    """A uniform heat source q = 1 K/s in the slab with both walls at T = 0 (kappa = 1, U = 0):
    the steady profile T = q x (1 - x) / (2 kappa) (exact; GFDM is exact on quadratics). h = 1/8,
    t = 2.5 (transient decayed to exp(-pi^2 t) = 2e-11), float64 and float32: measured largest
    error 4.5e-12 and 8.2e-8. With one wall temperature there is no Nusselt number to report."""
    sc = load_scene("natural_convection")
    sc.scene.dtype = dtype
    sc.particles.spacing = 1 / 8
    sc.time.t_end, sc.output.frames = 2.5, 1
    sc.output.usd = sc.output.hdf5 = sc.output.png = False
    sc.physics.update({"buoyancy": [0.0, 0.0], "kappa": 1.0, "heat_source": 1.0})
    for b in sc.boundary:
        if b.field == "T" and b.type == "dirichlet":
            b.value = 0.0
    sim = Simulation(sc, device="cpu", progress=False)
    d = _run(sim)
    m = sim.model
    x, T = m.particles.positions(), m.output(["T"])["T"]
    err = np.abs(T - 0.5 * x[:, 0] * (1 - x[:, 0])).max()
    assert err < tol, err
    assert "nusselt_hot" not in d
