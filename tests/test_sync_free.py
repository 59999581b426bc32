"""Sync-free moving-particle steps (``step(dt, sync=False)``, ``Advection.capture``): the same
positions and lists as host-synchronised steps, errors deferred to ``check()`` but never lost
(the NaN case is in test_motion.py)."""

import numpy as np
import pytest
import warp as wp

from pntwrks_warp.errors import InvalidInputError, NeighborOverflowError
from pntwrks_warp.kernels.advect import deformation_3d, single_vortex
from pntwrks_warp.motion import Advection
from pntwrks_warp.neighbors import NeighborList
from pntwrks_warp.particles import Domain, ParticleSet


def moving(mode, device, dim=2, n=1500, steps=30, periodic=False):
    rng = np.random.default_rng(4)
    dom = Domain((0.0,) * dim, (1.0,) * dim, (periodic,) * dim)
    ps = ParticleSet.from_numpy(rng.random((n, dim)), domain=dom, dtype="float64", device=device)
    R = 2.4 * n ** (-1.0 / dim)
    nl = NeighborList(ps, R, skin=0.3 * R)
    adv = Advection(ps, single_vortex(2.0) if dim == 2 else deformation_3d(2.0), scheme="ab2", neighbors=nl)
    dt = 0.03 * R  # |v| <= 1 (2D), 2 (3D): a rebuild every few steps
    if mode == "sync":
        for _ in range(steps):
            adv.step(dt)
    elif mode == "deferred":
        for k in range(steps):
            assert adv.step(dt, sync=False) is None
            if k % 7 == 3:
                adv.check()
        adv.check()
    else:  # one ordinary step, then the recorded one replayed (directly on the CPU)
        adv.step(dt, sync=False)
        graph = adv.capture(dt)  # dt unchanged: records without another step
        assert adv.steps == 1
        # on CUDA the step must really be recorded (needs conditional graph nodes, CUDA >= 12.4)
        assert (graph.graph is not None) == ps.device.is_cuda, graph.error
        graph.run(steps - 1)
        assert (graph.graph is not None) == ps.device.is_cuda, graph.error  # and it instantiated
        adv.check()
    off, idx = nl.to_numpy()
    return ps, nl, adv, off, idx


@pytest.mark.parametrize("dim", [2, 3])
def test_sync_free_steps_match_synchronised_ones(dim, device, neighbor_method, neighbor_grid):
    ref = moving("sync", device, dim)
    for mode in ("deferred", "graph"):
        ps, nl, adv, off, idx = moving(mode, device, dim)
        assert adv.rebuilds == ref[2].rebuilds >= 2 and nl.n_builds == ref[1].n_builds
        assert adv.steps == ref[2].steps and adv.t == ref[2].t
        np.testing.assert_array_equal(ps.positions(), ref[0].positions())  # same launches, same bits
        np.testing.assert_array_equal(off, ref[3])
        for i in range(0, ps.n, 37):  # rows as sets: same pairs (row order follows the cells)
            assert set(idx[off[i]:off[i + 1]]) == set(ref[4][ref[3][i]:ref[3][i + 1]])
        assert nl.nnz == ref[1].nnz and nl.indices.shape[0] > nl.nnz  # capacity buffer kept


def test_lists_hold_every_pair_after_sync_free_rebuilds(device):
    ps, nl, adv, off, idx = moving("deferred", device, periodic=True)
    x = ps.positions()
    d = x[None] - x[:, None]
    d -= np.round(d)
    ref = np.sqrt((d**2).sum(-1)) <= nl.radius * (1 - 1e-6)
    np.fill_diagonal(ref, False)
    got = np.zeros_like(ref)
    got[np.repeat(np.arange(ps.n), np.diff(off)), idx] = True
    assert adv.rebuilds >= 2 and not (ref & ~got).any()


def test_overflow_is_raised_at_check(device, neighbor_method):
    # particles drawn towards the centre: the pair count grows past a capacity sized at margin 1
    rng = np.random.default_rng(5)
    pts = rng.random((1200, 2))
    ps = ParticleSet.from_numpy(pts, dtype="float64", device=device)
    v = np.zeros((1200, 3))
    v[:, :2] = 0.5 - pts
    ps.add_field("v", v)  # NumPy in the caller's order
    nl = NeighborList(ps, 0.07, skin=0.02, capacity_margin=1.0)
    adv = Advection(ps, "v", scheme="euler", neighbors=nl)
    for _ in range(40):
        adv.step(0.01, sync=False)  # nothing raised inside the steps
        off = nl.offsets.numpy()  # meanwhile the lists stay within their buffer (short rows)
        assert np.all(np.diff(off) >= 0) and off[-1] <= nl.indices.shape[0]
        assert nl.indices.numpy()[: off[-1]].max() < ps.n
    with pytest.raises(NeighborOverflowError, match="capacity_margin"):
        adv.check()
    nl.build()  # recovery after the error: complete lists again, no stale flag
    assert nl.counts.numpy().sum() == nl.nnz
    adv.step(0.001, sync=False)
    adv.check()


