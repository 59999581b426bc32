"""GFDM: exact on polynomials of its design order (interior and boundary points), measured
convergence slopes on jittered and scattered points, shift/scale invariance, float32 scenes,
and a clear error for stencils that cannot be solved."""

import numpy as np
import pytest
import warp as wp

from pntwrks_warp.errors import InvalidInputError, TooFewNeighborsError
from pntwrks_warp.geometry import Box, generate
from pntwrks_warp.neighbors import NeighborList
from pntwrks_warp.operators.gfdm import OperatorGFDM
from pntwrks_warp.particles import ParticleSet
from reference_fields import quadratic

FACTOR = {2: 2.5, 3: 2.2}  # support radius / spacing: ~17 and ~40 neighbours


def setup(dim, h, method="scattered", dtype="float64", device="cpu", order=2, shift=0.0, scale=1.0, **kw):
    cloud = generate(Box([0.0] * dim, [1.0] * dim), h, method=method, boundary=True, seed=2)
    pts = cloud.points * scale + shift
    ps = ParticleSet.from_numpy(pts, normals=cloud.normals, tags=cloud.tags, tag_names=cloud.tag_names,
                                spacing=h * scale, dtype=dtype, device=device)
    needs = ("gradient",) if order == 1 else ("gradient", "laplacian", "hessian")
    op = OperatorGFDM(NeighborList(ps, FACTOR[dim] * h * scale), needs, order=order, **kw)
    return ps, op, ps.x.numpy().astype(np.float64)


def field(ps, v):
    return ps.internal_array(np.asarray(v, dtype=np.float64))  # values made from ps.x: internal order


@pytest.mark.parametrize("method", ["jittered", "scattered"])
def test_exact_for_quadratics(method, dim, device):
    ps, op, x = setup(dim, 0.1 if dim == 2 else 0.2, method, device=device)
    u, grad, hess = quadratic(x, dim)
    f = field(ps, u)
    g = op.gradient(f).numpy()
    np.testing.assert_allclose(g, grad, rtol=0, atol=1e-10 * np.abs(grad).max())
    H = op.hessian(f)
    for name, exact in hess.items():
        np.testing.assert_allclose(H[name].numpy(), exact, rtol=0, atol=1e-10 * 6)
    lap = sum(hess[k] for k in ("xx", "yy", "zz") if k in hess)
    np.testing.assert_allclose(op.laplacian(f).numpy(), lap, rtol=0, atol=1e-10 * 6)
    assert len(ps.select("boundary")) > 0  # boundary points are part of the check


def test_first_order_exact_for_linears(dim, device):
    ps, op, x = setup(dim, 0.1 if dim == 2 else 0.2, device=device, order=1)
    a = np.array([0.3, -1.1, 2.0])[:dim]
    g = op.gradient(field(ps, 5.0 + x[:, :dim] @ a)).numpy()[:, :dim]
    np.testing.assert_allclose(g, np.broadcast_to(a, g.shape), rtol=0, atol=1e-10 * 2)
    assert op.W.shape[1] == dim  # gradient columns only


def smooth_errors(dim, hs, method):
    out = []
    for h in hs:
        ps, op, x = setup(dim, h, method)
        u = np.sin(2 * x[:, 0]) * np.cos(x[:, 1]) + (np.sin(x[:, 2]) if dim == 3 else 0.0)
        lap_exact = -5 * np.sin(2 * x[:, 0]) * np.cos(x[:, 1]) - (np.sin(x[:, 2]) if dim == 3 else 0.0)
        gx = 2 * np.cos(2 * x[:, 0]) * np.cos(x[:, 1])
        f = field(ps, u)
        inner = np.all((x[:, :dim] > 0.2) & (x[:, :dim] < 0.8), axis=1)
        g = op.gradient(f).numpy()[:, 0]
        L = op.laplacian(f).numpy()
        eL = np.abs(L - lap_exact)
        out.append((np.abs(g - gx)[inner].max(), np.abs(g - gx).max(), np.sqrt(np.mean(eL[inner] ** 2)), eL.max()))
    return np.array(out)


def slope(err, hs):
    return np.polyfit(np.log(hs), np.log(err), 1)[0]


@pytest.mark.parametrize("method", ["jittered", "scattered"])
def test_convergence_2d(method):
    # Expected: gradient second order (quadratic basis), Laplacian first order on irregular points
    # (its leading error is the O(h) third-order Taylor remainder that irregular stencils do not
    # cancel). Columns: gradient max error inside / everywhere, Laplacian RMS error inside (the
    # interior max is noisy point to point before the asymptotic range), Laplacian max everywhere.
    hs = np.array([0.04, 0.02, 0.01])
    e = smooth_errors(2, hs, method)
    assert slope(e[:, 0], hs) > 1.8 and slope(e[:, 1], hs) > 1.7, e
    assert slope(e[:, 2], hs) > 0.8 and slope(e[:, 3], hs) > 0.8, e


@pytest.mark.slow
def test_convergence_3d_scattered():
    hs = np.array([0.1, 0.05, 0.025])
    e = smooth_errors(3, hs, "scattered")
    assert slope(e[:, 0], hs) > 1.6, e
    assert slope(e[:, 2], hs) > 0.7, e


