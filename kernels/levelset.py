"""Level-set kernels on points: right-hand sides of the level-set family, Sussman-Smereka-Osher
reinitialisation, the Olsson-Kreiss conservative level set and its mass fix.

Every derivative is taken from the stored stencil weights in difference form
(``D f_i = sum_k W[k, c] (f_{j_k} - f_i)``, see :mod:`pntwrks_warp.kernels.stencil`): a gradient
pass first (the upwind term reads the neighbours' gradients), then one pass over the neighbours
gathers the Laplacian, the Hessian and the upwind term of a point. The Hessian enters only
through quadratic forms ``u^T H u`` (normal or streamline second derivatives), so no matrix
type is needed.

Upwind-biased transport (``upwind``): for a transport velocity ``w_i`` the edge dissipation

    alpha sum_k |w_i . a_k| [(f_j - f_i) - 1/2 (g_i + g_j) . x_ij]

(``a_k`` = the gradient weights of neighbour k, ``g`` = the gradients) is the edge-based
upwind flux with linearly reconstructed states: with alpha = 1 on a lattice in 1D it turns the
central difference into upwinding of the reconstructed values. The bracket is O(h^3) on
smooth fields (zero on quadratics), so the added rate is O(h^2) and the scheme stays second
order; at a kink it is O(h) and rounds the kink at a rate of order alpha |w|. The transport
kernels take alpha per point and a separate per-point coefficient ``beta`` of the reconstruction
term (``alpha_i sum_k |w . a_k| (f_j - f_i) - beta_i sum_k |w . a_k| 1/2 (g_i + g_j) . x_ij``;
``beta = alpha`` except where the model lowers it to keep a row's diagonal <= 0, see
:meth:`pntwrks_warp.models.levelset.ModelLevelSet.upwind_alphas`).
"""

from typing import Any

import warp as wp

from .common import min_image, overload_float
from .stencil import row_start


@wp.func
def quad_form(hxx: Any, hyy: Any, hzz: Any, hxy: Any, hxz: Any, hyz: Any, u: Any):
    """``u^T H u`` of the symmetric Hessian (hxx, hyy, hzz, hxy, hxz, hyz)."""
    two = type(hxx)(2.0)
    return (hxx * u[0] * u[0] + hyy * u[1] * u[1] + hzz * u[2] * u[2]
            + two * (hxy * u[0] * u[1] + hxz * u[0] * u[2] + hyz * u[1] * u[2]))


@wp.func
def streamline(hxx: Any, hyy: Any, hzz: Any, hxy: Any, hxz: Any, hyz: Any, w: Any, stab_h: Any):
    """Streamline diffusion ``tau (w . grad)^2 f = tau w^T H w`` with ``tau = stab_h / |w|``
    (``stab_h = c h``: a diffusivity ``c h |w|`` along ``w`` only)."""
    wl = wp.length(w)
    s = hxx - hxx
    if wl > s:
        s = stab_h * quad_form(hxx, hyy, hzz, hxy, hxz, hyz, w) / wl
    return s


@wp.func
def upwind_term(W: wp.array2d(dtype=Any), k: int, cg: int, dim: int, w: Any, df: Any, gi: Any, gj: Any, dx: Any):
    """``|w . a_k| [(f_j - f_i) - 1/2 (g_i + g_j) . x_ij]`` of neighbour k (module docstring)."""
    aw = W[k, cg] * w[0] + W[k, cg + 1] * w[1]
    if dim == 3:
        aw += W[k, cg + 2] * w[2]
    return wp.abs(aw) * (df - type(df)(0.5) * wp.dot(gi + gj, dx))


@wp.func
def upwind_weight(W: wp.array2d(dtype=Any), k: int, cg: int, dim: int, w: Any):
    """``|w . a_k|`` of neighbour k."""
    aw = W[k, cg] * w[0] + W[k, cg + 1] * w[1]
    if dim == 3:
        aw += W[k, cg + 2] * w[2]
    return wp.abs(aw)


