"""Operators on periodic axes use the minimum image: a periodic field's derivatives are as
accurate at the seam as in the middle of the box."""

import numpy as np
import pytest
import warp as wp

from pntwrks_warp.neighbors import NeighborList
from pntwrks_warp.operators import OperatorGFDM, OperatorMLS, OperatorRBF, OperatorSPH
from pntwrks_warp.operators.interpolate import Interpolator
from pntwrks_warp.particles import Domain, ParticleSet

METHODS = {
    "sph": lambda nl: OperatorSPH(nl, ("gradient", "laplacian")),
    "gfdm": lambda nl: OperatorGFDM(nl, ("gradient", "laplacian")),
    "mls": lambda nl: OperatorMLS(nl, ("gradient", "laplacian")),
    "rbf": lambda nl: OperatorRBF(nl, ("gradient", "laplacian")),
}


@pytest.mark.parametrize("method", list(METHODS))
def test_seam_as_accurate_as_interior(method, device):
    n = 40
    h = 1.0 / n
    g = (np.arange(n) + 0.5) * h
    x = np.stack(np.meshgrid(g, g, indexing="ij"), -1).reshape(-1, 2)
    x = x + np.random.default_rng(0).uniform(-0.2, 0.2, x.shape) * h
    x %= 1.0
    ps = ParticleSet.from_numpy(x, domain=Domain((0.0, 0.0), (1.0, 1.0), (True, True)), spacing=h,
                                dtype="float64", device=device)
    op = METHODS[method](NeighborList(ps, (3.0 if method in ("sph", "mls") else 2.5) * h))
    y = ps.x.numpy()
    u = np.sin(2 * np.pi * y[:, 0]) * np.cos(2 * np.pi * y[:, 1])
    gx = 2 * np.pi * np.cos(2 * np.pi * y[:, 0]) * np.cos(2 * np.pi * y[:, 1])
    f = ps.internal_array(u)  # from ps.x: internal order
    seam = np.any((y[:, :2] < 3 * h) | (y[:, :2] > 1 - 3 * h), axis=1)
    # Measured seam/interior max-error ratios: 0.9-1.25 with the minimum image; without it the
    # one-sided seam stencils give Laplacian ratios of 2.9-16 (checked by zeroing the period).
    for err in (np.abs(op.gradient(f).numpy()[:, 0] - gx), np.abs(op.laplacian(f).numpy() + 8 * np.pi**2 * u)):
        assert err[seam].max() < 1.6 * err[~seam].max(), (err[seam].max(), err[~seam].max())


def test_interpolation_across_the_seam(device):
    n = 40
    g = (np.arange(n) + 0.5) / n
    x = np.stack(np.meshgrid(g, g, indexing="ij"), -1).reshape(-1, 2)
    ps = ParticleSet.from_numpy(x, domain=Domain((0.0, 0.0), (1.0, 1.0), (True, True)), spacing=1 / n,
                                dtype="float64", device=device)
    nl = NeighborList(ps, 3.0 / n)
    q = np.array([[0.001, 0.5], [0.999, 0.002]])
    it = Interpolator(nl, q, order=2)
    y = ps.x.numpy()
    f = np.cos(2 * np.pi * y[:, 0]) + np.sin(2 * np.pi * y[:, 1])
    np.testing.assert_allclose(it(ps.internal_array(f)),
                               np.cos(2 * np.pi * q[:, 0]) + np.sin(2 * np.pi * q[:, 1]), atol=2e-3)
