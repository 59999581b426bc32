"""Sparse matrices from operator stencils: CSR assembly, a threaded CSR product, relaxation sweeps.

Row ``i`` of an assembled matrix is stored at ``out_offsets[i] = offsets[i] + i`` (the
neighbour CSR of :class:`~pntwrks_warp.neighbors.NeighborList` plus one diagonal slot per row):
the diagonal first, then the neighbours in list order. Rows are sorted afterwards by
``warp.sparse.bsr_compress`` (Warp's native in-place row sort).

Every kernel takes ``start`` first (rows ``start + tid``) so that
:func:`pntwrks_warp.runtime.launch` can split a CPU launch over threads.
"""

import warp as wp


@wp.kernel
def offsets_with_diagonal(start: int, offsets: wp.array(dtype=int), out_offsets: wp.array(dtype=int)):
    """``out_offsets[i] = offsets[i] + i`` for ``i = 0 .. N`` (one extra slot per row)."""
    i = wp.tid() + start
    out_offsets[i] = offsets[i] + i


@wp.kernel
def scatter_bc(
    start: int,
    rows: wp.array(dtype=int),
    a: wp.array(dtype=wp.float64),
    b: wp.array(dtype=wp.float64),
    is_bc: wp.array(dtype=int),
    row_a: wp.array(dtype=wp.float64),
    row_b: wp.array(dtype=wp.float64),
):
    """Mark boundary rows and store their Robin coefficients per row."""
    t = wp.tid() + start
    i = rows[t]
    is_bc[i] = 1
    row_a[i] = a[t]
    row_b[i] = b[t]


@wp.kernel
def assemble_rows(
    start: int,
    offsets: wp.array(dtype=int),
    indices: wp.array(dtype=int),
    W: wp.array2d(dtype=wp.float64),
    Ws: wp.array2d(dtype=wp.float64),
    col_lap: int,
    col_gx: int,
    col_gy: int,
    col_gz: int,
    dim: int,
    laplacian: wp.float64,
    diagonal: wp.float64,
    diagonal_rows: wp.array(dtype=wp.float64),
    is_bc: wp.array(dtype=int),
    row_a: wp.array(dtype=wp.float64),
    row_b: wp.array(dtype=wp.float64),
    normals: wp.array(dtype=wp.vec3d),
    out_columns: wp.array(dtype=int),
    out_values: wp.array(dtype=wp.float64),
):
    """Row i: ``laplacian * L_i + (diagonal + diagonal_rows[i]) e_i`` inside, or the Robin row
    ``a_i e_i + b_i (n_i . grad)_i`` on a boundary row (``is_bc[i] != 0``)."""
    i = wp.tid() + start
    k0 = offsets[i]
    k1 = offsets[i + 1]
    base = k0 + i
    zero = wp.float64(0.0)
    out_columns[base] = i
    if is_bc[i] == 0:
        d = laplacian * Ws[i, col_lap] + diagonal
        if diagonal_rows:
            d += diagonal_rows[i]
        out_values[base] = d
        for k in range(k0, k1):
            o = base + 1 + (k - k0)
            out_columns[o] = indices[k]
            out_values[o] = laplacian * W[k, col_lap]
    else:
        a = row_a[i]
        b = row_b[i]
        nx = zero
        ny = zero
        nz = zero
        if b != zero:
            n = normals[i]
            nx = b * n[0]
            ny = b * n[1]
            if dim == 3:
                nz = b * n[2]
        d = a
        if b != zero:
            d += nx * Ws[i, col_gx] + ny * Ws[i, col_gy]
            if dim == 3:
                d += nz * Ws[i, col_gz]
        out_values[base] = d
        for k in range(k0, k1):
            o = base + 1 + (k - k0)
            out_columns[o] = indices[k]
            v = zero
            if b != zero:
                v = nx * W[k, col_gx] + ny * W[k, col_gy]
                if dim == 3:
                    v += nz * W[k, col_gz]
            out_values[o] = v