@wp.kernel
def levelset_rate(
    start: int,
    offsets: wp.array(dtype=int),
    slice_ptr: wp.array(dtype=int),
    indices: wp.array(dtype=int),
    W: wp.array2d(dtype=Any),
    cg: int,
    clap: int,
    cxx: int,
    cyy: int,
    czz: int,
    cxy: int,
    cxz: int,
    cyz: int,
    dim: int,
    x: wp.array(dtype=Any),
    period: Any,
    phi: wp.array(dtype=Any),
    grad: wp.array(dtype=Any),
    vel: wp.array(dtype=Any),
    b: Any,
    a_lap: Any,
    a_nn: Any,
    a_react: Any,
    inv_w2: Any,
    vn: Any,
    alpha: wp.array(dtype=Any),
    beta: wp.array(dtype=Any),
    stab_h: Any,
    eps_g: Any,
    out: wp.array(dtype=Any),
):
    """``out = b (a_lap lap f + a_nn n^T H n + a_react f (1 - f^2) / w^2) - w . grad f + upwind
    + streamline`` with ``w = v + V_n n``, ``n = grad f / sqrt(|grad f|^2 + eps_g^2)`` (so
    ``w . grad f = v . grad f + V_n |grad f|``). With (a_lap, a_nn) = (1, -1) the first term is
    ``b kappa |grad f|`` (``kappa |grad f| = lap f - n^T H n``)."""
    i = wp.tid() + start
    fi = phi[i]
    gi = grad[i]
    xi = x[i]
    zero = fi - fi
    n = gi / wp.sqrt(wp.dot(gi, gi) + eps_g * eps_g)
    w = vel[i] + vn * n
    lap = zero
    up = zero
    rec = zero
    hxx = zero
    hyy = zero
    hzz = zero
    hxy = zero
    hxz = zero
    hyz = zero
    k, dk = row_start(i, offsets, slice_ptr)
    left = offsets[i + 1] - offsets[i]
    while left > 0:
        left -= 1
        j = indices[k]
        df = phi[j] - fi
        lap += W[k, clap] * df
        hxx += W[k, cxx] * df
        hyy += W[k, cyy] * df
        hxy += W[k, cxy] * df
        if dim == 3:
            hzz += W[k, czz] * df
            hxz += W[k, cxz] * df
            hyz += W[k, cyz] * df
        aw = upwind_weight(W, k, cg, dim, w)
        up += aw * df
        rec += aw * wp.dot(gi + grad[j], min_image(x[j] - xi, period))
        k += dk
    one = type(fi)(1.0)
    up = alpha[i] * up - type(fi)(0.5) * beta[i] * rec
    diff = b * (a_lap * lap + a_nn * quad_form(hxx, hyy, hzz, hxy, hxz, hyz, n) + a_react * fi * (one - fi * fi) * inv_w2)
    out[i] = diff - wp.dot(w, gi) + up + streamline(hxx, hyy, hzz, hxy, hxz, hyz, w, stab_h)


overload_float(
    levelset_rate,
    lambda s, v: [int, *[wp.array(dtype=int)] * 3, wp.array2d(dtype=s)] + [int] * 9
    + [wp.array(dtype=v), v, wp.array(dtype=s), wp.array(dtype=v), wp.array(dtype=v)] + [s] * 6
    + [wp.array(dtype=s), wp.array(dtype=s), s, s, wp.array(dtype=s)],
)


@wp.kernel
def conservative_rate(
    start: int,
    offsets: wp.array(dtype=int),
    slice_ptr: wp.array(dtype=int),
    indices: wp.array(dtype=int),
    W: wp.array2d(dtype=Any),
    cg: int,
    cxx: int,
    cyy: int,
    czz: int,
    cxy: int,
    cxz: int,
    cyz: int,
    dim: int,
    x: wp.array(dtype=Any),
    period: Any,
    psi: wp.array(dtype=Any),
    grad: wp.array(dtype=Any),
    vel: wp.array(dtype=Any),
    alpha: wp.array(dtype=Any),
    beta: wp.array(dtype=Any),
    stab_h: Any,
    out: wp.array(dtype=Any),
):
    """``out = -div(psi v) + upwind + streamline`` (conservative transport, both stabilisations
    along v)."""
    i = wp.tid() + start
    fi = psi[i]
    gi = grad[i]
    xi = x[i]
    zero = fi - fi
    vi = vel[i]
    fl = fi * vi
    div = zero
    up = zero
    rec = zero
    hxx = zero
    hyy = zero
    hzz = zero
    hxy = zero
    hxz = zero
    hyz = zero
    k, dk = row_start(i, offsets, slice_ptr)
    left = offsets[i + 1] - offsets[i]
    while left > 0:
        left -= 1
        j = indices[k]
        df = psi[j] - fi
        dF = psi[j] * vel[j] - fl
        div += W[k, cg] * dF[0] + W[k, cg + 1] * dF[1]
        hxx += W[k, cxx] * df
        hyy += W[k, cyy] * df
        hxy += W[k, cxy] * df
        if dim == 3:
            div += W[k, cg + 2] * dF[2]
            hzz += W[k, czz] * df
            hxz += W[k, cxz] * df
            hyz += W[k, cyz] * df
        aw = upwind_weight(W, k, cg, dim, vi)
        up += aw * df
        rec += aw * wp.dot(gi + grad[j], min_image(x[j] - xi, period))
        k += dk
    up = alpha[i] * up - type(fi)(0.5) * beta[i] * rec
    out[i] = -div + up + streamline(hxx, hyy, hzz, hxy, hxz, hyz, vi, stab_h)


