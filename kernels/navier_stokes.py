"""Incompressible Navier-Stokes terms on fixed points (the projection model of
:mod:`pntwrks_warp.models.navier_stokes`).

Every derivative is taken from the stored stencil weights in difference form
(``D f_i = sum_k W[k, c] (f_{j_k} - f_i)``, :mod:`pntwrks_warp.kernels.stencil`). Velocity
components are separate scalar arrays ``u, v, w`` (``w`` read and written only in 3D; in 2D any
array of the right type stands in for it), their gradients vec3 arrays ``gu, gv, gw`` from a
gradient pass before the momentum kernel.

The explicit momentum terms carry the upwind-biased edge dissipation of
:mod:`pntwrks_warp.kernels.levelset` along the local velocity, applied to each component:
``alpha sum_k |U_i . a_k| [(f_j - f_i) - 1/2 (g_i + g_j) . x_ij]`` (O(h^3) on smooth fields, zero
on quadratics, so the scheme stays second order), alpha per point.
"""

from typing import Any

import warp as wp

from .common import SCALARS, VEC3, min_image, overload_float, wrap_periodic
from .levelset import upwind_weight
from .smoothing import wendland_c2, wendland_c2_dr
from .stencil import row_start


@wp.kernel
def momentum_rhs(
    start: int,
    offsets: wp.array(dtype=int),
    slice_ptr: wp.array(dtype=int),
    indices: wp.array(dtype=int),
    W: wp.array2d(dtype=Any),
    cg: int,
    cl: int,
    dim: int,
    x: wp.array(dtype=Any),
    period: Any,
    u: wp.array(dtype=Any),
    v: wp.array(dtype=Any),
    w: wp.array(dtype=Any),
    gu: wp.array(dtype=Any),
    gv: wp.array(dtype=Any),
    gw: wp.array(dtype=Any),
    nu: Any,
    alpha: wp.array(dtype=Any),
    beta: wp.array(dtype=Any),
    force: Any,
    du: wp.array(dtype=Any),
    dv: wp.array(dtype=Any),
    dw: wp.array(dtype=Any),
):
    """``dU = -(U . grad) U + nu lap U + upwind(U) + force`` (the explicit terms; the pressure
    gradient is the projection's), the upwind term ``alpha_i sum_k |U_i . a_k| (U_j - U_i) - beta_i
    sum_k |U_i . a_k| 1/2 (G_i + G_j) x_ij`` with per-point coefficients (``beta = alpha`` except
    where the model drops the reconstruction, see ``ModelNavierStokes.upwind_alphas``)."""
    i = wp.tid() + start
    zero = u[i] - u[i]
    half = type(zero)(0.5)
    gui = gu[i]
    gvi = gv[i]
    gwi = gui * zero
    wi = zero
    if dim == 3:
        wi = w[i]
        gwi = gw[i]
    Ui = wp.vector(u[i], v[i], wi)
    xi = x[i]
    lap = Ui * zero
    up = lap
    rec = lap
    k, dk = row_start(i, offsets, slice_ptr)
    left = offsets[i + 1] - offsets[i]
    while left > 0:
        left -= 1
        j = indices[k]
        wj = zero
        rw = zero
        if dim == 3:
            wj = w[j]
        dU = wp.vector(u[j], v[j], wj) - Ui
        dx = min_image(x[j] - xi, period)
        if dim == 3:
            rw = wp.dot(gwi + gw[j], dx)
        aw = upwind_weight(W, k, cg, dim, Ui)
        up += aw * dU
        rec += aw * wp.vector(wp.dot(gui + gu[j], dx), wp.dot(gvi + gv[j], dx), rw)
        lap += W[k, cl] * dU
        k += dk
    adv = wp.vector(wp.dot(Ui, gui), wp.dot(Ui, gvi), wp.dot(Ui, gwi))
    out = nu * lap - adv + alpha[i] * up - half * beta[i] * rec + force
    du[i] = out[0]
    dv[i] = out[1]
    if dim == 3:
        dw[i] = out[2]


overload_float(
    momentum_rhs,
    lambda s, v: [int, *[wp.array(dtype=int)] * 3, wp.array2d(dtype=s), int, int, int, wp.array(dtype=v), v,
                  *[wp.array(dtype=s)] * 3, *[wp.array(dtype=v)] * 3, s, wp.array(dtype=s), wp.array(dtype=s), v,
                  *[wp.array(dtype=s)] * 3],
)


@wp.kernel
def pressure_rhs(
    start: int,
    offsets: wp.array(dtype=int),
    slice_ptr: wp.array(dtype=int),
    indices: wp.array(dtype=int),
    W: wp.array2d(dtype=Any),
    cg: int,
    dim: int,
    u: wp.array(dtype=Any),
    v: wp.array(dtype=Any),
    w: wp.array(dtype=Any),
    kind: wp.array(dtype=int),
    p: wp.array(dtype=Any),
    p_coef: wp.float64,
    inv_dt: wp.float64,
    div: wp.array(dtype=Any),
    b: wp.array(dtype=wp.float64),
):
    """``div_i = (div U)_i``; right-hand side of the pressure system: ``div_i / dt`` on interior
    rows (kind 0), 0 on Neumann rows (kind 1: d phi / dn = 0), ``p_coef p_i`` on Dirichlet rows
    (kind 2)."""
    i = wp.tid() + start
    ui = u[i]
    vi = v[i]
    d = ui - ui
    wi = d
    if dim == 3:
        wi = w[i]
    k, dk = row_start(i, offsets, slice_ptr)
    left = offsets[i + 1] - offsets[i]
    while left > 0:
        left -= 1
        j = indices[k]
        d += W[k, cg] * (u[j] - ui) + W[k, cg + 1] * (v[j] - vi)
        if dim == 3:
            d += W[k, cg + 2] * (w[j] - wi)
        k += dk
    div[i] = d
    kd = kind[i]
    if kd == 0:
        b[i] = wp.float64(d) * inv_dt
    elif kd == 1:
        b[i] = wp.float64(0.0)
    else:
        b[i] = p_coef * wp.float64(p[i])


