"""Applying stored stencil weights: D f_i = w_ii f_i + sum_j w_ij f_j over CSR rows.

Derivative weights sum to zero (w_ii = -sum_j w_ij: every method reproduces constants), so they
are applied in the difference form D f_i = sum_j w_ij (f_j - f_i): with weights of size 1/h^2
the plain sum cancels catastrophically in float32 (Laplacian errors ~0.1 at h = 1/512), while
f_j - f_i is exact for neighbouring values (Sterbenz) and the sum stays well conditioned.

Weights of one operator live in ``W: array2d(nnz, ncomp)`` (row k = neighbour k of the CSR
lists, one column per requested derivative component) and ``Ws: array2d(N, ncomp)`` (the
self weight). Columns are assigned by the host only for the components asked for.
"""

from typing import Any

import warp as wp

from .common import overload_float

# Derivative components; a stencil stores only the requested ones, each in its own column.
VALUE = 0
GRAD_X = 1
GRAD_Y = 2
GRAD_Z = 3
LAPLACIAN = 4
D_XX = 5
D_YY = 6
D_ZZ = 7
D_XY = 8
D_XZ = 9
D_YZ = 10
N_COMPONENTS = 11


@wp.func
def clear_row(i: int, offsets: wp.array(dtype=int), W: wp.array2d(dtype=wp.float64), Ws: wp.array2d(dtype=wp.float64)):
    """Zero row i's weights before a (re)build writes it: entries that left the support since the
    last build must not keep their old weights."""
    k = offsets[i]
    k_end = offsets[i + 1]
    while k < k_end:
        for c in range(W.shape[1]):
            W[k, c] = wp.float64(0.0)
        k += 1
    for c in range(Ws.shape[1]):
        Ws[i, c] = wp.float64(0.0)


@wp.kernel
def mark_moved(start: int, x: wp.array(dtype=Any), x0: wp.array(dtype=Any), moved: wp.array(dtype=int)):
    """moved_i = 1 where the position differs from the one the weights were built with."""
    i = wp.tid() + start
    m = int(0)
    d = x[i] - x0[i]
    if d[0] != type(d[0])(0.0) or d[1] != type(d[0])(0.0) or d[2] != type(d[0])(0.0):
        m = 1
    moved[i] = m


for _v in (wp.vec3f, wp.vec3d):
    wp.overload(mark_moved, [int, wp.array(dtype=_v), wp.array(dtype=_v), wp.array(dtype=int)])


@wp.kernel
def mark_dirty(start: int, offsets: wp.array(dtype=int), indices: wp.array(dtype=int),
               moved: wp.array(dtype=int), dirty: wp.array(dtype=int)):
    """A stencil needs rebuilding when its point or any of its neighbours moved."""
    i = wp.tid() + start
    d = moved[i]
    k = offsets[i]
    k_end = offsets[i + 1]
    while k < k_end:
        if moved[indices[k]] != 0:
            d = 1
        k += 1
    dirty[i] = d


@wp.kernel
def apply_scalar(
    start: int,
    offsets: wp.array(dtype=int),
    indices: wp.array(dtype=int),
    w: wp.array(dtype=Any),
    ws: wp.array(dtype=Any),
    difference: int,
    f: wp.array(dtype=Any),
    out: wp.array(dtype=Any),
):
    """``out_i = ws_i f_i + sum_k w_k f_{j_k}`` (values), or with ``difference``
    ``sum_k w_k (f_{j_k} - f_i)`` (derivatives); ``w``, ``ws``: one column of ``W``, ``Ws``.
    Only 1D arguments: Warp's CPU code then specializes unit strides (1.2x, NOTES)."""
    i = wp.tid() + start
    fi = f[i]
    s = fi * type(fi)(0.0)
    # while loops, not range(): Warp's range iterator costs 1.5x in this loop on the CPU (NOTES)
    k = offsets[i]
    end = offsets[i + 1]
    if difference != 0:
        while k < end:
            s += w[k] * (f[indices[k]] - fi)
            k += 1
    else:
        s = ws[i] * fi
        while k < end:
            s += w[k] * f[indices[k]]
            k += 1
    out[i] = s


overload_float(
    apply_scalar,
    lambda s, v: [int, wp.array(dtype=int), wp.array(dtype=int), wp.array(dtype=s), wp.array(dtype=s),
                  int, wp.array(dtype=s), wp.array(dtype=s)],
)


