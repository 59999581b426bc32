"""Least-squares stencil weights with a complete polynomial basis: LS, WLS and MLS
(Belytschko, Krongauz, Fleming & Organ 1996, "Meshless methods: an overview and recent
developments", CMAME 139), built in float64 with a register Cholesky solve.

Basis (constant term included), centred at x_i and scaled by the support radius R, s = (x - x_i)/R:
  2D  p = [1, s_x, s_y, s_x^2/2, s_y^2/2, s_x s_y]                                       (3 / 6 terms)
  3D  p = [1, s_x, s_y, s_z, s_x^2/2, s_y^2/2, s_z^2/2, s_x s_y, s_x s_z, s_y s_z]       (4 / 10 terms)
The stencil is the point itself (p_i = e_0) and its neighbours within R; w_j = w(|x_j - x_i|)
(``ls``: w_j = 1). The halves make each derivative at s = 0 a single coefficient.

LS / WLS (fixed weights): the fitted polynomial's coefficients are a = A^{-1} sum_j w_j p_j u_j,
A = sum_j w_j p_j p_j^T, so member j's weight for coefficient m is c_jm = (A^{-1} w_j p_j)_m:
value c_j0, first derivatives c_j,1+a / R, second c_j,m / R^2.

MLS (the weight moves with the evaluation point, w_j(x) = w(|x - x_j|)), derivatives by
Belytschko et al. (1996) and their second-order extension, at x = x_i:
  N_j = gamma^T B_j,  B_j = w_j p_j,  A gamma = p,
  A gamma_a = p_a - A_a gamma,            N_j,a = gamma_a^T B_j + gamma^T B_j,a
  A gamma_ab = p_ab - A_a gamma_b - A_b gamma_a - A_ab gamma,
  N_j,ab = gamma_ab^T B_j + gamma_a^T B_j,b + gamma_b^T B_j,a + gamma^T B_j,ab,
with A_a = sum_j w_j,a p_j p_j^T. A_a, A_ab are never formed: only their products with the
gammas, A_a v = sum_j w_j,a (p_j . v) p_j, are accumulated in one pass each, so 3D order 2
keeps ~100 doubles of state instead of nine 10x10 matrices. Derivatives are taken in s
(so every gamma stays O(1)) and divided by R, R^2 at the end. The MLS values equal the WLS
values (same weights); only the derivatives differ (WLS gives the "diffuse" derivatives).

The point's own weight is set from its neighbours' as delta_m0 - sum_j c_jm (the exact weights
reproduce constants), which cancels the rounding of the constant term; ``weight`` gets
dim = 2 because only the SPH kernels depend on it.
"""

import functools

import warp as wp

from .common import min_image
from .flags import FLAG_SINGULAR
from .linalg import make_spd_solver
from .smoothing import WEIGHT_MLS_GAUSSIAN, WEIGHT_QUARTIC, weight, weight_dr
from .stencil import D_XX, D_XY, D_XZ, D_YY, D_YZ, D_ZZ, GRAD_X, LAPLACIAN, N_COMPONENTS, VALUE, clear_row

WEIGHT_UNIT = wp.constant(-1)  # w = 1 inside R: plain least squares ("ls")

TERMS = {(2, 1): 3, (3, 1): 4, (2, 2): 6, (3, 2): 10}

# Second-derivative pairs (a, b) in basis order after the linear terms, and their components.
_PAIRS = {2: ((0, 0), (1, 1), (0, 1)), 3: ((0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2))}
_PAIR_COMP = {2: (D_XX, D_YY, D_XY), 3: (D_XX, D_YY, D_ZZ, D_XY, D_XZ, D_YZ)}


@wp.func
def weight_mls_gaussian_dr2(r: wp.float64, support: wp.float64, alpha: wp.float64):
    """d^2w/dr^2 of :func:`~pntwrks_warp.kernels.smoothing.weight_mls_gaussian`, a = alpha R:
    :math:`(4 r^2/a^4 - 2/a^2)\\, e^{-(r/a)^2} / (1 - e^{-1/\\alpha^2})` for r < R, else 0."""
    d2 = wp.float64(0.0)
    if r < support:
        a2 = alpha * support * alpha * support
        e1 = wp.exp(wp.float64(-1.0) / (alpha * alpha))
        d2 = (wp.float64(4.0) * r * r / a2 - wp.float64(2.0)) / a2 * wp.exp(-r * r / a2) / (wp.float64(1.0) - e1)
    return d2


@wp.func
def weight_quartic_dr2(r: wp.float64, support: wp.float64):
    """d^2w/dr^2 of the quartic :math:`(1-q)^3(1+3q)`: :math:`-12 (1-q)(1-3q) / R^2`."""
    d2 = wp.float64(0.0)
    q = r / support
    if q < wp.float64(1.0):
        d2 = wp.float64(-12.0) * (wp.float64(1.0) - q) * (wp.float64(1.0) - wp.float64(3.0) * q) / (support * support)
    return d2


