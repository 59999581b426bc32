"""Shift and scale invariance of every operator method: translating the points changes no weight;
scaling lengths by s scales gradient weights by 1/s and second-derivative weights by 1/s^2."""

import numpy as np
import pytest

from pntwrks_warp.geometry import Box, generate
from pntwrks_warp.neighbors import NeighborList
from pntwrks_warp.operators import OperatorGFDM, OperatorMLS, OperatorRBF, OperatorSPH
from pntwrks_warp.operators.base import KINDS
from pntwrks_warp.particles import ParticleSet

METHODS = {
    "sph": lambda nl: OperatorSPH(nl, ("gradient", "laplacian")),
    "gfdm": lambda nl: OperatorGFDM(nl, ("gradient", "laplacian")),
    "mls": lambda nl: OperatorMLS(nl, ("gradient", "laplacian")),
    "rbf": lambda nl: OperatorRBF(nl, ("gradient", "laplacian")),
}


def build(method, dim, shift=0.0, scale=1.0, device="cpu"):
    h = 0.1 if dim == 2 else 0.2
    cloud = generate(Box([0.0] * dim, [1.0] * dim), h, method="scattered", boundary=True, seed=6)
    ps = ParticleSet.from_numpy(cloud.points * scale + shift, spacing=h * scale, dtype="float64", device=device)
    # reorder=False keeps the CSR layout identical across the three builds
    return METHODS[method](NeighborList(ps, 2.6 * h * scale, reorder=False))


@pytest.mark.parametrize("method", list(METHODS))
def test_shift_and_scale(method, dim, device):
    base = build(method, dim, device=device)
    moved = build(method, dim, shift=np.array([123.0, -47.0, 5.0][:dim]), device=device)
    small = build(method, dim, scale=1e-3, device=device)
    Wb = base.W.numpy()
    tol = 1e-7 * np.abs(Wb).max()  # translating by ~100 costs ~1e-14 relative in the offsets
    np.testing.assert_allclose(moved.W.numpy(), Wb, rtol=0, atol=tol)
    for kind, power in (("gradient", 1), ("laplacian", 2)):
        for comp in KINDS[kind][dim]:
            c = base.columns[comp]
            np.testing.assert_allclose(small.W.numpy()[:, c] * 1e-3**power, Wb[:, c], rtol=0,
                                       atol=1e-9 * np.abs(Wb[:, c]).max())
