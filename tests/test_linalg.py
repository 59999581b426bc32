"""Per-particle dense solves (kernels/linalg.py) against numpy.linalg.solve: Cholesky of SPD and
meshfree moment matrices in both precisions, LU with partial pivoting of non-symmetric and RBF-FD
saddle-point systems, and detection of singular / badly conditioned systems."""

import doctest
import tempfile

import numpy as np
import pytest
import warp as wp

from pntwrks_warp.kernels import linalg as LA
from pntwrks_warp.kernels.flags import FLAG_SINGULAR
from pntwrks_warp.runtime import launch

WP = {"float32": wp.float32, "float64": wp.float64}
NP = {"float32": np.float32, "float64": np.float64}
RTOL = {"float32": 1e-4, "float64": 1e-12}
SPD_N = [2, 3, 4, 5, 6, 9, 10]


# ---------------------------------------------------------------- helpers

def run_spd(A, B, dtype, device):
    """Solve A[i] X[i, r] = B[i, r] with the Cholesky batch kernel; B has shape (count, nrhs, n).
    Returns X, ok (bool), the flags word, pivot_cond and cond_est."""
    count, n = A.shape[0], A.shape[1]
    spd = LA.make_spd_solver(n, WP[dtype])
    a = wp.array(A.astype(NP[dtype]), dtype=spd.mat, device=device)
    b = wp.array(B.astype(NP[dtype]), dtype=spd.vec, device=device)
    x = wp.zeros_like(b)
    pivot_cond, cond_est = (wp.zeros(count, dtype=WP[dtype], device=device) for _ in range(2))
    ok = wp.zeros(count, dtype=wp.int32, device=device)
    flags = wp.zeros(1, dtype=wp.int32, device=device)
    launch(LA.make_solve_spd_batch(n, WP[dtype]), count, [a, b, x, pivot_cond, cond_est, ok, flags], device)
    return (x.numpy().astype(np.float64), ok.numpy().astype(bool), int(flags.numpy()[0]),
            pivot_cond.numpy().astype(np.float64), cond_est.numpy().astype(np.float64))


def run_lu(mats, rhs, dtype, device):
    """Solve each mats[i] X = rhs[i] (n_i x nrhs) with the in-place LU batch kernel."""
    sizes = np.array([m.shape[0] for m in mats])
    nrhs = rhs[0].shape[1]
    offsets = np.concatenate([[0], np.cumsum(sizes * sizes)[:-1]])
    rhs_offsets = np.concatenate([[0], np.cumsum(sizes * nrhs)[:-1]])
    work = wp.array(np.concatenate([m.ravel() for m in mats]).astype(NP[dtype]), device=device)
    r = wp.array(np.concatenate([b.ravel() for b in rhs]).astype(NP[dtype]), device=device)
    ok = wp.zeros(len(mats), dtype=wp.int32, device=device)
    flags = wp.zeros(1, dtype=wp.int32, device=device)
    ints = [wp.array(v.astype(np.int32), dtype=int, device=device) for v in (offsets, sizes, rhs_offsets)]
    launch(LA.solve_lu_batch, len(mats), [work, ints[0], ints[1], r, ints[2], nrhs, ok, flags], device)
    out = r.numpy().astype(np.float64)
    xs = [out[o:o + s * nrhs].reshape(s, nrhs) for o, s in zip(rhs_offsets, sizes)]
    return xs, ok.numpy().astype(bool), int(flags.numpy()[0])


def rel_err(x, ref):
    """Largest per-system relative error ||x - ref|| / ||ref|| over the last two axes."""
    d = np.linalg.norm((x - ref).reshape(len(x), -1), axis=1)
    return (d / np.linalg.norm(ref.reshape(len(ref), -1), axis=1)).max()


