"""Sparse Poisson solves (pntwrks_warp.linear): assembled rows equal the operator, manufactured
solutions converge at a measured rate (Dirichlet and mixed Dirichlet/Neumann, 2D and 3D), Warp's
solution matches scipy's direct solve, the reported residual is the true one, the methods
converge where they should and fail loudly where they should not, the pseudo-time relaxation
reaches the same solution, and the CPU dot-product hook changes speed, not results."""

import numpy as np
import pytest
import scipy.sparse as sp
import scipy.sparse.linalg as spla
import warp as wp
import warp.sparse as wsp

from pntwrks_warp import linear as L
from pntwrks_warp.errors import InvalidInputError, NonFiniteError, PntwrksError
from pntwrks_warp.geometry import Box, generate
from pntwrks_warp.neighbors import NeighborList
from pntwrks_warp.operators.gfdm import OperatorGFDM
from pntwrks_warp.particles import ParticleSet

# Warp's private dot-product class that the CPU hook wraps, reached through the library (which
# warns and keeps Warp's stock path if a Warp release moves it); only the hook's tests use it.
TiledDot = getattr(L._warp_solver_internals(), "TiledDot", None)

FACTOR = {2: 2.5, 3: 2.2}  # support radius / spacing, as in test_operators_gfdm
K = np.pi


def setup(dim, h, method="scattered", device="cpu", needs=("gradient", "laplacian")):
    cloud = generate(Box([0.0] * dim, [1.0] * dim), h, method=method, boundary=True, seed=2)
    ps = ParticleSet.from_cloud(cloud, dtype="float64", device=device)
    op = OperatorGFDM(NeighborList(ps, FACTOR[dim] * h), needs)
    return ps, op, ps.x.numpy().astype(np.float64)


def exact(x, dim):
    """u, Laplacian, gradient. 2D: sin(pi x) cos(pi y / 2) + y (non-zero normal derivative on
    every face); 3D: sin(pi x) sin(pi y) sin(pi z)."""
    X, Y, Z = x[:, 0], x[:, 1], x[:, 2]
    if dim == 2:
        s, c = np.sin(K * X) * np.cos(0.5 * K * Y), np.cos(K * X) * np.cos(0.5 * K * Y)
        u = s + Y
        lap = -1.25 * K * K * s
        grad = np.stack([K * c, -0.5 * K * np.sin(K * X) * np.sin(0.5 * K * Y) + 1.0, 0 * X], 1)
    else:
        u = np.sin(K * X) * np.sin(K * Y) * np.sin(K * Z)
        lap = -3 * K * K * u
        grad = K * np.stack([np.cos(K * X) * np.sin(K * Y) * np.sin(K * Z), np.sin(K * X) * np.cos(K * Y) *
                             np.sin(K * Z), np.sin(K * X) * np.sin(K * Y) * np.cos(K * Z)], 1)
    return u, lap, grad


def poisson(ps, op, x, neumann=()):
    """Matrix and right-hand side of lap u = f, Dirichlet on every boundary tag except the
    ``neumann`` ones (du/dn given with the point normals)."""
    u, lap, grad = exact(x, ps.dim)
    tags = ps.tags.numpy()
    on_n = np.isin(tags, [ps.tag_names[t] for t in neumann])
    dr, nr = np.flatnonzero((tags != 0) & ~on_n), np.flatnonzero(on_n)
    rows = np.concatenate([dr, nr])
    a = np.r_[np.ones(dr.size), np.zeros(nr.size)]
    g = np.r_[u[dr], np.sum(ps.normals.numpy()[nr] * grad[nr], axis=1)]
    A = L.assemble(op, bc_rows=rows, bc_a=a, bc_b=1.0 - a)
    return A, L.rhs(lap, rows, g, device=ps.device), u, rows, a


def slope(err, hs):
    return np.polyfit(np.log(hs), np.log(err), 1)[0]


def solve_errors(dim, hs, method, neumann=()):
    out = []
    for h in hs:
        ps, op, x = setup(dim, h, method)
        A, b, u, _, _ = poisson(ps, op, x, neumann)
        xs, _info = L.solve(A, b, tol=1e-11, maxiter=5000)
        e = xs.numpy() - u
        out.append((np.abs(e).max(), np.sqrt(np.mean(e**2))))
    return np.array(out)


