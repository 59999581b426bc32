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


def _seam_errors(method, n, periodic=True, device="cpu"):
    """Max errors at the seam (within 3 h of a periodic face) of the x-derivative and the
    Laplacian of u = sin(2 pi x) cos(2 pi y), relative to the exact ones' amplitudes (2 pi and
    8 pi^2), on the jittered periodic lattice of the test above."""
    h = 1.0 / n
    g = (np.arange(n) + 0.5) * h
    x = np.stack(np.meshgrid(g, g, indexing="ij"), -1).reshape(-1, 2)
    x = (x + np.random.default_rng(0).uniform(-0.2, 0.2, x.shape) * h) % 1.0
    ps = ParticleSet.from_numpy(x, domain=Domain((0.0, 0.0), (1.0, 1.0), (periodic,) * 2), spacing=h,
                                dtype="float64", device=device)
    op = METHODS[method](NeighborList(ps, (3.0 if method in ("sph", "mls") else 2.5) * h))
    y = ps.x.numpy()
    u = np.sin(2 * np.pi * y[:, 0]) * np.cos(2 * np.pi * y[:, 1])
    gx = 2 * np.pi * np.cos(2 * np.pi * y[:, 0]) * np.cos(2 * np.pi * y[:, 1])
    f = ps.internal_array(u)  # from ps.x: the internal order
    seam = np.any((y[:, :2] < 3 * h) | (y[:, :2] > 1 - 3 * h), axis=1)
    eg = np.abs(op.gradient(f).numpy()[:, 0] - gx)[seam].max() / (2 * np.pi)
    el = np.abs(op.laplacian(f).numpy() + 8 * np.pi**2 * u)[seam].max() / (8 * np.pi**2)
    return eg, el


# (gradient, Laplacian) seam bounds at n = 40, relative to the exact amplitudes: 1.5x the measured
# max errors (gfdm 1.27e-2 / 1.31e-2, mls 5.7e-3 / 8.4e-2, rbf 3.6e-3 / 4.4e-2, sph 1.94e-2 / -);
# without the minimum image the seam errors are 2.48e-2 / 0.23, 2.0e-2 / 0.27, 1.14e-2 / 0.17,
# 3.0e-2 / 2.9, so each bound fails there. The SPH Laplacian gets none: on jittered points it is
# not consistent (its error grows under refinement, 0.37 / 0.69 / 1.6 at n = 20 / 40 / 80, in the
# interior too; with volumes spacing^2 1.05 at n = 40).
SEAM_BOUNDS = {"gfdm": (0.019, 0.02), "mls": (0.0085, 0.125), "rbf": (0.0055, 0.065), "sph": (0.029, None)}


@pytest.mark.parametrize("method", list(METHODS))
def test_seam_error_against_the_exact_derivative(method, device):
    """Reference: the exact derivatives of the periodic u = sin(2 pi x) cos(2 pi y). Absolute
    bounds at n = 40 (SEAM_BOUNDS), and for the consistent methods the seam error must fall
    from n = 40 to n = 80 at about their order: the gradient by >= 2.8x (second order; measured
    3.2-4.2x), the Laplacian by >= 1.8x (first order on irregular points; measured 2.0-2.2x)."""
    eg, el = _seam_errors(method, 40, device=device)
    bg, bl = SEAM_BOUNDS[method]
    assert eg < bg, (eg, bg)
    if bl is None:
        return
    assert el < bl, (el, bl)
    eg2, el2 = _seam_errors(method, 80, device=device)
    assert eg / eg2 > 2.8 and el / el2 > 1.8, (eg / eg2, el / el2)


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
