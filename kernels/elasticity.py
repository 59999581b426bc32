"""Linear elasticity (Navier-Cauchy, small strain) on fixed points: the GFDM terms, the traction
rows, velocity-Verlet stages and the stress.

    rho u_tt = (lam + mu) grad(div u) + mu lap u + b

Displacements are three component arrays ``ux, uy, uz`` (2D: ``uz`` stands in as ``ux`` and is
neither read nor written). Second derivatives come from the operator's Hessian columns
(``c_xx .. c_yz``), gradients from its gradient columns (``cg .. cg + dim - 1``); every stencil
sum is in the difference form ``sum_k w_k (f_j - f_i)`` (see :mod:`kernels.stencil`).
Every kernel takes ``start`` first (items ``start + tid``), for :func:`pntwrks_warp.runtime.launch`.
"""

from typing import Any

import warp as wp

from .common import overload_float
from .stencil import row_start


@wp.func
def _hess(W: wp.array2d(dtype=Any), k: int, c_xx: int, c_yy: int, c_zz: int, c_xy: int, c_xz: int, c_yz: int,
          dim: int):
    """Row k's second-derivative weights as a symmetric 3x3 matrix (2D: z row and column 0)."""
    zero = W[k, c_xx] * type(W[k, c_xx])(0.0)
    zz = zero
    xz = zero
    yz = zero
    if dim == 3:
        zz = W[k, c_zz]
        xz = W[k, c_xz]
        yz = W[k, c_yz]
    xy = W[k, c_xy]
    return wp.matrix(W[k, c_xx], xy, xz, xy, W[k, c_yy], yz, xz, yz, zz, shape=(3, 3))


@wp.kernel
def elastic_acceleration(
    start: int,
    offsets: wp.array(dtype=int),
    slice_ptr: wp.array(dtype=int),
    indices: wp.array(dtype=int),
    W: wp.array2d(dtype=Any),
    c_xx: int,
    c_yy: int,
    c_zz: int,
    c_xy: int,
    c_xz: int,
    c_yz: int,
    dim: int,
    ux: wp.array(dtype=Any),
    uy: wp.array(dtype=Any),
    uz: wp.array(dtype=Any),
    lam_mu: Any,
    mu: Any,
    inv_rho: Any,
    body: Any,
    is_bc: wp.array(dtype=int),
    ax: wp.array(dtype=Any),
    ay: wp.array(dtype=Any),
    az: wp.array(dtype=Any),
):
    """``a_i = [mu lap u + (lam + mu) grad(div u)]_i / rho + body / rho`` inside; 0 on boundary
    rows (``is_bc``: their displacement is set by the conditions, not integrated). With H the
    Hessian weights of entry k and du = u_j - u_i: ``sum_k mu tr(H) du + (lam + mu) H du``."""
    i = wp.tid() + start
    zero = ux[i] - ux[i]
    uzi = zero
    if dim == 3:
        uzi = uz[i]
    ui = wp.vector(ux[i], uy[i], uzi)
    acc = ui * zero
    if is_bc[i] == 0:
        lap = acc
        gd = acc
        k, dk = row_start(i, offsets, slice_ptr)
        left = offsets[i + 1] - offsets[i]
        while left > 0:
            left -= 1
            j = indices[k]
            uzj = zero
            if dim == 3:
                uzj = uz[j]
            du = wp.vector(ux[j], uy[j], uzj) - ui
            H = _hess(W, k, c_xx, c_yy, c_zz, c_xy, c_xz, c_yz, dim)
            lap += wp.trace(H) * du
            gd += H * du
            k += dk
        acc = inv_rho * (mu * lap + lam_mu * gd + body)
    ax[i] = acc[0]
    ay[i] = acc[1]
    if dim == 3:
        az[i] = acc[2]


overload_float(
    elastic_acceleration,
    lambda s, v: [int, *[wp.array(dtype=int)] * 3, wp.array2d(dtype=s), *[int] * 7, *[wp.array(dtype=s)] * 3,
                  s, s, s, v, wp.array(dtype=int), *[wp.array(dtype=s)] * 3],
)


