"""Smoothing kernels (SPH) and weight functions (MLS, GFDM), written with the support radius R.

Every function is a generic ``@wp.func`` (float32 or float64, the type of ``r``), is zero for
``r >= R`` and comes with its radial derivative ``*_dr`` = dW/dr. :func:`grad_w` turns dW/dr
into the gradient vector.

SPH kernels are normalised so that :math:`\\int_{R^d} W\\,dV = 1` in ``dim`` = 1, 2, 3:

- :func:`gaussian` -- Gaussian truncated at R = 3h, normalised over the truncated support;
- :func:`cubic_spline` -- Monaghan's M4 cubic spline, h = R/2 (Monaghan 1992);
- :func:`wendland_c2` -- Wendland C2 (Wendland 1995).

Weight functions are not normalised (value 1 at r = 0): the operator normalises them through
its moment matrix, so only their shape matters:

- :func:`weight_mls_gaussian` -- truncated, shifted Gaussian (Belytschko et al. 1996);
- :func:`weight_regularized` -- Most & Bucher (2005) regularised weight, ``param`` = eps;
- :func:`weight_quartic` -- quartic spline of GFDM (Benito et al. 2001).

Operator kernels pick a function at run time with an integer ``kind`` (the ``KERNEL_*`` /
``WEIGHT_*`` constants) through :func:`weight` and :func:`weight_dr`; host code maps names
with :data:`KINDS`.
"""

import math
from typing import Any

import warp as wp

from .common import min_image, overload_float

KERNEL_GAUSSIAN = wp.constant(0)
KERNEL_CUBIC = wp.constant(1)
KERNEL_WENDLAND = wp.constant(2)
WEIGHT_MLS_GAUSSIAN = wp.constant(3)
WEIGHT_REGULARIZED = wp.constant(4)
WEIGHT_QUARTIC = wp.constant(5)

#: Config name -> ``kind`` id, for host code (config uses names, never the integers).
KINDS = {
    "gaussian": KERNEL_GAUSSIAN,
    "cubic_spline": KERNEL_CUBIC,
    "wendland_c2": KERNEL_WENDLAND,
    "mls_gaussian": WEIGHT_MLS_GAUSSIAN,
    "regularized": WEIGHT_REGULARIZED,
    "quartic": WEIGHT_QUARTIC,
}

# Normalisation factors as module constants: inside a kernel an expression of Python float
# literals such as ``type(r)(2.0 / 3.0)`` is evaluated in float32 (measured: off by 2e-8, and the
# 1D cubic spline integrated to 1 + 3e-8 in float64); a ``wp.constant`` (and ``wp.pi``) keeps
# full precision.
CUBIC_SIGMA_1D = wp.constant(2.0 / 3.0)  # times h^-d
CUBIC_SIGMA_2D = wp.constant(10.0 / (7.0 * math.pi))
CUBIC_SIGMA_3D = wp.constant(1.0 / math.pi)
WENDLAND_SIGMA_1D = wp.constant(5.0 / 4.0)  # times R^-d
WENDLAND_SIGMA_2D = wp.constant(7.0 / math.pi)
WENDLAND_SIGMA_3D = wp.constant(21.0 / (2.0 * math.pi))

# Gaussian truncated at q = r/h = 3. Closed-form integrals of exp(-q^2) over the ball |q| < 3
# (h = 1); their inverses are the normalisation factors, so the truncated kernel integrates to 1
# to round-off; the untruncated factor pi^(-d/2) would lose 2.2e-5, 1.2e-4, 4.4e-4 in 1D/2D/3D.
_Q = 3.0
GAUSS_SIGMA_1D = wp.constant(1.0 / (math.sqrt(math.pi) * math.erf(_Q)))
GAUSS_SIGMA_2D = wp.constant(1.0 / (math.pi * (1.0 - math.exp(-_Q * _Q))))
GAUSS_SIGMA_3D = wp.constant(
    1.0 / (math.pi * (math.sqrt(math.pi) * math.erf(_Q) - 2.0 * _Q * math.exp(-_Q * _Q)))
)


@wp.func
def gaussian(r: Any, support: Any, dim: int):
    """Gaussian kernel truncated at R = 3h (Monaghan 1992; Liu & Liu 2003, sec. 3.3).

    :math:`W = \\sigma_d h^{-d} e^{-q^2}`, q = r/h, for r < R. The factors are the closed-form
    integrals over the truncated support (h = 1):
    :math:`\\sigma_1 = 1/(\\sqrt\\pi\\,\\mathrm{erf}\\,3)`, :math:`\\sigma_2 = 1/(\\pi(1-e^{-9}))`,
    :math:`\\sigma_3 = 1/(\\pi(\\sqrt\\pi\\,\\mathrm{erf}\\,3 - 6e^{-9}))`.
    W jumps by :math:`\\sigma e^{-9}` (1.2e-4 of W(0)) at R.
    """
    h = support / type(r)(_Q)
    sigma = type(r)(GAUSS_SIGMA_1D) / h
    if dim == 2:
        sigma = type(r)(GAUSS_SIGMA_2D) / (h * h)
    elif dim == 3:
        sigma = type(r)(GAUSS_SIGMA_3D) / (h * h * h)
    w = type(r)(0.0)
    if r < support:
        q = r / h
        w = sigma * wp.exp(-q * q)
    return w


