"""Normalised SPH stencil weights (built in float64, one thread per particle).

With x_ji = x_j - x_i, V_j the particle volume and grad W_ij = W'(r) x_ij / r (gradient at x_i):
  value        N_ij = V_j W_ij / sum_k V_k W_ik            (Shepard; the sum includes i itself)
  gradient     "renormalized": M_i^{-1} sum_j V_j (u_j - u_i) grad W_ij,
                   M_i = sum_j V_j grad W_ij (x) x_ji  (Bonet & Lok 1999: exact for linear u)
               "difference":   sum_j V_j (u_j - u_i) grad W_ij
               "zero_order":   d sum_j N_ij (u_j - u_i) x_ji / |x_ji|^2
  Laplacian    "taylor":       2 sum_j V_j (u_j - u_i) x_ji . grad W_ij / |x_ji|^2   (Brookshaw 1985)
               "zero_order":   2 d sum_j N_ij (u_j - u_i) / |x_ji|^2
The d and 2d factors make the zero-order forms consistent: for an isotropic normalised kernel
sum_j N_ij x_a x_b / |x|^2 -> delta_ab / d.
"""

import warp as wp

from .common import min_image
from .flags import FLAG_SINGULAR
from .smoothing import grad_w, weight, weight_dr
from .stencil import GRAD_X, LAPLACIAN, VALUE, clear_row

GRAD_RENORMALIZED = 0
GRAD_DIFFERENCE = 1
GRAD_ZERO_ORDER = 2
LAP_TAYLOR = 0
LAP_ZERO_ORDER = 1


@wp.kernel
def sph_weights(
    start: int,
    rows: wp.array(dtype=int),
    offsets: wp.array(dtype=int),
    indices: wp.array(dtype=int),
    x: wp.array(dtype=wp.vec3d),
    vol: wp.array(dtype=wp.float64),
    support: wp.float64,
    period: wp.vec3d,
    dim: int,
    kernel: int,
    grad_form: int,
    lap_form: int,
    cols: wp.array(dtype=int),
    W: wp.array2d(dtype=wp.float64),
    Ws: wp.array2d(dtype=wp.float64),
    flags: wp.array(dtype=int),
):
    i = rows[wp.tid() + start]
    clear_row(i, offsets, W, Ws)
    xi = x[i]
    zero = wp.float64(0.0)
    fd = wp.float64(dim)
    # pass 1: Shepard sum and the renormalisation matrix
    shep = vol[i] * weight(kernel, zero, support, dim, zero)
    M = wp.mat33d()
    for k in range(offsets[i], offsets[i + 1]):
        j = indices[k]
        xji = min_image(x[j] - xi, period)
        r = wp.length(xji)
        if r < support:
            shep += vol[j] * weight(kernel, r, support, dim, zero)
            if r > zero:
                g = grad_w(-xji, weight_dr(kernel, r, support, dim, zero))
                M += vol[j] * wp.outer(g, xji)
    if dim == 2:
        M[2, 2] = wp.float64(1.0)
    Minv = wp.identity(3, dtype=wp.float64)
    if cols[GRAD_X] >= 0 and grad_form == GRAD_RENORMALIZED:
        det = wp.determinant(M)
        scale = M[0, 0] * M[1, 1] * M[2, 2]
        if not (wp.abs(det) > wp.float64(1e-12) * wp.abs(scale)) or scale == zero:
            wp.atomic_or(flags, 0, FLAG_SINGULAR)
        else:
            Minv = wp.inverse(M)
    # pass 2: weights of the requested components
    cv = cols[VALUE]
    cg = cols[GRAD_X]
    cl = cols[LAPLACIAN]
    gself = wp.vec3d()
    lself = zero
    for k in range(offsets[i], offsets[i + 1]):
        j = indices[k]
        xji = min_image(x[j] - xi, period)
        r = wp.length(xji)
        if r < support:
            w = weight(kernel, r, support, dim, zero)
            n_ij = vol[j] * w / shep
            g = grad_w(-xji, weight_dr(kernel, r, support, dim, zero))
            if cv >= 0:
                W[k, cv] = n_ij
            if r == zero:  # a duplicate point carries no derivative information
                continue
            if cg >= 0:
                gw = vol[j] * g
                if grad_form == GRAD_RENORMALIZED:
                    gw = Minv * gw
                elif grad_form == GRAD_ZERO_ORDER:
                    gw = fd * n_ij * xji / (r * r)
                for a in range(dim):
                    W[k, cg + a] = gw[a]
                gself -= gw
            if cl >= 0:
                lw = fd * wp.float64(2.0) * n_ij / (r * r)
                if lap_form == LAP_TAYLOR:
                    lw = wp.float64(2.0) * vol[j] * wp.dot(xji, g) / (r * r)
                W[k, cl] = lw
                lself -= lw
    if cv >= 0:
        Ws[i, cv] = vol[i] * weight(kernel, zero, support, dim, zero) / shep
    if cg >= 0:
        for a in range(dim):
            Ws[i, cg + a] = gself[a]
    if cl >= 0:
        Ws[i, cl] = lself
