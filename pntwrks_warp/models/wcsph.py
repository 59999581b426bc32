"""Weakly-compressible SPH on particles that move with the fluid (model ``wcsph``).

Equations, wall treatment and integrator are in :mod:`pntwrks_warp.kernels.wcsph_model` (the
pair terms of :mod:`pntwrks_warp.kernels.wcsph` extended): Tait EOS
p = B ((rho/rho0)^7 - 1), B = c0^2 rho0 / 7; continuity with delta-SPH density diffusion
(Antuono et al. 2010; or Fourtakas et al. 2019, Molteni & Colagrossi 2009); momentum with Monaghan's artificial
viscosity (alpha) and the laminar term of Morris et al. (1997) (nu); wall boundaries of dummy
particles whose pressure is extrapolated from the fluid with the hydrostatic term, no-slip or
free-slip (Adami, Hu & Adams 2012); kick-drift-kick (velocity Verlet) time stepping with the
density drifting beside the positions (two neighbour passes per step).

The particles (:func:`make_particles`): a lattice of spacing dx = ``particles.spacing``,
cell-centred in the tank ``[domain.lo, domain.lo + n dx]`` (n = round(extent / dx) per axis), fluid
where the cell centre lies in the block ``[physics.fluid_lo, physics.fluid_hi]`` (default the
whole tank), and ``physics.wall_layers`` layers of wall particles (tag ``wall``) outside the tank
on the sides ``physics.walls`` (default: every non-periodic side but the top, the one gravity
points away from: an open tank). Every particle has mass rho0 dx^dim; the fluid starts at rest
with the hydrostatic density of its depth below the top of the fluid block, so a column at rest
starts in equilibrium. 2D and 3D alike. ``[initial]`` may give the fluid's velocity components
``u, v (, w)`` [m/s] and its ``pressure`` [Pa] as numbers or expressions of x, y, z (the density
then from the inverse Tait EOS, replacing the hydrostatic one); ``physics.perturb`` moves each
fluid particle off the lattice by a seeded uniform draw in [0, perturb dx) per axis.

Particle shifting (``physics.shift`` = A > 0; for flows without a free surface, e.g. the periodic
Taylor-Green vortex): before each drift every fluid particle moves by d = -A h |v| dt grad C,
grad C = sum_j V_j grad W_ij (Skillen et al. 2013's form of Lind et al. 2012's Fickian shift), at
most 0.2 dx, and its velocity and density are Taylor-corrected by d . grad phi. Without it a
Lagrangian lattice lines up along the stagnation lines of a vortex flow (the Taylor-Green decay is
lost by t = 0.15).

Free surface: nothing special. The density comes from the continuity equation (not from a
kernel sum), so it stays near rho0 at the surface, and p = 0 there follows from the EOS. The
Tait pressure is used as it is, negative values included (``physics.clamp_pressure = true``
clips p < 0 to 0 in the fluid and on the walls, against particles sticking to walls or to each
other in splashes).

Several fluids (``physics.densities``, one rest density rho0_k per phase id k; the fluid
particles' phase from ``[[phases]]`` regions or ``physics.phase_expression``, phase 0 elsewhere;
mass rho0_k dx^dim): the multiphase form of :mod:`pntwrks_warp.kernels.wcsph_multiphase` -- the
inter-particle-averaged momentum of Hu & Adams (2006, J. Comput. Phys. 213:844), -(1/m_i) sum_j
(V_i^2 + V_j^2) p~_ij grad W_ij with the density-weighted pair pressure p~_ij = (rho_j p_i + rho_i
p_j) / (rho_i + rho_j) (Hu & Adams 2007; Adami, Hu & Adams 2013), which is stable across the
density jump (the light phase sees the interface pressure, not the heavy phase's mass), harmonic
mean dynamic viscosities; the continuity in Hu & Adams' number-density form d rho_i/dt = m_i sum_j
v_ij . grad W_ij (valid across the interface); delta-SPH density diffusion within a phase only
(never across the interface); the Tait EOS of each phase, p = B_k ((rho/rho0_k)^gamma_k - 1) + p_b
with ``physics.gammas`` (default 7), ``physics.sound_speeds`` (default one B for all phases, B =
c0^2 rho0_max / gamma: the light phase is compressed by the same small fraction as the heavy one,
and its sound speed is sqrt(gamma_k B / rho0_k): 14 c0 for air with gamma 1.4 at ratio 1000, which
sets dt) and the background pressure p_b (``physics.background_pressure``, only in a closed tank
filled with fluid); Adami's wall pressure is extrapolated per phase (a wall beside the interface
hands each phase its own pressure). The start is hydrostatic column by column through the layers.
Shifting is refused with several phases. Measured weaknesses (tests/test_models_wcsph_multiphase.py):
a closed two-layer tank at ratio 10 with the air's gamma 1.4 and alpha = 0.02 overturned after
about 1 s (stable with gamma 7, or with alpha = 0.1, which the scene uses); at ratio 1000 a background pressure of 1000 Pa let the air's spurious velocities
grow while 100 Pa stayed still and 0 blew up at 0.6 s -- the scenes use 100 Pa; the interface is
smeared over the kernel support, so Rayleigh-Taylor growth at coarse resolution runs ~30 % below
linear theory.

Time step (:meth:`ModelWCSPH.dt_limit`), h = R/2 (R the support radius):
acoustic ``cfl h / (c0 + |v|max)`` (``time.cfl``, 0.25 by default; with several phases the
largest c_k), viscous ``0.125 h^2 / nu`` (the largest nu_k), density diffusion ``0.125 h / (delta c0)``
(delta-SPH diffuses density with D = delta h c0; it binds only for delta > ~0.5), force ``0.25 sqrt(h / |a|max)``. Speeds are taken as at least Ritter's dam-break front speed
2 sqrt(|g| H) (H the fluid's height along gravity: the fastest a gravity-driven collapse gets)
and accelerations as at least |g|, so the limit set before the first step holds for the run.
The run's dt is then fixed; at every step a kernel checks each fluid particle's speed and
acceleration against what that dt allows, and :meth:`ModelWCSPH.check` (at each frame) raises
:class:`StabilityError` naming the limit broken. With ``time.force_dt`` (a dt beyond the limit)
those checks are off and the blow-up watch stops the run where a value turns NaN or a density
leaves rho0 by more than :data:`DENSITY_BLOWUP`.
"""

from __future__ import annotations

import math
import types
from dataclasses import dataclass
from typing import Optional

import numpy as np
import warp as wp

from ..config import from_dict, spec
from ..errors import InvalidInputError, InvalidSceneError, NonFiniteError, OutputError, StabilityError
from ..expressions import Expression
from ..kernels import neighbors as KN
from ..kernels import wcsph_model as K
from ..kernels import wcsph_multiphase as KM
from ..neighbors import NeighborList
from ..particles import Domain, ParticleSet
from .particle_base import ParticleModelBase
from ..runtime import launch, scalar

__all__ = ["DENSITY_BLOWUP", "ModelWCSPH", "WCSPHGraph", "WCSPHParams", "make_particles"]

DENSITY_BLOWUP = 0.2
"""|rho/rho0 - 1| beyond which the run is stopped: 20x the 1 % a Mach-0.1 flow varies by."""
SIDES = ("xmin", "xmax", "ymin", "ymax", "zmin", "zmax")
WALL_TAG = 1
_NO_STEP = 2**31 - 1


