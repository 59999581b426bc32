"""Incompressible Navier-Stokes on particles that move with the fluid (model ``lagrangian_ns``):
the projection of :mod:`pntwrks_warp.models.navier_stokes` in the Lagrangian frame, with GFDM
operators rebuilt where the particles are (the meshfree-Lagrangian ISPH of Cummins & Rudman 1999,
J. Comput. Phys. 152:584, and Lind et al. 2012, J. Comput. Phys. 231:1499, on GFDM stencils
rather than SPH sums).

Along a particle path ``dU/dt = -grad p + nu lap U + f`` with ``div U = 0``: the convective
term is the motion itself, so there is no advection term and no upwinding. One step of dt, in
Cummins & Rudman's order (predicted positions first):

1. the particles move to ``x* = x^n + dt U^n``; the neighbour lists are kept with the skin
   (``neighbors.skin``, rebuilt after skin/2 moves), every stencil whose point or a neighbour
   moved is rebuilt (:meth:`Operator.update`) and the pressure matrix is assembled there;
2. ``U* = U^n + dt sum_m b_m (nu lap U + f)^{n-m}`` (Adams-Bashforth on the particle values,
   material derivatives, ``time.order``), ``- dt grad p^n`` in the incremental form;
3. the pressure Poisson system on x*, solved warm-started from the last phi; ``U^{n+1} = U* -
   dt grad phi`` is divergence-free on the stencils of x*;
4. the corrector ``x^{n+1} = x* + dt/2 (U^{n+1} - U^n)`` (trapezoidal in all), plus the Fickian
   shift ``d = -A h V dt grad C`` (``physics.shift`` = A, V the velocity scale, ``grad C = sum_j
   V_j grad W_ij``; Lind et al. 2012) with the velocity and pressure carried to the shifted
   position by ``f += d . grad f`` (gradients on the stencils of ``x^n``). V, not the local
   speed as in Skillen et al. 2013's form: the particles cluster fastest at stagnation points,
   where the local speed is 0 (measured on the Taylor-Green saddles: stencils degenerate by
   t = 0.15 with the local speed); the stencils stay those of x* (O(dt^2) away) until the next
   predictor.

Projecting on the points where the velocity will be matters: projected on x^n and moved after
(the order tried first), U^{n+1} is divergence-free where the particles were, the pressure lags
the motion by a step, and the first step loses the pressure gradient altogether (measured: an
O(dt) velocity error in one step, 3.6 % at h = 1/16, and first-order convergence).

Points tagged ``interior`` move; boundary points (walls, with their ``[[boundary]]`` conditions
as in ``navier_stokes``) stay where they are. Without shifting a Lagrangian lattice lines up
along the stagnation lines of a vortex flow and the stencils degenerate; with A = 1-10 the
points stay quasi-uniform.

The particles are never reordered (the state and its Adams-Bashforth history are kept in the
order of the start), and their volumes stay ``h^dim`` (incompressible).

Time step: as ``navier_stokes`` (viscous rate from the Laplacian's spectral radius measured at the
start, CFL from the velocity scale: here it bounds how far a particle moves in a step, 
``time.cfl`` of the spacing, which keeps the skin test and the Taylor corrections small).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import warp as wp

from ..config import spec
from ..errors import InvalidSceneError, OutputError, StabilityError, TooFewNeighborsError
from ..kernels import navier_stokes as KN
from ..kernels import stencil as KS
from ..runtime import launch
from .navier_stokes import _INTERIOR, ModelNavierStokes, NavierStokesParams

__all__ = ["LagrangianNSParams", "ModelLagrangianNS"]


@dataclass
class LagrangianNSParams(NavierStokesParams):
    upwind: float = spec(0.0, min=0.0, max=0.0, doc="must be 0: on moving particles there is no advection term to "
                         "stabilise")
    shift: float = spec(4.0, min=0.0, max=20.0, doc="A of the Fickian particle shift d = -A h V dt grad C (Lind et "
                        "al. 2012; V the velocity scale), at most 0.2 h a step; 0: off [-]")


class ModelLagrangianNS(ModelNavierStokes):
    """Pressure-correction Navier-Stokes on moving particles (module docstring). State and
    outputs as :class:`ModelNavierStokes`; the positions change every step."""

    name = "lagrangian_ns"
    Params = LagrangianNSParams
    static_outputs = ("tags",)
    moves_points = True
    restart_attrs = (*ModelNavierStokes.restart_attrs, "rebuilds", "stencils_rebuilt")

    def __init__(self, scene, particles):
        self.rebuilds = self.stencils_rebuilt = 0
        super().__init__(scene, particles)
        p = self.particles
        self._moving = wp.array((self._kind_np == _INTERIOR).astype(np.int32), dtype=wp.int32, device=p.device)
        v3 = p.x.dtype
        self._gp = wp.zeros(self.n, dtype=v3, device=p.device)
        self._shift = wp.zeros(self.n, dtype=v3, device=p.device)
        self._zero_g = wp.zeros(self.n, dtype=v3, device=p.device)
        self._lo = v3(*p.domain.lo3())
        self._period = v3(*p.domain.period3())

    def check_params(self):
        super().check_params()
        if self.particles.dim not in (2, 3):
            raise InvalidSceneError("lagrangian_ns needs scene.dim = 2 or 3")

    def rhs(self, t, u, du):
        """``nu lap U + f`` (the momentum kernel with zero gradients and no upwinding: its advection
        and upwind terms vanish, what is left is the viscous term and the force)."""
        p, op, prm = self.particles, self.op, self.params
        zero = self._zero_g
        alpha = self.upwind_alphas()
        launch(KN.momentum_rhs, self.n, [*op.rows(), op.columns[KS.GRAD_X], op.columns[KS.LAPLACIAN], p.dim, p.x,
                                         p.x.dtype(*p.domain.period3()), *self._components(u), zero, zero, zero,
                                         self._scalar(prm.nu), *alpha, self._force, *self._components(du)], p.device)
        du["pressure"].zero_()

    def _move(self, c0: float, c1: float, y, shift: bool) -> None:
        """``x += c0 U^n + c1 U(y)`` on the moving points, with the shift and its Taylor
        corrections of ``y``'s velocity and pressure when ``shift``."""
        p, prm, n, dev = self.particles, self.params, self.n, self.particles.device
        views = self.views(y)
        U, U0 = self._components(views), self._components(self.views(self._y_prev))
        grads, gp = [self._zero_g] * 3, self._zero_g
        if shift:
            for c, g in zip(self.vel, self._g):
                self.gradient(views[c], g)
            self.gradient(views["pressure"], self._gp)
            grads, gp = self._gradients(), self._gp
            nl = self.neighbors
            launch(KN.shift_displacement, n, [nl.offsets, nl.indices, p.x, self._period, p.volume, self._moving,
                                              p.dim, self._scalar(nl.radius),
                                              self._scalar(prm.shift * self.h * self._vscale * self._dt_shift),
                                              self._scalar(0.2 * self.h), self._shift], dev)
        else:
            self._shift.zero_()
        launch(KN.lagrangian_move, n, [self._moving, p.dim, p.x, self._lo, self._period, self._scalar(c0),
                                       self._scalar(c1), *U0, *U, views["pressure"], *grads, gp, self._shift], dev)

    def _before_step(self, dt: float) -> None:
        """The predictor ``x* = x^n + dt U^n``, and lists, stencils and matrix there."""
        self._dt_shift = dt
        self._move(dt, 0.0, self._y_prev, False)
        self._moved()

    def _after_projection(self, dt: float, y) -> None:
        """The corrector ``x^{n+1} = x* + dt/2 (U^{n+1} - U^n)`` and the shift (the stencils stay
        those of x*: the next predictor moves the points again)."""
        self._move(-0.5 * dt, 0.5 * dt, y, self.params.shift > 0)

    def _moved(self) -> None:
        """Lists, stencils and the pressure matrix for the current positions."""
        self.rebuilds += int(self.neighbors.update())
        try:
            self.op.update()
        except TooFewNeighborsError as e:
            s = float(self.speed().max())
            why = (f"the velocity blew up (max |U| = {s:.4g} m/s, velocity scale {self._vscale:.4g})"
                   if not s <= 2 * self._vscale else "the particles clustered")
            raise StabilityError(f"lagrangian_ns: at step {self.steps + 1} (t = {self.t:.6g} s) {why}: the stencils of "
                                 f"{len(e.particles)} moving particles degenerated ({e}); raise physics.shift (now "
                                 f"{self.params.shift:g}) or neighbors.support, or lower time.dt") from None
        self.stencils_rebuilt += self.op.rows_rebuilt
        phi = self._phi
        self._assemble_pressure()
        self._phi = phi  # the warm start

    # ------------------------------------------------------------------ outputs
    def diagnostics(self):
        d = super().diagnostics()
        if hasattr(self, "_moving"):
            d["neighbor_builds"] = self.neighbors.n_builds
        return d

    def summary(self):
        out = super().summary()
        out["neighbor_builds"] = self.neighbors.n_builds
        out["stencils_rebuilt"] = self.stencils_rebuilt
        return out

    # ------------------------------------------------------------------ restart
    def restart_state(self):
        arrays, attrs = super().restart_state()
        nl = self.neighbors
        nnz = int(nl.offsets.numpy()[-1])
        arrays.update({"x": self.particles.x.numpy().copy(), "x_build": nl._x_build.numpy().copy(),
                       "offsets": nl.offsets.numpy().copy(), "indices": nl.indices.numpy()[:nnz].copy()})
        attrs["neighbor_builds"] = nl.n_builds
        return arrays, attrs

    def load_restart(self, arrays, attrs):
        """The saved positions and lists (rows as saved: float sums in another order would differ
        in the last bits), the stencils and matrix rebuilt on them, then the state."""
        p, nl = self.particles, self.neighbors
        if "x" not in arrays:
            raise OutputError("the restart state lacks the particle positions of a lagrangian_ns run")
        p.x.assign(arrays["x_build"])
        nl.build()
        nl.n_builds = int(attrs["neighbor_builds"])
        offsets = np.asarray(arrays["offsets"], dtype=np.int32)
        nl.offsets = wp.array(offsets, dtype=wp.int32, device=p.device)
        nl.indices = wp.array(np.asarray(arrays["indices"], dtype=np.int32), dtype=wp.int32, device=p.device)
        nl.counts = wp.array(np.diff(offsets).astype(np.int32), dtype=wp.int32, device=p.device)
        p.x.assign(arrays["x"])
        self.op.build()
        self._assemble_pressure()
        super().load_restart(arrays, attrs)

    def load_state(self, fields, t, dt, steps):
        raise OutputError("the lagrangian_ns model restarts only from frames that keep the restart state (the newest "
                          "frames of a run with output.restart_data = true)")
