"""Large-deformation elastic solid on particles, total-Lagrangian SPH (model ``solid``).

Formulation (kernels and formulas in :mod:`pntwrks_warp.kernels.solid`): the neighbour lists,
the kernel gradients and their Bonet & Lok (1999) correction L_i are made ONCE in the reference
configuration and never change; the deformation gradient F_i = sum_j V_j (x_j - x_i) (x) L_i
grad W_ij is exact for any affine motion (the patch test); the first Piola-Kirchhoff stress comes
from a hyperelastic energy, St Venant-Kirchhoff Psi = lambda/2 (tr E)^2 + mu E:E or compressible
neo-Hookean Psi = mu/2 (tr C - 3) - mu ln J + lambda/2 (ln J)^2 (``physics.material``), both
frame indifferent; the internal force is the exact gradient of the discrete strain energy
sum_i V_i Psi(F_i), so momentum and angular momentum are conserved and, with the symplectic
kick-drift-kick step, energy is bounded. Lame constants from ``E`` and ``poisson_ratio``
(lambda = E nu / ((1 + nu)(1 - 2 nu)), mu = E / (2 (1 + nu))); 2D is plane strain.

Zero-energy modes: F_i from neighbour differences does not see a particle-scale zigzag (on a
lattice it leaves F = I exactly), so nothing resists it. ``physics.hourglass`` = alpha_HG adds
Ganzenmueller's (2015) pair penalty against the part of each pair's separation that the mean
F of the pair does not predict (0: off; tests/test_solid.py shows the mode without and with it).
The penalty is not the gradient of a potential: the diagnostics count the energy it stores with
F held fixed, and the total still wanders (oscillates, without a secular drift) by about
alpha_HG x 2 % of the vibration energy on the oscillating plate; larger alpha_HG also stiffens
bending (alpha_HG = 1 shortened the plate's period by 2.5 %, 10 by 15 %), so the default is 0.1,
which still cuts the non-affine (zigzag) residual 2-3x (benchmarks/bench_solid.py).
``physics.viscosity`` = alpha adds Monaghan's artificial viscosity (default 0: off);
``physics.damping`` = zeta [1/s] a mass-proportional damping -zeta v for quasi-static solves
(dynamic relaxation), applied exactly over each half kick.

Particles (:func:`make_particles`): the cell-centred lattice of spacing dx = ``particles.spacing``
filling the box ``[domain.lo, domain.hi]`` (n = round(extent / dx) per axis), volume dx^dim, mass
rho0 dx^dim, optionally moved off the lattice by ``physics.perturb`` dx (seeded). Tags:
``interior`` 0, ``clamped`` 1 (centre inside the box ``physics.clamp_lo .. clamp_hi``; held at
X + u_c(t), u_c = ``clamp_displacement`` x min(t / ramp, 1)), ``loaded`` 2 (the outer layer on
``physics.traction_side``, each particle carrying the dead load ``traction`` x dx^(dim-1), the
nominal traction on its share of the reference face, ramped alike). Free surfaces are natural
(no condition: the correction makes F exact there). ``[initial]`` gives the velocity components
u, v (, w) [m/s] as numbers or expressions of the reference x, y, z. ``physics.gravity`` is a
body acceleration.

Time step (:meth:`ModelSolid.dt_limit`): dt <= cfl h / c, c = sqrt((lambda + 2 mu) / rho0) the
longitudinal wave speed, h = R / 2 (R = ``neighbors.support`` dx), cfl = ``time.cfl``; the run
takes ``time.safety`` (0.9) of it, and a ``time.dt`` beyond it is refused unless
``time.force_dt``. The watch (every step, read at frames by :meth:`ModelSolid.check`) stops a run
whose velocities turn NaN or whose particles invert (J = det F <= 0) with a StabilityError or
NonFiniteError naming the step, and, where the run was forced past its limit, the multiple.

A step does no host work (the watch's step numbers come from a device clock), so with
``time.graph`` it replays as one CUDA graph (:class:`SolidGraph`), except while ``physics.ramp``
changes the clamp and load from step to step.

Accuracy: on bending (the oscillating plate) the error is set by the support radius over the
thickness, R / H (first-order corrected gradients near the free surfaces, where bending strains
peak), and falls about as (R / H)^1.7 (benchmarks/bench_solid.py). The lists hold no skin
(``neighbors.skin`` is not used: they never change).

Outputs: ``displacement`` x - X and ``velocity`` (vectors), ``stress`` (the Cauchy stress
sigma = P F^T / J in Voigt order: 2D xx, yy, zz, xy; 3D xx, yy, zz, xy, yz, zx) [Pa],
``von_mises`` [Pa], ``speed``, ``J``, ``tags``; the written positions are the deformed ones, so
the USD file is the animation of the deforming body.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Optional

import numpy as np
import warp as wp

from ..config import from_dict, spec
from ..errors import InvalidInputError, InvalidSceneError, NeighborError, NonFiniteError, OutputError, StabilityError
from ..expressions import Expression
from ..kernels import neighbors as KN
from ..kernels import solid as K
from ..neighbors import NeighborList
from ..particles import Domain, ParticleSet
from .particle_base import ParticleModelBase
from ..runtime import launch, scalar

__all__ = ["ModelSolid", "SolidGraph", "SolidParams", "cauchy_stress", "lame", "make_particles", "von_mises"]

SIDES = ("xmin", "xmax", "ymin", "ymax", "zmin", "zmax")
CLAMP_TAG, LOAD_TAG = 1, 2
_NO_STEP = 2**31 - 1


@dataclass
class SolidParams:
    material: str = spec("neo_hookean", choices=tuple(K.MATERIALS), doc="hyperelastic material: 'svk' (St Venant-"
                         "Kirchhoff) or 'neo_hookean' (compressible, Psi = mu/2 (tr C - 3) - mu ln J + lambda/2 "
                         "(ln J)^2)")
    E: float = spec(1.0e6, gt=0.0, doc="Young's modulus E [Pa]")
    poisson_ratio: float = spec(0.3, gt=-1.0, max=0.49, doc="Poisson's ratio nu [-] (2D: plane strain)")
    rho0: float = spec(1000.0, gt=0.0, doc="reference density rho0 [kg/m^3]")
    kernel: str = spec("wendland_c2", choices=("wendland_c2", "cubic_spline"), doc="smoothing kernel, support R = "
                       "neighbors.support x dx, h = R/2")
    correction: bool = spec(True, doc="Bonet & Lok (1999) kernel-gradient correction L_i (false: plain SPH gradients, "
                            "F not exact at free surfaces)")
    hourglass: float = spec(0.1, min=0.0, doc="hourglass (zero-energy mode) control alpha_HG of Ganzenmueller (2015) "
                            "[-] (0: off; it is not derived from a potential: larger values stiffen bending and let "
                            "the energy wander, benchmarks/bench_solid.py)")
    viscosity: float = spec(0.0, min=0.0, doc="Monaghan artificial viscosity alpha [-] (Pi_ij with alpha c h; 0: off)")
    damping: float = spec(0.0, min=0.0, doc="mass-proportional damping zeta [1/s] (dv/dt = ... - zeta v; for quasi-"
                          "static solves by dynamic relaxation; 0: off)")
    gravity: Optional[list[float]] = spec(None, length=(2, 3), doc="body acceleration g [m/s^2]; default zero")
    clamp_lo: Optional[list[float]] = spec(None, length=(2, 3), doc="lower corner of the box of clamped particles [m] "
                                           "(with clamp_hi; default: no clamp)")
    clamp_hi: Optional[list[float]] = spec(None, length=(2, 3), doc="upper corner of the box of clamped particles [m]")
    clamp_displacement: Optional[list[float]] = spec(None, length=(2, 3), doc="prescribed displacement u_c of the "
                                                     "clamped particles [m] (reached after physics.ramp); default zero")
    traction: Optional[list[float]] = spec(None, length=(2, 3), doc="nominal traction (dead load) on "
                                           "physics.traction_side [Pa], each particle of its outer layer carrying "
                                           "traction x dx^(dim-1)")
    traction_side: Optional[str] = spec(None, choices=SIDES, doc="face of the box loaded by physics.traction")
    ramp: float = spec(0.0, min=0.0, doc="time over which clamp_displacement and traction rise linearly from 0 [s] "
                       "(0: at once)")
    perturb: float = spec(0.0, min=0.0, max=0.3, doc="random displacement of each particle off the lattice in the "
                          "reference configuration, uniform in [0, perturb dx) per axis (seeded by scene.seed) [-]")


def _params(scene) -> SolidParams:
    return from_dict(SolidParams, scene.physics or {}, "physics")


def lame(E: float, nu: float) -> tuple[float, float]:
    """Lame constants (lambda, mu) [Pa] of Young's modulus E [Pa] and Poisson's ratio nu."""
    return E * nu / ((1 + nu) * (1 - 2 * nu)), E / (2 * (1 + nu))


def cauchy_stress(F: np.ndarray, P: np.ndarray) -> np.ndarray:
    """sigma = P F^T / det F for (N, 3, 3) arrays [Pa]."""
    J = np.linalg.det(F)
    return np.einsum("nik,njk->nij", P, F) / J[:, None, None]


def von_mises(sig: np.ndarray) -> np.ndarray:
    """von Mises stress sqrt(3/2 s:s) of (N, 3, 3) Cauchy stresses, s the deviator [Pa]."""
    dev = sig - np.trace(sig, axis1=1, axis2=2)[:, None, None] / 3.0 * np.eye(3)
    return np.sqrt(1.5 * np.einsum("nij,nij->n", dev, dev))


def _vector(scene, params, key: str) -> Optional[np.ndarray]:
    v = getattr(params, key)
    d = scene.scene.dim
    if v is None:
        return None
    if len(v) != d:
        raise InvalidSceneError(f"physics.{key}: expected {d} entries for a {d}D scene, got {len(v)}")
    return np.asarray(v, dtype=np.float64)


def _layout(scene):
    params = _params(scene)
    dx = scene.particles.spacing
    if any(scene.domain.periodic or ()):
        raise InvalidSceneError("domain.periodic: the solid model's body is the domain box; it has no periodic axes")
    lo = np.asarray(scene.domain.lo, dtype=np.float64)
    ext = np.asarray(scene.domain.hi, dtype=np.float64) - lo
    n = np.maximum(1, np.rint(ext / dx)).astype(np.int64)
    return params, lo, n


def particle_domain(scene) -> Domain:
    """The box of the body's lattice (the domain, rounded to whole spacings)."""
    _, lo, n = _layout(scene)
    return Domain(tuple(lo), tuple(lo + n * scene.particles.spacing), (False,) * len(lo))


