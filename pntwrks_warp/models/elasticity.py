"""Linear elasticity (Navier-Cauchy, small strain) on fixed reference points with GFDM operators::

    rho u_tt = (lam + mu) grad(div u) + mu lap u + b - rho c u_t

u the displacement [m], b the body force [N/m^3] (``physics.body_force``), c the damping rate
[1/s] (``physics.damping``, 0 by default: for dynamic relaxation to a quasi-static state),
mu = E / (2 (1 + nu)), lam = E nu / ((1 + nu)(1 - 2 nu)) from ``physics.E``, ``physics.nu``.
2D is plane strain (``physics.plane = "strain"``) or plane stress (``"stress"``: lam replaced
by lam* = 2 lam mu / (lam + 2 mu), sigma_zz = 0); 3D is the full equation. One code path: the
second derivatives are the operator's Hessian weights (``operator.method = "gfdm"``, order 2),
the mixed ones included, applied in one fused kernel (:mod:`pntwrks_warp.kernels.elasticity`).

State: the displacement components ``ux, uy (, uz)`` [m] and velocities ``vx, vy (, vz)`` [m/s]
(``[initial]`` sets any of them as numbers or expressions). Outputs: ``displacement`` and
``velocity`` ((N, dim)), ``stress`` ((N, 3) in 2D: s_xx, s_yy, s_xy; (N, 6) in 3D: s_xx, s_yy,
s_zz, s_yz, s_xz, s_xy [Pa]), ``von_mises`` [Pa] (plane strain with s_zz = lam (e_xx + e_yy)),
``strain_energy`` density [J/m^3]. The points written to HDF5 and USD are the deformed ones,
x0 + u (:meth:`ModelElasticity.output_positions`).

Boundary conditions (``[[boundary]]``, per displacement component, on boundary points with
normals: ``particles.boundary = true``): ``type = "dirichlet"`` on ``field = "ux"`` prescribes
u_x (clamped: 0), ``type = "neumann"`` on ``field = "ux"`` prescribes the traction component
``(sigma . n)_x = value`` [Pa] (expressions may use the normal nx, ny, nz). A boundary point's
components without a condition are traction-free. Traction rows are collocated: the boundary
point's displacement solves ``sigma(u) n = t`` with the stress from the GFDM gradient rows and
the neighbours held (a dim x dim solve per point, ``d t / d u_i`` known in closed form), swept
``physics.sweeps`` times per step (Jacobi, as :mod:`pntwrks_warp.boundary` does for scalar
Neumann rows; damped by ``physics.relax`` in 3D); the diagnostics report the traction residual
left (``traction_residual``). The sweeps are most of a step's launches: on the plate at H/6, 8
sweeps change the period by 4e-4 from 16, 4 by 1.5 %, and 2 blow up.

Time integration (``physics.solver = "dynamic"``): velocity Verlet (kick-drift-kick, symplectic
without damping; the damping term is explicit in the first kick, implicit in the second)::

    v' = v^n + dt/2 (a^n - c v^n);   u^{n+1} = u^n + dt v';   (boundary rows imposed)
    v^{n+1} = (v' + dt/2 a^{n+1}) / (1 + c dt/2)

one acceleration evaluation per step. Stable for omega_max dt <= 2 (omega_max^2 the largest
|eigenvalue| of the discrete elastic operator with the boundary rows held, measured once by
power iteration; of order (c_p / h)^2 times the Laplacian stencil's radius, c_p = sqrt((lam +
2 mu) / rho) the P-wave speed): :meth:`ModelElasticity.dt_limit` states it in both forms, a
``time.dt`` beyond it is refused (``time.force_dt`` runs it with the growth watch of
:class:`~pntwrks_warp.models.field.FieldModel`). ``physics.solver = "static"`` instead assembles
the equilibrium system ``(lam + mu) grad div u + mu lap u = -b`` with its boundary rows in float64
(``warp.sparse``) and solves it once with :func:`pntwrks_warp.linear.solve` (BiCGSTAB, GMRES if
it fails), like the poisson model; the run then writes that solution (decomposed: by the
distributed Krylov solve, :meth:`ModelElasticity._solve_split`, Jacobi or no preconditioner).

Stiffness-proportional (Rayleigh) damping, ``physics.rayleigh_beta`` = beta: the acceleration
is taken of ``u + beta u_t``, which damps a mode of frequency omega at the rate beta omega^2 / 2.
It is on by default because the collocated operator with its traction rows is not symmetric: on
the Gray-Monaghan-Swift plate at H/h = 4 a dense eigen-decomposition of u -> a(u) (boundary rows
eliminated) has no eigenvalue of positive real part but complex pairs (e.g. -1.29e8 +- 1.49e6 i
1/s^2) whose modes grow at Re sqrt(lambda) = 65 1/s in undamped Verlet: with beta = 0 the run
blows up within a period. With beta the modes solve s^2 - lam beta s - lam = 0; the exact
semi-discrete growth rate max Re s (``benchmarks/bench_elasticity.py --modes``) is 65, 177, 179
1/s at H/h = 4, 6, 8 without it, and negative (every mode decays) with the default beta = 0.1 x
2 / omega_max (about 0.1 dt) and with a quarter of it; a tenth of it leaves a growing mode at
H/6. The first bending mode (omega = 24.7 1/s) then loses 4 pi zeta = 0.23 % of its energy a
period at H/4 (zeta = beta omega / 2; beta shrinks with h).
The explicit damping term shrinks the Verlet limit to 2 (sqrt(1 + z^2) - z) / omega_max,
z = beta omega_max / 2. An unforced run whose total energy exceeds 1.5x its start is stopped
(:meth:`ModelElasticity.check`).

Plate with a hole (``physics.hole_radius``, ``hole_center``): the points are made by
:func:`make_particles`: the domain box minus a disc, the box faces' lattice points outside the
disc, the circle's points (tag ``hole``, normals into the hole) at arc spacing about h, interior
points by ``particles.method`` (lattice or jittered).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Optional

import numpy as np
import warp as wp
import warp.sparse as wsp

from .. import linear
from ..config import from_dict, spec
from ..errors import ConvergenceError, InvalidSceneError, NonFiniteError, StabilityError
from ..geometry import Box, SDFShape, generate
from ..kernels import elasticity as KEL
from ..kernels import expr as KE
from ..kernels import fields as KF
from ..kernels import stencil as KS
from ..particles import Domain, ParticleSet
from ..runtime import launch
from .field import FieldModel, spectral_radius

__all__ = ["ElasticityParams", "ModelElasticity", "make_particles", "lame"]

ENERGY_GROWTH = 1.5  # an unforced run whose energy exceeds this x its start is stopped (measured: +1 % swings)
VERLET_LIMIT = 2.0  # velocity Verlet / leapfrog on u'' = -omega^2 u is stable for omega dt <= 2


def lame(E: float, nu: float, plane: str, dim: int) -> tuple[float, float]:
    """(lam, mu) [Pa] of the equation solved: plane stress (2D) takes lam* = 2 lam mu / (lam + 2 mu)."""
    mu = E / (2.0 * (1.0 + nu))
    lam = E * nu / ((1.0 + nu) * (1.0 - 2.0 * nu))
    if dim == 2 and plane == "stress":
        lam = 2.0 * lam * mu / (lam + 2.0 * mu)
    return lam, mu


@dataclass
class ElasticityParams:
    E: float = spec(1.0e6, gt=0.0, doc="Young's modulus E [Pa]")
    nu: float = spec(0.3, doc="Poisson's ratio nu [-], -1 < nu < 0.5")
    rho: float = spec(1000.0, gt=0.0, doc="mass density rho [kg/m^3] of the equation of motion")
    plane: str = spec("strain", choices=("strain", "stress"), doc="2D: plane strain (e_zz = 0) or plane stress "
                      "(s_zz = 0, lam* = 2 lam mu / (lam + 2 mu)); 3D scenes must leave it out")
    damping: float = spec(0.0, min=0.0, doc="damping rate c [1/s] of the term -rho c u_t (dynamic relaxation to a "
                          "quasi-static state; 0: undamped, energy-conserving)")
    rayleigh_beta: Optional[float] = spec(None, min=0.0, doc="stiffness-proportional (Rayleigh) damping beta [s]: the "  # noqa: UP045
                                          "acceleration is taken of u + beta u_t, damping a mode of frequency omega at "
                                          "the rate beta omega^2 / 2; default 0.1 x (2 / omega_max), which damps the "
                                          "collocation operator's spurious growing modes (module docstring); 0: off")
    body_force: Optional[list[float]] = spec(None, length=(2, 3), doc="body force b [N/m^3], one value per axis "  # noqa: UP045
                                             "(gravity: rho g); default 0")
    solver: str = spec("dynamic", choices=("dynamic", "static"), doc="'dynamic': velocity Verlet in time; 'static': "
                       "one float64 sparse solve of the equilibrium (lam + mu) grad div u + mu lap u = -b")
    relax: Optional[float] = spec(None, gt=0.0, max=1.0, doc="relaxation factor of the traction rows' Jacobi "  # noqa: UP045
                                  "sweeps; default 1 (plain Jacobi) in 2D, 0.6 in 3D (measured: plain Jacobi stagnated on "
                                  "a 3D box's faces, 0.5-0.7 converged)")
    sweeps: int = spec(8, min=1, max=1000, doc="Jacobi sweeps per step of the traction (Neumann) rows' point solves "
                       "(measured on the plate at H/6: period 0.9895 x theory with 8, 0.9899 with 16, 1.004 with 4; "
                       "2 blew up)")
    preconditioner: str = spec("diag", choices=("diag", "amg", "none"), doc="solver = 'static': Krylov "
                               "preconditioner (Jacobi, smoothed-aggregation multigrid, or none)")
    tol: float = spec(1e-10, gt=0.0, max=0.1, doc="solver = 'static': relative tolerance on the true residual")
    maxiter: Optional[int] = spec(None, min=1, doc="solver = 'static': iteration limit (default 20000)")  # noqa: UP045
    hole_radius: Optional[float] = spec(None, gt=0.0, doc="radius [m] of a circular hole cut from the domain box "  # noqa: UP045
                                        "(its points tagged 'hole'); default none")
    hole_center: Optional[list[float]] = spec(None, length=(2, 3), doc="centre [m] of the hole; default the domain "  # noqa: UP045
                                              "centre")


def make_particles(scene, device, dtype) -> ParticleSet:
    """The scene's points (:func:`pntwrks_warp.simulation.scene_particles`), or with
    ``physics.hole_radius`` the box minus the disc (module docstring)."""
    from ..simulation import scene_particles

    prm = from_dict(ElasticityParams, scene.physics or {}, "physics")
    if prm.hole_radius is None:
        if prm.hole_center is not None:
            raise InvalidSceneError("physics.hole_center is given without physics.hole_radius")
        return scene_particles(scene, device, dtype)
    d, sp = scene.domain, scene.particles
    dim, h, a = scene.scene.dim, sp.spacing, prm.hole_radius
    if dim != 2:
        raise InvalidSceneError("physics.hole_radius: the plate with a hole is 2D (scene.dim = 2)")
    if sp.method == "scattered" or sp.shape != "box" or not sp.boundary or any(d.periodic or []):
        raise InvalidSceneError("physics.hole_radius: the plate with a hole needs particles.shape = 'box', method "
                                "'lattice' or 'jittered', boundary = true and no periodic axis")
    lo, hi = np.asarray(d.lo, float), np.asarray(d.hi, float)
    c = np.asarray(prm.hole_center if prm.hole_center is not None else 0.5 * (lo + hi), float)
    if len(c) != dim:
        raise InvalidSceneError(f"physics.hole_center: {len(c)} values for a {dim}D scene")
    if a < 2 * h:
        raise InvalidSceneError(f"physics.hole_radius = {a:g} m is below 2 particles.spacing ({2 * h:g} m)")
    box = generate(Box(lo, hi), h, method="lattice", boundary=True)
    keep = (box.tags != 0) & (np.linalg.norm(box.points - c, axis=1) >= a + 0.5 * h)
    bp, bn, bt = box.points[keep], box.normals[keep], box.tags[keep]
    m = 4 * max(2, int(math.ceil(0.5 * math.pi * a / h)))  # a multiple of 4: points at 0, 90, 180, 270 degrees
    th = 2 * math.pi * np.arange(m) / m
    circ = c + a * np.stack([np.cos(th), np.sin(th)], axis=1)
    # arc points on a face (the hole's centre on a symmetry face) count as inside: tolerance 1e-12
    inside = np.all((circ >= lo - 1e-12 * (hi - lo)) & (circ <= hi + 1e-12 * (hi - lo)), axis=1)
    circ = np.clip(circ[inside], lo, hi)
    cn = -(circ - c) / a
    hole_tag = int(max(box.tag_names.values())) + 1

    def sdf(x):
        return np.maximum(Box(lo, hi).sdf(x), a - np.linalg.norm(x - c, axis=1))

    inner = generate(SDFShape(sdf, lo, hi), h, method=sp.method, boundary=False, jitter=sp.jitter,
                     seed=scene.scene.seed).points
    pts = np.concatenate([bp, circ, inner])
    return ParticleSet.from_numpy(
        pts, normals=np.concatenate([bn, cn, np.zeros_like(inner)]),
        tags=np.concatenate([bt, np.full(len(circ), hole_tag, np.int32), np.zeros(len(inner), np.int32)]),
        tag_names={**box.tag_names, "hole": hole_tag}, density=sp.density, spacing=h,
        domain=Domain(tuple(d.lo), tuple(d.hi), tuple(d.periodic)), device=device, dtype=dtype)


class ModelElasticity(FieldModel):
    """Linear elasticity on fixed points (module docstring)."""

    name = "elasticity"
    fields = ("ux", "uy", "vx", "vy")  # per instance: ("ux", "uy", "uz", "vx", "vy", "vz") in 3D
    needs = ("gradient", "hessian")
    Params = ElasticityParams
    derived = ("displacement", "velocity", "stress", "von_mises", "strain_energy")
    units = {**FieldModel.units, "ux": "m", "uy": "m", "uz": "m", "vx": "m/s", "vy": "m/s", "vz": "m/s",
             "displacement": "m", "velocity": "m/s", "stress": "Pa", "von_mises": "Pa", "strain_energy": "J/m^3"}
    static_outputs = ("tags",)  # the written points are the deformed ones
    assembles = True
    restart_attrs = ("solved",)
    make_particles = staticmethod(make_particles)
    # Domain decomposition: the step is this model's own velocity Verlet, not the integrator's (the
    # ranks' halo refreshes are calls of split_here's sync inside it); the acceleration and the
    # traction rows read the displacement (and velocity) at the neighbours only: one support of halo.
    own_step = True
    estimates = ("_rho_lap", "_omega2")

    def __init__(self, scene, particles):
        dim = particles.dim
        self.disp = ("ux", "uy", "uz")[:dim]
        self.vel = ("vx", "vy", "vz")[:dim]
        self.fields = (*self.disp, *self.vel)
        if scene.output.fields is None:
            scene.output.fields = ["displacement", "velocity", "stress", "von_mises"]
        self.solved, self.info = False, None
        super().__init__(scene, particles)
        p, prm = self.particles, self.params
        self.lam, self.mu = lame(prm.E, prm.nu, prm.plane, dim)
        # plane strain: s_zz = lam_3d (e_xx + e_yy); plane stress: 0 (and lam is lam*)
        self.lam_zz = lame(prm.E, prm.nu, "strain", 3)[0] if prm.plane == "strain" else 0.0
        self.c_p = math.sqrt((self.lam + 2 * self.mu) / prm.rho)
        for v, what in ((self.lam, "lam"), (self.mu, "mu"), (1.0 / prm.rho, "1 / rho"), (self.lam + self.mu, "lam + mu")):
            self.coefficient(v, f"physics: the Lame parameter {what} from E and nu")
        b = list(prm.body_force or [0.0] * dim)
        self._body = p.x.dtype(*(b + [0.0] * (3 - dim)))
        self.m = dim * self.n
        self.relax = prm.relax if prm.relax is not None else (1.0 if dim == 2 else 0.6)
        self._acc = wp.zeros(self.m, dtype=p.dtype, device=p.device)
        self._omega2 = None
        self._setup_boundary()
        self._constrain(0.0, self.integrator.y)
        self.beta = 0.0
        if prm.solver == "dynamic":
            w = math.sqrt(self.omega2())
            self.beta = prm.rayleigh_beta if prm.rayleigh_beta is not None else (0.1 * VERLET_LIMIT / w if w > 0 else 0.0)
        self._ub = wp.zeros(self.m, dtype=p.dtype, device=p.device) if self.beta > 0 else None
        self._damped_accel(self.integrator.y)
        self._y_prev = wp.clone(self.integrator.y)
        self.initial = self.diagnostics()

    # ------------------------------------------------------------------ set-up
    def check_params(self):
        prm, dim = self.params, self.particles.dim
        if not -1.0 < prm.nu < 0.5:
            raise InvalidSceneError(f"physics.nu = {prm.nu:g}: Poisson's ratio must be in (-1, 0.5) (0.5 is "
                                    "incompressible: lam is infinite; use a fluid model or nu < 0.5)")
        if dim == 3 and "plane" in (self.scene.physics or {}):
            raise InvalidSceneError("physics.plane: plane strain/stress is for 2D scenes; a 3D scene solves the full "
                                    "equations (leave it out)")
        if prm.body_force is not None and len(prm.body_force) != dim:
            raise InvalidSceneError(f"physics.body_force: {len(prm.body_force)} values for a {dim}D scene")
        if self.scene.operator.method != "gfdm" or self.scene.operator.order != 2:
            raise InvalidSceneError(f"operator.method = {self.scene.operator.method!r}, order "
                                    f"{self.scene.operator.order}: elasticity needs the second-order GFDM operator "
                                    "(its Hessian weights give the mixed derivatives of grad div u)")
        d = ElasticityParams()
        if prm.solver == "dynamic":
            for key in ("tol", "maxiter", "preconditioner"):
                if getattr(prm, key) != getattr(d, key):
                    raise InvalidSceneError(f"physics.{key} is used by solver = 'static' only")
        elif prm.damping != 0.0:
            raise InvalidSceneError("physics.damping is used by solver = 'dynamic' only (the static solve has no time)")

    def _setup_boundary(self):
        """Per boundary point: which components are prescribed displacements (bit a of ``dmask``),
        the target values (displacement or traction), the rows swept; refuse what cannot work."""
        p, sc = self.particles, self.scene
        dev = p.device
        tags = p.tags.numpy()
        interior = p.tag_names.get("interior", 0)
        for k, b in enumerate(sc.boundary):
            f = b.field or self.fields[0]
            if f not in self.disp:
                raise InvalidSceneError(f"boundary[{k}].field = {f!r}: elasticity takes conditions on the displacement "
                                        f"components {', '.join(self.disp)} (type 'dirichlet': the displacement, "
                                        "'neumann': the traction component (sigma . n) [Pa])")
            if b.type == "robin":
                raise InvalidSceneError(f"boundary[{k}].type = 'robin': elasticity takes 'dirichlet' (displacement) or "
                                        "'neumann' (traction) conditions")
        rows = np.flatnonzero(tags != interior).astype(np.int32)
        if rows.size == 0 and not all(p.domain.periodic[: p.dim]):
            raise InvalidSceneError("elasticity: the points have no boundary points (particles.boundary = false): the "
                                    "surface needs its own rows (displacement or traction); set particles.boundary = true")
        if rows.size and p.normals is None:
            raise InvalidSceneError("elasticity: boundary points need normals (particles.boundary = true)")
        dmask = np.zeros(self.n, np.int32)
        self._groups = []
        for g in self.bcs.groups:
            comp = self.disp.index(g["field"])
            r = g["rows"].numpy()
            if not g["neumann"]:
                dmask[r] |= 1 << comp
            self._groups.append((g, comp))
        self.has_traction = bool(rows.size) and np.any((dmask[rows] & ((1 << p.dim) - 1)) != (1 << p.dim) - 1)
        self._rows_np = rows
        self._rows = wp.array(rows, dtype=wp.int32, device=dev)
        is_bc = np.zeros(self.n, np.int32)
        is_bc[rows] = 1
        self._is_bc = wp.array(is_bc, dtype=wp.int32, device=dev)
        self._dmask_np = dmask
        self._dmask = wp.array(dmask, dtype=wp.int32, device=dev)
        v3 = p.x.dtype
        self._target = wp.zeros(self.n, dtype=v3, device=dev)
        self._target0 = wp.zeros(self.n, dtype=v3, device=dev)  # homogeneous data (the spectrum)
        self._new = wp.zeros(max(rows.size, 1), dtype=v3, device=dev)
        self._res = wp.zeros(max(rows.size, 1), dtype=p.dtype, device=dev)
        self._normals = p.normals if p.normals is not None else wp.zeros(self.n, dtype=v3, device=dev)
        for g, comp in self._groups:
            launch(KEL.set_target, g["n"], [g["rows"], g["g"], comp, self._target], dev)

    # ------------------------------------------------------------------ terms
    def _comps(self, y, offset=0):
        n = self.n
        c = [y[(offset + a) * n:(offset + a + 1) * n] for a in range(self.particles.dim)]
        return c + [c[0]] * (3 - len(c))

    def _hcols(self):
        c = self.op.columns
        xx = c[KS.D_XX]
        return [xx, c[KS.D_YY], c.get(KS.D_ZZ, xx), c[KS.D_XY], c.get(KS.D_XZ, xx), c.get(KS.D_YZ, xx)]

    def _accel(self, y, acc):
        """``acc`` (dim N values) = the acceleration of the displacement in ``y``; 0 on boundary rows."""
        p = self.particles
        launch(KEL.elastic_acceleration, self.n,
               [*self.op.rows(), *self._hcols(), p.dim, *self._comps(y), self._scalar(self.lam + self.mu),
                self._scalar(self.mu), self._scalar(1.0 / self.params.rho), self._body, self._is_bc,
                *self._comps(acc)], p.device)
        return acc

    def _damped_accel(self, y):
        """``self._acc`` = a(u + beta v) of the state ``y`` (Rayleigh stiffness damping, beta > 0)."""
        if self.beta > 0:
            launch(KEL.shifted_displacement, self.m, [self.m, y, self._scalar(self.beta), self._ub], self.particles.device)
            return self._accel(self._ub, self._acc)
        return self._accel(y, self._acc)

    def _sweep(self, y, target, sweeps: int, sync=None) -> None:
        """Impose the boundary rows on the displacement in ``y`` (targets ``target``); ``sync()``
        (a decomposed run) refreshes the halo rows of ``y`` after every Jacobi sweep, on every rank
        the same number of times (a rank may hold no boundary row)."""
        p = self.particles
        nr = self._rows_np.size
        head = [self._rows, *self.op.rows(), self.op.columns[KS.GRAD_X], p.dim]
        u = self._comps(y)
        for _ in range(sweeps if self.has_traction else 1):
            if nr:
                launch(KEL.traction_rows, nr,
                       [*head, *u, self._normals, self._dmask, target, self._scalar(self.lam), self._scalar(self.mu),
                        self._scalar(self.relax), self._new, self._res], p.device)
                launch(KEL.scatter_displacement, nr, [self._rows, p.dim, self._new, *u], p.device)
            if sync is not None:
                sync()

    def _constrain(self, t, y, sync=None):
        if not hasattr(self, "_groups"):  # the base class's call, before the boundary rows exist
            return
        dev = self.particles.device
        for g, comp in self._groups:
            if g["dx"] is not None:
                g["dx"](t, g["g"])
            elif g["expr"].uses_time:
                g["g"].assign(g["eval"](t))
            else:
                continue
            launch(KEL.set_target, g["n"], [g["rows"], g["g"], comp, self._target], dev)
        self._sweep(y, self._target, self.params.sweeps, sync)

    def rhs(self, t, u, du):  # pragma: no cover - velocity Verlet steps without the AB integrator
        raise NotImplementedError("elasticity steps by velocity Verlet (step)")

    def rates(self):
        return {}

    # ------------------------------------------------------------------ time step
    def omega2(self) -> float:
        """Largest |eigenvalue| [1/s^2] of the discrete elastic operator u -> a(u) on the
        integrated points (boundary rows held by their homogeneous conditions), by power iteration."""
        if self._omega2 is None:
            p = self.particles
            y = wp.zeros(2 * self.m, dtype=p.dtype, device=p.device)
            acc = wp.zeros(self.m, dtype=p.dtype, device=p.device)

            def apply(x):
                wp.copy(y, x, count=self.m)
                self._sweep(y, self._target0, self.params.sweeps)
                return self._accel(y, acc)

            held = np.union1d(self._rows_np, self.skip_rows)  # boundary rows; a rank's halo rows (held at 0)
            mask = (np.arange(p.dim)[:, None] * self.n + held[None, :]).ravel()
            self._omega2 = spectral_radius(apply, self.m, p.device, p.dtype, mask_rows=mask if mask.size else None,
                                           iterations=120, seed=self.scene.scene.seed)
        return self._omega2

    def dt_limit(self):
        if self.params.solver == "static":
            return math.inf, "solver = 'static': one solve, no time step limit"
        w = math.sqrt(self.omega2())
        z = 0.5 * self.beta * w  # damping ratio of the fastest mode: explicit stiffness damping shrinks the limit
        lim = VERLET_LIMIT / w * (math.sqrt(1.0 + z * z) - z) if w > 0 else math.inf
        h = self.particles.spacing
        return lim, (f"velocity Verlet is stable for omega dt <= 2 (sqrt(1 + z^2) - z), omega_max = {w:.4g} 1/s (power "
                     f"iteration on the discrete elastic operator), z = beta omega_max / 2 = {z:.3g} (Rayleigh beta = "
                     f"{self.beta:.3g} s), i.e. dt <= {lim * self.c_p / h:.3g} h / c_p with the P-wave speed c_p = "
                     f"{self.c_p:.4g} m/s and h = {h:.4g} m")

    def step(self, dt: float) -> None:
        integ, p = self.integrator, self.particles
        dt = float(dt)
        dev = p.device
        if getattr(self, "_reload_at", None) is not None:  # load_state's constraint, with the halo refreshes
            self._sync()
            self._constrain(self._reload_at, integ.y, self._sync)
            self._damped_accel(integ.y)
            self._reload_at = None
        y = integ.y
        out = integ._ys[1 - integ._cur]
        if self.params.solver == "static":
            if not self.solved:
                self.solve()
            wp.copy(out, y)
            integ._cur = 1 - integ._cur
        else:
            integ._cur = 1 - integ._cur  # out is integ.y from here on: what a decomposed run's sync refreshes
            s, c = self._scalar, self._scalar(self.params.damping)
            sync = self._sync  # decomposed: the halo rows of out from their owners, before every read at neighbours
            bv = [self._rows, self.n, p.dim, y, out, s(1.0 / dt)]
            launch(KEL.verlet_drift, self.m, [self.m, y, self._acc, s(dt), c, out], dev)
            if sync is not None:
                sync()
            self._constrain(integ._at(dt), out, sync)
            launch(KEL.boundary_velocity, self._rows_np.size, bv, dev)
            if sync is not None:
                sync()
            self._damped_accel(out)
            launch(KEL.verlet_kick, self.m, [self.m, self._acc, s(dt), c, out], dev)
            launch(KEL.boundary_velocity, self._rows_np.size, bv, dev)
            if sync is not None:
                sync()
        integ.steps += 1
        integ._t += dt
        wp.launch(KE.advance_time, dim=1, inputs=[integ._t_dev, wp.float64(dt), integ.steps_dev], device=dev)
        self._y_prev = y
        self.steps += 1
        self.dt_used = dt
        self._watch()

    def _unforced(self) -> bool:
        """No body force, every boundary value constant in time and every traction zero: the energy
        cannot grow (it is conserved without damping, decays with it; a constant traction does work
        on the moving boundary). (A rank of a decomposed run: of all ranks.)"""
        if getattr(self, "_unforced_all", None) is not None:
            return self._unforced_all
        return (not any(self.params.body_force or []) and not any(g["expr"].uses_time for g, _ in self._groups)
                and not any(g["neumann"] and np.any(g["g"].numpy() != 0) for g, _ in self._groups))

    def check(self) -> None:
        """The base checks (NaN, blow-up, the growth watch beyond the limit), and: an unforced run's
        total energy stays below ``ENERGY_GROWTH`` x its initial value (in a decomposed run the
        energy of all ranks: a collective, taken first so that every rank joins it)."""
        e0 = self.initial.get("energy") or 0.0
        watch = self.params.solver == "dynamic" and e0 > 0 and self._unforced()
        e = self.energy() if watch else None
        try:
            super().check()
        except NonFiniteError as e:
            if self.beta == 0 and self.params.solver == "dynamic":
                raise NonFiniteError(f"{e}. With physics.rayleigh_beta = 0 the collocated operator's complex "
                                     "eigenvalue pairs grow at any dt (module docstring): leave rayleigh_beta at its "
                                     "default") from None
            raise
        if watch:
            if not e <= ENERGY_GROWTH * e0:
                lim, what = self.dt_limit()
                dt = self.dt_used or 0.0
                cause = (f"dt = {dt:.4g} s is {dt / lim:.3g}x the stability limit {lim:.4g} s ({what}), run with "
                         "time.force_dt = true" if dt > lim * (1 + 1e-9) else
                         f"dt is within the stability limit, so the operator has growing modes (physics.rayleigh_beta "
                         f"= {self.beta:.3g} s is too small for these points)")
                raise StabilityError(f"elasticity: the total energy grew from {e0:.4g} J to {e:.4g} J by step "
                                     f"{self.steps} (t = {self.t:.6g} s) without forcing, where it can only stay or "
                                     f"decay; likely cause: {cause}")

    def graph_blockers(self):
        out = super().graph_blockers()
        if self.params.solver == "static":
            out.append("a static solve (one linear solve on the host side, not time steps)")
        return out

    # ------------------------------------------------------------------ static solve
    def assemble(self):
        """The static system ``A u = b`` (float64 ``BsrMatrix`` of 1x1 blocks, dim N unknowns in
        the state's order) and its right-hand side."""
        p, op, nl = self.particles, self.op, self.neighbors
        dev, dim, n = p.device, p.dim, self.n
        nnz = nl.nnz
        size = dim * dim * (nnz + n)
        rows = wp.empty(size, dtype=wp.int32, device=dev)
        cols = wp.empty(size, dtype=wp.int32, device=dev)
        vals = wp.empty(size, dtype=wp.float64, device=dev)
        W64, Ws64 = op.weights64()
        nrm = wp.array(self._normals.numpy().astype(np.float64), dtype=wp.vec3d, device=dev)
        launch(KEL.assemble_elastic, n, [n, nnz, nl.offsets, nl.indices, W64, Ws64, op.columns[KS.GRAD_X],
                                         *self._hcols(), dim, wp.float64(self.lam), wp.float64(self.mu), self._is_bc,
                                         self._dmask, nrm, rows, cols, vals], dev)
        A = wsp.bsr_from_triplets(dim * n, dim * n, rows, cols, vals, prune_numerical_zeros=True)
        b = np.zeros((dim, n))
        b[:] = -np.asarray(list(self._body))[:dim, None]
        tgt = self._target.numpy().astype(np.float64)
        r = self._rows_np
        b[:, r] = tgt[r, :dim].T
        return A, wp.array(b.ravel(), dtype=wp.float64, device=dev)

    def solve(self):
        """Assemble and solve the static problem; the displacement goes into the state."""
        A, b = self.assemble()
        prm = self.params
        x0 = self.integrator.y.numpy()[: self.m].astype(np.float64)
        info = None
        if self._sync is not None:  # a rank of a decomposed run: the distributed solve over the ranks' rows
            x, info = self._solve_split(A, b.numpy(), x0)
        for method in ("bicgstab", "gmres") if self._sync is None else ():
            try:
                x, info = linear.solve(A, b, x0, method=method, preconditioner=prm.preconditioner if prm.preconditioner != "none" else None, tol=prm.tol,
                                       maxiter=prm.maxiter or 20000, check=False)
            except (NonFiniteError, ConvergenceError):
                info = None
                continue
            if info.converged:
                break
        if info is None or not info.converged:
            raise ConvergenceError("elasticity: the static solve did not converge"
                                   + (f": {linear._failure_message(info)}" if info else "")
                                   + "; raise physics.maxiter or physics.tol", info)
        y = self.integrator.y.numpy()
        y[: self.m] = x.numpy()
        y[self.m:] = 0.0
        self.integrator.y.assign(y)
        self._accel(self.integrator.y, self._acc)
        self.info, self.solved = info, True
        return info

    #: decomposed static runs: ``exchange(x)`` refreshes the halo rows of a float64 vector of the
    #: dim x n displacement unknowns from their owners (set by pntwrks_warp.decomposition)
    split_vector_exchange = None

    def _solve_split(self, A, b, x0):
        """:meth:`solve` on one rank of a decomposed run (every rank at once): the rank's rows of
        the global stiffness system (its owned points' dim rows each; halo rows zeroed) by
        :func:`pntwrks_warp.distributed.solve`, BiCGSTAB then GMRES where it fails, the Jacobi
        preconditioner (1 / diag on the owned rows) or none, the halo of every vector the matrix
        multiplies refreshed by ``split_vector_exchange`` and dot products reduced across ranks.
        Returns ``(x, info)``: x as a device array with the halo rows from their owners."""
        from .. import distributed

        dim, n, dev = self.particles.dim, self.n, self.particles.device
        own = np.tile(self.integrated(), dim)
        nnz = A.nnz_sync()
        rows = np.repeat(np.arange(A.nrow), np.diff(A.offsets.numpy()[: A.nrow + 1]))
        cols, vals = A.columns.numpy()[:nnz], A.values.numpy()[:nnz].reshape(-1)
        d = np.zeros(A.nrow)
        d[rows[rows == cols]] = vals[rows == cols]
        pre = self.params.preconditioner == "diag"
        minv = np.where(own, 1.0 / np.where(pre & (d != 0), d, 1.0), 0.0)
        xw, yw = wp.zeros(A.nrow, dtype=wp.float64, device=dev), wp.zeros(A.nrow, dtype=wp.float64, device=dev)

        def matvec(v):
            xw.assign(v)
            self.split_vector_exchange(xw)
            wsp.bsr_mv(A, xw, yw, alpha=1.0, beta=0.0)
            return np.where(own, yw.numpy(), 0.0)

        x, info = distributed.solve(matvec, lambda v: self._reduce(v, "sum"), own.astype(np.float64),
                                    np.where(own, b, 0.0), np.where(own, x0, 0.0), minv, methods=("bicgstab", "gmres"),
                                    tol=self.params.tol, maxiter=self.params.maxiter or 20000,
                                    preconditioner="diag" if pre else None)
        xw.assign(x)
        self.split_vector_exchange(xw)
        return xw, info

    # ------------------------------------------------------------------ outputs
    def _stress_arrays(self):
        p = self.particles
        v3 = p.x.dtype
        if getattr(self, "_sbuf", None) is None:
            self._sbuf = (wp.empty(self.n, dtype=v3, device=p.device), wp.empty(self.n, dtype=v3, device=p.device),
                          wp.empty(self.n, dtype=p.dtype, device=p.device))
        nrm, sh, e = self._sbuf
        launch(KEL.stress_points, self.n, [*self.op.rows(), self.op.columns[KS.GRAD_X], p.dim,
                                           *self._comps(self.integrator.y), self._scalar(self.lam),
                                           self._scalar(self.mu), self._scalar(self.lam_zz), nrm, sh, e], p.device)
        return nrm.numpy().astype(np.float64), sh.numpy().astype(np.float64), e.numpy().astype(np.float64)

    def stress(self) -> np.ndarray:
        """Stress [Pa], internal order: (N, 3) s_xx, s_yy, s_xy in 2D; (N, 6) s_xx, s_yy, s_zz, s_yz,
        s_xz, s_xy in 3D."""
        nrm, sh, _ = self._stress_arrays()
        if self.particles.dim == 2:
            return np.stack([nrm[:, 0], nrm[:, 1], sh[:, 2]], axis=1)
        return np.concatenate([nrm, sh], axis=1)

    def von_mises(self) -> np.ndarray:
        """sqrt(1/2 [(s_xx - s_yy)^2 + (s_yy - s_zz)^2 + (s_zz - s_xx)^2] + 3 (s_xy^2 + s_yz^2 + s_xz^2)) [Pa]."""
        s, t, _ = self._stress_arrays()
        return np.sqrt(0.5 * ((s[:, 0] - s[:, 1]) ** 2 + (s[:, 1] - s[:, 2]) ** 2 + (s[:, 2] - s[:, 0]) ** 2)
                       + 3.0 * (t ** 2).sum(axis=1))

    def _vectors(self, offset):
        y = self.integrator.y.numpy().reshape(len(self.fields), self.n)
        d = self.particles.dim
        return y[offset:offset + d].T.copy()

    def derived_field(self, name):
        dt = self.integrator.y.dtype
        npf = np.float64 if dt == wp.float64 else np.float32
        if name == "displacement":
            return self._vectors(0)
        if name == "velocity":
            return self._vectors(self.particles.dim)
        if name == "stress":
            return self.stress().astype(npf)
        if name == "von_mises":
            return self.von_mises().astype(npf)
        if name == "strain_energy":
            return self._stress_arrays()[2].astype(npf)
        raise KeyError(name)

    def output_positions(self) -> np.ndarray:
        """The deformed points x0 + u (N, dim) [m], float64, original order: what HDF5 and USD frames hold."""
        return self.particles.positions() + self.particles.to_original(self._vectors(0)).astype(np.float64)

    def _energy_sums(self) -> tuple[float, float]:
        """(kinetic, strain) energy summed over the rows integrated here (all but a rank's halo)."""
        own = self.integrated()
        vol = self.particles.volume.numpy().astype(np.float64)[own]
        v = self._vectors(self.particles.dim).astype(np.float64)[own]
        kin = 0.5 * self.params.rho * float((vol * (v * v).sum(axis=1)).sum())
        return kin, float((vol * self._stress_arrays()[2][own]).sum())

    def energies(self) -> tuple[float, float]:
        """(kinetic, strain) energy [J per unit thickness in 2D, J in 3D]: 1/2 sum rho V |v|^2 and
        sum V 1/2 sigma : eps over every point (a rank of a decomposed run: over all ranks' owned
        points, a collective)."""
        kin, strain = self._energy_sums()
        if self._reduce is not None:
            kin, strain = (float(v) for v in self._reduce(np.array([kin, strain]), "sum"))
        return kin, strain

    def owned_diagnostics(self) -> dict:
        """``{name: (value, op)}`` over the rows integrated here, which a decomposed run reduces
        across ranks by ``op`` ('sum', 'max') into its diagnostics (no collective here)."""
        kin, strain = self._energy_sums()
        own = self.integrated()
        u = self._vectors(0).astype(np.float64)[own]
        return {"kinetic_energy": (kin, "sum"), "strain_energy": (strain, "sum"), "energy": (kin + strain, "sum"),
                "max_displacement": (float(np.linalg.norm(u, axis=1).max()), "max"),
                "max_von_mises": (float(self.von_mises()[own].max()), "max"),
                "traction_residual": (self.traction_residual(), "max")}

    def load_kernels(self) -> None:
        """Load the step's kernel modules (a decomposed run's rank threads would race on a first launch)."""
        for mod in (KEL, KE, KF):
            wp.load_module(mod, device=self.particles.device)

    def split_here(self, skip_rows, reduce, sync=None) -> None:
        """One rank's part of a decomposed run (:meth:`FieldModel.split_here`): the boundary rows
        swept are the owned ones; whether any rank has traction rows (the number of sweeps), the
        unforced test of :meth:`check` and the default Rayleigh beta (from the largest omega_max
        of all ranks, each measured with its halo rows held at 0) are global; the state starts
        again from the initial values with the halo rows refreshed (``sync``) before each read at
        the neighbours; the initial energy is that of all ranks."""
        super().split_here(skip_rows, reduce, sync)
        dev = self.particles.device
        rows = self._rows_np[self.integrated()[self._rows_np]]
        self._rows_np, self._rows = rows, wp.array(rows, dtype=wp.int32, device=dev)
        self.has_traction = bool(reduce(bool(self.has_traction), "or"))
        self._unforced_all = None
        self._unforced_all = not reduce(not self._unforced(), "or")
        y = self.integrator.y
        y.assign(self._initial_state())
        sync()
        self._constrain(0.0, y, sync)
        prm = self.params
        if prm.solver == "dynamic" and prm.rayleigh_beta is None:
            w = math.sqrt(reduce(self.omega2(), "max"))
            self.beta = 0.1 * VERLET_LIMIT / w if w > 0 else 0.0
            self._ub = wp.zeros(self.m, dtype=self.particles.dtype, device=dev) if self.beta > 0 else None
        self._damped_accel(y)
        self._y_prev = wp.clone(y)
        self.initial = {**self.initial, "energy": self.energy()}

    def energy(self):
        if not hasattr(self, "_groups"):
            return None
        return sum(self.energies())

    def traction_residual(self) -> float:
        """Largest |(sigma . n)_a - t_a| [Pa] (and |u_a - g_a| [m] on displacement rows, which
        are exact) on the boundary rows now: what the sweeps left."""
        if not self._rows_np.size:
            return 0.0
        p = self.particles
        y = wp.clone(self.integrator.y)
        launch(KEL.traction_rows, self._rows_np.size,
               [self._rows, *self.op.rows(), self.op.columns[KS.GRAD_X], p.dim, *self._comps(y), self._normals,
                self._dmask, self._target, self._scalar(self.lam), self._scalar(self.mu), self._scalar(0.0), self._new,
                self._res],
               p.device)
        return float(np.abs(self._res.numpy()[: self._rows_np.size]).max())

    def diagnostics(self):
        d = super().diagnostics()
        if not hasattr(self, "_groups"):
            return d
        kin, strain = self.energies()
        u = self._vectors(0).astype(np.float64)
        d.update(kinetic_energy=kin, strain_energy=strain, max_displacement=float(np.linalg.norm(u, axis=1).max()),
                 max_von_mises=float(self.von_mises().max()), traction_residual=self.traction_residual())
        return d

    def summary(self):
        out = super().summary()
        out["solver"] = self.params.solver
        out["material"] = {"lam": self.lam, "mu": self.mu, "c_p": self.c_p, "plane": self.params.plane}
        if self.params.solver == "static" and self.info is not None:
            i = self.info
            out["solve"] = {"method": i.method, "iterations": i.iterations, "residual": i.residual, "time_s": i.time_s}
        e0, e1 = self.initial.get("energy"), out["final"].get("energy")
        if e0:
            out["energy_change_relative"] = (e1 - e0) / e0
        return out

    # ------------------------------------------------------------------ restart
    def restart_state(self):
        arrays, attrs = super().restart_state()
        arrays["acceleration"] = self._acc.numpy()  # a(u + beta v') of the last step: not a function of the state
        attrs["solve_info"] = None if self.info is None else dataclasses.asdict(self.info)
        return arrays, attrs

    def load_restart(self, arrays, attrs):
        super().load_restart(arrays, attrs)
        self._acc.assign(arrays["acceleration"])
        info = attrs.get("solve_info")
        self.info = None if info is None else linear.SolveInfo(**info)  # solved: not solved again  # a function of the state: the same values as the saved run's

    def load_state(self, fields, t, dt, steps):
        fields = dict(fields)
        for name, comps in (("displacement", self.disp), ("velocity", self.vel)):
            if name in fields:
                v = np.asarray(fields[name])
                for a, c in enumerate(comps):
                    fields.setdefault(c, v[:, a])
        super().load_state(fields, t, dt, steps)
        if self._sync is not None:  # a rank of a decomposed restart (outside the ranks' threads): at its first step
            self._reload_at = t
            return
        self._constrain(t, self.integrator.y)
        self._damped_accel(self.integrator.y)
