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

from ..errors import InvalidSceneError
from ..kernels import smoothing as KS
from ..motion import Advection, StepGraph, velocity_function
from ..neighbors import NeighborList
from ..particles import ParticleSet
from ..runtime import launch, scalar

__all__ = ["ModelTracers", "TracerGraph"]

_X0 = "_x0"


class ModelTracers:
    """Tracers moved by ``scene.motion``; outputs ``phase``, ``color``, ``velocity``, ``speed``,
    ``displacement`` (distance from the start position), ``tags``."""

    output_fields = ("phase", "color", "velocity", "speed", "displacement", "tags")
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
            particles.add_field(_X0, wp.clone(particles.x))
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
        """Device-side checks (NaN positions), read at each frame."""
        self.advection.check()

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
