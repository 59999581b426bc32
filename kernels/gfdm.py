"""GFDM stencil weights: weighted least-squares Taylor expansion about each point (Benito,
Urena & Gavete 2001), built in float64 with a register Cholesky solve.

Second order: u_j - u_i = p_j . D with the scaled monomials (s = x_ji / R)
  2D  p = [s_x, s_y, s_x^2/2, s_y^2/2, s_x s_y]                                   (5 unknowns)
  3D  p = [s_x, s_y, s_z, s_x^2/2, s_y^2/2, s_z^2/2, s_x s_y, s_x s_z, s_y s_z]   (9 unknowns)
First order keeps the linear terms. Least squares with weights w_j: A = sum_j w_j p_j p_j^T,
D = A^{-1} sum_j w_j p_j (u_j - u_i), so neighbour j's weight for component m is
c_jm = (A^{-1} w_j p_j)_m and the point's own weight is -sum_j c_jm; derivatives are D_m / R
(first) and D_m / R^2 (second). Scaling by R keeps A well conditioned in float32 and float64.
"""

import functools

import warp as wp

from .common import min_image
from .flags import FLAG_SINGULAR
from .linalg import make_spd_solver
from .smoothing import weight
from .stencil import D_XX, D_XY, D_XZ, D_YY, D_YZ, D_ZZ, GRAD_X, GRAD_Y, GRAD_Z, LAPLACIAN, VALUE, clear_row

UNKNOWNS = {(2, 1): 2, (3, 1): 3, (2, 2): 5, (3, 2): 9}


@functools.lru_cache(maxsize=None)
def make_gfdm_kernel(dim: int, order: int):
    """Weights kernel for one (dim, order); see the module docstring."""
    n = UNKNOWNS[(dim, order)]
    spd = make_spd_solver(n, wp.float64)
    vec, mat, factor, solve = spd.vec, spd.mat, spd.factor, spd.solve
    # component -> index in D and its power of 1/R (second derivatives: 2); -1: not provided
    second = {2: (2, 3, -1, 4, -1, -1), 3: (3, 4, 5, 6, 7, 8)}[dim] if order == 2 else (-1,) * 6
    i_xx, i_yy, i_zz, i_xy, i_xz, i_yz = second

    @wp.func
    def monomials(d: wp.vec3d, inv_r: wp.float64):
        s = d * inv_r
        half = wp.float64(0.5)
        p = vec()
        p[0] = s[0]
        p[1] = s[1]
        if wp.static(dim == 3):
            p[2] = s[2]
        if wp.static(order == 2):
            p[i_xx] = half * s[0] * s[0]
            p[i_yy] = half * s[1] * s[1]
            p[i_xy] = s[0] * s[1]
            if wp.static(dim == 3):
                p[i_zz] = half * s[2] * s[2]
                p[i_xz] = s[0] * s[2]
                p[i_yz] = s[1] * s[2]
        return p

    @wp.func
    def put(W: wp.array2d(dtype=wp.float64), k: int, cols: wp.array(dtype=int), comp: int, value: wp.float64):
        c = cols[comp]
        if c >= 0:
            W[k, c] = value

    @wp.kernel(module="unique")
    def gfdm_weights(
        start: int,
        rows: wp.array(dtype=int),
        offsets: wp.array(dtype=int),
        indices: wp.array(dtype=int),
        x: wp.array(dtype=wp.vec3d),
        support: wp.float64,
        period: wp.vec3d,
        wkind: int,
        wparam: wp.float64,
        cols: wp.array(dtype=int),
        W: wp.array2d(dtype=wp.float64),
        Ws: wp.array2d(dtype=wp.float64),
        status: wp.array(dtype=int),
        flags: wp.array(dtype=int),
    ):
        i = rows[wp.tid() + start]
        clear_row(i, offsets, W, Ws)
        xi = x[i]
        inv_r = wp.float64(1.0) / support
        inv_r2 = inv_r * inv_r
        A = mat()
        count = int(0)
        for k in range(offsets[i], offsets[i + 1]):
            d = min_image(x[indices[k]] - xi, period)
            r = wp.length(d)
            if r < support and r > wp.float64(0.0):
                p = monomials(d, inv_r)
                A += weight(wkind, r, support, dim, wparam) * wp.outer(p, p)
                count += 1
        L, ok = factor(A)
        if count < n or not ok:
            status[i] = 1
            wp.atomic_or(flags, 0, FLAG_SINGULAR)
            return
        status[i] = 0
        sx = wp.float64(0.0)
        sy = wp.float64(0.0)
        sz = wp.float64(0.0)
        sxx = wp.float64(0.0)
        syy = wp.float64(0.0)
        szz = wp.float64(0.0)
        sxy = wp.float64(0.0)
        sxz = wp.float64(0.0)
        syz = wp.float64(0.0)
        for k in range(offsets[i], offsets[i + 1]):
            d = min_image(x[indices[k]] - xi, period)
            r = wp.length(d)
            if r < support and r > wp.float64(0.0):
                c = solve(L, weight(wkind, r, support, dim, wparam) * monomials(d, inv_r))
                put(W, k, cols, GRAD_X, c[0] * inv_r)
                put(W, k, cols, GRAD_Y, c[1] * inv_r)
                sx += c[0] * inv_r
                sy += c[1] * inv_r
                if wp.static(dim == 3):
                    put(W, k, cols, GRAD_Z, c[2] * inv_r)
                    sz += c[2] * inv_r
                if wp.static(order == 2):
                    cxx = c[i_xx] * inv_r2
                    cyy = c[i_yy] * inv_r2
                    cxy = c[i_xy] * inv_r2
                    lap = cxx + cyy
                    put(W, k, cols, D_XX, cxx)
                    put(W, k, cols, D_YY, cyy)
                    put(W, k, cols, D_XY, cxy)
                    sxx += cxx
                    syy += cyy
                    sxy += cxy
                    if wp.static(dim == 3):
                        czz = c[i_zz] * inv_r2
                        cxz = c[i_xz] * inv_r2
                        cyz = c[i_yz] * inv_r2
                        lap += czz
                        put(W, k, cols, D_ZZ, czz)
                        put(W, k, cols, D_XZ, cxz)
                        put(W, k, cols, D_YZ, cyz)
                        szz += czz
                        sxz += cxz
                        syz += cyz
                    put(W, k, cols, LAPLACIAN, lap)
        # the point's own weight: D u_i = sum_j c_j (u_j - u_i)
        if cols[VALUE] >= 0:
            Ws[i, cols[VALUE]] = wp.float64(1.0)
        put(Ws, i, cols, GRAD_X, -sx)
        put(Ws, i, cols, GRAD_Y, -sy)
        put(Ws, i, cols, GRAD_Z, -sz)
        put(Ws, i, cols, D_XX, -sxx)
        put(Ws, i, cols, D_YY, -syy)
        put(Ws, i, cols, D_ZZ, -szz)
        put(Ws, i, cols, D_XY, -sxy)
        put(Ws, i, cols, D_XZ, -sxz)
        put(Ws, i, cols, D_YZ, -syz)
        put(Ws, i, cols, LAPLACIAN, -(sxx + syy + szz))

    return gfdm_weights