overload_float(
    pressure_rhs,
    lambda s, v: [int, *[wp.array(dtype=int)] * 3, wp.array2d(dtype=s), int, int, *[wp.array(dtype=s)] * 3,
                  wp.array(dtype=int), wp.array(dtype=s), wp.float64, wp.float64, wp.array(dtype=s),
                  wp.array(dtype=wp.float64)],
)


@wp.func
def gradient_entry(g: Any, W: wp.array2d(dtype=Any), k: int, cg: int, dim: int, df: Any):
    """``g + (W[k, cg], W[k, cg + 1], W[k, cg + 2]) df``: stencil entry k's term of a row's gradient
    of a difference ``df`` (the z column only in 3D). One body for the row-gradient walks."""
    g[0] = g[0] + W[k, cg] * df
    g[1] = g[1] + W[k, cg + 1] * df
    if dim == 3:
        g[2] = g[2] + W[k, cg + 2] * df
    return g


@wp.func
def subtract_scaled(i: int, dim: int, c: Any, g: Any, u: wp.array(dtype=Any), v: wp.array(dtype=Any),
                    w: wp.array(dtype=Any)):
    """``U_i -= c g`` on the component arrays (``w`` only in 3D)."""
    u[i] = u[i] - c * g[0]
    v[i] = v[i] - c * g[1]
    if dim == 3:
        w[i] = w[i] - c * g[2]


@wp.kernel
def subtract_gradient(
    start: int,
    offsets: wp.array(dtype=int),
    slice_ptr: wp.array(dtype=int),
    indices: wp.array(dtype=int),
    W: wp.array2d(dtype=Any),
    cg: int,
    dim: int,
    phi: wp.array(dtype=Any),
    c: Any,
    u: wp.array(dtype=Any),
    v: wp.array(dtype=Any),
    w: wp.array(dtype=Any),
):
    """``U_i -= c (grad phi)_i`` (``phi`` float64 or the field precision; the difference is
    rounded to the field precision before it meets the weights)."""
    i = wp.tid() + start
    zero = c - c
    g = wp.vector(zero, zero, zero)
    pi = phi[i]
    k, dk = row_start(i, offsets, slice_ptr)
    left = offsets[i + 1] - offsets[i]
    while left > 0:
        left -= 1
        g = gradient_entry(g, W, k, cg, dim, type(zero)(phi[indices[k]] - pi))
        k += dk
    subtract_scaled(i, dim, c, g, u, v, w)


for _s in SCALARS:
    for _ph in {_s, wp.float64}:
        _a = wp.array(dtype=_s)
        wp.overload(subtract_gradient, [int, *[wp.array(dtype=int)] * 3, wp.array2d(dtype=_s), int, int,
                                        wp.array(dtype=_ph), _s, _a, _a, _a])


@wp.kernel
def update_pressure(start: int, p: wp.array(dtype=Any), phi: wp.array(dtype=wp.float64), keep: Any, rot: Any,
                    div: wp.array(dtype=Any)):
    """``p = keep p + phi - rot div U*``: incremental (keep 1, rot 0), rotational (keep 1, rot nu)
    or standard (keep 0, rot 0) pressure update."""
    i = wp.tid() + start
    p[i] = keep * p[i] + type(keep)(phi[i]) - rot * div[i]


for _s in SCALARS:
    wp.overload(update_pressure, [int, wp.array(dtype=_s), wp.array(dtype=wp.float64), _s, _s, wp.array(dtype=_s)])


# ---------------------------------------------------------------- moving particles (lagrangian_ns)
@wp.func
def _concentration_gradient_term(x_ij: Any, support: Any, vol: Any, dim: int):
    """``V_j grad_i W_ij`` (0 outside the support)."""
    r = wp.length(x_ij)
    out = x_ij - x_ij
    if r < support and r > vol - vol:
        out = (vol * wendland_c2_dr(r, support, dim) / r) * x_ij
    return out


@wp.func
def _wall_multiplicity(xj: Any, dim: int, lo: Any, hi: Any, walled_lo: Any, walled_hi: Any, support: Any):
    """2^(number of walled planes x_j lies on): the images complete its cell that many times."""
    m = support - support + type(support)(1.0)
    tol = type(support)(1.0e-4) * support
    for a in range(dim):
        if walled_lo[a] > type(support)(0.0) and wp.abs(xj[a] - lo[a]) < tol:
            m = m * type(support)(2.0)
        if walled_hi[a] > type(support)(0.0) and wp.abs(xj[a] - hi[a]) < tol:
            m = m * type(support)(2.0)
    return m