overload_float(
    conservative_rate,
    lambda s, v: [int, *[wp.array(dtype=int)] * 3, wp.array2d(dtype=s)] + [int] * 8
    + [wp.array(dtype=v), v, wp.array(dtype=s), wp.array(dtype=v), wp.array(dtype=v), wp.array(dtype=s),
       wp.array(dtype=s), s, wp.array(dtype=s)],
)


@wp.kernel
def compression_rate(
    start: int,
    offsets: wp.array(dtype=int),
    slice_ptr: wp.array(dtype=int),
    indices: wp.array(dtype=int),
    W: wp.array2d(dtype=Any),
    cg: int,
    clap: int,
    dim: int,
    psi: wp.array(dtype=Any),
    nrm: wp.array(dtype=Any),
    eps: Any,
    out: wp.array(dtype=Any),
):
    """Olsson-Kreiss compression: ``out = -div(psi (1 - psi) n) + eps lap psi`` with the unit
    normals ``n`` frozen at the start of the reinitialisation (central differences: an upwind
    dissipation here was measured to spoil both the profile and the mass balance)."""
    i = wp.tid() + start
    fi = psi[i]
    one = type(fi)(1.0)
    fl = fi * (one - fi) * nrm[i]
    div = fi - fi
    lap = div
    k, dk = row_start(i, offsets, slice_ptr)
    left = offsets[i + 1] - offsets[i]
    while left > 0:
        left -= 1
        j = indices[k]
        pj = psi[j]
        dF = pj * (one - pj) * nrm[j] - fl
        div += W[k, cg] * dF[0] + W[k, cg + 1] * dF[1]
        if dim == 3:
            div += W[k, cg + 2] * dF[2]
        lap += W[k, clap] * (pj - fi)
        k += dk
    out[i] = eps * lap - div


overload_float(
    compression_rate,
    lambda s, v: [int, *[wp.array(dtype=int)] * 3, wp.array2d(dtype=s), int, int, int,
                  wp.array(dtype=s), wp.array(dtype=v), s, wp.array(dtype=s)],
)


@wp.kernel
def normalize(start: int, g: wp.array(dtype=Any), eps_g: Any, out: wp.array(dtype=Any)):
    """``out = g / sqrt(|g|^2 + eps_g^2)`` (unit normals, zero where the field is flat)."""
    i = wp.tid() + start
    gi = g[i]
    out[i] = gi / wp.sqrt(wp.dot(gi, gi) + eps_g * eps_g)


overload_float(normalize, lambda s, v: [int, wp.array(dtype=v), s, wp.array(dtype=v)])


@wp.kernel
def reinit_rate(
    start: int,
    offsets: wp.array(dtype=int),
    slice_ptr: wp.array(dtype=int),
    indices: wp.array(dtype=int),
    W: wp.array2d(dtype=Any),
    cg: int,
    dim: int,
    x: wp.array(dtype=Any),
    period: Any,
    phi: wp.array(dtype=Any),
    grad: wp.array(dtype=Any),
    sgn: wp.array(dtype=Any),
    alpha: Any,
    eps_g: Any,
    out: wp.array(dtype=Any),
):
    """Sussman-Smereka-Osher: ``out = S (1 - |grad f|) + upwind`` with the upwind dissipation
    along the characteristic velocity ``S n`` of ``f_tau + S n . grad f = S`` (it vanishes on
    the interface, where S = 0, and is O(h^2) on smooth fields)."""
    i = wp.tid() + start
    fi = phi[i]
    gi = grad[i]
    xi = x[i]
    s = sgn[i]
    w = s * gi / wp.sqrt(wp.dot(gi, gi) + eps_g * eps_g)
    up = fi - fi
    k, dk = row_start(i, offsets, slice_ptr)
    left = offsets[i + 1] - offsets[i]
    while left > 0:
        left -= 1
        j = indices[k]
        up += upwind_term(W, k, cg, dim, w, phi[j] - fi, gi, grad[j], min_image(x[j] - xi, period))
        k += dk
    out[i] = s * (type(fi)(1.0) - wp.length(gi)) + alpha * up


