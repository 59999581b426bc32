"""Particle advection: forward Euler and Adams-Bashforth 2 steps, and built-in velocity fields.

A velocity field is a ``@wp.func`` ``(x: vec3, t: scalar) -> vec3`` written generically
(``typing.Any``) so it serves float32 and float64; 2D fields return z = 0.
"""

from typing import Any

import warp as wp

from .common import overload_float, wrap_periodic
from .flags import FLAG_NONFINITE

SCHEME_EULER = 0
SCHEME_AB2 = 1


@wp.func
def ab_step(v: Any, v_prev: Any, scheme: int, first: int):
    """Increment direction: Euler uses v; AB2 uses 3/2 v_n - 1/2 v_{n-1} after its Euler start."""
    if scheme == 1 and first == 0:
        return type(v[0])(1.5) * v - type(v[0])(0.5) * v_prev
    return v


@wp.func
def store_position(x: wp.array(dtype=Any), i: int, xn: Any, flags: wp.array(dtype=int)):
    """Write the new position; a NaN or infinity raises the flag the host turns into an error."""
    x[i] = xn
    if not (wp.isfinite(xn[0]) and wp.isfinite(xn[1]) and wp.isfinite(xn[2])):
        wp.atomic_or(flags, 0, FLAG_NONFINITE)


@wp.kernel
def advect_by_field(
    start: int,
    x: wp.array(dtype=Any),
    v: wp.array(dtype=Any),
    v_prev: wp.array(dtype=Any),
    dt: Any,
    scheme: int,
    first: int,
    lo: Any,
    period: Any,
    flags: wp.array(dtype=int),
):
    """x += dt * step(v) with a per-particle velocity; stores v as the next step's history."""
    i = wp.tid() + start
    vi = v[i]
    store_position(x, i, wrap_periodic(x[i] + dt * ab_step(vi, v_prev[i], scheme, first), lo, period), flags)
    v_prev[i] = vi


overload_float(
    advect_by_field,
    lambda s, v: [int, wp.array(dtype=v), wp.array(dtype=v), wp.array(dtype=v), s, int, int, v, v,
                  wp.array(dtype=int)],
)


def make_advect_by_function(velocity, dtype):
    """Kernel that advects with the ``@wp.func`` ``velocity(x, t)`` (one kernel per function),
    evaluated at ``t = t0 + clock[0] dt``."""
    vec = wp.vec3d if dtype == wp.float64 else wp.vec3f

    @wp.kernel(module="unique")
    def advect_by_function(
        start: int,
        x: wp.array(dtype=vec),
        v_prev: wp.array(dtype=vec),
        t0: dtype,
        clock: wp.array(dtype=int),
        dt: dtype,
        scheme: int,
        first: int,
        lo: vec,
        period: vec,
        flags: wp.array(dtype=int),
    ):
        # t = t0 + n dt with n the step count on the device: a replayed CUDA graph sees the
        # time advance although its arguments were recorded once.
        i = wp.tid() + start
        vi = velocity(x[i], t0 + dtype(clock[0]) * dt)
        store_position(x, i, wrap_periodic(x[i] + dt * ab_step(vi, v_prev[i], scheme, first), lo, period), flags)
        v_prev[i] = vi

    return advect_by_function


def single_vortex(period: float):
    """Rider & Kothe (1998) time-reversed single vortex on the unit square:
    u = -sin^2(pi x) sin(2 pi y) cos(pi t / T), v = sin^2(pi y) sin(2 pi x) cos(pi t / T).
    The flow reverses at t = T/2 and returns every particle to its start at t = T."""
    T = float(period)

    @wp.func
    def velocity(x: Any, t: Any):
        pi = type(t)(wp.pi)
        two = type(t)(2.0)
        c = wp.cos(pi * t / type(t)(T))
        sx = wp.sin(pi * x[0])
        sy = wp.sin(pi * x[1])
        u = -sx * sx * wp.sin(two * pi * x[1]) * c
        v = sy * sy * wp.sin(two * pi * x[0]) * c
        return type(x)(u, v, type(t)(0.0))

    return velocity


def deformation_3d(period: float):
    """LeVeque (1996) time-reversed 3D deformation field on the unit cube:
    u = 2 sin^2(pi x) sin(2 pi y) sin(2 pi z) g, v = -sin(2 pi x) sin^2(pi y) sin(2 pi z) g,
    w = -sin(2 pi x) sin(2 pi y) sin^2(pi z) g, g = cos(pi t / T); returns to the start at t = T."""
    T = float(period)

    @wp.func
    def velocity(x: Any, t: Any):
        pi = type(t)(wp.pi)
        two = type(t)(2.0)
        g = wp.cos(pi * t / type(t)(T))
        sx = wp.sin(pi * x[0])
        sy = wp.sin(pi * x[1])
        sz = wp.sin(pi * x[2])
        s2x = wp.sin(two * pi * x[0])
        s2y = wp.sin(two * pi * x[1])
        s2z = wp.sin(two * pi * x[2])
        return type(x)(two * sx * sx * s2y * s2z * g, -s2x * sy * sy * s2z * g, -s2x * s2y * sz * sz * g)

    return velocity


def rigid_rotation(omega: float, cx: float, cy: float):
    """Rigid rotation about the z axis through (cx, cy): v = omega e_z x (x - c)."""
    w, a, b = float(omega), float(cx), float(cy)

    @wp.func
    def velocity(x: Any, t: Any):
        om = type(t)(w)
        return type(x)(-om * (x[1] - type(t)(b)), om * (x[0] - type(t)(a)), type(t)(0.0))

    return velocity


def uniform(vx: float, vy: float, vz: float = 0.0):
    """Uniform translation v = (vx, vy, vz)."""
    a, b, c = float(vx), float(vy), float(vz)

    @wp.func
    def velocity(x: Any, t: Any):
        return type(x)(type(t)(a), type(t)(b), type(t)(c))

    return velocity


def make_velocity_eval(velocity, dtype):
    """Kernel writing ``v[i] = velocity(x[i], t)``, ``t = t_base[0] + t_shift`` (a device clock:
    see ``pntwrks_warp.integrators.time_args``)."""
    vec = wp.vec3d if dtype == wp.float64 else wp.vec3f

    @wp.kernel(module="unique")
    def evaluate_velocity(start: int, x: wp.array(dtype=vec), t_base: wp.array(dtype=wp.float64), t_shift: wp.float64,
                          v: wp.array(dtype=vec)):
        i = wp.tid() + start
        v[i] = velocity(x[i], dtype(t_base[0] + t_shift))

    return evaluate_velocity
