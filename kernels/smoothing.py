"""Smoothing kernels W(r, R) written with the support radius R (W = 0 for r >= R).

Only the cubic spline lives here so far; it is what the tracer scene's colour field and the
neighbour benchmark's query pass sum. Normalisation (integral of W over R^dim equals 1) uses
h = R / 2: sigma = 2/3h, 10/(7 pi h^2), 1/(pi h^3) (Monaghan 1992).
"""

from typing import Any

import warp as wp

from .common import min_image, overload_float


@wp.func
def cubic_spline(r: Any, support: Any, dim: int):
    """Monaghan's M4 cubic spline, normalised in ``dim`` (1, 2, 3) dimensions."""
    one = type(r)(1.0)
    h = support * type(r)(0.5)
    q = r / h
    sigma = type(r)(2.0 / 3.0) / h
    if dim == 2:
        sigma = type(r)(10.0 / (7.0 * wp.pi)) / (h * h)
    elif dim == 3:
        sigma = type(r)(1.0 / wp.pi) / (h * h * h)
    w = type(r)(0.0)
    if q < one:
        w = one - type(r)(1.5) * q * q + type(r)(0.75) * q * q * q
    elif q < type(r)(2.0):
        t = type(r)(2.0) - q
        w = type(r)(0.25) * t * t * t
    return sigma * w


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
    for k in range(offsets[i], offsets[i + 1]):
        j = indices[k]
        d = min_image(x[j] - xi, period)
        w = cubic_spline(wp.length(d), support, dim)
        num += w * f[j]
        den += w
    out[i] = num / den


overload_float(
    shepard_average,
    lambda s, v: [
        int, wp.array(dtype=int), wp.array(dtype=int), wp.array(dtype=v), v, s, int,
        wp.array(dtype=s), wp.array(dtype=s),
    ],
)