@wp.func
def stencil_weight(kind: int, r: wp.float64, support: wp.float64, param: wp.float64):
    """w(r): 1 inside R for ``WEIGHT_UNIT``, else :func:`~pntwrks_warp.kernels.smoothing.weight`."""
    w = wp.float64(1.0)
    if kind != WEIGHT_UNIT:
        w = weight(kind, r, support, 2, param)
    return w


@wp.func
def moving_weight(kind: int, d: wp.vec3d, r: wp.float64, support: wp.float64, param: wp.float64):
    """w(|x - x_j|) and its gradient and Hessian in the scaled s = x / R at d = x - x_j:
    grad = R (w'/r) d, Hess = R^2 ((w'' - w'/r) n n^T + (w'/r) I). At r = 0 (the point
    itself) w'/r -> w''(0) and the n n^T term vanishes; the weights have w'(0) = 0."""
    w = weight(kind, r, support, 2, param)
    d2 = wp.float64(0.0)
    if kind == WEIGHT_MLS_GAUSSIAN:
        d2 = weight_mls_gaussian_dr2(r, support, param)
    elif kind == WEIGHT_QUARTIC:
        d2 = weight_quartic_dr2(r, support)
    wr = d2
    n = wp.vec3d()
    if r > wp.float64(0.0):
        wr = weight_dr(kind, r, support, 2, param) / r
        n = d / r
    g = (support * wr) * d
    H = (support * support) * ((d2 - wr) * wp.outer(n, n) + wr * wp.identity(3, dtype=wp.float64))
    return w, g, H


comp_vec = wp.types.vector(N_COMPONENTS, wp.float64)  # one weight per component id


@wp.func
def store(W: wp.array2d(dtype=wp.float64), k: int, cols: wp.array(dtype=int), c: comp_vec):
    # row k gets the requested components only
    for m in range(N_COMPONENTS):
        if cols[m] >= 0:
            W[k, cols[m]] = c[m]


@wp.func
def member(i: int, k: int, first: int, indices: wp.array(dtype=int), x: wp.array(dtype=wp.vec3d), xi: wp.vec3d,
           support: wp.float64, period: wp.vec3d):
    """Stencil member k of row i: k = first is the point itself (offset 0), then the neighbours;
    returns (x_j - x_i, |x_j - x_i|, whether it is used): within R, and not i listed again (lists
    built with include_self)."""
    d = wp.vec3d()
    j = i
    if k > first:
        j = indices[k]
        d = min_image(x[j] - xi, period)
    r = wp.length(d)
    return d, r, r < support and (k == first or j != i)


