"""Smoothed-aggregation AMG preconditioner (pntwrks_warp.amg, linear.solve(preconditioner="amg")).

On the GFDM Poisson matrices of tests/test_linear.py (scattered points, Dirichlet and mixed
Dirichlet/Neumann, 2D and 3D): AMG-preconditioned BiCGSTAB needs far fewer iterations than
Jacobi-preconditioned BiCGSTAB, and the growth exponent of iterations with N (measured over three
sizes) is well below Jacobi's, measured on the same matrices; the solution meets the true residual
(recomputed with scipy); the hierarchy matches pyamg's smoothed aggregation (the CPU reference,
same algorithm: Vanek, Mandel & Brezina 1996) in coarse sizes, and its iterations are compared
with pyamg's; the V-cycle is a linear operator (what a Krylov preconditioner must be); a
preconditioner built once is reused across solves; bad input is refused by name.
"""

import numpy as np
import pyamg
import pytest
import warp as wp

from pntwrks_warp import linear as L
from pntwrks_warp.amg import AMG
from pntwrks_warp.errors import InvalidInputError
from test_linear import exact, poisson, setup

TOL = 1e-8


def iterations(A, b, pre, **kw):
    x, info = L.solve(A, b, tol=TOL, preconditioner=pre, check_every=1, maxiter=5000, **kw)
    return x, info


def exponent(ns, its):
    return float(np.polyfit(np.log(ns), np.log(its), 1)[0])


@pytest.mark.parametrize("dim,hs,fewer", [(2, (1 / 45, 1 / 90, 1 / 180), 4), (3, (1 / 13, 1 / 19, 1 / 25), 3)])
def test_amg_iterations_few_and_slowly_growing(dim, hs, fewer):
    """Iterations against N on three sizes (2D: 2e3-3.3e4 points, 3D: 2.7e3-1.8e4): AMG needs at
    most 1/fewer of Jacobi's iterations on the finest, and its growth exponent is below half of
    Jacobi's (measured when written: 2D Jacobi 70/123/257 = N^0.47, AMG 7/8/9 = N^0.09;
    3D Jacobi 17/24/31 = N^0.32, AMG 5/5/5 = N^0.00; with theta = 0, 10/14/15 and 8/9/9)."""
    ns, jac, amg = [], [], []
    for h in hs:
        ps, op, x = setup(dim, h)
        A, b, u, _, _ = poisson(ps, op, x)
        _, ij = iterations(A, b, "diag")
        xa, ia = iterations(A, b, "amg")
        S = L.to_scipy(A)
        bn = b.numpy()
        assert np.linalg.norm(bn - S @ xa.numpy()) / np.linalg.norm(bn) <= 10 * TOL
        assert np.abs(xa.numpy() - L.solve(A, b, tol=1e-11, maxiter=5000)[0].numpy()).max() < 1e-5
        ns.append(ps.n)
        jac.append(ij.iterations)
        amg.append(ia.iterations)
    sj, sa = exponent(ns, jac), exponent(ns, amg)
    print(f"dim {dim}: N {ns}, Jacobi {jac} (N^{sj:.2f}), AMG {amg} (N^{sa:.2f})")
    assert amg[-1] * fewer <= jac[-1], (jac, amg)
    assert sj > 0.15  # the comparison means something: Jacobi's count does grow
    assert sa < 0.5 * sj, (ns, jac, amg)


def test_amg_mixed_neumann_and_gmres():
    """Mixed Dirichlet/Neumann (gradient rows, not M-matrix rows): AMG with BiCGSTAB and with
    GMRES meets the true residual, in fewer iterations than Jacobi."""
    ps, op, x = setup(2, 1 / 60)
    A, b, _, _, _ = poisson(ps, op, x, neumann=("ymax",))
    M = L.make_preconditioner(A, "amg")
    _, ij = iterations(A, b, "diag")
    for method in ("bicgstab", "gmres"):
        _, ia = iterations(A, b, M, method=method, restart=30)
        assert ia.converged and ia.residual <= 10 * TOL
        assert ia.iterations * 3 <= ij.iterations, (method, ia.iterations, ij.iterations)


