"""Local RBF-FD stencil weights with polynomial augmentation (built in float64).

Stencil of point i: i itself and its neighbours within R, coordinates s = (x - x_i) / R. For a
linear operator L the weights w and multipliers lambda solve the saddle-point system
    [ Phi  P ] [ w      ]   [ L phi(|s - s_j|) at s = 0 ]
    [ P^T  0 ] [ lambda ] = [ L p(s) at s = 0           ],   Phi_jk = phi(|s_j - s_k|), P_jl = p_l(s_j),
one right-hand side per requested component, solved by LU with partial pivoting in a global
workspace (``linalg.lu_solve_inplace``): the system is (m + q) square with m ~ 20-50 stencil
points and q = 1, 3/4 or 6/10 monomials. Radial derivatives: with d = x_i - x_j, r = |d|,
grad phi = phi'(r) d / r; d2 phi / dx_a dx_b = (phi'' - phi'/r) d_a d_b / r^2 + (phi'/r) delta_ab.
"""

import warp as wp

from .common import min_image
from .flags import FLAG_SINGULAR
from .linalg import lu_solve_inplace
from .stencil import D_XX, D_XY, D_XZ, D_YY, D_YZ, D_ZZ, GRAD_X, GRAD_Y, GRAD_Z, LAPLACIAN, VALUE, clear_row

RBF_PHS3 = 0  # r^3
RBF_PHS5 = 1  # r^5
RBF_TPS = 2  # r^2 log r (thin-plate spline; its Laplacian is singular at r = 0)
RBF_TPS4 = 3  # r^4 log r
RBF_GAUSSIAN = 4  # exp(-(eps r)^2)
RBF_MQ = 5  # sqrt(1 + (eps r)^2)
RBF_IMQ = 6  # 1 / sqrt(1 + (eps r)^2)


@wp.func
def rbf_phi(kind: int, r: wp.float64, eps: wp.float64):
    e2 = eps * eps
    v = wp.float64(0.0)
    if kind == RBF_PHS3:
        v = r * r * r
    elif kind == RBF_PHS5:
        v = r * r * r * r * r
    elif kind == RBF_TPS:
        if r > wp.float64(0.0):
            v = r * r * wp.log(r)
    elif kind == RBF_TPS4:
        if r > wp.float64(0.0):
            v = r * r * r * r * wp.log(r)
    elif kind == RBF_GAUSSIAN:
        v = wp.exp(-e2 * r * r)
    elif kind == RBF_MQ:
        v = wp.sqrt(wp.float64(1.0) + e2 * r * r)
    elif kind == RBF_IMQ:
        v = wp.float64(1.0) / wp.sqrt(wp.float64(1.0) + e2 * r * r)
    return v


@wp.func
def rbf_d1_over_r(kind: int, r: wp.float64, eps: wp.float64):
    """phi'(r) / r, with its finite limit at r = 0 (the TPS limit is infinite; 0 is returned and
    the host refuses second derivatives with it)."""
    e2 = eps * eps
    one = wp.float64(1.0)
    v = wp.float64(0.0)
    if kind == RBF_PHS3:
        v = wp.float64(3.0) * r
    elif kind == RBF_PHS5:
        v = wp.float64(5.0) * r * r * r
    elif kind == RBF_TPS:
        if r > wp.float64(0.0):
            v = wp.float64(2.0) * wp.log(r) + one
    elif kind == RBF_TPS4:
        if r > wp.float64(0.0):
            v = r * r * (wp.float64(4.0) * wp.log(r) + one)
    elif kind == RBF_GAUSSIAN:
        v = wp.float64(-2.0) * e2 * wp.exp(-e2 * r * r)
    elif kind == RBF_MQ:
        v = e2 / wp.sqrt(one + e2 * r * r)
    elif kind == RBF_IMQ:
        p = one / wp.sqrt(one + e2 * r * r)
        v = -e2 * p * p * p
    return v