@functools.lru_cache(maxsize=None)
def make_mls_kernel(dim: int, order: int, moving: bool):
    """Weights kernel for one (dim, order) and WLS/LS (``moving=False``) or MLS; see the module
    docstring. Arguments: ``(start, offsets, indices, x, support, wkind, wparam, cols, W, Ws,
    status, flags)``; ``wkind`` is a ``WEIGHT_*`` id or :data:`WEIGHT_UNIT`."""
    n = TERMS[(dim, order)]
    spd = make_spd_solver(n, wp.float64)
    vec, mat, factor, solve, cond_est = spd.vec, spd.mat, spd.factor, spd.solve, spd.cond_est
    inv_tol = 1.0 / spd.tol
    two = order == 2
    pairs, pair_comps = (_PAIRS[dim], _PAIR_COMP[dim]) if two else (((0, 0),), (D_XX,))  # order 1: unused
    npair = len(pairs)
    ivec = wp.types.vector(npair, int)
    pair_a, pair_b, pair_c = ivec(*[a for a, _ in pairs]), ivec(*[b for _, b in pairs]), ivec(*pair_comps)
    vdim = wp.types.vector(dim, wp.float64)
    vpair = wp.types.vector(npair, wp.float64)
    m1 = wp.types.matrix(shape=(dim, n), dtype=wp.float64)  # one row per direction a
    m2 = wp.types.matrix(shape=(npair, n), dtype=wp.float64)  # one row per pair (a, b)

    @wp.func
    def basis(d: wp.vec3d, inv_r: wp.float64):
        s = d * inv_r
        p = vec()
        p[0] = wp.float64(1.0)
        for a in range(dim):
            p[1 + a] = s[a]
        if wp.static(two):
            for q in range(npair):
                t = s[pair_a[q]] * s[pair_b[q]]
                if pair_a[q] == pair_b[q]:
                    t = wp.float64(0.5) * t
                p[1 + dim + q] = t
        return p

    @wp.func
    def unit(m: int):
        e = vec()
        e[m] = wp.float64(1.0)
        return e

    @wp.func
    def grad_part(g: wp.vec3d):
        v = vdim()
        for a in range(dim):
            v[a] = g[a]
        return v

    @wp.func
    def hess_part(H: wp.mat33d):
        v = vpair()
        for q in range(npair):
            v[q] = H[pair_a[q], pair_b[q]]
        return v

    @wp.kernel(module="unique")
    def mls_weights(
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
        first = offsets[i] - 1  # k = first is the point itself, then its neighbours
        last = offsets[i + 1]
        A = mat()
        count = int(0)
        for k in range(first, last):
            d, r, inside = member(i, k, first, indices, x, xi, support, period)
            if inside:
                p = basis(d, inv_r)
                A += stencil_weight(wkind, r, support, wparam) * wp.outer(p, p)
                count += 1
        L, ok = factor(A)
        if count < n or not ok or not (cond_est(L) < wp.float64(inv_tol)):
            status[i] = 1
            wp.atomic_or(flags, 0, FLAG_SINGULAR)
            return
        status[i] = 0
        need2 = False
        if wp.static(two):
            need2 = cols[LAPLACIAN] >= 0 or cols[D_XX] >= 0
        need1 = need2 or cols[GRAD_X] >= 0
        gam = solve(L, unit(0))  # MLS: gamma = A^-1 p(x_i), p(x_i) = e_0
        G1 = m1()  # MLS: rows gamma_a
        G2 = m2()  # MLS: rows gamma_ab
        if wp.static(moving):
            if need1:
                # A_a gamma and A_ab gamma
                V1 = m1()
                V2 = m2()
                for k in range(first, last):
                    d, r, inside = member(i, k, first, indices, x, xi, support, period)
                    if inside:
                        p = basis(d, inv_r)
                        w, g, H = moving_weight(wkind, -d, r, support, wparam)  # x - x_j = -d
                        pg = wp.dot(p, gam)
                        V1 += wp.outer(grad_part(g), p) * pg
                        if wp.static(two):
                            V2 += wp.outer(hess_part(H), p) * pg
                for a in range(dim):
                    G1[a] = solve(L, unit(1 + a) - V1[a])
                if wp.static(two):
                    if need2:
                        # A_a gamma_b + A_b gamma_a
                        V3 = m2()
                        for k in range(first, last):
                            d, r, inside = member(i, k, first, indices, x, xi, support, period)
                            if inside:
                                p = basis(d, inv_r)
                                w, g, H = moving_weight(wkind, -d, r, support, wparam)
                                pG = G1 * p
                                cq = vpair()
                                for q in range(npair):
                                    cq[q] = g[pair_a[q]] * pG[pair_b[q]] + g[pair_b[q]] * pG[pair_a[q]]
                                V3 += wp.outer(cq, p)
                        for q in range(npair):
                            G2[q] = solve(L, unit(1 + dim + q) - V3[q] - V2[q])
        # Neighbour weights. The point's own weight is then set so that the weights of the value
        # sum to 1 and those of every derivative to 0, as the exact ones do: the same as applying
        # the stencil to u_j - u_i (GFDM), it cancels the rounding of the constant term, which
        # would otherwise grow like kappa(A) eps / R^2 in second derivatives.
        total = comp_vec()
        for k in range(offsets[i], last):
            d, r, inside = member(i, k, first, indices, x, xi, support, period)
            if inside:
                c = comp_vec()
                if wp.static(moving):
                    p = basis(d, inv_r)
                    w, g, H = moving_weight(wkind, -d, r, support, wparam)
                    pg = wp.dot(p, gam)
                    pG = G1 * p
                    c[VALUE] = w * pg
                    for a in range(dim):
                        c[GRAD_X + a] = (w * pG[a] + g[a] * pg) * inv_r
                    if wp.static(two):
                        pH = G2 * p
                        for q in range(npair):
                            qa = pair_a[q]
                            qb = pair_b[q]
                            nq = w * pH[q] + g[qb] * pG[qa] + g[qa] * pG[qb] + H[qa, qb] * pg
                            c[pair_c[q]] = nq * inv_r * inv_r
                else:
                    a_j = solve(L, stencil_weight(wkind, r, support, wparam) * basis(d, inv_r))
                    c[VALUE] = a_j[0]
                    for a in range(dim):
                        c[GRAD_X + a] = a_j[1 + a] * inv_r
                    if wp.static(two):
                        for q in range(npair):
                            c[pair_c[q]] = a_j[1 + dim + q] * inv_r * inv_r
                if wp.static(two):
                    c[LAPLACIAN] = c[D_XX] + c[D_YY] + c[D_ZZ]
                store(W, k, cols, c)
                total += c
        total[VALUE] = total[VALUE] - wp.float64(1.0)
        store(Ws, i, cols, -total)

    return mls_weights


@wp.kernel
def copy_second_derivatives(start: int, rows: wp.array(dtype=int), offsets: wp.array(dtype=int),
                            cols: wp.array(dtype=int), src: wp.array2d(dtype=wp.float64),
                            src_s: wp.array2d(dtype=wp.float64), W: wp.array2d(dtype=wp.float64),
                            Ws: wp.array2d(dtype=wp.float64)):
    """The Laplacian and Hessian columns of the listed rows from ``src`` / ``src_s`` into ``W`` /
    ``Ws`` (the WLS fallback of :class:`~pntwrks_warp.operators.mls.OperatorMLS`)."""
    i = rows[wp.tid() + start]
    for m in range(N_COMPONENTS):
        c = cols[m]
        if c >= 0 and (m == LAPLACIAN or m == D_XX or m == D_YY or m == D_ZZ or m == D_XY or m == D_XZ
                       or m == D_YZ):
            for k in range(offsets[i], offsets[i + 1]):
                W[k, c] = src[k, c]
            Ws[i, c] = src_s[i, c]