SLICE = wp.constant(32)  # rows per slice of the sliced-ELL layout: one warp


@wp.func
def row_start(i: int, offsets: wp.array(dtype=int), slice_ptr: wp.array(dtype=int)):
    """Entry of row ``i``'s first neighbour and the step to its next one, for the fused model
    kernels: CSR rows (``slice_ptr`` empty) are contiguous, a SELL-32 copy interleaves the 32 rows
    of a slice (:func:`apply_scalar_sell`). Either way a kernel walks ``offsets[i + 1] -
    offsets[i]`` entries (no padding): the same terms in the same order, the same result to the bit."""
    k = offsets[i]
    step = int(1)
    if slice_ptr.shape[0] > 0:
        sl = i / SLICE
        k = slice_ptr[sl] + i - sl * SLICE
        step = SLICE
    return k, step


@wp.kernel
def apply_scalar_sell(
    start: int,
    slice_ptr: wp.array(dtype=int),
    cols: wp.array(dtype=int),
    vals: wp.array(dtype=Any),
    f: wp.array(dtype=Any),
    out: wp.array(dtype=Any),
):
    """Difference-form apply over a sliced-ELL copy of the lists (SELL-32): slice ``s`` holds rows
    ``32 s .. 32 s + 31`` padded to its longest row, entry ``k`` of row ``i`` at
    ``slice_ptr[s] + 32 k + i % 32``. The 32 threads of a warp then read 32 consecutive indices
    and weights per step (coalesced), where CSR rows make each thread read its own row. Padding
    entries hold ``cols = i`` and weight 0, so they add nothing and need no branch."""
    i = wp.tid() + start
    sl = i / SLICE
    fi = f[i]
    acc = fi * type(fi)(0.0)
    p = slice_ptr[sl] + i - sl * SLICE
    end = slice_ptr[sl + 1]
    while p < end:
        acc += vals[p] * (f[cols[p]] - fi)
        p += SLICE
    out[i] = acc


overload_float(
    apply_scalar_sell,
    lambda s, v: [int, wp.array(dtype=int), wp.array(dtype=int), wp.array(dtype=s), wp.array(dtype=s),
                  wp.array(dtype=s)],
)


@wp.kernel
def sell_slice_sizes(start: int, offsets: wp.array(dtype=int), n: int, sizes: wp.array(dtype=int)):
    """``sizes[s]`` = 32 x the longest row of slice ``s`` (its entries in the SELL-32 layout)."""
    s = wp.tid() + start
    w = int(0)
    for i in range(s * SLICE, wp.min(s * SLICE + SLICE, n)):
        w = wp.max(w, offsets[i + 1] - offsets[i])
    sizes[s] = w * SLICE


@wp.func
def sell_row(i: int, n: int, offsets: wp.array(dtype=int)):
    """First CSR entry and length of row ``i`` of the padded slices (length 0 past ``n``)."""
    if i < n:
        return offsets[i], offsets[i + 1] - offsets[i]
    return 0, 0


@wp.kernel
def sell_fill_cols(start: int, offsets: wp.array(dtype=int), indices: wp.array(dtype=int), n: int,
                   slice_ptr: wp.array(dtype=int), cols: wp.array(dtype=int)):
    """Neighbour indices of row ``i`` into its SELL-32 slots (one thread per row of the padded
    slices); slots past the row's length point at the row itself (its weight is 0)."""
    i = wp.tid() + start
    sl = i / SLICE
    k0, length = sell_row(i, n, offsets)
    m = int(0)
    for q in range(slice_ptr[sl] + i - sl * SLICE, slice_ptr[sl + 1], SLICE):
        if m < length:
            cols[q] = indices[k0 + m]
        else:
            cols[q] = wp.min(i, n - 1)
        m += 1


@wp.kernel
def sell_fill_all(start: int, offsets: wp.array(dtype=int), W: wp.array2d(dtype=Any), n: int,
                  slice_ptr: wp.array(dtype=int), vals: wp.array2d(dtype=Any)):
    """Every column of the CSR weights into the SELL-32 slots, ``vals[c, slot]`` (one contiguous
    row per column: a warp's 32 rows read 32 consecutive weights of a column; 0 past a row's length)."""
    i = wp.tid() + start
    sl = i / SLICE
    k0, length = sell_row(i, n, offsets)
    m = int(0)
    for q in range(slice_ptr[sl] + i - sl * SLICE, slice_ptr[sl + 1], SLICE):
        for c in range(vals.shape[0]):
            if m < length:
                vals[c, q] = W[k0 + m, c]
            else:
                vals[c, q] = type(vals[c, q])(0.0)
        m += 1