# ------------------------------------------------------------------------------ assembly


def test_rows_equal_the_operator(dim, device):
    ps, op, x = setup(dim, 0.1 if dim == 2 else 0.2, "scattered", device)
    u, _, _ = exact(x, dim)
    f = ps.internal_array(u)
    tags = ps.tags.numpy()
    dr = np.flatnonzero(tags == ps.tag_names["xmin"])
    nr = np.flatnonzero(tags == ps.tag_names["ymax"])
    rows = np.r_[dr, nr]
    a = np.r_[np.full(dr.size, 2.0), np.full(nr.size, 0.5)]
    b = np.r_[np.zeros(dr.size), np.full(nr.size, 3.0)]
    A = L.assemble(op, laplacian=-0.7, diagonal=1.5, bc_rows=rows, bc_a=a, bc_b=b)
    S = L.to_scipy(A)
    Au = S @ u
    inner = np.setdiff1d(np.arange(ps.n), rows)
    lap = op.laplacian(f).numpy()
    np.testing.assert_allclose(Au[inner], -0.7 * lap[inner] + 1.5 * u[inner], rtol=1e-12, atol=1e-10 * np.abs(lap).max())
    np.testing.assert_allclose(Au[dr], 2.0 * u[dr], rtol=1e-14)
    dn = np.sum(op.gradient(f).numpy()[nr] * ps.normals.numpy()[nr], axis=1)
    np.testing.assert_allclose(Au[nr], 0.5 * u[nr] + 3.0 * dn, rtol=1e-12, atol=1e-10 * np.abs(dn).max())
    # columns sorted per row, Dirichlet rows pruned to their diagonal, same matrix as via triplets
    assert all(np.all(np.diff(S.indices[S.indptr[i]:S.indptr[i + 1]]) > 0) for i in range(ps.n))
    assert np.all(np.diff(S.indptr)[dr] == 1)
    T = L.to_scipy(L.assemble(op, laplacian=-0.7, diagonal=1.5, bc_rows=rows, bc_a=a, bc_b=b, _via="triplets"))
    assert abs(S - T).max() == 0.0


def test_bad_assembly_input():
    ps, op, _x = setup(2, 0.1)
    rows = np.flatnonzero(ps.tags.numpy() != 0)
    with pytest.raises(InvalidInputError, match="duplicate"):
        L.assemble(op, bc_rows=np.r_[rows, rows[:1]])
    with pytest.raises(InvalidInputError, match="one value per boundary row"):
        L.assemble(op, bc_rows=rows, bc_a=np.ones(3))
    with pytest.raises(InvalidInputError, match="laplacian"):
        L.assemble(OperatorGFDM(op.neighbors, "gradient"), bc_rows=rows)
    with pytest.raises(InvalidInputError, match="gradient"):
        L.assemble(OperatorGFDM(op.neighbors, "laplacian"), bc_rows=rows, bc_a=0.0, bc_b=1.0)


# ------------------------------------------------------------------------------ accuracy


@pytest.mark.parametrize("method", ["jittered", "scattered"])
def test_manufactured_poisson_2d_converges(method):
    # Expected: second order. The GFDM Laplacian's truncation error is O(h) pointwise on
    # irregular points but oscillates from point to point, so the *solution* error is O(h^2).
    # Measured slopes (h = 0.04, 0.02, 0.01): max 1.98-2.00, RMS 1.95-1.96.
    hs = np.array([0.04, 0.02, 0.01])
    e = solve_errors(2, hs, method)
    assert slope(e[:, 0], hs) > 1.7 and slope(e[:, 1], hs) > 1.7, e
    assert e[-1, 0] < 3e-4, e


def test_manufactured_poisson_mixed_neumann_2d():
    # Dirichlet on x faces (corners included), Neumann du/dn on y faces with the point normals.
    # Measured slopes: max 2.05-2.41, RMS 2.01 (jittered and scattered).
    hs = np.array([0.04, 0.02, 0.01])
    e = solve_errors(2, hs, "scattered", neumann=("ymin", "ymax"))
    assert slope(e[:, 0], hs) > 1.7 and slope(e[:, 1], hs) > 1.7, e
    assert e[-1, 0] < 5e-4, e


