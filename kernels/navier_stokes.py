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

from .common import SCALARS, min_image, overload_float, wrap_periodic
from .levelset import upwind_weight
from .smoothing import wendland_c2_dr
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
    gx = zero
    gy = zero
    gz = zero
    pi = phi[i]
    k, dk = row_start(i, offsets, slice_ptr)
    left = offsets[i + 1] - offsets[i]
    while left > 0:
        left -= 1
        df = type(zero)(phi[indices[k]] - pi)
        gx += W[k, cg] * df
        gy += W[k, cg + 1] * df
        if dim == 3:
            gz += W[k, cg + 2] * df
        k += dk
    u[i] = u[i] - c * gx
    v[i] = v[i] - c * gy
    if dim == 3:
        w[i] = w[i] - c * gz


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
@wp.kernel
def shift_displacement(
    start: int,
    offsets: wp.array(dtype=int),
    indices: wp.array(dtype=int),
    x: wp.array(dtype=Any),
    period: Any,
    volume: wp.array(dtype=Any),
    moving: wp.array(dtype=int),
    dim: int,
    support: Any,
    coef: Any,
    max_shift: Any,
    d: wp.array(dtype=Any),
):
    """Fickian shift of a moving particle (Lind et al. 2012, J. Comput. Phys. 231:1499):
    ``d_i = -coef grad C_i``, ``grad C_i = sum_j V_j grad_i W_ij`` (Wendland C2 on the stencil
    radius, every neighbour, fixed wall points included so particles are pushed off walls), at
    most ``max_shift`` long; 0 on fixed points."""
    i = wp.tid() + start
    xi = x[i]
    out = xi - xi
    if moving[i] != 0:
        zero = support - support
        gc = out
        for k in range(offsets[i], offsets[i + 1]):
            j = indices[k]
            x_ij = min_image(xi - x[j], period)
            r = wp.length(x_ij)
            if r < support and r > zero:
                gc += (volume[j] * wendland_c2_dr(r, support, dim) / r) * x_ij
        out = -coef * gc
        ld = wp.length(out)
        if ld > max_shift:
            out = out * (max_shift / ld)
    d[i] = out


overload_float(
    shift_displacement,
    lambda s, v: [int, wp.array(dtype=int), wp.array(dtype=int), wp.array(dtype=v), v, wp.array(dtype=s),
                  wp.array(dtype=int), int, s, s, s, wp.array(dtype=v)],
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
):
    """Move a particle, ``x += c0 U0 + c1 U + d`` (the predictor ``dt U^n``, or the trapezoidal
    corrector ``dt/2 (U^{n+1} - U^n)``, and the shift ``d``), wrapped on periodic axes, and carry
    its values to the shifted position by the first-order Taylor correction ``f += d . grad f``
    (velocity and pressure)."""
    i = wp.tid() + start
    if moving[i] != 0:
        di = d[i]
        z = u[i] - u[i]
        dw = z
        wa = z
        if dim == 3:
            wa = c0 * w0[i] + c1 * w[i]
            dw = wp.dot(di, gw[i])
            w[i] = w[i] + dw
        step = type(di)(c0 * u0[i] + c1 * u[i], c0 * v0[i] + c1 * v[i], wa)
        x[i] = wrap_periodic(x[i] + step + di, lo, period)
        u[i] = u[i] + wp.dot(di, gu[i])
        v[i] = v[i] + wp.dot(di, gv[i])
        p[i] = p[i] + wp.dot(di, gp[i])


overload_float(
    lagrangian_move,
    lambda s, v: [int, wp.array(dtype=int), int, wp.array(dtype=v), v, v, s, s, *[wp.array(dtype=s)] * 7,
                  *[wp.array(dtype=v)] * 5],
)