@dataclass
class WCSPHParams:
    rho0: float = spec(1000.0, gt=0.0, doc="reference density rho0 [kg/m^3]")
    c0: Optional[float] = spec(None, gt=0.0, doc="numerical sound speed [m/s] (Tait B = c0^2 rho0 / 7); default "
                               "10 sqrt(|g| H), H the fluid block's height along gravity")
    gravity: Optional[list[float]] = spec(None, length=(2, 3), doc="body acceleration g [m/s^2]; default -9.81 "
                                          "along the last axis")
    nu: float = spec(0.0, min=0.0, doc="kinematic viscosity nu [m^2/s] of the laminar term (Morris et al. 1997)")
    alpha: float = spec(0.02, min=0.0, doc="Monaghan artificial viscosity alpha [-] (Pi_ij with alpha c0 h)")
    delta: float = spec(0.1, min=0.0, doc="delta-SPH density diffusion coefficient [-] (0: off)")
    diffusion: str = spec("antuono", choices=("antuono", "fourtakas", "molteni"),
                          doc="density diffusion form (delta-SPH): Antuono et al. 2010 (renormalised density "
                              "gradient, one more neighbour pass), Fourtakas et al. 2019 (the hydrostatic part "
                              "removed instead) or Molteni & Colagrossi 2009 (diffuses the hydrostatic profile)")
    integrator: str = spec("kdk", choices=("kdk", "verlet"), doc="time integrator: kick-drift-kick (symplectic, "
                           "two neighbour walks a step) or Verlet (Crespo et al. 2015: one walk for both rates, v "
                           "and rho stepped over 2 dt, the dissipative rates lagged a step; one phase, no shifting; "
                           "kernels.wcsph_model)")
    verlet_euler_every: int = spec(40, min=1, doc="Verlet: every this many steps an Euler step (Crespo et al. 2015's "
                                   "N_s) joins the leapfrog's two sequences [-]")
    fast_math: bool = spec(False, doc="CUDA: compile the model's kernels with fast math (approximate division, "
                           "square root and pow, denormals flushed; as DualSPHysics builds with -use_fast_math); no "
                           "effect on the CPU")
    kernel: str = spec("wendland_c2", choices=("wendland_c2", "cubic_spline"), doc="smoothing kernel, support R = "
                       "neighbors.support x dx, h = R/2")
    fluid_lo: Optional[list[float]] = spec(None, length=(2, 3), doc="lower corner of the fluid block [m]; default "
                                           "domain.lo")
    fluid_hi: Optional[list[float]] = spec(None, length=(2, 3), doc="upper corner of the fluid block [m]; default "
                                           "domain.hi")
    walls: Optional[list[str]] = spec(None, doc="tank sides lined with wall particles (xmin, xmax, ymin, ymax, zmin, "
                                      "zmax); default every non-periodic side but the top (open tank)")
    wall_layers: int = spec(3, min=1, max=8, doc="layers of wall particles; they must span the support radius")
    slip: str = spec("no_slip", choices=("no_slip", "free_slip"), doc="walls: no-slip (viscous terms with Adami's "
                     "extrapolated wall velocity) or free-slip (no viscous terms with the wall)")
    clamp_pressure: bool = spec(False, doc="clip negative pressures to 0 (fluid and walls)")
    shift: float = spec(0.0, min=0.0, max=10.0, doc="Fickian particle shifting dx = -A h |v| dt grad C (Skillen et "
                         "al. 2013; A = shift, 0: off; at most 0.2 dx a step; velocity and density Taylor-corrected), for flows "
                         "without a free surface (grad C is large there) [-]")
    perturb: float = spec(0.0, min=0.0, max=0.5, doc="random displacement of each fluid particle off the lattice, "
                          "uniform in [0, perturb dx) per axis (seeded by scene.seed; as PySPH's --perturb) [-]")
    densities: Optional[list[float]] = spec(None, doc="several fluids: rest density rho0_k [kg/m^3] of each phase id "
                                            "k = 0, 1, ... (the particles' phase from [[phases]]; fluid outside every "
                                            "region is phase 0); replaces rho0. Multiphase form of Hu & Adams (2006) "
                                            "(module docstring)")
    viscosities: Optional[list[float]] = spec(None, doc="several fluids: kinematic viscosity nu_k [m^2/s] of each phase "
                                              "(default physics.nu for every phase); pairs take the harmonic mean of "
                                              "the dynamic viscosities rho0_k nu_k")
    sound_speeds: Optional[list[float]] = spec(None, doc="several fluids: sound speed c_k [m/s] of each phase; default "
                                               "one Tait B for all phases, B = c0^2 rho0_max / gamma of the densest, "
                                               "c_k = sqrt(gamma_k B / rho0_k), so a pressure disturbance compresses "
                                               "every phase by the same small fraction")
    gammas: Optional[list[float]] = spec(None, doc="several fluids: Tait exponent gamma_k [-] of each phase (default 7; "
                                         "1.4 is usual for air)")
    phase_expression: Optional[str] = spec(None, doc="several fluids: the phase id of each fluid particle as an "
                                           "expression of x, y, z (rounded to the nearest integer), e.g. "
                                           "'where(y > 1 - 0.15*sin(2*pi*x), 1, 0)'; replaces [[phases]]")
    background_pressure: float = spec(0.0, min=0.0, doc="several fluids: background pressure p_b [Pa] added to every "
                                      "phase's Tait pressure, so that the pressure stays positive near the interface "
                                      "(tensile instability); needs a closed tank filled with fluid")


def _params(scene) -> WCSPHParams:
    return from_dict(WCSPHParams, scene.physics or {}, "physics")


MULTIPHASE_KEYS = ("viscosities", "sound_speeds", "gammas", "background_pressure", "phase_expression")


def _check_phases(scene, params) -> None:
    """The multiphase keys (``physics.densities`` and those that need it), host-side."""
    given = scene.physics or {}
    if params.densities is None:
        for key in MULTIPHASE_KEYS:
            if key in given:
                raise InvalidSceneError(f"physics.{key} needs physics.densities (one rest density per phase id)")
        if scene.phases:
            raise InvalidSceneError("[[phases]]: the wcsph model reads phase regions only with physics.densities "
                                    "(one rest density per phase id)")
        return
    n = len(params.densities)
    if n == 0:
        raise InvalidSceneError("physics.densities: give one rest density per phase id (at least one)")
    if "rho0" in given:
        raise InvalidSceneError("physics.rho0 with physics.densities: give the rest densities per phase in "
                                "physics.densities only")
    for k, r in enumerate(params.densities):
        if not (isinstance(r, (int, float)) and math.isfinite(r) and r > 0):
            raise InvalidSceneError(f"physics.densities[{k}] = {r!r}: a rest density must be a finite number > 0 "
                                    "[kg/m^3]")
    if params.phase_expression is not None and scene.phases:
        raise InvalidSceneError("physics.phase_expression and [[phases]] both give the phases: give one of them")
    top = max((r.phase for r in scene.phases), default=0)
    if top >= n:
        raise InvalidSceneError(f"physics.densities: {n} value(s), but [[phases]] gives phase id {top}: a phase "
                                f"without a density (one density per phase id 0..{top})")
    for key, low, strict in (("viscosities", 0.0, False), ("sound_speeds", 0.0, True), ("gammas", 1.0, False)):
        vals = getattr(params, key)
        if vals is None:
            continue
        if len(vals) != n:
            raise InvalidSceneError(f"physics.{key}: {len(vals)} value(s) for the {n} phase(s) of physics.densities "
                                    "(one per phase id)")
        for k, val in enumerate(vals):
            ok = isinstance(val, (int, float)) and math.isfinite(val) and (val > low if strict else val >= low)
            if not ok:
                raise InvalidSceneError(f"physics.{key}[{k}] = {val!r} must be a finite number "
                                        f"{'>' if strict else '>='} {low:g}")
    if params.shift > 0:
        raise InvalidSceneError("physics.shift with physics.densities: particle shifting would move particles across "
                                "the interface; the multiphase form runs without it")


def _gravity(scene, params) -> np.ndarray:
    d = scene.scene.dim
    if params.gravity is None:
        g = np.zeros(d)
        g[-1] = -9.81
        return g
    if len(params.gravity) != d:
        raise InvalidSceneError(f"physics.gravity: expected {d} entries for a {d}D scene, got {len(params.gravity)}")
    return np.asarray(params.gravity, dtype=np.float64)


