"""Interpolation to points that are not particles: exact for polynomials of the fit order,
convergent for smooth fields, named failures where a query point has too few particles."""

import numpy as np
import pytest
import warp as wp

from pntwrks_warp.errors import InvalidInputError, TooFewNeighborsError
from pntwrks_warp.geometry import Box, generate
from pntwrks_warp.neighbors import NeighborList
from pntwrks_warp.operators.interpolate import Interpolator
from pntwrks_warp.particles import ParticleSet


def setup(dim, h, dtype="float64", device="cpu"):
    cloud = generate(Box([0.0] * dim, [1.0] * dim), h, method="scattered", boundary=True, seed=4)
    ps = ParticleSet.from_cloud(cloud, dtype=dtype, device=device)
    return ps, NeighborList(ps, (3.0 if dim == 2 else 2.6) * h)


def poly(y, degree):
    v = 1.0 + 0.5 * y[:, 0] - 2.0 * y[:, 1]
    if degree == 2:
        v = v + 3.0 * y[:, 0] ** 2 + y[:, 0] * y[:, 1] - y[:, 1] ** 2
    return v


@pytest.mark.parametrize("order", [1, 2])
def test_exact_for_polynomials_of_its_order(order, dim, device):
    ps, nl = setup(dim, 0.05 if dim == 2 else 0.125, device=device)
    q = np.random.default_rng(5).random((400, dim))  # corners and edges included
    it = Interpolator(nl, q, order=order)
    f = ps.internal_array(poly(ps.x.numpy(), order))
    np.testing.assert_allclose(it(f), poly(q, order), rtol=0, atol=1e-11)


def test_shepard_reproduces_constants(device):
    ps, nl = setup(2, 0.05, device=device)
    it = Interpolator(nl, np.random.default_rng(6).random((100, 2)), order=0)
    np.testing.assert_allclose(it(np.ones(ps.n)), 1.0, atol=1e-14)


def test_quadratic_fit_converges_at_third_order():
    q = np.random.default_rng(7).uniform(0.1, 0.9, (300, 2))
    errs = []
    hs = np.array([0.04, 0.02, 0.01])
    for h in hs:
        ps, nl = setup(2, h)
        x = ps.x.numpy()
        it = Interpolator(nl, q, order=2)
        v = it(ps.internal_array(np.sin(3 * x[:, 0]) * np.cos(2 * x[:, 1])))
        errs.append(np.abs(v - np.sin(3 * q[:, 0]) * np.cos(2 * q[:, 1])).max())
    assert np.polyfit(np.log(hs), np.log(errs), 1)[0] > 2.7, errs


def test_float32_fields(device):
    ps, nl = setup(2, 0.05, dtype="float32", device=device)
    q = np.random.default_rng(8).random((50, 2))
    it = Interpolator(nl, q, order=2)
    v = it(ps.internal_array(poly(ps.x.numpy().astype(np.float64), 2)))
    np.testing.assert_allclose(v, poly(q, 2), atol=1e-5)


def test_far_query_point_is_named(device):
    ps, nl = setup(2, 0.05, device=device)
    with pytest.raises(TooFewNeighborsError, match="query indices: 1"):
        Interpolator(nl, np.array([[0.5, 0.5], [3.0, 3.0]]), order=1)
    with pytest.raises(InvalidInputError, match="order"):
        Interpolator(nl, np.zeros((1, 2)), order=3)
