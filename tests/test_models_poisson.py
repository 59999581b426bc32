"""The Poisson model (scene level): manufactured solutions with Dirichlet and Neumann rows.

Reference: u = sin(pi x) sin(2 pi y) + x^2, f = lap u = -5 pi^2 sin(pi x) sin(2 pi y) + 2, the
exact normal derivative on the right edge (the same problem as scenes/poisson.toml).
"""

import numpy as np
import pytest

from pntwrks_warp.errors import InvalidSceneError
from pntwrks_warp.scene import load_scene
from pntwrks_warp.simulation import Simulation


def poisson(h, method="scattered", solver="bicgstab", tmp=None):
    sc = load_scene("poisson")
    sc.particles.spacing = h
    sc.particles.method = method
    sc.physics["solver"] = solver
    sc.output.hdf5 = sc.output.usd = sc.output.png = False
    sim = Simulation(sc, device="cpu", out=tmp, progress=False)
    return sim, sim.run()


@pytest.mark.parametrize("method", ["jittered", "scattered"])
def test_manufactured_solution_converges(tmp_path, method):
    hs = [1 / 16, 1 / 24, 1 / 36]
    errs = [poisson(h, method, tmp=tmp_path)[1]["error_rms"] for h in hs]
    slope = np.polyfit(np.log(hs), np.log(errs), 1)[0]
    assert slope > 1.6, (slope, errs)  # second-order GFDM: measured 1.89 (jittered), 1.91 (scattered)
    assert errs[-1] < 1e-2, errs  # measured RMS 4.3e-3 at h = 1/36


def test_relaxation_agrees_with_krylov(tmp_path):
    _, krylov = poisson(1 / 16, tmp=tmp_path)
    sim, relax = poisson(1 / 16, solver="relaxation", tmp=tmp_path)
    assert relax["solve"]["iterations"] > 10 * krylov["solve"]["iterations"]  # why the seed's method is slow
    assert relax["error_rms"] == pytest.approx(krylov["error_rms"], rel=1e-3)


def test_pure_neumann_is_refused(tmp_path):
    sc = load_scene("poisson")
    sc.particles.spacing = 1 / 16
    sc.boundary[0].type = "neumann"
    with pytest.raises(InvalidSceneError, match="fixed only up to a constant"):
        Simulation(sc, device="cpu", out=tmp_path, progress=False)


def test_laplace_scene_reproduces_the_separable_solution(tmp_path, device):
    sc = load_scene("laplace")
    sc.particles.spacing = 1 / 32
    sc.output.hdf5 = sc.output.usd = sc.output.png = False
    s = Simulation(sc, device=device, out=tmp_path, progress=False).run()
    assert s["error_max"] < 1e-3 and s["solve"]["residual"] < 1e-9  # measured 2.8e-4, residual 7e-11


@pytest.mark.parametrize("dtype", ["float64", "float32"])
def test_the_matrix_comes_from_weights_built_once_in_either_layout(tmp_path, dtype):
    """A Poisson operator keeps its float64 CSR weights for the matrix (keep_float64), in the
    SELL layout too: one build, and the same solution as with the CSR layout. "auto" means CSR
    here on CUDA too (no SELL copy for a model that only assembles)."""
    out = []
    for layout in ("auto", "csr", "sell"):
        sc = load_scene("poisson")
        sc.particles.spacing = 1 / 16
        sc.particles.dtype = dtype
        sc.operator.layout = layout
        sc.output.hdf5 = sc.output.usd = sc.output.png = False
        sim = Simulation(sc, device="cpu", out=tmp_path / layout, progress=False)
        sim.run()
        op = sim.model.op
        assert op.keep_float64 and op.n_builds == 1 and op._W64 is not None
        assert (op._sell_w is not None) == (layout == "sell") and op.layout == ("csr" if layout == "auto" else layout)
        out.append(sim.model.output(["u"])["u"])
    np.testing.assert_array_equal(out[0], out[1])
    np.testing.assert_array_equal(out[0], out[2])


def poisson3d(h, z_faces=True, method="scattered"):
    """The poisson scene with dim = 3 (the manufactured solution does not depend on z); with
    ``z_faces`` the z faces get its exact normal derivative, 0."""
    from pntwrks_warp.scene import BoundarySpec

    sc = load_scene("poisson")
    sc.scene.dim = 3
    sc.domain.lo, sc.domain.hi, sc.domain.periodic = [0.0] * 3, [1.0] * 3, [False] * 3
    sc.particles.spacing, sc.particles.method = h, method
    sc.output.hdf5 = sc.output.usd = sc.output.png = False
    if z_faces:
        sc.boundary.append(BoundarySpec(tags=["zmin", "zmax"], type="neumann", value=0.0))
    return sc


def test_3d_poisson_without_conditions_on_some_faces_is_refused(tmp_path):
    """Issue 21: the poisson scene with dim = 3 ran past 600 s (64k points) with no output: its
    z faces had no [[boundary]] condition, so their rows were the PDE on one-sided stencils and
    the problem had no boundary condition there; BiCGSTAB stalled (relative residual 0.3 from
    iteration 40 on, measured at h = 1/12) and ran to maxiter = N. It is refused, naming the tags."""
    with pytest.raises(InvalidSceneError, match=r"242 boundary points have no \[\[boundary\]\] condition .*"
                                                r"zmin \(121\), zmax \(121\)"):
        Simulation(poisson3d(1 / 12, z_faces=False), device="cpu", out=tmp_path, progress=False)


