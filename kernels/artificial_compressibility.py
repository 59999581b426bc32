"""Artificial-compressibility terms on fixed points (the model of
:mod:`pntwrks_warp.models.artificial_compressibility`; Chorin 1967, J. Comput. Phys. 2:12).

The momentum terms are :func:`pntwrks_warp.kernels.navier_stokes.momentum_rhs`'s; this kernel adds
the pressure gradient to them and writes the pressure equation

    dp/dt = -C_i^2 (div U)_i + eps C_i sum_k |a_k| [(p_j - p_i) - 1/2 (G_i + G_j) . x_ij]

with the local artificial sound speed ``C_i = beta sqrt(max(|U_i|^2, 1/2 V_ref^2))``, ``a_k`` the
gradient weights of neighbour k and ``G`` the pressure gradient. The second term is the
isotropic form of the upwind-biased edge dissipation of the momentum equation (acoustic waves go
every way, so ``|a_k|`` replaces ``|U_i . a_k|``): zero on quadratics, O(h^3) on smooth
pressures, but the difference term alone on the collocated odd-even (checkerboard) modes that
the central gradient does not see.
"""

from typing import Any

import warp as wp

from .common import min_image, overload_float
from .stencil import row_start


@wp.kernel
def continuity_rhs(
    start: int,
    offsets: wp.array(dtype=int),
    slice_ptr: wp.array(dtype=int),
    indices: wp.array(dtype=int),
    W: wp.array2d(dtype=Any),
    cg: int,
    dim: int,
    x: wp.array(dtype=Any),
    period: Any,
    u: wp.array(dtype=Any),
    v: wp.array(dtype=Any),
    w: wp.array(dtype=Any),
    p: wp.array(dtype=Any),
    gp: wp.array(dtype=Any),
    beta: Any,
    vref2: Any,
    eps: Any,
    du: wp.array(dtype=Any),
    dv: wp.array(dtype=Any),
    dw: wp.array(dtype=Any),
    dp: wp.array(dtype=Any),
):
    """``dU -= grad p`` (``gp``, added to the momentum terms already in ``du, dv, dw``) and ``dp``
    of the module docstring."""
    i = wp.tid() + start
    ui = u[i]
    vi = v[i]
    zero = ui - ui
    half = type(zero)(0.5)
    wi = zero
    if dim == 3:
        wi = w[i]
    pi = p[i]
    gpi = gp[i]
    xi = x[i]
    c = beta * wp.sqrt(wp.max(ui * ui + vi * vi + wi * wi, half * vref2))
    d = zero
    diss = zero
    k, dk = row_start(i, offsets, slice_ptr)
    left = offsets[i + 1] - offsets[i]
    while left > 0:
        left -= 1
        j = indices[k]
        a = wp.vector(W[k, cg], W[k, cg + 1], zero)
        d += a[0] * (u[j] - ui) + a[1] * (v[j] - vi)
        if dim == 3:
            a[2] = W[k, cg + 2]
            d += a[2] * (w[j] - wi)
        dx = min_image(x[j] - xi, period)
        diss += wp.length(a) * ((p[j] - pi) - half * wp.dot(gpi + gp[j], dx))
        k += dk
    du[i] = du[i] - gpi[0]
    dv[i] = dv[i] - gpi[1]
    if dim == 3:
        dw[i] = dw[i] - gpi[2]
    dp[i] = -c * c * d + eps * c * diss


overload_float(
    continuity_rhs,
    lambda s, v: [int, *[wp.array(dtype=int)] * 3, wp.array2d(dtype=s), int, int, wp.array(dtype=v), v,
                  *[wp.array(dtype=s)] * 4, wp.array(dtype=v), s, s, s, *[wp.array(dtype=s)] * 4],
)