@wp.kernel
def csr_mv(
    start: int,
    offsets: wp.array(dtype=int),
    columns: wp.array(dtype=int),
    values: wp.array(dtype=wp.float64),
    x: wp.array(dtype=wp.float64),
    alpha: wp.float64,
    beta: wp.float64,
    y: wp.array(dtype=wp.float64),
    z: wp.array(dtype=wp.float64),
    skip_longer: int,
):
    """``z = alpha A x + beta y`` for a compact CSR matrix (``y`` may be ``z``, ``x`` may not).

    Four partial sums per row and ``while`` loops: on the CPU backend the single running sum of
    ``warp.sparse.bsr_mv`` is latency-bound; measured on a 2D GFDM matrix (2e6 non-zeros, one
    thread) 3.05 ms against 5.4 ms for the one-sum ``for`` loop (scipy's CSR product: 2.7 ms).
    The summation order differs from ``bsr_mv`` by rounding only. Rows with more than
    ``skip_longer`` entries (``> 0``) are left to :func:`csr_mv_long_rows`."""
    i = wp.tid() + start
    s0 = wp.float64(0.0)
    s1 = wp.float64(0.0)
    s2 = wp.float64(0.0)
    s3 = wp.float64(0.0)
    k = offsets[i]
    k1 = offsets[i + 1]
    if skip_longer > 0 and k1 - k > skip_longer:
        return
    while k + 3 < k1:
        s0 += values[k] * x[columns[k]]
        s1 += values[k + 1] * x[columns[k + 1]]
        s2 += values[k + 2] * x[columns[k + 2]]
        s3 += values[k + 3] * x[columns[k + 3]]
        k += 4
    while k < k1:
        s0 += values[k] * x[columns[k]]
        k += 1
    v = alpha * ((s0 + s1) + (s2 + s3))
    if beta != wp.float64(0.0):
        v += beta * y[i]
    z[i] = v


@wp.kernel
def csr_mv_long_rows(
    rows: wp.array(dtype=int),
    offsets: wp.array(dtype=int),
    columns: wp.array(dtype=int),
    values: wp.array(dtype=wp.float64),
    x: wp.array(dtype=wp.float64),
    alpha: wp.float64,
    beta: wp.float64,
    y: wp.array(dtype=wp.float64),
    z: wp.array(dtype=wp.float64),
):
    """Row ``rows[t]`` of ``z = alpha A x + beta y``, one block per row (``wp.launch_tiled``):
    each thread sums a strided part, the block adds the parts (``wp.tile_sum``, a fixed order).
    For the few long rows (a bordered system's dense row) that :func:`csr_mv` would walk in
    one thread: on an H200 the one-thread-per-row product of a 10,001-row Taylor-Green matrix
    took 0.79 ms with its dense row and 0.09 ms without (``benchmarks/probe_long_rows.py``)."""
    t, lane = wp.tid()
    i = rows[t]
    s = wp.float64(0.0)
    k = offsets[i] + lane
    k1 = offsets[i + 1]
    while k < k1:
        s += values[k] * x[columns[k]]
        k += wp.block_dim()
    total = wp.tile_sum(wp.tile(s))
    if lane == 0:
        v = alpha * total[0]
        if beta != wp.float64(0.0):
            v += beta * y[i]
        z[i] = v


@wp.kernel
def row_abs_sum_max(
    start: int,
    offsets: wp.array(dtype=int),
    values: wp.array(dtype=wp.float64),
    is_bc: wp.array(dtype=int),
    out: wp.array(dtype=wp.float64),
):
    """``out[0] = max over interior rows of sum_k |A_ik|`` (Gershgorin radius plus |diagonal|)."""
    i = wp.tid() + start
    if is_bc[i] == 0:
        s = wp.float64(0.0)
        k = offsets[i]
        k_end = offsets[i + 1]
        while k < k_end:
            s += wp.abs(values[k])
            k += 1
        if s > out[0]:  # out[0] only grows: skip atomics that cannot raise it
            wp.atomic_max(out, 0, s)