def make_particles(scene, device, dtype) -> ParticleSet:
    """The body's reference lattice (module docstring): tags ``interior`` 0, ``clamped`` 1,
    ``loaded`` 2; volume dx^dim, mass rho0 dx^dim."""
    params, lo, n = _layout(scene)
    d, dx = scene.scene.dim, scene.particles.spacing
    count = math.prod(int(k) for k in n)
    if count > 5e7:
        raise InvalidSceneError(f"particles.spacing = {dx:g} gives a lattice of {count:.3g} sites (limit 5e7)")
    axes = [lo[a] + (np.arange(n[a]) + 0.5) * dx for a in range(d)]
    x = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, d)
    tags = np.zeros(len(x), np.int32)
    if params.traction is not None or params.traction_side is not None:
        if params.traction is None or params.traction_side is None:
            raise InvalidSceneError("physics.traction and physics.traction_side go together: give both or neither")
        _vector(scene, params, "traction")
        if params.traction_side not in SIDES[: 2 * d]:
            raise InvalidSceneError(f"physics.traction_side: {params.traction_side!r} is not a side of a {d}D box")
        a, hi_side = SIDES.index(params.traction_side) // 2, SIDES.index(params.traction_side) % 2
        edge = axes[a][-1] if hi_side else axes[a][0]
        tags[np.abs(x[:, a] - edge) < 0.25 * dx] = LOAD_TAG
    c_lo, c_hi = _vector(scene, params, "clamp_lo"), _vector(scene, params, "clamp_hi")
    if (c_lo is None) != (c_hi is None):
        raise InvalidSceneError("physics.clamp_lo and physics.clamp_hi go together: give both or neither")
    if c_lo is not None:
        for a in range(d):
            if not c_hi[a] > c_lo[a]:
                raise InvalidSceneError(f"physics.clamp_hi[{a}] = {c_hi[a]:g} must be greater than "
                                        f"physics.clamp_lo[{a}] = {c_lo[a]:g}")
        inside = np.all((x >= c_lo) & (x <= c_hi), axis=1)
        if not inside.any():
            raise InvalidSceneError(f"physics.clamp_lo/clamp_hi: the clamp box holds no particle centre at "
                                    f"particles.spacing = {dx:g} m")
        if inside.all():
            raise InvalidSceneError("physics.clamp_lo/clamp_hi: the clamp box holds every particle: nothing would move")
        tags[inside] = CLAMP_TAG
    elif params.clamp_displacement is not None:
        raise InvalidSceneError("physics.clamp_displacement needs a clamp box (physics.clamp_lo, physics.clamp_hi)")
    if params.perturb > 0:
        rng = np.random.default_rng(scene.scene.seed)
        x = x + params.perturb * dx * rng.random(x.shape)
    return ParticleSet.from_numpy(x, tags=tags, tag_names={"interior": 0, "clamped": CLAMP_TAG, "loaded": LOAD_TAG},
                                  volume=dx**d, mass=params.rho0 * dx**d, spacing=dx, domain=particle_domain(scene),
                                  device=device, dtype=dtype)