@wp.func
def displacement_gradient(
    i: int,
    offsets: wp.array(dtype=int),
    slice_ptr: wp.array(dtype=int),
    indices: wp.array(dtype=int),
    W: wp.array2d(dtype=Any),
    cg: int,
    dim: int,
    ux: wp.array(dtype=Any),
    uy: wp.array(dtype=Any),
    uz: wp.array(dtype=Any),
):
    """``(G, s)``: G[a, b] = d u_a / d x_b at point i and s = sum_k grad w_k (the self weight of
    the gradient is -s: d G / d u_i = -s per component, what the traction rows solve with)."""
    zero = ux[i] - ux[i]
    uzi = zero
    if dim == 3:
        uzi = uz[i]
    ui = wp.vector(ux[i], uy[i], uzi)
    G = wp.outer(ui, ui) * zero
    s = ui * zero
    k, dk = row_start(i, offsets, slice_ptr)
    left = offsets[i + 1] - offsets[i]
    while left > 0:
        left -= 1
        j = indices[k]
        uzj = zero
        wz = zero
        if dim == 3:
            uzj = uz[j]
            wz = W[k, cg + 2]
        w = wp.vector(W[k, cg], W[k, cg + 1], wz)
        G += wp.outer(wp.vector(ux[j], uy[j], uzj) - ui, w)
        s += w
        k += dk
    return G, s


@wp.func
def stress_of(G: Any, lam: Any, mu: Any):
    """sigma = lam tr(eps) I + 2 mu eps, eps = (G + G^T)/2 (G = grad u)."""
    eps = type(lam)(0.5) * (G + wp.transpose(G))
    return lam * wp.trace(eps) * wp.identity(n=3, dtype=type(lam)) + type(lam)(2.0) * mu * eps


@wp.kernel
def traction_rows(
    start: int,
    rows: wp.array(dtype=int),
    offsets: wp.array(dtype=int),
    slice_ptr: wp.array(dtype=int),
    indices: wp.array(dtype=int),
    W: wp.array2d(dtype=Any),
    cg: int,
    dim: int,
    ux: wp.array(dtype=Any),
    uy: wp.array(dtype=Any),
    uz: wp.array(dtype=Any),
    normals: wp.array(dtype=Any),
    dmask: wp.array(dtype=int),
    target: wp.array(dtype=Any),
    lam: Any,
    mu: Any,
    relax: Any,
    out: wp.array(dtype=Any),
    residual: wp.array(dtype=Any),
):
    """One Jacobi update of boundary point ``i = rows[t]``: component a with bit a of ``dmask[i]``
    set takes the displacement ``target[i][a]``; the others solve the traction rows
    ``(sigma(u) n)_a = target[i][a]`` for u_i with the neighbours held. The traction is affine
    in u_i with ``d t / d u_i = M = -lam n s^T - mu (n . s) I - mu s n^T`` (s = sum of the gradient
    weights), so ``u_i += M'^{-1} r`` with M' = M on traction rows, identity rows on displacement
    ones, r the rows' residuals; the traction components' change is scaled by ``relax`` (damped
    Jacobi: plain Jacobi stagnated on 3D boxes). ``residual[t]`` = max |r_a| before the update."""
    t = wp.tid() + start
    i = rows[t]
    G, s = displacement_gradient(i, offsets, slice_ptr, indices, W, cg, dim, ux, uy, uz)
    zero = lam - lam
    one = type(lam)(1.0)
    n = normals[i]
    sig = stress_of(G, lam, mu)
    tr = sig * n
    M = -lam * wp.outer(n, s) - mu * wp.dot(n, s) * wp.identity(n=3, dtype=type(lam)) - mu * wp.outer(s, n)
    uzi = zero
    if dim == 3:
        uzi = uz[i]
    ui = wp.vector(ux[i], uy[i], uzi)
    r = ui * zero
    g = target[i]
    m = dmask[i]
    worst = zero
    for a in range(3):
        if a >= dim or (m & (1 << a)) != 0:
            for c in range(3):
                M[a, c] = zero
            M[a, a] = one
            if a < dim:
                r[a] = g[a] - ui[a]
        else:
            r[a] = g[a] - tr[a]
        worst = wp.max(worst, wp.abs(r[a]))
    d = wp.inverse(M) * r
    for a in range(3):
        if a < dim and (m & (1 << a)) == 0:
            d[a] = relax * d[a]  # traction components under-relaxed (displacement ones exact)
    out[t] = ui + d
    residual[t] = worst


overload_float(
    traction_rows,
    lambda s, v: [int, *[wp.array(dtype=int)] * 4, wp.array2d(dtype=s), int, int, *[wp.array(dtype=s)] * 3,
                  wp.array(dtype=v), wp.array(dtype=int), wp.array(dtype=v), s, s, s, wp.array(dtype=v),
                  wp.array(dtype=s)],
)