def random_spd(rng, count, n, kappa):
    """SPD matrices Q diag(lambda) Q^T with log-uniform eigenvalues in [1, kappa] (kappa_2 exactly
    kappa) and a random overall scale 1e-3..1e3, so the relative pivot test is exercised too."""
    q, _ = np.linalg.qr(rng.standard_normal((count, n, n)))
    lam = np.exp(rng.uniform(0.0, np.log(kappa), (count, n)))
    lam[:, 0], lam[:, -1] = 1.0, kappa
    scale = 10.0 ** rng.uniform(-3, 3, (count, 1, 1))
    return scale * (q * lam[:, None, :]) @ q.transpose(0, 2, 1)


def basis(d, n):
    """Monomials p(x) of a least-squares/GFDM stencil for offsets d (k, dim), scaled by h: the
    linear (n = dim or dim + 1) or quadratic (n = 5, 6 in 2D; 9, 10 in 3D) basis, the constant
    term included when n is the larger size."""
    dim = d.shape[1]
    lin = [d[:, a] for a in range(dim)]
    quad = [d[:, a] * d[:, b] for a in range(dim) for b in range(a, dim)]
    one = [np.ones(len(d))]
    cols = {(2, 2): lin, (2, 3): one + lin, (3, 3): lin, (3, 4): one + lin, (2, 5): lin + quad,
            (2, 6): one + lin + quad, (3, 9): lin + quad, (3, 10): one + lin + quad}[dim, n]
    return np.stack(cols, axis=1)


def moment_matrix(d, n):
    """M = sum_j w_j p(x_j) p(x_j)^T with the Wendland-like weight w = (1 - r)^4 (r = |x_j|/h)."""
    p = basis(d, n)
    w = (1.0 - np.minimum(np.linalg.norm(d, axis=1), 1.0)) ** 4
    return (p * w[:, None]).T @ p


DIM_OF = {2: 2, 3: 2, 4: 3, 5: 2, 6: 2, 9: 3, 10: 3}


def ball(rng, k, dim):
    """k random offsets inside the unit ball (the support, radius h = 1), away from the rim."""
    v = rng.standard_normal((k, dim))
    return 0.9 * v / np.linalg.norm(v, axis=1, keepdims=True) * rng.random((k, 1)) ** (1.0 / dim)


# ---------------------------------------------------------------- SPD (Cholesky in registers)

@pytest.mark.parametrize("n", SPD_N)
def test_spd_random_against_numpy(n, dtype, device, rng):
    count, nrhs, kappa = 10_000, 2, 1e2
    A = random_spd(rng, count, n, kappa)
    B = rng.standard_normal((count, nrhs, n))
    x, ok, flags, pivot_cond, cond_est = run_spd(A, B, dtype, device)
    ref = np.linalg.solve(A[:, None], B[..., None])[..., 0]
    assert ok.all() and flags == 0
    assert rel_err(x, ref) < RTOL[dtype]
    # Both estimates are lower bounds of kappa_2; DPOCO's is the tight one.
    assert (pivot_cond <= kappa * (1 + 1e-3)).all() and (cond_est <= kappa * (1 + 1e-3)).all()
    assert (cond_est >= kappa / 30).all() and np.median(cond_est) > kappa / 3
    # the pivot ratio is exact for a diagonal matrix
    lam = np.geomspace(1.0, kappa, n)[rng.permutation(n)]
    _, _, _, pc, _ = run_spd(np.diag(lam)[None], np.ones((1, 1, n)), dtype, device)
    assert pc[0] == pytest.approx(kappa, rel=1e-5)


@pytest.mark.parametrize("n", SPD_N)
def test_spd_moment_matrices(n, dtype, device, rng):
    """Moment matrices of scattered neighbours (3x the basis size) solve to the precision their
    conditioning allows; a stencil's weights need one solve per derivative."""
    count, dim = 2000, DIM_OF[n]
    A = np.stack([moment_matrix(ball(rng, 3 * n, dim), n) for _ in range(count)])
    B = rng.standard_normal((count, 3, n))
    x, ok, flags, _, cond_est = run_spd(A, B, dtype, device)
    ref = np.linalg.solve(A[:, None], B[..., None])[..., 0]
    kappa = np.linalg.cond(A)
    assert ok.all() and flags == 0
    assert rel_err(x, ref) < np.finfo(NP[dtype]).eps * kappa.max()
    assert (cond_est <= kappa * (1 + 1e-3)).all()


