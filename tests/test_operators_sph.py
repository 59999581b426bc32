"""Normalised SPH operators: exactness where theory makes them exact, measured orders, and the
known failure of the Laplacian forms on irregular points, stated rather than hidden."""

import numpy as np
import pytest
import warp as wp

from pntwrks_warp.errors import InvalidInputError
from pntwrks_warp.geometry import Box, generate
from pntwrks_warp.neighbors import NeighborList
from pntwrks_warp.operators.sph import SPH_KERNELS, OperatorSPH
from pntwrks_warp.particles import ParticleSet


def setup(dim, h, method="jittered", dtype="float64", device="cpu", shape=None, factor=3.0, **kw):
    shape = shape or Box([0.0] * dim, [1.0] * dim)
    cloud = generate(shape, h, method=method, boundary=method != "lattice", seed=1)
    ps = ParticleSet.from_cloud(cloud, dtype=dtype, device=device)
    op = OperatorSPH(NeighborList(ps, factor * h), needs=("value", "gradient", "laplacian"), **kw)
    return ps, op, ps.x.numpy().astype(np.float64)


def field(ps, values):
    return ps.internal_array(np.asarray(values, dtype=np.float64))  # values made from ps.x: internal order


@pytest.mark.parametrize("kernel", list(SPH_KERNELS))
@pytest.mark.parametrize("method", ["jittered", "scattered"])
def test_renormalized_gradient_exact_for_linear_fields(kernel, method, dim, device):
    ps, op, x = setup(dim, 0.1 if dim == 2 else 0.2, method, device=device, kernel=kernel)
    a = np.array([0.7, -1.3, 2.1])[:dim]
    g = op.gradient(field(ps, 0.4 + x[:, :dim] @ a)).numpy()[:, :dim]
    np.testing.assert_allclose(g, np.broadcast_to(a, g.shape), rtol=0, atol=1e-10 * np.abs(a).max())
    # every particle, boundary ones included
    assert len(ps.select("boundary")) > 0


@pytest.mark.parametrize("gradient", ["renormalized", "difference", "zero_order"])
def test_constants_partition_of_unity_and_zero_derivatives(gradient, dim, device):
    ps, op, x = setup(dim, 0.1 if dim == 2 else 0.2, "scattered", device=device, gradient=gradient)
    one = field(ps, np.ones(ps.n))
    np.testing.assert_allclose(op.value(one).numpy(), 1.0, atol=1e-13)  # Shepard: sum_j N_ij = 1
    assert np.abs(op.gradient(one).numpy()).max() < 1e-12
    assert np.abs(op.laplacian(one).numpy()).max() < 1e-10


def errors_on_lattice(dim, hs, kernel="wendland"):
    out = []
    for h in hs:
        ps, op, x = setup(dim, h, "lattice", kernel=kernel)
        f = np.sin(2 * x[:, 0]) * np.cos(x[:, 1])
        fw = field(ps, f)
        inner = np.all((x[:, :dim] > 3.5 * h) & (x[:, :dim] < 1 - 3.5 * h), axis=1)
        gex = np.stack([2 * np.cos(2 * x[:, 0]) * np.cos(x[:, 1]), -np.sin(2 * x[:, 0]) * np.sin(x[:, 1])], 1)
        g = op.gradient(fw).numpy()[:, :2]
        out.append((np.abs(op.value(fw).numpy() - f)[inner].max(), np.abs(g - gex)[inner].max(),
                    np.abs(op.laplacian(fw).numpy() + 5 * f)[inner].max()))
    return np.array(out)


def slopes(err, hs):
    return np.diff(np.log(err)) / np.diff(np.log(hs))


def test_second_order_on_lattice_interior_2d():
    hs = np.array([0.04, 0.02, 0.01])
    e = errors_on_lattice(2, hs)
    assert np.all(slopes(e[:, 0], hs) > 1.8), e  # Shepard value
    assert np.all(slopes(e[:, 1], hs) > 1.8), e  # renormalized gradient
    # Brookshaw's Laplacian on a lattice stalls at the kernel's quadrature error (about 0.3 % of
    # |lap f| = 5 |f| at R = 3h in 2D): bounded, not convergent at fixed R/h.
    assert e[:, 2].max() < 0.025


