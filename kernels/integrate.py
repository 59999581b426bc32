"""Time-integrator stages: linear combinations of state and right-hand-side arrays.

``combine`` computes out = y + dt * (c0 f0 + c1 f1 + c2 f2 + c3 f3) for the Adams-Bashforth
updates and the Runge-Kutta start-up stages; unused terms get c = 0 (and may alias f0).
"""

from typing import Any

import warp as wp


@wp.kernel
def combine(
    start: int,
    y: wp.array(dtype=Any),
    f0: wp.array(dtype=Any),
    f1: wp.array(dtype=Any),
    f2: wp.array(dtype=Any),
    f3: wp.array(dtype=Any),
    c0: Any,
    c1: Any,
    c2: Any,
    c3: Any,
    dt: Any,
    out: wp.array(dtype=Any),
):
    i = wp.tid() + start
    out[i] = y[i] + dt * (c0 * f0[i] + c1 * f1[i] + c2 * f2[i] + c3 * f3[i])


for _s, _v in ((wp.float32, wp.vec3f), (wp.float64, wp.vec3d)):
    for _t in (_s, _v):
        wp.overload(combine, [int] + [wp.array(dtype=_t)] * 5 + [_s] * 5 + [wp.array(dtype=_t)])
