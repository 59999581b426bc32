"""Heat equation on points and the boundary conditions every field model shares.

References: eigenmode decay u = exp(-2 pi^2 beta t) sin(pi x) sin(pi y) of the unit square with
u = 0 on the boundary; a manufactured quadratic-in-space solution u = (1 + x^2 + 2 y^2) e^{-t}
with source s = u_t - beta lap u (GFDM reproduces quadratics exactly, so with Dirichlet,
Neumann or Robin values taken from it the remaining error is the time integrator's).
"""

import math

import numpy as np
import pytest

from pntwrks_warp.errors import InvalidSceneError, NonFiniteError, StabilityError
from pntwrks_warp.scene import parse_scene
from pntwrks_warp.simulation import Simulation

BASE = """
[scene]
model = "heat"
dim = 2
dtype = "{dtype}"
[domain]
lo = [0.0, 0.0]
hi = [1.0, 1.0]
[particles]
method = "{method}"
spacing = {h}
boundary = true
[neighbors]
support = 3.1
[physics]
diffusivity = {beta}
source = "{source}"
[initial]
u = "{u0}"
[time]
t_end = {t_end}
order = {order}
{extra_time}
[output]
frames = 1
fields = ["u"]
hdf5 = false
usd = false
"""

MODE = "sin(pi*x)*sin(pi*y)"
QUAD = "(1 + x**2 + 2*y**2)*exp(-t)"


def scene(bcs="", *, h=1 / 24, beta=0.1, source="0.0", u0=MODE, t_end=0.2, order=2, method="jittered",
          dtype="float64", extra_time=""):
    text = BASE.format(h=h, beta=beta, source=source, u0=u0, t_end=t_end, order=order, method=method,
                       dtype=dtype, extra_time=extra_time) + bcs
    return parse_scene(text)


DIRICHLET0 = """
[[boundary]]
tags = ["boundary"]
type = "dirichlet"
value = 0.0
"""


def run(sc, tmp_path, device="cpu"):
    sim = Simulation(sc, device=device, out=tmp_path, progress=False)
    sim.run()
    x = sim.particles.positions()
    return sim, x, sim.model.output(["u"])["u"]


def test_eigenmode_decays_at_the_analytic_rate(tmp_path, device):
    sim, x, u = run(scene(DIRICHLET0), tmp_path, device)
    exact = np.sin(np.pi * x[:, 0]) * np.sin(np.pi * x[:, 1]) * math.exp(-2 * np.pi**2 * 0.1 * 0.2)
    err = np.abs(u - exact).max() / exact.max()
    assert err < 5e-3, err  # measured 3.3e-3 (h = 1/24, jittered, GFDM, AB2)


@pytest.mark.parametrize("method", ["jittered", "scattered"])
def test_eigenmode_error_converges_in_space(tmp_path, method):
    errs, hs = [], [1 / 12, 1 / 18, 1 / 27]
    for k, h in enumerate(hs):
        sim, x, u = run(scene(DIRICHLET0, h=h, method=method, t_end=0.1), tmp_path / str(k))
        exact = np.sin(np.pi * x[:, 0]) * np.sin(np.pi * x[:, 1]) * math.exp(-2 * np.pi**2 * 0.1 * 0.1)
        errs.append(np.sqrt(np.mean((u - exact) ** 2)))
    slope = np.polyfit(np.log(hs), np.log(errs), 1)[0]
    assert slope > 1.6, (slope, errs)  # second-order GFDM Laplacian: measured 1.92 (jittered and scattered)


def _quad_bc(kind):
    # u = (1 + x^2 + 2 y^2) e^{-t}: grad u = e^{-t} (2x, 4y); du/dn = n . grad u
    dudn = "exp(-t)*(2*x*nx + 4*y*ny)"
    if kind == "dirichlet":
        return f'\n[[boundary]]\ntags = ["boundary"]\ntype = "dirichlet"\nvalue = "{QUAD}"\n'
    if kind == "neumann":
        # Neumann everywhere but one Dirichlet face (pure Neumann fixes u only up to a constant)
        return (f'\n[[boundary]]\ntags = ["xmin", "xmax", "ymax"]\ntype = "neumann"\nvalue = "{dudn}"\n'
                f'\n[[boundary]]\ntags = ["ymin"]\ntype = "dirichlet"\nvalue = "{QUAD}"\n')
    return f'\n[[boundary]]\ntags = ["boundary"]\ntype = "robin"\na = 1.0\nb = 0.5\nvalue = "{QUAD} + 0.5*{dudn}"\n'