@wp.kernel
def shift_displacement(
    start: int,
    offsets: wp.array(dtype=int),
    indices: wp.array(dtype=int),
    x: wp.array(dtype=Any),
    period: Any,
    volume: wp.array(dtype=Any),
    moving: wp.array(dtype=int),
    kind: wp.array(dtype=int),
    dim: int,
    support: Any,
    coef: Any,
    r_min: Any,
    max_shift: Any,
    lo: Any,
    hi: Any,
    walled_lo: Any,
    walled_hi: Any,
    images: int,
    d: wp.array(dtype=Any),
    dc: wp.array(dtype=Any),
):
    """Fickian shift of a moving particle (Lind et al. 2012, J. Comput. Phys. 231:1499):
    ``d_i = -coef grad C_i``, ``grad C_i = sum_j V_j grad_i W_ij`` (Wendland C2 on the stencil
    radius, every neighbour, fixed wall points included so particles are pushed off walls, plus
    the images of the moving neighbours and of i in the planar walls picked by ``walled_lo/hi``,
    which fill the space behind a wall as in ``free_surface`` (``images`` = 3^dim, or 1 without
    planar walls, so a periodic box pays nothing): one layer of wall points alone
    leaves grad C pointing away from the wall, and the shift drove the first row to the wall), at
    most ``max_shift`` long; the Fickian part is 0 on free-surface points (kind 2: there grad C
    is the surface's normal, and the shift would spread the surface out). Every moving point
    closer than ``r_min`` to another point also moves half the overlap away from it (a collision
    correction of the positions, as in MPS codes, Lee et al. 2011, Comput. Methods Appl. Mech.
    Eng. 200:1113: without it surface particles, which are not shifted, can meet). 0 on fixed
    points."""
    i = wp.tid() + start
    xi = x[i]
    out = xi - xi
    if moving[i] != 0:
        zero = support - support
        gc = out
        push = out
        fick = out
        for k in range(offsets[i], offsets[i + 1]):
            j = indices[k]
            x_ij = min_image(xi - x[j], period)
            r = wp.length(x_ij)
            if r < support and r > zero:
                vj = volume[j]
                if images > 1 and moving[j] == 0:  # a wall point's half (corner: quarter) cell is whole with the images
                    vj = vj * _wall_multiplicity(x[j], dim, lo, hi, walled_lo, walled_hi, support)
                gc += (vj * wendland_c2_dr(r, support, dim) / r) * x_ij
                if r < r_min:
                    push += (type(r)(0.5) * (r_min - r) / r) * x_ij
            if moving[j] != 0:
                for c in range(1, images):
                    gc += _concentration_gradient_term(_mirrored(xi, x[j], c, dim, lo, hi, walled_lo, walled_hi, period),
                                                       support, volume[j], dim)
        for c in range(1, images):
            gc += _concentration_gradient_term(_mirrored(xi, xi, c, dim, lo, hi, walled_lo, walled_hi, period), support,
                                               volume[i], dim)
        if kind[i] != 2:
            fick = -coef * gc
        out = fick + push
        ld = wp.length(out)
        if ld > max_shift:
            out = out * (max_shift / ld)
            fick = fick * (max_shift / ld)
    d[i] = out
    dc[i] = fick


overload_float(
    shift_displacement,
    lambda s, v: [int, wp.array(dtype=int), wp.array(dtype=int), wp.array(dtype=v), v, wp.array(dtype=s),
                  wp.array(dtype=int), wp.array(dtype=int), int, s, s, s, s, v, v, v, v, int,
                  wp.array(dtype=v), wp.array(dtype=v)],
)


@wp.kernel
def lagrangian_move(
    start: int,
    moving: wp.array(dtype=int),
    dim: int,
    x: wp.array(dtype=Any),
    lo: Any,
    period: Any,
    c0: Any,
    c1: Any,
    u0: wp.array(dtype=Any),
    v0: wp.array(dtype=Any),
    w0: wp.array(dtype=Any),
    u: wp.array(dtype=Any),
    v: wp.array(dtype=Any),
    w: wp.array(dtype=Any),
    p: wp.array(dtype=Any),
    gu: wp.array(dtype=Any),
    gv: wp.array(dtype=Any),
    gw: wp.array(dtype=Any),
    gp: wp.array(dtype=Any),
    d: wp.array(dtype=Any),
    dc: wp.array(dtype=Any),
    wall_lo: Any,
    wall_hi: Any,
    walled_lo: Any,
    walled_hi: Any,
    gap: Any,
):
    """Move a particle, ``x += c0 U0 + c1 U + d`` (the predictor ``dt U^n``, or the trapezoidal
    corrector ``dt/2 (U^{n+1} - U^n)``, and the shift ``d``), wrapped on periodic axes, and carry
    its values to the shifted position by the first-order Taylor correction ``f += d . grad f``
    (velocity and pressure). A particle that would come closer than ``gap`` to a planar tank wall
    (``walled_lo/hi[a] > 0``: the planes ``x_a = wall_lo/hi[a]``) stops at that distance, and its
    velocity into the wall is removed (the pressure keeps particles off walls only where the wall
    is wetted: at a surge front it is not yet)."""
    i = wp.tid() + start
    if moving[i] != 0:
        di = d[i]
        ci = dc[i]
        z = u[i] - u[i]
        wa = z
        if dim == 3:
            wa = c0 * w0[i] + c1 * w[i]
            w[i] = w[i] + wp.dot(ci, gw[i])
        step = type(di)(c0 * u0[i] + c1 * u[i], c0 * v0[i] + c1 * v[i], wa)
        xn = wrap_periodic(x[i] + step + di, lo, period)
        u[i] = u[i] + wp.dot(ci, gu[i])
        v[i] = v[i] + wp.dot(ci, gv[i])
        p[i] = p[i] + wp.dot(ci, gp[i])
        zero = gap - gap
        for a in range(dim):
            into = int(0)
            if walled_lo[a] > zero and xn[a] < wall_lo[a] + gap:
                xn[a] = wall_lo[a] + gap
                into = -1
            if walled_hi[a] > zero and xn[a] > wall_hi[a] - gap:
                xn[a] = wall_hi[a] - gap
                into = 1
            if into != 0:
                if a == 0 and u[i] * type(gap)(float(into)) > zero:
                    u[i] = zero
                if a == 1 and v[i] * type(gap)(float(into)) > zero:
                    v[i] = zero
                if a == 2 and w[i] * type(gap)(float(into)) > zero:
                    w[i] = zero
        x[i] = xn


overload_float(
    lagrangian_move,
    lambda s, v: [int, wp.array(dtype=int), int, wp.array(dtype=v), v, v, s, s, *[wp.array(dtype=s)] * 7,
                  *[wp.array(dtype=v)] * 6, v, v, v, v, s],
)