def test_manufactured_poisson_3d_converges():
    # Measured slopes (h = 0.2, 0.1, 0.05, scattered / jittered): max 1.95 / 1.98, RMS 1.89 / 1.89.
    hs = np.array([0.2, 0.1, 0.05])
    e = solve_errors(3, hs, "scattered")
    assert slope(e[:, 0], hs) > 1.6 and slope(e[:, 1], hs) > 1.6, e
    assert e[-1, 0] < 2e-2, e


# ------------------------------------------------------------------------------ solver checks


@pytest.fixture(scope="module")
def gfdm_2d():
    ps, op, x = setup(2, 0.02, "jittered")
    A, b, u, _, _ = poisson(ps, op, x, neumann=("ymax",))
    return A, b, u


def test_agrees_with_scipy_direct_solve(device):
    ps, op, x = setup(2, 0.02, "jittered", device)
    A, b, _, _, _ = poisson(ps, op, x, neumann=("ymax",))
    ref = spla.spsolve(L.to_scipy(A).tocsc(), b.numpy())
    for method in ("bicgstab", "gmres"):
        x, info = L.solve(A, b, method=method, tol=1e-12, maxiter=20000)
        assert np.linalg.norm(x.numpy() - ref) / np.linalg.norm(ref) < 1e-8, (method, info)


def test_reported_residual_is_the_true_one(gfdm_2d):
    A, b, _ = gfdm_2d
    S, bn = L.to_scipy(A), b.numpy()
    for maxiter, check in ((5000, True), (6, False)):  # converged, and stopped early on purpose
        x, info = L.solve(A, b, tol=1e-10, maxiter=maxiter, check=check)
        r = bn - S @ x.numpy()
        true = np.linalg.norm(r) / np.linalg.norm(bn)
        assert info.residual == pytest.approx(true, rel=1e-6, abs=1e-15), (info, true)
        assert info.residual_norm == pytest.approx(np.linalg.norm(r), rel=1e-6, abs=1e-15)
        assert info.converged == (true <= 10 * 1e-10)
    assert not info.converged and info.residual > 1e-4


def test_methods_on_a_symmetric_matrix():
    # -(5-point Laplacian) with Dirichlet walls eliminated: SPD, every method applies
    n = 30
    T = sp.diags([-1.0, 2.0, -1.0], [-1, 0, 1], shape=(n, n))
    S = (sp.kron(sp.eye(n), T) + sp.kron(T, sp.eye(n))).tocsr()
    rows = np.repeat(np.arange(n * n), np.diff(S.indptr))
    A = wsp.bsr_from_triplets(n * n, n * n, wp.array(rows, dtype=wp.int32), wp.array(S.indices, dtype=wp.int32),
                              wp.array(S.data, dtype=wp.float64))
    b = np.random.default_rng(0).standard_normal(n * n)
    ref = spla.spsolve(S.tocsc(), b)
    its = {}
    for method in L.METHODS:
        for prec in ("diag", None):
            x, info = L.solve(A, b, method=method, preconditioner=prec, tol=1e-10, restart=100)
            assert info.converged and info.residual <= 1e-9
            assert np.abs(x.numpy() - ref).max() < 1e-7 * np.abs(ref).max(), (method, prec)
            its[method, prec] = info.iterations
    # CG on SPD matches scipy's CG count (Warp checks convergence every 10 iterations)
    count = [0]
    spla.cg(S, b, rtol=1e-10, atol=0.0, callback=lambda xk: count.__setitem__(0, count[0] + 1))
    assert count[0] <= its["cg", None] < count[0] + 10, (its, count)


def test_gfdm_methods_converge_cg_does_not(gfdm_2d):
    A, b, u = gfdm_2d
    for method in ("bicgstab", "gmres"):
        x, info = L.solve(A, b, method=method, tol=1e-10, maxiter=5000)
        assert info.converged and np.abs(x.numpy() - u).max() < 2e-3, (method, info)
    # the jittered GFDM matrix is not symmetric: CG must not report success it did not reach
    with pytest.raises((L.ConvergenceError, NonFiniteError)) as err:
        L.solve(A, b, method="cg", tol=1e-10, maxiter=300)
    assert "symmetric" in str(err.value) or "NaN" in str(err.value)


