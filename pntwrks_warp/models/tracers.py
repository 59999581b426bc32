"""Passive two-phase tracer particles carried by a prescribed velocity field.

The particles carry a phase id; the optional ``color`` output is the normalised (Shepard)
cubic-spline average of the phase over the neighbours, an interface indicator in [0, 1] that
is the only part of the model needing neighbour lists, so they exist only when it is asked for
and are updated only when a frame is written.
For the time-reversed fields (single vortex, 3D deformation) every particle returns to its start
at t = T; :meth:`ModelTracers.summary` reports how far they land from it.
"""

from __future__ import annotations

import numpy as np
import warp as wp

from ..errors import InvalidSceneError, OutputError, StabilityError
from ..kernels import smoothing as KS
from ..motion import _HISTORY, Advection, StepGraph, velocity_function
from ..neighbors import NeighborList
from ..particles import ParticleSet
from ..runtime import launch, scalar

__all__ = ["ModelTracers", "TracerGraph"]

_X0 = "_x0"


class ModelTracers:
    """Tracers moved by ``scene.motion``; outputs ``phase``, ``color``, ``velocity``, ``speed``,
    ``displacement`` (distance from the start position), ``tags``."""

    output_fields = ("phase", "color", "velocity", "speed", "displacement", "tags")
    units = {"phase": "1", "color": "1", "velocity": "m/s", "speed": "m/s", "displacement": "m", "tags": "1"}
    static_outputs = ("phase", "tags")  # carried by the particles, never changed
    state_fields = ("phase", "_velocity_prev", _X0)

    def __init__(self, scene, particles: ParticleSet):
        self.scene = scene
        self.particles = particles
        scene.check_tables(self.tables_read(), "tracers")
        for name in scene.output.fields:
            if name not in self.output_fields:
                raise InvalidSceneError(
                    f"output.fields: the tracers model has no field {name!r}; it has {', '.join(self.output_fields)}"
                )
        m = scene.motion
        velocity = velocity_function(m, scene.domain)
        h = particles.spacing
        self.neighbors = None
        if "color" in scene.output.fields:
            nb = scene.neighbors
            self.neighbors = NeighborList(
                particles, nb.support * h, skin=nb.skin * h, min_neighbors=nb.min_neighbors, reorder=nb.reorder,
                grid=nb.grid, cell_split=nb.cell_split,
            )
        if _X0 not in particles.fields:
            particles.add_field(_X0, particles.internal_array(wp.clone(particles.x)))
        # The lists serve only the colour output, so they are brought up to date (skin check,
        # rebuild if needed) when a frame asks for it, not after every step.
        self.advection = Advection(particles, velocity, scheme=m.scheme)

    def tables_read(self) -> set:
        """The optional scene tables the model reads (the others are refused when given): the
        velocity field, the phase regions and the neighbour lists (made when the ``color`` output
        is asked for; a scene may keep its ``[neighbors]`` while that output is switched off)."""
        return {"motion", "phases", "neighbors"}

    @property
    def t(self) -> float:
        return self.advection.t

    def max_speed(self) -> float:
        """Largest particle speed now [m/s] (for the CFL time step)."""
        v = self.advection.velocity().numpy()
        return float(np.sqrt((v * v).sum(axis=1)).max()) if len(v) else 0.0

    def dt_limit(self) -> tuple:
        """CFL limit cfl * h / max|v| [s] and what sets it."""
        v, cfl, h = self.max_speed(), self.scene.time.cfl, self.particles.spacing
        if v <= 0:
            return float("inf"), "no motion"
        return cfl * h / v, f"CFL: max|v| = {v:g} m/s, spacing h = {h:g} m, cfl = {cfl:g}"

    def step(self, dt: float) -> None:
        self.advection.step(dt)

    def capture(self, dt: float, *, strict: bool = True) -> "TracerGraph":
        """Steps of ``dt`` replayed as a graph (``time.graph``; nothing here blocks it)."""
        return TracerGraph(self.advection, dt)

    def check(self) -> None:
        """Device-side checks (NaN positions), read at each frame, and the flow's invariant."""
        self.advection.check()
        self._check_paths()

    def set_step(self, dt: float, limit: float, what: str) -> None:
        """The run's dt and its CFL limit (:class:`Simulation` calls this), for the messages."""
        self._step_limit = (float(dt), float(limit), what)

    def _path_error(self):
        """How far each particle is from the set its exact path keeps to (the prescribed flow's
        invariant) [m], and that set in words; None where the flow keeps none we check."""
        m, p = self.scene.motion, self.particles
        x, x0 = p.positions(), p.get(_X0)[:, : p.dim]
        per = np.asarray(p.domain.periodic, dtype=bool)
        if m.velocity == "uniform":  # exact for any dt: x = x0 + v t (minimum image on periodic axes)
            d = x - x0 - np.asarray(m.value[: p.dim]) * self.t
            ext = np.asarray(p.domain.extent3()[: p.dim])
            d[:, per] -= ext[per] * np.round(d[:, per] / ext[per])
            return np.linalg.norm(d, axis=1), "its start moved by the uniform velocity times t"
        if per.any():
            return None
        if m.velocity in ("single_vortex", "deformation_3d"):
            # every factor sin(pi x_a) vanishes on the integer lines: no exact path leaves its unit cell
            c = np.floor(x0)
            return (np.maximum(np.maximum(c - x, x - (c + 1)), 0.0).max(axis=1),
                    "the unit cell it started in (the flow's normal velocity vanishes on every integer line)")
        c = m.center or [0.5 * (lo + hi) for lo, hi in zip(self.scene.domain.lo, self.scene.domain.hi)]
        r, r0 = (np.linalg.norm(a[:, :2] - np.asarray(c[:2]), axis=1) for a in (x, x0))
        err = np.abs(r - r0)
        if p.dim == 3:
            err = np.maximum(err, np.abs(x[:, 2] - x0[:, 2]))
        return err, "its distance from the rotation axis (and its height), constant on every exact path"

    def step_correction(self) -> float:
        """``dt/2 max_i |v_i(x, t) - v_i^prev|`` [m]: what AB2 adds to an Euler step of the next
        step (the velocity there against the one of the last step). It estimates the Euler step's
        error; AB2 is accurate while it is far below the spacing, and when it reaches the spacing a
        single step misplaces particles by as much as their distance to each other."""
        a = self.advection
        if a._last_dt is None or not self.particles.n:
            return 0.0
        d = a.velocity().numpy().astype(np.float64) - self.particles.fields[_HISTORY].numpy().astype(np.float64)
        return 0.5 * a._last_dt * float(np.sqrt((d * d).sum(axis=1)).max())

    def _check_paths(self) -> None:
        """Stop a run whose paths are wrong by a particle spacing or more (StabilityError):
        particles that far off the set their exact paths keep to (the flow's invariant), or a step
        whose AB2 correction (:meth:`step_correction`) is that large."""
        h = self.particles.spacing
        got = self._path_error()
        problem = None
        if got is not None and len(got[0]):
            err, where = got
            worst = float(err.max())
            if worst > h:
                problem = (f"{int((err > h).sum())} of {len(err)} particles are more than one spacing ({h:g} m) off "
                           f"{where}, up to {worst:.3g} m")
        if problem is None:
            c = self.step_correction()
            if c > h:
                problem = (f"a step changes the particles' velocity so much that AB2's correction to the Euler step, "
                           f"dt/2 |v_n - v_(n-1)| = {c:.3g} m, exceeds the spacing {h:g} m: the time step does not "
                           "resolve the paths")
        if problem is None:
            return
        dt, limit, what = getattr(self, "_step_limit", (None, None, ""))
        cause = "a time step too long for the flow's curvature"
        if dt is not None and limit and dt > limit * (1 + 1e-9):
            cause = f"dt = {dt:.4g} s is {dt / limit:.3g}x the CFL limit {limit:.4g} s ({what}), run with time.force_dt"
        raise StabilityError(f"tracers: {problem}, at step {self.advection.steps} (t = {self.t:g} s): their paths "
                             f"are wrong; likely cause: {cause}")

    def output(self, names) -> dict:
        """Requested fields as NumPy arrays in the original particle order."""
        p = self.particles
        out = {}
        v = None
        for name in names:
            if name == "phase":
                out[name] = p.get("phase")
            elif name == "tags":
                out[name] = p.get("tags")
            elif name == "color":
                out[name] = p.to_original(self._color())
            elif name in ("velocity", "speed"):
                if v is None:
                    v = p.to_original(self.advection.velocity())[:, : p.dim]
                out[name] = v if name == "velocity" else np.linalg.norm(v, axis=1)
            elif name == "displacement":
                out[name] = np.linalg.norm(self._displacement(), axis=1)
            elif name in p.fields:  # restart state
                out[name] = p.to_original(p.fields[name])
        return out

    def _displacement(self) -> np.ndarray:
        p = self.particles
        return p.positions() - p.get(_X0)[:, : p.dim]

    def _color(self) -> wp.array:
        p, nl = self.particles, self.neighbors
        nl.update()
        phase = wp.array(p.phase.numpy().astype(np.float64 if p.dtype == wp.float64 else np.float32),
                         dtype=p.dtype, device=p.device)
        out = wp.empty_like(phase)
        launch(KS.shepard_average, p.n,
               [nl.offsets, nl.indices, p.x, nl._period_wp, scalar(p.dtype, nl.radius), p.dim, phase, out],
               p.device)
        return out

    def load_state(self, fields: dict, t: float, dt: float, steps: int) -> None:
        """Restore restart state (original order) written by :meth:`output` of ``state_fields``."""
        p = self.particles
        for name in self.state_fields:
            if name not in fields:
                continue
            values = np.asarray(fields[name])
            if name == "phase":
                p.phase.assign(values[p.perm].astype(np.int32))
                continue
            pad = np.zeros((len(values), 3))
            pad[:, : values.shape[1]] = values
            p.fields[name].assign(pad[p.perm].astype(np.float64 if p.dtype == wp.float64 else np.float32))
        exact = "_velocity_prev" in fields
        self.advection.resume(t, dt if exact else None, steps)

    def restart_state(self) -> tuple[dict, dict]:
        """Everything the next steps and frames depend on, for a bit-exact restart: the particle
        order, positions, the AB2 history, the clock, and the colour lists' build positions
        (internal order; the start positions and the rest of the set come from the run's start)."""
        p, nl = self.particles, self.neighbors
        arrays = {"perm": p.perm_wp.numpy(), "x": p.x.numpy(), _HISTORY: p.fields[_HISTORY].numpy()}
        attrs = {"advection": self.advection.get_state()}
        if nl is not None and nl._x_build is not None:
            arrays["x_build"] = nl._x_build.numpy()
            attrs["neighbor_builds"] = nl.n_builds
        return arrays, attrs

    def load_restart(self, arrays: dict, attrs: dict) -> None:
        """Restore :meth:`restart_state` on a set rebuilt from the run's start: the particles are
        put back in the saved order, the colour lists rebuilt from the positions of their last
        build (in that order a build keeps the order and gives the same rows), then the current
        positions and history are set."""
        p, nl = self.particles, self.neighbors
        saved = np.asarray(arrays["perm"], dtype=np.int64)
        p.restore_order(saved)
        if nl is not None and "x_build" in arrays:
            p.x.assign(arrays["x_build"])
            nl.build()
            if not np.array_equal(p.perm, saved):
                raise OutputError("rebuilding the neighbour lists of the restart changed the particle order")
            nl.n_builds = int(attrs["neighbor_builds"])
        p.x.assign(arrays["x"])
        p.fields[_HISTORY].assign(arrays[_HISTORY])
        self.advection.set_state(attrs["advection"])

    def summary(self) -> dict:
        """Return-to-start error: at t = T of a time-reversed flow every particle is home."""
        d = np.linalg.norm(self._displacement(), axis=1)
        phase = self.particles.get("phase")
        out = {
            "return_error_max": float(d.max()) if d.size else 0.0,
            "return_error_mean": float(d.mean()) if d.size else 0.0,
            "return_error_rms": float(np.sqrt((d * d).mean())) if d.size else 0.0,
            "return_error_max_over_spacing": float(d.max() / self.particles.spacing) if d.size else 0.0,
            "particles": int(d.size),
            "phase_counts": {int(k): int(v) for k, v in zip(*np.unique(phase, return_counts=True))},
        }
        if self.neighbors is not None:
            out["neighbor_builds"] = self.neighbors.n_builds
        return out


class TracerGraph:
    """The tracers' steps replayed from one recorded step (:class:`StepGraph`); the first step
    at a new dt (AB2's Euler start) is taken directly, as :meth:`Advection.capture` requires.
    Same interface as :class:`~pntwrks_warp.models.field.ModelGraph`."""

    blocked = None

    def __init__(self, advection: Advection, dt: float):
        self.advection, self.dt = advection, float(dt)
        self.graph, self.replays = None, 0

    def run(self, steps: int) -> None:
        k, adv = int(steps), self.advection
        while k > 0 and adv._last_dt != self.dt:
            adv.step(self.dt)
            k -= 1
        if k > 0:
            self.graph = self.graph or StepGraph(adv, self.dt)
            self.graph.run(k)
            self.replays += k
