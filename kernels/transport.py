"""Right-hand sides of the transport models on fixed points (advection-diffusion, reaction-diffusion,
Burgers), each one fused loop over the neighbours in the difference form of
:mod:`pntwrks_warp.kernels.stencil` (``D f_i = sum_k W[k, c] (f_j - f_i)``).

Column arguments name the stencil columns of the model's operator: ``cg`` the first of the
``dim`` gradient columns (they are contiguous), ``cl`` the Laplacian, ``ch`` the Hessian columns
(xx, yy, zz, xy, xz, yz; the z ones unused in 2D).
"""

from typing import Any

import warp as wp

from .common import overload_float
from .stencil import row_start


@wp.func
def streamline_tau(speed: Any, d: Any, h: Any):
    """Streamline-diffusion intrinsic time tau = h / (2 |V|) xi(Pe), xi = coth(Pe) - 1/Pe,
    Pe = |V| h / (2 D) (Brooks & Hughes 1982, Comput. Methods Appl. Mech. Eng. 32:199); a
    series below Pe = 0.1, where coth(Pe) - 1/Pe cancels; xi = 1 for D = 0."""
    zero = speed - speed
    one = type(speed)(1.0)
    two = type(speed)(2.0)
    tau = zero
    if speed > zero:
        xi = one
        if d > zero:
            pe = speed * h / (two * d)
            if pe < type(speed)(0.1):
                p2 = pe * pe
                xi = pe * (one / type(speed)(3.0) - p2 / type(speed)(45.0) + two * p2 * p2 / type(speed)(945.0))
            else:
                xi = one / wp.tanh(pe) - one / pe
        tau = h * xi / (two * speed)
    return tau


@wp.kernel
def advection_diffusion_rhs(
    start: int,
    offsets: wp.array(dtype=int),
    slice_ptr: wp.array(dtype=int),
    indices: wp.array(dtype=int),
    W: wp.array2d(dtype=Any),
    cg: int,
    cl: int,
    ch: wp.array(dtype=int),
    dim: int,
    h: Any,
    conservative: int,
    streamline: int,
    u: wp.array(dtype=Any),
    V: wp.array(dtype=Any),
    D: wp.array(dtype=Any),
    R: wp.array(dtype=Any),
    du: wp.array(dtype=Any),
):
    """du = D lap u + grad D . grad u - V . grad u [- u div V] + R [+ tau V V : hess u].

    ``conservative``: the flux form -div(u V) = -V . grad u - u div V, div V from the gradient
    weights on the velocity values; ``streamline``: streamline diffusion (:func:`streamline_tau`)."""
    i = wp.tid() + start
    ui = u[i]
    vi = V[i]
    di = D[i]
    zero = ui - ui
    g = type(vi)()
    gd = type(vi)()
    lap = zero
    divv = zero
    vvh = zero
    two = type(ui)(2.0)
    k, dk = row_start(i, offsets, slice_ptr)
    left = offsets[i + 1] - offsets[i]
    while left > 0:
        left -= 1
        j = indices[k]
        dj = u[j] - ui
        ddj = D[j] - di
        lap += W[k, cl] * dj
        vj = V[j] - vi
        for a in range(3):
            if a < dim:
                w = W[k, cg + a]
                g[a] = g[a] + w * dj
                gd[a] = gd[a] + w * ddj
                divv += w * vj[a]
        if streamline != 0:
            s = vi[0] * vi[0] * W[k, ch[0]] + vi[1] * vi[1] * W[k, ch[1]] + two * vi[0] * vi[1] * W[k, ch[3]]
            if dim == 3:
                s += vi[2] * vi[2] * W[k, ch[2]] + two * (vi[0] * vi[2] * W[k, ch[4]] + vi[1] * vi[2] * W[k, ch[5]])
            vvh += s * dj
        k += dk
    out = di * lap + wp.dot(gd, g) - wp.dot(vi, g) + R[i]
    if conservative != 0:
        out -= ui * divv
    if streamline != 0:
        out += streamline_tau(wp.length(vi), di, h) * vvh
    du[i] = out


overload_float(
    advection_diffusion_rhs,
    lambda s, v: [int, *[wp.array(dtype=int)] * 3, wp.array2d(dtype=s), int, int, wp.array(dtype=int),
                  int, s, int, int, wp.array(dtype=s), wp.array(dtype=v), wp.array(dtype=s), wp.array(dtype=s),
                  wp.array(dtype=s)],
)


@wp.kernel
def velocity_divergence(start: int, offsets: wp.array(dtype=int), slice_ptr: wp.array(dtype=int),
                        indices: wp.array(dtype=int),
                        W: wp.array2d(dtype=Any), cg: int, dim: int, V: wp.array(dtype=Any),
                        out: wp.array(dtype=Any)):
    """out_i = div V at point i from the gradient weights (what the conservative form uses)."""
    i = wp.tid() + start
    vi = V[i]
    s = vi[0] - vi[0]
    k, dk = row_start(i, offsets, slice_ptr)
    left = offsets[i + 1] - offsets[i]
    while left > 0:
        left -= 1
        vj = V[indices[k]] - vi
        for a in range(3):
            if a < dim:
                s += W[k, cg + a] * vj[a]
        k += dk
    out[i] = s