@pytest.mark.parametrize("kind", ["dirichlet", "neumann", "robin"])
def test_manufactured_quadratic_with_each_boundary_condition(tmp_path, kind):
    """Space is exact (quadratic field), so the error is AB2's and must fall like dt^2; a lagging
    boundary condition would show as first order in dt."""
    beta = 0.1
    source = f"-{QUAD} - 6*{beta}*exp(-t)"  # u_t - beta lap u
    errs, dts = [], []
    for safety in (0.9, 0.3):
        sc = scene(_quad_bc(kind), beta=beta, source=source, u0=QUAD, t_end=0.3)
        sc.time.safety = safety
        sim, x, u = run(sc, tmp_path / str(safety))
        exact = (1 + x[:, 0] ** 2 + 2 * x[:, 1] ** 2) * math.exp(-0.3)
        errs.append(np.abs(u - exact).max())
        dts.append(sim.dt)
    slope = math.log(errs[0] / errs[1]) / math.log(dts[0] / dts[1])
    assert errs[0] < 5e-5, errs  # measured 1.4e-5 (Dirichlet), 2.3e-5 (Neumann), 1.8e-5 (Robin)
    assert slope > 1.8, (slope, errs)  # measured 2.0 for each


def test_neumann_rows_without_gradient_normals_are_refused(tmp_path):
    sc = scene(_quad_bc("neumann"))
    sc.particles.boundary = False
    with pytest.raises(InvalidSceneError, match="no points carry|no boundary tag"):
        Simulation(sc, device="cpu", out=tmp_path, progress=False)


def test_unknown_tag_and_field_are_named(tmp_path):
    with pytest.raises(InvalidSceneError, match=r"boundary\[0\].tags: no boundary tag 'xmid'.*xmax"):
        Simulation(scene('\n[[boundary]]\ntags = ["xmid"]\n'), device="cpu", out=tmp_path, progress=False)
    with pytest.raises(InvalidSceneError, match=r"boundary\[0\].field: 'T' is not a field"):
        Simulation(scene('\n[[boundary]]\nfield = "T"\n'), device="cpu", out=tmp_path, progress=False)
    with pytest.raises(InvalidSceneError, match=r"initial.u: unknown name 'q'"):
        Simulation(scene(DIRICHLET0, u0="q*x"), device="cpu", out=tmp_path, progress=False)


@pytest.mark.parametrize("order", [1, 2])
def test_stability_limit_sharp_from_measured_spectrum(tmp_path, order):
    """0.9x the limit stays bounded; 1.5x is refused; forced, the blow-up is caught and named."""
    probe = Simulation(scene(DIRICHLET0, order=order), device="cpu", out=tmp_path / "p", progress=False)
    limit = probe.dt_limit
    t_end = 400 * limit
    ok = scene(DIRICHLET0, order=order, t_end=t_end, extra_time=f"dt = {0.9 * limit!r}")
    sim, x, u = run(ok, tmp_path / "ok")
    assert np.abs(u).max() <= 1.0
    bad = scene(DIRICHLET0, order=order, t_end=t_end, extra_time=f"dt = {1.5 * limit!r}")
    with pytest.raises(StabilityError, match="exceeds the stability limit"):
        Simulation(bad, device="cpu", out=tmp_path / "bad", progress=False)
    forced = scene(DIRICHLET0, order=order, t_end=t_end, extra_time=f"dt = {1.5 * limit!r}\nforce_dt = true")
    with pytest.raises(NonFiniteError, match=r"heat: field 'u' became .* likely cause: dt = .* is 1.5x the stability"):
        run(forced, tmp_path / "forced")


def test_diagnostics_report_mass_and_change(tmp_path):
    sc = scene(DIRICHLET0)
    sc.output.hdf5 = True
    sim, x, u = run(sc, tmp_path)
    lines = (tmp_path / "diagnostics.jsonl").read_text().splitlines()
    assert len(lines) == 2  # initial frame + 1
    import json

    last = json.loads(lines[-1])
    assert last["mass_u"] < json.loads(lines[0])["mass_u"]  # heat leaves through the cold walls
    assert last["max_change_u"] > 0 and last["dt"] == pytest.approx(sim.dt)


def test_unstable_operator_is_named_as_the_likely_cause(tmp_path):
    # Plain least squares (unit weights) gives a Laplacian with eigenvalues of positive real part on
    # jittered points: measured (benchmarks/bench_models.py) heat at h = 1/128 blows up within the
    # measured |lambda|max limit (here at step 47); the error must point at the operator.
    sc = scene(DIRICHLET0, h=1 / 128, t_end=0.1)
    sc.operator.method = "ls"
    with pytest.raises(NonFiniteError, match=r"within the linear stability limit.*operator.method = 'ls'.*use gfdm"):
        run(sc, tmp_path)
