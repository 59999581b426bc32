"""Build once, apply many: after some particles move (within the neighbour skin) only the
stencils that involve a moved particle are rebuilt, and the result equals a full rebuild."""

import numpy as np
import pytest
import warp as wp

from pntwrks_warp.geometry import Box, generate
from pntwrks_warp.neighbors import NeighborList
from pntwrks_warp.operators import OperatorGFDM, OperatorRBF, OperatorSPH
from pntwrks_warp.particles import ParticleSet

METHODS = {
    "sph": lambda nl: OperatorSPH(nl, ("value", "gradient", "laplacian")),
    "gfdm": lambda nl: OperatorGFDM(nl, ("gradient", "laplacian", "hessian")),
    "rbf": lambda nl: OperatorRBF(nl, ("gradient", "laplacian")),
}


@pytest.mark.parametrize("dtype", ["float64", "float32"])
@pytest.mark.parametrize("method", list(METHODS))
def test_moved_stencils_only(method, dtype, dim, device):
    h = 0.1 if dim == 2 else 0.2
    cloud = generate(Box([0.0] * dim, [1.0] * dim), h, method="jittered", boundary=True, seed=5)
    ps = ParticleSet.from_cloud(cloud, dtype=dtype, device=device)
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
    # float32: the rebuilt rows are narrowed alone, into the kept float32 weights
    assert (op._W64 is None) == (dtype == "float32" or op.uses_sell()) and op.W.dtype == fresh.W.dtype == ps.dtype
    np.testing.assert_allclose(op.W.numpy(), fresh.W.numpy(), rtol=0, atol=1e-12 * np.abs(fresh.W.numpy()).max())
    np.testing.assert_allclose(op.Ws.numpy(), fresh.Ws.numpy(), rtol=0, atol=1e-12 * np.abs(fresh.Ws.numpy()).max())


def test_float32_operator_keeps_float64_weights_only_when_asked(device):
    """A float32 scene's operator holds float32 weights; weights64() computes the float64 ones
    once (the float32 ones are those narrowed) and later partial rebuilds keep both up to date."""
    h = 0.1
    cloud = generate(Box([0.0, 0.0], [1.0, 1.0]), h, method="jittered", boundary=True, seed=5)
    ps = ParticleSet.from_cloud(cloud, dtype="float32", device=device)
    nl = NeighborList(ps, 2.5 * h, skin=0.5 * h)
    op = OperatorGFDM(nl, ("gradient", "laplacian"))
    assert op._W64 is None and op.keep_float64 is False
    W32 = op.W.numpy()
    W64, Ws64 = op.weights64()
    assert W64.numpy().dtype == Ws64.numpy().dtype == np.float64 and op.keep_float64
    np.testing.assert_array_equal(W64.numpy().astype(np.float32), W32)
    np.testing.assert_array_equal(Ws64.numpy().astype(np.float32), op.Ws.numpy())
    x = ps.x.numpy()
    x[[3, 17], 1] += 0.1 * h
    ps.x.assign(x)
    assert not nl.update() and op.update() and op.rows_rebuilt < ps.n
    fresh = OperatorGFDM(nl, ("gradient", "laplacian"))
    F64, _ = fresh.weights64()
    np.testing.assert_array_equal(op.weights64()[0].numpy(), F64.numpy())
    np.testing.assert_array_equal(op.W.numpy(), fresh.W.numpy())


def test_list_rebuild_means_full_rebuild(device):
    cloud = generate(Box([0.0, 0.0], [1.0, 1.0]), 0.1, method="jittered", boundary=True, seed=5)
    ps = ParticleSet.from_cloud(cloud, dtype="float64", device=device)
    nl = NeighborList(ps, 0.25, skin=0.02)
    op = OperatorGFDM(nl)
    ps.x.assign(ps.x.numpy() * 1.05)  # beyond the skin
    assert nl.update()
    assert op.update() and op.rows_rebuilt == ps.n


def test_float32_operator_memory(device):
    """The float32 weights are all a float32 operator keeps (4 B per weight, no float64 copy)."""
    cloud = generate(Box([0.0, 0.0], [1.0, 1.0]), 0.1, method="jittered", boundary=True, seed=5)
    sizes = {}
    for dtype in ("float32", "float64"):
        ps = ParticleSet.from_cloud(cloud, dtype=dtype, device=device)
        op = OperatorGFDM(NeighborList(ps, 0.25), ("gradient", "laplacian"))
        op.layout = "csr"
        ncomp = len(op.components)
        weights = (op.neighbors.nnz + ps.n) * ncomp
        sizes[dtype] = op.nbytes - op._x_built.capacity
        assert sizes[dtype] == weights * (4 if dtype == "float32" else 8)
    op.weights64()  # a float64 scene's weights are already float64: nothing more kept
    assert op.nbytes - op._x_built.capacity == sizes["float64"]


