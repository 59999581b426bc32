"""LS / WLS / MLS: exact on polynomials of the basis order (interior and boundary points),
partition of unity, measured convergence slopes on jittered and scattered points, MLS
derivatives against finite differences of the MLS interpolant, shift/scale invariance, float32
scenes, and clear errors for bad options and stencils that cannot be solved."""

import functools
import math

import numpy as np
import pytest
import warp as wp

from pntwrks_warp.errors import InvalidInputError, TooFewNeighborsError
from pntwrks_warp.geometry import Box, generate
from pntwrks_warp.kernels import stencil as KS
from pntwrks_warp.neighbors import NeighborList
from pntwrks_warp.operators.base import KINDS
from pntwrks_warp.operators.mls import OperatorMLS
from pntwrks_warp.particles import ParticleSet
from reference_fields import quadratic

METHODS = ("ls", "wls", "mls")
FACTOR = {2: 2.5, 3: 2.2}  # support radius / spacing: ~17 and ~40 neighbours
ALL = ("value", "gradient", "laplacian", "hessian")
H0 = {2: 0.1, 3: 0.2}


def setup(dim, h, method="mls", points="scattered", dtype="float64", device="cpu", order=2, shift=0.0, scale=1.0,
          **kw):
    cloud = generate(Box([0.0] * dim, [1.0] * dim), h, method=points, boundary=True, seed=2)
    ps = ParticleSet.from_numpy(cloud.points * scale + shift, normals=cloud.normals, tags=cloud.tags,
                                tag_names=cloud.tag_names, spacing=h * scale, dtype=dtype, device=device)
    needs = ALL if order == 2 else ("value", "gradient")
    op = OperatorMLS(NeighborList(ps, FACTOR[dim] * h * scale), needs, method=method, order=order, **kw)
    return ps, op, ps.x.numpy().astype(np.float64)  # positions after the lists reordered the set


def field(ps, v):
    return ps.internal_array(np.asarray(v, dtype=np.float64))  # values made from ps.x: internal order


def on_boundary(ps):
    """Boundary mask in the set's internal order (``select`` returns original indices)."""
    return ps.tags.numpy() != ps.tag_names["interior"]


def assert_exact(got, exact, scale, where):
    for name, mask in where.items():
        err = np.abs(np.asarray(got) - exact)[mask].max()
        assert err <= 1e-10 * scale, (name, err)


@pytest.mark.parametrize("method", METHODS)
def test_exact_for_quadratics(method, dim, device):
    ps, op, x = setup(dim, H0[dim], method, device=device)
    u, grad, hess = quadratic(x, dim)
    b = on_boundary(ps)
    assert b.any() and (~b).any()
    where = {"interior": ~b, "boundary": b}
    f = field(ps, u)
    assert_exact(op.value(f).numpy(), u, np.abs(u).max(), where)
    assert_exact(op.gradient(f).numpy(), grad, np.abs(grad).max(), where)
    H = op.hessian(f)
    for name, exact in hess.items():
        assert_exact(H[name].numpy(), exact, 6.0, where)
    lap = sum(hess[k] for k in ("xx", "yy", "zz") if k in hess)
    assert_exact(op.laplacian(f).numpy(), lap, 6.0, where)


@pytest.mark.parametrize("method", METHODS)
def test_first_order_exact_for_linears(method, dim, device):
    ps, op, x = setup(dim, H0[dim], method, device=device, order=1)
    a = np.array([0.3, -1.1, 2.0])[:dim]
    u = 5.0 + x[:, :dim] @ a
    f = field(ps, u)
    np.testing.assert_allclose(op.value(f).numpy(), u, rtol=0, atol=1e-10 * np.abs(u).max())
    g = op.gradient(f).numpy()[:, :dim]
    np.testing.assert_allclose(g, np.broadcast_to(a, g.shape), rtol=0, atol=1e-10 * 2)
    assert op.W.shape[1] == 1 + dim and op.unknowns == 1 + dim


@pytest.mark.parametrize("method", METHODS)
def test_partition_of_unity(method, dim, device):
    # The value weights of a row sum to 1 and the derivative weights to 0 (constants are in the
    # basis); the point's own weight is what makes this hold to rounding (see kernels/mls.py).
    ps, op, _ = setup(dim, H0[dim], method, device=device)
    off = op.neighbors.offsets.numpy()
    W, Ws = op.W.numpy(), op.Ws.numpy()
    sums = np.add.reduceat(W, off[:-1], axis=0) + Ws  # every row has neighbours
    for c, col in op.columns.items():
        target = 1.0 if c == KS.VALUE else 0.0
        np.testing.assert_allclose(sums[:, col], target, rtol=0, atol=1e-12 * np.abs(W[:, col]).max())
    # not interpolating: the point's own value weight is below 1 (close to 1 only where the
    # Gaussian leaves the other members tiny weights, e.g. corners)
    assert np.median(Ws[:, op.columns[KS.VALUE]]) < 0.99