@wp.kernel
def scatter_displacement(start: int, rows: wp.array(dtype=int), dim: int, values: wp.array(dtype=Any),
                         ux: wp.array(dtype=Any), uy: wp.array(dtype=Any), uz: wp.array(dtype=Any)):
    """Write the boundary rows' new displacements (the Jacobi sweep's second half)."""
    t = wp.tid() + start
    i = rows[t]
    v = values[t]
    ux[i] = v[0]
    uy[i] = v[1]
    if dim == 3:
        uz[i] = v[2]


overload_float(scatter_displacement,
               lambda s, v: [int, wp.array(dtype=int), int, wp.array(dtype=v), *[wp.array(dtype=s)] * 3])


@wp.kernel
def set_target(start: int, rows: wp.array(dtype=int), g: wp.array(dtype=Any), comp: int, target: wp.array(dtype=Any)):
    """``target[rows[t]][comp] = g[t]``: one condition's values (displacement or traction)."""
    t = wp.tid() + start
    i = rows[t]
    v = target[i]
    v[comp] = g[t]
    target[i] = v


overload_float(set_target, lambda s, v: [int, wp.array(dtype=int), wp.array(dtype=s), int, wp.array(dtype=v)])


@wp.kernel
def verlet_drift(start: int, m: int, y: wp.array(dtype=Any), a: wp.array(dtype=Any), dt: Any, damping: Any,
                 out: wp.array(dtype=Any)):
    """Kick and drift of velocity Verlet on the packed state ``y = [u (m values), v (m values)]``:
    ``v' = v + dt/2 (a - c v)``, ``u' = u + dt v'`` into ``out`` (k < m)."""
    k = wp.tid() + start
    half = dt * type(dt)(0.5)
    vh = y[m + k] + half * (a[k] - damping * y[m + k])
    out[k] = y[k] + dt * vh
    out[m + k] = vh


@wp.kernel
def shifted_displacement(start: int, m: int, y: wp.array(dtype=Any), beta: Any, out: wp.array(dtype=Any)):
    """``out = u + beta v`` of the packed state (the argument of the Rayleigh-damped acceleration)."""
    k = wp.tid() + start
    out[k] = y[k] + beta * y[m + k]


@wp.kernel
def verlet_kick(start: int, m: int, a: wp.array(dtype=Any), dt: Any, damping: Any, out: wp.array(dtype=Any)):
    """The closing kick ``v = (v' + dt/2 a) / (1 + c dt/2)`` (damping taken implicitly: stable for any c)."""
    k = wp.tid() + start
    half = dt * type(dt)(0.5)
    out[m + k] = (out[m + k] + half * a[k]) / (type(dt)(1.0) + half * damping)


for _s in (wp.float32, wp.float64):
    wp.overload(verlet_drift, [int, int, wp.array(dtype=_s), wp.array(dtype=_s), _s, _s, wp.array(dtype=_s)])
    wp.overload(verlet_kick, [int, int, wp.array(dtype=_s), _s, _s, wp.array(dtype=_s)])
    wp.overload(shifted_displacement, [int, int, wp.array(dtype=_s), _s, wp.array(dtype=_s)])


@wp.kernel
def boundary_velocity(start: int, rows: wp.array(dtype=int), n: int, dim: int, y0: wp.array(dtype=Any),
                      y1: wp.array(dtype=Any), inv_dt: Any):
    """Boundary rows' velocity = their displacement change over the step (they are not integrated)."""
    t = wp.tid() + start
    i = rows[t]
    m = dim * n
    for a in range(dim):
        y1[m + a * n + i] = (y1[a * n + i] - y0[a * n + i]) * inv_dt


for _s in (wp.float32, wp.float64):
    wp.overload(boundary_velocity, [int, wp.array(dtype=int), int, int, wp.array(dtype=_s), wp.array(dtype=_s), _s])


@wp.kernel
def stress_points(
    start: int,
    offsets: wp.array(dtype=int),
    slice_ptr: wp.array(dtype=int),
    indices: wp.array(dtype=int),
    W: wp.array2d(dtype=Any),
    cg: int,
    dim: int,
    ux: wp.array(dtype=Any),
    uy: wp.array(dtype=Any),
    uz: wp.array(dtype=Any),
    lam: Any,
    mu: Any,
    lam_zz: Any,
    normal: wp.array(dtype=Any),
    shear: wp.array(dtype=Any),
    energy: wp.array(dtype=Any),
):
    """Stress at every point: ``normal = (s_xx, s_yy, s_zz)``, ``shear = (s_yz, s_xz, s_xy)``
    [Pa] and the strain-energy density ``1/2 sigma : eps`` [J/m^3]. 2D: s_zz = lam_zz (e_xx +
    e_yy) (plane strain: lam; plane stress: 0), which adds nothing to the energy (e_zz = 0, or
    s_zz = 0)."""
    i = wp.tid() + start
    G, s = displacement_gradient(i, offsets, slice_ptr, indices, W, cg, dim, ux, uy, uz)
    sig = stress_of(G, lam, mu)
    eps = type(lam)(0.5) * (G + wp.transpose(G))
    e = type(lam)(0.5) * wp.ddot(sig, eps)
    if dim == 2:
        sig[2, 2] = lam_zz * (eps[0, 0] + eps[1, 1])
    normal[i] = wp.vector(sig[0, 0], sig[1, 1], sig[2, 2])
    shear[i] = wp.vector(sig[1, 2], sig[0, 2], sig[0, 1])
    energy[i] = e