@wp.func
def gaussian_dr(r: Any, support: Any, dim: int):
    """dW/dr of :func:`gaussian`: :math:`-2 (r/h^2) W`."""
    h = support / type(r)(_Q)
    return type(r)(-2.0) * r / (h * h) * gaussian(r, support, dim)


@wp.func
def _cubic_sigma(h: Any, dim: int):
    # 2/3h, 10/(7 pi h^2), 1/(pi h^3)
    sigma = type(h)(CUBIC_SIGMA_1D) / h
    if dim == 2:
        sigma = type(h)(CUBIC_SIGMA_2D) / (h * h)
    elif dim == 3:
        sigma = type(h)(CUBIC_SIGMA_3D) / (h * h * h)
    return sigma


@wp.func
def cubic_spline(r: Any, support: Any, dim: int):
    """Monaghan's M4 cubic spline (Monaghan 1992, 2005), h = R/2, q = r/h:

    :math:`W = \\sigma_d (1 - \\tfrac32 q^2 + \\tfrac34 q^3)` for q < 1,
    :math:`\\sigma_d \\tfrac14 (2-q)^3` for 1 <= q < 2; :math:`\\sigma_d` = 2/(3h),
    10/(7 pi h^2), 1/(pi h^3).
    """
    one = type(r)(1.0)
    h = support * type(r)(0.5)
    q = r / h
    w = type(r)(0.0)
    if q < one:
        w = one - type(r)(1.5) * q * q + type(r)(0.75) * q * q * q
    elif q < type(r)(2.0):
        t = type(r)(2.0) - q
        w = type(r)(0.25) * t * t * t
    return _cubic_sigma(h, dim) * w


@wp.func
def cubic_spline_dr(r: Any, support: Any, dim: int):
    """dW/dr of :func:`cubic_spline`: :math:`\\sigma_d/h\\,(-3q + \\tfrac94 q^2)` for q < 1,
    :math:`-\\sigma_d/h\\,\\tfrac34 (2-q)^2` for 1 <= q < 2."""
    one = type(r)(1.0)
    h = support * type(r)(0.5)
    q = r / h
    dw = type(r)(0.0)
    if q < one:
        dw = type(r)(-3.0) * q + type(r)(2.25) * q * q
    elif q < type(r)(2.0):
        t = type(r)(2.0) - q
        dw = type(r)(-0.75) * t * t
    return _cubic_sigma(h, dim) / h * dw


@wp.func
def wendland_c2(r: Any, support: Any, dim: int):
    """Wendland C2 kernel (Wendland 1995), q = r/R:

    2D/3D: :math:`W = \\sigma_d (1-q)^4 (1+4q)`, :math:`\\sigma_2 = 7/(\\pi R^2)`,
    :math:`\\sigma_3 = 21/(2\\pi R^3)`; 1D (the C2 function positive definite on R^1):
    :math:`W = \\tfrac{5}{4R} (1-q)^3 (1+3q)`.
    """
    q = r / support
    one = type(r)(1.0)
    w = type(r)(0.0)
    if q < one:
        t = one - q
        if dim == 1:
            w = type(r)(WENDLAND_SIGMA_1D) / support * t * t * t * (one + type(r)(3.0) * q)
        else:
            sigma = type(r)(WENDLAND_SIGMA_2D) / (support * support)
            if dim == 3:
                sigma = type(r)(WENDLAND_SIGMA_3D) / (support * support * support)
            w = sigma * t * t * t * t * (one + type(r)(4.0) * q)
    return w


@wp.func
def wendland_c2_dr(r: Any, support: Any, dim: int):
    """dW/dr of :func:`wendland_c2`: :math:`-20 q (1-q)^3 \\sigma_d / R` (2D/3D),
    :math:`-12 q (1-q)^2\\,\\tfrac{5}{4R^2}` (1D)."""
    q = r / support
    one = type(r)(1.0)
    dw = type(r)(0.0)
    if q < one:
        t = one - q
        if dim == 1:
            dw = type(r)(-15.0) / (support * support) * q * t * t
        else:
            sigma = type(r)(WENDLAND_SIGMA_2D) / (support * support)
            if dim == 3:
                sigma = type(r)(WENDLAND_SIGMA_3D) / (support * support * support)
            dw = type(r)(-20.0) * sigma / support * q * t * t * t
    return dw