def _walled_sides(scene, params, g) -> list[str]:
    d = scene.scene.dim
    per = scene.domain.periodic or [False] * d
    valid = SIDES[: 2 * d]
    if params.walls is not None:
        for k, side in enumerate(params.walls):
            if side not in valid:
                raise InvalidSceneError(f"physics.walls[{k}]: {side!r} is not one of {', '.join(valid)}")
            if per[valid.index(side) // 2]:
                raise InvalidSceneError(f"physics.walls[{k}]: {side!r} is a side of a periodic axis")
        return list(params.walls)
    top = None
    if np.any(g != 0):
        a = int(np.argmax(np.abs(g)))
        top = valid[2 * a + (1 if g[a] < 0 else 0)]
    return [s for k, s in enumerate(valid) if not per[k // 2] and s != top]


def _layout(scene):
    """Lattice counts, the tank's rounded upper corner and wall layers per side (host numbers)."""
    params = _params(scene)
    d, dx = scene.scene.dim, scene.particles.spacing
    lo = np.asarray(scene.domain.lo, dtype=np.float64)
    ext = np.asarray(scene.domain.hi, dtype=np.float64) - lo
    n = np.maximum(1, np.rint(ext / dx)).astype(np.int64)
    per = np.asarray(scene.domain.periodic or [False] * d, dtype=bool)
    for a in np.flatnonzero(per):
        if abs(n[a] * dx - ext[a]) > 1e-6 * ext[a]:
            raise InvalidSceneError(f"domain: the periodic axis {'xyz'[a]} is {ext[a]:g} m long, not a whole number of "
                                    f"particles.spacing = {dx:g} m")
    g = _gravity(scene, params)
    sides = _walled_sides(scene, params, g)
    layers = params.wall_layers
    k_lo = np.array([layers if SIDES[2 * a] in sides else 0 for a in range(d)])
    k_hi = np.array([layers if SIDES[2 * a + 1] in sides else 0 for a in range(d)])
    return params, lo, n, k_lo, k_hi, g


def particle_domain(scene) -> Domain:
    """The box of the set: the tank (rounded to whole spacings) and its wall layers."""
    params, lo, n, k_lo, k_hi, _ = _layout(scene)
    dx = scene.particles.spacing
    per = tuple(scene.domain.periodic or [False] * len(lo))
    return Domain(tuple(lo - k_lo * dx), tuple(lo + (n + k_hi) * dx), per)


def make_particles(scene, device, dtype) -> ParticleSet:
    """Fluid block and wall layers of the scene (see the module docstring), tags ``interior``
    (fluid, 0) and ``wall`` (1), mass rho0 dx^dim each."""
    params, lo, n, k_lo, k_hi, _ = _layout(scene)
    d, dx = scene.scene.dim, scene.particles.spacing
    R = scene.neighbors.support * dx
    if (k_lo.any() or k_hi.any()) and params.wall_layers * dx < R * (1 - 1e-9):
        raise InvalidSceneError(f"physics.wall_layers = {params.wall_layers} spans {params.wall_layers * dx:g} m, less "
                                f"than the support radius {R:g} m (neighbors.support = {scene.neighbors.support:g} h): "
                                f"use wall_layers >= {math.ceil(scene.neighbors.support - 1e-9)}")
    hi = lo + n * dx
    f_lo = np.asarray(params.fluid_lo if params.fluid_lo is not None else lo, dtype=np.float64)
    f_hi = np.asarray(params.fluid_hi if params.fluid_hi is not None else scene.domain.hi, dtype=np.float64)
    for key, v in (("fluid_lo", f_lo), ("fluid_hi", f_hi)):
        if v.size != d:
            raise InvalidSceneError(f"physics.{key}: expected {d} entries for a {d}D scene, got {v.size}")
    for a in range(d):
        if not f_hi[a] > f_lo[a]:
            raise InvalidSceneError(f"physics.fluid_hi[{a}] = {f_hi[a]:g} must be greater than physics.fluid_lo[{a}] = "
                                    f"{f_lo[a]:g}")
        if f_lo[a] < scene.domain.lo[a] - 1e-9 * dx or f_hi[a] > scene.domain.hi[a] + 1e-9 * dx:
            raise InvalidSceneError(f"physics.fluid_lo/fluid_hi: the fluid block [{f_lo[a]:g}, {f_hi[a]:g}] on axis "
                                    f"{'xyz'[a]} leaves the tank [{scene.domain.lo[a]:g}, {scene.domain.hi[a]:g}]")
    axes = [lo[a] + (np.arange(-k_lo[a], n[a] + k_hi[a]) + 0.5) * dx for a in range(d)]
    count = math.prod(len(c) for c in axes)
    if count > 5e7:
        raise InvalidSceneError(f"particles.spacing = {dx:g} gives a lattice of {count:.3g} sites (limit 5e7)")
    x = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, d)
    inside = np.all((x > lo) & (x < hi), axis=1)
    tol = 1e-9 * dx
    fluid = inside & np.all((x >= f_lo - tol) & (x <= f_hi + tol), axis=1)
    keep = fluid | ~inside
    if not fluid.any():
        raise InvalidSceneError(f"physics.fluid_lo/fluid_hi: the fluid block holds no particle centre at "
                                f"particles.spacing = {dx:g} m")
    x, fluid = x[keep], fluid[keep]
    if params.perturb > 0:  # off the lattice (SPH on a perfect lattice is a special case), wrapped where periodic
        rng = np.random.default_rng(scene.scene.seed)
        x[fluid] += params.perturb * dx * rng.random((int(fluid.sum()), d))
        per = np.asarray(scene.domain.periodic or [False] * d, dtype=bool)
        x[:, per] = lo[per] + np.mod(x[:, per] - lo[per], (n * dx)[per])
    tags = np.where(fluid, 0, WALL_TAG).astype(np.int32)
    m, phase = params.rho0 * dx**d, None
    if params.densities is not None:  # phase ids from [[phases]] (fluid only), mass rho0_k dx^d
        from ..simulation import _phase_of

        _check_phases(scene, params)
        if params.background_pressure > 0:
            per = scene.domain.periodic or [False] * d
            open_sides = [SIDES[2 * a + e] for a in range(d) for e in (0, 1)
                          if not per[a] and SIDES[2 * a + e] not in _walled_sides(scene, params, _gravity(scene, params))]
            if open_sides or int(fluid.sum()) != int(inside.sum()):
                raise InvalidSceneError("physics.background_pressure > 0 needs a closed tank filled with fluid (a free "
                                        "surface at p = 0 would be pushed by p_b): "
                                        + (f"the sides {', '.join(open_sides)} are open (physics.walls)" if open_sides
                                           else "physics.fluid_lo/fluid_hi leave part of the tank empty"))
        if params.phase_expression is not None:
            pts = np.zeros((len(x), 3))
            pts[:, :d] = x
            center = [0.5 * (a + b) for a, b in zip(scene.domain.lo, scene.domain.hi)]
            val = Expression(params.phase_expression, "physics.phase_expression")(
                pts, 0.0, center=center, rng=np.random.default_rng(scene.scene.seed))
            ids = np.rint(np.broadcast_to(np.asarray(val, dtype=np.float64), (len(x),)))[fluid]
            if ids.size and (ids.min() < 0 or ids.max() >= len(params.densities)):
                raise InvalidSceneError(f"physics.phase_expression gives phase ids {int(ids.min())}..{int(ids.max())}; "
                                        f"physics.densities has {len(params.densities)} (ids 0..{len(params.densities) - 1})")
            phase = np.zeros(len(x), dtype=np.int32)
            phase[fluid] = ids.astype(np.int32)
        else:
            phase = np.where(fluid, _phase_of(x, scene), 0).astype(np.int32)
        m = np.asarray(params.densities, dtype=np.float64)[phase] * dx**d
    return ParticleSet.from_numpy(x, tags=tags, tag_names={"interior": 0, "wall": WALL_TAG}, volume=dx**d, mass=m,
                                  phase=phase, spacing=dx, domain=particle_domain(scene), device=device, dtype=dtype)


class ModelWCSPH(ParticleModelBase):
    """WCSPH on moving particles (see the module docstring). Outputs ``velocity`` [m/s],
    ``pressure`` [Pa], ``density`` [kg/m^3], ``speed`` [m/s], ``tags``; walls carry their
    extrapolated pressure and density and zero velocity.

    Attributes:
        neighbors: the :class:`NeighborList` (radius R, skin ``neighbors.skin`` dx), rebuilt only
            once a particle moved more than half the skin.
        h: smoothing length R/2 [m]; c0 [m/s]; B [Pa]; gravity (dim,) [m/s^2].
    """

    name = "wcsph"
    output_fields = ("velocity", "pressure", "density", "speed", "tags", "phase")
    units = {"velocity": "m/s", "pressure": "Pa", "density": "kg/m^3", "speed": "m/s", "tags": "1", "phase": "1"}
    static_outputs = ("tags", "phase")  # carried by the particles, never changed
    fixed_points = False
    uses_safety = True  # dt = time.safety x the limit: the speed check then has room for the flow's peaks
    moving_neighbors = True
    halo = None  # decomposed runs: halo(names) refreshes those fields' halo rows from their owners
    Params = WCSPHParams
    state_fields = ("velocity", "density")
    make_particles = staticmethod(make_particles)
    particle_domain = staticmethod(particle_domain)

    def __init__(self, scene, particles: ParticleSet):
        self.scene, self.particles = scene, particles
        p = particles
        self.params = prm = _params(scene)
        _check_phases(scene, prm)
        scene.check_tables({"physics", "neighbors", "initial"} | ({"phases"} if prm.densities is not None else set()),
                           "wcsph")
        self._check_output_fields(["velocity", "pressure", "density"])
        if "wall" in p.tag_names and p.tag_names["wall"] != WALL_TAG:
            raise InvalidInputError(f"the wall tag must have code {WALL_TAG}, got {p.tag_names['wall']}")
        self.dim, dx = p.dim, p.spacing
        self.R = scene.neighbors.support * dx
        self.h = 0.5 * self.R
        self.gravity = _gravity(scene, prm)
        g_abs = float(np.linalg.norm(self.gravity))
        tags = p.tags.numpy()
        fluid = tags != WALL_TAG
        self.n_fluid = int(fluid.sum())
        if self.n_fluid == 0:
            raise InvalidSceneError("the particle set holds no fluid particle (every tag is 'wall')")
        x = p.x.numpy().astype(np.float64)[:, : self.dim]
        up = -self.gravity / g_abs if g_abs > 0 else None
        self.H = 0.0
        if up is not None:  # the fluid's height along gravity (the lattice's cell-centred extent)
            z = x[fluid] @ up
            self.H = float(z.max() - z.min()) + dx
        if prm.c0 is None:
            if g_abs == 0:
                raise InvalidSceneError("physics.c0 must be given where physics.gravity is zero (its default is "
                                        "10 sqrt(|g| H))")
            self.c0 = 10.0 * math.sqrt(g_abs * self.H)
        else:
            self.c0 = float(prm.c0)
        self.multiphase = prm.densities is not None
        self.verlet = prm.integrator == "verlet"
        if self.verlet and (self.multiphase or prm.shift > 0):
            raise InvalidSceneError("physics.integrator = 'verlet' is built for one fluid without shifting: use "
                                    "the default 'kdk' with " + ("physics.densities" if self.multiphase
                                                                 else "physics.shift > 0"))
        self.v_ref = 2.0 * math.sqrt(g_abs * self.H)  # Ritter (1892): dam-break front speed
        npf = np.float64 if p.dtype == wp.float64 else np.float32
        if self.multiphase:
            _check_phases(scene, prm)
            self._setup_phases(prm)
            rho = self._initial_density_phases(x, fluid, up, g_abs, dx)
        else:
            self.rho0 = prm.rho0
            self.B = self.c0**2 * self.rho0 / 7.0
            self.c_max = self.c0
            for what, v in (("B = c0^2 rho0 / 7", self.B), ("physics.rho0", self.rho0), ("physics.c0", self.c0)):
                self._fits(v, what)
            # state: velocity, density (hydrostatic start), rates (FSAL), wall velocity, pressure, grad rho
            rho = np.full(p.n, self.rho0)
            if up is not None:
                depth = (x @ up).astype(np.float64)
                top = float(depth[fluid].max()) + 0.5 * dx
                ph = self.rho0 * g_abs * np.maximum(top - depth, 0.0)
                rho[fluid] = self.rho0 * (1.0 + ph[fluid] / self.B) ** (1.0 / 7.0)
        v0, p0 = self._initial(x, fluid)
        if p0 is not None and self.multiphase:  # per phase: the inverse of its Tait EOS (p given with p_b)
            k = p.phase.numpy()[fluid]
            q = (p0 - prm.background_pressure) / self.Bs[k] + 1.0
            if np.any(q <= 0):
                raise InvalidSceneError("initial.pressure: values below p_b - B_k (physics.background_pressure less "
                                        "the phase's Tait B) have no Tait density")
            rho[fluid] = self.rho0s[k] * q ** (1.0 / self.gammas[k])
        elif p0 is not None:  # the density of the given pressure (inverse Tait EOS): a consistent start
            q = p0 / self.B + 1.0
            if np.any(q <= 0):
                raise InvalidSceneError(f"initial.pressure: values below -B = {-self.B:.4g} Pa (B = c0^2 rho0 / 7) "
                                        "have no Tait density")
            rho[fluid] = self.rho0 * q ** (1.0 / 7.0)
        zero3 = np.zeros((p.n, 3), dtype=npf)
        fields = (("velocity", v0.astype(npf)), ("density", rho.astype(npf)), ("_accel", zero3),
                  ("_drho", np.zeros(p.n, npf)), ("_v_wall", zero3), ("pressure", np.zeros(p.n, npf)),
                  ("_grad_rho", zero3))
        if prm.shift > 0:
            fields += (("_shift_x", zero3), ("_shift_v", zero3), ("_shift_rho", np.zeros(p.n, npf)))
        if self.verlet:  # step n-1's velocity and density; the rates' packed (x, m), (v, rho): written
            # every step, so not fields (a reorder need not carry them)
            # and its dissipative rates (lagged: kernels.wcsph_model)
            fields += (("_v_prev", zero3), ("_rho_prev", np.zeros(p.n, npf)), ("_accel_d_prev", zero3),
                       ("_drho_d_prev", np.zeros(p.n, npf)))
            vec4 = wp.types.vector(length=4, dtype=p.dtype)
            self._xm, self._vr = (wp.zeros(p.n, dtype=vec4, device=p.device) for _ in range(2))
            self._accel_d = wp.zeros(p.n, dtype=p.x.dtype, device=p.device)  # this step's, written each step
            self._drho_d = wp.zeros(p.n, dtype=p.dtype, device=p.device)
        for name, init in fields:
            if name not in p.fields:
                p.add_field(name, p.internal_array(init))
        nb = scene.neighbors
        self.neighbors = NeighborList(p, self.R, skin=nb.skin * dx, min_neighbors=nb.min_neighbors,
                                      reorder=nb.reorder, grid=nb.grid, cell_split=nb.cell_split)
        self.K = K.make_wcsph_model_kernels(self.dim, p.dtype, prm.kernel, prm.fast_math)
        s, v3 = p.dtype, p.x.dtype
        g3 = np.zeros(3)
        g3[: self.dim] = self.gravity
        self._g = v3(*g3)
        self._lo, self._period = v3(*p.domain.lo3()), v3(*p.domain.period3())
        self._s = lambda v: scalar(s, v)
        self._clamp = int(prm.clamp_pressure)
        self._diffusion = K.DIFFUSION["none" if prm.delta == 0 else prm.diffusion]
        self._wall_visc = int(prm.slip == "no_slip")
        coef = [("physics.alpha x c0 h", prm.alpha * self.c0 * self.h), ("0.01 h^2", 0.01 * self.h**2),
                ("physics.nu", prm.nu), ("physics.delta x h c0", prm.delta * self.h * self.c0)]
        for what, v in coef:
            if v != 0:
                self._fits(v, what)  # what the kernels receive: an overflow would be a NaN at the first step
        self._coef = [self._s(v) for _, v in coef]
        if self.multiphase:
            self.KM = KM.make_wcsph_multiphase_kernels(self.dim, p.dtype, prm.kernel, prm.fast_math)
            arr = lambda a: wp.array(np.asarray(a, dtype=npf), dtype=s, device=p.device)  # noqa: E731
            self._ph = types.SimpleNamespace(rho0=arr(self.rho0s), B=arr(self.Bs), gamma=arr(self.gammas),
                                             eta=arr(self.rho0s * self.nus), c_visc=arr(prm.alpha * self.cs * self.h),
                                             delta_hc=arr(prm.delta * self.h * self.cs),
                                             p_b=self._s(prm.background_pressure), p_wall=None, w_wall=None)
        if not self.multiphase:  # wall rows: their fluid neighbours first, counted (kernels.wcsph_model.fluid_first)
            self._n_fluid = wp.zeros(p.n, dtype=wp.int32, device=p.device)
            self.neighbors.on_build.append(self._fluid_first)
            self._fluid_first()
        self._pressures_stale = False
        self._clock = wp.zeros(1, dtype=wp.int32, device=p.device)
        self._first = wp.array([_NO_STEP] * 4, dtype=wp.int32, device=p.device)  # per watch kind
        self.t0, self.n_steps, self.steps, self.dt_used = 0.0, 0, 0, None
        self._step_limit = None
        self._watch_args = None
        self.rebuilds = 0
        self._momentum()  # a^0 (the first half kick's)
        self.initial = self.diagnostics()

    # ------------------------------------------------------------------ helpers
    INITIAL = ("u", "v", "w", "pressure")

    def _initial(self, x: np.ndarray, fluid: np.ndarray) -> tuple:
        """``[initial]``: fluid velocity components u, v (, w) [m/s] and pressure [Pa] as numbers
        or expressions of x, y, z (default: at rest, hydrostatic). Returns velocity (N, 3) and the
        fluid's pressure (or None)."""
        init = self.scene.initial or {}
        keys = self.INITIAL[: self.dim] + ("pressure",)
        for key in init:
            if key not in keys:
                raise InvalidSceneError(f"initial.{key}: the wcsph model's initial values are {', '.join(keys)}")
        sc = self.scene
        center = [0.5 * (lo + hi) for lo, hi in zip(sc.domain.lo, sc.domain.hi)]
        rng = np.random.default_rng(sc.scene.seed)
        pts = np.zeros((int(fluid.sum()), 3))
        pts[:, : self.dim] = x[fluid]
        v = np.zeros((len(x), 3))
        for a, key in enumerate(keys[: self.dim]):
            if key in init:
                v[fluid, a] = Expression(init[key], f"initial.{key}")(pts, 0.0, center=center, rng=rng)
                self._fits(max(float(np.abs(v[:, a]).max()), 1.0), f"initial.{key}")
        p0 = None
        if "pressure" in init:
            p0 = Expression(init["pressure"], "initial.pressure")(pts, 0.0, center=center, rng=rng)
        return v, p0

    def _setup_phases(self, prm) -> None:
        """Per-phase constants (host arrays indexed by phase id): rho0s, gammas, cs (sound speeds),
        Bs = cs^2 rho0s / gammas, nus; ``rho0`` and ``B`` become the densest phase's, ``c_max``
        the largest sound speed (the acoustic limit's)."""
        n = len(prm.densities)
        self.rho0s = np.asarray(prm.densities, dtype=np.float64)
        self.gammas = np.asarray(prm.gammas if prm.gammas is not None else [7.0] * n, dtype=np.float64)
        self.nus = np.asarray(prm.viscosities if prm.viscosities is not None else [prm.nu] * n, dtype=np.float64)
        heavy = int(np.argmax(self.rho0s))
        if prm.sound_speeds is not None:
            self.cs = np.asarray(prm.sound_speeds, dtype=np.float64)
        else:  # one B for all: B = c0^2 rho0_max / gamma_max, c_k = sqrt(gamma_k B / rho0_k)
            b = self.c0**2 * self.rho0s[heavy] / self.gammas[heavy]
            self.cs = np.sqrt(self.gammas * b / self.rho0s)
        self.Bs = self.cs**2 * self.rho0s / self.gammas
        self.rho0, self.B = float(self.rho0s[heavy]), float(self.Bs[heavy])
        self.c_max = float(self.cs.max())
        present = np.unique(self.particles.phase.numpy()[self.particles.tags.numpy() != WALL_TAG])
        self.phases_present = [int(k) for k in present]
        for k in range(n):
            for what, v in ((f"physics.densities[{k}]", self.rho0s[k]), (f"the Tait B of phase {k}", self.Bs[k]),
                            (f"the sound speed of phase {k}", self.cs[k])):
                self._fits(v, what)

    def _initial_density_phases(self, x, fluid, up, g_abs, dx) -> np.ndarray:
        """Hydrostatic start of several phases: in each lattice column (cells of dx across gravity),
        p of a particle = g x (the weight per area of the particles above it + half its own), the
        density from its phase's inverse Tait EOS (p_b cancels)."""
        p = self.particles
        k = p.phase.numpy()
        rho = self.rho0s[k].copy()
        if up is None:
            return rho
        idx = np.flatnonzero(fluid)
        z = x[idx] @ up
        across = x[idx] - np.outer(z, up)  # position across gravity
        col = np.floor((across - across.min(axis=0)) / dx + 1e-6).astype(np.int64)
        key = np.ravel_multi_index(col.T, col.max(axis=0) + 1)
        w = self.rho0s[k[idx]] * g_abs * dx  # weight per area of one particle's layer
        order = np.lexsort((-z, key))  # per column, from the top down
        ks, ws = key[order], w[order]
        csum = np.cumsum(ws)
        start = np.r_[0, np.flatnonzero(np.diff(ks)) + 1]
        base = np.repeat(csum[start] - ws[start], np.diff(np.r_[start, len(ks)]))
        ph = np.empty(len(idx))
        ph[order] = csum - base - 0.5 * ws
        kk = k[idx]
        rho[idx] = self.rho0s[kk] * (1.0 + ph / self.Bs[kk]) ** (1.0 / self.gammas[kk])
        return rho

    def _fluid_mask(self) -> np.ndarray:
        return self.particles.tags.numpy() != WALL_TAG

    # ------------------------------------------------------------------ the step
    def _continuity(self) -> None:
        """d rho/dt at the current (x, v, rho): the density gradient (Antuono) and the continuity."""
        p, nl, k, s = self.particles, self.neighbors, self.K, self._s
        dev, n = p.device, p.n
        csr, rho, grad = [nl.offsets, nl.indices], self._f("density"), self._f("_grad_rho")
        if self.multiphase:
            km, ph = self.KM, self._ph
            if self._diffusion == K.DIFFUSION["antuono"]:
                launch(km.density_gradient, n, [*csr, p.x, rho, p.mass, p.tags, WALL_TAG, p.phase, self._period,
                                                s(self.R), grad], dev)
                self._halo("_grad_rho")
            launch(km.continuity, n, [*csr, p.x, self._f("velocity"), rho, p.mass, p.tags, WALL_TAG, p.phase, grad,
                                      self._period, s(self.R), ph.delta_hc, self._diffusion, self._g, ph.rho0, ph.B,
                                      ph.gamma, self._f("_drho")], dev)
            return
        if self._diffusion == K.DIFFUSION["antuono"]:
            launch(k.density_gradient, n, [*csr, p.x, rho, p.mass, p.tags, WALL_TAG, self._period, s(self.R), grad],
                   dev)
            self._halo("_grad_rho")
        launch(k.continuity, n, [*csr, p.x, self._f("velocity"), rho, p.mass, p.tags, WALL_TAG, grad, self._period,
                                 s(self.R), self._coef[3], self._diffusion, self._g, s(self.rho0), s(self.B),
                                 self._f("_drho")], dev)

    def _momentum(self) -> None:
        """Fluid pressure, wall state (Adami) and dv/dt at the current (x, v, rho)."""
        p, nl, k, s = self.particles, self.neighbors, self.K, self._s
        dev, n = p.device, p.n
        rho, v, pr, vw = self._f("density"), self._f("velocity"), self._f("pressure"), self._f("_v_wall")
        csr = [nl.offsets, nl.indices]
        if self.multiphase:
            km, ph = self.KM, self._ph
            launch(km.eos, n, [p.tags, WALL_TAG, p.phase, rho, ph.rho0, ph.B, ph.gamma, ph.p_b, self._clamp, pr], dev)
            npk = len(self.rho0s)
            if ph.p_wall is None or ph.p_wall.shape[0] != n * npk:
                ph.p_wall = wp.zeros(n * npk, dtype=p.dtype, device=dev)
                ph.w_wall = wp.zeros(n * npk, dtype=p.dtype, device=dev)
            launch(km.wall_state, n, [*csr, p.x, v, rho, pr, p.tags, WALL_TAG, p.phase, npk, self._period, s(self.R),
                                      self._g, ph.p_b, self._clamp, vw, ph.p_wall, ph.w_wall], dev)
            self._halo("_v_wall", "_p_wall")  # what the momentum reads of wall neighbours (fluid p: from rho)
            launch(km.momentum, n, [*csr, p.x, v, vw, rho, pr, p.mass, p.tags, WALL_TAG, p.phase, self._period,
                                    s(self.R), ph.c_visc, self._coef[1], ph.eta, self._wall_visc, ph.rho0, ph.B,
                                    ph.gamma, ph.p_b, npk, ph.p_wall, self._g, self._f("_accel")], dev)
            return
        self._pressures()
        self._halo("density", "pressure", "_v_wall")
        launch(k.momentum, n, [*csr, p.x, v, vw, rho, pr, p.mass, p.tags, WALL_TAG, self._period, s(self.R),
                               *self._coef[:3], self._wall_visc, self._g, self._f("_accel")], dev)

    def _halo(self, *names) -> None:
        """Decomposed runs (:class:`~pntwrks_warp.decomposed_wcsph.DecomposedWCSPH`): the halo rows
        of ``names`` from their owners, where the next launch reads neighbours' values."""
        if self.halo is not None:
            self.halo(names)

    def _watch_limits(self, dt: float) -> tuple:
        """Speed^2 and acceleration^2 [SI] at which ``dt`` reaches the acoustic and force limits
        (infinite when the run was allowed beyond its limit: the blow-up watch then decides)."""
        beyond = self._step_limit is not None and self._step_limit[0] > self._step_limit[1] * (1 + 1e-9)
        if beyond:
            return math.inf, math.inf
        v = max(self.scene.time.cfl * self.h / dt - self.c_max, 0.0)
        a = self.h * (0.25 / dt) ** 2
        big = float(np.finfo(np.float64 if self.particles.dtype == wp.float64 else np.float32).max)
        return min(v * v, big), min(a * a, big)

    def _launch(self, dt: float, sync: bool) -> None:
        """One kick-drift-kick step's device work (what a graph records): kick, continuity, drift
        of x and rho, neighbour update, momentum, kick and watch (kernels.wcsph_model)."""
        p, k, s = self.particles, self.K, self._s
        dev, n = p.device, p.n
        if self._watch_args is None or self._watch_args[0] != dt:
            self._watch_args = (dt, *self._watch_limits(dt))
        _, v2, a2 = self._watch_args
        if self.verlet:
            return self._launch_verlet(dt, sync, v2, a2)
        # (fields are looked up at each launch: a host rebuild reorders them into new arrays)
        launch(k.kick, n, [p.tags, WALL_TAG, self._f("velocity"), self._f("_accel"), s(0.5 * dt)], dev)
        self._halo("velocity")
        self._continuity()
        if self.params.shift > 0:  # Fickian shifting at x^n (lists valid), before the drift wraps
            nl, sh = self.neighbors, [self._f("_shift_x"), self._f("_shift_v"), self._f("_shift_rho")]
            launch(k.shift_displacement, n, [nl.offsets, nl.indices, p.x, self._f("velocity"), self._f("density"),
                                             p.mass, p.tags, WALL_TAG, self._period, s(self.R),
                                             s(self.params.shift * self.h * dt), s(0.2 * p.spacing), *sh], dev)
            launch(k.shift, n, [p.tags, WALL_TAG, p.x, self._f("velocity"), self._f("density"), *sh], dev)
        launch(k.drift, n, [p.tags, WALL_TAG, p.x, self._f("velocity"), self._f("density"), self._f("_drho"), s(dt),
                            self._lo, self._period], dev)
        # (with shifting the velocity too: the shift corrected it after its first refresh)
        self._halo("x", "density", *(("velocity",) if self.params.shift > 0 else ()))
        self._update_lists(sync)
        self._momentum()
        if self.multiphase:
            launch(self.KM.kick_watch, n, [p.tags, WALL_TAG, p.phase, self._f("velocity"), self._f("density"),
                                           self._f("_accel"), s(0.5 * dt), s(v2), s(a2), self._ph.rho0,
                                           s(DENSITY_BLOWUP), self._clock, self._first], dev)
        else:
            launch(k.kick_watch, n, [p.tags, WALL_TAG, self._f("velocity"), self._f("density"), self._f("_accel"),
                                     s(0.5 * dt), s(v2), s(a2), s(self.rho0), s(DENSITY_BLOWUP), self._clock,
                                     self._first], dev)
        wp.launch(KN.tick, dim=1, inputs=[self._clock], device=dev)

    def _update_lists(self, sync: bool) -> None:
        """The neighbour skin test and rebuild after a drift (``sync=False``: on the device, no host read)."""
        if not sync:
            self.neighbors.update(sync=False)
            return
        try:
            self.rebuilds += int(self.neighbors.update())
        except NonFiniteError:  # the skin test saw a NaN position: the watch names when and why
            self.check()
            raise NonFiniteError(f"wcsph: particle positions became NaN or infinite at step {self.steps + 1}; "
                                 f"likely cause: {self._cause() or 'a time step too long for the flow'}") from None

    def _fluid_first(self) -> None:
        nl, p = self.neighbors, self.particles
        launch(self.K.fluid_first, p.n, [nl.offsets, nl.indices, p.tags, WALL_TAG, self._n_fluid], p.device)

    def _pressures(self) -> None:
        """Tait pressure of the fluid and Adami's wall state at the current (x, v, rho)."""
        p, k, s = self.particles, self.K, self._s
        dev, n, nl = p.device, p.n, self.neighbors
        rho, v, pr = self._f("density"), self._f("velocity"), self._f("pressure")
        self._pressures_stale = False
        launch(k.eos, n, [p.tags, WALL_TAG, rho, s(self.rho0), s(self.B), self._clamp, pr], dev)
        launch(k.wall_state, n, [nl.offsets, nl.indices, self._n_fluid, p.x, v, rho, pr, p.tags, WALL_TAG,
                                 self._period, s(self.R), self._g, s(self.rho0), s(self.B), self._clamp,
                                 self._f("_v_wall")], dev)

    def _rates(self) -> None:
        """a and d rho/dt at the current (x, v, rho) in one neighbour walk (the Verlet scheme's),
        after the pressures, the wall state and (Antuono's form) the density gradient."""
        p, nl, k, s = self.particles, self.neighbors, self.K, self._s
        dev, n = p.device, p.n
        self._pressures()
        self._halo("density", "pressure", "_v_wall")  # (decomposed runs: the walls' state from their owners)
        csr, rho, grad = [nl.offsets, nl.indices], self._f("density"), self._f("_grad_rho")
        if self._diffusion == K.DIFFUSION["antuono"]:
            launch(k.density_gradient, n, [*csr, p.x, rho, p.mass, p.tags, WALL_TAG, self._period, s(self.R), grad],
                   dev)
            self._halo("_grad_rho")
        launch(k.pack, n, [p.x, self._f("velocity"), rho, p.mass, p.tags, WALL_TAG, self._xm, self._vr], dev)
        launch(k.rates, n, self._rates_inputs(), dev)

    def _rates_inputs(self) -> list:
        """``kernels.wcsph_model.rates``' inputs after ``start`` (also benchmarks/probe_rates_block.py's)."""
        nl, s = self.neighbors, self._s
        return [nl.offsets, nl.indices, self._xm, self._vr, self._f("_v_wall"), self._f("pressure"),
                self._f("_grad_rho"), self._period, s(self.R), *self._coef[:3], self._wall_visc, self._coef[3],
                self._diffusion, self._g, s(self.rho0), s(self.B), self._f("_accel"), self._accel_d, self._f("_drho"),
                self._drho_d]

    def _launch_verlet(self, dt: float, sync: bool, v2: float, a2: float) -> None:
        """One Verlet step's device work (kernels.wcsph_model): pressures and wall state, the
        density gradient (Antuono's form only), both rates in one walk, the update with the watch,
        then the lists' skin test at the new positions."""
        p, k, s = self.particles, self.K, self._s
        dev, n = p.device, p.n
        self._rates()
        launch(k.verlet, n, [p.tags, WALL_TAG, p.x, self._f("velocity"), self._f("density"), self._f("_accel"),
                             self._accel_d, self._f("_drho"), self._drho_d, self._f("_v_prev"), self._f("_rho_prev"),
                             self._f("_accel_d_prev"), self._f("_drho_d_prev"), s(dt), self.params.verlet_euler_every,
                             self._lo, self._period, s(v2), s(a2), s(self.rho0), s(DENSITY_BLOWUP), self._clock,
                             self._first], dev)
        wp.launch(KN.tick, dim=1, inputs=[self._clock], device=dev)
        self._halo("x", "velocity", "density")
        self._update_lists(sync)
        self._pressures_stale = True  # the fluid pressure and the walls' state are the step's start's

    def _advance(self, dt: float, k: int) -> None:
        if self.dt_used != dt:
            self.t0, self.n_steps = self.t, 0
        self.dt_used = dt
        self.n_steps += k
        self.steps += k

    def step(self, dt: float, sync: bool = True) -> None:
        """Advance one step of ``dt`` [s] (kick-drift-kick, or the Verlet scheme: ``physics.integrator``)."""
        dt = float(dt)
        if not (math.isfinite(dt) and dt > 0):
            raise InvalidInputError(f"dt must be a finite number > 0, got {dt}")
        self._launch(dt, sync)
        self._advance(dt, 1)

    def capture(self, dt: float, *, strict: bool = True) -> "WCSPHGraph":
        """Steps of ``dt`` replayed as a CUDA graph (see :class:`WCSPHGraph`)."""
        return WCSPHGraph(self, dt)

    # ------------------------------------------------------------------ time step
    def _max_norm(self, a: np.ndarray) -> float:
        a = a.astype(np.float64)[self._fluid_mask()]
        return float(np.sqrt((a * a).sum(axis=1)).max()) if len(a) else 0.0

    def max_speed(self) -> float:
        return self._max_norm(self._f("velocity").numpy())

    def _max_accel(self) -> float:
        a = self._f("_accel").numpy()
        if self.verlet:  # its rates keep the viscous part apart (zero before the first step)
            a = a + self._accel_d.numpy()
        return self._max_norm(a)

    def dt_limit(self) -> tuple[float, str]:
        """Largest dt [s] and what sets it: acoustic, viscous, density-diffusion or force limit (module docstring)."""
        h, cfl, nu = self.h, self.scene.time.cfl, self.params.nu
        if self.multiphase:
            nu = float(self.nus.max())
        v_now, a_now = self.max_speed(), self._max_accel()
        v, a = max(v_now, self.v_ref), max(a_now, float(np.linalg.norm(self.gravity)))
        c, cname = self.c_max, ("max_k c_k" if self.multiphase else "c0")
        out = [(cfl * h / (c + v), f"acoustic: {cfl:g} h / ({cname} + |v|max) with h = {h:.4g} m, {cname} = {c:.4g} "
                f"m/s, |v|max = {v:.4g} m/s (max of now {v_now:.4g} and 2 sqrt(|g| H) = {self.v_ref:.4g})")]
        if nu > 0:
            out.append((0.125 * h * h / nu, f"viscous: 0.125 h^2 / nu with h = {h:.4g} m, nu = {nu:.4g} m^2/s"))
        if self.params.delta > 0:  # delta-SPH is a density diffusion with D = delta h c: 0.125 h^2 / D
            out.append((0.125 * h / (self.params.delta * c), f"density diffusion: 0.125 h / (physics.delta x {cname}) "
                        f"with physics.delta = {self.params.delta:.4g}, {cname} = {c:.4g} m/s"))
        if a > 0:
            out.append((0.25 * math.sqrt(h / a), f"force: 0.25 sqrt(h / |a|max) with h = {h:.4g} m, |a|max = "
                        f"{a:.4g} m/s^2"))
        return min(out)

    def set_step(self, dt: float, limit: float, what: str) -> None:
        """The run's dt and the limit it was checked against (:class:`Simulation` calls this)."""
        self._step_limit = (float(dt), float(limit), what)
        self._watch_args = None

    # ------------------------------------------------------------------ checks
    def _cause(self) -> str:
        """'dt is Nx the limit ...' where the run steps beyond its limit (time.force_dt), else ''."""
        lim = self._step_limit
        if lim is None or not lim[0] > lim[1] * (1 + 1e-9):
            return ""
        return (f"dt = {lim[0]:.4g} s is {lim[0] / lim[1]:.3g}x the stability limit {lim[1]:.4g} s ({lim[2]}), run "
                "with time.force_dt = true")

    def check(self) -> None:
        """Read the step watch (one host sync) and raise what it saw (module docstring)."""
        self.rebuilds += self.neighbors.check()
        first = self._first.numpy()
        if np.all(first == _NO_STEP):
            return
        kind = int(np.argmin(first))
        step = int(first[kind])
        dt = self.dt_used or 0.0
        when = f"at step {step} (t = {step * dt:.6g} s)"
        cause = self._cause()
        if kind == K.WATCH_NONFINITE:
            raise NonFiniteError(f"wcsph: a fluid particle's velocity, acceleration or density became NaN or infinite "
                                 f"{when}; likely cause: {cause or 'a time step too long for the flow'}")
        if kind == K.WATCH_DENSITY:
            why = cause or ("the flow is faster than the weakly-compressible assumption allows: raise physics.c0 "
                            "(at least 10 x the largest speed)")
            ref = "its phase's rest density" if self.multiphase else f"rho0 = {self.rho0:g} kg/m^3"
            raise StabilityError(f"wcsph: a fluid particle's density left {ref} by more than "
                                 f"{DENSITY_BLOWUP:.0%} {when}: the run blew up; likely cause: {why}")
        what = "speed" if kind == K.WATCH_SPEED else "acceleration"
        limit = ("the acoustic limit time.cfl h / (c0 + |v|)" if kind == K.WATCH_SPEED
                 else "the force limit 0.25 sqrt(h / |a|)")
        limits = self._watch_limits(dt) if dt > 0 else (math.nan, math.nan)
        allowed = math.sqrt(limits[0 if kind == K.WATCH_SPEED else 1])
        raise StabilityError(f"wcsph: a fluid particle's {what} passed {allowed:.4g} (SI), where dt = {dt:.4g} s "
                             f"reaches {limit}, {when}; use a smaller time.dt or time.safety, or time.force_dt = true "
                             "to run on under the blow-up watch")

    # ------------------------------------------------------------------ output
    def diagnostics(self) -> dict:
        """Kinetic, potential and total energy [J (2D: J/m)], fluid mass [kg], max |rho/rho0 - 1|,
        max speed, dt, neighbour builds."""
        p = self.particles
        f = self._fluid_mask()
        m = p.mass.numpy().astype(np.float64)[f]
        v = self._f("velocity").numpy().astype(np.float64)[f]
        x = p.x.numpy().astype(np.float64)[f, : self.dim]
        rho = self._f("density").numpy().astype(np.float64)[f]
        ke = 0.5 * float((m * (v * v).sum(axis=1)).sum())
        pe = -float((m * (x @ self.gravity)).sum())
        rho0, extra = self.rho0, {}
        if self.multiphase:  # each phase's rest density; mass and volume sum(m / rho) per phase
            k = p.phase.numpy()[f]
            rho0 = self.rho0s[k]
            extra = {"phase_mass": {int(q): float(m[k == q].sum()) for q in self.phases_present},
                     "phase_volume": {int(q): float((m / rho)[k == q].sum()) for q in self.phases_present}}
        return {"t": self.t, "step": self.steps, "dt": self.dt_used, "kinetic_energy": ke, "potential_energy": pe,
                "energy": ke + pe, "mass": float(m.sum()),
                "max_density_deviation": float(np.abs(rho / rho0 - 1.0).max()),
                "max_speed": float(np.sqrt((v * v).sum(axis=1)).max()), "neighbor_builds": self.neighbors.n_builds,
                **extra}

    def output(self, names) -> dict:
        """Requested fields as NumPy arrays in the original particle order."""
        p = self.particles
        out = {}
        if self._pressures_stale and {"pressure", "density"} & set(names):
            self._pressures()  # (the Verlet step's pressures are its start's)
        for name in names:
            if name in ("tags", "phase"):
                out[name] = p.get(name)
            elif name in ("velocity", "speed"):
                v = p.to_original(self._f("velocity"))[:, : self.dim]
                out[name] = v if name == "velocity" else np.linalg.norm(v, axis=1)
            elif name in ("pressure", "density"):
                out[name] = p.to_original(self._f(name))
            elif name in p.fields:
                out[name] = p.to_original(p.fields[name])
            else:
                raise InvalidSceneError(f"output.fields: the wcsph model has no field {name!r}")
        return out

    def summary(self) -> dict:
        d = self.diagnostics()
        lim = self.dt_limit()
        return {"final": d, "initial": self.initial, "particles": self.particles.n, "fluid_particles": self.n_fluid,
                "wall_particles": self.particles.n - self.n_fluid, "c0": self.c0, "h": self.h,
                **({"sound_speeds": self.cs.tolist()} if self.multiphase else {}),
                "mass_change": d["mass"] - self.initial["mass"], "energy_change": d["energy"] - self.initial["energy"],
                "max_density_deviation": d["max_density_deviation"], "neighbor_builds": self.neighbors.n_builds,
                "stable_dt": lim[0], "stability": lim[1]}

    # ------------------------------------------------------------------ restart
    _STATE = ("velocity", "density", "_accel", "_drho")

    def _state_names(self) -> tuple:
        """What a restart keeps: ``_STATE``, and the Verlet scheme's previous step."""
        return self._STATE + (("_v_prev", "_rho_prev", "_accel_d_prev", "_drho_d_prev") if self.verlet else ())

    def load_state(self, fields: dict, t: float, dt: float, steps: int) -> None:
        raise OutputError("the wcsph model restarts only from frames that keep the restart state (the newest frames "
                          "of a run with output.restart_data = true)")

    def restart_state(self) -> tuple[dict, dict]:
        """Particle order, positions, state and accelerations, the lists (rows and build
        positions), the watch and the clock: the continuation is bit for bit the uninterrupted
        run's."""
        p, nl = self.particles, self.neighbors
        arrays = {"perm": p.perm_wp.numpy(), "x": p.x.numpy(), **nl.restart_rows(),
                  "first": self._first.numpy(), "clock": self._clock.numpy()}
        arrays.update({name: self._f(name).numpy().copy() for name in self._state_names()})
        attrs = {"t0": self.t0, "n_steps": self.n_steps, "steps": self.steps, "dt_used": self.dt_used,
                 "neighbor_builds": nl.n_builds, "rebuilds": self.rebuilds}
        return arrays, attrs

    def load_restart(self, arrays: dict, attrs: dict) -> None:
        """Restore :meth:`restart_state` on the set rebuilt from the run's start (as the tracers
        do: the saved order, the lists rebuilt from their build positions, then the state)."""
        p, nl = self.particles, self.neighbors
        saved = np.asarray(arrays["perm"], dtype=np.int64)
        p.restore_order(saved)
        nl.restore_rows(arrays, attrs["neighbor_builds"])
        if not np.array_equal(p.perm, saved):
            raise OutputError("rebuilding the neighbour lists of the restart changed the particle order")
        p.x.assign(arrays["x"])
        for name in self._state_names():
            self._f(name).assign(arrays[name])
        self._first.assign(arrays["first"])
        self._clock.assign(arrays["clock"])
        self.t0, self.n_steps, self.steps = float(attrs["t0"]), int(attrs["n_steps"]), int(attrs["steps"])
        self.dt_used = None if attrs["dt_used"] is None else float(attrs["dt_used"])
        self.rebuilds = int(attrs["rebuilds"])
        # pressure and wall state of the saved state (its accelerations are the saved ones)
        accel = self._f("_accel").numpy().copy()  # (a CPU array's numpy() is a view)
        self._momentum()
        self._f("_accel").assign(accel)


class WCSPHGraph:
    """The model's steps replayed from one recorded sync-free step (a CUDA graph; the neighbour
    rebuild sits in a conditional node, :meth:`NeighborList.update` with ``sync=False``). On the
    CPU, or where capture fails, the same sync-free launches run one by one. Same interface as
    :class:`~pntwrks_warp.models.field.ModelGraph`."""

    blocked = None

    def __init__(self, model: ModelWCSPH, dt: float):
        self.model, self.dt = model, float(dt)
        self.graph, self.error, self.replays = None, None, 0

    def _record(self):
        m = self.model
        if not m.neighbors.sync_free:  # buffers reserved and kernels loaded outside the capture
            m.step(self.dt, sync=False)
            # a host build (the first step, or one since the record) put the particle arrays and
            # lists in new arrays: a record made before points at the old ones
            self.graph = None
            return True
        dev = m.particles.device
        if dev.is_cuda and self.graph is None and self.error is None:
            try:
                with wp.ScopedCapture(device=dev) as cap:
                    m._launch(self.dt, sync=False)
                self.graph = cap.graph
            except Exception as e:  # e.g. a driver without conditional graph nodes
                self.error = f"{type(e).__name__}: {e}"
        return False

    def run(self, steps: int) -> None:
        """Advance ``steps`` steps of ``dt``; the model's :meth:`~ModelWCSPH.check` reads the
        watch and counts the rebuilds at frames."""
        m, k = self.model, int(steps)
        while k > 0:
            if self._record():
                k -= 1
                continue
            if self.graph is not None:
                try:
                    wp.capture_launch(self.graph)
                    self.replays += 1
                except RuntimeError as e:  # instantiation refused (see motion.StepGraph._replay)
                    if self.graph.graph_exec is not None or "Graph creation error" not in str(e):
                        raise
                    self.graph, self.error = None, f"{type(e).__name__}: {e}"
                    m._launch(self.dt, sync=False)
            else:
                m._launch(self.dt, sync=False)
            m._advance(self.dt, 1)
            k -= 1
