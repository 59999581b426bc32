"""Small device helpers shared by every kernel module."""

from typing import Any

import warp as wp

SCALARS = (wp.float32, wp.float64)
VEC3 = {wp.float32: wp.vec3f, wp.float64: wp.vec3d}


def overload_float(kernel, signature):
    """Declare the float32 and float64 overloads of a generic kernel.

    ``signature(scalar, vec3)`` returns the list of argument types for one precision. Declaring
    both up front keeps a module to one compilation per process.
    """
    for s in SCALARS:
        wp.overload(kernel, signature(s, VEC3[s]))
    return kernel


@wp.func
def min_image(d: Any, period: Any):
    """Minimum-image convention: wrap each component of ``d`` with ``period[a] > 0`` into
    ``[-period/2, period/2]``; axes with period 0 are left alone."""
    out = d
    zero = type(period[0])(0.0)
    if period[0] > zero or period[1] > zero or period[2] > zero:
        for a in range(3):
            if period[a] > zero:
                out[a] = d[a] - period[a] * wp.round(d[a] / period[a])
    return out


@wp.func
def wrap_periodic(x: Any, lo: Any, period: Any):
    """Wrap a position into ``[lo, lo + period)`` on periodic axes (period > 0)."""
    out = x
    for a in range(3):
        if period[a] > type(period[a])(0.0):
            q = x[a] - lo[a]
            out[a] = lo[a] + q - period[a] * wp.floor(q / period[a])
    return out
