"""Neighbour-list kernels: grid coordinates, one-pass padded fill, CSR compaction, skin checks.

Every kernel that loops over particles takes ``start`` first and works on ``i = wp.tid() + start``
so the host can split a launch into ranges (the CPU backend runs one launch on one thread).
"""

from typing import Any

import warp as wp

from .common import min_image, overload_float, wrap_periodic
from .flags import FLAG_NEIGHBOR_OVERFLOW, FLAG_NONFINITE


@wp.kernel
def grid_coordinates(
    start: int,
    x: wp.array(dtype=Any),
    lo: Any,
    period: Any,
    scale: Any,
    q: wp.array(dtype=Any),
):
    """Hash-grid coordinates ``q = scale * (wrap(x) - lo)``.

    On a periodic axis ``scale`` maps the period onto a whole number of grid cells, so the
    grid's modulo wrap-around is exactly the periodic image (see ``NeighborList``).
    """
    i = wp.tid() + start
    d = wrap_periodic(x[i], lo, period) - lo
    q[i] = wp.cw_mul(d, scale)


overload_float(
    grid_coordinates,
    lambda s, v: [int, wp.array(dtype=v), v, v, v, wp.array(dtype=v)],
)


@wp.func
def row_slot(i: int, renumber: wp.array(dtype=int), csr_mode: int, cap: int, offsets: wp.array(dtype=int)):
    """Row of query ``i`` (``renumber[i]`` when renumbering), where its entries start and how
    many fit: padded rows of ``cap`` (``csr_mode == 0``) or the CSR row."""
    row = i
    if renumber.shape[0] > 0:
        row = renumber[i]
    base = row * cap
    limit = cap
    if csr_mode != 0:
        base = offsets[row]
        limit = offsets[row + 1] - base
    return row, base, limit


@wp.func
def store_neighbor(j: int, i: int, exclude_self: int, renumber: wp.array(dtype=int), out: wp.array(dtype=int),
                   base: int, limit: int, n: int):
    """Neighbour ``j`` (within the radius) of query ``i``: stored (as ``renumber[j]`` when
    renumbering) while the row has room; returns the row's new count (which goes on past ``limit``)."""
    m = n
    if exclude_self == 0 or j != i:
        if m < limit:
            if renumber.shape[0] > 0:
                out[base + m] = renumber[j]
            else:
                out[base + m] = j
        m += 1
    return m


@wp.func
def take_candidate(j: int, i: int, exclude_self: int, xi: Any, x: wp.array(dtype=Any), period: Any,
                   radius_sq: Any, renumber: wp.array(dtype=int), out: wp.array(dtype=int), base: int,
                   limit: int, n: int):
    """Candidate ``j`` of query ``i``: :func:`store_neighbor` if within the radius."""
    m = n
    d = min_image(x[j] - xi, period)
    if wp.dot(d, d) <= radius_sq:
        m = store_neighbor(j, i, exclude_self, renumber, out, base, limit, n)
    return m