@wp.func
def _position_divergence_term(x_ij: Any, support: Any, vol: Any, dim: int):
    """``-V_j r_ij dW/dr`` of the position divergence (0 outside the support)."""
    r = wp.length(x_ij)
    out = vol - vol
    if r < support and r > out:
        out = -vol * r * wendland_c2_dr(r, support, dim)
    return out


@wp.func
def _mirrored(xi: Any, xj: Any, code: int, dim: int, lo: Any, hi: Any, walled_lo: Any, walled_hi: Any, period: Any):
    """``x_i - x_j'`` for the image x_j' of x_j in the walls picked by ``code`` (base-3 digits per
    axis: 0 none, 1 the lo wall, 2 the hi wall); a huge vector where a picked wall is not there."""
    xm = xj
    big = type(lo[0])(1.0e30)
    c = code
    out = min_image(xi - xj, period)
    ok = int(1)
    for a in range(dim):
        digit = c % 3
        c = c // 3
        if digit == 1:
            if walled_lo[a] > type(lo[0])(0.0):
                xm[a] = type(lo[0])(2.0) * lo[a] - xj[a]
            else:
                ok = 0
        elif digit == 2:
            if walled_hi[a] > type(lo[0])(0.0):
                xm[a] = type(lo[0])(2.0) * hi[a] - xj[a]
            else:
                ok = 0
    if ok == 1:
        out = min_image(xi - xm, period)
    else:
        out = type(xi)(big, big, big)
    return out


@wp.kernel
def free_surface(
    start: int,
    offsets: wp.array(dtype=int),
    indices: wp.array(dtype=int),
    x: wp.array(dtype=Any),
    period: Any,
    volume: wp.array(dtype=Any),
    moving: wp.array(dtype=int),
    failed: wp.array(dtype=int),
    dim: int,
    support: Any,
    lo: Any,
    hi: Any,
    walled_lo: Any,
    walled_hi: Any,
    threshold: Any,
    f_surface: Any,
    kind_prev: wp.array(dtype=int),
    kind: wp.array(dtype=int),
    p: wp.array(dtype=Any),
    div_r: wp.array(dtype=Any),
):
    """Free-surface points of a moving fluid: ``div r_i = -sum_j V_j r_ij dW/dr`` (about dim
    inside a fluid; Lee et al. 2008, J. Comput. Phys. 227:8417) over the moving neighbours and
    the wall points the last classification found wetted (``kind_prev != 2``: dry wall above a
    surface would make a surface point by the wall look covered), plus the images of the moving
    neighbours (and of i itself) in the tank's planar walls, which fill the space behind a wall
    as fluid would; below ``threshold``, or where the point's stencil could
    not be solved (``failed``: a splash), the point gets a Dirichlet pressure row (kind 2) and
    the value of a zero pressure, ``p = -f_surface . x`` (the model's pressure less the body
    force's potential): fluid on the free surface, and wall points the fluid does not cover (dry,
    or at the contact line). Other points keep kind 0 (moving) or 1 (wetted walls: Neumann)."""
    i = wp.tid() + start
    xi = x[i]
    zero = support - support
    s = zero
    images = int(1)
    for a in range(dim):
        images = images * 3
    for k in range(offsets[i], offsets[i + 1]):
        j = indices[k]
        if moving[j] != 0 or kind_prev[j] != 2:
            s += _position_divergence_term(min_image(xi - x[j], period), support, volume[j], dim)
        if moving[j] != 0:
            for c in range(1, images):
                s += _position_divergence_term(_mirrored(xi, x[j], c, dim, lo, hi, walled_lo, walled_hi, period),
                                               support, volume[j], dim)
    if moving[i] != 0:
        for c in range(1, images):
            s += _position_divergence_term(_mirrored(xi, xi, c, dim, lo, hi, walled_lo, walled_hi, period), support,
                                           volume[i], dim)
    div_r[i] = s
    kd = int(1)
    if moving[i] != 0:
        kd = 0
    if s < threshold or failed[i] != 0:
        kd = 2
    kind[i] = kd
    if kd == 2:
        p[i] = -wp.dot(f_surface, xi)


overload_float(
    free_surface,
    lambda s, v: [int, wp.array(dtype=int), wp.array(dtype=int), wp.array(dtype=v), v, wp.array(dtype=s),
                  wp.array(dtype=int), wp.array(dtype=int), int, s, v, v, v, v, s, v, wp.array(dtype=int),
                  wp.array(dtype=int), wp.array(dtype=s), wp.array(dtype=s)],
)


@wp.kernel
def dry_wall_pressure(
    start: int,
    offsets: wp.array(dtype=int),
    indices: wp.array(dtype=int),
    x: wp.array(dtype=Any),
    period: Any,
    moving: wp.array(dtype=int),
    kind: wp.array(dtype=int),
    dim: int,
    support: Any,
    p: wp.array(dtype=Any),
):
    """A wall point with a Dirichlet pressure row (dry, or at the contact line) takes the Shepard
    average of the moving neighbours' pressures (the model's pressure less the body force's
    potential: constant in a fluid at rest, so a dry wall above a surface continues the
    hydrostatic field instead of putting a kink into the stencils of the fluid beside it); with
    no moving neighbour it keeps its value."""
    i = wp.tid() + start
    if moving[i] == 0 and kind[i] == 2:
        xi = x[i]
        zero = support - support
        sw = zero
        sp = zero
        for k in range(offsets[i], offsets[i + 1]):
            j = indices[k]
            if moving[j] != 0:
                r = wp.length(min_image(xi - x[j], period))
                if r < support:
                    w = wendland_c2(r, support, dim)
                    sw += w
                    sp += w * p[j]
        if sw > zero:
            p[i] = sp / sw


overload_float(
    dry_wall_pressure,
    lambda s, v: [int, wp.array(dtype=int), wp.array(dtype=int), wp.array(dtype=v), v, wp.array(dtype=int),
                  wp.array(dtype=int), int, s, wp.array(dtype=s)],
)