def test_failure_names_the_problem(gfdm_2d):
    A, b, _ = gfdm_2d
    with pytest.raises(L.ConvergenceError) as err:
        L.solve(A, b, method="bicgstab", maxiter=2)
    msg = str(err.value)
    assert "bicgstab" in msg and "maxiter = 2" in msg and "true relative residual" in msg, msg
    assert isinstance(err.value, PntwrksError) and err.value.info.iterations == 2 and not err.value.info.converged
    bad = b.numpy().copy()
    bad[3] = np.nan
    with pytest.raises(NonFiniteError, match="NaN"):
        L.solve(A, bad)
    with pytest.raises(InvalidInputError, match="method"):
        L.solve(A, b, method="lu")
    with pytest.raises(InvalidInputError, match="float64"):
        L.solve(A, wp.zeros(A.nrow, dtype=wp.float32))


def test_zero_rhs_gives_zero(device):
    ps, op, x = setup(2, 0.1, device=device)
    A, _b, _, _, _ = poisson(ps, op, x)
    xz, info = L.solve(A, np.zeros(ps.n))
    assert info.iterations == 0 and np.all(xz.numpy() == 0.0)


# ------------------------------------------------------------------------------ relaxation


def test_relaxation_reaches_the_direct_solution(device):
    ps, op, x = setup(2, 0.05, "scattered", device)
    A, b, _u, rows, a = poisson(ps, op, x, neumann=("ymin",))
    ref = spla.spsolve(L.to_scipy(A).tocsc(), b.numpy())
    xr, info = L.relax(op, b, bc_rows=rows, bc_a=a, bc_b=1.0 - a, tol=1e-9, maxiter=100_000)
    assert info.converged and info.iterations > 100  # slow by nature
    assert np.abs(xr.numpy() - ref).max() < 1e-6 * np.abs(ref).max(), info
    # a pre-assembled matrix gives the same iterate; too few sweeps raise
    xa, _info_a = L.relax(None, b, bc_rows=rows, A=A, tol=1e-9, maxiter=100_000)
    np.testing.assert_allclose(xa.numpy(), xr.numpy(), rtol=0, atol=1e-12)
    with pytest.raises(L.ConvergenceError, match="sweeps"):
        L.relax(None, b, bc_rows=rows, A=A, maxiter=10, check_every=5)


# ------------------------------------------------------------------------------ CPU hook


def test_cpu_hook_is_active_and_changes_no_result():
    assert L.cpu_dot_hook_status() == {"installed": True, "enabled": True, "reason": None}
    cpu = wp.get_device("cpu")
    hooked = TiledDot(1000, wp.float64, device=cpu, max_column_count=2)
    with L.cpu_dot_hook(False):
        stock = TiledDot(1000, wp.float64, device=cpu, max_column_count=2)
    assert hooked.batch_dot_launch is not None and hooked.dot_launch is None  # Warp's direct path
    assert stock.batch_dot_launch is None and stock.dot_launch is not None  # the tiled one
    v = wp.array(np.random.default_rng(1).standard_normal((2, 1000)), dtype=wp.float64)
    hooked.compute(v, v)
    stock.compute(v, v)
    np.testing.assert_allclose(hooked.cols(2).numpy(), stock.cols(2).numpy(), rtol=1e-12)
    short = wp.array(np.arange(7.0), dtype=wp.float64)  # operands shorter than allocated for
    hooked.compute(short, short)
    assert hooked.col(0).numpy()[0] == pytest.approx(91.0, rel=1e-15)

    ps, op, x = setup(2, 0.05, "jittered")
    A, b, _, _, _ = poisson(ps, op, x)
    xh, ih = L.solve(A, b, tol=1e-12, product="bsr_mv")
    with L.cpu_dot_hook(False):
        xs, is_ = L.solve(A, b, tol=1e-12, product="bsr_mv")
    assert ih.iterations == is_.iterations
    np.testing.assert_allclose(xh.numpy(), xs.numpy(), rtol=0, atol=1e-12 * np.abs(xs.numpy()).max())