overload_float(
    sell_fill_all,
    lambda s, v: [int, wp.array(dtype=int), wp.array2d(dtype=s), int, wp.array(dtype=int), wp.array2d(dtype=s)],
)


@wp.kernel
def apply_gradient(
    start: int,
    offsets: wp.array(dtype=int),
    slice_ptr: wp.array(dtype=int),
    indices: wp.array(dtype=int),
    W: wp.array2d(dtype=Any),
    col: int,
    dim: int,
    f: wp.array(dtype=Any),
    out: wp.array(dtype=Any),
):
    """Gradient of a scalar: columns ``col .. col + dim - 1`` hold d/dx, d/dy (, d/dz); difference
    form, so the self weights are not read. Rows as :func:`row_start` walks them (CSR lists or
    the SELL-32 copy, ``Operator.rows()``)."""
    i = wp.tid() + start
    fi = f[i]
    g = type(out[i])()
    k, dk = row_start(i, offsets, slice_ptr)
    m = offsets[i + 1] - offsets[i]
    while m > 0:  # x, y unrolled, z if 3D: a range(dim) loop per entry cost 2x on the CPU
        df = f[indices[k]] - fi
        g[0] = g[0] + W[k, col] * df
        g[1] = g[1] + W[k, col + 1] * df
        if dim == 3:
            g[2] = g[2] + W[k, col + 2] * df
        k += dk
        m -= 1
    out[i] = g


overload_float(
    apply_gradient,
    lambda s, v: [int, *[wp.array(dtype=int)] * 3, wp.array2d(dtype=s), int,
                  int, wp.array(dtype=s), wp.array(dtype=v)],
)


@wp.func
def jacobian_column(J: Any, b: int, w: Any, vj: Any):
    """``J[:, b] += w vj`` (column ``b`` of the velocity gradient)."""
    for a in range(3):
        J[a, b] = J[a, b] + w * vj[a]
    return J


@wp.kernel
def apply_jacobian(
    start: int,
    offsets: wp.array(dtype=int),
    slice_ptr: wp.array(dtype=int),
    indices: wp.array(dtype=int),
    W: wp.array2d(dtype=Any),
    col: int,
    dim: int,
    v: wp.array(dtype=Any),
    out: wp.array(dtype=Any),
):
    """Velocity-gradient tensor ``out_i[a, b] = d v_a / d x_b`` of a vec3 field, difference form
    (``jacobian_divergence`` and ``jacobian_curl`` read divergence and curl from it); rows as in
    :func:`apply_gradient`."""
    i = wp.tid() + start
    J = type(out[i])()
    vi = v[i]
    k, dk = row_start(i, offsets, slice_ptr)
    m = offsets[i + 1] - offsets[i]
    while m > 0:
        vj = v[indices[k]] - vi
        J = jacobian_column(J, 0, W[k, col], vj)
        J = jacobian_column(J, 1, W[k, col + 1], vj)
        if dim == 3:
            J = jacobian_column(J, 2, W[k, col + 2], vj)
        k += dk
        m -= 1
    out[i] = J


overload_float(
    apply_jacobian,
    lambda s, v: [int, *[wp.array(dtype=int)] * 3, wp.array2d(dtype=s), int,
                  int, wp.array(dtype=v), wp.array(dtype=wp.types.matrix(shape=(3, 3), dtype=s))],
)


@wp.kernel
def jacobian_divergence(start: int, J: wp.array(dtype=Any), dim: int, out: wp.array(dtype=Any)):
    """``div v = trace(J)`` over the first ``dim`` axes."""
    i = wp.tid() + start
    Ji = J[i]
    s = Ji[0, 0]
    for a in range(1, dim):
        s += Ji[a, a]
    out[i] = s


@wp.kernel
def jacobian_curl(start: int, J: wp.array(dtype=Any), out: wp.array(dtype=Any)):
    """``curl v = (dvz/dy - dvy/dz, dvx/dz - dvz/dx, dvy/dx - dvx/dy)``."""
    i = wp.tid() + start
    Ji = J[i]
    out[i] = type(out[i])(Ji[2, 1] - Ji[1, 2], Ji[0, 2] - Ji[2, 0], Ji[1, 0] - Ji[0, 1])