@wp.kernel
def sph_laplacian_weights(
    start: int,
    offsets: wp.array(dtype=int),
    indices: wp.array(dtype=int),
    x: wp.array(dtype=Any),
    period: Any,
    volume: wp.array(dtype=Any),
    moving: wp.array(dtype=int),
    dim: int,
    support: Any,
    col: int,
    W: wp.array2d(dtype=wp.float64),
    Ws: wp.array2d(dtype=wp.float64),
):
    """Column ``col`` of the float64 stencil weights of a moving point replaced by the SPH
    Laplacian ``(lap f)_i = sum_j 2 V_j (f_j - f_i) |W'(r_ij)| / r_ij`` (Wendland C2 on the
    stencil radius; Morris et al. 1997, Cummins & Rudman 1999): every weight positive, so the
    pressure rows of the moving points form an M-matrix whatever the neighbourhood (a GFDM
    Laplacian on the lopsided stencils of a thin surge front is not, and its pressure
    amplified noise there). Other points keep theirs."""
    i = wp.tid() + start
    if moving[i] != 0:
        xi = x[i]
        zero = wp.float64(0.0)
        s = zero
        for k in range(offsets[i], offsets[i + 1]):
            j = indices[k]
            r = wp.length(min_image(xi - x[j], period))
            w = zero
            if r < support and r > support - support:
                w = wp.float64(type(r)(-2.0) * volume[j] * wendland_c2_dr(r, support, dim) / r)
            W[k, col] = w
            s += w
        Ws[i, col] = -s


overload_float(
    sph_laplacian_weights,
    lambda s, v: [int, wp.array(dtype=int), wp.array(dtype=int), wp.array(dtype=v), v, wp.array(dtype=s),
                  wp.array(dtype=int), int, s, int, wp.array2d(dtype=wp.float64), wp.array2d(dtype=wp.float64)],
)


@wp.kernel
def free_fall(start: int, moving: wp.array(dtype=int), failed: wp.array(dtype=int), dim: int, force: Any,
              du: wp.array(dtype=Any), dv: wp.array(dtype=Any), dw: wp.array(dtype=Any)):
    """``dU += f`` on moving points without a stencil (a drop in the air: the body force that the
    model's pressure carries elsewhere acts on it directly)."""
    i = wp.tid() + start
    if moving[i] != 0 and failed[i] != 0:
        du[i] = du[i] + force[0]
        dv[i] = dv[i] + force[1]
        if dim == 3:
            dw[i] = dw[i] + force[2]


overload_float(
    free_fall,
    lambda s, v: [int, wp.array(dtype=int), wp.array(dtype=int), int, v, *[wp.array(dtype=s)] * 3],
)
@wp.kernel
def viscous_rhs(start: int, u: wp.array(dtype=Any), lap: wp.array(dtype=Any), c: wp.float64,
                b: wp.array(dtype=wp.float64)):
    """``b_i = u_i + c lap_i`` in float64: the right-hand side ``U' + (1 - theta) dt nu L U^n`` of the
    implicit viscous system (``c = 0``: a float64 copy of ``u``, the warm start)."""
    i = wp.tid() + start
    b[i] = wp.float64(u[i]) + c * wp.float64(lap[i])


@wp.kernel
def scatter_rows64(start: int, rows: wp.array(dtype=int), values: wp.array(dtype=Any), b: wp.array(dtype=wp.float64)):
    """``b[rows[k]] = values[k]`` in float64: the boundary rows' values g of the viscous system."""
    k = wp.tid() + start
    b[rows[k]] = wp.float64(values[k])


@wp.kernel
def copy_from64(start: int, x: wp.array(dtype=wp.float64), u: wp.array(dtype=Any)):
    """``u_i = x_i`` rounded to the field precision (the viscous solve's result)."""
    i = wp.tid() + start
    zero = u[i] - u[i]
    u[i] = type(zero)(x[i])


for _s in SCALARS:
    _a = wp.array(dtype=_s)
    wp.overload(viscous_rhs, [int, _a, _a, wp.float64, wp.array(dtype=wp.float64)])
    wp.overload(scatter_rows64, [int, wp.array(dtype=int), _a, wp.array(dtype=wp.float64)])
    wp.overload(copy_from64, [int, wp.array(dtype=wp.float64), _a])


# ---------------------------------------------------------------- transported scalars and buoyancy
@wp.kernel
def scalar_rhs(
    start: int,
    offsets: wp.array(dtype=int),
    slice_ptr: wp.array(dtype=int),
    indices: wp.array(dtype=int),
    W: wp.array2d(dtype=Any),
    cg: int,
    cl: int,
    dim: int,
    x: wp.array(dtype=Any),
    period: Any,
    advect: int,
    u: wp.array(dtype=Any),
    v: wp.array(dtype=Any),
    w: wp.array(dtype=Any),
    f: wp.array(dtype=Any),
    gf: wp.array(dtype=Any),
    kappa: Any,
    alpha: wp.array(dtype=Any),
    beta: wp.array(dtype=Any),
    has_source: int,
    source: wp.array(dtype=Any),
    df: wp.array(dtype=Any),
):
    """Transport of a scalar by the flow (PntWrks eqs. 139-140):
    ``df = kappa lap f + source [- U . grad f + upwind(f)]``, the advection and its upwind term
    (the momentum's, :func:`momentum_rhs`, on one component) only with ``advect`` != 0 (a
    Lagrangian model, whose points move with the flow, passes 0; ``gf`` is then not read); the
    source array only with ``has_source`` != 0."""
    i = wp.tid() + start
    fi = f[i]
    zero = fi - fi
    half = type(zero)(0.5)
    lap = zero
    up = zero
    rec = zero
    wi = zero
    if dim == 3:
        wi = w[i]
    Ui = wp.vector(u[i], v[i], wi)
    xi = x[i]
    gfi = Ui * zero
    if advect != 0:
        gfi = gf[i]
    k, dk = row_start(i, offsets, slice_ptr)
    left = offsets[i + 1] - offsets[i]
    while left > 0:
        left -= 1
        j = indices[k]
        d = f[j] - fi
        lap += W[k, cl] * d
        if advect != 0:
            aw = upwind_weight(W, k, cg, dim, Ui)
            up += aw * d
            rec += aw * wp.dot(gfi + gf[j], min_image(x[j] - xi, period))
        k += dk
    out = kappa * lap
    if advect != 0:
        out += alpha[i] * up - half * beta[i] * rec - wp.dot(Ui, gfi)
    if has_source != 0:
        out += source[i]
    df[i] = out