def test_cpu_hook_falls_back_when_disabled_by_a_failed_check(monkeypatch):
    monkeypatch.setitem(L._hook, "reason", "simulated change of Warp internals")
    td = TiledDot(100, wp.float64, device=wp.get_device("cpu"))
    assert td.dot_launch is not None and td.batch_dot_launch is None


def test_threaded_product_matches_bsr_mv(gfdm_2d):
    # the CPU product (4 partial sums per row, split over threads) differs from bsr_mv by rounding
    A, b, _ = gfdm_2d
    x0, i0 = L.solve(A, b, product="bsr_mv", tol=1e-11)
    for threads in (1, 2):
        x1, i1 = L.solve(A, b, threads=threads, tol=1e-11)
        assert abs(i1.iterations - i0.iterations) <= 0.2 * i0.iterations
        assert np.abs(x1.numpy() - x0.numpy()).max() < 1e-8 * np.abs(x0.numpy()).max()
    S, xn = L.to_scipy(A), b.numpy()
    y = wp.zeros(A.nrow, dtype=wp.float64)
    for threads in (1, 3):
        L._threaded_operator(A, threads).matvec(b, b, y, -2.0, 0.5)
        np.testing.assert_allclose(y.numpy(), -2.0 * (S @ xn) + 0.5 * xn, rtol=1e-12, atol=1e-12 * np.abs(S @ xn).max())
    with pytest.raises(InvalidInputError, match="product"):
        L.solve(A, b, product="dense")


def test_sparse_kernels_compile_for_cuda():
    # CUDA code generation of kernels/sparse.py (sm_90 PTX through NVRTC), checked without a GPU
    import tempfile

    import pntwrks_warp.kernels.sparse as KSP

    with tempfile.TemporaryDirectory() as d:
        assert wp.compile_aot_module(KSP, arch=90, use_ptx=True, module_dir=d)