@wp.kernel
def query_fill(
    start: int,
    grid: wp.uint64,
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
    """Find the points ``j`` with ``|x_j - xq_i| <= r`` (minimum image on periodic axes).

    Padded mode (``csr_mode == 0``) writes row ``i`` at ``out[i * cap ...]`` and counts past
    ``cap`` so the host can retry with the true maximum; ``cap = 0`` only counts (no flag). CSR mode writes
    at ``out[offsets[i] ...]`` with the row length ``offsets[i+1] - offsets[i]``.
    ``grid_order`` visits queries in hash-cell order (queries are the grid's own points).
    A non-empty ``renumber`` writes the lists in a new numbering: point ``i``'s row is
    ``renumber[i]`` and neighbour ``j`` is stored as ``renumber[j]`` (lists of the order a reorder
    by ``renumber``'s inverse will give, computed before it moves the points).
    """
    t = wp.tid() + start
    i = t
    if grid_order != 0:
        i = wp.hash_grid_point_id(grid, t)
    row, base, limit = row_slot(i, renumber, csr_mode, cap, offsets)
    xi = xq[i]
    n = int(0)
    for j in wp.hash_grid_query(grid, qq[i], query_radius):
        n = take_candidate(j, i, exclude_self, xi, x, period, radius_sq, renumber, out, base, limit, n)
    counts[row] = n
    if n > limit and (cap > 0 or csr_mode != 0):  # cap = 0 in padded mode: a count pass
        wp.atomic_or(flags, 0, FLAG_NEIGHBOR_OVERFLOW)


overload_float(
    query_fill,
    lambda s, v: [
        int, wp.uint64, int, int,
        wp.array(dtype=v), wp.array(dtype=v), wp.array(dtype=v),
        s, s, v, wp.array(dtype=int), int, int,
        wp.array(dtype=int), wp.array(dtype=int), wp.array(dtype=int), wp.array(dtype=int),
    ],
)


@wp.kernel
def compact_rows(
    start: int,
    cap: int,
    padded: wp.array(dtype=int),
    offsets: wp.array(dtype=int),
    indices: wp.array(dtype=int),
):
    """Copy padded rows into the CSR ``indices`` array."""
    i = wp.tid() + start
    src = i * cap
    dst = offsets[i]
    k = int(0)
    n = offsets[i + 1] - dst
    while k < n:
        indices[dst + k] = padded[src + k]
        k += 1


DISP_BLOCK = 4096  # points per block of displacement_max: one atomic per block into one word


@wp.kernel
def displacement_max(
    x: wp.array(dtype=Any),
    x0: wp.array(dtype=Any),
    period: Any,
    out: wp.array(dtype=Any),
):
    """``out[0] = max(out[0], max_i |x_i - x0_i|^2)`` (minimum image) for the Verlet-skin test, in
    one launch: each block folds ``DISP_BLOCK`` points by a tile maximum, then one atomic maximum
    per block (an atomic per point into one word serialises on GPUs; three launches of a separate
    reduction cost more host time than the work). A NaN position gives infinity (a maximum would
    skip it) so the host can name it."""
    b, lane = wp.tid()
    step = wp.block_dim()
    p0 = period[0]
    m = type(p0)(0.0)
    i = b * DISP_BLOCK + lane
    end = wp.min((b + 1) * DISP_BLOCK, x.shape[0])
    while i < end:
        d = min_image(x[i] - x0[i], period)
        dd = wp.dot(d, d)
        if not wp.isfinite(dd):
            dd = type(dd)(wp.inf)
        m = wp.max(m, dd)
        i += step
    top = wp.tile_max(wp.tile(m))
    if lane == 0:
        wp.atomic_max(out, 0, top[0])


overload_float(
    displacement_max,
    lambda s, v: [wp.array(dtype=v), wp.array(dtype=v), v, wp.array(dtype=s)],
)


@wp.kernel
def count_within(
    start: int,
    offsets: wp.array(dtype=int),
    indices: wp.array(dtype=int),
    xq: wp.array(dtype=Any),
    x: wp.array(dtype=Any),
    radius_sq: Any,
    period: Any,
    counts: wp.array(dtype=int),
):
    """Row lengths restricted to ``|x_ij| <= r`` (lists built with a skin hold more)."""
    i = wp.tid() + start
    n = int(0)
    k = offsets[i]
    k_end = offsets[i + 1]
    while k < k_end:
        d = min_image(x[indices[k]] - xq[i], period)
        if wp.dot(d, d) <= radius_sq:
            n += 1
        k += 1
    counts[i] = n


overload_float(
    count_within,
    lambda s, v: [
        int, wp.array(dtype=int), wp.array(dtype=int),
        wp.array(dtype=v), wp.array(dtype=v), s, v, wp.array(dtype=int),
    ],
)


@wp.kernel
def cell_order_and_rank(start: int, grid: wp.uint64, perm: wp.array(dtype=int), rank: wp.array(dtype=int)):
    """``perm[k]`` = index of the k-th point in hash-cell order, ``rank`` its inverse (``rank[i]`` =
    position of point ``i``)."""
    k = wp.tid() + start
    i = wp.hash_grid_point_id(grid, k)
    perm[k] = i
    rank[i] = k


# ---------------------------------------------------------------------------- sync-free updates
@wp.kernel
def skin_exceeded(
    disp_sq: wp.array(dtype=Any),
    limit_sq: Any,
    rebuild: wp.array(dtype=int),
    flags: wp.array(dtype=int),
):
    """One thread: ``rebuild[0] = max displacement^2 > limit^2``; a NaN/inf position (``disp_sq``
    infinite) sets the flags word instead, for the host's next check, and skips the rebuild."""
    d = disp_sq[0]
    rebuild[0] = 0
    if not wp.isfinite(d):
        flags[0] = flags[0] | FLAG_NONFINITE
    elif d > limit_sq:
        rebuild[0] = 1


overload_float(skin_exceeded, lambda s, v: [wp.array(dtype=s), s, wp.array(dtype=int), wp.array(dtype=int)])


@wp.kernel
def compact_rows_capped(
    start: int,
    cap: int,
    padded: wp.array(dtype=int),
    offsets: wp.array(dtype=int),
    capacity: int,
    indices: wp.array(dtype=int),
):
    """:func:`compact_rows` into an ``indices`` buffer of fixed ``capacity``, each row clipped to
    its padded slot ``cap`` and to the capacity (``query_fill`` and :func:`capacity_check` flag
    those overflows; no atomics here, so the CPU launch stays split over threads)."""
    i = wp.tid() + start
    dst = offsets[i]
    n = wp.max(0, wp.min(offsets[i + 1] - dst, wp.min(cap, capacity - dst)))
    src = i * cap
    for k in range(n):
        indices[dst + k] = padded[src + k]


@wp.kernel
def clip_counts(start: int, cap: int, counts: wp.array(dtype=int)):
    """Row lengths cut to the padded slot (``query_fill`` counts past it and flags it), so the
    offsets only span entries that were stored."""
    i = wp.tid() + start
    counts[i] = wp.min(counts[i], cap)


@wp.kernel
def clamp_offsets(start: int, capacity: int, offsets: wp.array(dtype=int)):
    """``offsets[i + 1] <= capacity``: after an overflow (flagged by :func:`capacity_check`) rows
    past the buffer come out short or empty, and no consumer reads past its end."""
    i = wp.tid() + start
    offsets[i + 1] = wp.min(offsets[i + 1], capacity)


@wp.kernel
def capacity_check(offsets: wp.array(dtype=int), n: int, capacity: int, flags: wp.array(dtype=int)):
    """One thread: flag an overflow when the lists hold more pairs than ``indices`` has room for
    (or the int32 total wrapped negative)."""
    total = offsets[n]
    if total > capacity or total < 0:
        flags[0] = flags[0] | FLAG_NEIGHBOR_OVERFLOW


@wp.kernel
def tick(counter: wp.array(dtype=int)):
    """One thread: ``counter[0] += 1`` (step and build counters kept on the device)."""
    counter[0] = counter[0] + 1