def test_shift_and_scale_invariance(device):
    base = setup(2, 0.05, device=device)[1]
    moved = setup(2, 0.05, device=device, shift=np.array([123.0, -47.0]))[1]
    scaled = setup(2, 0.05, device=device, scale=1e-3)[1]
    col_l, col_g = base.columns[4], base.columns[1]
    np.testing.assert_allclose(moved.W.numpy(), base.W.numpy(), rtol=1e-6, atol=1e-7 * np.abs(base.W.numpy()).max())
    Wb, Ws = base.W.numpy(), scaled.W.numpy()
    np.testing.assert_allclose(Ws[:, col_g] * 1e-3, Wb[:, col_g], rtol=1e-8, atol=1e-10 * np.abs(Wb[:, col_g]).max())
    np.testing.assert_allclose(Ws[:, col_l] * 1e-6, Wb[:, col_l], rtol=1e-8, atol=1e-10 * np.abs(Wb[:, col_l]).max())


def test_float32_scene_keeps_second_derivatives(dim, device):
    # weights are built in float64 and stored in float32: the quadratic stays ~exact
    ps, op, x = setup(dim, 0.1 if dim == 2 else 0.2, dtype="float32", device=device)
    u, _, hess = quadratic(x, dim)
    lap = sum(hess[k] for k in ("xx", "yy", "zz") if k in hess)
    err = np.abs(op.laplacian(field(ps, u)).numpy() - lap).max()
    assert err < 2e-3 * 6, err


def test_too_few_neighbours_named_with_a_radius_that_works(device):
    cloud = generate(Box([0.0] * 3, [1.0] * 3), 0.2, method="lattice", boundary=True)
    ps = ParticleSet.from_cloud(cloud, dtype="float64", device=device)
    with pytest.raises(TooFewNeighborsError) as err:
        OperatorGFDM(NeighborList(ps, 1.05 * 0.2), ("gradient", "laplacian"))
    e = err.value
    assert "moment matrix" in str(e) and "support radius of at least" in str(e) and e.particles.size > 0
    op = OperatorGFDM(NeighborList(ps, e.suggested_radius), ("gradient", "laplacian"))
    assert op.W.shape[0] > 0


def test_bad_options(device):
    ps, op, _ = setup(2, 0.1, device=device)
    with pytest.raises(InvalidInputError, match="order"):
        OperatorGFDM(op.neighbors, order=3)
    with pytest.raises(InvalidInputError, match="no second derivatives"):
        OperatorGFDM(op.neighbors, "laplacian", order=1)
    with pytest.raises(InvalidInputError, match="weight"):
        OperatorGFDM(op.neighbors, weight="gaussian")


@pytest.mark.parametrize("dim,dtype", [(2, "float64"), (3, "float32")])
def test_sliced_ell_layout_gives_the_csr_result(dim, dtype, device):
    from pntwrks_warp.operators.base import SlicedEll

    h = 1.0 / 40 if dim == 2 else 1.0 / 12
    ps, op, x = setup(dim, h, method="jittered", dtype=dtype, device=device)
    f = field(ps, np.sin(3 * x[:, 0]) * x[:, 1] ** 2 + x[:, 2])
    op.layout = "csr"
    csr = op.laplacian(f).numpy()
    ell = SlicedEll(op.neighbors.offsets, op.neighbors.indices)
    assert 1.0 <= ell.padding < 1.5 and ell.stored % 32 == 0 and ell.nnz == op.neighbors.nnz
    # every real entry lands once; the padding points at its own row
    cols = ell.cols.numpy()
    assert np.bincount(cols, minlength=ps.n).sum() == ell.stored
    # same terms in the same order: the layouts agree to the last bit
    np.testing.assert_array_equal(ell.apply(ell.values(op.W, op.columns[4]), f).numpy(), csr)
    op.layout = "sell"
    assert op.uses_sell()
    np.testing.assert_array_equal(op.laplacian(f).numpy(), csr)
    gx = op.apply(f, 1).numpy()  # a second column shares the layout
    g = op.gradient(f).numpy()  # gradient and Jacobian walk the same copy (Operator.rows)
    v = ps.internal_array(np.stack([np.cos(2 * x[:, 1]), x[:, 0] * x[:, 2], x[:, 1] ** 2], axis=1))
    J = op.jacobian(v).numpy()
    op.layout = "csr"
    np.testing.assert_array_equal(op.apply(f, 1).numpy(), gx)
    np.testing.assert_array_equal(op.gradient(f).numpy(), g)
    np.testing.assert_array_equal(op.jacobian(v).numpy(), J)
    assert np.abs(g).max() > 0 and np.abs(J[:, :, :dim]).max() > 0
    with pytest.raises(InvalidInputError, match="layout"):
        op.layout = "diagonal"


def test_sliced_ell_weights_follow_a_rebuild(device):
    """After the particles move and the lists are rebuilt, the SELL copy is made again."""
    ps, op, x = setup(2, 1.0 / 30, method="jittered", dtype="float64", device=device)
    op.layout = "sell"
    f = field(ps, x[:, 0] ** 2)
    assert np.abs(op.laplacian(f).numpy() - 2.0).max() < 1e-8  # exact for quadratics
    rng = np.random.default_rng(3)
    xs = ps.x.numpy()
    xs[:, :2] += 0.1 / 30 * (rng.random((ps.n, 2)) - 0.5)
    ps.x.assign(xs)
    op.neighbors.build()  # reorders the particles: stale weights would be wrong everywhere
    assert op.update()
    f = field(ps, ps.x.numpy()[:, 0] ** 2)
    after = op.laplacian(f).numpy()
    assert np.abs(after - 2.0).max() < 1e-8
    op.layout = "csr"
    np.testing.assert_array_equal(after, op.laplacian(f).numpy())
