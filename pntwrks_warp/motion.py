"""Moving particles: advection by a velocity field with forward Euler or Adams-Bashforth 2.

The velocity is either a ``@wp.func`` ``(x, t) -> vec3`` (see :mod:`pntwrks_warp.kernels.advect`
for built-in fields) or the name of a per-particle field of the set. After each step the
neighbour list, if given, is rebuilt only when its Verlet skin says so.

``step(dt, sync=False)`` does a step with no host read (the NaN flag and the skin test stay on
the device until :meth:`Advection.check`), and :meth:`Advection.capture` records such a step as a
CUDA graph (a conditional node holds the rebuild) that :class:`StepGraph` replays.
"""

from __future__ import annotations

import functools
import warnings

import numpy as np
import warp as wp

from .errors import InvalidInputError, NonFiniteError
from .integrators import time_args
from .kernels import advect as KA
from .kernels import neighbors as KN
from .neighbors import NeighborList
from .particles import ParticleSet
from .runtime import check_flags, launch, scalar

__all__ = ["Advection", "SCHEMES", "StepGraph", "velocity_function", "velocity_uses_time"]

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


def velocity_uses_time(motion) -> bool:
    """Whether the ``[motion]`` field depends on t (the time-reversed test flows do)."""
    return motion.velocity in ("single_vortex", "deformation_3d")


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
            particles.add_field(_HISTORY, particles.internal_array(
                wp.zeros(particles.n, dtype=particles.x.dtype, device=particles.device)))
        # Set on the device when a position turns NaN/inf; read at :meth:`check` and each rebuild test.
        self.flags = wp.zeros(1, dtype=wp.int32, device=particles.device)
        self._clock = wp.zeros(1, dtype=wp.int32, device=particles.device)  # steps since _t0, on the device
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
        launch(_eval_kernel(self._velocity, p.dtype), p.n, [p.x, *time_args(self.t, p.device), v], p.device)
        return v

    def resume(self, t: float, dt: float | None, steps: int = 0) -> None:
        """Continue a run at time ``t``: with the history field restored and the same ``dt``,
        AB2 carries on exactly as if never stopped (no Euler restart)."""
        self.t = float(t)
        self._last_dt = dt
        self._t0, self._n = self.t, 0
        self._clock.zero_()
        self.steps = int(steps)

    def get_state(self) -> dict:
        """The clock and counters an exact restart needs (the history is a particle field)."""
        return {"t": self.t, "t0": self._t0, "n": self._n, "last_dt": self._last_dt, "steps": self.steps,
                "rebuilds": self.rebuilds, "clock": int(self._clock.numpy()[0])}

    def set_state(self, s: dict) -> None:
        """Restore :meth:`get_state`: the next step is the one the saved run took."""
        self.t, self._t0, self._n = float(s["t"]), float(s["t0"]), None if s["n"] is None else int(s["n"])
        self._last_dt = None if s["last_dt"] is None else float(s["last_dt"])
        self.steps, self.rebuilds = int(s["steps"]), int(s["rebuilds"])
        self._clock.assign(np.array([s["clock"]], dtype=np.int32))
        self.flags.zero_()

    def set_clock(self, t0: float, n: int | None) -> None:
        """Carry on a time count ``t = t0 + n dt`` (host and device) from another run, e.g. the
        same particles split over ranks; ``n = None`` restarts the count at the next step."""
        self._t0, self._n = float(t0), n
        self._clock.assign(np.array([0 if n is None else int(n)], dtype=np.int32))

    def check(self) -> None:
        """Raise :class:`NonFiniteError` if a position turned NaN/inf (one host sync); after
        sync-free steps also the neighbour list's check, which counts their rebuilds."""
        check_flags(self.flags, f"advection up to step {self.steps} (t = {self.t:g} s)")
        if self.neighbors is not None:
            self.rebuilds += self.neighbors.check()

    def step(self, dt: float, sync: bool = True) -> bool | None:
        """Advance by ``dt`` [s]; returns True if the neighbour list was rebuilt.

        ``sync=False``: no host read in the step (NaN and list overflow are found at
        :meth:`check`, which also counts the rebuilds); returns None.
        """
        dt = float(dt)
        if not (np.isfinite(dt) and dt > 0):
            raise InvalidInputError(f"dt must be a finite number > 0, got {dt}")
        if self._n is None or dt != self._last_dt:
            self._t0, self._n = self.t, 0
            self._clock.zero_()
        first = int(self._last_dt is None or dt != self._last_dt or self.scheme == "euler")
        self._launch(dt, first, sync)
        self._advance(dt, 1)
        if self.neighbors is None:
            return False
        if not sync:
            return None
        nl = self.neighbors
        if nl.skin == 0 or nl.sync_free:
            self.check()  # before a rebuild from these positions; also counts sync-free rebuilds
        try:
            # with a skin, the skin test's host read is the step's only one: a NaN position
            # reads as an infinite move there
            rebuilt = nl.update()
        except NonFiniteError:
            self.check()  # the advection's flag names the step and time
            raise
        self.rebuilds += int(rebuilt)
        return rebuilt

    def _launch(self, dt: float, first: int, sync: bool) -> None:
        """The device work of one step (what a graph records)."""
        p = self.particles
        s = p.dtype
        hist = p.fields[_HISTORY]
        if self._kernel is None:
            launch(KA.advect_by_field, p.n,
                   [p.x, p.fields[self._field], hist, scalar(s, dt), SCHEMES[self.scheme], first,
                    self._lo, self._period, self.flags], p.device)
        else:
            launch(self._kernel, p.n,
                   [p.x, hist, scalar(s, self._t0), self._clock, scalar(s, dt), SCHEMES[self.scheme], first,
                    self._lo, self._period, self.flags], p.device)
        wp.launch(KN.tick, dim=1, inputs=[self._clock], device=p.device)
        if self.neighbors is not None and not sync:
            self.neighbors.update(sync=False)

    def _advance(self, dt: float, k: int) -> None:
        self._last_dt = dt
        self._n += k
        self.t = self._t0 + self._n * dt  # no drift from summing dt thousands of times
        self.steps += k

    def capture(self, dt: float) -> "StepGraph":
        """Record one sync-free step of size ``dt`` for replay (see :class:`StepGraph`).

        Takes one ordinary sync-free step first when ``dt`` is new (AB2's Euler start, buffer
        sizing, kernel loading must not be recorded). A host rebuild of the list afterwards (a
        changed particle count, an explicit ``build``) invalidates the graph.
        """
        dt = float(dt)
        if self._last_dt != dt or (self.neighbors is not None and not self.neighbors.sync_free):
            self.step(dt, sync=False)
        return StepGraph(self, dt)