overload_float(
    scalar_rhs,
    lambda s, v: [int, *[wp.array(dtype=int)] * 3, wp.array2d(dtype=s), int, int, int, wp.array(dtype=v), v, int,
                  *[wp.array(dtype=s)] * 4, wp.array(dtype=v), s, wp.array(dtype=s), wp.array(dtype=s), int,
                  wp.array(dtype=s), wp.array(dtype=s)],
)


@wp.kernel
def add_buoyancy(start: int, dim: int, T: wp.array(dtype=Any), t_ref: Any, gb: Any, du: wp.array(dtype=Any),
                 dv: wp.array(dtype=Any), dw: wp.array(dtype=Any)):
    """Boussinesq buoyancy per unit mass ``dU -= (T - T_ref) g beta`` (``gb`` = g beta
    [m/s^2/K]: warmer fluid rises against g)."""
    i = wp.tid() + start
    f = gb * (T[i] - t_ref)
    du[i] = du[i] - f[0]
    dv[i] = dv[i] - f[1]
    if dim == 3:
        dw[i] = dw[i] - f[2]


overload_float(add_buoyancy, lambda s, v: [int, int, wp.array(dtype=s), s, v, *[wp.array(dtype=s)] * 3])


@wp.kernel
def taylor_correct(start: int, moving: wp.array(dtype=int), d: wp.array(dtype=Any), g: wp.array(dtype=Any),
                   f: wp.array(dtype=Any)):
    """``f += d . grad f`` on moving points: a value carried to the shifted position."""
    i = wp.tid() + start
    if moving[i] != 0:
        f[i] = f[i] + wp.dot(d[i], g[i])


overload_float(taylor_correct, lambda s, v: [int, wp.array(dtype=int), wp.array(dtype=v), wp.array(dtype=v),
                                             wp.array(dtype=s)])


# ---------------------------------------------------------------- several phases (lagrangian_ns)
@wp.kernel
def pairwise_density_weights(
    start: int,
    offsets: wp.array(dtype=int),
    indices: wp.array(dtype=int),
    moving: wp.array(dtype=int),
    rho: wp.array(dtype=Any),
    col: int,
    harmonic: int,
    W: wp.array2d(dtype=wp.float64),
    Ws: wp.array2d(dtype=wp.float64),
):
    """Column ``col`` of a moving point's float64 weights (the SPH Laplacian of
    ``sph_laplacian_weights``) times ``beta_ij = 2 / (rho_i + rho_j)`` (``harmonic = 1``:
    ``(1 / rho_i + 1 / rho_j) / 2``), the diagonal set to minus their sum: ``sum_j 2 V_j beta_ij
    (p_j - p_i) |W'_ij| / r_ij``, the pairwise form of ``div(grad p / rho)`` (Cummins & Rudman
    1999, Shao 2012); still an M-matrix row."""
    i = wp.tid() + start
    if moving[i] != 0:
        ri = wp.float64(rho[i])
        s = wp.float64(0.0)
        for k in range(offsets[i], offsets[i + 1]):
            rj = wp.float64(rho[indices[k]])
            w = W[k, col] * wp.float64(2.0) / (ri + rj)
            if harmonic != 0:
                w = W[k, col] * wp.float64(0.5) * (wp.float64(1.0) / ri + wp.float64(1.0) / rj)
            W[k, col] = w
            s += w
        Ws[i, col] = -s


overload_float(
    pairwise_density_weights,
    lambda s, v: [int, wp.array(dtype=int), wp.array(dtype=int), wp.array(dtype=int), wp.array(dtype=s), int, int,
                  wp.array2d(dtype=wp.float64), wp.array2d(dtype=wp.float64)],
)


@wp.func
def surface_jump(i: int, j: int, c: wp.array(dtype=Any), kappa: wp.array(dtype=Any), valid: wp.array(dtype=int),
                 sigma: Any):
    """``s_ij = sigma kappa_ij (C_j - C_i)``: the Laplace pressure difference the surface tension
    carries between i and j (``kappa_ij`` the mean of the curvatures of the two where both have one
    (``valid``), else the one that has; 0 where neither)."""
    k = sigma - sigma
    if valid[i] != 0 and valid[j] != 0:
        k = type(sigma)(0.5) * (kappa[i] + kappa[j])
    elif valid[i] != 0:
        k = kappa[i]
    elif valid[j] != 0:
        k = kappa[j]
    return sigma * k * (c[j] - c[i])


@wp.func
def gravity_jump(i: int, j: int, x: wp.array(dtype=Any), period: Any, rho: wp.array(dtype=Any), rho_ref: Any,
                 force: Any, mean: int):
    """``g_ij = (rho_ij - rho_ref) f . x_ji``: the hydrostatic pressure difference the body force f
    [m/s^2] carries between i and j beyond that of the reference density, with the pair density
    ``rho_ij = (rho_i + rho_j) / 2`` (the inverse of the pressure's pair coefficient), or with
    ``mean = 2`` the harmonic ``2 rho_i rho_j / (rho_i + rho_j)``."""
    half = type(rho_ref)(0.5)
    rij = half * (rho[i] + rho[j])
    if mean == 2:
        rij = rho[i] * rho[j] / rij
    return (rij - rho_ref) * wp.dot(force, min_image(x[j] - x[i], period))