@wp.func
def weight_mls_gaussian(r: Any, support: Any, alpha: Any):
    """Truncated Gaussian MLS weight (Belytschko et al. 1996), q = r/R:

    :math:`w = (e^{-(q/\\alpha)^2} - e^{-1/\\alpha^2}) / (1 - e^{-1/\\alpha^2})`, so w(0) = 1 and
    w(R) = 0 (continuous, unlike the truncated SPH Gaussian); alpha ~ 0.3-0.5.
    """
    w = type(r)(0.0)
    if r < support:
        q = r / (alpha * support)
        e1 = wp.exp(type(r)(-1.0) / (alpha * alpha))
        w = (wp.exp(-q * q) - e1) / (type(r)(1.0) - e1)
    return w


@wp.func
def weight_mls_gaussian_dr(r: Any, support: Any, alpha: Any):
    """dw/dr of :func:`weight_mls_gaussian`:
    :math:`-2 r/(\\alpha R)^2\\, e^{-(q/\\alpha)^2} / (1 - e^{-1/\\alpha^2})`."""
    dw = type(r)(0.0)
    if r < support:
        a = alpha * support
        q = r / a
        e1 = wp.exp(type(r)(-1.0) / (alpha * alpha))
        dw = type(r)(-2.0) * r / (a * a) * wp.exp(-q * q) / (type(r)(1.0) - e1)
    return dw


@wp.func
def weight_regularized(r: Any, support: Any, eps: Any):
    """Regularised weight of Most & Bucher (2005), :math:`A = (r/R)^2 + \\epsilon`:

    :math:`w^* = (A^{-2} - (1+\\epsilon)^{-2}) / (\\epsilon^{-2} - (1+\\epsilon)^{-2})`,
    w*(0) = 1, w*(R) = 0. As eps -> 0 w* grows without bound at r = 0 relative to every r > 0,
    so it is the stencil normalisation, :math:`w^*_j / \\sum_k w^*_k` over the neighbours
    (the point itself included), that tends to the Kronecker delta at the nodes: the MLS shape
    functions become interpolating. Use a small eps such as 1e-5.

    Evaluated as the algebraically equal
    :math:`\\epsilon^2 (1-q^2)(1+q^2+2\\epsilon) / ((1+2\\epsilon) A^2)`, which avoids the
    cancellation of two ~1/eps^2 terms and of A^-2 - (1+eps)^-2 near R (float32 stays accurate).
    """
    q2 = r * r / (support * support)
    one = type(r)(1.0)
    w = type(r)(0.0)
    if q2 < one:
        a = q2 + eps
        two_eps = type(r)(2.0) * eps
        w = eps * eps * (one - q2) * (one + q2 + two_eps) / ((one + two_eps) * a * a)
    return w


@wp.func
def weight_regularized_dr(r: Any, support: Any, eps: Any):
    """dw*/dr of :func:`weight_regularized`:
    :math:`-4 r \\epsilon^2 (1+\\epsilon)^2 / ((1+2\\epsilon) R^2 A^3)`."""
    q2 = r * r / (support * support)
    one = type(r)(1.0)
    dw = type(r)(0.0)
    if q2 < one:
        a = q2 + eps
        b = one + eps
        dw = type(r)(-4.0) * r * eps * eps * b * b / (
            (one + type(r)(2.0) * eps) * support * support * a * a * a
        )
    return dw


@wp.func
def weight_quartic(r: Any, support: Any):
    """Quartic spline weight of GFDM (Benito et al. 2001), q = r/R:
    :math:`w = 1 - 6q^2 + 8q^3 - 3q^4 = (1-q)^3 (1+3q)`, evaluated in the factored form (no
    cancellation near R). It is the 1D Wendland C2 shape, unnormalised."""
    q = r / support
    one = type(r)(1.0)
    w = type(r)(0.0)
    if q < one:
        t = one - q
        w = t * t * t * (one + type(r)(3.0) * q)
    return w


@wp.func
def weight_quartic_dr(r: Any, support: Any):
    """dw/dr of :func:`weight_quartic`: :math:`-12 q (1-q)^2 / R`."""
    q = r / support
    one = type(r)(1.0)
    dw = type(r)(0.0)
    if q < one:
        t = one - q
        dw = type(r)(-12.0) * q * t * t / support
    return dw


