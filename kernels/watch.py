"""Kernels of the growth watch of a field model stepping beyond its stability limit.

A step beyond the limit of an explicit scheme lets its fastest modes grow by an amplification
factor G with |G| > 1 per step; past the real-axis limit G < -1, and beyond the limit of the
advection terms the unstable modes turn by more than a right angle per step. Either way the
step-to-step change d_n = y_{n+1} - y_n then points against the previous one and grows:
``d_n . d_{n-1} < 0`` and ``|d_n| > |d_{n-1}|``. A resolved solution does neither: its change
varies smoothly from step to step (``d_n . d_{n-1} ~ |d_n|^2``; over the built-in scenes at their
own dt the cosine stayed above 0.98, 0.43 with a reinitialisation every 5 steps), so a change
reversing and growing step after step is the scheme's instability, measured, not a threshold
on the values.
"""

from typing import Any

import warp as wp

from .common import overload_float


@wp.kernel
def increment_terms(start: int, y: wp.array(dtype=Any), y_prev: wp.array(dtype=Any), free: wp.array(dtype=Any),
                    d_prev: wp.array(dtype=Any), dot: wp.array(dtype=wp.float64), nn: wp.array(dtype=wp.float64)):
    """``dot[i] = d_i d_prev_i``, ``nn[i] = d_i^2`` with ``d = free (y - y_prev)`` (``free`` = 0 on
    rows a boundary condition sets: imposed values, not the scheme's dynamics); then ``d_prev = d``."""
    i = wp.tid() + start
    d = free[i] * (y[i] - y_prev[i])
    dot[i] = wp.float64(d) * wp.float64(d_prev[i])
    nn[i] = wp.float64(d) * wp.float64(d)
    d_prev[i] = d


@wp.kernel
def growth_streak(sums: wp.array(dtype=wp.float64), state: wp.array(dtype=wp.float64), streak: wp.array(dtype=int),
                  clock: wp.array(dtype=int), need: int, first_bad: wp.array(dtype=int)):
    """One thread: count the consecutive steps whose change reversed and grew (``sums`` = this
    step's ``d.d_prev`` and ``|d|^2``; ``state[0]`` the previous ``|d|^2``, ``state[1]`` the largest
    growth factor of the streak); at ``need`` in a row, ``first_bad[0]`` = the step (once)."""
    dot = sums[0]
    nn = sums[1]
    prev = state[0]
    if prev > wp.float64(0.0) and dot < wp.float64(0.0) and nn > prev:
        streak[0] = streak[0] + 1
        state[1] = wp.max(state[1], wp.sqrt(nn / prev))
    else:
        streak[0] = 0
        state[1] = wp.float64(0.0)
    state[0] = nn
    if streak[0] >= need and first_bad[0] == 2147483647:
        first_bad[0] = clock[0]
    sums[0] = wp.float64(0.0)
    sums[1] = wp.float64(0.0)


overload_float(increment_terms, lambda s, v: [int, wp.array(dtype=s), wp.array(dtype=s), wp.array(dtype=s),
                                              wp.array(dtype=s), wp.array(dtype=wp.float64), wp.array(dtype=wp.float64)])