@wp.kernel
def subtract_gradient_rho(
    start: int,
    offsets: wp.array(dtype=int),
    slice_ptr: wp.array(dtype=int),
    indices: wp.array(dtype=int),
    W: wp.array2d(dtype=Any),
    cg: int,
    dim: int,
    phi: wp.array(dtype=Any),
    c: Any,
    rho: wp.array(dtype=Any),
    pairwise: int,
    colour: wp.array(dtype=Any),
    kappa: wp.array(dtype=Any),
    valid: wp.array(dtype=int),
    sigma: Any,
    gravity: int,
    x: wp.array(dtype=Any),
    period: Any,
    rho_ref: Any,
    force: Any,
    u: wp.array(dtype=Any),
    v: wp.array(dtype=Any),
    w: wp.array(dtype=Any),
):
    """``U_i -= c sum_k a_k b_ij (phi_j - phi_i - s_ij - g_ij)`` with ``b_ij = 1 / rho_i``
    (``pairwise = 0``: the operator's gradient over the point's density) or ``2 / (rho_i + rho_j)``
    (``pairwise = 1``: the pressure system's pair coefficient, ``pairwise_density_weights``) or
    ``(1 / rho_i + 1 / rho_j) / 2`` (``pairwise = 2``, its harmonic-density variant),
    ``s_ij`` the surface tension's pressure difference (``surface_jump``; ``sigma = 0``: none) and
    ``g_ij`` the body force's (``gravity_jump``, its ``mean``; ``gravity = 0``: none)."""
    i = wp.tid() + start
    zero = c - c
    one = type(zero)(1.0)
    g = wp.vector(zero, zero, zero)
    pi = phi[i]
    ri = rho[i]
    k, dk = row_start(i, offsets, slice_ptr)
    left = offsets[i + 1] - offsets[i]
    while left > 0:
        left -= 1
        j = indices[k]
        b = one / ri
        if pairwise == 1:
            b = type(zero)(2.0) / (ri + rho[j])
        elif pairwise == 2:
            b = type(zero)(0.5) * (one / ri + one / rho[j])
        df = type(zero)(phi[j] - pi)
        if sigma > zero:
            df -= surface_jump(i, j, colour, kappa, valid, sigma)
        if gravity != 0:
            df -= gravity_jump(i, j, x, period, rho, rho_ref, force, gravity)
        df *= b
        g = gradient_entry(g, W, k, cg, dim, df)
        k += dk
    subtract_scaled(i, dim, c, g, u, v, w)


for _s in SCALARS:
    for _ph in {_s, wp.float64}:
        _a = wp.array(dtype=_s)
        _v = VEC3[_s]
        wp.overload(subtract_gradient_rho, [int, *[wp.array(dtype=int)] * 3, wp.array2d(dtype=_s), int, int,
                                            wp.array(dtype=_ph), _s, _a, int, _a, _a, wp.array(dtype=int), _s,
                                            int, wp.array(dtype=_v), _v, _s, _v, _a, _a, _a])


@wp.kernel
def surface_pressure_source(
    start: int,
    offsets: wp.array(dtype=int),
    indices: wp.array(dtype=int),
    moving: wp.array(dtype=int),
    kind: wp.array(dtype=int),
    col: int,
    W: wp.array2d(dtype=wp.float64),
    colour: wp.array(dtype=Any),
    kappa: wp.array(dtype=Any),
    valid: wp.array(dtype=int),
    sigma: Any,
    gravity: int,
    x: wp.array(dtype=Any),
    period: Any,
    rho: wp.array(dtype=Any),
    rho_ref: Any,
    force: Any,
    b: wp.array(dtype=wp.float64),
):
    """``b_i += sum_j W_ij (s_ij + g_ij)`` on the moving interior rows: the pressure system's
    pairwise Laplacian (column ``col``, with its pair coefficients) applied to the surface
    tension's and the body force's pressure differences (``sigma = 0`` / ``gravity = 0``: that one
    left out), so that ``sum_j W_ij (p_j - p_i - s_ij - g_ij) = div U* / dt``."""
    i = wp.tid() + start
    if moving[i] != 0 and kind[i] == 0:
        acc = wp.float64(0.0)
        zero = sigma - sigma
        for k in range(offsets[i], offsets[i + 1]):
            j = indices[k]
            jump = zero
            if sigma > zero:
                jump += surface_jump(i, j, colour, kappa, valid, sigma)
            if gravity != 0:
                jump += gravity_jump(i, j, x, period, rho, rho_ref, force, gravity)
            acc += W[k, col] * wp.float64(jump)
        b[i] = b[i] + acc


overload_float(
    surface_pressure_source,
    lambda s, v: [int, *[wp.array(dtype=int)] * 4, int, wp.array2d(dtype=wp.float64), wp.array(dtype=s),
                  wp.array(dtype=s), wp.array(dtype=int), s, int, wp.array(dtype=v), v, wp.array(dtype=s), s, v,
                  wp.array(dtype=wp.float64)],
)


@wp.kernel
def add_force_over_rho(start: int, moving: wp.array(dtype=int), dim: int, f: wp.array(dtype=Any),
                       rho: wp.array(dtype=Any), du: wp.array(dtype=Any), dv: wp.array(dtype=Any),
                       dw: wp.array(dtype=Any)):
    """``dU += F_i / rho_i`` on the moving points (a force per unit volume, the CSF, as an
    acceleration)."""
    i = wp.tid() + start
    if moving[i] != 0:
        fi = f[i]
        r = rho[i]
        du[i] = du[i] + fi[0] / r
        dv[i] = dv[i] + fi[1] / r
        if dim == 3:
            dw[i] = dw[i] + fi[2] / r