class StepGraph:
    """Sync-free advection steps of one ``dt``, replayed as a CUDA graph (on the CPU, or where
    capture fails, the same launches run one by one: one code path, identical results).

    Attributes:
        graph: the ``wp.Graph``, or None where the launches run directly.
        error: why capture failed (str), or None.
        records: how many times the step was recorded (again after the arrays moved).
    """

    def __init__(self, advection: Advection, dt: float):
        self.advection = advection
        self.dt = float(dt)
        self.graph = None
        self.error = None
        self.records = 0  # recordings made (one, plus one after each reorder outside the steps)
        self._record()

    def _arrays(self) -> tuple:
        """The addresses of the arrays a recorded step reads and writes."""
        adv, p = self.advection, self.advection.particles
        nl = adv.neighbors
        lists = () if nl is None else (nl.offsets.ptr, nl.indices.ptr)
        return (p.x.ptr, *(a.ptr for a in p.fields.values()), *lists)

    def _record(self) -> None:
        # A reorder outside the step (another list's host build, e.g. the tracers' colour at a
        # frame) puts the positions and fields in new arrays; a record of the old ones would go on
        # moving them (measured on an H100: vortex tracers 0.23 m off their exact paths, direct
        # launches 3.7e-4 m), so run() records again when the addresses differ.
        self.graph, self._key = None, self._arrays()
        self.records += 1
        dev = self.advection.particles.device
        advection = self.advection
        if dev.is_cuda:
            try:
                with wp.ScopedCapture(device=dev) as cap:
                    advection._launch(self.dt, 0, sync=False)
                self.graph = cap.graph
            except Exception as e:  # e.g. a driver without conditional graph nodes (CUDA < 12.4)
                self.error = f"{type(e).__name__}: {e}"

    def run(self, steps: int = 1) -> None:
        """Advance ``steps`` steps; call ``advection.check()`` at output frames."""
        adv = self.advection
        if adv._last_dt != self.dt:
            raise InvalidInputError(f"this graph steps dt = {self.dt:g}; the advection last stepped {adv._last_dt}")
        steps, nl = int(steps), adv.neighbors
        if steps and nl is not None and not nl.sync_free:
            # a host build since the record dropped the rebuild buffers a record needs: one direct
            # sync-free step reserves them again (the new list arrays then call for a new record)
            adv._launch(self.dt, 0, sync=False)
            adv._advance(self.dt, 1)
            steps -= 1
        if self._arrays() != self._key:
            self._record()
        for _ in range(steps):
            if self.graph is not None:
                self._replay()
            else:
                adv._launch(self.dt, 0, sync=False)
        adv._advance(self.dt, steps)

    def _replay(self) -> None:
        """One replay; the first one instantiates the graph, and if CUDA refuses (Warp 1.19 on an
        H200 refused one holding a hash-grid build in a conditional body) the step runs its
        launches directly from then on, with ``error`` saying why."""
        try:
            wp.capture_launch(self.graph)
        except RuntimeError as e:
            if self.graph.graph_exec is not None or "Graph creation error" not in str(e):
                raise
            self.graph, self.error = None, f"{type(e).__name__}: {e}"
            warnings.warn(f"the recorded step could not be instantiated ({e}); running its launches directly",
                          RuntimeWarning, stacklevel=3)
            self.advection._launch(self.dt, 0, sync=False)
