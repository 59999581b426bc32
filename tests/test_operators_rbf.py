"""RBF-FD: polynomial reproduction up to the appended degree for every RBF, the interpolation
(Kronecker-delta) property, measured convergence, and clear errors for bad setups."""

import numpy as np
import pytest
import warp as wp

from pntwrks_warp.errors import InvalidInputError, TooFewNeighborsError
from pntwrks_warp.geometry import Box, generate
from pntwrks_warp.neighbors import NeighborList
from pntwrks_warp.operators.rbf import RBF_KINDS, OperatorRBF
from pntwrks_warp.particles import ParticleSet

FACTOR = {2: 2.5, 3: 2.2}


def setup(dim, h, method="scattered", dtype="float64", device="cpu", needs=("value", "gradient", "laplacian", "hessian"),
          **kw):
    cloud = generate(Box([0.0] * dim, [1.0] * dim), h, method=method, boundary=True, seed=3)
    ps = ParticleSet.from_cloud(cloud, dtype=dtype, device=device)
    op = OperatorRBF(NeighborList(ps, FACTOR[dim] * h), needs, **kw)
    return ps, op, ps.x.numpy().astype(np.float64)


def field(ps, v):
    return ps.internal_array(np.asarray(v, dtype=np.float64))  # values made from ps.x: internal order


@pytest.mark.parametrize("rbf", ["phs3", "phs5", "tps4", "gaussian", "mq", "imq"])
def test_reproduces_quadratics_and_interpolates(rbf, dim, device):
    # epsilon in units of 1/R: flatter smooth RBFs (smaller epsilon) are more accurate but worse
    # conditioned; at epsilon = 2 the saddle-point solve keeps ~1e-11 here.
    ps, op, x = setup(dim, 0.125 if dim == 2 else 0.25, device=device, rbf=rbf, epsilon=2.0)
    X, Y, Z = x[:, 0], x[:, 1], x[:, 2]
    u = 1 + X - 2 * Y + 3 * X**2 + X * Y - 0.5 * Y**2 + (Z - Z**2 + 2 * Y * Z if dim == 3 else 0)
    f = field(ps, u)
    np.testing.assert_allclose(op.Ws.numpy()[:, op.columns[0]], 1.0, atol=1e-10)  # Kronecker delta
    assert np.abs(op.W.numpy()[:, op.columns[0]]).max() < 1e-10
    np.testing.assert_allclose(op.value(f).numpy(), u, rtol=0, atol=1e-12)
    lap = 6 - 1 + (-2 if dim == 3 else 0)
    tol = 1e-10 * 10
    np.testing.assert_allclose(op.laplacian(f).numpy(), lap, rtol=0, atol=tol)
    gy = -2 + X - Y + (2 * Z if dim == 3 else 0)
    np.testing.assert_allclose(op.gradient(f).numpy()[:, 1], gy, rtol=0, atol=tol)
    np.testing.assert_allclose(op.hessian(f)["xy"].numpy(), 1.0, rtol=0, atol=tol)


def test_degree_one_reproduces_linears_only(device):
    ps, op, x = setup(2, 0.1, device=device, rbf="phs3", degree=1, needs=("gradient",))
    g = op.gradient(field(ps, 2.0 + 3.0 * x[:, 0] - x[:, 1])).numpy()
    np.testing.assert_allclose(g[:, :2], np.broadcast_to([3.0, -1.0], (ps.n, 2)), atol=1e-10)
    g2 = op.gradient(field(ps, x[:, 0] ** 2)).numpy()[:, 0]
    assert np.abs(g2 - 2 * x[:, 0]).max() > 1e-6  # not exact beyond its degree


@pytest.mark.parametrize("method", ["jittered", "scattered"])
def test_gradient_converges_at_second_order(method):
    # Expected order 2 with the degree-2 polynomial; the interior max norm on jittered points is
    # noisy (measured 1.75 and 1.97 for two seeds; scattered 2.04).
    hs = np.array([0.04, 0.02, 0.01])
    errs = []
    for h in hs:
        ps, op, x = setup(2, h, method, needs=("gradient",))
        g = op.gradient(field(ps, np.sin(2 * x[:, 0]) * np.cos(x[:, 1]))).numpy()[:, 0]
        inner = np.all((x[:, :2] > 0.2) & (x[:, :2] < 0.8), axis=1)
        errs.append(np.abs(g - 2 * np.cos(2 * x[:, 0]) * np.cos(x[:, 1]))[inner].max())
    assert np.polyfit(np.log(hs), np.log(errs), 1)[0] > (1.8 if method == "scattered" else 1.6), errs


def test_float32_scene(device):
    ps, op, x = setup(2, 0.1, dtype="float32", device=device)
    u = 3 * x[:, 0] ** 2 + x[:, 0] * x[:, 1]
    assert np.abs(op.laplacian(field(ps, u)).numpy() - 6.0).max() < 1e-2


def test_duplicate_points_are_named(device):
    cloud = generate(Box([0.0, 0.0], [1.0, 1.0]), 0.1, method="lattice", boundary=True)
    pts = np.concatenate([cloud.points, cloud.points[:3]])
    ps = ParticleSet.from_numpy(pts, dtype="float64", device=device)
    with pytest.raises(TooFewNeighborsError, match="saddle-point system"):
        OperatorRBF(NeighborList(ps, 0.25), "gradient")


def test_bad_options(device):
    ps, op, _ = setup(2, 0.2, device=device, needs="gradient")
    nl = op.neighbors
    with pytest.raises(InvalidInputError, match="rbf must be one of"):
        OperatorRBF(nl, rbf="wendland")
    with pytest.raises(InvalidInputError, match="degree >= 2"):
        OperatorRBF(nl, rbf="phs5", degree=1)
    with pytest.raises(InvalidInputError, match="singular Laplacian"):
        OperatorRBF(nl, "laplacian", rbf="tps")
    assert set(RBF_KINDS) >= {"phs3", "tps", "gaussian", "mq", "imq"}