overload_float(
    add_force_over_rho,
    lambda s, v: [int, wp.array(dtype=int), int, wp.array(dtype=v), wp.array(dtype=s), *[wp.array(dtype=s)] * 3],
)


@wp.kernel
def viscous_pairwise(
    start: int,
    offsets: wp.array(dtype=int),
    slice_ptr: wp.array(dtype=int),
    indices: wp.array(dtype=int),
    W: wp.array2d(dtype=Any),
    cl: int,
    dim: int,
    mu: wp.array(dtype=Any),
    rho: wp.array(dtype=Any),
    u: wp.array(dtype=Any),
    v: wp.array(dtype=Any),
    w: wp.array(dtype=Any),
    du: wp.array(dtype=Any),
    dv: wp.array(dtype=Any),
    dw: wp.array(dtype=Any),
):
    """``dU_i += (1 / rho_i) sum_k L_k mu_ij (U_j - U_i)`` with the operator's Laplacian weights
    ``L_k`` (column ``cl``) and the harmonic mean ``mu_ij = 2 mu_i mu_j / (mu_i + mu_j)`` of the
    dynamic viscosities [Pa s]: ``nu lap U`` inside a phase, ``div(mu grad U) / rho`` across the
    interface (the second moments of L are 2 I), without the transpose term of the stress."""
    i = wp.tid() + start
    zero = u[i] - u[i]
    wi = zero
    if dim == 3:
        wi = w[i]
    Ui = wp.vector(u[i], v[i], wi)
    mi = mu[i]
    acc = Ui * zero
    k, dk = row_start(i, offsets, slice_ptr)
    left = offsets[i + 1] - offsets[i]
    while left > 0:
        left -= 1
        j = indices[k]
        wj = zero
        if dim == 3:
            wj = w[j]
        mj = mu[j]
        m = zero
        if mi + mj > zero:
            m = type(zero)(2.0) * mi * mj / (mi + mj)
        acc += (W[k, cl] * m) * (wp.vector(u[j], v[j], wj) - Ui)
        k += dk
    acc = acc / rho[i]
    du[i] = du[i] + acc[0]
    dv[i] = dv[i] + acc[1]
    if dim == 3:
        dw[i] = dw[i] + acc[2]


overload_float(
    viscous_pairwise,
    lambda s, v: [int, *[wp.array(dtype=int)] * 3, wp.array2d(dtype=s), int, int, *[wp.array(dtype=s)] * 8],
)


@wp.kernel
def pairwise_viscosity_weights(
    start: int,
    offsets: wp.array(dtype=int),
    indices: wp.array(dtype=int),
    mu: wp.array(dtype=Any),
    rho: wp.array(dtype=Any),
    col: int,
    W: wp.array2d(dtype=wp.float64),
    Ws: wp.array2d(dtype=wp.float64),
):
    """Column ``col`` (the Laplacian) of point i's float64 weights times ``mu_ij / rho_i`` (``mu_ij
    = 2 mu_i mu_j / (mu_i + mu_j)``), the diagonal minus their sum: the matrix rows of
    ``viscous_pairwise``'s ``(1 / rho_i) sum_j L_ij mu_ij (U_j - U_i)``, for the implicit viscous
    step of several phases."""
    i = wp.tid() + start
    mi = wp.float64(mu[i])
    ri = wp.float64(rho[i])
    s = wp.float64(0.0)
    for k in range(offsets[i], offsets[i + 1]):
        mj = wp.float64(mu[indices[k]])
        m = wp.float64(0.0)
        if mi + mj > wp.float64(0.0):
            m = wp.float64(2.0) * mi * mj / (mi + mj)
        w = W[k, col] * m / ri
        W[k, col] = w
        s += w
    Ws[i, col] = -s


overload_float(
    pairwise_viscosity_weights,
    lambda s, v: [int, wp.array(dtype=int), wp.array(dtype=int), wp.array(dtype=s), wp.array(dtype=s), int,
                  wp.array2d(dtype=wp.float64), wp.array2d(dtype=wp.float64)],
)


@wp.kernel
def tangential_shift(start: int, moving: wp.array(dtype=int), colour: wp.array(dtype=Any), own: wp.array(dtype=Any),
                     n: wp.array(dtype=Any), valid: wp.array(dtype=int), band: Any, one_sided: int,
                     d: wp.array(dtype=Any), dc: wp.array(dtype=Any)):
    """Interface-preserving shift: on a moving particle whose smoothed colour is in ``(band, 1 -
    band)`` (near the interface) the Fickian shift ``dc`` loses its component along the interface
    normal ``n`` (removed from the total ``d`` too): with ``one_sided`` only where it points
    towards the interface (``own`` = 1 in the colour's phase, into which n points), else both
    ways; so the shift moves particles along the interface or into their own phase, not across.
    Where the normal is not valid there the Fickian shift is dropped."""
    i = wp.tid() + start
    if moving[i] != 0:
        c = colour[i]
        if c > band and c < type(c)(1.0) - band:
            f = dc[i]
            cut = f
            if valid[i] != 0:
                ni = n[i]
                fn = wp.dot(f, ni)
                cut = fn * ni
                if one_sided != 0:
                    # n points into the colour's phase: towards the interface is -n there, +n outside
                    side = type(c)(2.0) * own[i] - type(c)(1.0)
                    if fn * side > c - c:
                        cut = f - f
            d[i] = d[i] - cut
            dc[i] = f - cut


overload_float(
    tangential_shift,
    lambda s, v: [int, wp.array(dtype=int), wp.array(dtype=s), wp.array(dtype=s), wp.array(dtype=v),
                  wp.array(dtype=int), s, int, wp.array(dtype=v), wp.array(dtype=v)],
)