def test_amg_neumann_with_one_pinned_point():
    """A pressure-like system: Neumann rows on the whole boundary and one Dirichlet point (the
    constant null space pinned). AMG meets the true residual in at most a fifth of Jacobi's
    iterations (measured when written: 30 against 280; theta 0 took 24), and the solution
    matches the manufactured one to discretisation error (6.2e-3 max when written)."""
    ps, op, x = setup(2, 1 / 60)
    u, lap, grad = exact(x, 2)
    rows = np.flatnonzero(ps.tags.numpy() != 0)
    a = np.zeros(rows.size)
    a[0] = 1.0
    g = np.sum(ps.normals.numpy()[rows] * grad[rows], axis=1)
    g[0] = u[rows[0]]
    A = L.assemble(op, bc_rows=rows, bc_a=a, bc_b=1.0 - a)
    b = L.rhs(lap, rows, g)
    _, ij = L.solve(A, b, tol=TOL, maxiter=3000, check=False, stall=3000)
    xa, ia = iterations(A, b, "amg")
    assert ia.converged and ia.residual <= 10 * TOL
    assert (not ij.converged) or ia.iterations * 5 <= ij.iterations, (ia.iterations, ij.iterations)
    assert np.abs(xa.numpy() - u).max() < 2e-2


def test_amg_pure_neumann_consistent_rhs():
    """Pure Neumann (the matrix is singular: constants are its null space, A 1 = 0 to 3e-12) with a
    consistent right-hand side b = A u: the coarsest matrix is singular too (pseudo-inverse), and
    AMG-BiCGSTAB still meets the true residual, in under a fifth of Jacobi's iterations (measured
    when written: 29 against 208), with the solution u up to a constant."""
    ps, op, x = setup(2, 1 / 60)
    u = exact(x, 2)[0]
    rows = np.flatnonzero(ps.tags.numpy() != 0)
    A = L.assemble(op, bc_rows=rows, bc_a=0.0, bc_b=1.0)
    b = wp.array(L.to_scipy(A) @ u, dtype=wp.float64)
    _, ij = iterations(A, b, "diag")
    xa, ia = iterations(A, b, "amg")
    assert ia.converged and ia.iterations * 5 <= ij.iterations, (ia.iterations, ij.iterations)
    e = xa.numpy() - u
    assert np.abs(e - e.mean()).max() < 1e-6


def test_amg_against_pyamg():
    """Same algorithm as pyamg's smoothed_aggregation_solver (symmetric strength, theta 0,
    standard aggregation, Jacobi-smoothed P, omega 4/3 / rho): the first coarse level has the
    same size within 10 % (not identical: ours aggregates the undirected graph of S and S^T and
    keeps Dirichlet rows out, pyamg aggregates A's row graph as given; 273 against 254 when
    written). pyamg smooths with symmetric Gauss-Seidel (stronger, with no parallel form), so its
    BiCGSTAB needs fewer iterations: ours at most 2.5x pyamg's (11 against 8 when written)."""
    ps, op, x = setup(2, 1 / 80)
    A, b, _, _, _ = poisson(ps, op, x)
    S = L.to_scipy(A)
    M = AMG(A, theta=0.0)  # pyamg's default
    ml = pyamg.smoothed_aggregation_solver(S)
    n1, n1_ref = M.levels[1].A.nrow, ml.levels[1].A.shape[0]
    assert abs(n1 - n1_ref) <= 0.10 * n1_ref, (n1, n1_ref)
    res = []
    bn = b.numpy()
    xr = ml.solve(bn, tol=TOL, accel="bicgstab", residuals=res)
    assert np.linalg.norm(bn - S @ xr) / np.linalg.norm(bn) <= 10 * TOL
    _, ia = iterations(A, b, M)
    assert ia.iterations <= 2.5 * (len(res) - 1), (ia.iterations, len(res) - 1)


def test_vcycle_is_linear_and_reusable():
    """M(a u + v) = a M u + M v to rounding (a fixed linear operator, as BiCGSTAB and GMRES
    assume); a hierarchy built once serves several right-hand sides and a warm start needs fewer
    iterations than a cold one."""
    ps, op, x = setup(2, 1 / 40)
    A, b, u, _, _ = poisson(ps, op, x)
    M = L.make_preconditioner(A, "amg")
    rng = np.random.default_rng(0)
    p, q = (wp.array(rng.standard_normal(ps.n), dtype=wp.float64) for _ in range(2))
    Mp, Mq = M.vcycle(p).numpy(), M.vcycle(q).numpy()
    comb = wp.array(2.5 * p.numpy() + q.numpy(), dtype=wp.float64)
    got = M.vcycle(comb).numpy()
    assert np.abs(got - (2.5 * Mp + Mq)).max() <= 1e-10 * np.abs(got).max()
    _, cold = iterations(A, b, M)
    _, warm = iterations(A, b, M, x0=u + 1e-3 * np.sin(7 * x[:, 0]))
    b2 = wp.array(2.0 * b.numpy(), dtype=wp.float64)
    x2, info2 = iterations(A, b2, M)
    assert info2.converged and cold.converged and warm.converged
    assert warm.iterations < cold.iterations
    assert info2.preconditioner == "amg"