overload_float(
    reinit_rate,
    lambda s, v: [int, *[wp.array(dtype=int)] * 3, wp.array2d(dtype=s), int, int,
                  wp.array(dtype=v), v, wp.array(dtype=s), wp.array(dtype=v), wp.array(dtype=s), s, s,
                  wp.array(dtype=s)],
)


@wp.kernel
def reinit_update(start: int, phi: wp.array(dtype=Any), rate: wp.array(dtype=Any), sgn: wp.array(dtype=Any),
                  dtau: Any):
    """Forward-Euler pseudo-time step that keeps the sign of ``phi0`` (``sgn``): a value may come
    to zero but not cross it, so the reinitialisation cannot create interfaces where a wrong
    gradient (next to a wall, at a kink) keeps pushing."""
    i = wp.tid() + start
    f = phi[i] + dtau * rate[i]
    s = sgn[i]
    zero = f - f
    if s > zero and f < zero:
        f = zero
    if s < zero and f > zero:
        f = zero
    phi[i] = f


overload_float(reinit_update, lambda s, v: [int, wp.array(dtype=s), wp.array(dtype=s), wp.array(dtype=s), s])


@wp.kernel
def smoothed_sign(start: int, phi: wp.array(dtype=Any), grad: wp.array(dtype=Any), free: wp.array(dtype=Any),
                  h2: Any, band: Any, out: wp.array(dtype=Any)):
    """``S = phi / sqrt(phi^2 + h^2)`` (Sussman, Smereka & Osher 1994) times the cut-off of Peng
    et al. (1999, J. Comput. Phys. 155:410) if ``band > 0``: 1 within ``band`` of the interface,
    0 beyond twice that (distance estimated as ``|phi| / |grad phi|``), a cubic between; times ``free`` (0 on
    the rows held fixed)."""
    i = wp.tid() + start
    f = phi[i]
    g = wp.length(grad[i])
    one = type(f)(1.0)
    c = free[i]
    a = wp.abs(f)
    if band > f - f and a > band * g:
        c = f - f
        if a < type(f)(2.0) * band * g:
            q = a / (band * g) - one  # 0 .. 1 across the taper
            c = free[i] * (one - q) * (one - q) * (one + type(f)(2.0) * q)
    out[i] = c * f / wp.sqrt(f * f + h2)


overload_float(smoothed_sign, lambda s, v: [int, wp.array(dtype=s), wp.array(dtype=v), wp.array(dtype=s), s, s,
                                            wp.array(dtype=s)])


@wp.func
def mass_weight(psi: Any, free: Any, mode: int):
    """Where a mass correction goes: every free row (mode 0) or the interface, psi (1 - psi)
    (mode 1); ``free`` is 0 on rows whose values a boundary condition sets."""
    w = free
    if mode == 1:
        w = free * wp.max(psi * (type(psi)(1.0) - psi), psi - psi)
    return w


@wp.kernel
def mass_terms(start: int, rate: wp.array(dtype=Any), vol: wp.array(dtype=Any), psi: wp.array(dtype=Any),
               free: wp.array(dtype=Any), mode: int, a: wp.array(dtype=wp.float64), b: wp.array(dtype=wp.float64)):
    """``a_i = V_i rate_i``, ``b_i = V_i w_i`` in float64 (summed by ``FixedReduce``)."""
    i = wp.tid() + start
    a[i] = wp.float64(vol[i] * rate[i])
    b[i] = wp.float64(vol[i] * mass_weight(psi[i], free[i], mode))


@wp.kernel
def remove_mass(start: int, rate: wp.array(dtype=Any), psi: wp.array(dtype=Any), free: wp.array(dtype=Any),
                mode: int, sums: wp.array(dtype=wp.float64)):
    """``rate_i -= w_i sum(V rate) / sum(V w)``: afterwards ``sum_i V_i rate_i = 0`` (round-off)."""
    i = wp.tid() + start
    if sums[1] > wp.float64(0.0):
        r = rate[i]
        rate[i] = r - type(r)(wp.float64(mass_weight(psi[i], free[i], mode)) * sums[0] / sums[1])


for _s in (wp.float32, wp.float64):
    _a = wp.array(dtype=_s)
    wp.overload(mass_terms, [int, _a, _a, _a, _a, int, wp.array(dtype=wp.float64), wp.array(dtype=wp.float64)])
    wp.overload(remove_mass, [int, _a, _a, _a, int, wp.array(dtype=wp.float64)])
