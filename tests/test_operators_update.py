"""Build once, apply many: after some particles move (within the neighbour skin) only the
stencils that involve a moved particle are rebuilt, and the result equals a full rebuild."""

import numpy as np
import pytest

from pntwrks_warp.geometry import Box, generate
from pntwrks_warp.neighbors import NeighborList
from pntwrks_warp.operators import OperatorGFDM, OperatorRBF, OperatorSPH
from pntwrks_warp.particles import ParticleSet

METHODS = {
    "sph": lambda nl: OperatorSPH(nl, ("value", "gradient", "laplacian")),
    "gfdm": lambda nl: OperatorGFDM(nl, ("gradient", "laplacian", "hessian")),
    "rbf": lambda nl: OperatorRBF(nl, ("gradient", "laplacian")),
}


@pytest.mark.parametrize("method", list(METHODS))
def test_moved_stencils_only(method, dim, device):
    h = 0.1 if dim == 2 else 0.2
    cloud = generate(Box([0.0] * dim, [1.0] * dim), h, method="jittered", boundary=True, seed=5)
    ps = ParticleSet.from_cloud(cloud, dtype="float64", device=device)
    nl = NeighborList(ps, 2.5 * h, skin=0.5 * h)
    op = METHODS[method](nl)
    assert not op.update()  # nothing moved: nothing rebuilt
    x = ps.x.numpy()
    moved = np.array([3, 17])
    x[moved, 0] += 0.1 * h  # well within skin/2: the lists stay
    ps.x.assign(x)
    assert not nl.update()
    assert op.update()
    off = nl.offsets.numpy()
    idx = nl.indices.numpy()
    involved = {int(i) for i in moved}
    for i in range(ps.n):
        if set(idx[off[i]:off[i + 1]].tolist()) & set(moved.tolist()):
            involved.add(i)
    assert op.rows_rebuilt == len(involved) < ps.n
    fresh = METHODS[method](nl)
    np.testing.assert_allclose(op.W.numpy(), fresh.W.numpy(), rtol=0, atol=1e-12 * np.abs(fresh.W.numpy()).max())
    np.testing.assert_allclose(op.Ws.numpy(), fresh.Ws.numpy(), rtol=0, atol=1e-12 * np.abs(fresh.Ws.numpy()).max())


def test_list_rebuild_means_full_rebuild(device):
    cloud = generate(Box([0.0, 0.0], [1.0, 1.0]), 0.1, method="jittered", boundary=True, seed=5)
    ps = ParticleSet.from_cloud(cloud, dtype="float64", device=device)
    nl = NeighborList(ps, 0.25, skin=0.02)
    op = OperatorGFDM(nl)
    ps.x.assign(ps.x.numpy() * 1.05)  # beyond the skin
    assert nl.update()
    assert op.update() and op.rows_rebuilt == ps.n