overload_float(
    velocity_divergence,
    lambda s, v: [int, *[wp.array(dtype=int)] * 3, wp.array2d(dtype=s), int, int, wp.array(dtype=v),
                  wp.array(dtype=s)],
)


@wp.kernel
def fisher_kpp_rhs(start: int, offsets: wp.array(dtype=int), slice_ptr: wp.array(dtype=int),
                   indices: wp.array(dtype=int), W: wp.array2d(dtype=Any),
                   cl: int, d: Any, r: Any, u: wp.array(dtype=Any), du: wp.array(dtype=Any)):
    """du = D lap u + r u (1 - u) (Fisher 1937; Kolmogorov, Petrovsky & Piskunov 1937)."""
    i = wp.tid() + start
    ui = u[i]
    lap = ui - ui
    k, dk = row_start(i, offsets, slice_ptr)
    left = offsets[i + 1] - offsets[i]
    while left > 0:
        left -= 1
        lap += W[k, cl] * (u[indices[k]] - ui)
        k += dk
    du[i] = d * lap + r * ui * (type(ui)(1.0) - ui)


overload_float(
    fisher_kpp_rhs,
    lambda s, v: [int, *[wp.array(dtype=int)] * 3, wp.array2d(dtype=s), int, s, s, wp.array(dtype=s),
                  wp.array(dtype=s)],
)


@wp.kernel
def gray_scott_rhs(start: int, offsets: wp.array(dtype=int), slice_ptr: wp.array(dtype=int),
                   indices: wp.array(dtype=int), W: wp.array2d(dtype=Any),
                   cl: int, diff_u: Any, diff_v: Any, feed: Any, kill: Any, u: wp.array(dtype=Any),
                   v: wp.array(dtype=Any), du: wp.array(dtype=Any), dv: wp.array(dtype=Any)):
    """du = Du lap u - u v^2 + F (1 - u), dv = Dv lap v + u v^2 - (F + k) v (Pearson 1993)."""
    i = wp.tid() + start
    ui = u[i]
    vi = v[i]
    lu = ui - ui
    lv = lu
    k, dk = row_start(i, offsets, slice_ptr)
    left = offsets[i + 1] - offsets[i]
    while left > 0:
        left -= 1
        j = indices[k]
        w = W[k, cl]
        lu += w * (u[j] - ui)
        lv += w * (v[j] - vi)
        k += dk
    uvv = ui * vi * vi
    du[i] = diff_u * lu - uvv + feed * (type(ui)(1.0) - ui)
    dv[i] = diff_v * lv + uvv - (feed + kill) * vi


overload_float(
    gray_scott_rhs,
    lambda s, v: [int, *[wp.array(dtype=int)] * 3, wp.array2d(dtype=s), int, s, s, s, s,
                  wp.array(dtype=s), wp.array(dtype=s), wp.array(dtype=s), wp.array(dtype=s)],
)


@wp.kernel
def burgers_rhs(
    start: int,
    offsets: wp.array(dtype=int),
    slice_ptr: wp.array(dtype=int),
    indices: wp.array(dtype=int),
    W: wp.array2d(dtype=Any),
    cg: int,
    cl: int,
    dim: int,
    nu: Any,
    c_shock: Any,
    h: Any,
    nu_cap: Any,
    u: wp.array(dtype=Any),
    v: wp.array(dtype=Any),
    w: wp.array(dtype=Any),
    du: wp.array(dtype=Any),
    dv: wp.array(dtype=Any),
    dw: wp.array(dtype=Any),
    nu_art: wp.array(dtype=Any),
):
    """dU = -(U . grad) U + (nu + nu_art) lap U with nu_art = min(c_shock h^2 |div U|, nu_cap) (a von
    Neumann-Richtmyer-type shock viscosity, capped so that it cannot exceed the value the time
    step was chosen for). In 2D ``w`` is read and ``dw`` written only when dim == 3."""
    i = wp.tid() + start
    zero = u[i] - u[i]
    wi = zero
    if dim == 3:
        wi = w[i]
    Ui = wp.vector(u[i], v[i], wi)
    adv = wp.vector(zero, zero, zero)
    lap = adv
    div = zero
    k, dk = row_start(i, offsets, slice_ptr)
    left = offsets[i + 1] - offsets[i]
    while left > 0:
        left -= 1
        j = indices[k]
        wj = zero
        if dim == 3:
            wj = w[j]
        dU = wp.vector(u[j], v[j], wj) - Ui
        ug = zero  # U_i . (gradient weights of neighbour k)
        for b in range(3):
            if b < dim:
                gw = W[k, cg + b]
                ug += Ui[b] * gw
                div += gw * dU[b]
        adv += ug * dU
        lap += W[k, cl] * dU
        k += dk
    na = wp.min(c_shock * h * h * wp.abs(div), nu_cap)
    out = (nu + na) * lap - adv
    nu_art[i] = na
    du[i] = out[0]
    dv[i] = out[1]
    if dim == 3:
        dw[i] = out[2]


overload_float(
    burgers_rhs,
    lambda s, v: [int, *[wp.array(dtype=int)] * 3, wp.array2d(dtype=s), int, int, int, s, s, s, s,
                  *([wp.array(dtype=s)] * 7)],
)
