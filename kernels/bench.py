"""Kernels used only by the benchmarks: one pass over CSR lists summing a smoothing kernel."""

from typing import Any

import warp as wp

from .common import min_image, overload_float
from .smoothing import cubic_spline


@wp.kernel
def kernel_sum_csr(
    start: int,
    offsets: wp.array(dtype=int),
    indices: wp.array(dtype=int),
    x: wp.array(dtype=Any),
    period: Any,
    support: Any,
    dim: int,
    out: wp.array(dtype=Any),
):
    """``out_i = sum_j W(|x_ij|, R)`` over row i (number density of SPH), the benchmark's query pass."""
    i = wp.tid() + start
    xi = x[i]
    s = type(support)(0.0)
    for k in range(offsets[i], offsets[i + 1]):
        d = min_image(x[indices[k]] - xi, period)
        s += cubic_spline(wp.length(d), support, dim)
    out[i] = s


overload_float(
    kernel_sum_csr,
    lambda s, v: [int, wp.array(dtype=int), wp.array(dtype=int), wp.array(dtype=v), v, s, int, wp.array(dtype=s)],
)
