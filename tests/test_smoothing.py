"""Smoothing kernels and weight functions: normalisation, derivatives, support, moments, float32
against float64, and the Shepard average that other code uses."""

import numpy as np
import pytest
import warp as wp
from scipy.special import roots_legendre

import pntwrks_warp.kernels.smoothing as S
from pntwrks_warp.runtime import launch

SPH = {"gaussian": S.KERNEL_GAUSSIAN, "cubic": S.KERNEL_CUBIC, "wendland": S.KERNEL_WENDLAND}
# kind, param (alpha, eps, unused)
WEIGHTS = {
    "mls_gaussian": (S.WEIGHT_MLS_GAUSSIAN, 0.3),
    "regularized": (S.WEIGHT_REGULARIZED, 1e-5),
    "quartic": (S.WEIGHT_QUARTIC, 0.0),
}
ALL = {**{k: (v, 0.0) for k, v in SPH.items()}, **WEIGHTS}
R = 0.75  # exactly representable in float32


def evaluate(kind, r, support=R, dim=3, param=0.0, dtype=wp.float64, device="cpu"):
    """(W, dW/dr) at the radii ``r`` through the device functions."""
    ra = wp.array(np.asarray(r, dtype=np.float64), dtype=dtype, device=device)
    w, dw = wp.empty_like(ra), wp.empty_like(ra)
    launch(S.evaluate_weights, len(ra), [kind, ra, dtype(support), dim, dtype(param), w, dw], device)
    return w.numpy().astype(np.float64), dw.numpy().astype(np.float64)


def surface(r, dim):
    return {1: 2.0 + 0.0 * r, 2: 2.0 * np.pi * r, 3: 4.0 * np.pi * r * r}[dim]


@pytest.mark.parametrize("support", [R, 2.0])
@pytest.mark.parametrize("dim_", [1, 2, 3])
@pytest.mark.parametrize("name", SPH)
def test_sph_normalised(name, dim_, support, device):
    # int_0^R W(r) |S^(d-1)| r^(d-1) dr, Gauss-Legendre split at the cubic spline's knot R/2:
    # exact for the piecewise polynomials, round-off for the Gaussian.
    x, wq = roots_legendre(64)
    total = 0.0
    for a, b in [(0.0, support / 2), (support / 2, support)]:
        r = 0.5 * (b - a) * x + 0.5 * (a + b)
        w, _ = evaluate(SPH[name], r, support, dim_, device=device)
        total += 0.5 * (b - a) * np.sum(wq * w * surface(r, dim_))
    assert abs(total - 1.0) < 1e-10


@pytest.mark.parametrize("dim_", [1, 2, 3])
@pytest.mark.parametrize("name", ALL)
def test_derivative_matches_finite_differences(name, dim_, device):
    kind, param = ALL[name]
    delta = 1e-6 * R
    r = np.linspace(0.0, R - 3 * delta, 801)  # stop short of the Gaussian's jump at R
    _, dw = evaluate(kind, r, R, dim_, param, device=device)
    wp_, _ = evaluate(kind, r + delta, R, dim_, param, device=device)
    wm, _ = evaluate(kind, np.abs(r - delta), R, dim_, param, device=device)  # W is even in r
    fd = (wp_ - wm) / (2 * delta)
    np.testing.assert_allclose(dw, fd, rtol=0, atol=1e-6 * np.abs(dw).max())


@pytest.mark.parametrize("dim_", [1, 2, 3])
@pytest.mark.parametrize("name", ALL)
def test_compact_nonnegative_monotone(name, dim_):
    kind, param = ALL[name]
    r = np.concatenate([np.linspace(0.0, 1.5 * R, 3001), [R, np.nextafter(R, 0.0), 10 * R]])
    r.sort()
    w, dw = evaluate(kind, r, R, dim_, param)
    outside = r >= R
    assert np.all(w[outside] == 0.0) and np.all(dw[outside] == 0.0)
    assert np.all(w[~outside] > 0.0)
    assert np.all(np.diff(w) <= 1e-14 * w.max())
    assert np.all(dw <= 0.0)