@wp.kernel
def relax_sweep(
    start: int,
    offsets: wp.array(dtype=int),
    columns: wp.array(dtype=int),
    values: wp.array(dtype=wp.float64),
    diag: wp.array(dtype=wp.float64),
    is_bc: wp.array(dtype=int),
    b: wp.array(dtype=wp.float64),
    step: wp.float64,
    x: wp.array(dtype=wp.float64),
    x_new: wp.array(dtype=wp.float64),
):
    """One explicit pseudo-time sweep: interior ``x_i += step ((A x)_i - b_i)``; a boundary row
    is re-imposed by solving it for ``x_i`` with the neighbours' current values."""
    i = wp.tid() + start
    s = wp.float64(0.0)
    k = offsets[i]
    k_end = offsets[i + 1]
    while k < k_end:
        s += values[k] * x[columns[k]]
        k += 1
    xi = x[i]
    if is_bc[i] == 0:
        x_new[i] = xi + step * (s - b[i])
    else:
        d = diag[i]
        x_new[i] = (b[i] - (s - d * xi)) / d


@wp.kernel
def row_of_slot(start: int, offsets: wp.array(dtype=int), rows: wp.array(dtype=int)):
    """``rows[k] = i`` for every slot k of row i (COO row indices of a CSR layout)."""
    i = wp.tid() + start
    k = offsets[i]
    k_end = offsets[i + 1]
    while k < k_end:
        rows[k] = i
        k += 1


@wp.kernel
def border_offsets(
    start: int,
    offsets: wp.array(dtype=int),
    inner_before: wp.array(dtype=int),
    n: int,
    out_offsets: wp.array(dtype=int),
):
    """Offsets of the bordered matrix ``[[A, e], [c^T, 0]]`` for ``i = 0 .. n + 1``: row ``i < n``
    holds A's row and, on an interior row, one more entry (column n); row ``n`` holds ``n``.
    ``inner_before`` is the exclusive scan of the interior flags, length ``n + 1``."""
    i = wp.tid() + start
    if i <= n:
        out_offsets[i] = offsets[i] + inner_before[i]
    else:
        out_offsets[i] = offsets[n] + inner_before[n] + n


@wp.kernel
def border_rows(
    start: int,
    offsets: wp.array(dtype=int),
    columns: wp.array(dtype=int),
    values: wp.array(dtype=wp.float64),
    inner: wp.array(dtype=int),
    weights: wp.array(dtype=wp.float64),
    n: int,
    out_offsets: wp.array(dtype=int),
    out_columns: wp.array(dtype=int),
    out_values: wp.array(dtype=wp.float64),
):
    """Row ``i`` of A copied (its columns are sorted and below n), then ``1`` in column ``n`` on an
    interior row; and entry ``i`` of the last row, ``weights[i]`` in column ``i``."""
    i = wp.tid() + start
    k0 = offsets[i]
    o = out_offsets[i]
    for k in range(k0, offsets[i + 1]):
        out_columns[o + k - k0] = columns[k]
        out_values[o + k - k0] = values[k]
    if inner[i] != 0:
        last = out_offsets[i + 1] - 1
        out_columns[last] = n
        out_values[last] = wp.float64(1.0)
    out_columns[out_offsets[n] + i] = i
    out_values[out_offsets[n] + i] = weights[i]


@wp.kernel
def add_squares(start: int, a: wp.array(dtype=wp.float64), out: wp.array(dtype=wp.float64), slot: int):
    """``out[slot] += a_i^2`` (a norm's square inside a recorded graph, where no host read may sit;
    the sum's order is not fixed: for checks, not for the iteration)."""
    i = wp.tid() + start
    wp.atomic_add(out, slot, a[i] * a[i])


@wp.kernel
def solve_report(start: int, iterations: wp.array(dtype=int), r_norm_sq: wp.array(dtype=wp.float64),
                 x: wp.array(dtype=wp.float64), out: wp.array(dtype=wp.float64)):
    """A recorded solve's report beside the two norms' squares ``out[0:2]``: its iterations
    ``out[2]``, the solver's residual squared ``out[3]`` and the last unknown ``out[4]``."""
    out[2] = wp.float64(iterations[0])
    out[3] = r_norm_sq[0]
    out[4] = x[x.shape[0] - 1]
