"""Weakly-compressible SPH fluid-fluid interaction: the rates d rho/dt and dv/dt of a particle set.

Formulas and variants are in :mod:`pntwrks_warp.kernels.wcsph`. This class owns the output
buffers and launches one variant, so a Navier-Stokes model can reuse it; it keeps no host sync
in :meth:`WCSPHInteraction.compute`, so a step that calls it can be captured in a CUDA graph
(the grid variants' ``HashGrid.build`` is graph-safe as well).
"""

from __future__ import annotations

import math

import numpy as np
import warp as wp

from .errors import InvalidInputError
from .kernels import wcsph as K
from .neighbors import NeighborList
from .particles import ParticleSet
from .runtime import launch, scalar

__all__ = ["VARIANTS", "WCSPHInteraction"]

VARIANTS = ("csr_fused", "csr_split", "csr_packed", "grid_fused", "grid_split")
_MAX_CELLS = 1 << 26


class WCSPHInteraction:
    """WCSPH continuity and momentum right-hand sides with a Tait equation of state.

    Args:
        particles: the fluid; masses are ``particles.mass`` [kg].
        radius: support radius R [m] of the smoothing kernel.
        neighbors: a :class:`NeighborList` of the same set with radius >= R (the ``csr_*``
            variants read its lists; rows from a skin are filtered by R in the kernel).
        variant: ``"csr_fused"``, ``"csr_split"`` (continuity and momentum in two passes),
            ``"csr_packed"`` (fused, over (x, m) and (v, rho) packed into vec4 records by one
            extra launch), ``"grid_fused"``, ``"grid_split"`` (on-the-fly hash-grid queries, no
            stored lists; non-periodic domains only).
        eos: ``"stored"`` (a pressure launch, p_j gathered) or ``"inline"`` (p_j from rho_j).
        kernel: ``"cubic_spline"`` or ``"wendland_c2"``.
        rho0: reference density [kg/m^3]; c0: numerical sound speed [m/s] (B = c0^2 rho0 / 7).
        alpha: artificial-viscosity coefficient [-]; h: its length scale [m] (default R/2).
        gravity: body acceleration [m/s^2], ``dim`` components.
        fast_math: compile with CUDA fast math (approximate division and sqrt; CPU unaffected).

    Attributes:
        drho: ``wp.array(dtype, N)`` [kg/(m^3 s)]; dv: ``wp.array(vec3, N)`` [m/s^2];
        p: ``wp.array(dtype, N)`` [Pa], written with ``eos="stored"`` (or by :meth:`pressure`);
        all in the particles' internal order at the time of the call.
        launches: kernel launches per :meth:`compute` (grid build not counted).
    """

    def __init__(self, particles: ParticleSet, radius: float, *, neighbors: NeighborList | None = None,
                 variant: str = "csr_fused", eos: str = "stored", kernel: str = "cubic_spline",
                 rho0: float = 1000.0, c0: float = 10.0, alpha: float = 0.01, h: float | None = None,
                 gravity=None, fast_math: bool = False):
        if not isinstance(particles, ParticleSet):
            raise InvalidInputError(f"particles must be a ParticleSet, got {type(particles).__name__}")
        if variant not in VARIANTS:
            raise InvalidInputError(f"variant must be one of {', '.join(VARIANTS)}, got {variant!r}")
        if eos not in K.EOS_MODES:
            raise InvalidInputError(f"eos must be one of {', '.join(K.EOS_MODES)}, got {eos!r}")
        if kernel not in K.KERNEL_DR:
            raise InvalidInputError(f"kernel must be one of {', '.join(K.KERNEL_DR)}, got {kernel!r}")
        radius = float(radius)
        h = 0.5 * radius if h is None else float(h)
        for name, val in (("radius", radius), ("rho0", rho0), ("c0", c0), ("h", h)):
            if not (math.isfinite(val) and val > 0):
                raise InvalidInputError(f"{name} must be a finite number > 0, got {val}")
        if not (math.isfinite(alpha) and alpha >= 0):
            raise InvalidInputError(f"alpha must be a finite number >= 0, got {alpha}")
        if variant.startswith("csr"):
            if neighbors is None or neighbors.particles is not particles:
                raise InvalidInputError(f"variant {variant!r} needs the NeighborList of this particle set")
            if neighbors.list_radius < radius * (1.0 - 1e-9):
                raise InvalidInputError(f"neighbour lists hold pairs within {neighbors.list_radius:g}, "
                                        f"less than the support radius {radius:g}")
        elif any(particles.domain.periodic):
            raise InvalidInputError(f"variant {variant!r} does not handle periodic axes: use a csr_* variant")
        g = np.zeros(3)
        if gravity is not None:
            gravity = np.asarray(gravity, dtype=np.float64).ravel()
            if gravity.size != particles.dim:
                raise InvalidInputError(f"gravity needs {particles.dim} components, got {gravity.size}")
            g[: particles.dim] = gravity
        self.particles, self.neighbors, self.radius = particles, neighbors, radius
        self.variant, self.eos, self.kernel = variant, eos, kernel
        self.rho0, self.c0, self.alpha, self.h = float(rho0), float(c0), float(alpha), h
        self.B = self.c0**2 * self.rho0 / 7.0
        self.fast_math = bool(fast_math)
        self.K = K.make_wcsph_kernels(particles.dim, particles.dtype, kernel, eos, self.fast_math)
        s, v3 = particles.dtype, particles.x.dtype
        self._params = [v3(*particles.domain.period3()), scalar(s, radius), scalar(s, self.alpha * self.c0 * h),
                        scalar(s, 0.01 * h * h), scalar(s, self.rho0), scalar(s, self.B)]
        self._gravity = v3(*g)
        self._grid = None
        self._alloc(particles.n)
        self.launches = 1 + int(variant in ("csr_split", "grid_split", "csr_packed")) + int(eos == "stored")

    def _alloc(self, n):
        p = self.particles
        self.drho = wp.zeros(n, dtype=p.dtype, device=p.device)
        self.dv = wp.zeros(n, dtype=p.x.dtype, device=p.device)
        self.p = wp.zeros(n, dtype=p.dtype, device=p.device)
        if self.variant == "csr_packed":  # (x, m) and (v, rho) records
            self._xm = wp.zeros(n, dtype=self.K.vec4, device=p.device)
            self._vr = wp.zeros(n, dtype=self.K.vec4, device=p.device)

    # ------------------------------------------------------------------ grid variants
    def build_grid(self) -> None:
        """(Re)build the hash grid of the ``grid_*`` variants on the current positions."""
        p = self.particles
        if self._grid is None:
            ext = p.domain.extent3()
            dims = [max(1, math.ceil(ext[a] / self.radius) + 1) if a < p.dim else 1 for a in range(3)]
            while np.prod(dims) > _MAX_CELLS:  # the grid hashes modulo dims: coarser is slower, not wrong
                a = int(np.argmax(dims))
                dims[a] = max(3, dims[a] // 2)
            self._grid = wp.HashGrid(*dims, device=p.device, dtype=p.dtype)
        self._grid.build(p.x, self.radius)

    # ------------------------------------------------------------------ launches
    def pressure(self, rho: wp.array) -> wp.array:
        """Tait pressure p = B ((rho/rho0)^7 - 1) into :attr:`p` [Pa]."""
        p = self.particles
        launch(self.K.eos, p.n, [rho, self._params[4], self._params[5], self.p], p.device)
        return self.p

    def compute(self, v: wp.array, rho: wp.array, *, rebuild_grid: bool = True) -> tuple[wp.array, wp.array]:
        """d rho/dt and dv/dt from velocities ``v`` (vec3, N) [m/s] and densities ``rho`` (N) [kg/m^3]
        in the particles' internal order; returns ``(drho, dv)`` (the attributes).

        ``rebuild_grid=False`` reuses the ``grid_*`` variants' grid (positions unchanged since).
        """
        p = self.particles
        n = p.n
        if v.shape != (n,) or v.dtype != p.x.dtype or rho.shape != (n,) or rho.dtype != p.dtype:
            raise InvalidInputError(f"v must be wp.array({p.x.dtype.__name__}, {n}) and rho "
                                    f"wp.array({p.dtype.__name__}, {n})")
        if self.drho.shape[0] != n:
            self._alloc(n)
        if self.eos == "stored":
            self.pressure(rho)
        per, sup = self._params[0], self._params[1]
        if self.variant.startswith("csr"):
            src = [self.neighbors.offsets, self.neighbors.indices]
            fused, cont, mom = self.K.csr_fused, self.K.csr_continuity, self.K.csr_momentum
        else:
            if rebuild_grid or self._grid is None:
                self.build_grid()
            src = [wp.uint64(self._grid.id)]
            fused, cont, mom = self.K.grid_fused, self.K.grid_continuity, self.K.grid_momentum
        state = [p.x, v, rho, self.p, p.mass, *self._params, self._gravity]
        if self.variant == "csr_packed":
            launch(self.K.pack, n, [p.x, v, rho, p.mass, self._xm, self._vr], p.device)
            launch(self.K.csr_packed, n, [*src, self._xm, self._vr, self.p, *self._params, self._gravity, self.drho,
                                          self.dv], p.device)
        elif self.variant.endswith("fused"):
            launch(fused, n, [*src, *state, self.drho, self.dv], p.device)
        else:
            launch(cont, n, [*src, p.x, v, p.mass, per, sup, self.drho], p.device)
            launch(mom, n, [*src, *state, self.dv], p.device)
        return self.drho, self.dv
