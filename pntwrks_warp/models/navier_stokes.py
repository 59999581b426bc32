"""Incompressible Navier-Stokes on fixed points: an Eulerian pressure-correction (projection)
scheme (PntWrks eqs. 194-196; Chorin 1968, Math. Comp. 22:745; van Kan 1986, SIAM J. Sci. Stat.
Comput. 7:870; Guermond, Minev & Shen 2006, Comput. Methods Appl. Mech. Eng. 195:6011)::

    dU/dt + (U . grad) U = -grad p + nu lap U + f,    div U = 0

(``p`` is the kinematic pressure, pressure / density [m^2/s^2]). One step of size dt:

1. ``U* = U^n + dt sum_m b_m N(U^{n-m}) - dt grad p^n`` with ``N(U) = -(U . grad) U + nu lap U + f +
   upwind(U)`` by Adams-Bashforth of order ``time.order`` (the first steps ramp up from Euler:
   AB1, AB2, ..., which keeps second order globally), the velocity boundary values imposed;
2. ``lap phi = div U* / dt`` (the pressure Poisson system, assembled once in float64 from the
   operator's weights, :func:`pntwrks_warp.linear.assemble`, solved by :func:`pntwrks_warp.linear.solve`
   warm-started from the last step's phi, the true residual checked);
3. ``U^{n+1} = U* - dt grad phi`` (boundary values imposed again) and the pressure update
   ``physics.projection``: ``incremental`` ``p^{n+1} = p^n + phi`` (default), ``rotational``
   ``p^{n+1} = p^n + phi - nu div U*`` (Timmermans, Minev & van de Vosse 1996; removes the
   numerical boundary layer of the incremental form's pressure), ``standard`` (the seed's
   non-incremental form: no ``grad p^n`` in step 1 and ``p^{n+1} = phi``, first order in dt).

``auto`` (the default) takes the incremental form on a domain without boundary points (periodic)
and the standard one with walls. The standard form is first order in time in the pressure: on
Taylor-Green (upwind 0, t = 1, lattices h = 1/16, 1/24, 1/32) its kinetic-energy error falls
2.7 %, 1.8 %, 1.3 % (slopes 0.9, 1.3) against the incremental form's 7.8 %, 3.4 %, 1.9 % (slopes
2.0); smaller at these h, but not second order. On jittered points at small dt (0.3x the limit)
the increment form grows (stopped by the kinetic-energy watch; tests/test_fluid_stability.py),
where the standard form stays bounded: for such runs use ``projection = "standard"``.
Measured: with walls the increment forms are unstable here. The
pressure they carry obeys ``p^{n+1} = (I - A^{-1} D G) p^n + ...`` (A the compact meshfree
Laplacian with its Neumann rows, D G the divergence of the gradient, the wall velocities not
corrected), and near walls A and D G differ at O(1): on the Re 100 cavity (h = 1/16) the
pressure range and the kinetic energy grew steadily from the first steps (KE doubled by t = 0.75)
with the incremental form, while the standard form reached Ghia's profiles. This is the
known weakness of the increment form with approximate projections (Almgren, Bell &
Crutchfield 2000, SIAM J. Sci. Comput. 22:1139, who recommend the pressure form).

Pressure boundary conditions (derived from the velocity's, not given): on boundary points whose
velocity is prescribed (walls, a moving lid, inflow) ``d phi / dn = 0``, the standard homogeneous
Neumann condition of the pressure-correction schemes (the normal velocity U* already carries
its boundary value, so the correction must not change it); the incremental form then keeps
``dp/dn`` at its initial value at walls (the known O(dt) pressure boundary layer, Guermond et
al. 2006), the rotational form corrects that. A ``[[boundary]]`` Dirichlet condition on
``field = "pressure"`` (pressure outflow) makes those rows Dirichlet rows of the system.

Pure Neumann pressure (every boundary point a wall, or a periodic box): the system determines
phi only up to a constant, and since meshfree Laplacians are not symmetric the solvability
condition is ``w . b = 0`` for the *left* null vector ``w`` of the matrix (``A^T w = 0``), not a
zero mean of b: subtracting the mean of b would leave an inconsistent system. It is solved in
bordered form (the constant null vector 1 appended as a column ``e``, a mean-value row ``c``)::

    [ A    e ] [ phi    ]   [ b ]
    [ c^T  0 ] [ lambda ] = [ 0 ]      e = 1 on interior rows, c = the point volumes

which is nonsingular when A's null space is the constants (GFDM Laplacian and Neumann rows
annihilate them exactly) and ``w . e != 0``. Its solution has ``sum_i V_i phi_i = 0`` and
``A phi = b - lambda e``: b projected onto the range of A along e, with ``lambda = w . b / w . e``,
without ever forming w. ``lambda`` (diagnostics: ``pressure_compatibility``) measures the
discrete ``integral div U* != boundary flux`` defect and stays at truncation-error size.

Stabilised advection: the upwind-biased edge dissipation of :mod:`pntwrks_warp.kernels.levelset`
along the local velocity, ``physics.upwind`` = alpha (O(h^3) on smooth fields; see
:mod:`pntwrks_warp.kernels.navier_stokes`), raised per point where a transport row's diagonal
could be positive for some direction of the velocity (:meth:`ModelNavierStokes.upwind_alphas`,
the direction-independent version of the level-set model's floor).

Boundary conditions (``[[boundary]]``, one per velocity component ``u``, ``v``, ``w`` and point):
no-slip walls are Dirichlet 0 on every component, a moving lid Dirichlet values (numbers or
expressions of x, t), free slip on an axis-aligned wall Dirichlet 0 on the normal component and
Neumann 0 on the tangential ones, outflow Neumann 0 on the velocity with a pressure Dirichlet
condition; periodic axes need none. Every boundary point needs a condition on every component.

Energy and species (``physics.energy``, ``physics.species``; PntWrks eqs. 139-140): scalar
fields ``T`` and the species (state order: velocity, scalars, pressure) transported by the
flow, ``df/dt + U . grad f = D_f lap f (+ physics.heat_source for T)``, integrated with the
velocity by the same Adams-Bashforth step (before the projection: the scalars see U^n), the
advection with the momentum's upwind-biased dissipation (the same alpha per point) unless the
class attribute ``advect`` is False (a model whose points move with the flow). Each takes
Dirichlet (wall temperature) or Neumann (adiabatic, no flux) ``[[boundary]]`` conditions, one
on every boundary point. Boussinesq buoyancy ``f = -beta (T - T_ref) g`` per unit mass
(``physics.buoyancy`` = g beta, or ``gravity`` and ``expansion``) is added to the momentum's
explicit terms. Diagnostics with two wall temperatures: the mean Nusselt numbers of the hot and
cold walls and the midline velocity maxima (:meth:`ModelNavierStokes.heat_diagnostics`;
verified against de Vahl Davis 1983 in tests/test_navier_stokes_heat.py).

Time step: the real-axis rate ``nu rho(L) + 3 alpha V max_i sum_k |a_k|`` (the measured spectral
radius of the Laplacian and a bound on the upwind term; nu replaced by the largest of nu and
the scalars' diffusivities) and the CFL number with the velocity scale V
(``physics.velocity_scale``, default the largest |U| of the initial state with its boundary
values, with buoyancy at least the free-fall speed, :meth:`ModelNavierStokes.free_fall_speed`).
A run whose speed grows past twice that scale is stopped (:meth:`check`).

Decomposed runs (:mod:`pntwrks_warp.decomposition`; the Jacobi preconditioner or none): each
rank's step solves its share of the same pressure system (:meth:`ModelNavierStokes._solve_split`
through :func:`pntwrks_warp.distributed.solve`: BiCGSTAB, GMRES where it breaks down or when chosen,
dot products and the bordered row reduced across ranks, halo refreshes before each product) and of
the implicit viscous systems; the free-fall scale and the heat diagnostics are reduced across ranks
(:meth:`ModelNavierStokes.owned_diagnostics`), so a run equals the single process's to the solver
tolerance, not to round-off (tests/test_decomposition.py, tests/test_decomposed_solves.py).

Semi-implicit viscosity (``physics.viscosity = "implicit"``): at low Re the explicit diffusion
limit ``dt <= 1/(nu rho(L))`` (AB2), ~h^2/(8 nu), is far below the CFL limit. Then the viscous
term is taken by Crank-Nicolson and the rest by Adams-Bashforth (the usual CNAB2 splitting, e.g.
Kim & Moin 1985, J. Comput. Phys. 59:308), step 1 becoming one Helmholtz solve per component::

    (I - dt nu/2 L) U* = U^n + dt [sum_m b_m N'(U^{n-m}) + nu/2 L U^n - grad p^n],   N' = N - nu lap U

(``grad p^n`` only in the incremental forms; the rotational update subtracts ``nu/2 div U*``, the
implicit part's share), with the velocity's own boundary rows ``a U* + b dU*/dn = g(t^{n+1})``.
The matrix is assembled once per dt (:func:`pntwrks_warp.linear.assemble`, float64), solved by
Jacobi-BiCGSTAB (GMRES if it breaks down) warm-started from ``U^n``: its eigenvalues lie in
``[1, 1 + dt nu rho(L)/2]``, so at 10x the explicit limit it is well conditioned (a few
iterations). The viscous rate then leaves the time-step limit: the CFL number and the explicit
upwind term's rate remain. ``"auto"`` takes the implicit form where the explicit limit is below
1/10 of the implicit one: on the CPU an implicit step cost 2.3-2.5x an explicit one where the
pressure solve dominates (cavity h = 1/16, Taylor-Green h = 1/32) and 8.9x where it is skipped
(parallel Poiseuille flow, h = 1/40: 21.3 against 2.4 ms, Warp's Krylov loop costing ~10 ms a
solve at these sizes), so a 10x larger step pays in the worst case measured. CN damps the
stiffest modes only weakly (amplification -> -1 as ``dt nu lambda`` grows: at dt = 0.375 s,
260x the explicit limit at h = 1/20, the Poiseuille start-up overshoots its steady peak by
0.7 %); ``physics.viscous_theta = 1`` (backward Euler, first order, L-stable) damps them, for
steps far beyond the explicit limit or a velocity jump at t = 0.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Optional, Union

import numpy as np
import warp as wp
import warp.sparse as wsp

from .. import distributed, linear
from ..config import from_dict, spec
from ..errors import (ConvergenceError, InvalidInputError, InvalidSceneError, NonFiniteError, OutputError,
                      StabilityError)
from ..integrators import AB_COEFFICIENTS
from ..kernels import expr as KE
from ..kernels import navier_stokes as KN
from ..kernels import sparse as KSP
from ..kernels import stencil as KS
from ..runtime import launch
from .field import FieldModel

__all__ = ["ModelNavierStokes", "NavierStokesParams", "PROJECTIONS"]

PROJECTIONS = ("auto", "incremental", "rotational", "standard")
VISCOSITIES = ("explicit", "implicit", "auto")
AUTO_IMPLICIT_RATIO = 0.1  # 'auto': implicit where the explicit dt limit is below this x the implicit one
_INTERIOR, _NEUMANN, _DIRICHLET = 0, 1, 2


@dataclass
class NavierStokesParams:
    nu: float = spec(0.01, min=0.0, doc="kinematic viscosity nu [m^2/s] (1/Re for unit length and velocity)")
    force: Optional[list[float]] = spec(None, length=(2, 3), doc="body force per unit mass f [m/s^2], one value "  # noqa: UP045
                                        "per axis (default 0)")
    projection: str = spec("auto", choices=PROJECTIONS, doc="pressure correction: 'incremental' (p += phi), "
                           "'rotational' (p += phi - nu div U*), 'standard' (non-incremental, p = phi) or 'auto': "
                           "incremental without boundary points (periodic), standard with walls (module docstring)")
    upwind: float = spec(0.25, min=0.0, max=2.0, doc="alpha of the upwind-biased edge dissipation of the advection "
                         "(0 = central differences only)")
    solver: str = spec("bicgstab", choices=("bicgstab", "gmres"), doc="Krylov method of the pressure system "
                       "(not symmetric: no CG)")
    preconditioner: str = spec("diag", doc="preconditioner of the pressure solve, passed to pntwrks_warp.linear.solve "
                               "('diag' = Jacobi, 'none', or another name linear.solve accepts)")
    tol: float = spec(1e-8, gt=0.0, max=0.1, doc="relative tolerance of the pressure solve on the true residual "
                      "(or tol x V / (h dt) x sqrt(N) in absolute terms, whichever is looser: a divergence tol x V/h)")
    maxiter: Optional[int] = spec(None, min=1, doc="iteration limit of the pressure solve (default 5000)")  # noqa: UP045
    velocity_scale: Optional[float] = spec(None, gt=0.0, doc="V [m/s] of the CFL limit and the upwind rate; default "  # noqa: UP045
                                           "the largest |U| of the initial state with its boundary values, with "
                                           "buoyancy at least the free-fall speed sqrt(|g beta| dT L)")
    energy: bool = spec(False, doc="transport a temperature field T [K] by the flow: dT/dt + U . grad T = kappa lap T + "
                        "heat_source (PntWrks eq. 139; every boundary point needs a [[boundary]] condition on T)")
    kappa: float = spec(0.01, min=0.0, doc="thermal diffusivity kappa [m^2/s] of T (with energy = true)")
    heat_source: Union[float, str] = spec(0.0, doc="volumetric heating q / (rho c_p) [K/s] of T: number or expression "  # noqa: UP007
                                          "of x, y, z, r, t (with energy = true)")
    species: Union[bool, list[str]] = spec(False, doc="passive species transported by the flow, dc/dt + U . grad c = "  # noqa: UP007
                                           "D lap c (PntWrks eq. 140): true for one field 'c', or a list of field names")
    diffusivity: Union[float, list[float]] = spec(0.01, min=0.0, doc="D [m^2/s] of the species: one number, or one "  # noqa: UP007
                                                  "per species name")
    buoyancy: Optional[list[float]] = spec(None, length=(2, 3), doc="g beta [m/s^2/K], one value per axis: the "  # noqa: UP045
                                           "Boussinesq force f = -beta (T - T_ref) g per unit mass (needs energy; or "
                                           "give gravity and expansion)")
    gravity: Optional[list[float]] = spec(None, length=(2, 3), doc="g [m/s^2] of the Boussinesq buoyancy, one value "  # noqa: UP045
                                          "per axis, with expansion (only the buoyancy is added: the hydrostatic "
                                          "rho_0 g is part of the pressure; physics.force adds a body force)")
    expansion: Optional[float] = spec(None, doc="thermal expansion coefficient beta [1/K] of the buoyancy, with "  # noqa: UP045
                                      "gravity")
    T_ref: float = spec(0.0, doc="reference temperature T_ref [K] of the Boussinesq buoyancy (no force where T = T_ref)")
    viscosity: str = spec("explicit", choices=VISCOSITIES, doc="viscous term: 'explicit' (Adams-Bashforth with the "
                          "advection; dt limited by nu times the Laplacian's spectral radius), 'implicit' (Crank-Nicolson: "
                          "one Helmholtz solve per velocity component and step, no viscous dt limit) or 'auto' (implicit "
                          "where the explicit limit is below 1/10 of the implicit one)")
    viscous_tol: float = spec(1e-10, gt=0.0, max=0.1, doc="relative tolerance of the implicit viscous (Helmholtz) "
                              "solves on the true residual")
    viscous_theta: float = spec(0.5, min=0.5, max=1.0, doc="implicit weight theta of the viscous term with "
                                "viscosity = 'implicit': 0.5 Crank-Nicolson (second order), 1 backward Euler (first "
                                "order, damps the stiffest modes: for steps far beyond the explicit limit)")


def _wall_weights(pts: np.ndarray, n: np.ndarray) -> np.ndarray:
    """Quadrature weights of a wall average over the wall points ``pts`` (``(m, dim)``) with unit
    normal ``n``: in 2D the trapezoidal rule along the wall (half the gaps to the neighbours each
    side, in the order along the tangent), in 3D (or one point) equal weights; not normalised."""
    w = np.ones(len(pts))
    if pts.shape[1] == 2 and len(pts) > 1:
        s = pts @ np.array([-n[1], n[0]])
        o = np.argsort(s)
        gaps = 0.5 * np.diff(s[o])
        ww = np.zeros(len(pts))
        ww[:-1] += gaps
        ww[1:] += gaps
        w[o] = ww
    return w


class ModelNavierStokes(FieldModel):
    """Incompressible Navier-Stokes by pressure correction (module docstring).

    State: velocity components ``u``, ``v`` (``w`` in 3D) [m/s], the transported scalars
    (``T`` [K] with physics.energy, then the species) and the kinematic pressure ``pressure``
    [m^2/s^2], each one value per point. Outputs: ``velocity`` ((N, dim) [m/s]),
    ``pressure``, ``speed``, ``vorticity`` (2D: a scalar [1/s]; 3D: a vector), ``divergence``
    [1/s]; only those ``output.fields`` asks for are computed.
    """

    name = "navier_stokes"
    fields = ("u", "v", "pressure")  # per instance: ("u", "v", "w", "pressure") in 3D
    needs = ("gradient", "laplacian")
    Params = NavierStokesParams
    derived = ("velocity", "speed", "vorticity", "divergence")
    units = {**FieldModel.units, "u": "m/s", "v": "m/s", "w": "m/s", "velocity": "m/s", "speed": "m/s",
             "pressure": "m^2/s^2", "vorticity": "1/s", "divergence": "1/s", "T": "K"}
    assembles = True
    restart_attrs = ("solves", "solve_iterations", "solve_seconds", "solver", "solver_switched", "viscous_solves",
                     "viscous_iterations", "viscous_seconds")
    implicit = False  # Crank-Nicolson viscosity (physics.viscosity; set in _init_viscosity)
    #: transport by U in the scalar equations (the scalar kernel's ``advect``): a model whose
    #: points move with the flow (Lagrangian) sets False and keeps diffusion and sources only
    advect = True
    scalars: tuple = ()  # per instance: the transported scalars' field names (subclasses without them keep ())
    _gb = None  # g beta of the Boussinesq buoyancy (vec3), None without
    halo_supports = 2  # decomposed: the upwind reconstruction reads grad u_j at the neighbours
    rank_part = False  # one rank's model of a decomposed run (decomposition._Rank): start_split() starts it
    _split_sys = None  # that rank's share of the distributed pressure solve (start_split)
    _nu_walls = None  # hot and cold walls of the Nusselt diagnostics

    def __init__(self, scene, particles):
        # state layout: velocity components, the transported scalars (T, species), pressure last
        self.vel = ("u", "v") if particles.dim == 2 else ("u", "v", "w")
        prm = from_dict(self.Params, scene.physics or {}, "physics")
        self.scalars = self._scalar_names(prm)
        self.fields = (*self.vel, *self.scalars, "pressure")
        if scene.output.fields is None:
            scene.output.fields = ["velocity", "pressure", *self.scalars]
        super().__init__(scene, particles)
        p = self.particles
        self.h = p.spacing
        v3 = p.x.dtype
        self._g = [wp.zeros(self.n, dtype=v3, device=p.device) for _ in self.vel]
        self._div = wp.zeros(self.n, dtype=p.dtype, device=p.device)
        self.solves = self.solve_iterations = 0
        self.solver, self.solver_switched = self.params.solver, None  # BiCGSTAB falls back to GMRES (_solve)
        self.solve_seconds = 0.0
        self._frame = []  # (iterations, residual, lambda) of the solves since the last diagnostics
        self._alpha = self._alpha_np = None
        self.upwind_raised = 0  # points whose alpha upwind_alphas() raised above physics.upwind
        self._ke_check = None  # (step, t, KE) at the last check of an unforced flow, False if forced (check())
        self._check_boundaries()
        self.projection = self.params.projection
        if self.projection == "auto":
            self.projection = self._auto_projection()
        self._assemble_pressure()
        f = self.params.force or [0.0] * p.dim
        self._force = v3(*(list(f) + [0.0] * (3 - p.dim)))
        self._setup_scalars()
        self._vscale = self.params.velocity_scale
        self._vscale_src = "physics.velocity_scale"
        if self._vscale is None:  # a rank's part: provisional (its own rows), made global in start_split
            self._vscale, self._vscale_src = self._default_velocity_scale(check=not self.rank_part)
        self._init_viscosity()
        if not self.rank_part:
            self._start()
        else:  # a rank's model starts once its ranks can talk (start_split, on the ranks' threads): load the
            x = wp.zeros(self._A.nrow, dtype=wp.float64, device=p.device)  # product's kernels here, first loads race
            wsp.bsr_mv(self._A, x, wp.zeros_like(x), alpha=1.0, beta=0.0)

    def _start(self):
        """The initial velocity projected onto the discretely divergence-free fields (Chorin);
        the history restarts from it."""
        self._project(self.integrator.y, 1.0, 0.0, initial=True)
        self._phi.zero_()
        self._y_prev = wp.clone(self.integrator.y)
        self.integrator.reset_history()
        self._frame = []
        self.initial = self.diagnostics()

    # ------------------------------------------------------------------ set-up
    def check_params(self):
        f = self.params.force
        if f is not None and len(f) != self.particles.dim:
            raise InvalidSceneError(f"physics.force: {len(f)} values for a {self.particles.dim}D scene")
        if self.params.projection == "rotational" and self.params.nu == 0:
            raise InvalidSceneError("physics.projection = 'rotational' with nu = 0 is the incremental form; use "
                                    "'incremental'")
        self._check_scalar_params()
        defaults = NavierStokesParams()
        for key in ("viscous_theta", "viscous_tol"):
            if self.params.viscosity == "explicit" and getattr(self.params, key) != getattr(defaults, key):
                raise InvalidSceneError(f"physics.{key} is used by the implicit viscous step only, and physics.viscosity "
                                        "is 'explicit': set physics.viscosity = 'implicit' (or 'auto')")

    def _check_boundaries(self):
        """Every boundary point has a condition on every velocity component; pressure conditions
        are Dirichlet (outflow) only. Sets the pressure rows' kinds."""
        p = self.particles
        for k, b in enumerate(self.scene.boundary):
            if (b.field or self.fields[0]) == "pressure" and b.type != "dirichlet":
                raise InvalidSceneError(f"boundary[{k}]: the pressure takes Dirichlet conditions only (an outflow "
                                        "value); its Neumann condition at walls follows from the velocity's")
        tags = p.tags.numpy()
        interior = tags == p.tag_names.get("interior", 0)
        names = {v: k for k, v in p.tag_names.items()}
        for c in (*self.vel, *self.scalars):
            free = ~interior
            free[self.bcs.rows(c)] = False
            if free.any():
                left = ", ".join(f"{names.get(int(t), t)} ({int((tags[free] == t).sum())})" for t in np.unique(tags[free]))
                hint = ("give every velocity component one (no-slip: type = 'dirichlet', value = 0)" if c in self.vel
                        else "give every transported scalar one (a wall value: type = 'dirichlet'; adiabatic or no "
                        "flux: type = 'neumann', value = 0)")
                raise InvalidSceneError(f"{self.name}: {int(free.sum())} boundary points have no [[boundary]] "
                                        f"condition on {c!r} (tags and counts: {left}); {hint}")
        kind = np.where(interior, _INTERIOR, _NEUMANN).astype(np.int32)
        kind[self.bcs.rows("pressure")] = _DIRICHLET
        self._kind_np = kind
        self._kind = wp.array(kind, dtype=wp.int32, device=p.device)

    def _assemble_pressure(self):
        """The pressure system (module docstring): once on fixed points; every step where the
        points move (the right-hand side and the warm start kept while the size stays)."""
        p, kind = self.particles, self._kind_np
        rows = np.flatnonzero(kind != _INTERIOR)
        A = linear.assemble(self.op, bc_rows=rows, bc_a=(kind[rows] == _DIRICHLET).astype(np.float64),
                            bc_b=(kind[rows] == _NEUMANN).astype(np.float64), weights=self._poisson_weights())
        self.bordered = not np.any(kind == _DIRICHLET)
        if self.bordered and not self.rank_part:  # a rank borders its share in _solve_split
            A = self._bordered(A)
        self._A = A
        m = A.nrow
        if getattr(self, "_phi", None) is None or self._phi.shape[0] != m:  # else kept: phi is the warm start
            self._b = wp.zeros(m, dtype=wp.float64, device=p.device)
            self._phi = wp.zeros(m, dtype=wp.float64, device=p.device)

    def _poisson_weights(self):
        """Laplacian weights of the pressure system: None, the operator's own."""
        return None

    def _auto_projection(self) -> str:
        """``physics.projection = 'auto'``: incremental without boundary points (periodic),
        standard with walls (module docstring)."""
        return "incremental" if np.all(self._kind_np == _INTERIOR) else "standard"

    def _bordered(self, A):
        """``[[A, e], [c^T, 0]]`` (module docstring) with ``e`` = 1 on interior rows and ``c``
        the volumes over their mean (unit scales: on the Taylor-Green and cavity matrices they
        needed the fewest BiCGSTAB iterations of the scalings tried). Built on the device
        (kernels ``border_offsets``, ``border_rows``): the host copy of the whole matrix it
        replaced took about half of a 200^2 Lagrangian Taylor-Green step on an H100."""
        n, dev = self.n, self.particles.device
        inner = (self._kind_np == _INTERIOR).astype(np.int32)
        flags = wp.array(np.append(inner, 0), dtype=int, device=dev)
        before = wp.empty(n + 1, dtype=int, device=dev)
        wp.utils.array_scan(flags, before, inclusive=False)
        nnz = A.nnz_sync() + int(inner.sum()) + n
        vol = self.particles.volume.numpy().astype(np.float64)
        offsets = wp.empty(n + 2, dtype=int, device=dev)
        launch(KSP.border_offsets, n + 2, [A.offsets, before, n, offsets], dev)
        columns = wp.empty(nnz, dtype=int, device=dev)
        values = wp.empty(nnz, dtype=wp.float64, device=dev)
        launch(KSP.border_rows, n, [A.offsets, A.columns, A.values, flags,
                                    wp.array(vol / vol.mean(), dtype=wp.float64, device=dev), n, offsets, columns,
                                    values], dev)
        B = wsp.bsr_zeros(n + 1, n + 1, wp.float64, device=dev)
        B.offsets, B.columns, B.values, B.nnz = offsets, columns, values, nnz
        return B

    # ------------------------------------------------------------------ terms
    def _components(self, views):
        c = [views[f] for f in self.vel]
        return c + [c[0]] * (3 - len(c))  # w stands in as u in 2D (read and written only in 3D)

    def _gradients(self):
        return self._g + [self._g[0]] * (3 - len(self._g))

    def _transport_gradients(self, u) -> list:
        """The velocity gradients of the advection term (and its upwinding): computed here."""
        for c, g in zip(self.vel, self._g):
            self.gradient(u[c], g)
        return self._gradients()

    def rhs(self, t, u, du):
        p, op = self.particles, self.op
        grads = self._transport_gradients(u)
        launch(KN.momentum_rhs, self.n, [*op.rows(), op.columns[KS.GRAD_X], op.columns[KS.LAPLACIAN], p.dim, p.x,
                                         p.x.dtype(*p.domain.period3()), *self._components(u), *grads,
                                         self._scalar(self._momentum_nu()), *self.upwind_alphas(), self._force,
                                         *self._components(du)], p.device)
        du["pressure"].zero_()
        if self.scalars:
            self._scalar_rhs(t, u, du)
        if self._gb is not None:
            self._buoyancy(u, du)

    def _momentum_nu(self) -> float:
        """The nu of the explicit ``nu lap U`` term (0 with the implicit viscous step; a model with
        several viscosities adds its own term)."""
        return 0.0 if self.implicit else self.params.nu

    def _viscous_rate_nu(self) -> tuple[float, str]:
        """The kinematic viscosity [m^2/s] that bounds the viscous rate ``nu rho(L)``, in words."""
        nu = self.params.nu
        return nu, f"viscosity nu = {nu:g} m^2/s"

    def _solve(self, dt: float):
        """Solve the pressure system for ``self._b``, warm-started from the last phi."""
        if self._split_sys is not None:
            return self._solve_split(dt)
        prm = self.params
        bn = math.sqrt(max(float(wp.utils.array_inner(self._b, self._b)), 0.0))
        if not math.isfinite(bn):
            raise NonFiniteError(f"navier_stokes: the velocity became NaN or infinite by the pressure solve of step "
                                 f"{self.steps + 1} (t = {self.t:.6g} s); likely cause: {self._unstable_cause()}")
        floor = prm.tol * max(self._vscale, 1e-300) / (self.h * dt) * math.sqrt(self.n)
        if bn <= floor:  # nothing to correct beyond the tolerance
            self._phi.zero_()
            self._frame.append((0, 0.0, 0.0))
            self.solves += 1
            return
        tol = min(max(prm.tol, floor / bn), 0.1)
        pre = None if prm.preconditioner == "none" else prm.preconditioner
        info = self._repeated_solve(floor, tol, pre)
        if info is not None:
            self._record_solve(info, info.extra["x_last"])
            return
        x = info = None
        for method in dict.fromkeys((self.solver, "gmres")):
            try:
                x, info = linear.solve(self._A, self._b, self._phi, method=method, preconditioner=pre, tol=tol,
                                       maxiter=prm.maxiter or 5000, check=False, check_every=2)
            except InvalidInputError as e:
                raise InvalidSceneError(f"physics.preconditioner = {prm.preconditioner!r}: {e}") from None
            except NonFiniteError:  # a BiCGSTAB breakdown (measured on the bordered cavity system)
                info = None
            if info is not None and info.converged:
                break
            if method != "gmres":  # GMRES (left-preconditioned) converged on every system where BiCGSTAB broke
                self.solver = "gmres"  # down: from here on the run uses it
                self.solver_switched = f"step {self.steps + 1}"
        if info is None or not info.converged:
            raise ConvergenceError(f"navier_stokes: the pressure solve failed at step {self.steps + 1} (t = "
                                   f"{self.t:.6g} s)" + (f": {linear._failure_message(info)}" if info else "")
                                   + "; raise physics.maxiter or physics.tol", info)
        self._phi.assign(x)  # (in place: a RepeatedSolve holds the array)
        self._record_solve(info, float(x[self.n:].numpy()[0]) if self.bordered else 0.0)

    def _record_solve(self, info, last: float) -> None:
        lam = last if self.bordered else 0.0  # lambda (bordered row)
        self._frame.append((info.iterations, info.residual, lam))
        self.solves += 1
        self.solve_iterations += info.iterations
        self.solve_seconds += info.time_s

    def _repeated_solve(self, floor: float, tol: float, pre):
        """The pressure solve replayed from a recorded graph (:class:`linear.RepeatedSolve`: on a
        GPU, fixed points, one matrix for the run), or None: then ``linear.solve`` serves (the CPU,
        moving points, a recording that failed, a solve that did not converge: it is redone from
        its warm start). Its stop max(tol ||b||, floor) is the ``tol`` that ``_solve`` computed."""
        if not (self.advect and self.particles.device.is_cuda and tol < 0.1):
            return None
        prm, rs = self.params, getattr(self, "_rs", None)
        if rs is None or rs.A is not self._A or rs.x is not self._phi or rs.b is not self._b \
                or rs.method != self.solver or rs.atol != floor:
            rs = self._rs = linear.RepeatedSolve(self._A, self._b, self._phi, method=self.solver, preconditioner=pre,
                                                 rtol=prm.tol, atol=floor, maxiter=prm.maxiter or 5000)
        info = rs()
        if info is not None and not info.converged:
            rs.restore()
            return None
        return info

    # ------------------------------------------------------------------ decomposed runs
    def start_split(self, exchange, first: bool, conditions=None) -> None:
        """Start one rank's model of a decomposed run (after :meth:`split_here`; every rank at
        once): ``exchange(x)`` refreshes the halo rows of a float64 vector of n values from
        their owners, ``first``: this is rank 0 (it counts the bordered system's lambda in the
        dot products), ``conditions``: the scene's index of each of this rank's ``[[boundary]]``
        conditions (default: all of them, in order; the Nusselt walls need it). Sets up the rank's
        share of the pressure solve (:meth:`_solve_split`), the global velocity scale and Nusselt
        walls, and projects the initial velocity as the single process does."""
        red, n = self._reduce, self.n
        if self.params.velocity_scale is None and self._gb is not None:  # the free-fall speed of the global dT
            self._vscale, self._vscale_src = self._default_velocity_scale()
        elif self.params.velocity_scale is None:  # max |U| of the initial state: halo values are owned elsewhere
            self._vscale = red(self._vscale, "max")
            if self._vscale == 0.0 and any(self.params.force or []):
                self._default_velocity_scale()  # the one-process error
        if self.params.energy:  # the Nusselt walls of the whole domain (each rank's share)
            self._nu_walls = self._nusselt_walls_split(conditions)
        own = self.integrated()
        vol = self.particles.volume.numpy().astype(np.float64)
        n_glob = int(red(int(own.sum()), "sum"))
        self.bordered = not red(bool(np.any(self._kind_np == _DIRICHLET)), "or")  # the same system on every rank
        if self.params.viscosity == "auto":  # each rank decided from its own spectrum estimate: all must agree
            n_impl, ranks = red(int(self.implicit), "sum"), red(1, "sum")
            if 0 < n_impl < ranks:
                raise InvalidSceneError(f"physics.viscosity = 'auto' chose the implicit step on {n_impl} of {ranks} "
                                        "ranks (the explicit limit is near 1/10 of the implicit one): set "
                                        "physics.viscosity = 'implicit' or 'explicit'")
        m = n + int(self.bordered)
        minv = np.ones(m)  # Jacobi (linear.solve's 'diag'; 1 on the bordered row)
        minv[:n] = self._owned_jacobi(self._A, own, self.params.preconditioner == "diag")
        w = np.zeros(m)  # weights of the dot products: the owned rows, lambda once
        w[:n] = own
        if self.bordered:
            w[n] = float(first)
        dev = self.particles.device
        self._split_sys = dict(
            own=own, w=w, minv=minv, n_glob=n_glob, exchange=exchange,
            e=((self._kind_np == _INTERIOR) & own).astype(np.float64),
            c=np.where(own, vol / (red(float(vol[own].sum()), "sum") / max(n_glob, 1)), 0.0),
            xw=wp.zeros(n, dtype=wp.float64, device=dev), yw=wp.zeros(n, dtype=wp.float64, device=dev))
        if self._phi.shape[0] != m:
            self._b = wp.zeros(m, dtype=wp.float64, device=dev)
            self._phi = wp.zeros(m, dtype=wp.float64, device=dev)
        self._start()
        self.initial["kinetic_energy"] = red(self.energy(), "sum")  # the global energy of the start (check())

    def _owned_jacobi(self, A, own, pre: bool = True) -> np.ndarray:
        """``(n,)`` 1 / diag(A) on the owned rows ``own`` (1 where the diagonal is 0, or everywhere
        without ``pre``), 0 on halo rows: the Jacobi preconditioner of a rank's rows of ``A``."""
        n = self.n
        nnz = A.nnz_sync()
        rows = np.repeat(np.arange(A.nrow), np.diff(A.offsets.numpy()[: A.nrow + 1]))
        cols, vals = A.columns.numpy()[:nnz], A.values.numpy()[:nnz].reshape(-1)
        d = np.zeros(A.nrow)
        d[rows[rows == cols]] = vals[rows == cols]
        d = d[:n]
        return np.where(own, 1.0 / np.where(pre & (d != 0), d, 1.0), 0.0)

    def _constrain(self, t, y):
        if self._split_sys is not None:  # decomposed: the halo rows from the owners, the conditions on owned rows
            self.integrator.constrain(t, y)
        else:
            super()._constrain(t, y)

    def _solve_split(self, dt: float):
        """:meth:`_solve` on one rank of a decomposed run (:meth:`start_split`): the same system
        (bordered for a pure-Neumann pressure: lambda held by every rank alike, the mean-value row
        ``c . phi`` a sum over the owned rows reduced across ranks) by BiCGSTAB with right Jacobi
        preconditioning (or none), the same tolerance and floor; the halo of every vector the matrix
        multiplies is refreshed from its owners, the halo rows of products are zeroed and the dot
        products are sums over owned rows reduced across ranks (host NumPy vector updates, device
        products: :func:`pntwrks_warp.distributed.solve`); where BiCGSTAB fails, GMRES from the same
        warm start for the rest of the run, as :meth:`_solve` (every rank decides alike: the
        residuals are global). ``physics.solver = 'gmres'``: GMRES from the start."""
        S, prm, n, red = self._split_sys, self.params, self.n, self._reduce
        bord, w, own = self.bordered, S["w"], S["own"]

        def matvec(x):
            y = self._split_product(self._A, x)
            if bord:
                y[:n] += x[n] * S["e"]
                y[n] = red(float(S["c"] @ x[:n]), "sum")
            return y

        b = self._b.numpy()
        b[:n] = np.where(own, b[:n], 0.0)
        (bn2,) = red(np.array([float((b * w) @ b)]), "sum")
        bn = math.sqrt(max(bn2, 0.0))
        if not math.isfinite(bn):
            raise NonFiniteError(f"navier_stokes: the velocity became NaN or infinite by the pressure solve of step "
                                 f"{self.steps + 1} (t = {self.t:.6g} s); likely cause: {self._unstable_cause()}")
        floor = prm.tol * max(self._vscale, 1e-300) / (self.h * dt) * math.sqrt(S["n_glob"])
        if bn <= floor:
            self._phi.zero_()
            self._frame.append((0, 0.0, 0.0))
            self.solves += 1
            return
        tol = min(max(prm.tol, floor / bn), 0.1)
        maxiter = prm.maxiter or 5000
        x0 = self._phi.numpy().copy()
        x0[:n] = np.where(own, x0[:n], 0.0)
        # as _solve: GMRES where BiCGSTAB breaks down (every rank decides alike: the residuals are global)
        x, info = distributed.solve(matvec, lambda v: red(v, "sum"), w, b, x0, S["minv"],
                                    methods=tuple(dict.fromkeys((self.solver, "gmres"))), tol=tol, maxiter=maxiter,
                                    b_norm=bn, preconditioner="diag" if prm.preconditioner == "diag" else None)
        if info.method != self.solver:
            self.solver, self.solver_switched = info.method, f"step {self.steps + 1}"
        if not info.converged:
            raise ConvergenceError(f"navier_stokes: the distributed pressure solve failed at step {self.steps + 1} "
                                   f"(t = {self.t:.6g} s): {linear._failure_message(info)}; raise physics.maxiter or "
                                   "physics.tol", info)
        x[:n] = self._split_refresh(x[:n])
        self._phi.assign(x)
        lam = float(x[n]) if bord else 0.0
        it = info.iterations
        self._frame.append((it, info.residual, lam))
        self.solves += 1
        self.solve_iterations += it
        self.solve_seconds += info.time_s

    def _split_product(self, A, x):
        """A rank's rows of ``A x`` (decomposed runs): the first n values of ``x`` to the device,
        their halo refreshed from the owners, the product, zeros in the halo rows (host NumPy of
        the length of ``x``)."""
        S, n = self._split_sys, self.n
        S["xw"].assign(x[:n])
        S["exchange"](S["xw"])
        wsp.bsr_mv(A, S["xw"], S["yw"], alpha=1.0, beta=0.0)
        y = np.zeros_like(x)
        y[:n] = np.where(S["own"], S["yw"].numpy(), 0.0)
        return y

    def _split_refresh(self, x):
        """``x`` (n owned values, host) with its halo rows from their owners."""
        S = self._split_sys
        S["xw"].assign(x)
        S["exchange"](S["xw"])
        return S["xw"].numpy()

    def _project(self, y, dt: float, t1, initial: bool = False, gradient: bool = True):
        """Steps 1 (its pressure gradient) to 3 of the module docstring on the state ``y`` (the
        Adams-Bashforth update, boundary values imposed), in place; ``initial``: project the
        initial velocity (no pressure gradient, no pressure update); ``gradient = False``: the
        pressure gradient of step 1 is already in ``y`` (the implicit viscous step put it there)."""
        p, op, prm = self.particles, self.op, self.params
        n, dev = self.n, p.device
        views = self.views(y)
        U, pr = self._components(views), views["pressure"]
        head = [*op.rows(), op.columns[KS.GRAD_X], p.dim]
        mode = self.projection
        if mode != "standard" and not initial and gradient:
            self._subtract_pressure_gradient(head, pr, dt, U)
            self._constrain(t1, y)
        coef = 1.0 if mode == "standard" and not initial else 0.0
        launch(KN.pressure_rhs, n, [*head, *U, self._kind, pr, wp.float64(coef), wp.float64(1.0 / dt), self._div,
                                    self._b[:n]], dev)
        self._pressure_source(initial)
        self._solve(dt)
        phi = self._phi[:n]
        self._subtract_pressure_gradient(head, phi, dt, U)
        if not initial:
            keep = 0.0 if mode == "standard" else 1.0
            rot = prm.nu * (prm.viscous_theta if self.implicit else 1.0) if mode == "rotational" else 0.0
            launch(KN.update_pressure, n, [pr, phi, self._scalar(keep), self._scalar(rot), self._div], dev)
        self._constrain(t1, y)

    def _pressure_source(self, initial: bool) -> None:
        """Hook: add to the pressure system's right-hand side ``self._b`` (the Lagrangian model's
        surface tension); ``initial``: the projection of the initial velocity."""

    def _subtract_pressure_gradient(self, head, phi, dt: float, U) -> None:
        """``U -= dt grad phi`` (``head``: the operator's rows, gradient column and dim); a model
        with several densities divides by rho here."""
        launch(KN.subtract_gradient, self.n, [*head, phi, self._scalar(dt), *U], self.particles.device)

    def step(self, dt: float) -> None:
        """One pressure-correction step (module docstring); Adams-Bashforth on the explicit terms,
        the order ramping up from Euler over the first ``time.order`` steps (and after a change
        of dt)."""
        integ = self.integrator
        dt = float(dt)
        if not (math.isfinite(dt) and dt > 0):
            raise InvalidInputError(f"dt must be a finite number > 0, got {dt}")
        self._y_prev = integ.y
        self._before_step(dt)
        if dt != integ._dt:
            integ._nhist, integ._dt = 0, dt
        if not integ._nhist:
            integ._push(integ._at(0.0), integ.y)
        out = integ._ys[1 - integ._cur]
        integ._combine(integ.y, integ._history(), AB_COEFFICIENTS[integ._nhist], dt, out)
        t1 = integ._at(dt)
        if self.implicit:
            self._viscous_solve(integ.y, out, dt, t1)
        self._constrain(t1, out)
        self._project(out, dt, t1, gradient=not self.implicit)
        self._after_projection(dt, out)
        integ._cur = 1 - integ._cur
        integ.steps += 1
        integ._t += dt
        wp.launch(KE.advance_time, dim=1, inputs=[integ._t_dev, wp.float64(dt), integ.steps_dev], device=integ._t_dev.device)
        integ._push(integ._at(0.0), integ.y)
        self.steps += 1
        self.dt_used = dt
        self._watch()

    def _before_step(self, dt: float) -> None:
        """Hook before the explicit terms (the Lagrangian model's position predictor)."""

    def _after_projection(self, dt: float, y) -> None:
        """Hook between the projection and the history push (the Lagrangian model moves its
        points here, so the next explicit terms are taken where the particles are)."""

    # ------------------------------------------------------------------ energy and species
    _SCALAR_KEYS = {"kappa": "energy", "heat_source": "energy", "buoyancy": "energy", "gravity": "energy",
                    "expansion": "energy", "T_ref": "energy", "diffusivity": "species"}

    @classmethod
    def _scalar_names(cls, prm) -> tuple:
        """The transported scalars' field names: ``T`` with ``physics.energy``, then the species."""
        sp = prm.species
        names = [] if sp is False else ["c"] if sp is True else list(sp)
        taken = {"u", "v", "w", "pressure", "T", *cls.derived, "tags"}
        for k, c in enumerate(names):
            where = f"physics.species[{k}]" if isinstance(sp, list) else "physics.species"
            if not c.isidentifier() or c in taken:
                raise InvalidSceneError(f"{where}: {c!r} is not a free field name (an identifier other than "
                                        f"{', '.join(sorted(taken))})")
            taken.add(c)
        return (("T",) if prm.energy else ()) + tuple(names)

    def _check_scalar_params(self):
        prm, dim, raw = self.params, self.particles.dim, self.scene.physics or {}
        for key, switch in self._SCALAR_KEYS.items():
            if key in raw and not getattr(prm, switch):
                raise InvalidSceneError(f"physics.{key} is given but physics.{switch} is off: it would be ignored")
        for key in ("buoyancy", "gravity"):
            v = getattr(prm, key)
            if v is not None and len(v) != dim:
                raise InvalidSceneError(f"physics.{key}: {len(v)} values for a {dim}D scene")
        if prm.buoyancy is not None and (prm.gravity is not None or prm.expansion is not None):
            raise InvalidSceneError("physics.buoyancy (g beta) and physics.gravity/expansion both given: give one")
        if (prm.gravity is None) != (prm.expansion is None):
            raise InvalidSceneError("physics.gravity and physics.expansion go together (the buoyancy is "
                                    "-expansion (T - T_ref) gravity)")
        species = [c for c in self.scalars if c != "T"]
        d = prm.diffusivity
        if isinstance(d, list) and len(d) != len(species):
            raise InvalidSceneError(f"physics.diffusivity: {len(d)} values for {len(species)} species "
                                    f"({', '.join(species)})")

    def _setup_scalars(self):
        """Diffusivities per scalar, the buoyancy vector and the walls of the Nusselt diagnostics."""
        prm, p = self.params, self.particles
        species = [c for c in self.scalars if c != "T"]
        d = prm.diffusivity if isinstance(prm.diffusivity, list) else [prm.diffusivity] * len(species)
        self._diff = ({"T": prm.kappa} if prm.energy else {}) | dict(zip(species, d))
        for c, v in self._diff.items():
            self.coefficient(v, "physics.kappa" if c == "T" else f"physics.diffusivity of {c!r}")
        gb = prm.buoyancy if prm.buoyancy is not None else (
            [g * prm.expansion for g in prm.gravity] if prm.gravity is not None else None)
        self._gb = None if gb is None or not any(gb) else p.x.dtype(*(list(gb) + [0.0] * (3 - p.dim)))
        self._gs = wp.zeros(self.n, dtype=p.x.dtype, device=p.device) if self.scalars else None
        self._nu_walls = self._nusselt_walls() if prm.energy else None
        self._midlines = None

    def _default_velocity_scale(self, check: bool = True) -> tuple[float, str]:
        """V without physics.velocity_scale and its source in words: the largest |U| of the initial
        state with its boundary values, with buoyancy at least :meth:`free_fall_speed` (a rank of a
        decomposed run: over all ranks, once :meth:`split_here` gave it the reduction); ``check``:
        refuse a flow at rest that a force or buoyancy drives (no scale for the CFL step)."""
        y = self.integrator.y.numpy().astype(np.float64).reshape(len(self.fields), self.n)[: len(self.vel)]
        v = float(np.linalg.norm(y, axis=0).max()) if self.n else 0.0
        if self._reduce is not None:
            v = float(self._reduce(v, "max"))
        src = "max |U| of the initial state"
        if self._gb is not None:
            ff = self.free_fall_speed()
            if ff > v:
                v, src = ff, "the free-fall speed sqrt(|g beta| dT L)"
        if check and v == 0.0 and (any(self.params.force or []) or self._gb is not None):
            raise InvalidSceneError("physics.velocity_scale: the flow starts at rest and is driven by physics.force "
                                    "(or by buoyancy without a temperature difference): give the largest speed "
                                    "expected [m/s] (it sets the CFL time step)")
        return v, src

    def free_fall_speed(self) -> float:
        """``sqrt(|g beta| dT L)`` [m/s]: the free-fall (buoyancy) velocity scale, dT the range of
        T over the initial state with its boundary values, L the domain's extent along g. The
        speed a parcel of temperature excess dT reaches when its buoyancy is balanced by inertia
        alone; viscosity and the opposing wall keep the real flow below it (de Vahl Davis's cavity:
        max |U| = 0.14, 0.23, 0.26 of it at Ra 1e3, 1e4, 1e5), so the CFL step taken with it is
        safe, and the buoyancy frequency on the scale h, ``sqrt(|g beta| dT / h)``, then satisfies
        ``N dt <= cfl sqrt(h / L)``: the coupling needs no limit of its own."""
        k = self.fields.index("T")
        T = self.integrator.y.numpy().astype(np.float64)[k * self.n:(k + 1) * self.n]
        lo, hi = (float(T.min()), float(T.max())) if self.n else (math.inf, -math.inf)
        if self._reduce is not None:  # a rank of a decomposed run: the range over all ranks
            lo, hi = float(self._reduce(lo, "min")), float(self._reduce(hi, "max"))
        dT = hi - lo if hi >= lo else 0.0
        gb = np.array(list(self._gb)[: self.particles.dim], dtype=np.float64)
        d = self.scene.domain
        ext = np.abs(np.asarray(d.hi, np.float64) - np.asarray(d.lo, np.float64))
        L = float(np.abs(gb / np.linalg.norm(gb)) @ ext)
        return math.sqrt(float(np.linalg.norm(gb)) * dT * L)

    def _scalar_rhs(self, t, u, du):
        """``du[c]`` of every transported scalar (:func:`pntwrks_warp.kernels.navier_stokes.scalar_rhs`),
        the advection only with :attr:`advect`."""
        p, op, prm = self.particles, self.op, self.params
        adv = int(bool(self.advect))
        head = [*op.rows(), op.columns[KS.GRAD_X], op.columns[KS.LAPLACIAN], p.dim, p.x, p.x.dtype(*p.domain.period3()),
                adv, *self._components(u)]
        alpha, beta = self.upwind_alphas()
        for c in self.scalars:
            if adv:
                self.gradient(u[c], self._gs)
            src = None
            if c == "T" and not (isinstance(prm.heat_source, float) and prm.heat_source == 0.0):
                src = self.expression_field(prm.heat_source, "physics.heat_source", t)
            launch(KN.scalar_rhs, self.n, [*head, u[c], self._gs, self._scalar(self._diff[c]), alpha, beta,
                                           int(src is not None), u[c] if src is None else src, du[c]], p.device)

    def _buoyancy(self, u, du):
        """Add the Boussinesq force ``-(T - T_ref) g beta`` to the velocity derivatives ``du``."""
        p = self.particles
        launch(KN.add_buoyancy, self.n, [p.dim, u["T"], self._scalar(self.params.T_ref), self._gb,
                                         *self._components(du)], p.device)

    def _nusselt_walls(self):
        """The hot and cold walls of the Nusselt numbers: the constant Dirichlet conditions on T
        with the highest and the lowest value (None with fewer than two values). Per wall: its
        rows, the unit outward normal of the wall (mean of its points' normals) and the quadrature
        weights of the wall average (2D: trapezoidal rule along the wall; 3D: equal weights)."""
        groups = [g for g in self.bcs.groups if g["field"] == "T" and not g["neumann"] and not g["expr"].uses_time]
        vals = [(float(g["g"].numpy().astype(np.float64).mean()), g) for g in groups]
        if len({v for v, _ in vals}) < 2:
            return None
        hi, lo = max(v for v, _ in vals), min(v for v, _ in vals)
        walls = {}
        for name, val in (("hot", hi), ("cold", lo)):
            gs = [g for v, g in vals if v == val]
            rows = np.concatenate([g["rows"].numpy() for g in gs])
            pts = np.concatenate([g["points"] for g in gs])
            n = np.concatenate([g["normals"] for g in gs]).mean(axis=0)[: self.particles.dim]
            n /= max(np.linalg.norm(n), 1e-300)
            w = _wall_weights(pts[:, : self.particles.dim], n)
            walls[name] = dict(rows=rows, n=n, w=w / w.sum(), x=pts[:, : self.particles.dim].mean(axis=0))
        walls["dT"] = hi - lo
        walls["L"] = abs(float((walls["hot"]["x"] - walls["cold"]["x"]) @ walls["hot"]["n"]))
        return walls

    def _nusselt_walls_split(self, conditions=None):
        """:meth:`_nusselt_walls` on one rank of a decomposed run (collective): the hot and cold
        walls of the whole domain (the values of the scene's conditions averaged over all ranks),
        each wall's normal and centre from all its points, and the trapezoidal weights of this
        rank's owned wall points (from their neighbours along the wall, which are in its halo),
        normalised by the wall's global sum: the Nusselt numbers are sums over the ranks'
        owned wall points (:meth:`owned_diagnostics`)."""
        red, dim, own = self._reduce, self.particles.dim, self.integrated()
        groups = self.bcs.groups
        conditions = list(range(len(groups))) if conditions is None else list(conditions)
        m = int(red(max(conditions, default=-1) + 1, "max"))
        tot, cnt, ok = np.zeros(m), np.zeros(m), np.zeros(m)
        for k, g in zip(conditions, groups):
            if g["field"] == "T" and not g["neumann"] and not g["expr"].uses_time:
                v = g["g"].numpy().astype(np.float64)
                tot[k], cnt[k], ok[k] = v.sum(), v.size, 1.0
        tot, cnt, ok = red(tot, "sum"), red(cnt, "sum"), red(ok, "max")
        means = {k: tot[k] / cnt[k] for k in range(m) if ok[k] and cnt[k]}
        if len(set(means.values())) < 2:
            return None
        hi, lo = max(means.values()), min(means.values())
        walls = {}
        for name, val in (("hot", hi), ("cold", lo)):
            gs = [g for k, g in zip(conditions, groups) if means.get(k) == val]
            rows = np.concatenate([g["rows"].numpy() for g in gs] or [np.zeros(0, np.int32)]).astype(np.int64)
            pts = np.concatenate([g["points"] for g in gs] or [np.zeros((0, 3))])[:, :dim]
            nrm = np.concatenate([g["normals"] for g in gs] or [np.zeros((0, 3))])[:, :dim]
            mine = own[rows]
            tot = red(np.concatenate([nrm[mine].sum(axis=0), pts[mine].sum(axis=0), [mine.sum()]]), "sum")
            n = tot[:dim] / max(tot[-1], 1.0)
            n /= max(np.linalg.norm(n), 1e-300)
            w = _wall_weights(pts, n)  # over all the wall's points (this rank's owned ones and its halo)
            w, rows = w[mine], rows[mine]
            wsum = float(red(float(w.sum()), "sum"))
            walls[name] = dict(rows=rows, n=n, w=w / wsum, x=tot[dim:2 * dim] / max(tot[-1], 1.0))
        walls["dT"] = hi - lo
        walls["L"] = abs(float((walls["hot"]["x"] - walls["cold"]["x"]) @ walls["hot"]["n"]))
        return walls

    def owned_diagnostics(self) -> dict:
        """A rank's share of the heat diagnostics in a decomposed run, ``{name: (value, op)}``
        reduced over the ranks by :class:`~pntwrks_warp.decomposition.DecomposedModel` (then
        :meth:`finish_owned_diagnostics`): the Nusselt sums over its owned wall points, and the
        midline samples whose nearest point is one of its owned points (values and counts, summed:
        every sample once)."""
        W = self._nu_walls
        if self._split_sys is None or W is None:
            return {}
        dim = self.particles.dim
        g = self.gradient(self.state["T"], self._gs).numpy().astype(np.float64)[:, :dim]
        out = {}
        for name, sign in (("hot", 1.0), ("cold", -1.0)):
            w = W[name]
            out[f"nusselt_{name}"] = (sign * W["L"] / W["dT"] * float(w["w"] @ (g[w["rows"]] @ w["n"])), "sum")
        if dim == 2:
            if self._midlines is None:
                self._midlines = self._split_midlines()
            st = self.state
            for c, (q, itp) in zip(("u", "v"), self._midlines):
                f = np.zeros(q.size)
                if itp is not None:
                    f[q] = itp(st[c])
                out[f"midline_{c}_samples"], out[f"midline_{c}_counts"] = (f, "sum"), (q.astype(np.float64), "sum")
        return out

    def finish_owned_diagnostics(self, d: dict) -> dict:
        """The reduced :meth:`owned_diagnostics` into the single process's keys: the midline
        maxima from the samples of all ranks (as :meth:`heat_diagnostics`)."""
        kL = self.params.kappa / self._nu_walls["L"] if self._nu_walls else 0.0
        for c in ("u", "v"):
            if f"midline_{c}_samples" not in d:
                continue
            f = d.pop(f"midline_{c}_samples") / np.maximum(d.pop(f"midline_{c}_counts"), 1.0)
            d[f"midline_{c}_max"] = top = self._parabola_top(f)
            if kL > 0:
                d[f"midline_{c}_max_nd"] = top / kL
        return d

    def _midline_points(self) -> list:
        """The two midlines of :meth:`heat_diagnostics`: ``(M, 2)`` sample points each (a = 0: u on
        the vertical line through the centre, sampled along y)."""
        d = self.scene.domain
        c = [0.5 * (lo + hi) for lo, hi in zip(d.lo, d.hi)]
        lines = []
        for a in range(2):
            s = np.linspace(d.lo[1 - a], d.hi[1 - a], int(round((d.hi[1 - a] - d.lo[1 - a]) * 2 / self.h)) + 1)
            q = np.empty((s.size, 2))
            q[:, a], q[:, 1 - a] = c[a], s
            lines.append(q)
        return lines

    def _split_midlines(self) -> list:
        """Per midline ``(mask of the samples this rank interpolates, Interpolator or None)``: the
        samples whose nearest point (within the support) is owned here; their whole support lies
        in the rank's owned + halo points, so the interpolation is the single process's."""
        from ..operators.interpolate import Interpolator

        x, own, out = self.particles.x.numpy().astype(np.float64)[:, :2], self.integrated(), []
        for q in self._midline_points():
            off, idx = (a.numpy() for a in self.neighbors.query(q))
            mine = np.zeros(len(q), bool)
            for j in range(len(q)):
                cand = idx[off[j]:off[j + 1]]
                if cand.size:
                    mine[j] = own[cand[np.argmin(((x[cand] - q[j]) ** 2).sum(axis=1))]]
            out.append((mine, Interpolator(self.neighbors, q[mine], order=2) if mine.any() else None))
        return out

    @staticmethod
    def _parabola_top(f) -> float:
        """The largest sample of ``f``, or the vertex of the parabola through it and its neighbours."""
        k = int(np.argmax(f))
        top = float(f[k])
        if 0 < k < f.size - 1:
            den = f[k - 1] - 2 * f[k] + f[k + 1]
            if den < 0:
                top = float(f[k] - 0.125 * (f[k + 1] - f[k - 1]) ** 2 / den)
        return top

    def heat_diagnostics(self) -> dict:
        """With physics.energy and two wall temperatures: the mean Nusselt numbers of the hot and
        cold walls, ``Nu_hot = (L / dT) <grad T . n>`` and ``Nu_cold = -(L / dT) <grad T . n>``
        with n each (flat) wall's outward normal (heat flowing into the fluid at the hot wall and
        out at the cold one counts positive; at a steady state they agree), ``<.>`` the wall
        average, ``dT`` the difference of the wall values, ``L`` the walls' distance along n (1
        for conduction across a slab: the linear profile gives Nu = 1). In 2D also the largest
        velocity components on the domain's midlines (u on the vertical line through the centre,
        v on the horizontal one: de Vahl Davis 1983), by quadratic interpolation to 2/h + 1 points on each line and a parabola through the largest
        sample and its neighbours: ``midline_u_max``, ``midline_v_max`` [m/s] and ``_nd`` (in
        units kappa / L)."""
        W = self._nu_walls
        if W is None or self._split_sys is not None:  # a rank of a decomposed run: owned_diagnostics
            return {}
        dim = self.particles.dim
        g = self.gradient(self.state["T"], self._gs).numpy().astype(np.float64)[:, :dim]
        out = {}
        for name, sign in (("hot", 1.0), ("cold", -1.0)):
            w = W[name]
            out[f"nusselt_{name}"] = sign * W["L"] / W["dT"] * float(w["w"] @ (g[w["rows"]] @ w["n"]))
        if dim == 2:
            if self._midlines is None:
                from ..operators.interpolate import Interpolator

                self._midlines = [Interpolator(self.neighbors, q, order=2) for q in self._midline_points()]
            st = self.state
            kL = self.params.kappa / W["L"]
            for c, itp in zip(("u", "v"), self._midlines):
                out[f"midline_{c}_max"] = top = self._parabola_top(itp(st[c]))
                if kL > 0:
                    out[f"midline_{c}_max_nd"] = top / kL
        return out

    # ------------------------------------------------------------------ implicit viscosity
    def _init_viscosity(self):
        """Resolve ``physics.viscosity`` (module docstring, "Semi-implicit viscosity")."""
        self.viscous_solves = self.viscous_iterations = 0
        self.viscous_seconds = 0.0
        self._visc_frame, self._visc_A, self._visc_dt = [], {}, None
        mode = self.params.viscosity
        if self.params.nu == 0:  # nothing to treat implicitly
            mode = "explicit"
        if mode == "auto":
            self.implicit = False
            explicit = self.dt_limit()[0]
            self.implicit = True
            self.implicit = explicit < AUTO_IMPLICIT_RATIO * self.dt_limit()[0]
        else:
            self.implicit = mode == "implicit"
        self.viscosity = "implicit" if self.implicit else "explicit"
        if self.implicit:
            self._lap_u = wp.zeros(self.n, dtype=self.particles.dtype, device=self.particles.device)
            self._visc_b = wp.zeros(self.n, dtype=wp.float64, device=self.particles.device)
            self._visc_x0 = wp.zeros(self.n, dtype=wp.float64, device=self.particles.device)

    def _viscous_matrix(self, c: str, dt: float):
        """``I - theta dt nu L`` with the boundary rows of velocity component ``c`` (its Robin rows
        ``a u + b du/dn``), assembled once per dt; components with the same rows share one."""
        if dt != self._visc_dt:
            self._visc_A, self._visc_dt = {}, dt
        m = self.bcs.merged(c)
        rows, a, b = ((m[k].numpy() for k in ("rows", "a", "b")) if m else (np.zeros(0, np.int32),) * 3)
        key = (rows.tobytes(), np.asarray(a, np.float64).tobytes(), np.asarray(b, np.float64).tobytes())
        if key not in self._visc_A:
            weights, nu = self._viscous_weights()
            A = linear.assemble(self.op, laplacian=-self.params.viscous_theta * dt * nu, diagonal=1.0,
                                bc_rows=rows, bc_a=np.asarray(a, np.float64), bc_b=np.asarray(b, np.float64),
                                weights=weights)
            # Jacobi, built once with it (a rank of a decomposed run: 1 / diag on its owned rows)
            M = (linear.make_preconditioner(A, "diag") if self._split_sys is None
                 else self._owned_jacobi(A, self._split_sys["own"]))
            self._visc_A[key] = (A, M)
        return (*self._visc_A[key], m)

    def _viscous_weights(self):
        """``(weights, nu)`` of the viscous operator ``nu L``: the operator's own Laplacian (None)
        and the kinematic viscosity (a model with several viscosities gives its pairwise rows)."""
        return None, self.params.nu

    def _viscous_explicit(self, y0, comp: str, out) -> float:
        """``out = L U^n`` of component ``comp`` of the state ``y0``, and the factor nu of the
        explicit part ``(1 - theta) dt nu L U^n`` (the same operator as :meth:`_viscous_weights`)."""
        self.laplacian(self.views(y0)[comp], out)
        return self.params.nu

    def _viscous_solve(self, y0, y, dt: float, t1):
        """The implicit viscous step, in place on ``y`` (``U^n + dt AB(N)`` without the viscous
        term): ``(I - theta dt nu L) U* = y + (1 - theta) dt nu L U^n - dt grad p^n`` (the pressure
        gradient here for the incremental forms), boundary rows ``a U* + b dU*/dn = g(t1)``; one
        solve per component warm-started from ``U^n`` (``y0``, the current state)."""
        p, op, prm = self.particles, self.op, self.params
        n, dev = self.n, p.device
        views, old = self.views(y), self.views(y0)
        if self.projection != "standard":
            head = [*op.rows(), op.columns[KS.GRAD_X], p.dim]
            self._subtract_pressure_gradient(head, views["pressure"], dt, self._components(views))
        self.bcs.apply(t1, views)  # the boundary values g at t1
        for comp in self.vel:
            A, M, m = self._viscous_matrix(comp, dt)
            nu = self._viscous_explicit(y0, comp, self._lap_u)
            c = wp.float64((1.0 - prm.viscous_theta) * dt * nu)
            launch(KN.viscous_rhs, n, [views[comp], self._lap_u, c, self._visc_b], dev)
            if m is not None:
                launch(KN.scatter_rows64, m["n"], [m["rows"], m["g"], self._visc_b], dev)
            S = self._split_sys
            if S is None:
                bn = float(wp.utils.array_inner(self._visc_b, self._visc_b))
            else:  # a rank of a decomposed run: its owned rows, |b| over all ranks
                b_own = np.where(S["own"], self._visc_b.numpy(), 0.0)
                bn = float(self._reduce(np.array([b_own @ b_own]), "sum")[0])
            if not math.isfinite(bn):
                raise NonFiniteError(f"navier_stokes: the velocity became NaN or infinite by the viscous solve of step "
                                     f"{self.steps + 1} (t = {self.t:.6g} s): the explicit advection was unstable (dt "
                                     "beyond its limit with time.force_dt, or it needs more physics.upwind)")
            launch(KN.viscous_rhs, n, [old[comp], old[comp], wp.float64(0.0), self._visc_x0], dev)
            x = info = None
            if S is not None:  # the distributed Krylov solve over the ranks' rows, GMRES where BiCGSTAB fails
                xs, info = distributed.solve(lambda v, A=A: self._split_product(A, v), lambda v: self._reduce(v, "sum"),
                                             S["own"].astype(np.float64), b_own,
                                             np.where(S["own"], self._visc_x0.numpy(), 0.0), M,
                                             methods=("bicgstab", "gmres"), tol=prm.viscous_tol,
                                             maxiter=prm.maxiter or 5000, b_norm=math.sqrt(bn))
                if info.converged:
                    x = wp.array(self._split_refresh(xs), dtype=wp.float64, device=dev)
            for method in ("bicgstab", "gmres") if S is None else ():
                try:
                    x, info = linear.solve(A, self._visc_b, self._visc_x0, method=method, preconditioner=M,
                                           tol=prm.viscous_tol, maxiter=prm.maxiter or 5000, check=False, check_every=2)
                except NonFiniteError:  # a breakdown: GMRES next
                    info = None
                if info is not None and info.converged:
                    break
            if info is None or not info.converged:
                raise ConvergenceError(f"navier_stokes: the viscous solve of {comp!r} failed at step {self.steps + 1} "
                                       f"(t = {self.t:.6g} s)" + (f": {linear._failure_message(info)}" if info else "")
                                       + "; raise physics.viscous_tol or physics.maxiter", info)
            launch(KN.copy_from64, n, [x, views[comp]], dev)
            self._visc_frame.append(info.iterations)
            self.viscous_solves += 1
            self.viscous_iterations += info.iterations
            self.viscous_seconds += info.time_s

    # ------------------------------------------------------------------ time step
    def _gradient_weights(self):
        """``(rows, a)``: the row of each stored neighbour entry and its gradient weights a_k (N_pairs, dim)."""
        c, dim = self.op.columns[KS.GRAD_X], self.particles.dim
        off = self.neighbors.offsets.numpy()
        rows = np.repeat(np.arange(self.n), np.diff(off))
        return rows, self.op.W.numpy().astype(np.float64)[: rows.size, c:c + dim]

    def upwind_alphas(self) -> tuple[wp.array, wp.array]:
        """Per point ``(alpha_i, beta_i)`` of the upwind term (:mod:`pntwrks_warp.kernels.navier_stokes`):
        ``physics.upwind`` for both, except where the diagonal of the point's row of the linear
        transport operator ``-V . grad`` could be positive, ``V_i . sum_k a_k > alpha sum_k |V_i .
        a_k|`` for some direction of V (checked for 64 directions in 2D, 200 in 3D: the velocity
        changes in time, unlike the level-set model's fixed field). There alpha is raised to the
        largest such ratio (at most 1, since ``|V . sum a_k| <= sum |V . a_k|``) and the
        reconstruction dropped (``beta = 0``: first-order upwinding at that point), which makes
        the diagonal <= 0 for every sampled direction. On lattices no point is raised (``sum_k a_k
        = 0``); on jittered and scattered points it is what kept the Re 1000 cavity bounded."""
        if self._alpha is None:
            prm, n, dim = self.params, self.n, self.particles.dim
            alpha = np.full(n, prm.upwind)
            beta = alpha.copy()
            if prm.upwind > 0 and n:
                rows, a = self._gradient_weights()
                S = np.stack([np.bincount(rows, a[:, k], n) for k in range(dim)], axis=1)
                if dim == 2:
                    th = np.linspace(0.0, np.pi, 64, endpoint=False)  # +-d give the same ratio
                    dirs = np.stack([np.cos(th), np.sin(th)], axis=1)
                else:  # Fibonacci sphere (half of it suffices, the ratio is even in d)
                    k = np.arange(200) + 0.5
                    z, phi = 1.0 - k / 200.0, np.pi * (1 + 5**0.5) * k
                    r = np.sqrt(1 - z * z)
                    dirs = np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1)
                ratio = np.zeros(n)
                for d in dirs:
                    den = np.bincount(rows, np.abs(a @ d), n)
                    ratio = np.maximum(ratio, np.abs(S @ d) / np.maximum(den, 1e-300))
                bad = ratio > prm.upwind * (1 + 1e-12)
                alpha[bad], beta[bad] = ratio[bad], 0.0
                self.upwind_raised = int(bad.sum())
            dev, dt = self.particles.device, self.particles.dtype
            self._alpha = (wp.array(alpha, dtype=dt, device=dev), wp.array(beta, dtype=dt, device=dev))
            self._alpha_np = alpha
        return self._alpha

    def upwind_rate(self) -> float:
        """Bound [1/s] on the upwind dissipation's rate: ``3 V max_i alpha_i sum_k |a_k|`` over the
        points whose velocity is integrated (the factor 3 as in :meth:`~pntwrks_warp.models.levelset.ModelLevelSet.upwind_rate`)."""
        if not self.n or self.params.upwind == 0:
            return 0.0
        rows, a = self._gradient_weights()
        sa = np.bincount(rows, np.linalg.norm(a, axis=1), self.n)
        self.upwind_alphas()
        free = (self._kind_np == _INTERIOR) & self.integrated()  # boundary (and halo) rows are not integrated
        return 3.0 * self._vscale * float((self._alpha_np * sa)[free].max()) if free.any() else 0.0

    def rates(self):
        nu, nu_what = self._viscous_rate_nu()
        scal = [(d, f"diffusivity of {c} = {d:g} m^2/s") for c, d in getattr(self, "_diff", {}).items()]
        if self.implicit:  # Crank-Nicolson viscosity: the scalars' diffusion and the upwind term stay explicit
            terms, tail = scal, f"upwind alpha = {self.params.upwind:g} (viscosity implicit)"
        else:
            terms, tail = [(nu, nu_what), *scal], f"upwind alpha = {self.params.upwind:g}"
        diff, what = max(terms, key=lambda e: e[0]) if terms else (0.0, "")
        real = diff * self.laplacian_radius() + self.upwind_rate()
        what = f"{what} + {tail}" if terms else tail
        out = {}
        if real > 0:
            out["real"] = (real, what)
        if self._vscale > 0:
            out["speed"] = (self._vscale, f"advection by {self._vscale_src}:")
        return out

    def _unstable_cause(self) -> str:
        """Why the velocity grew, in words, for the error messages of the watches."""
        lim = getattr(self, "_step_limit", None)
        if lim is not None and lim[0] > lim[1] * (1 + 1e-9):
            return (f"dt = {lim[0]:.4g} s is {lim[0] / lim[1]:.3g}x the stability limit {lim[1]:.4g} s ({lim[2]}), run "
                    "with time.force_dt = true")
        return self._within_limit_cause()

    def _within_limit_cause(self) -> str:
        """:meth:`_unstable_cause` where dt was within its limit (the models' suspects differ)."""
        if self.projection in ("incremental", "rotational"):
            return (f"dt is within the stability limit, and the {self.projection} pressure correction can be unstable "
                    "on irregular points or at walls at any dt (its pressure iteration p += phi amplifies where the "
                    "compact Laplacian and div grad differ: module docstring); use physics.projection = 'standard', "
                    "or more physics.upwind if the advection is the cause")
        return "dt is within the stability limit: the advection needs more physics.upwind on these points"

    def _unforced(self) -> bool:
        """No body force and every boundary value zero and constant in time: the kinetic energy
        can only decay (dKE/dt = -nu ||grad U||^2 for no-slip/free-slip walls and periodic axes)."""
        if any(self.params.force or []):
            return False
        return all(not g["expr"].uses_time and not np.any(g["g"].numpy()) for g in self.bcs.groups)

    def check(self) -> None:
        """The base checks, and: the speed stays below twice the velocity scale the time step was
        chosen for (beyond it the CFL number is more than twice time.cfl); in a flow without
        forcing or moving boundaries (:meth:`_unforced`) the kinetic energy does not grow by more
        than 1 % from one check to the next (it can only decay)."""
        ke = unforced = None
        if self._split_sys is not None:  # a rank (checks run on every rank at once): the energy of all ranks (a slab's
            red = self._reduce  # may grow as the flow crosses the cuts; the lid may lie on another rank), reduced
            if self._ke_check is None:  # first, so that a rank raising below leaves no other waiting
                unforced = not red(not self._unforced(), "or")
            if self._ke_check or unforced:
                ke = red(self.energy(), "sum")
        super().check()
        s = float(self.speed().max()) if self.n else 0.0
        if self._vscale > 0 and s > 2.0 * self._vscale:
            raise StabilityError(f"{self.name}: max |U| = {s:.4g} m/s at step {self.steps} (t = {self.t:.6g} s) is "
                                 f"more than twice the velocity scale {self._vscale:.4g} m/s the time step was chosen "
                                 f"for; set physics.velocity_scale to the speed the flow reaches, or, if it should "
                                 f"not, likely cause: {self._unstable_cause()}")
        if self._ke_check is None:
            if unforced is None:
                unforced = self._unforced()
            self._ke_check = (self.steps, self.t, self.energy() if ke is None else ke) if unforced else False
        elif self._ke_check:
            step0, t0, ke0 = self._ke_check
            ke = self.energy() if ke is None else ke
            if ke > ke0 * 1.01 + 1e-9 * self.initial["kinetic_energy"] and self.steps > step0:  # (not round-off)
                raise StabilityError(f"navier_stokes: the kinetic energy grew from {ke0:.4g} at step {step0} (t = {t0:.6g} "
                                     f"s) to {ke:.4g} at step {self.steps} (t = {self.t:.6g} s) in a flow without forcing "
                                     f"or moving boundaries, where it can only decay; likely cause: "
                                     f"{self._unstable_cause()}")
            self._ke_check = (self.steps, self.t, min(ke, ke0))

    def graph_blockers(self):
        return [*super().graph_blockers(), "the pressure solve (Krylov iterations with host-side convergence checks)"]

    # ------------------------------------------------------------------ outputs
    def _velocity(self) -> np.ndarray:
        y = self.integrator.y.numpy().reshape(len(self.fields), self.n)
        return y[: len(self.vel)].T.copy()

    def speed(self) -> np.ndarray:
        return np.linalg.norm(self._velocity().astype(np.float64), axis=1)

    def _velocity_gradients(self):
        st = self.state
        return [self.gradient(st[c], g).numpy()[:, : self.particles.dim] for c, g in zip(self.vel, self._g)]

    def divergence(self) -> np.ndarray:
        """div U at the points [1/s] (internal order), with the gradient weights of the projection."""
        g = self._velocity_gradients()
        return sum(g[a][:, a] for a in range(self.particles.dim))

    def vorticity(self) -> np.ndarray:
        """curl U [1/s]: 2D the scalar dv/dx - du/dy, 3D the vector (internal order)."""
        g = self._velocity_gradients()
        if self.particles.dim == 2:
            return g[1][:, 0] - g[0][:, 1]
        return np.stack([g[2][:, 1] - g[1][:, 2], g[0][:, 2] - g[2][:, 0], g[1][:, 0] - g[0][:, 1]], axis=1)

    def derived_field(self, name):
        if name == "velocity":
            return self._velocity()
        if name == "speed":
            return self.speed().astype(self._velocity().dtype)
        if name == "vorticity":
            return self.vorticity()
        if name == "divergence":
            return self.divergence()
        raise KeyError(name)

    def energy(self):
        """Kinetic energy per unit density ``1/2 sum_i V_i |U_i|^2`` [m^(dim+2)/s^2] (a rank of a
        decomposed run: over its owned points; :meth:`check` sums the ranks')."""
        u = self._velocity().astype(np.float64)
        e = self.particles.volume.numpy().astype(np.float64) * (u * u).sum(axis=1)
        return 0.5 * float((e if self._split_sys is None else e[self._split_sys["own"]]).sum())

    def diagnostics(self):
        d = super().diagnostics()
        if not hasattr(self, "_frame"):  # the base class's call, before the model is complete
            return d
        vol = self.particles.volume.numpy().astype(np.float64)
        s = self.speed()
        div = np.abs(self.divergence()) if self.n else np.zeros(1)
        pr = self.state["pressure"].numpy().astype(np.float64)
        d["kinetic_energy"] = d["energy"]
        d["max_speed"] = float(s.max()) if self.n else 0.0
        d["max_divergence"] = float(div.max())
        d["divergence_relative"] = float(div.max()) * self.h / max(d["max_speed"], 1e-300)  # max |div U| h / max |U|
        d["cfl"] = d["max_speed"] * (self.dt_used or 0.0) / self.h
        d["mean_pressure"] = float((vol * pr).sum() / vol.sum()) if self.n else 0.0
        fr = self._frame
        if fr:
            it = [f[0] for f in fr]
            d["pressure_iterations"] = int(it[-1])
            d["pressure_iterations_max"] = int(max(it))
            d["pressure_iterations_mean"] = float(np.mean(it))
            d["pressure_residual"] = float(fr[-1][1])
            d["pressure_residual_max"] = float(max(f[1] for f in fr))
            if self.bordered:
                d["pressure_compatibility"] = float(fr[-1][2])
        d["pressure_solves"] = self.solves
        self._frame = []
        if self.implicit and self._visc_frame:
            d["viscous_iterations_max"] = int(max(self._visc_frame))
            d["viscous_iterations_mean"] = float(np.mean(self._visc_frame))
            self._visc_frame = []
        d.update(self.heat_diagnostics())
        return d

    def summary(self):
        out = super().summary()
        out["pressure_solve"] = {"solves": self.solves, "iterations": self.solve_iterations,
                                 "iterations_mean": self.solve_iterations / max(self.solves, 1),
                                 "seconds": self.solve_seconds, "method": self.solver, "switched_to_gmres": self.solver_switched,
                                 "preconditioner": self.params.preconditioner, "bordered": self.bordered,
                                 "projection": self.projection}
        out["upwind_raised_points"] = self.upwind_raised
        for k in ("nusselt_hot", "nusselt_cold"):
            if k in out["final"]:
                out[k] = out["final"][k]
        out["viscosity"] = self.viscosity
        if self.implicit:
            out["viscous_solve"] = {"solves": self.viscous_solves, "iterations": self.viscous_iterations,
                                    "iterations_mean": self.viscous_iterations / max(self.viscous_solves, 1),
                                    "seconds": self.viscous_seconds}
        return out

    # ------------------------------------------------------------------ restart
    def restart_state(self):
        arrays, attrs = super().restart_state()
        arrays["phi"] = self._phi.numpy()
        return arrays, attrs

    def load_restart(self, arrays, attrs):
        super().load_restart(arrays, attrs)
        self._phi.assign(arrays["phi"])

    def load_state(self, fields, t, dt, steps):
        fields = dict(fields)
        if "velocity" in fields:  # the written output: split it into the state's components
            vel = np.asarray(fields["velocity"])
            for a, c in enumerate(self.vel):
                fields.setdefault(c, vel[:, a])
        missing = [f for f in self.fields if f not in fields]
        if missing:
            raise OutputError(f"the frame lacks {missing} (output.fields needs 'velocity' and 'pressure', and the "
                              "transported scalars, for a navier_stokes run to be continued from it)")
        super().load_state(fields, t, dt, steps)
        self._phi.zero_()