def degenerate_offsets(rng, n, jitter=0.0):
    """Offsets on a random line through the particle (2D) or a random plane through it (3D, a
    flat wall), plus optional jitter off it: the basis of size n cannot be resolved."""
    dim = DIM_OF[n]
    u = rng.standard_normal(dim)
    u /= np.linalg.norm(u)
    if dim == 2:
        d = rng.uniform(-0.9, 0.9, (4 * n, 1)) * u
    else:
        d = ball(rng, 4 * n, 3)
        d -= (d @ u)[:, None] * u
    return d + jitter * rng.standard_normal(d.shape)


@pytest.mark.parametrize("n", SPD_N)
def test_spd_degenerate_stencils_flagged(n, dtype, device, rng):
    """The meshfree failures: fewer neighbours than basis functions, collinear (2D) or coplanar
    (3D) offsets, exactly and up to a jitter of ~sqrt(eps) h, all flagged."""
    jitter = {"float32": 1e-4, "float64": 1e-9}[dtype]
    few = [moment_matrix(ball(rng, n - 1, DIM_OF[n]), n) for _ in range(50)]
    flat = [moment_matrix(degenerate_offsets(rng, n), n) for _ in range(50)]
    near = [moment_matrix(degenerate_offsets(rng, n, jitter), n) for _ in range(200)]
    A = np.stack(few + flat + near)
    assert (np.linalg.matrix_rank(A[:100]) < n).all()
    x, ok, flags, _, _ = run_spd(A, np.ones((len(A), 1, n)), dtype, device)
    assert not ok.any() and flags & FLAG_SINGULAR
    assert np.isfinite(x).all()  # failed pivots are clamped: nothing NaN leaks into weights


@pytest.mark.parametrize("n", SPD_N)
def test_spd_nearly_singular(n, dtype, device, rng):
    """kappa_2 past 1/tol is flagged, including one tiny eigenvalue in a random basis (which the
    pivot test alone misses in a few % of cases); kappa_2 well below 1/tol always passes."""
    bad, good = {"float32": (1e7, 1e3), "float64": (1e16, 1e10)}[dtype]
    q, _ = np.linalg.qr(rng.standard_normal((500, n, n)))
    lam = np.ones((500, n))
    lam[:, -1] = 1.0 / bad
    one_small = (q * lam[:, None, :]) @ q.transpose(0, 2, 1)
    A = np.concatenate([random_spd(rng, 500, n, bad), one_small, random_spd(rng, 500, n, good)])
    x, ok, flags, _, _ = run_spd(A, np.ones((len(A), 1, n)), dtype, device)
    assert not ok[:1000].any() and ok[1000:].all() and flags & FLAG_SINGULAR
    assert np.isfinite(x).all()


def test_spd_invalid_matrices(dtype, device, rng):
    """Zero, indefinite, negative-definite and NaN matrices are all flagged, next to good ones."""
    n = 5
    A = random_spd(rng, 8, n, 10.0)
    A[0] = 0.0
    A[1] = np.diag([1.0, 1.0, -1.0, 1.0, 1.0])
    A[2] = -A[2]
    A[3, 2, 2] = np.nan
    A[4, 1, 3] = A[4, 3, 1] = 10 * abs(A[4]).max()  # symmetric but indefinite
    x, ok, flags, _, _ = run_spd(A, np.ones((len(A), 1, n)), dtype, device)
    assert not ok[:5].any() and ok[5:].all() and flags & FLAG_SINGULAR


def test_spd_solver_cached_and_validated():
    assert LA.make_spd_solver(6, wp.float64) is LA.make_spd_solver(6, wp.float64)
    assert LA.make_solve_spd_batch(6, wp.float32) is LA.make_solve_spd_batch(6, wp.float32)
    assert LA.make_spd_solver(6, wp.float64).factor is not LA.make_spd_solver(6, wp.float32).factor
    with pytest.raises(ValueError):
        LA.make_spd_solver(0)
    with pytest.raises(ValueError):
        LA.make_spd_solver(3, wp.int32)