class ModelSolid(ParticleModelBase):
    """Total-Lagrangian SPH elastic solid (module docstring).

    Attributes:
        neighbors: the :class:`NeighborList` of the reference configuration (radius R, no skin),
            built once.
        lam, mu: Lame constants [Pa]; c: longitudinal wave speed [m/s]; h = R/2 [m].
    """

    name = "solid"
    output_fields = ("displacement", "velocity", "stress", "von_mises", "speed", "J", "tags", "phase")
    units = {"displacement": "m", "velocity": "m/s", "stress": "Pa", "von_mises": "Pa", "speed": "m/s", "J": "1",
             "tags": "1", "phase": "1"}
    static_outputs = ("tags", "phase")  # carried by the particles, never changed
    fixed_points = False
    uses_safety = True
    moving_neighbors = True  # (for the memory estimate: the lists are built once, in the reference configuration)
    Params = SolidParams
    state_fields = ("displacement", "velocity")
    make_particles = staticmethod(make_particles)
    particle_domain = staticmethod(particle_domain)
    INITIAL = ("u", "v", "w")

    def __init__(self, scene, particles: ParticleSet, owned: int | None = None):
        self.scene, self.particles = scene, particles
        p = particles
        # A rank of a decomposed run (pntwrks_warp.decomposed_solid) holds its owned rows first, then
        # its halo (``owned`` of them; its lists do not reorder): only the owned rows are checked,
        # integrated and summed; ``_halo(names)`` refreshes the halo rows of fields inside the step.
        self.n_own = p.n if owned is None else int(owned)
        self._halo = None
        scene.check_tables({"physics", "neighbors", "initial"}, "solid")
        self.params = prm = _params(scene)
        self._check_output_fields(["displacement", "velocity", "von_mises"])
        self.dim, dx = p.dim, p.spacing
        self.R = scene.neighbors.support * dx
        self.h = 0.5 * self.R
        self.lam, self.mu = lame(prm.E, prm.poisson_ratio)
        self.c = math.sqrt((self.lam + 2 * self.mu) / prm.rho0)
        self.gravity = _vector(scene, prm, "gravity")
        if self.gravity is None:
            self.gravity = np.zeros(self.dim)
        for what, v in (("physics.E", prm.E), ("physics.rho0", prm.rho0), ("lambda + 2 mu", self.lam + 2 * self.mu)):
            self._fits(v, what)
        nb = scene.neighbors
        self.neighbors = NeighborList(p, self.R, skin=0.0, min_neighbors=nb.min_neighbors, reorder=nb.reorder,
                                      grid=nb.grid, cell_split=nb.cell_split)
        self.K = K.make_solid_kernels(self.dim, p.dtype, prm.kernel)
        npf = np.float64 if p.dtype == wp.float64 else np.float32
        tags = p.tags.numpy()
        self.n_clamped = int((tags[: self.n_own] == CLAMP_TAG).sum())
        if owned is not None and not np.array_equal(p.perm, np.arange(p.n)):
            raise InvalidInputError("a rank's part of a decomposed solid needs neighbors.reorder = false (owned rows "
                                    "first)")
        X = p.x.numpy().copy()
        self._u_c = np.zeros(3)
        if prm.clamp_displacement is not None:
            self._u_c[: self.dim] = _vector(scene, prm, "clamp_displacement")
        f_ext = np.zeros((p.n, 3))
        if prm.traction is not None:
            f_ext[tags == LOAD_TAG, : self.dim] = np.asarray(prm.traction) * dx ** (self.dim - 1)
        v0 = self._initial(X[:, : self.dim].astype(np.float64), tags)
        zero3 = np.zeros((p.n, 3), dtype=npf)
        mat = self.K.mat
        eye = np.tile(np.eye(3, dtype=npf), (p.n, 1, 1))
        for name, init, dt in (("_X", X, None), ("velocity", v0.astype(npf), None), ("_accel", zero3, None),
                               ("_f_ext", f_ext.astype(npf), None), ("_L", eye, mat), ("_F", eye, mat),
                               ("_P", np.zeros_like(eye), mat), ("_psi", np.zeros(p.n, npf), None),
                               ("_J", np.ones(p.n, npf), None), ("_e_hg", np.zeros(p.n, npf), None)):
            a = wp.array(init, dtype=dt, device=p.device) if dt is not None else p.internal_array(init)
            p.add_field(name, p.internal_array(a))
        self._s = lambda v: scalar(p.dtype, v)
        v3 = p.x.dtype
        g3 = np.zeros(3)
        g3[: self.dim] = self.gravity
        self._g = v3(*g3)
        self._v3 = v3
        self._material = K.MATERIALS[prm.material]
        self._first = wp.array([_NO_STEP] * 2, dtype=wp.int32, device=p.device)
        self._clock = wp.zeros(1, dtype=wp.int32, device=p.device)  # steps done (the watch's step numbers)
        self.t0, self.n_steps, self.steps, self.dt_used = 0.0, 0, 0, None
        self._step_limit = None
        flags, rim = wp.zeros(1, dtype=wp.int32, device=p.device), wp.zeros(1, dtype=wp.int32, device=p.device)
        for n, base, fl in ((self.n_own, 0, flags), (p.n - self.n_own, self.n_own, rim)):  # halo rows: not checked
            launch(self.K.correction, n, [self.neighbors.offsets, self.neighbors.indices, self._f("_X"), p.volume,
                                          self._s(self.R), int(prm.correction), self._f("_L"), fl], p.device, base=base)
        if flags.numpy()[0]:
            counts = self.neighbors.counts_within().numpy()
            raise NeighborError(f"the kernel-gradient correction is singular for some particles (fewest neighbours "
                                f"within the support: {int(counts.min())}): use a larger neighbors.support (now "
                                f"{nb.support:g} h)")
        self._forces(0.0)  # at x = X: the clamp moves to X + u_c from the first step on
        self.initial = self.diagnostics()

    # ------------------------------------------------------------------ helpers
    def _initial(self, X: np.ndarray, tags: np.ndarray) -> np.ndarray:
        """``[initial]`` velocity components (numbers or expressions of the reference x, y, z)."""
        init = self.scene.initial or {}
        keys = self.INITIAL[: self.dim]
        for key in init:
            if key not in keys:
                raise InvalidSceneError(f"initial.{key}: the solid model's initial values are {', '.join(keys)} "
                                        "(velocity components [m/s])")
        sc = self.scene
        center = [0.5 * (lo + hi) for lo, hi in zip(sc.domain.lo, sc.domain.hi)]
        rng = np.random.default_rng(sc.scene.seed)
        pts = np.zeros((len(X), 3))
        pts[:, : self.dim] = X
        v = np.zeros((len(X), 3))
        for a, key in enumerate(keys):
            if key in init:
                v[:, a] = Expression(init[key], f"initial.{key}")(pts, 0.0, center=center, rng=rng)
                self._fits(max(float(np.abs(v[:, a]).max()), 1.0), f"initial.{key}")
        v[tags == CLAMP_TAG] = 0.0
        return v

    def _ramp(self, t: float) -> tuple[float, float]:
        """Load factor in [0, 1] at t and its rate [1/s]."""
        r = self.params.ramp
        if r <= 0 or t >= r:
            return 1.0, 0.0
        return t / r, 1.0 / r

    def _forces(self, t: float) -> None:
        """F, P, Psi, J and the accelerations at the current positions (load factor of time t)."""
        p, nl, k, s, prm = self.particles, self.neighbors, self.K, self._s, self.params
        csr = [nl.offsets, nl.indices]
        launch(k.deformation, p.n, [*csr, self._f("_X"), p.x, p.volume, self._f("_L"), s(self.R), s(self.lam),
                                    s(self.mu), self._material, self._f("_F"), self._f("_P"), self._f("_psi"),
                                    self._f("_J")], p.device)
        launch(k.forces, self.n_own, [*csr, self._f("_X"), p.x, self._f("velocity"), p.volume, p.mass, self._f("_L"),
                               self._f("_F"), self._f("_P"), p.tags, CLAMP_TAG, s(self.R), s(prm.hourglass * prm.E),
                               s(prm.viscosity * self.c * self.h), s(0.01 * self.h**2), s(prm.rho0), self._g,
                               s(self._ramp(t)[0]), self._f("_f_ext"), self._f("_accel"), self._f("_e_hg")], p.device)

    # ------------------------------------------------------------------ the step
    def _launch(self, dt: float, t1: float) -> None:
        """One kick-drift-kick step's device work, ending at t1 (what a graph records: no host
        reads; with physics.ramp the clamp and load of t1 are host numbers, so no graph then)."""
        p, k, s = self.particles, self.K, self._s
        decay = s(math.exp(-0.5 * self.params.damping * dt))
        v, a = self._f("velocity"), self._f("_accel")
        f, rate = self._ramp(t1)
        launch(k.kick_drift, self.n_own, [p.tags, CLAMP_TAG, self._f("_X"), p.x, v, a, s(0.5 * dt), decay, s(dt),
                                          self._v3(*(f * self._u_c)), self._v3(*(rate * self._u_c))], p.device)
        if self._halo is not None:  # a rank: the neighbours' new positions (and velocities, which the viscosity reads)
            self._halo(("x", "velocity") if self.params.viscosity > 0 else ("x",))
        self._forces(t1)
        launch(k.kick_watch, self.n_own, [p.tags, CLAMP_TAG, v, a, s(0.5 * dt), decay, self._f("_J"), self._clock,
                                   self._first], p.device)
        wp.launch(KN.tick, dim=1, inputs=[self._clock], device=p.device)

    def _advance(self, dt: float, k: int) -> None:
        if self.dt_used != dt:
            self.t0, self.n_steps = self.t, 0
        self.dt_used = dt
        self.n_steps += k
        self.steps += k

    def step(self, dt: float) -> None:
        """Advance one kick-drift-kick step of ``dt`` [s] (module docstring)."""
        dt = float(dt)
        if not (math.isfinite(dt) and dt > 0):
            raise InvalidInputError(f"dt must be a finite number > 0, got {dt}")
        self._launch(dt, self.t + dt)
        self._advance(dt, 1)

    def capture(self, dt: float, *, strict: bool = True):
        """Steps of ``dt`` replayed as a CUDA graph (:class:`SolidGraph`), or None where
        ``physics.ramp`` makes each step's clamp and load differ (``strict``: InvalidInputError)."""
        if self.params.ramp > 0:
            if strict:
                raise InvalidInputError("the solid model's steps cannot be replayed as a graph while physics.ramp > 0 "
                                        "(each step's clamp displacement and load differ)")
            return None
        return SolidGraph(self, dt)

    # ------------------------------------------------------------------ time step
    def dt_limit(self) -> tuple[float, str]:
        """Largest dt [s]: cfl h / c (module docstring)."""
        cfl = self.scene.time.cfl
        return cfl * self.h / self.c, (f"wave speed: {cfl:g} h / c with h = {self.h:.4g} m and c = sqrt((lambda + 2 mu)"
                                       f" / rho0) = {self.c:.4g} m/s")

    def set_step(self, dt: float, limit: float, what: str) -> None:
        """The run's dt and the limit it was checked against (:class:`Simulation` calls this)."""
        self._step_limit = (float(dt), float(limit), what)

    def _cause(self) -> str:
        lim = self._step_limit
        if lim is None or not lim[0] > lim[1] * (1 + 1e-9):
            return ""
        return (f"dt = {lim[0]:.4g} s is {lim[0] / lim[1]:.3g}x the stability limit {lim[1]:.4g} s ({lim[2]}), run "
                "with time.force_dt = true")

    def check(self) -> None:
        """Read the watch (one host sync) and raise what it saw (module docstring)."""
        first = self._first.numpy()
        if np.all(first == _NO_STEP):
            return
        kind = int(np.argmin(first))
        step = int(first[kind])
        when = f"at step {step} (t = {step * (self.dt_used or 0.0):.6g} s)"
        cause = self._cause() or "a time step too long for the wave speed, or a load beyond what the material holds"
        if kind == K.WATCH_NONFINITE:
            raise NonFiniteError(f"solid: a particle's velocity or deformation became NaN or infinite {when}; likely "
                                 f"cause: {cause}")
        raise StabilityError(f"solid: a particle was inverted (J = det F <= 0) {when}: the run blew up or the body "
                             f"was crushed; likely cause: {cause}")

    # ------------------------------------------------------------------ output
    def _stress(self) -> np.ndarray:
        """Cauchy stress (N, 3, 3) [Pa], internal order (a rank's halo rows: zero, their F is not computed
        from all their neighbours)."""
        F, P = self._f("_F").numpy().astype(np.float64), self._f("_P").numpy().astype(np.float64)
        F[self.n_own:], P[self.n_own:] = np.eye(3), 0.0
        return cauchy_stress(F, P)

    def partial_diagnostics(self) -> dict:
        """``{name: (value, op)}`` over the owned rows (all of them on one process): the kinetic,
        strain, hourglass and load-potential energy ('sum'), max displacement and von Mises
        stress ('max'), min J ('min'); a decomposed run reduces them across ranks by ``op``."""
        p, n = self.particles, self.n_own
        m = p.mass.numpy()[:n].astype(np.float64)
        vol = p.volume.numpy()[:n].astype(np.float64)
        v = self._f("velocity").numpy()[:n].astype(np.float64)
        x = p.x.numpy()[:n].astype(np.float64)
        u = x - self._f("_X").numpy()[:n].astype(np.float64)
        g3 = np.zeros(3)
        g3[: self.dim] = self.gravity
        load = self._ramp(self.t)[0]
        f_ext = self._f("_f_ext").numpy()[:n].astype(np.float64)
        return {"kinetic_energy": (0.5 * float((m * (v * v).sum(axis=1)).sum()), "sum"),
                "strain_energy": (float((vol * self._f("_psi").numpy()[:n].astype(np.float64)).sum()), "sum"),
                "hourglass_energy": (float(self._f("_e_hg").numpy()[:n].astype(np.float64).sum()), "sum"),
                "potential_energy": (-float((m * (x @ g3)).sum()) - load * float((f_ext * x).sum()), "sum"),
                "max_displacement": (float(np.sqrt((u * u).sum(axis=1)).max()), "max"),
                "max_von_mises": (float(von_mises(self._stress()[:n]).max()), "max"),
                "min_J": (float(self._f("_J").numpy()[:n].min()), "min")}

    def diagnostics(self, parts: dict | None = None) -> dict:
        """Kinetic, strain, hourglass-penalty (:mod:`~pntwrks_warp.kernels.solid`) and
        load-potential energy and their sum [J (2D: J/m)], max displacement
        [m], max von Mises stress [Pa], min J, dt (``parts``: :meth:`partial_diagnostics` reduced
        over the ranks of a decomposed run; default this model's)."""
        d = {k: v for k, (v, _) in (parts or self.partial_diagnostics()).items()}
        e = d["kinetic_energy"] + d["strain_energy"] + d["hourglass_energy"] + d["potential_energy"]
        return {"t": self.t, "step": self.steps, "dt": self.dt_used, **{k: d[k] for k in (
                    "kinetic_energy", "strain_energy", "hourglass_energy", "potential_energy")}, "energy": e,
                **{k: d[k] for k in ("max_displacement", "max_von_mises", "min_J")}}

    def nonaffine_residual(self) -> float:
        """RMS over the reference pairs of |x_ij - (F_i + F_j)/2 X_ij| / |X_ij| [-]: the part of
        the motion the deformation gradients do not see (zero for any affine motion; the
        particle-scale zigzag of the zero-energy modes that ``physics.hourglass`` resists)."""
        off, idx = self.neighbors.to_numpy(original=False)
        rows = np.repeat(np.arange(len(off) - 1), np.diff(off))
        X = self._f("_X").numpy().astype(np.float64)
        x = self.particles.x.numpy().astype(np.float64)
        F = self._f("_F").numpy().astype(np.float64)
        X_ij, x_ij = X[rows] - X[idx], x[rows] - x[idx]
        r = np.linalg.norm(X_ij, axis=1)
        keep = (r < self.R) & (r > 0)
        eps = 0.5 * np.einsum("nab,nb->na", F[rows] + F[idx], X_ij) - x_ij
        return float(np.sqrt(np.mean((np.linalg.norm(eps, axis=1)[keep] / r[keep]) ** 2)))

    def output(self, names) -> dict:
        """Requested fields as NumPy arrays in the original particle order."""
        p = self.particles
        out = {}
        sig = None
        for name in names:
            if name in ("tags", "phase"):
                out[name] = p.get(name)
            elif name in ("velocity", "speed"):
                v = p.to_original(self._f("velocity"))[:, : self.dim]
                out[name] = v if name == "velocity" else np.linalg.norm(v, axis=1)
            elif name == "displacement":
                out[name] = (p.to_original(p.x) - p.to_original(self._f("_X")))[:, : self.dim]
            elif name in ("stress", "von_mises"):
                sig = self._stress() if sig is None else sig
                if name == "von_mises":
                    out[name] = p.to_original(von_mises(sig))
                else:
                    idx = [(0, 0), (1, 1), (2, 2), (0, 1)] if self.dim == 2 else \
                        [(0, 0), (1, 1), (2, 2), (0, 1), (1, 2), (2, 0)]
                    out[name] = p.to_original(np.stack([sig[:, a, b] for a, b in idx], axis=1))
            elif name == "J":
                out[name] = p.to_original(self._f("_J"))
            elif name in p.fields:
                out[name] = p.to_original(p.fields[name])
            else:
                raise InvalidSceneError(f"output.fields: the solid model has no field {name!r}")
        return out

    def summary(self) -> dict:
        d = self.diagnostics()
        lim = self.dt_limit()
        return {"final": d, "initial": self.initial, "particles": self.particles.n, "clamped_particles": self.n_clamped,
                "wave_speed": self.c, "h": self.h, "lame_lambda": self.lam, "lame_mu": self.mu,
                "energy_change": d["energy"] - self.initial["energy"], "stable_dt": lim[0], "stability": lim[1]}

    # ------------------------------------------------------------------ restart
    _STATE = ("velocity", "_accel")

    def load_state(self, fields: dict, t: float, dt: float, steps: int) -> None:
        raise OutputError("the solid model restarts only from frames that keep the restart state (the newest frames "
                          "of a run with output.restart_data = true)")

    def restart_state(self) -> tuple[dict, dict]:
        """Particle order, positions, velocities, accelerations and the watch: the continuation
        is bit for bit the uninterrupted run's (the reference lists are rebuilt as at the start)."""
        p = self.particles
        arrays = {"perm": p.perm_wp.numpy(), "x": p.x.numpy(), "first": self._first.numpy(),
                  "clock": self._clock.numpy()}
        arrays.update({name: self._f(name).numpy().copy() for name in self._STATE})
        attrs = {"t0": self.t0, "n_steps": self.n_steps, "steps": self.steps, "dt_used": self.dt_used}
        return arrays, attrs

    def load_restart(self, arrays: dict, attrs: dict) -> None:
        p = self.particles
        if not np.array_equal(p.perm, np.asarray(arrays["perm"], dtype=np.int64)):
            raise OutputError("the restart's particle order differs from the rebuilt reference lists' order")
        self.set_state(arrays, attrs)

    def set_state(self, arrays: dict, attrs: dict) -> None:
        """Positions, velocities, accelerations (``arrays`` in internal order: a rank's owned and
        halo rows), the watch and the clock (``attrs``) of :meth:`restart_state`; F, P, Psi from
        the positions, the saved accelerations kept (they come from the step that saved them)."""
        p = self.particles
        p.x.assign(arrays["x"])
        for name in self._STATE:
            self._f(name).assign(arrays[name])
        self._first.assign(arrays["first"])
        self._clock.assign(arrays["clock"])
        self.t0, self.n_steps, self.steps = float(attrs["t0"]), int(attrs["n_steps"]), int(attrs["steps"])
        self.dt_used = None if attrs["dt_used"] is None else float(attrs["dt_used"])
        accel = self._f("_accel").numpy().copy()
        self._forces(self.t)  # F, P, Psi of the saved positions
        self._f("_accel").assign(accel)


