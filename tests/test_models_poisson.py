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