@pytest.mark.slow
def test_second_order_on_lattice_interior_3d():
    hs = np.array([0.1, 0.05, 0.025])
    e = errors_on_lattice(3, hs)
    assert np.all(slopes(e[:, 1], hs) > 1.4), e
    assert np.all(slopes(e[:, 2], hs) > 1.5), e


def test_laplacian_inconsistent_on_irregular_points():
    # Known limitation (e.g. Fatehi & Manzari 2011): on jittered points the SPH Laplacian error
    # grows as the points are refined at fixed R/h. The test documents it; use GFDM/MLS there.
    errs = []
    for h in (0.04, 0.02):
        ps, op, x = setup(2, h, "jittered")
        f = np.sin(2 * x[:, 0]) * np.cos(x[:, 1])
        inner = np.all((x[:, :2] > 3.5 * h) & (x[:, :2] < 1 - 3.5 * h), axis=1)
        errs.append(np.abs(op.laplacian(field(ps, f)).numpy() + 5 * f)[inner].max())
    assert errs[1] > errs[0] > 1.0


def test_divergence_and_curl_of_linear_field(dim, device):
    ps, op, x = setup(dim, 0.1 if dim == 2 else 0.2, "scattered", device=device)
    A = np.array([[1.0, 2.0, -1.0], [0.5, -3.0, 2.0], [4.0, 1.0, 0.25]])
    if dim == 2:
        A[2, :] = 0.0
        A[:, 2] = 0.0
    v = ps.internal_array(x @ A.T)
    np.testing.assert_allclose(op.divergence(v).numpy(), np.trace(A[:dim, :dim]), atol=1e-10)
    curl = np.array([A[2, 1] - A[1, 2], A[0, 2] - A[2, 0], A[1, 0] - A[0, 1]])
    np.testing.assert_allclose(op.curl(v).numpy(), np.broadcast_to(curl, (ps.n, 3)), atol=1e-10)


def test_float32_scene_matches_float64(device):
    e = {}
    for dtype in ("float32", "float64"):
        ps, op, x = setup(2, 0.02, "jittered", dtype=dtype, device=device)
        f = np.sin(2 * x[:, 0]) * np.cos(x[:, 1])
        e[dtype] = (ps.to_original(op.gradient(field(ps, f))), ps.positions())
    np.testing.assert_allclose(e["float32"][0], e["float64"][0], atol=5e-4)


def test_needs_and_options_checked(device):
    ps, op, _ = setup(2, 0.1, device=device)
    only_grad = OperatorSPH(op.neighbors, needs="gradient")
    with pytest.raises(InvalidInputError, match="built for gradient"):
        only_grad.laplacian(field(ps, np.zeros(ps.n)))
    with pytest.raises(InvalidInputError, match="does not provide 'hessian'"):
        OperatorSPH(op.neighbors, needs="hessian")
    with pytest.raises(InvalidInputError, match="kernel must be one of"):
        OperatorSPH(op.neighbors, kernel="quintic")
    assert only_grad.W.shape == (op.neighbors.nnz, 2)  # nothing built that was not asked for


def test_update_rebuilds_only_after_a_move(device):
    ps, op, _ = setup(2, 0.1, device=device)
    assert not op.update() and op.n_builds == 1
    ps.x.assign(ps.x.numpy() * 1.001)
    assert op.update() and op.n_builds == 2


@pytest.mark.parametrize("method", ["jittered", "scattered"])
def test_renormalized_gradient_first_order_on_irregular_points(method):
    # Expected order 1: exact for linear fields, so the error is the uncancelled quadratic term,
    # O(h) on irregular points (measured 0.90 jittered, 0.72 scattered over h = 0.04..0.01,
    # still approaching 1); on lattices symmetry cancels it (second order, tested above).
    hs = np.array([0.04, 0.02, 0.01])
    errs = []
    for h in hs:
        ps, op, x = setup(2, h, method)
        g = op.gradient(field(ps, np.sin(2 * x[:, 0]) * np.cos(x[:, 1]))).numpy()[:, 0]
        inner = np.all((x[:, :2] > 0.2) & (x[:, :2] < 0.8), axis=1)
        errs.append(np.abs(g - 2 * np.cos(2 * x[:, 0]) * np.cos(x[:, 1]))[inner].max())
    assert slopes(np.array(errs), hs).min() > 0.5 and np.polyfit(np.log(hs), np.log(errs), 1)[0] > 0.6, errs
