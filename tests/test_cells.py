"""NeighborList(grid="cells") (CellGrid: the hash grid's cells from Warp's radix sort into fixed
buffers) against grid="hash": the same lists to the last index, over the point sets of
test_neighbors (random, clustered, duplicates, faces and corners, far outside the box), periodic
boxes, both methods, with and without reordering, point queries and sync-free rebuilds."""

import numpy as np
import pytest

from pntwrks_warp.errors import InvalidInputError
from pntwrks_warp.neighbors import NeighborList
from pntwrks_warp.particles import Domain, ParticleSet
from test_neighbors import assert_matches, point_sets


def _pair(pts, device, periodic=None, dtype="float32", **kw):
    dim = pts.shape[1]
    dom = Domain((0.0,) * dim, (1.0,) * dim, periodic) if periodic is not None else None
    out, split, radius = [], kw.pop("cell_split", 1), kw.pop("radius", 0.12)
    for grid in ("hash", "cells"):
        ps = ParticleSet.from_numpy(pts, domain=dom, dtype=dtype, device=device)
        out.append(NeighborList(ps, radius, grid=grid, cell_split=split, **kw))
    return out


def _same(a, b):
    off = a.offsets.numpy()
    np.testing.assert_array_equal(off, b.offsets.numpy())
    # (sync-free updates keep spare capacity past the last row)
    np.testing.assert_array_equal(a.indices.numpy()[:off[-1]], b.indices.numpy()[:off[-1]])
    np.testing.assert_array_equal(a.particles.perm, b.particles.perm)
    np.testing.assert_array_equal(a.particles.x.numpy(), b.particles.x.numpy())


@pytest.mark.parametrize("kind", ["random", "clustered", "duplicates", "boundary"])
@pytest.mark.parametrize("reorder", [True, False])
def test_cells_give_the_hash_grid_lists(kind, dim, reorder, device, rng, neighbor_method):
    pts = point_sets(kind, dim, rng)
    h, c = _pair(pts, device, reorder=reorder)
    _same(h, c)
    assert_matches(c, pts, 0.12)


@pytest.mark.parametrize("radius", [0.1, 0.3])
def test_cells_periodic_and_include_self(dim, radius, device, rng, neighbor_method):
    pts = rng.random((700, dim))
    periodic = (True, False, True)[:dim]
    h, c = _pair(pts, device, periodic=periodic, radius=radius, include_self=True, dtype="float64")
    _same(h, c)
    assert_matches(c, pts, radius, period=[1.0 if p else 0.0 for p in periodic], include_self=True)


def test_cells_far_outside_the_box_and_tiny_sets(device, rng):
    pts = rng.random((300, 3))
    pts[:30] *= 25.0  # wrapped cells
    _same(*_pair(pts, device, radius=0.25))
    for n in (0, 1, 2):
        _same(*_pair(rng.random((n, 2)), device))


def test_cells_point_queries_and_rebuilds(dim, device, rng):
    pts = rng.random((800, dim))
    h, c = _pair(pts, device, radius=0.1, skin=0.03)
    q = rng.random((90, dim)) * 1.2 - 0.1
    for a, b in zip(h.query(q), c.query(q)):
        np.testing.assert_array_equal(a.numpy(), b.numpy())
    for step in range(4):  # moves past half the skin: host and sync-free rebuilds, same lists
        for nl in (h, c):
            x = nl.particles.x.numpy()
            x[:, :dim] += 0.01 * np.sin(np.arange(len(x)) + step)[:, None]
            nl.particles.x.assign(x)
            nl.update(sync=step % 2 == 0)
            nl.check()
        _same(h, c)
    assert c.n_builds == h.n_builds > 1
    for a, b in zip(h.query(q), c.query(q)):
        np.testing.assert_array_equal(a.numpy(), b.numpy())


def test_unknown_grid_is_refused(device):
    ps = ParticleSet.from_numpy(np.zeros((4, 2)), device=device)
    with pytest.raises(InvalidInputError, match="grid must be"):
        NeighborList(ps, 0.1, grid="octree")


def _row_sets(nl):
    off, idx = nl.to_numpy(original=True)
    return [np.sort(idx[off[i]:off[i + 1]]) for i in range(len(off) - 1)]


@pytest.mark.parametrize("split", [2, 3])
@pytest.mark.parametrize("kind", ["random", "clustered", "boundary"])
def test_finer_cells_give_the_same_neighbours(kind, split, dim, device, rng):
    """cell_split = k: the same neighbour of every row as the hash grid (order within a row may
    differ), in open and periodic boxes (the periodic axes keep whole cells), reordered or not."""
    pts = point_sets(kind, dim, rng)
    for periodic in (None, (True, False, True)[:dim]):
        for reorder in (True, False):
            h, c = _pair(pts, device, periodic=periodic, reorder=reorder, radius=0.15, cell_split=split)
            assert tuple(c._cells.dims)[:dim] == tuple(d * split for d in h._grid_dims[:dim])
            for a, b in zip(_row_sets(h), _row_sets(c)):
                np.testing.assert_array_equal(a, b)
            assert_matches(c, pts, 0.15, period=None if periodic is None else [float(p) for p in periodic])


def test_cell_split_is_checked(device):
    ps = ParticleSet.from_numpy(np.zeros((4, 2)), device=device)
    for bad in (0, 5, 1.5, True, "2"):
        with pytest.raises(InvalidInputError, match="cell_split"):
            NeighborList(ps, 0.1, grid="cells", cell_split=bad)


def test_auto_grid_and_variable(device, monkeypatch):
    ps = ParticleSet.from_numpy(np.random.default_rng(1).random((50, 2)), device=device)
    nl = NeighborList(ps, 0.2)
    assert nl.grid == "cells" and nl._cells is not None and nl._grid is None
    monkeypatch.setenv("PNTWRKS_NEIGHBOR_GRID", "hash")
    assert NeighborList(ps, 0.2).grid == "hash"
    assert NeighborList(ps, 0.2, grid="cells").grid == "cells"  # an explicit grid wins
    monkeypatch.setenv("PNTWRKS_NEIGHBOR_GRID", "kd")
    with pytest.raises(InvalidInputError, match="from PNTWRKS_NEIGHBOR_GRID"):
        NeighborList(ps, 0.2)
