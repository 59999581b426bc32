"""Kernels shared by the field models on points: boundary rows, finite-value watch, axpy.

Boundary conditions are imposed on the boundary points' values: the Robin row
``a u_i + b du/dn_i = g_i`` with ``du/dn_i = sum_k wn_k (u_k - u_i)`` (``wn_k = n_i . grad
weights``, difference form) solved for u_i gives ``u_i = (g_i - b sum_k wn_k u_k) / (a - b
sum_k wn_k)``; Dirichlet is a = 1, b = 0; Neumann a = 0, b = 1.
"""

from typing import Any

import warp as wp

from .common import SCALARS, VEC3, overload_float
from .stencil import row_start


@wp.func
def _normal_weight(W: wp.array2d(dtype=Any), k: int, cx: int, cy: int, cz: int, dim: int, n: Any):
    w = n[0] * W[k, cx] + n[1] * W[k, cy]
    if dim == 3:
        w += n[2] * W[k, cz]
    return w


@wp.kernel
def robin_values(
    start: int,
    rows: wp.array(dtype=int),
    a: wp.array(dtype=Any),
    b: wp.array(dtype=Any),
    g: wp.array(dtype=Any),
    offsets: wp.array(dtype=int),
    slice_ptr: wp.array(dtype=int),
    indices: wp.array(dtype=int),
    W: wp.array2d(dtype=Any),
    cx: int,
    cy: int,
    cz: int,
    dim: int,
    normals: wp.array(dtype=Any),
    u: wp.array(dtype=Any),
    u_new: wp.array(dtype=Any),
):
    """u_new[r] = the value at boundary row r = rows[r] satisfying its Robin condition, from the
    current neighbour values (Jacobi: ``u`` is only read). The rows are ``Operator.rows()``: CSR,
    or the SELL-32 copy with ``slice_ptr`` (the same terms in the same order)."""
    r = wp.tid() + start
    i = rows[r]
    acc = a[r] - a[r]
    s = acc
    if b[r] != acc:
        n = normals[i]
        m = offsets[i + 1] - offsets[i]
        k, step = row_start(i, offsets, slice_ptr)
        while m > 0:
            wn = _normal_weight(W, k, cx, cy, cz, dim, n)
            acc += wn * u[indices[k]]
            s += wn
            k += step
            m -= 1
    u_new[r] = (g[r] - b[r] * acc) / (a[r] - b[r] * s)


@wp.kernel
def normal_weight_sums(
    start: int,
    rows: wp.array(dtype=int),
    offsets: wp.array(dtype=int),
    slice_ptr: wp.array(dtype=int),
    W: wp.array2d(dtype=Any),
    cx: int,
    cy: int,
    cz: int,
    dim: int,
    normals: wp.array(dtype=Any),
    s: wp.array(dtype=Any),
):
    """s[r] = sum_k wn_k of boundary row r (the Robin denominator is a - b s)."""
    r = wp.tid() + start
    i = rows[r]
    n = normals[i]
    acc = W[0, 0] - W[0, 0]
    m = offsets[i + 1] - offsets[i]
    k, step = row_start(i, offsets, slice_ptr)
    while m > 0:
        acc += _normal_weight(W, k, cx, cy, cz, dim, n)
        k += step
        m -= 1
    s[r] = acc


@wp.kernel
def scatter_rows(start: int, rows: wp.array(dtype=int), values: wp.array(dtype=Any), u: wp.array(dtype=Any)):
    r = wp.tid() + start
    u[rows[r]] = values[r]


@wp.kernel
def zero_rows(start: int, rows: wp.array(dtype=int), u: wp.array(dtype=Any)):
    r = wp.tid() + start
    u[rows[r]] = u[rows[r]] - u[rows[r]]


@wp.kernel
def watch_finite(start: int, y: wp.array(dtype=Any), limit: Any, clock: wp.array(dtype=int),
                 first_bad: wp.array(dtype=int)):
    """first_bad[0] = the first step (``clock[0]``, counted on the device so that a replayed graph
    sees it advance) at which some value was NaN, infinite or beyond ``limit`` (atomic min, no
    host sync: read when a frame is written)."""
    i = wp.tid() + start
    v = y[i]
    if not wp.isfinite(v) or wp.abs(v) > limit:
        wp.atomic_min(first_bad, 0, clock[0])


