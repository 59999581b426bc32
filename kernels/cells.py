"""A dense cell list with fixed buffers (``pntwrks_warp.neighbors.CellGrid``), the alternative to
``wp.HashGrid`` for the neighbour lists (``NeighborList(grid="cells")``).

Why: a recorded sync-free rebuild cannot build a ``wp.HashGrid`` inside its conditional graph
body (``benchmarks/probe_graphs.py``: CUDA refuses the body), so it builds one at every step
outside; this list is built from Warp's radix sort and kernels over buffers made once. Cells are
those of the hash grid (``cell = (z mod nz) nx ny + (y mod ny) nx + (x mod nx)``, points sorted by
cell, stable), and ``first[c]`` is the lower bound of cell ``c`` in the sorted keys, so a run of
cells along x is one contiguous range of points: a query visits 9 ranges in 3D (3 in 2D) instead
of 27 (9) cells, in the hash grid's order (x fastest), so both give the same lists.
"""

from typing import Any

import warp as wp

from .common import min_image, overload_float
from .flags import FLAG_NEIGHBOR_OVERFLOW
from .neighbors import row_slot, store_neighbor


@wp.func
def cell_coord(v: Any):
    """floor(v) as int (the hash grid's ``hash_grid_cell_coord``)."""
    return int(wp.floor(v))


@wp.func
def wrap(c: int, n: int):
    m = c % n
    if m < 0:
        m += n
    return m


@wp.func
def span_end(lo: int, hi: int, n: int):
    """Last cell of a query range: at most one pass over an axis of ``n`` cells."""
    e = hi
    if hi - lo >= n:
        e = lo + n - 1
    return e


@wp.kernel
def cell_keys(start: int, q: wp.array(dtype=Any), inv_w: Any, dims: wp.vec3i, keys: wp.array(dtype=int),
              ids: wp.array(dtype=int)):
    """Cell of each point (grid coordinates ``q``) and its index, for the sort."""
    i = wp.tid() + start
    p = q[i]
    cx = wrap(cell_coord(p[0] * inv_w), dims[0])
    cy = wrap(cell_coord(p[1] * inv_w), dims[1])
    cz = wrap(cell_coord(p[2] * inv_w), dims[2])
    keys[i] = (cz * dims[1] + cy) * dims[0] + cx
    ids[i] = i


overload_float(cell_keys, lambda s, v: [int, wp.array(dtype=v), s, wp.vec3i, wp.array(dtype=int),
                                        wp.array(dtype=int)])


@wp.kernel
def cell_bounds(start: int, keys: wp.array(dtype=int), n: int, ncells: int, first: wp.array(dtype=int)):
    """``first[c]`` = number of points in cells before ``c`` (``first[ncells] = n``): thread ``k``
    fills the cells between sorted keys ``k - 1`` and ``k``."""
    k = wp.tid() + start
    lo = int(-1)
    if k > 0:
        lo = keys[k - 1]
    hi = ncells
    if k < n:
        hi = keys[k]
    for c in range(lo + 1, hi + 1):
        first[c] = k


@wp.kernel
def sorted_positions(start: int, ids: wp.array(dtype=int), x: wp.array(dtype=Any), xs: wp.array(dtype=Any)):
    """``xs[k]`` = position of the k-th point in cell order: a query reads candidates' positions
    contiguously and their index only for those within the radius (one dependent load fewer)."""
    k = wp.tid() + start
    xs[k] = x[ids[k]]


overload_float(sorted_positions, lambda s, v: [int, wp.array(dtype=int), wp.array(dtype=v), wp.array(dtype=v)])


@wp.kernel
def order_and_rank(start: int, ids: wp.array(dtype=int), perm: wp.array(dtype=int), rank: wp.array(dtype=int)):
    """``perm[k]`` = the k-th point in cell order and ``rank`` its inverse."""
    k = wp.tid() + start
    i = ids[k]
    perm[k] = i
    rank[i] = k


@wp.kernel
def query_fill_cells(
    start: int,
    first: wp.array(dtype=int),
    ids: wp.array(dtype=int),
    xs: wp.array(dtype=Any),
    dims: wp.vec3i,
    inv_w: Any,
    grid_order: int,
    exclude_self: int,
    xq: wp.array(dtype=Any),
    qq: wp.array(dtype=Any),
    x: wp.array(dtype=Any),
    radius_sq: Any,
    query_radius: Any,
    period: Any,
    renumber: wp.array(dtype=int),
    csr_mode: int,
    cap: int,
    offsets: wp.array(dtype=int),
    counts: wp.array(dtype=int),
    out: wp.array(dtype=int),
    flags: wp.array(dtype=int),
):
    """``kernels.neighbors.query_fill`` over the cell list: the same arguments after the grid's
    (``first``, ``ids``, ``xs``, ``dims``, ``inv_w`` instead of the hash grid's id), the same
    rows. Candidates' positions come from ``xs`` (the positions of the grid's build, equal to
    ``x[ids[k]]``: the grid must be built from the current ``x``)."""
    t = wp.tid() + start
    i = t
    if grid_order != 0:
        i = ids[t]
    row, base, limit = row_slot(i, renumber, csr_mode, cap, offsets)
    xi = xq[i]
    p = qq[i]
    x0 = cell_coord((p[0] - query_radius) * inv_w)
    y0 = cell_coord((p[1] - query_radius) * inv_w)
    z0 = cell_coord((p[2] - query_radius) * inv_w)
    x1 = span_end(x0, cell_coord((p[0] + query_radius) * inv_w), dims[0])
    y1 = span_end(y0, cell_coord((p[1] + query_radius) * inv_w), dims[1])
    z1 = span_end(z0, cell_coord((p[2] + query_radius) * inv_w), dims[2])
    nx = dims[0]
    cx = wrap(x0, nx)
    run = x1 - x0 + 1
    n = int(0)
    for z in range(z0, z1 + 1):
        for y in range(y0, y1 + 1):
            row0 = (wrap(z, dims[2]) * dims[1] + wrap(y, dims[1])) * nx
            # the run of cells cx .. cx + run - 1 along x: one range of points, two where it wraps
            for part in range(2):
                a = cx
                b = cx + run
                if part == 0:
                    b = wp.min(b, nx)
                else:
                    a = 0
                    b = cx + run - nx
                if b > a:
                    k = first[row0 + a]
                    k_end = first[row0 + b]
                    while k < k_end:  # not range(): its iterator costs 1.5x in such loops on the CPU
                        d = min_image(xs[k] - xi, period)
                        if wp.dot(d, d) <= radius_sq:
                            n = store_neighbor(ids[k], i, exclude_self, renumber, out, base, limit, n)
                        k += 1
    counts[row] = n
    if n > limit and (cap > 0 or csr_mode != 0):  # cap = 0 in padded mode: a count pass
        wp.atomic_or(flags, 0, FLAG_NEIGHBOR_OVERFLOW)


overload_float(
    query_fill_cells,
    lambda s, v: [
        int, wp.array(dtype=int), wp.array(dtype=int), wp.array(dtype=v), wp.vec3i, s, int, int,
        wp.array(dtype=v), wp.array(dtype=v), wp.array(dtype=v),
        s, s, v, wp.array(dtype=int), int, int,
        wp.array(dtype=int), wp.array(dtype=int), wp.array(dtype=int), wp.array(dtype=int),
    ],
)