def lattice_offsets(dim_, dx, support, shift):
    """x_ij = x_i - x_j for lattice points x_j within ``support`` of x_i = shift (off-node)."""
    n = int(np.ceil(support / dx)) + 1
    g = np.arange(-n, n + 1) * dx
    xj = np.stack(np.meshgrid(*([g] * dim_), indexing="ij"), -1).reshape(-1, dim_)
    xij = shift[:dim_] - xj
    xij = xij[np.linalg.norm(xij, axis=1) < support]
    return np.pad(xij, ((0, 0), (0, 3 - dim_)))  # vec3, z = 0 in 2D


@pytest.mark.parametrize("name", SPH)
def test_moments_on_lattice(name, dim, device):
    # Off-node point on a lattice with R = 6 dx; the sums are quadratures of the continuous
    # moments, so the tolerances are lattice errors, measured with a margin of ~5x.
    dx = 1.0 / 40.0
    support = 6.0 * dx
    xij = lattice_offsets(dim, dx, support, np.array([0.31, 0.17, 0.43]) * dx)
    vol = dx**dim
    r = np.linalg.norm(xij, axis=1)
    w, _ = evaluate(SPH[name], r, support, dim, device=device)
    assert abs(np.sum(w) * vol - 1.0) < 5e-5  # sum_j W_ij V_j = 1
    assert np.abs((w[:, None] * xij).sum(0) * vol).max() < 5e-5 * support  # sum_j W_ij x_ij V_j = 0

    xa = wp.array(xij, dtype=wp.vec3d, device=device)
    g = wp.empty_like(xa)
    launch(S.evaluate_grad, len(xa), [SPH[name], xa, wp.float64(support), dim, wp.float64(0.0), g], device)
    g = g.numpy()
    assert np.abs(g.sum(0) * vol).max() < 1e-2 / support  # sum_j grad_i W_ij V_j = 0
    # sum_j x_ji (x) grad_i W_ij V_j = I, less the surface term W(R^-) |ball| for the Gaussian,
    # whose jump at R integration by parts misses (1.1e-3 in 2D, 2.5e-3 in 3D).
    m = np.einsum("ja,jb->ab", -xij, g)[:dim, :dim] * vol
    surface_term = 0.0
    if name == "gaussian":
        w_edge, _ = evaluate(SPH[name], [np.nextafter(support, 0.0)], support, dim)
        surface_term = w_edge[0] * (np.pi * support**2 if dim == 2 else 4 / 3 * np.pi * support**3)
    np.testing.assert_allclose(m, (1.0 - surface_term) * np.eye(dim), atol=5e-4)


@pytest.mark.parametrize("name", WEIGHTS)
def test_weight_endpoints(name, dtype):
    kind, param = WEIGHTS[name]
    dt = wp.float64 if dtype == "float64" else wp.float32
    w, dw = evaluate(kind, [0.0, R], R, 2, param, dtype=dt)
    np.testing.assert_allclose(w, [1.0, 0.0], rtol=0, atol=1e-6)
    assert dw[0] == 0.0 and dw[1] == 0.0


def test_regularized_normalisation_gives_kronecker_delta():
    # Own weight over the stencil sum -> 1 as eps -> 0 (Most & Bucher 2005).
    xij = lattice_offsets(2, 0.25 * R, R, np.zeros(3))
    r = np.linalg.norm(xij, axis=1)
    self_share = []
    for eps in (1e-2, 1e-3, 1e-5):
        w, _ = evaluate(S.WEIGHT_REGULARIZED, r, R, 2, eps)
        self_share.append(w[r == 0.0].sum() / w.sum())
    assert self_share[0] < self_share[1] < self_share[2]
    assert self_share[2] > 1.0 - 1e-5