@wp.func
def rbf_d2(kind: int, r: wp.float64, eps: wp.float64):
    """phi''(r)."""
    e2 = eps * eps
    one = wp.float64(1.0)
    v = wp.float64(0.0)
    if kind == RBF_PHS3:
        v = wp.float64(6.0) * r
    elif kind == RBF_PHS5:
        v = wp.float64(20.0) * r * r * r
    elif kind == RBF_TPS:
        if r > wp.float64(0.0):
            v = wp.float64(2.0) * wp.log(r) + wp.float64(3.0)
    elif kind == RBF_TPS4:
        if r > wp.float64(0.0):
            v = r * r * (wp.float64(12.0) * wp.log(r) + wp.float64(7.0))
    elif kind == RBF_GAUSSIAN:
        v = (wp.float64(4.0) * e2 * e2 * r * r - wp.float64(2.0) * e2) * wp.exp(-e2 * r * r)
    elif kind == RBF_MQ:
        p = one / wp.sqrt(one + e2 * r * r)
        v = e2 * p * p * p
    elif kind == RBF_IMQ:
        p = one / wp.sqrt(one + e2 * r * r)
        v = e2 * p * p * p * p * p * (wp.float64(2.0) * e2 * r * r - one)
    return v


@wp.func
def n_monomials(dim: int, degree: int):
    n = 1
    if degree >= 1:
        n += dim
    if degree >= 2:
        n += dim * (dim + 1) // 2
    return n


@wp.func
def monomial(l: int, s: wp.vec3d, dim: int):
    """Monomial l of [1, s_x, s_y, (s_z), s_x^2, s_y^2, (s_z^2), s_x s_y, (s_x s_z, s_y s_z)]."""
    v = wp.float64(1.0)
    if l >= 1 and l <= dim:
        v = s[l - 1]
    elif l > dim and l <= 2 * dim:
        v = s[l - dim - 1] * s[l - dim - 1]
    elif l == 2 * dim + 1:
        v = s[0] * s[1]
    elif l == 2 * dim + 2:
        v = s[0] * s[2]
    elif l == 2 * dim + 3:
        v = s[1] * s[2]
    return v


@wp.func
def monomial_op(l: int, comp: int, dim: int):
    """Component ``comp`` of the operator applied to monomial l at s = 0 (scaled units)."""
    v = wp.float64(0.0)
    if comp == VALUE:
        if l == 0:
            v = wp.float64(1.0)
    elif comp == GRAD_X or comp == GRAD_Y or comp == GRAD_Z:
        if l == comp - GRAD_X + 1:
            v = wp.float64(1.0)
    elif comp == LAPLACIAN:
        if l > dim and l <= 2 * dim:
            v = wp.float64(2.0)
    elif comp == D_XX or comp == D_YY or comp == D_ZZ:
        if l == dim + 1 + comp - D_XX:
            v = wp.float64(2.0)
    elif comp == D_XY:
        if l == 2 * dim + 1:
            v = wp.float64(1.0)
    elif comp == D_XZ:
        if l == 2 * dim + 2:
            v = wp.float64(1.0)
    elif comp == D_YZ:
        if l == 2 * dim + 3:
            v = wp.float64(1.0)
    return v


@wp.func
def rbf_op(kind: int, comp: int, d: wp.vec3d, eps: wp.float64, dim: int):
    """Component ``comp`` of the operator applied to phi(|x - x_j|) at x = x_i, d = s_i - s_j."""
    r = wp.length(d)
    v = wp.float64(0.0)
    g = rbf_d1_over_r(kind, r, eps)
    if comp == VALUE:
        v = rbf_phi(kind, r, eps)
    elif comp == GRAD_X or comp == GRAD_Y or comp == GRAD_Z:
        v = g * d[comp - GRAD_X]
    elif comp == LAPLACIAN:
        v = rbf_d2(kind, r, eps) + wp.float64(dim - 1) * g
    else:
        a = int(0)
        b = int(0)
        if comp == D_YY:
            a = 1
            b = 1
        elif comp == D_ZZ:
            a = 2
            b = 2
        elif comp == D_XY:
            b = 1
        elif comp == D_XZ:
            b = 2
        elif comp == D_YZ:
            a = 1
            b = 2
        if a == b:
            v = g
        if r > wp.float64(0.0):
            v += (rbf_d2(kind, r, eps) - g) * d[a] * d[b] / (r * r)
    return v