def test_mls_values_equal_wls_values(dim, device):
    # N_j(x_i) = w_j p(x_i)^T A^{-1} p_j is the WLS fit evaluated at x_i; only derivatives differ.
    _, mls, _ = setup(dim, H0[dim], "mls", device=device)
    _, wls, _ = setup(dim, H0[dim], "wls", device=device)
    c = mls.columns[KS.VALUE]
    np.testing.assert_allclose(mls.W.numpy()[:, c], wls.W.numpy()[:, c], rtol=0, atol=1e-13)
    gx = mls.columns[KS.GRAD_X]
    assert np.abs(mls.W.numpy()[:, gx] - wls.W.numpy()[:, gx]).max() > 1e-2 * np.abs(wls.W.numpy()[:, gx]).max()


# ---------------------------------------------------------------------- MLS against finite differences
PAIRS = {2: ((0, 0), (1, 1), (0, 1)), 3: ((0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2))}


def _basis(s, dim):
    cols = [np.ones(len(s))] + [s[:, a] for a in range(dim)]
    cols += [s[:, a] * s[:, b] * (0.5 if a == b else 1.0) for a, b in PAIRS[dim]]
    return np.stack(cols, 1)


def mls_shape(xe, xi, nodes, R, weight, alpha):
    """N_j(xe) = w_j(xe) p(xe)^T A(xe)^{-1} p_j of a fixed set of nodes (NumPy reference, same
    centred/scaled basis). The weight is not truncated at R: a node just inside R at x_i stays a
    smooth member at x_i +- eps, as the analytic derivatives at x_i assume."""
    dim = len(xi)
    P = _basis((nodes - xi) / R, dim)
    if weight == "mls_gaussian":
        e1 = math.exp(-1.0 / alpha**2)
        w = (np.exp(-((np.linalg.norm(nodes - xe, axis=1) / (alpha * R)) ** 2)) - e1) / (1.0 - e1)
    else:
        q = np.linalg.norm(nodes - xe, axis=1) / R
        w = (1 - q) ** 3 * (1 + 3 * q)
    A = (P * w[:, None]).T @ P
    return w * (P @ np.linalg.solve(A, _basis(((xe - xi) / R)[None], dim)[0]))


EPS = {"mls_gaussian": 1e-4, "quartic": 1e-5}  # see the docstring below