@pytest.mark.parametrize("dim_", [1, 2, 3])
@pytest.mark.parametrize("name", ALL)
def test_float32_matches_float64(name, dim_):
    kind, param = ALL[name]
    param = float(np.float32(param))  # same inputs in both precisions
    r = np.linspace(0.0, 1.1 * R, 2001).astype(np.float32).astype(np.float64)
    w64, dw64 = evaluate(kind, r, R, dim_, param, dtype=wp.float64)
    w32, dw32 = evaluate(kind, r, R, dim_, param, dtype=wp.float32)
    np.testing.assert_allclose(w32, w64, rtol=2e-6, atol=1e-6 * np.abs(w64).max())
    np.testing.assert_allclose(dw32, dw64, rtol=2e-6, atol=1e-6 * np.abs(dw64).max())


@pytest.mark.parametrize("vec", [wp.vec3f, wp.vec3d])
def test_grad_w_direction_and_origin(vec, rng):
    s = wp.float64 if vec == wp.vec3d else wp.float32
    x = rng.uniform(-R, R, (200, 3))
    x[0] = 0.0
    x[1:50, 2] = 0.0  # 2D points carry z = 0
    xa = wp.array(x, dtype=vec)
    g = wp.empty_like(xa)
    launch(S.evaluate_grad, len(xa), [S.KERNEL_WENDLAND, xa, s(R), 3, s(0.0), g], "cpu")
    r = np.linalg.norm(x, axis=1)
    _, dw = evaluate(S.KERNEL_WENDLAND, r, R, 3)
    ref = np.zeros_like(x)
    ref[1:] = (dw[1:] / r[1:])[:, None] * x[1:]
    np.testing.assert_allclose(g.numpy(), ref, rtol=1e-5, atol=1e-6 * np.abs(ref).max())
    assert np.all(g.numpy()[0] == 0.0) and np.all(g.numpy()[1:50, 2] == 0.0)


def test_kind_ids_distinct():
    assert sorted(S.KINDS.values()) == list(range(6))


def test_cubic_spline_values():
    # Monaghan 1992 with h = R/2: W(0) = sigma, W(h) = sigma/4.
    h = R / 2
    for dim_, sigma in [(1, 2 / (3 * h)), (2, 10 / (7 * np.pi * h * h)), (3, 1 / (np.pi * h**3))]:
        w, _ = evaluate(S.KERNEL_CUBIC, [0.0, h, 2 * h], R, dim_)
        np.testing.assert_allclose(w, [sigma, sigma / 4, 0.0], rtol=1e-14)


def test_shepard_average(dim, dtype, device):
    # Interior of a lattice: a constant is kept; a linear field too, by symmetry.
    dt = wp.float64 if dtype == "float64" else wp.float32
    vec = wp.vec3d if dt == wp.float64 else wp.vec3f
    dx, support = 0.1, 0.25
    g = np.arange(9) * dx
    pts = np.stack(np.meshgrid(*([g] * dim), indexing="ij"), -1).reshape(-1, dim)
    pts = np.pad(pts, ((0, 0), (0, 3 - dim)))
    d = np.linalg.norm(pts[:, None] - pts[None], axis=-1)
    adj = (d < support) & ~np.eye(len(pts), dtype=bool)
    offsets = np.concatenate([[0], np.cumsum(adj.sum(1))]).astype(np.int32)
    indices = np.nonzero(adj)[1].astype(np.int32)
    f = 1.0 + 2.0 * pts[:, 0] - pts[:, 1]
    out = wp.empty(len(pts), dtype=dt, device=device)
    launch(S.shepard_average, len(pts), [
        wp.array(offsets, dtype=int, device=device), wp.array(indices, dtype=int, device=device),
        wp.array(pts, dtype=vec, device=device), vec(0.0, 0.0, 0.0), dt(support), dim,
        wp.array(f, dtype=dt, device=device), out,
    ], device)
    interior = np.all((pts[:, :dim] > 0.25) & (pts[:, :dim] < 0.55), axis=1)
    tol = 1e-12 if dt == wp.float64 else 1e-5
    np.testing.assert_allclose(out.numpy()[interior], f[interior], rtol=tol)