class SolidGraph:
    """The solid's steps replayed from one recorded step (a CUDA graph: the step has no host
    work). On the CPU, or where capture fails, the same launches run one by one. Same interface
    as :class:`~pntwrks_warp.models.field.ModelGraph`."""

    blocked = None

    def __init__(self, model: ModelSolid, dt: float):
        self.model, self.dt = model, float(dt)
        self.graph, self.error, self.replays = None, None, 0

    def run(self, steps: int) -> None:
        """Advance ``steps`` steps of ``dt``; :meth:`ModelSolid.check` reads the watch at frames."""
        m, dev, dt = self.model, self.model.particles.device, self.dt
        k = int(steps)
        while k > 0:
            if dev.is_cuda and self.graph is None and self.error is None and m.steps > 0:
                try:  # (a step before this one loaded the kernels outside the capture)
                    with wp.ScopedCapture(device=dev) as cap:
                        m._launch(dt, m.t + dt)
                    self.graph = cap.graph
                except Exception as e:  # a driver or build that cannot capture: launch directly
                    self.error = f"{type(e).__name__}: {e}"
                continue  # recorded, not run: the next pass replays it
            if self.graph is not None:
                wp.capture_launch(self.graph)
                self.replays += 1
            else:
                m._launch(dt, m.t + dt)
            m._advance(dt, 1)
            k -= 1