@pytest.mark.parametrize("weight", ["mls_gaussian", "quartic"])
def test_mls_derivatives_are_those_of_the_interpolant(weight, dim, device):
    """Belytschko's analytic derivatives against central differences of N_j(x) (NumPy) at
    x_i +- eps on a sample of interior and boundary points. Gaussian: the difference quotients
    are O(eps^2) off; with eps = 1e-4 R measured 8e-7 (2D) / 4e-6 (3D) relative, scaling as
    eps^2 over eps = 3e-3 .. 1e-4 R. Quartic: its q^3 term makes w(|x - x_i|) of the point
    itself only C^2 at x_i, so the second differences are O(eps) off (~0.7 eps / R, the q^3
    coefficient 8 over w''(0) R^2 = -12); eps = 1e-5 R measured 5e-6 / 8e-6 (3e-5 R: 1.6e-5,
    3e-6 R: rounding, 3-5e-5). Either way the WLS (diffuse) derivatives are off by O(1)."""
    ps, op, x = setup(dim, H0[dim], "mls", device=device, weight=weight)
    _, wls, _ = setup(dim, H0[dim], "wls", device=device, weight=weight)
    x = x[:, :dim]
    R, off, idx = op.radius, op.neighbors.offsets.numpy(), op.neighbors.indices.numpy()
    comps = [KS.GRAD_X + a for a in range(dim)] + list(KINDS["hessian"][dim])
    b = np.flatnonzero(on_boundary(ps))
    sample = np.r_[b[:: max(1, b.size // 8)], np.flatnonzero(~on_boundary(ps))[::97]]
    # rows whose MLS Laplacian leans on negative weights have the WLS second derivatives
    # (OperatorMLS._diffuse_fallback); their gradients stay MLS (checked below)
    fb = op.fallback_rows
    k = np.concatenate([np.arange(off[i], off[i + 1]) for i in fb]) if fb.size else np.zeros(0, int)
    second = [op.columns[c] for c in KINDS["hessian"][dim]] + [op.columns[KS.LAPLACIAN]]
    np.testing.assert_array_equal(op.W.numpy()[k][:, second], wls.W.numpy()[k][:, second])
    np.testing.assert_array_equal(op.Ws.numpy()[fb][:, second], wls.Ws.numpy()[fb][:, second])
    is_fb = np.isin(np.arange(ps.n), fb)
    eps = EPS[weight] * R
    E = np.eye(dim) * eps
    worst = diffuse = 0.0
    for i in sample:
        nb = idx[off[i]:off[i + 1]]
        inside = np.linalg.norm(x[nb] - x[i], axis=1) < R
        nodes = np.r_[x[i][None], x[nb[inside]]]

        def N(v):
            return mls_shape(x[i] + v, x[i], nodes, R, weight, op.alpha)

        fd = [(N(E[a]) - N(-E[a])) / (2 * eps) for a in range(dim)]
        for a, c in PAIRS[dim]:
            if a == c:
                fd.append((N(E[a]) - 2 * N(0 * E[a]) + N(-E[a])) / eps**2)
            else:
                fd.append((N(E[a] + E[c]) - N(E[a] - E[c]) - N(E[c] - E[a]) + N(-E[a] - E[c])) / (4 * eps**2))
        for comp, ref in zip(comps, fd):
            if is_fb[i] and comp not in (KS.GRAD_X, KS.GRAD_Y, KS.GRAD_Z):
                continue
            col = op.columns[comp]
            got = np.r_[op.Ws.numpy()[i, col], op.W.numpy()[off[i]:off[i + 1], col][inside]]
            diff = np.r_[wls.Ws.numpy()[i, col], wls.W.numpy()[off[i]:off[i + 1], col][inside]]
            scale = np.abs(ref).max()
            worst = max(worst, np.abs(got - ref).max() / scale)
            diffuse = max(diffuse, np.abs(diff - ref).max() / scale)
    assert worst < 2e-5, worst
    assert diffuse > 1e-2, diffuse


# ---------------------------------------------------------------------- convergence
def slope(err, hs):
    return np.polyfit(np.log(hs), np.log(err), 1)[0]


@functools.lru_cache(maxsize=None)
def smooth_errors(dim, hs, points):
    """Errors on u = sin 2x cos y (+ sin z) for every method and order, keyed (method, order):
    rows per h; columns: gradient max inside [0.2, 0.8]^d, gradient max everywhere, gradient RMS
    inside, then for order 2 Laplacian RMS inside and RMS over boundary points."""
    out = {}
    for h in hs:
        cloud = generate(Box([0.0] * dim, [1.0] * dim), h, method=points, boundary=True, seed=2)
        ps = ParticleSet.from_numpy(cloud.points, tags=cloud.tags, tag_names=cloud.tag_names, spacing=h,
                                    dtype="float64", device="cpu")
        nl = NeighborList(ps, FACTOR[dim] * h)
        x = ps.x.numpy()
        s3 = np.sin(x[:, 2]) if dim == 3 else 0.0
        u = np.sin(2 * x[:, 0]) * np.cos(x[:, 1]) + s3
        lap = -5 * np.sin(2 * x[:, 0]) * np.cos(x[:, 1]) - s3
        gx = 2 * np.cos(2 * x[:, 0]) * np.cos(x[:, 1])
        inner = np.all((x[:, :dim] > 0.2) & (x[:, :dim] < 0.8), axis=1)
        bnd = on_boundary(ps)
        f = field(ps, u)
        for method in METHODS:
            for order in (1, 2):
                op = OperatorMLS(nl, ("gradient", "laplacian") if order == 2 else "gradient", method=method,
                                 order=order)
                eg = np.abs(op.gradient(f).numpy()[:, 0] - gx)
                e = [eg[inner].max(), eg.max(), np.sqrt(np.mean(eg[inner] ** 2))]
                if order == 2:
                    eL = op.laplacian(f).numpy() - lap
                    e += [np.sqrt(np.mean(eL[inner] ** 2)), np.sqrt(np.mean(eL[bnd] ** 2))]
                out.setdefault((method, order), []).append(e)
    return {k: np.array(v) for k, v in out.items()}


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("points", ["jittered", "scattered"])
def test_convergence_2d(points, method):
    """Expected (all three methods, irregular points): order-2 basis gradient O(h^2), second
    derivatives O(h) (the third-order Taylor remainder is not cancelled on irregular stencils);
    order-1 basis gradient O(h). Measured slopes over h = 0.04, 0.02, 0.01, jittered / scattered:

    ======  ========================  ========================  ========================
    method  order 2 grad max in, all  order 2 lap RMS in, bnd   order 1 grad RMS in, max
    ======  ========================  ========================  ========================
    ls      1.97/1.90, 1.96/1.94      1.00/1.00, 1.04/1.04      0.99/1.08, 1.05/1.02
    wls     1.98/1.85, 2.07/2.01      1.18/1.26, 1.01/1.01      1.01/1.04, 0.99/1.00
    mls     2.00/1.78, 2.06/2.00      1.04/0.98, 1.11/1.05      1.03/1.12, 0.99/1.00
    ======  ========================  ========================  ========================

    Asserted: 1.6 for the pointwise gradient maxima (noisy point to point), 0.8 for the O(h)
    measures. Not asserted: the order-1 interior *max* (0.58-0.84: near-symmetric interior
    stencils cancel the O(h) term unevenly), and the MLS Laplacian max over all points (0.3-0.8
    here, 0.27-0.64 over h = 0.02 .. 0.005): a few one-sided boundary stencils whose second row
    of points sits where the Gaussian weight (alpha = 0.3) is ~1e-3 are outliers, while the RMS
    over boundary points converges at O(h). The LS/WLS boundary max converges at ~1.
    """
    hs = (0.04, 0.02, 0.01)
    e = smooth_errors(2, hs, points)
    e2, e1 = e[(method, 2)], e[(method, 1)]
    assert slope(e2[:, 0], hs) > 1.6 and slope(e2[:, 1], hs) > 1.6, e2
    assert slope(e2[:, 3], hs) > 0.8 and slope(e2[:, 4], hs) > 0.8, e2
    assert slope(e1[:, 2], hs) > 0.8 and slope(e1[:, 1], hs) > 0.8, e1


@pytest.mark.parametrize("method", METHODS)
def test_convergence_3d_scattered(method):
    """3D, h = 0.1, 0.05, 0.025 (up to 7e4 points, ~5 s for all methods), R = 2.2 h; expected
    orders as in 2D. Measured ls / wls / mls: order-2 gradient max inside 1.92/1.99/1.99, max
    everywhere 1.94/1.79/1.79; Laplacian RMS inside 1.26/1.53/1.08, over boundary points
    1.06/1.04/0.93; order-1 gradient RMS inside 1.27/1.21/1.24, max everywhere 1.02/0.96/0.95.
    The Laplacian max over boundary points is pre-asymptotic at these h (LS 0.99, WLS 0.94,
    MLS 0.29: edge and corner stencils), not asserted."""
    hs = (0.1, 0.05, 0.025)
    e = smooth_errors(3, hs, "scattered")
    e2, e1 = e[(method, 2)], e[(method, 1)]
    assert slope(e2[:, 0], hs) > 1.6 and slope(e2[:, 1], hs) > 1.6, e2
    assert slope(e2[:, 3], hs) > 0.8 and slope(e2[:, 4], hs) > 0.75, e2
    assert slope(e1[:, 2], hs) > 0.8 and slope(e1[:, 1], hs) > 0.8, e1


# ---------------------------------------------------------------------- invariance, precision
@pytest.mark.parametrize("method", METHODS)
def test_shift_and_scale_invariance(method, device):
    base = setup(2, 0.05, method, device=device)[1]
    moved = setup(2, 0.05, method, device=device, shift=np.array([123.0, -47.0]))[1]
    scaled = setup(2, 0.05, method, device=device, scale=1e-3)[1]
    Wb, Wm, Ws = base.W.numpy(), moved.W.numpy(), scaled.W.numpy()
    for comp, power in ((KS.VALUE, 0), (KS.GRAD_X, 1), (KS.LAPLACIAN, 2), (KS.D_XY, 2)):
        c = base.columns[comp]
        big = np.abs(Wb[:, c]).max()
        # a shift of ~1e2 R rounds the positions by ~1e-14 relative to them, ~1e-11 of R
        np.testing.assert_allclose(Wm[:, c], Wb[:, c], rtol=0, atol=1e-8 * big)
        np.testing.assert_allclose(Ws[:, c] * 1e-3**power, Wb[:, c], rtol=0, atol=1e-11 * big)


@pytest.mark.parametrize("method", METHODS)
def test_float32_scene_agrees_with_float64(method, dim, device):
    # Weights are built in float64 from float32 positions and stored in float32: derivatives of
    # a quadratic stay at float32 rounding of the data, not the ~1e-2 of a float32 build.
    ps32, op32, _ = setup(dim, H0[dim], method, dtype="float32", device=device)
    ps64, op64, _ = setup(dim, H0[dim], method, device=device)
    assert op32.W.dtype == wp.float32 and op64.W.dtype == wp.float64
    pts = np.zeros((ps64.n, 3))
    pts[:, :dim] = generate(Box([0.0] * dim, [1.0] * dim), H0[dim], method="scattered", boundary=True, seed=2).points
    u = quadratic(pts, dim)[0]  # one field in the original order, fed to both sets
    f32, f64 = field(ps32, u[ps32.perm]), field(ps64, u[ps64.perm])
    # measured (relative to max |ref|): value 1.4-2.8e-7, gradient 0.8-2.4e-6, Laplacian 1.0e-5 (ls 3D)
    # to 1.5e-4 (mls 3D): float32 data (~6e-8 |u|) times the weights' 1/R, 1/R^2
    for kind, tol in (("value", 1e-6), ("gradient", 1e-5), ("laplacian", 5e-4)):
        got = ps32.to_original(getattr(op32, kind)(f32))
        ref = ps64.to_original(getattr(op64, kind)(f64))
        err = np.abs(got - ref).max() / np.abs(ref).max()
        assert err < tol, (kind, err)


# ---------------------------------------------------------------------- options, stencil subsets, errors
def test_needs_subset_and_self_in_lists_give_the_same_weights(device):
    ps, full, x = setup(2, 0.1, "mls", device=device)
    grad_only = OperatorMLS(full.neighbors, "gradient", method="mls")
    assert grad_only.W.shape[1] == 2
    for a, comp in enumerate((KS.GRAD_X, KS.GRAD_Y)):
        np.testing.assert_array_equal(grad_only.W.numpy()[:, a], full.W.numpy()[:, full.columns[comp]])
    # lists holding i in its own row: that entry gets no weight, the stencil is unchanged
    u = field(ps, np.sin(3 * x[:, 0]) + x[:, 1] ** 3)
    with_self = OperatorMLS(NeighborList(ps, full.radius, include_self=True, reorder=False), ALL, method="mls")
    np.testing.assert_allclose(with_self.laplacian(u).numpy(), full.laplacian(u).numpy(), rtol=1e-12, atol=1e-10)


def test_too_few_neighbours_named_with_a_radius_that_works(device):
    cloud = generate(Box([0.0] * 3, [1.0] * 3), 0.2, method="lattice", boundary=True)
    ps = ParticleSet.from_cloud(cloud, dtype="float64", device=device)
    with pytest.raises(TooFewNeighborsError) as err:
        OperatorMLS(NeighborList(ps, 1.05 * 0.2), ("gradient", "laplacian"))  # 6 neighbours + self < 10
    e = err.value
    assert "moment matrix" in str(e) and "support radius of at least" in str(e) and e.particles.size > 0
    assert e.required == 10
    op = OperatorMLS(NeighborList(ps, e.suggested_radius), ("gradient", "laplacian"))
    assert op.W.shape[0] > 0


def test_bad_options(device):
    _, op, _ = setup(2, 0.1, device=device, order=1)
    nl = op.neighbors
    with pytest.raises(InvalidInputError, match="method"):
        OperatorMLS(nl, method="rbf")
    with pytest.raises(InvalidInputError, match="order"):
        OperatorMLS(nl, order=3)
    with pytest.raises(InvalidInputError, match="no second derivatives"):
        OperatorMLS(nl, "hessian", order=1)
    with pytest.raises(InvalidInputError, match="weight"):
        OperatorMLS(nl, weight="gaussian")
    with pytest.raises(InvalidInputError, match="alpha"):
        OperatorMLS(nl, alpha=0.0)
    with pytest.raises(InvalidInputError, match="laplacian"):
        op.laplacian(field(op.particles, np.zeros(op.particles.n)))


def test_docstring_example():
    # tests/test_doctests.py lists its modules; this one's example runs here
    import doctest

    import pntwrks_warp.operators.mls as mod

    result = doctest.testmod(mod, optionflags=doctest.ELLIPSIS)
    assert result.attempted > 0 and result.failed == 0