for _s, _v in ((wp.float32, wp.vec3f), (wp.float64, wp.vec3d)):
    _a, _w = wp.array(dtype=_s), wp.array2d(dtype=_s)
    _i = wp.array(dtype=int)
    wp.overload(robin_values, [int, _i, _a, _a, _a, _i, _i, _i, _w, int, int, int, int, wp.array(dtype=_v), _a, _a])
    wp.overload(normal_weight_sums, [int, _i, _i, _i, _w, int, int, int, int, wp.array(dtype=_v), _a])
    wp.overload(watch_finite, [int, _a, _s, _i, _i])
overload_float(scatter_rows, lambda s, v: [int, wp.array(dtype=int), wp.array(dtype=s), wp.array(dtype=s)])
overload_float(zero_rows, lambda s, v: [int, wp.array(dtype=int), wp.array(dtype=s)])


@wp.kernel
def axpy(start: int, a: Any, x: wp.array(dtype=Any), y: wp.array(dtype=Any), out: wp.array(dtype=Any)):
    """out = a x + y."""
    i = wp.tid() + start
    out[i] = a * x[i] + y[i]


@wp.kernel
def scale(start: int, a: Any, x: wp.array(dtype=Any), out: wp.array(dtype=Any)):
    """out = a x."""
    i = wp.tid() + start
    out[i] = a * x[i]


overload_float(axpy, lambda s, v: [int, s, wp.array(dtype=s), wp.array(dtype=s), wp.array(dtype=s)])
overload_float(scale, lambda s, v: [int, s, wp.array(dtype=s), wp.array(dtype=s)])


@wp.kernel
def gather_rows(start: int, order: wp.array(dtype=int), src: wp.array(dtype=Any), dst: wp.array(dtype=Any)):
    """``dst[i] = src[order[i]]``: a permutation as one kernel (a CPU graph capture cannot record
    ``wp.copy`` of an indexed array)."""
    i = wp.tid() + start
    dst[i] = src[order[i]]


# every per-particle dtype a field may have, declared up front: a first reorder of a vec3 field
# after the module was loaded would otherwise add an overload and compile the whole module again
for _t in (wp.float32, wp.float64, wp.vec3f, wp.vec3d, wp.int32):
    wp.overload(gather_rows, [int, wp.array(dtype=int), wp.array(dtype=_t), wp.array(dtype=_t)])


@wp.kernel
def gather_particles(
    start: int,
    order: wp.array(dtype=int),
    x: wp.array(dtype=Any),
    normals: wp.array(dtype=Any),
    tags: wp.array(dtype=int),
    phase: wp.array(dtype=int),
    volume: wp.array(dtype=Any),
    mass: wp.array(dtype=Any),
    perm: wp.array(dtype=int),
    ox: wp.array(dtype=Any),
    onormals: wp.array(dtype=Any),
    otags: wp.array(dtype=int),
    ophase: wp.array(dtype=int),
    ovolume: wp.array(dtype=Any),
    omass: wp.array(dtype=Any),
    operm: wp.array(dtype=int),
):
    """A particle set's arrays permuted in one launch, not one per array: ``o[i] = a[order[i]]``,
    a plain copy where ``order`` is null; arrays passed as null (a set without normals) are
    skipped."""
    i = wp.tid() + start
    j = i
    if order:
        j = order[i]
    ox[i] = x[j]
    operm[i] = perm[j]
    if normals:
        onormals[i] = normals[j]
    if tags:
        otags[i] = tags[j]
    if phase:
        ophase[i] = phase[j]
    if volume:
        ovolume[i] = volume[j]
    if mass:
        omass[i] = mass[j]


def _gather_particles_types(s, v):
    vs, ss, ii = wp.array(dtype=v), wp.array(dtype=s), wp.array(dtype=int)
    return [int, ii, *(2 * [vs, vs, ii, ii, ss, ss, ii])]


# by scalar type: null arguments leave nothing to infer an overload from
GATHER_PARTICLES = {s: wp.overload(gather_particles, _gather_particles_types(s, VEC3[s])) for s in SCALARS}


@wp.kernel
def gather_rows_2d(start: int, order: wp.array(dtype=int), src: wp.array2d(dtype=Any), dst: wp.array2d(dtype=Any)):
    """:func:`gather_rows` of every column of a 2D array."""
    i = wp.tid() + start
    for k in range(src.shape[1]):
        dst[i, k] = src[order[i], k]


for _t in (wp.float32, wp.float64, wp.int32):
    wp.overload(gather_rows_2d, [int, wp.array(dtype=int), wp.array2d(dtype=_t), wp.array2d(dtype=_t)])
