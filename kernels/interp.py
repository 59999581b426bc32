"""Interpolation weights at arbitrary query points (not particles), built in float64.

Weighted least squares about the query point q with the basis centred at q and scaled by the
support radius R: p = [1, s] (order 1) or [1, s, quadratic terms] (order 2), s = (x_j - q) / R;
A = sum_j w_j p_j p_j^T, and the value at q is a_0 = e_0^T A^{-1} sum_j w_j p_j u_j, so
neighbour j's weight is (A^{-1} w_j p_j)_0. Order 0 is the Shepard average w_j / sum_k w_k.
Exact for polynomials of the basis order.
"""

import functools
from typing import Any

import warp as wp

from .common import min_image
from .flags import FLAG_SINGULAR
from .linalg import make_spd_solver
from .smoothing import weight


@functools.lru_cache(maxsize=None)
def make_interp_kernel(dim: int, order: int):
    n = {0: 1, 1: 1 + dim, 2: 1 + dim + dim * (dim + 1) // 2}[order]
    spd = make_spd_solver(n, wp.float64)
    vec, mat, factor, solve = spd.vec, spd.mat, spd.factor, spd.solve

    @wp.func
    def basis(d: wp.vec3d, inv_r: wp.float64):
        s = d * inv_r
        p = vec()
        p[0] = wp.float64(1.0)
        if wp.static(order >= 1):
            for a in range(dim):
                p[1 + a] = s[a]
        if wp.static(order == 2):
            for a in range(dim):
                p[1 + dim + a] = s[a] * s[a]
            p[1 + 2 * dim] = s[0] * s[1]
            if wp.static(dim == 3):
                p[2 + 2 * dim] = s[0] * s[2]
                p[3 + 2 * dim] = s[1] * s[2]
        return p

    @wp.kernel(module="unique")
    def interp_weights(
        start: int,
        offsets: wp.array(dtype=int),
        indices: wp.array(dtype=int),
        q: wp.array(dtype=wp.vec3d),
        x: wp.array(dtype=wp.vec3d),
        support: wp.float64,
        period: wp.vec3d,
        wkind: int,
        wparam: wp.float64,
        out: wp.array(dtype=wp.float64),
        status: wp.array(dtype=int),
        flags: wp.array(dtype=int),
    ):
        i = wp.tid() + start
        qi = q[i]
        inv_r = wp.float64(1.0) / support
        A = mat()
        k = offsets[i]
        k_end = offsets[i + 1]
        while k < k_end:
            d = min_image(x[indices[k]] - qi, period)
            r = wp.length(d)
            if r < support:
                p = basis(d, inv_r)
                A += weight(wkind, r, support, dim, wparam) * wp.outer(p, p)
            k += 1
        L, ok = factor(A)
        status[i] = 0
        if not ok:
            status[i] = 1
            wp.atomic_or(flags, 0, FLAG_SINGULAR)
        k = offsets[i]
        k_end = offsets[i + 1]
        while k < k_end:
            d = min_image(x[indices[k]] - qi, period)
            r = wp.length(d)
            c = wp.float64(0.0)
            if r < support and ok:
                c = solve(L, weight(wkind, r, support, dim, wparam) * basis(d, inv_r))[0]
            out[k] = c
            k += 1

    return interp_weights


@wp.kernel
def apply_rows(
    start: int,
    offsets: wp.array(dtype=int),
    indices: wp.array(dtype=int),
    w: wp.array(dtype=wp.float64),
    f: wp.array(dtype=Any),
    out: wp.array(dtype=wp.float64),
):
    """``out_i = sum_k w_k f_{j_k}`` over row i (f in either precision, summed in float64)."""
    i = wp.tid() + start
    s = wp.float64(0.0)
    k = offsets[i]
    k_end = offsets[i + 1]
    while k < k_end:
        s += w[k] * wp.float64(f[indices[k]])
        k += 1
    out[i] = s


for _s in (wp.float32, wp.float64):
    wp.overload(apply_rows, [int, wp.array(dtype=int), wp.array(dtype=int), wp.array(dtype=wp.float64),
                             wp.array(dtype=_s), wp.array(dtype=wp.float64)])