def test_3d_poisson_converges(tmp_path):
    """Reference: the manufactured solution of the module docstring (z-independent, so du/dn = 0
    on the z faces). Measured RMS errors 5.8e-2 / 3.9e-2 / 2.8e-2 at h = 1/8, 1/10, 1/12 (slope 1.8)
    in 40-50 BiCGSTAB iterations; h = 1/40 (68921 points) converged in 160 iterations, 18 s."""
    hs = [1 / 8, 1 / 10, 1 / 12]
    out = [Simulation(poisson3d(h), device="cpu", out=tmp_path / str(k), progress=False).run()
           for k, h in enumerate(hs)]
    errs = [s["error_rms"] for s in out]
    slope = np.polyfit(np.log(hs), np.log(errs), 1)[0]
    assert slope > 1.5, (slope, errs)
    assert all(s["solve"]["iterations"] < 200 for s in out), [s["solve"] for s in out]


def test_a_stalled_solve_stops_early_naming_its_residual(tmp_path, monkeypatch, capsys):
    """linear.solve stops a Krylov solve whose residual stops falling with ConvergenceError naming
    the residual, long before maxiter (here the ill-posed system of the refused scene above, with
    the refusal switched off; before, BiCGSTAB ran all N = 2197 iterations), and the Poisson model
    reports the progress of a solve that takes longer than 5 s on stderr."""
    from pntwrks_warp.errors import ConvergenceError
    from pntwrks_warp.models import poisson as P

    monkeypatch.setattr(P.ModelPoisson, "_check_boundary_covered", lambda self: None)
    monkeypatch.setattr(P._SolveProgress, "FIRST", 0.0)
    monkeypatch.setattr(P._SolveProgress, "EVERY", 0.0)
    sim = Simulation(poisson3d(1 / 12, z_faces=False), device="cpu", out=tmp_path, progress=False)
    with pytest.raises(ConvergenceError, match=r"stopped early, stalled: no 1 % decrease .* in 1000 iterations") as e:
        sim.run()
    assert e.value.info.iterations <= 1100 < e.value.info.maxiter
    err = capsys.readouterr().err
    assert "poisson: bicgstab on 2197 unknowns: iteration 10, relative residual" in err


def _disc_errors(method, seed, hs, tmp_path):
    """Max errors of the poisson scene's manufactured solution with Dirichlet values on a disc of
    minimum-distance random points (tests/point_sets.py, centre (0.5, 0.5), radius 0.5), support
    3.1 h, at each spacing in ``hs``."""
    from point_sets import TAG_NAMES, min_distance

    from pntwrks_warp.particles import Domain, ParticleSet
    from pntwrks_warp.scene import BoundarySpec

    out = []
    for h in hs:
        sc = load_scene("poisson")
        sc.particles.spacing, sc.operator.method = h, method
        sc.boundary = [BoundarySpec(tags=["boundary"], type="dirichlet", value=sc.physics["exact"])]
        sc.output.hdf5 = sc.output.usd = sc.output.png = False
        x, nrm, tags, _ = min_distance("ball", h, seed=seed)
        p = ParticleSet.from_numpy(x, normals=nrm, tags=tags, tag_names=TAG_NAMES, spacing=h,
                                   domain=Domain((0.0, 0.0), (1.0, 1.0), (False, False)), device="cpu", dtype="float64")
        sim = Simulation(sc, device="cpu", out=tmp_path / f"{seed}_{h}", progress=False, particles=p)
        out.append(sim.run()["error_max"])
    return np.array(out)


def test_mls_poisson_on_a_disc_converges_steadily(tmp_path):
    """Issue 21: MLS Poisson was erratic in h on a disc. Measured here before the WLS fallback of
    MLS Laplacian rows that lean on negative weights (OperatorMLS._diffuse_fallback), max errors at
    h = 0.025, 0.0175, 0.0125, 0.01: seed 0: 7.1e-2, 2.7e-2, 3.8e-3, 1.2e-2; seed 1: 5.6e-3,
    7.9e-3, 1.1e-2, 9.7e-4; seed 2: 4.6e-3, 2.5e-3, 7.5e-3, 2.6e-3. After: 3.0e-3, 2.3e-3, 1.2e-3,
    7.7e-4 / 3.9e-3, 1.8e-3, 1.4e-3, 5.5e-4 / 4.0e-3, 4.2e-3, 8.7e-4, 6.3e-4 (GFDM: 7e-3, 3.4e-3,
    1.7e-3, 1.1e-3). Reference: the manufactured solution (module docstring). Asserted per point
    set: no refinement raises the max error by more than 10 %, and the fitted slope is > 1.4."""
    hs = [0.025, 0.0175, 0.0125, 0.01]
    for seed in range(3):
        e = _disc_errors("mls", seed, hs, tmp_path)
        slope = np.polyfit(np.log(hs), np.log(e), 1)[0]
        assert np.all(e[1:] < 1.1 * e[:-1]) and slope > 1.4, (seed, e, slope)
