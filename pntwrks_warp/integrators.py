"""Explicit time integrators: forward Euler and Adams-Bashforth of orders 2-4 behind one interface.

A model supplies ``rhs(t, y, out)``, which writes dy/dt at (t, y) into ``out`` (Warp arrays of one
shape and dtype: scalars or vec3). Adams-Bashforth of order k,
``y_{n+1} = y_n + dt sum_m b_m f_{n-m}``, needs k - 1 earlier right-hand sides; the first k - 1
steps are taken with classical RK4 (local error O(dt^5)), so every order keeps its global order
from the first step. A change of dt restarts the history the same way.
"""

from __future__ import annotations

import numpy as np
import warp as wp

from .errors import InvalidInputError
from .kernels import integrate as KI
from .runtime import launch

__all__ = ["IntegratorAB", "AB_COEFFICIENTS"]

# b_m of y_{n+1} = y_n + dt * sum_m b_m f_{n-m}  (Hairer, Norsett & Wanner, Solving ODEs I, III.1)
AB_COEFFICIENTS = {
    1: (1.0,),
    2: (3.0 / 2.0, -1.0 / 2.0),
    3: (23.0 / 12.0, -16.0 / 12.0, 5.0 / 12.0),
    4: (55.0 / 24.0, -59.0 / 24.0, 37.0 / 24.0, -9.0 / 24.0),
}


class IntegratorAB:
    """Adams-Bashforth of order 1 (forward Euler) to 4 with an RK4 start-up.

    Args:
        rhs: ``rhs(t, y, out)`` writing dy/dt into ``out`` (launches kernels; no host sync needed).
        y0: initial state, a ``wp.array`` (copied).
        order: 1, 2, 3 or 4.
        t0: initial time.
        constrain: optional ``constrain(t, y)`` applied in place to every new state (each step
            and each RK4 stage): boundary values set by conditions rather than integrated.
    Attributes:
        y: current state; t: current time; steps: steps taken; rhs_evaluations: calls of ``rhs``.
    """

    def __init__(self, rhs, y0: wp.array, *, order: int = 2, t0: float = 0.0, constrain=None):
        if order not in AB_COEFFICIENTS:
            raise InvalidInputError(f"Adams-Bashforth order must be 1, 2, 3 or 4, got {order!r}")
        if not isinstance(y0, wp.array) or y0.ndim != 1:
            raise InvalidInputError("y0 must be a one-dimensional wp.array")
        self.rhs, self.order, self.constrain = rhs, order, constrain
        self.y = wp.clone(y0)
        self.t = float(t0)
        self.steps = 0
        self.rhs_evaluations = 0
        self._scalar = y0.dtype if y0.dtype in (wp.float32, wp.float64) else y0.dtype._wp_scalar_type_
        self._history: list[wp.array] = []  # f_n, f_{n-1}, ... (newest first)
        self._dt = None

    def _eval(self, t, y) -> wp.array:
        out = wp.empty_like(y)
        self.rhs(t, y, out)
        self.rhs_evaluations += 1
        return out

    def reset_history(self) -> None:
        """Forget the stored right-hand sides (after the state was changed from outside): the
        next steps start up with RK4 again."""
        self._history = []

    def _stage(self, t, y, fs, cs, dt) -> wp.array:
        out = self._combine(y, fs, cs, dt)
        if self.constrain is not None:
            self.constrain(t, out)
        return out

    def _combine(self, y, fs, cs, dt) -> wp.array:
        fs = list(fs) + [fs[0]] * (4 - len(fs))
        cs = list(cs) + [0.0] * (4 - len(cs))
        out = wp.empty_like(y)
        s = self._scalar
        launch(KI.combine, y.shape[0], [y, *fs, *(s(c) for c in cs), s(dt), out], y.device)
        return out

    def step(self, dt: float) -> None:
        """Advance the state by ``dt``."""
        dt = float(dt)
        if not (np.isfinite(dt) and dt > 0):
            raise InvalidInputError(f"dt must be a finite number > 0, got {dt}")
        if dt != self._dt:
            self._history = []
            self._dt = dt
        if not self._history:
            self._history = [self._eval(self.t, self.y)]
        if len(self._history) < self.order:
            self.y = self._rk4(dt)  # start-up: not enough history for order k yet
        else:
            self.y = self._stage(self.t + dt, self.y, self._history, AB_COEFFICIENTS[self.order], dt)
        self.steps += 1
        self.t += dt
        self._history = [self._eval(self.t, self.y)] + self._history[: self.order - 1]

    def _rk4(self, dt) -> wp.array:
        t, y, k1 = self.t, self.y, self._history[0]
        k2 = self._eval(t + 0.5 * dt, self._stage(t + 0.5 * dt, y, [k1], [0.5], dt))
        k3 = self._eval(t + 0.5 * dt, self._stage(t + 0.5 * dt, y, [k2], [0.5], dt))
        k4 = self._eval(t + dt, self._stage(t + dt, y, [k3], [1.0], dt))
        return self._stage(t + dt, y, [k1, k2, k3, k4], [1 / 6, 1 / 3, 1 / 3, 1 / 6], dt)