def _with_dense_rows(n, device, rng):
    """A random sparse n x n matrix (about 8 entries a row) whose rows 3 and n - 1 are dense
    (a bordered system's structure, and one long row inside)."""
    S = sp.random(n, n, density=8.0 / n, random_state=np.random.RandomState(1), format="lil") + sp.eye(n) * 10
    S[n - 1, :] = rng.standard_normal(n)
    S[3, : n // 2] = rng.standard_normal(n // 2)
    S = S.tocoo()
    A = wsp.bsr_from_triplets(n, n, wp.array(S.row.astype(np.int32), dtype=wp.int32, device=device),
                              wp.array(S.col.astype(np.int32), dtype=wp.int32, device=device),
                              wp.array(S.data, dtype=wp.float64, device=device))
    return A, S.tocsr()


def test_long_row_product_matches_scipy(device):
    # the product that gives long rows a block of threads (used on GPUs) against scipy's CSR
    # product, for the alpha/beta/aliasing combinations the Krylov solvers call it with
    rng = np.random.default_rng(0)
    A, S = _with_dense_rows(1500, device, rng)
    op = L._device_operator(A)
    assert op is not A and op.matvec.rows.numpy().tolist() == [3, 1499]  # the two rows over LONG_ROW
    xn, yn = rng.standard_normal(1500), rng.standard_normal(1500)
    for alpha, beta in ((1.0, 0.0), (-2.0, 0.5), (0.7, 1.0)):
        x, y = wp.array(xn, dtype=wp.float64, device=device), wp.array(yn, dtype=wp.float64, device=device)
        z = wp.zeros(1500, dtype=wp.float64, device=device)
        ref = alpha * (S @ xn) + beta * yn
        op.matvec(x, y, z, alpha, beta)
        np.testing.assert_allclose(z.numpy(), ref, rtol=1e-12, atol=1e-12 * np.abs(ref).max())
        op.matvec(x, y, y, alpha, beta)  # y is z
        np.testing.assert_allclose(y.numpy(), ref, rtol=1e-12, atol=1e-12 * np.abs(ref).max())
        op.matvec(x, x, x, alpha, beta)  # x is z
        np.testing.assert_allclose(x.numpy(), alpha * (S @ xn) + beta * xn, rtol=1e-12,
                                   atol=1e-12 * np.abs(S @ xn).max())
    rn, bn = L.true_residual(A, wp.array(xn, dtype=wp.float64, device=device),
                             wp.array(yn, dtype=wp.float64, device=device))
    assert abs(rn - np.linalg.norm(yn - S @ xn)) < 1e-10 * rn and abs(bn - np.linalg.norm(yn)) < 1e-12 * bn
    B, _ = _with_dense_rows(200, device, rng)  # no row over LONG_ROW: Warp's own product
    assert L._device_operator(B) is B


def test_failed_graph_recording_falls_back_to_direct_launches(gfdm_2d, monkeypatch):
    # a solver loop whose CUDA graph cannot be recorded (Warp raised "unknown stream" on an H100
    # after thread ranks had run) solves without one, says so once, and later solves skip the graph
    A, b, _ = gfdm_2d
    x0, i0 = L.solve(A, b, tol=1e-10)
    calls, real = [], L.wl.bicgstab

    def bicgstab(*args, use_cuda_graph, **kw):
        calls.append(use_cuda_graph)
        if use_cuda_graph:
            kw["maxiter"] = 3  # some iterations run, then the recording fails
            real(*args, use_cuda_graph=False, **kw)
            raise RuntimeError("Warp error: unknown stream")
        return real(*args, use_cuda_graph=False, **kw)

    monkeypatch.setattr(L.wl, "bicgstab", bicgstab)
    monkeypatch.setattr(L, "_NO_SOLVER_GRAPH", {})
    with pytest.warns(RuntimeWarning, match="without a graph"):
        x1, i1 = L.solve(A, b, tol=1e-10)
    assert calls == [True, False] and i1.converged and "cpu" in L._NO_SOLVER_GRAPH
    assert np.abs(x1.numpy() - x0.numpy()).max() < 1e-7 * np.abs(x0.numpy()).max()
    L.solve(A, b, tol=1e-10)
    assert calls[2:] == [False]
    monkeypatch.setattr(L.wl, "bicgstab", lambda *a, **k: (_ for _ in ()).throw(RuntimeError("other failure")))
    monkeypatch.setattr(L, "_NO_SOLVER_GRAPH", {})
    with pytest.raises(RuntimeError, match="other failure"):  # not a capture error: raised as it is
        L.solve(A, b, tol=1e-10)


def test_repeated_solve_replays_one_recorded_solve(device):
    # the pressure step's replayed solve (a GPU graph of Warp's loop with a device-side stop and
    # the true residual) against scipy's direct solve for three right-hand sides written into the
    # same array, each warm-started from the last solution; a CPU device gets None (linear.solve
    # serves), and a solve that cannot converge reports it and restores its warm start
    ps, op, x = setup(2, 0.02, "jittered", device)
    A, b, _, _, _ = poisson(ps, op, x, neumann=("ymax",))
    S, bn = L.to_scipy(A).tocsc(), b.numpy()
    phi = wp.zeros(A.nrow, dtype=wp.float64, device=device)
    rs = L.RepeatedSolve(A, b, phi, rtol=1e-11, atol=0.0, maxiter=5000)
    if not wp.get_device(device).is_cuda:
        assert rs() is None
        return
    for k, scale in enumerate((1.0, 1.3, -0.4)):
        b.assign(scale * bn)
        info = rs()
        ref = spla.spsolve(S, scale * bn)
        assert info.converged and info.iterations > 0 and info.extra["recorded"] == (k > 0), info
        assert np.linalg.norm(phi.numpy() - ref) / np.linalg.norm(ref) < 1e-8, (k, info)
        assert abs(info.b_norm - np.linalg.norm(scale * bn)) < 1e-12 * info.b_norm
        assert abs(info.extra["x_last"] - phi.numpy()[-1]) <= 1e-15 * abs(phi.numpy()[-1])
    short = L.RepeatedSolve(A, b, phi, rtol=1e-11, atol=0.0, maxiter=2)
    before = phi.numpy().copy()
    b.assign(2.0 * bn)
    info = short()
    assert not info.converged and info.iterations == 2 and info.residual > 1e-6
    short.restore()
    np.testing.assert_array_equal(phi.numpy(), before)
