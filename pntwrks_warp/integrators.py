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
from .kernels import expr as KE
from .kernels import integrate as KI
from .runtime import launch

__all__ = ["IntegratorAB", "AB_COEFFICIENTS", "StageTime", "time_args"]


class StageTime(float):
    """A stage time handed to ``rhs`` and ``constrain``: the number, and the same number as device
    data, ``base[0] + shift`` (``base`` the integrator's device clock, advanced by a kernel),
    so kernels that take it from there stay right when the step is replayed as a graph. The two
    agree to the bit: the device computes the same float64 sums as the host."""

    def __new__(cls, value: float, base: wp.array, shift: float):
        obj = float.__new__(cls, value)
        obj.base, obj.shift = base, float(shift)
        return obj


def time_args(t, device):
    """``(base, shift)`` for a kernel: from a :class:`StageTime`, else a new one-value array
    holding ``t`` (not for use inside a recorded step)."""
    if isinstance(t, StageTime):
        return t.base, wp.float64(t.shift)
    return wp.array([float(t)], dtype=wp.float64, device=device), wp.float64(0.0)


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
        # Fixed buffers, nothing allocated per step: the state alternates between two arrays (a
        # step writes the other one, so the previous state stays readable until the next step),
        # the right-hand sides f_n, f_{n-1}, ... live in a ring of ``order`` arrays. The pattern
        # repeats every lcm(2, order) steps, so that many steps can be captured as a CUDA graph.
        self._ys = [wp.clone(y0), wp.clone(y0)]  # before the first step the previous state is y0 (never garbage)
        self._cur = 0
        self._ring = [wp.empty_like(y0) for _ in range(order)]
        self._head = 0  # ring slot of the newest right-hand side
        self._nhist = 0  # how many right-hand sides the ring holds
        self._rk = None  # RK4 start-up buffers (stage, k2, k3, k4), made on first use
        self._t = float(t0)
        self._t_dev = wp.array([self._t], dtype=wp.float64, device=y0.device)  # the same clock on the device
        self.steps_dev = wp.zeros(1, dtype=wp.int32, device=y0.device)  # and the step count (set_steps)
        self.steps = 0
        self.rhs_evaluations = 0
        self._scalar = y0.dtype if y0.dtype in (wp.float32, wp.float64) else y0.dtype._wp_scalar_type_
        self._dt = None

    @property
    def t(self) -> float:
        """The current time."""
        return self._t

    @t.setter
    def t(self, value: float) -> None:
        self._t = float(value)
        self._t_dev.assign(np.array([self._t]))

    def set_steps(self, steps: int) -> None:
        """Set the step count (host and device), e.g. on a restart."""
        self.steps = int(steps)
        self.steps_dev.assign(np.array([self.steps], dtype=np.int32))

    def get_state(self) -> tuple[dict, dict]:
        """Everything the next steps depend on, for an exact restart: ``(arrays, attrs)`` with the
        state, the other state buffer (the previous state), the stored right-hand sides (newest
        first), the host and device clocks, the step count, the step size and the buffer phase."""
        arrays = {"y": self.y.numpy(), "y_other": self._ys[1 - self._cur].numpy()}
        hist = self._history()
        if hist:
            arrays["history"] = np.stack([h.numpy() for h in hist])
        attrs = {"t": self._t, "t_dev": float(self._t_dev.numpy()[0]), "steps": self.steps,
                 "steps_dev": int(self.steps_dev.numpy()[0]), "dt": self._dt, "cur": self._cur, "head": self._head,
                 "nhist": self._nhist, "rhs_evaluations": self.rhs_evaluations, "order": self.order}
        return arrays, attrs

    def set_state(self, arrays: dict, attrs: dict) -> None:
        """Restore what :meth:`get_state` returned: the next step is the one the saved run took."""
        if attrs["order"] != self.order or arrays["y"].shape != tuple(self.y.shape):
            raise InvalidInputError(f"the saved integrator state (order {attrs['order']}, {arrays['y'].shape[0]} "
                                    f"values) does not fit this one (order {self.order}, {self.y.shape[0]} values)")
        self._cur, self._head, self._nhist = int(attrs["cur"]), int(attrs["head"]), int(attrs["nhist"])
        self._ys[self._cur].assign(arrays["y"])
        self._ys[1 - self._cur].assign(arrays["y_other"])
        for m in range(self._nhist):
            self._ring[(self._head - m) % self.order].assign(arrays["history"][m])
        self._t = float(attrs["t"])
        self._t_dev.assign(np.array([attrs["t_dev"]], dtype=np.float64))
        self.steps = int(attrs["steps"])
        self.steps_dev.assign(np.array([attrs["steps_dev"]], dtype=np.int32))
        self._dt = None if attrs["dt"] is None else float(attrs["dt"])
        self.rhs_evaluations = int(attrs["rhs_evaluations"])

    def _at(self, shift: float) -> StageTime:
        """The stage time t + shift (host and device)."""
        return StageTime(self._t + shift, self._t_dev, shift)

    @property
    def y(self) -> wp.array:
        """The current state (one of two arrays that alternate step by step)."""
        return self._ys[self._cur]

    def _history(self) -> list[wp.array]:
        """Stored right-hand sides, newest first."""
        return [self._ring[(self._head - m) % self.order] for m in range(self._nhist)]

    def _eval(self, t, y, out) -> wp.array:
        self.rhs(t, y, out)
        self.rhs_evaluations += 1
        return out

    def _push(self, t, y) -> None:
        """Evaluate f(t, y) into the ring slot after the newest (the oldest once it is full)."""
        self._head = (self._head + 1) % self.order if self._nhist else self._head
        self._eval(t, y, self._ring[self._head])
        self._nhist = min(self._nhist + 1, self.order)

    def reset_history(self) -> None:
        """Forget the stored right-hand sides (after the state was changed from outside): the
        next steps start up with RK4 again."""
        self._nhist = 0

    def _stage(self, t, y, fs, cs, dt, out) -> wp.array:
        self._combine(y, fs, cs, dt, out)
        if self.constrain is not None:
            self.constrain(t, out)
        return out

    def _combine(self, y, fs, cs, dt, out=None) -> wp.array:
        fs = list(fs) + [fs[0]] * (4 - len(fs))
        cs = list(cs) + [0.0] * (4 - len(cs))
        out = wp.empty_like(y) if out is None else out
        s = self._scalar
        launch(KI.combine, y.shape[0], [y, *fs, *(s(c) for c in cs), s(dt), out], y.device)
        return out

    def step(self, dt: float) -> None:
        """Advance the state by ``dt``."""
        dt = float(dt)
        if not (np.isfinite(dt) and dt > 0):
            raise InvalidInputError(f"dt must be a finite number > 0, got {dt}")
        if dt != self._dt:
            self._nhist = 0
            self._dt = dt
        if not self._nhist:
            self._push(self._at(0.0), self.y)
        out = self._ys[1 - self._cur]
        if self._nhist < self.order:
            self._rk4(dt, out)  # start-up: not enough history for order k yet
        else:
            self._stage(self._at(dt), self.y, self._history(), AB_COEFFICIENTS[self.order], dt, out)
        self._cur = 1 - self._cur
        self.steps += 1
        self._t += dt
        wp.launch(KE.advance_time, dim=1, inputs=[self._t_dev, wp.float64(dt), self.steps_dev], device=self._t_dev.device)
        self._push(self._at(0.0), self.y)

    def _rk4(self, dt, out) -> None:
        if self._rk is None:
            self._rk = [wp.empty_like(self.y) for _ in range(4)]
        stage, k2, k3, k4 = self._rk
        half, full, y, k1 = self._at(0.5 * dt), self._at(dt), self.y, self._ring[self._head]
        self._eval(half, self._stage(half, y, [k1], [0.5], dt, stage), k2)
        self._eval(half, self._stage(half, y, [k2], [0.5], dt, stage), k3)
        self._eval(full, self._stage(full, y, [k3], [1.0], dt, stage), k4)
        self._stage(full, y, [k1, k2, k3, k4], [1 / 6, 1 / 3, 1 / 3, 1 / 6], dt, out)