def test_spd_custom_tol_coexists(device, rng):
    """A stricter tol is its own set of functions (unique Warp keys): it flags kappa_2 = 1e8 while
    the default solver, compiled in the same process, still passes it."""
    n, count = 3, 100
    A = random_spd(rng, count, n, 1e8)
    spd = LA.make_spd_solver(n, wp.float64, tol=1e-6)
    assert spd.factor.key != LA.make_spd_solver(n, wp.float64).factor.key
    a = wp.array(A, dtype=spd.mat, device=device)
    b = wp.array(np.ones((count, 1, n)), dtype=spd.vec, device=device)
    oks = []
    for tol in (1e-6, None):
        x = wp.zeros_like(b)
        pc, ce = (wp.zeros(count, dtype=wp.float64, device=device) for _ in range(2))
        ok = wp.zeros(count, dtype=wp.int32, device=device)
        flags = wp.zeros(1, dtype=wp.int32, device=device)
        launch(LA.make_solve_spd_batch(n, wp.float64, tol), count, [a, b, x, pc, ce, ok, flags], device)
        oks.append(ok.numpy())
    assert not oks[0].any() and oks[1].all()


# ---------------------------------------------------------------- LU in a global workspace

def phs_saddle(rng, m, dim, degree):
    """RBF-FD system [[Phi, P], [P^T, 0]]: Phi_ij = r_ij^3 (polyharmonic spline, zero diagonal)
    and P the monomials up to ``degree`` at m random points (Flyer et al. 2016)."""
    x = ball(rng, m, dim)
    r = np.linalg.norm(x[:, None] - x[None], axis=-1)
    cols = [np.ones(m)] + [x[:, a] for a in range(dim)]
    if degree == 2:
        cols += [x[:, a] * x[:, b] for a in range(dim) for b in range(a, dim)]
    P = np.stack(cols, axis=1)
    q = P.shape[1]
    return np.block([[r ** 3, P], [P.T, np.zeros((q, q))]])


def test_lu_nonsymmetric_against_numpy(dtype, device, rng):
    """Random non-symmetric systems, sizes 10..60 in one batch, three right-hand sides."""
    sizes = rng.integers(10, 61, 300) if dtype == "float64" else rng.integers(10, 31, 300)
    mats = [rng.standard_normal((s, s)) for s in sizes]
    if dtype == "float32":  # keep kappa small enough for 1e-4 in single precision
        mats = [m + 2 * np.sqrt(len(m)) * np.eye(len(m)) for m in mats]
    rhs = [rng.standard_normal((s, 3)) for s in sizes]
    xs, ok, flags = run_lu(mats, rhs, dtype, device)
    assert ok.all() and flags == 0
    eps = np.finfo(NP[dtype]).eps
    for m, b, x in zip(mats, rhs, xs):
        ref = np.linalg.solve(m, b)
        assert np.linalg.norm(x - ref) <= len(m) * eps * np.linalg.cond(m) * np.linalg.norm(ref)
        if dtype == "float32":
            assert np.linalg.norm(x - ref) <= RTOL[dtype] * np.linalg.norm(ref)


@pytest.mark.parametrize("dim,degree", [(2, 1), (2, 2), (3, 1), (3, 2)])
def test_lu_rbf_saddle_point(dim, degree, device, rng):
    """Symmetric indefinite PHS + polynomial systems of 10..60 unknowns: the zero diagonal of Phi
    and of the constraint block make pivoting mandatory."""
    mats = []
    for _ in range(60):
        q = {(2, 1): 3, (2, 2): 6, (3, 1): 4, (3, 2): 10}[dim, degree]
        mats.append(phs_saddle(rng, int(rng.integers(max(10, 2 * q), 61)) - q, dim, degree))
    rhs = [rng.standard_normal((len(m), 2)) for m in mats]
    xs, ok, flags = run_lu(mats, rhs, "float64", device)
    assert ok.all() and flags == 0
    for m, b, x in zip(mats, rhs, xs):
        assert np.all(np.diag(m) == 0.0)
        ref = np.linalg.solve(m, b)
        assert np.linalg.norm(x - ref) <= len(m) * 2.2e-16 * np.linalg.cond(m) * np.linalg.norm(ref)


