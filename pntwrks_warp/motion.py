"""Moving particles: advection by a velocity field with forward Euler or Adams-Bashforth 2.

The velocity is either a ``@wp.func`` ``(x, t) -> vec3`` (see :mod:`pntwrks_warp.kernels.advect`
for built-in fields) or the name of a per-particle field of the set. After each step the
neighbour list, if given, is rebuilt only when its Verlet skin says so.
"""

from __future__ import annotations

import functools

import numpy as np
import warp as wp

from .errors import InvalidInputError
from .kernels import advect as KA
from .neighbors import NeighborList
from .particles import ParticleSet
from .runtime import check_flags, launch, scalar

__all__ = ["Advection", "SCHEMES", "velocity_function"]

SCHEMES = {"euler": KA.SCHEME_EULER, "ab2": KA.SCHEME_AB2}
_HISTORY = "_velocity_prev"


def velocity_function(motion, domain):
    """The ``@wp.func`` velocity field a scene's ``[motion]`` table names."""
    m = motion
    if m.velocity == "single_vortex":
        return KA.single_vortex(m.period)
    if m.velocity == "deformation_3d":
        return KA.deformation_3d(m.period)
    if m.velocity == "uniform":
        return KA.uniform(*m.value)
    c = m.center or [0.5 * (lo + hi) for lo, hi in zip(domain.lo, domain.hi)]
    return KA.rigid_rotation(m.omega, c[0], c[1])


@functools.lru_cache(maxsize=None)
def _function_kernel(velocity, dtype):
    return KA.make_advect_by_function(velocity, dtype)


@functools.lru_cache(maxsize=None)
def _eval_kernel(velocity, dtype):
    return KA.make_velocity_eval(velocity, dtype)


class Advection:
    """Advance particle positions ``dx/dt = v(x, t)``.

    Forward Euler: ``x_{n+1} = x_n + dt v_n``. Adams-Bashforth 2:
    ``x_{n+1} = x_n + dt (3/2 v_n - 1/2 v_{n-1})``, started with one Euler step; its history is a
    particle field, so it survives particle reordering. The step size must stay constant for
    AB2's weights to hold (a changed dt restarts it with an Euler step).

    Args:
        particles: the set to move.
        velocity: a ``@wp.func`` ``(x: vec3, t: scalar) -> vec3``, or the name of a ``vec3``
            particle field holding each particle's velocity [m/s].
        scheme: ``"euler"`` or ``"ab2"``.
        neighbors: a :class:`NeighborList` of the same set to keep up to date, or None.
        t0: initial time [s].
    """

    def __init__(self, particles: ParticleSet, velocity, *, scheme="ab2", neighbors: NeighborList | None = None,
                 t0: float = 0.0):
        if scheme not in SCHEMES:
            raise InvalidInputError(f"scheme must be one of {sorted(SCHEMES)}, got {scheme!r}")
        if neighbors is not None and neighbors.particles is not particles:
            raise InvalidInputError("the neighbour list belongs to another particle set")
        self.particles = particles
        self.scheme = scheme
        self.neighbors = neighbors
        self.t = float(t0)
        self.steps = 0
        self.rebuilds = 0
        self._last_dt = None
        self._t0, self._n = self.t, None
        if isinstance(velocity, str):
            field = particles.fields.get(velocity)
            if field is None or field.dtype != particles.x.dtype:
                raise InvalidInputError(
                    f"velocity field {velocity!r} must be a vec3 particle field; fields: {sorted(particles.fields)}"
                )
            self._field = velocity
            self._kernel = None
        elif isinstance(velocity, wp.Function):
            self._field = None
            self._velocity = velocity
            self._kernel = _function_kernel(velocity, particles.dtype)
        else:
            raise InvalidInputError(
                f"velocity must be a @wp.func (x, t) -> vec3 or a particle field name, got {type(velocity).__name__}"
            )
        if _HISTORY not in particles.fields:
            particles.add_field(_HISTORY, wp.zeros(particles.n, dtype=particles.x.dtype, device=particles.device))
        # Set on the device when a position turns NaN/inf; read at :meth:`check` and each rebuild test.
        self.flags = wp.zeros(1, dtype=wp.int32, device=particles.device)
        dom = particles.domain
        v3 = particles.x.dtype
        self._lo = v3(*dom.lo3())
        self._period = v3(*dom.period3())

    def velocity(self) -> wp.array:
        """Velocity of every particle at the current time, ``wp.array(vec3, N)`` [m/s]."""
        p = self.particles
        if self._kernel is None:
            return p.fields[self._field]
        v = wp.empty_like(p.x)
        launch(_eval_kernel(self._velocity, p.dtype), p.n, [p.x, scalar(p.dtype, self.t), v], p.device)
        return v

    def resume(self, t: float, dt: float | None, steps: int = 0) -> None:
        """Continue a run at time ``t``: with the history field restored and the same ``dt``,
        AB2 carries on exactly as if never stopped (no Euler restart)."""
        self.t = float(t)
        self._last_dt = dt
        self._t0, self._n = self.t, 0
        self.steps = int(steps)

    def check(self) -> None:
        """Raise :class:`NonFiniteError` if a position turned NaN/inf (one host sync)."""
        check_flags(self.flags, f"advection up to step {self.steps} (t = {self.t:g} s)")

    def step(self, dt: float) -> bool:
        """Advance by ``dt`` [s]; returns True if the neighbour list was rebuilt."""
        dt = float(dt)
        if not (np.isfinite(dt) and dt > 0):
            raise InvalidInputError(f"dt must be a finite number > 0, got {dt}")
        p = self.particles
        first = int(self._last_dt is None or dt != self._last_dt or self.scheme == "euler")
        s = p.dtype
        hist = p.fields[_HISTORY]
        if self._kernel is None:
            launch(KA.advect_by_field, p.n,
                   [p.x, p.fields[self._field], hist, scalar(s, dt), SCHEMES[self.scheme], first,
                    self._lo, self._period, self.flags], p.device)
        else:
            launch(self._kernel, p.n,
                   [p.x, hist, scalar(s, self.t), scalar(s, dt), SCHEMES[self.scheme], first,
                    self._lo, self._period, self.flags], p.device)
        if self._n is None or dt != self._last_dt:
            self._t0, self._n = self.t, 0
        self._last_dt = dt
        self._n += 1
        self.t = self._t0 + self._n * dt  # no drift from summing dt thousands of times
        self.steps += 1
        if self.neighbors is None:
            return False
        self.check()
        rebuilt = self.neighbors.update()
        self.rebuilds += int(rebuilt)
        return rebuilt