def test_point_queries_and_host_builds_after_sync_free_steps(device):
    ps, nl, adv, off, idx = moving("deferred", device, steps=10)
    assert nl.sync_free
    q_off, q_idx = nl.query(np.array([[0.5, 0.5]]))
    x = ps.x.numpy()[:, :2]
    inside = np.flatnonzero(np.linalg.norm(x - 0.5, axis=1) <= nl.radius * (1 - 1e-6))
    assert set(inside) <= set(q_idx.numpy())
    nl.build()  # a host build after sync-free ones: exact-size lists again
    assert nl.indices.shape[0] == nl.nnz and not nl.sync_free
    adv.step(0.001, sync=False)  # and sync-free updates resume (buffers reserved again)
    adv.check()
    assert nl.sync_free


def test_bad_capacity_margin_and_graph_dt(device):
    ps = ParticleSet.from_numpy(np.random.default_rng(0).random((50, 2)), device=device)
    with pytest.raises(InvalidInputError, match="capacity_margin"):
        NeighborList(ps, 0.2, capacity_margin=0.5)
    adv = Advection(ps, single_vortex(1.0), neighbors=NeighborList(ps, 0.2, skin=0.05))
    graph = adv.capture(0.01)
    adv.step(0.02)
    with pytest.raises(InvalidInputError, match="dt"):
        graph.run(1)


def test_recorded_rebuilds_match_synchronised_ones(device, neighbor_method, neighbor_grid):
    """A recorded ``update(sync=False)`` (the whole rebuild in one conditional body, scanned by
    ``FixedScan``: a conditional body may not allocate) replayed over moving points gives the
    lists of host-synchronised updates; on CUDA with the particles reordered in place by the recorded
    rebuilds. Not on the CPU: Warp's CPU capture replays the reorder's gather of the positions
    from their content at capture time, not the current one (benchmarks/NOTES.md)."""
    reorder = wp.get_device(device).is_cuda
    rng = np.random.default_rng(7)
    x0 = rng.random((600, 2))
    steps = 0.0012 * rng.standard_normal((12, 600, 2))
    results = []
    for mode in ("sync", "graph"):
        ps = ParticleSet.from_numpy(x0, domain=Domain((0.0, 0.0), (1.0, 1.0), (False, False)), dtype="float64",
                                    device=device)
        nl = NeighborList(ps, 0.1, skin=0.02, reorder=reorder)
        nl.update(sync=False)  # reserves the buffers outside the capture
        if mode == "graph":
            with wp.ScopedCapture(device=device) as cap:
                nl.update(sync=False)
        for d in steps:
            x = ps.x.numpy()
            x[:, :2] += d
            ps.x.assign(x)
            if mode == "graph":
                wp.capture_launch(cap.graph)
            else:
                nl.update()
        nl.check()
        nnz = int(nl.offsets.numpy()[-1])
        results.append((nl.n_builds, nl.offsets.numpy(), nl.indices.numpy()[:nnz], ps.perm.copy()))
    (b0, o0, i0, p0), (b1, o1, i1, p1) = results
    assert 2 < b0 < 12 and b0 == b1  # some steps rebuild, some do not
    np.testing.assert_array_equal(p0, p1)
    assert np.array_equal(p0, np.arange(600)) != reorder  # the rebuilds did reorder (CUDA)
    np.testing.assert_array_equal(o0, o1)
    np.testing.assert_array_equal(i0, i1)


def test_a_graph_cuda_refuses_to_instantiate_falls_back_to_direct_launches(device, monkeypatch):
    """``StepGraph.run``: when the first replay cannot instantiate the graph, that step and the
    later ones run their launches directly (same results, a warning, ``error`` set)."""
    ref = moving("deferred", device, steps=8)
    rng = np.random.default_rng(4)
    dom = Domain((0.0,) * 2, (1.0,) * 2, (False,) * 2)
    ps = ParticleSet.from_numpy(rng.random((1500, 2)), domain=dom, dtype="float64", device=device)
    R = 2.4 * 1500 ** (-0.5)
    nl = NeighborList(ps, R, skin=0.3 * R)
    adv = Advection(ps, single_vortex(2.0), scheme="ab2", neighbors=nl)
    adv.step(0.03 * R, sync=False)
    graph = adv.capture(0.03 * R)

    class Refused:
        graph_exec = None

    def refuse(g, *a, **kw):
        raise RuntimeError("Graph creation error: Warp CUDA error 1: invalid argument")

    graph.graph = Refused()
    monkeypatch.setattr(wp, "capture_launch", refuse)
    with pytest.warns(RuntimeWarning, match="could not be instantiated"):
        graph.run(7)
    adv.check()
    assert graph.graph is None and "invalid argument" in graph.error
    assert adv.steps == ref[2].steps and adv.rebuilds == ref[2].rebuilds
    np.testing.assert_array_equal(ps.positions(), ref[0].positions())