overload_float(
    stress_points,
    lambda s, v: [int, *[wp.array(dtype=int)] * 3, wp.array2d(dtype=s), int, int, *[wp.array(dtype=s)] * 3, s, s, s,
                  wp.array(dtype=v), wp.array(dtype=v), wp.array(dtype=s)],
)


@wp.kernel
def assemble_elastic(
    start: int,
    n: int,
    nnz: int,
    offsets: wp.array(dtype=int),
    indices: wp.array(dtype=int),
    W: wp.array2d(dtype=wp.float64),
    Ws: wp.array2d(dtype=wp.float64),
    cg: int,
    c_xx: int,
    c_yy: int,
    c_zz: int,
    c_xy: int,
    c_xz: int,
    c_yz: int,
    dim: int,
    lam: wp.float64,
    mu: wp.float64,
    is_bc: wp.array(dtype=int),
    dmask: wp.array(dtype=int),
    normals: wp.array(dtype=wp.vec3d),
    rows: wp.array(dtype=int),
    cols: wp.array(dtype=int),
    vals: wp.array(dtype=wp.float64),
):
    """Triplets of the static system, unknown ``a n + i`` = component a at point i (the state's
    order). Point i's entries (self first, then its neighbours; ``dim`` columns each) for row
    ``(a, i)`` start at ``((a (nnz + n)) + offsets[i] + i) dim``. Interior row a:
    ``sum_c [mu tr(H) delta_ac + (lam + mu) H_ac] u_c`` (H the Hessian weights); displacement row:
    ``u_a``; traction row: ``(sigma n)_a``, whose weight on u_c with gradient weights w is
    ``lam n_a w_c + mu (n . w) delta_ac + mu n_c w_a``."""
    i = wp.tid() + start
    k0 = offsets[i]
    k1 = offsets[i + 1]
    zero = wp.float64(0.0)
    nrm = normals[i]
    for a in range(dim):
        base = (a * (nnz + n) + k0 + i) * dim
        dirichlet = is_bc[i] != 0 and (dmask[i] & (1 << a)) != 0
        for kk in range(k1 - k0 + 1):
            j = i
            H = wp.mat33d()
            w = wp.vec3d()
            if kk == 0:
                H = wp.matrix(Ws[i, c_xx], Ws[i, c_xy], zero, Ws[i, c_xy], Ws[i, c_yy], zero, zero, zero, zero,
                              shape=(3, 3))
                w = wp.vec3d(Ws[i, cg], Ws[i, cg + 1], zero)
                if dim == 3:
                    H[0, 2] = Ws[i, c_xz]
                    H[2, 0] = Ws[i, c_xz]
                    H[1, 2] = Ws[i, c_yz]
                    H[2, 1] = Ws[i, c_yz]
                    H[2, 2] = Ws[i, c_zz]
                    w[2] = Ws[i, cg + 2]
            else:
                k = k0 + kk - 1
                j = indices[k]
                H = _hess(W, k, c_xx, c_yy, c_zz, c_xy, c_xz, c_yz, dim)
                w = wp.vec3d(W[k, cg], W[k, cg + 1], zero)
                if dim == 3:
                    w[2] = W[k, cg + 2]
            for c in range(dim):
                o = base + kk * dim + c
                rows[o] = a * n + i
                cols[o] = c * n + j
                v = zero
                if is_bc[i] == 0:
                    v = (lam + mu) * H[a, c]
                    if a == c:
                        v += mu * wp.trace(H)
                elif dirichlet:
                    if kk == 0 and a == c:
                        v = wp.float64(1.0)
                else:
                    v = lam * nrm[a] * w[c] + mu * nrm[c] * w[a]
                    if a == c:
                        v += mu * wp.dot(nrm, w)
                vals[o] = v