@wp.func
def stencil_node(i: int, s: int, offsets: wp.array(dtype=int), indices: wp.array(dtype=int),
                 sel: wp.array(dtype=int), base: int):
    """Particle index of stencil node s (0 = i itself, then the selected neighbours)."""
    j = i
    if s > 0:
        j = indices[sel[base + s - 1]]
    return j


@wp.kernel
def rbf_weights(
    start: int,
    rows: wp.array(dtype=int),
    chunk_start: int,
    offsets: wp.array(dtype=int),
    indices: wp.array(dtype=int),
    x: wp.array(dtype=wp.vec3d),
    support: wp.float64,
    period: wp.vec3d,
    dim: int,
    kind: int,
    eps: wp.float64,
    degree: int,
    comps: wp.array(dtype=int),
    cols: wp.array(dtype=int),
    nmax: int,
    sel: wp.array(dtype=int),
    work: wp.array(dtype=wp.float64),
    rhs: wp.array(dtype=wp.float64),
    W: wp.array2d(dtype=wp.float64),
    Ws: wp.array2d(dtype=wp.float64),
    status: wp.array(dtype=int),
    flags: wp.array(dtype=int),
):
    """One thread per row; row ``rows[r]`` of the chunk starting at ``chunk_start`` owns
    workspace slot ``r - chunk_start``."""
    r_ = wp.tid() + start
    i = rows[r_]
    t = r_ - chunk_start
    clear_row(i, offsets, W, Ws)
    xi = x[i]
    inv_r = wp.float64(1.0) / support
    q = n_monomials(dim, degree)
    base = t * nmax
    # stencil: i, then the CSR entries within R (their positions k are kept in sel)
    m = int(1)
    for k in range(offsets[i], offsets[i + 1]):
        if wp.length(min_image(x[indices[k]] - xi, period)) < support and m + q < nmax:
            sel[base + m - 1] = k
            m += 1
    n = m + q
    nrhs = comps.shape[0]
    wo = t * nmax * nmax
    ro = t * nmax * nrhs
    for a in range(m):
        sa = min_image(x[stencil_node(i, a, offsets, indices, sel, base)] - xi, period) * inv_r
        for b in range(m):
            sb = min_image(x[stencil_node(i, b, offsets, indices, sel, base)] - xi, period) * inv_r
            work[wo + a * n + b] = rbf_phi(kind, wp.length(sa - sb), eps)
        for l in range(q):
            pv = monomial(l, sa, dim)
            work[wo + a * n + m + l] = pv
            work[wo + (m + l) * n + a] = pv
        for c in range(nrhs):
            rhs[ro + a * nrhs + c] = rbf_op(kind, comps[c], -sa, eps, dim)
    for l in range(q):
        for l2 in range(q):
            work[wo + (m + l) * n + m + l2] = wp.float64(0.0)
        for c in range(nrhs):
            rhs[ro + (m + l) * nrhs + c] = monomial_op(l, comps[c], dim)
    ok = lu_solve_inplace(work, wo, n, rhs, ro, nrhs)
    if not ok:
        status[i] = 1
        wp.atomic_or(flags, 0, FLAG_SINGULAR)
        return
    status[i] = 0
    for c in range(nrhs):
        comp = comps[c]
        scale = wp.float64(1.0)
        if comp >= GRAD_X and comp <= GRAD_Z:
            scale = inv_r
        elif comp >= LAPLACIAN:
            scale = inv_r * inv_r
        col = cols[comp]
        Ws[i, col] = rhs[ro + c] * scale
        for a in range(1, m):
            W[sel[base + a - 1], col] = rhs[ro + a * nrhs + c] * scale