@wp.func
def weight(kind: int, r: Any, support: Any, dim: int, param: Any):
    """W(r) of the function ``kind`` (``KERNEL_*`` / ``WEIGHT_*``). ``param`` is alpha for
    ``WEIGHT_MLS_GAUSSIAN``, eps for ``WEIGHT_REGULARIZED``, ignored otherwise; ``dim`` matters
    only for the (normalised) SPH kernels. An unknown ``kind`` gives 0."""
    w = type(r)(0.0)
    if kind == KERNEL_CUBIC:
        w = cubic_spline(r, support, dim)
    elif kind == KERNEL_WENDLAND:
        w = wendland_c2(r, support, dim)
    elif kind == KERNEL_GAUSSIAN:
        w = gaussian(r, support, dim)
    elif kind == WEIGHT_MLS_GAUSSIAN:
        w = weight_mls_gaussian(r, support, param)
    elif kind == WEIGHT_REGULARIZED:
        w = weight_regularized(r, support, param)
    elif kind == WEIGHT_QUARTIC:
        w = weight_quartic(r, support)
    return w


@wp.func
def weight_dr(kind: int, r: Any, support: Any, dim: int, param: Any):
    """dW/dr of the function ``kind``; arguments as for :func:`weight`."""
    dw = type(r)(0.0)
    if kind == KERNEL_CUBIC:
        dw = cubic_spline_dr(r, support, dim)
    elif kind == KERNEL_WENDLAND:
        dw = wendland_c2_dr(r, support, dim)
    elif kind == KERNEL_GAUSSIAN:
        dw = gaussian_dr(r, support, dim)
    elif kind == WEIGHT_MLS_GAUSSIAN:
        dw = weight_mls_gaussian_dr(r, support, param)
    elif kind == WEIGHT_REGULARIZED:
        dw = weight_regularized_dr(r, support, param)
    elif kind == WEIGHT_QUARTIC:
        dw = weight_quartic_dr(r, support)
    return dw


@wp.func
def grad_w(x_ij: Any, dwdr: Any):
    """Gradient of W(|x|) at x = x_ij: :math:`\\nabla W = W'(r)\\, x_{ij} / r`, 0 at r = 0.

    With PySPH's convention x_ij = x_i - x_j this is :math:`\\nabla_i W_{ij}`.
    """
    r = wp.length(x_ij)
    g = x_ij * type(dwdr)(0.0)
    if r > type(dwdr)(0.0):
        g = x_ij * (dwdr / r)
    return g


@wp.kernel
def evaluate_weights(
    start: int,
    kind: int,
    r: wp.array(dtype=Any),
    support: Any,
    dim: int,
    param: Any,
    out_w: wp.array(dtype=Any),
    out_dwdr: wp.array(dtype=Any),
):
    """``out_w[i] = weight(kind, r[i], ...)`` and ``out_dwdr[i] = weight_dr(...)``; lets tests and
    host code evaluate the device functions on arrays."""
    i = wp.tid() + start
    out_w[i] = weight(kind, r[i], support, dim, param)
    out_dwdr[i] = weight_dr(kind, r[i], support, dim, param)


@wp.kernel
def evaluate_grad(
    start: int,
    kind: int,
    x_ij: wp.array(dtype=Any),
    support: Any,
    dim: int,
    param: Any,
    out: wp.array(dtype=Any),
):
    """``out[i] = grad_w(x_ij[i], weight_dr(kind, |x_ij[i]|, ...))``."""
    i = wp.tid() + start
    d = x_ij[i]
    out[i] = grad_w(d, weight_dr(kind, wp.length(d), support, dim, param))


@wp.kernel
def shepard_average(
    start: int,
    offsets: wp.array(dtype=int),
    indices: wp.array(dtype=int),
    x: wp.array(dtype=Any),
    period: Any,
    support: Any,
    dim: int,
    f: wp.array(dtype=Any),
    out: wp.array(dtype=Any),
):
    """Normalised (Shepard) kernel average ``out_i = sum_j W_ij f_j / sum_j W_ij`` over row i and
    i itself; pairs beyond ``support`` (lists built with a skin) contribute nothing."""
    i = wp.tid() + start
    xi = x[i]
    w0 = cubic_spline(type(support)(0.0), support, dim)
    num = w0 * f[i]
    den = w0
    k = offsets[i]
    k_end = offsets[i + 1]
    while k < k_end:
        j = indices[k]
        d = min_image(x[j] - xi, period)
        w = cubic_spline(wp.length(d), support, dim)
        num += w * f[j]
        den += w
        k += 1
    out[i] = num / den


overload_float(
    evaluate_weights,
    lambda s, v: [int, int, wp.array(dtype=s), s, int, s, wp.array(dtype=s), wp.array(dtype=s)],
)
overload_float(
    evaluate_grad,
    lambda s, v: [int, int, wp.array(dtype=v), s, int, s, wp.array(dtype=v)],
)
overload_float(
    shepard_average,
    lambda s, v: [
        int, wp.array(dtype=int), wp.array(dtype=int), wp.array(dtype=v), v, s, int,
        wp.array(dtype=s), wp.array(dtype=s),
    ],
)