@pytest.mark.parametrize("layout", ["csr", "sell"])
def test_column_views_do_not_keep_old_weights_alive(layout, device):
    """apply, gradient and jacobian read contiguous column views (which hold their array); a
    rebuild or a layout change must drop them with the weights, or the old weights stay in memory."""
    import gc
    import weakref

    from pntwrks_warp.kernels import stencil as KS

    cloud = generate(Box([0.0, 0.0], [1.0, 1.0]), 0.1, method="jittered", boundary=True, seed=5)
    ps = ParticleSet.from_cloud(cloud, dtype="float32", device=device)
    op = OperatorGFDM(NeighborList(ps, 0.25), ("gradient", "laplacian"))
    op.layout = layout
    f = ps.internal_array(ps.x.numpy()[:, 0].copy())
    v = ps.internal_array(ps.x.numpy())
    for step in ("build", "layout"):
        lap, grad, jac = op.laplacian(f).numpy(), op.gradient(f).numpy(), op.jacobian(v).numpy()
        # a rebuild replaces every weight array; a layout change the CSR or SELL weights (Ws stays)
        kept = (op._W, op.Ws, op._sell_w) if step == "build" else (op._W, op._sell_w)
        old = [weakref.ref(a) for a in kept if a is not None]
        del kept
        if step == "build":
            op.build()
        else:
            op.layout = "sell" if layout == "csr" else "csr"
        gc.collect()
        assert all(r() is None for r in old), f"old weights kept alive after a {step}"
        # and the views made afterwards read the new weights
        assert np.array_equal(op.laplacian(f).numpy(), lap) and np.array_equal(op.apply(f, KS.LAPLACIAN).numpy(), lap)
        assert np.array_equal(op.gradient(f).numpy(), grad) and np.array_equal(op.jacobian(v).numpy(), jac)


@pytest.mark.parametrize("dtype", ["float32", "float64"])
@pytest.mark.parametrize("method", list(METHODS))
def test_weights_live_in_the_layout_they_are_read_from(method, dtype, device):
    """An operator with the SELL-32 layout keeps only the SELL copy (no CSR weights): its
    applies (values too), a partial rebuild into the copy and the CSR view made from it agree with
    a CSR operator to the bit; switching the layout converts the one copy."""
    from pntwrks_warp.kernels import stencil as KS

    h = 0.1
    cloud = generate(Box([0.0, 0.0], [1.0, 1.0]), h, method="jittered", boundary=True, seed=5)
    ps = ParticleSet.from_cloud(cloud, dtype=dtype, device=device)
    nl = NeighborList(ps, 2.5 * h, skin=0.5 * h)
    csr = METHODS[method](nl)
    csr.layout = "csr"
    sell = METHODS[method](nl)
    sell.layout = "sell"
    assert sell._W is None and sell._W64 is None and sell._sell_w is not None and csr._sell_w is None
    ncomp, size = len(sell.components), 4 if dtype == "float32" else 8
    stored = sell._sell.stored
    assert sell.nbytes == ((stored * ncomp + ps.n * ncomp) * size + (stored + sell._sell.slice_ptr.shape[0]) * 4
                           + ps.n * 3 * size)
    f = ps.internal_array(np.sin(3 * ps.x.numpy()[:, 0]))

    def same():
        np.testing.assert_array_equal(sell.W.numpy(), csr.W.numpy())  # CSR made from the SELL copy
        for c in sell.components:
            np.testing.assert_array_equal(sell.apply(f, c).numpy(), csr.apply(f, c).numpy(), err_msg=str(c))
        np.testing.assert_array_equal(sell.gradient(f).numpy(), csr.gradient(f).numpy())

    same()
    x = ps.x.numpy()
    x[[3, 17], 0] += 0.1 * h
    ps.x.assign(x)
    assert not nl.update() and sell.update() and csr.update() and 0 < sell.rows_rebuilt < ps.n
    assert sell._W is None  # rebuilt rows narrowed into the SELL copy
    same()
    sell.layout = "csr"
    assert sell._W is not None and sell._sell_w is None
    same()
    if KS.VALUE in sell.components:
        assert np.abs(sell.apply(f, KS.VALUE).numpy()).max() > 0