for _s, _v in ((wp.float32, wp.vec3f), (wp.float64, wp.vec3d)):
    _m = wp.types.matrix(shape=(3, 3), dtype=_s)
    wp.overload(jacobian_divergence, [int, wp.array(dtype=_m), int, wp.array(dtype=_s)])
    wp.overload(jacobian_curl, [int, wp.array(dtype=_m), wp.array(dtype=_v)])


@wp.kernel
def widen_vec3(start: int, src: wp.array(dtype=wp.vec3f), dst: wp.array(dtype=wp.vec3d)):
    """float32 positions -> float64, for building weights in float64."""
    i = wp.tid() + start
    s = src[i]
    dst[i] = wp.vec3d(wp.float64(s[0]), wp.float64(s[1]), wp.float64(s[2]))


@wp.kernel
def narrow_rows(start: int, src: wp.array2d(dtype=wp.float64), dst: wp.array2d(dtype=wp.float32)):
    """float64 weights -> the float32 storage of a float32 scene."""
    i = wp.tid() + start
    for c in range(src.shape[1]):
        dst[i, c] = wp.float32(src[i, c])


@wp.kernel
def copy_listed_rows(start: int, rows: wp.array(dtype=int), offsets: wp.array(dtype=int),
                     slice_ptr: wp.array(dtype=int), src: wp.array2d(dtype=wp.float64),
                     dst: wp.array2d(dtype=Any), src_self: wp.array2d(dtype=wp.float64),
                     dst_self: wp.array2d(dtype=Any)):
    """The rebuilt stencils' float64 CSR weights -> the kept ones, in the scene's precision (CSR,
    or the SELL-32 copy with ``slice_ptr``: :func:`row_start`), the other rows untouched."""
    r = rows[wp.tid() + start]
    k = offsets[r]
    k_end = offsets[r + 1]
    d, step = row_start(r, offsets, slice_ptr)
    nc = src.shape[1]
    for c in range(nc):
        dst_self[r, c] = type(dst_self[r, c])(src_self[r, c])
    while k < k_end:
        for c in range(nc):
            dst[d, c] = type(dst[d, c])(src[k, c])
        k += 1
        d += step


overload_float(
    copy_listed_rows,
    lambda s, v: [int, wp.array(dtype=int), wp.array(dtype=int), wp.array(dtype=int), wp.array2d(dtype=wp.float64),
                  wp.array2d(dtype=s), wp.array2d(dtype=wp.float64), wp.array2d(dtype=s)],
)


@wp.kernel
def sell_to_csr(start: int, offsets: wp.array(dtype=int), slice_ptr: wp.array(dtype=int),
                vals: wp.array2d(dtype=Any), W: wp.array2d(dtype=Any)):
    """The CSR weights back from the SELL-32 copy (``vals[slot, c]``), for readers that want CSR."""
    i = wp.tid() + start
    k = offsets[i]
    k_end = offsets[i + 1]
    d, step = row_start(i, offsets, slice_ptr)
    while k < k_end:
        for c in range(W.shape[1]):
            W[k, c] = vals[d, c]
        k += 1
        d += step


overload_float(
    sell_to_csr,
    lambda s, v: [int, wp.array(dtype=int), wp.array(dtype=int), wp.array2d(dtype=s), wp.array2d(dtype=s)],
)


@wp.kernel
def apply_value_sell(
    start: int,
    slice_ptr: wp.array(dtype=int),
    cols: wp.array(dtype=int),
    vals: wp.array(dtype=Any),
    ws: wp.array(dtype=Any),
    f: wp.array(dtype=Any),
    out: wp.array(dtype=Any),
):
    """``out_i = ws_i f_i + sum_k w_ik f_{j_k}`` (values, :func:`apply_scalar`'s other form)
    over the SELL-32 copy: the CSR terms in the CSR order, then the padding's ``0 f_i``."""
    i = wp.tid() + start
    sl = i / SLICE
    acc = ws[i] * f[i]
    p = slice_ptr[sl] + i - sl * SLICE
    end = slice_ptr[sl + 1]
    while p < end:
        acc += vals[p] * f[cols[p]]
        p += SLICE
    out[i] = acc


overload_float(
    apply_value_sell,
    lambda s, v: [int, wp.array(dtype=int), wp.array(dtype=int), wp.array(dtype=s), wp.array(dtype=s),
                  wp.array(dtype=s), wp.array(dtype=s)],
)