def test_lu_pivoting_cases(dtype, device, rng):
    """Zero leading diagonals: a permutation matrix, a tiny (1e-20) leading pivot that would
    destroy the answer without row exchanges, and a 2x2 [[0, 1], [1, 0]] block structure."""
    n = 12
    perm = np.roll(np.eye(n), 1, axis=1)  # cyclic shift: every diagonal entry zero
    tiny = rng.standard_normal((n, n)) + n * np.eye(n)[::-1]
    tiny[0, 0] = 1e-20
    swap = np.kron(np.eye(n // 2), [[0.0, 1.0], [1.0, 0.0]]) + 0.1 * np.eye(n)[::-1]
    mats = [perm, tiny, swap]
    rhs = [rng.standard_normal((n, 1)) for _ in mats]
    xs, ok, flags = run_lu(mats, rhs, dtype, device)
    assert ok.all() and flags == 0
    for m, b, x in zip(mats, rhs, xs):
        ref = np.linalg.solve(m, b)
        eps = np.finfo(NP[dtype]).eps
        assert np.linalg.norm(x - ref) <= 100 * eps * np.linalg.cond(m) * np.linalg.norm(ref)


def test_lu_singular_flagged(dtype, device, rng):
    """Singular systems get ok = 0, a zeroed rhs and FLAG_SINGULAR; their neighbours in the batch
    are solved as usual."""
    n = 15
    dup = rng.standard_normal((n, n))
    dup[7] = dup[3]  # repeated row
    zcol = rng.standard_normal((n, n))
    zcol[:, 5] = 0.0
    near = rng.standard_normal((n, n))
    near[-1] = near[:-1].sum(0) * (1 + 1e-17)  # dependent row, rounding-level perturbation
    nan = rng.standard_normal((n, n))
    nan[4, 4] = np.nan
    # RBF-FD at collinear points with a 2D quadratic basis: P loses rank, so the saddle does too
    t = np.linspace(-0.8, 0.8, 12)
    x = np.stack([t, 0.5 * t], 1)
    P = np.stack([np.ones(12), x[:, 0], x[:, 1], x[:, 0] ** 2, x[:, 0] * x[:, 1], x[:, 1] ** 2], 1)
    r = np.linalg.norm(x[:, None] - x[None], axis=-1)
    saddle = np.block([[r ** 3, P], [P.T, np.zeros((6, 6))]])
    good = rng.standard_normal((n, n)) + n * np.eye(n)
    mats = [dup, zcol, near, nan, np.zeros((n, n)), saddle, good]
    rhs = [rng.standard_normal((len(m), 2)) for m in mats]
    xs, ok, flags = run_lu(mats, rhs, dtype, device)
    assert not ok[:-1].any() and ok[-1] and flags & FLAG_SINGULAR
    assert all(np.all(x == 0.0) for x in xs[:-1])
    ref = np.linalg.solve(good, rhs[-1])
    assert np.linalg.norm(xs[-1] - ref) <= RTOL[dtype] * np.linalg.norm(ref)


# ---------------------------------------------------------------- compilation and docs

def test_linalg_compiles_for_cuda():
    """The LU module and a register-Cholesky kernel compile to sm_90 PTX (no GPU needed)."""
    for module in (LA.solve_lu_batch.module, LA.make_solve_spd_batch(10, wp.float64).module,
                   LA.make_solve_spd_batch(5, wp.float32).module):
        with tempfile.TemporaryDirectory() as d:
            assert wp.compile_aot_module(module, arch=90, use_ptx=True, module_dir=d)


def test_linalg_doctests():
    result = doctest.testmod(LA, optionflags=doctest.ELLIPSIS)
    assert result.attempted > 0 and result.failed == 0