def test_options_and_errors():
    """The old preconditioner names keep working; a matrix no larger than ``max_coarse`` is solved
    by the dense coarse inverse alone; wrong input is refused by name."""
    ps, op, x = setup(2, 1 / 20)
    A, b, _, _, _ = poisson(ps, op, x)
    for pre in ("diag", None):
        assert L.solve(A, b, tol=TOL, preconditioner=pre, maxiter=5000)[1].converged
    _, info = L.solve(A, b, tol=TOL, preconditioner="amg")
    assert info.extra["amg_setup_s"] > 0 and info.preconditioner == "amg"
    with pytest.raises(InvalidInputError, match="unknown preconditioner"):
        L.solve(A, b, preconditioner="nope")
    with pytest.raises(InvalidInputError, match="theta"):
        L.make_preconditioner(A, "amg", theta=1.5)
    with pytest.raises(InvalidInputError, match="takes no options"):
        L.make_preconditioner(A, "diag", theta=0.1)
    small = setup(2, 1 / 12)  # 169 points <= max_coarse: one level, the V-cycle is the dense inverse
    A1, b1, _, _, _ = poisson(*small)
    M1 = L.make_preconditioner(A1, "amg")
    assert len(M1.levels) == 1 and iterations(A1, b1, M1)[1].iterations <= 2
    ps2, op2, x2 = setup(2, 1 / 25)
    A2, b2, _, _, _ = poisson(ps2, op2, x2)
    with pytest.raises(InvalidInputError, match="built for"):
        L.solve(A2, b2, preconditioner=L.make_preconditioner(A, "amg"))


def test_a_matrix_that_does_not_coarsen_is_refused():
    """No aggregates form (here: a diagonal matrix, no couplings; measured on a 3D GFDM Laplacian of
    17,576 points with support 3 h, whose level 0 did not coarsen either): the dense coarse solve of
    the whole matrix would run for minutes, so AMG refuses it, naming the fix."""
    import warp.sparse as wsp

    n = 2100
    idx = wp.array(np.arange(n, dtype=np.int32), dtype=wp.int32)
    A = wsp.bsr_from_triplets(n, n, idx, idx, wp.array(np.full(n, 2.0), dtype=wp.float64))
    with pytest.raises(InvalidInputError, match="coarsening stopped at 2100 unknowns.*'diag'"):
        L.make_preconditioner(A, "amg")
    b = wp.array(np.ones(n), dtype=wp.float64)
    with pytest.raises(InvalidInputError, match="coarsening stopped"):
        L.solve(A, b, preconditioner="amg")


def test_amg_kernels_compile_for_cuda():
    """The V-cycle and set-up kernels compile for CUDA (sm_90 PTX via NVRTC) without a GPU, as
    tests/test_cuda_codegen.py does for the other kernel modules."""
    import tempfile

    import pntwrks_warp.kernels.amg as KA

    with tempfile.TemporaryDirectory() as d:
        assert wp.compile_aot_module(KA, arch=90, use_ptx=True, module_dir=d)


def test_poisson_model_with_amg(tmp_path):
    """The poisson scene with ``physics.preconditioner = "amg"`` reaches the Jacobi run's solution
    (the same matrix and tolerance) in at most a third of the iterations (measured when written:
    20 against 100, counted in tens: the model checks the residual every 10)."""
    from pntwrks_warp.scene import load_scene
    from pntwrks_warp.simulation import Simulation

    out = {}
    for pre in ("diag", "amg"):
        sc = load_scene("poisson")
        sc.particles.spacing = 1 / 48
        sc.physics["preconditioner"] = pre
        sc.output.hdf5 = sc.output.usd = sc.output.png = False
        sim = Simulation(sc, device="cpu", out=tmp_path / pre, progress=False)
        out[pre] = (sim.run(), sim.model.state["u"].numpy())
    assert out["amg"][0]["solve"]["iterations"] * 3 <= out["diag"][0]["solve"]["iterations"]
    assert np.abs(out["amg"][1] - out["diag"][1]).max() < 1e-6
