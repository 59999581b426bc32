"""Domain decomposition of field models on fixed points, and of tracers, over ranks: threads of
one process or MPI processes.

Each rank owns a slab of points along the domain's longest axis (equal point counts: cuts at
quantiles of that coordinate) and holds, besides them, halo points: every point within the
neighbour support radius of an owned point (minimum image on periodic axes). A rank builds the
scene's model on its owned + halo points with the same support radius, so every owned stencil
holds exactly the neighbours of the single-domain run (in another order: agreement to
round-off). Rank 0 alone generates the global point set from the scene and decomposes it
(as PySPH creates on the root, then distributes); it sends each rank its owned + halo rows and
its exchange plan (the owner of each of its halo rows; for each other rank, which of its owned
rows that rank holds), so a rank other than 0 holds host memory in proportion to its share
(plus O(R) plan metadata). Rank 0 holds O(N): the global set, and the gathered fields it writes.

The ranks talk through a transport (:mod:`pntwrks_warp.transport`): one MPI process per rank
through mpi4py (host-staged messages; ``mpiexec -n R pntwrks run SCENE``), the way to run; or one
Python thread per rank (halo values as device array copies between barriers), the tests'
in-process harness: measured 4x slower than MPI processes on one host (benchmarks/NOTES.md).

Where a model's right-hand side reads a derivative at the neighbours (grad f_j of the level set's
upwind reconstruction and of the artificial-compressibility pressure dissipation, mu_j of
Cahn-Hilliard, the flux Q_j of the dendrite model) the halo is ``halo_supports`` = 2 supports
wide (:class:`~pntwrks_warp.models.field.FieldModel`), so the halo rows an owned row reads have
the single domain's stencils; the stencils of the outer rim rows may be truncated and, with GFDM
or MLS/WLS/LS, unsolvable: they are allowed there (zero weights; no owned row reads them) and an
owned row's failure is still refused, naming its points (RBF-FD still refuses a rim failure).

Halo points are not integrated: their time derivatives are zeroed after every right-hand side,
and after every new state (each step and Runge-Kutta stage: the integrator's ``constrain``
hook) their values are overwritten from their owners, before and after every Jacobi sweep of
the boundary conditions, which act on owned points only. Each rank's model is told which of its
rows are halo copies (:meth:`~pntwrks_warp.models.field.FieldModel.split_here`): every spectral
estimate (power iteration) and stencil-based rate maximum leaves them out, and the global
quantities a model keeps are reduced across ranks: maxima of the initial velocity (the level set's
max |V|, the artificial sound speed's V_ref, Burgers' max |U|) and, inside every evaluation, the
volume sums of the conservative level set's mass fix, Allen-Cahn's Lagrange multiplier and
Brassel-Bretin term, Cahn-Hilliard's mean removal and the artificial-compressibility pressure
drift (owned rows only; a host round trip each). The time step is the smallest
``dt_limit()`` of all ranks (each its own power iteration, halo rows held at zero: within a few
% of the single domain's, not equal), then the
frame logic of :class:`~pntwrks_warp.simulation.Simulation`, which also writes the outputs: the
gathered model looks like a single-domain model to it (under MPI the fields are gathered to
rank 0, which alone writes). Global linear systems are solved by :func:`pntwrks_warp.distributed.solve`
(BiCGSTAB with right Jacobi preconditioning or restarted GMRES with left Jacobi, over the ranks'
own matrix rows, a halo exchange before each product, dot products reduced across ranks): Poisson
(:meth:`DecomposedModel.solve`, BiCGSTAB or GMRES), static elasticity (the dim x N stiffness
system, :meth:`~pntwrks_warp.models.elasticity.ModelElasticity._solve_split`) and navier_stokes
(below). Linear elasticity (``physics.solver = 'dynamic'``) steps by
its own velocity Verlet, not the integrator's hooks (``own_step``): each rank's model refreshes
the halo rows of the new state itself (the ``sync`` of ``split_here``) after the drift, after
every Jacobi sweep of the traction rows (owned boundary rows only; the same number of sweeps on
every rank), and after each boundary-velocity update (before the acceleration reads the
neighbours, and at the end of the step); the halo is one support wide (the acceleration and the
traction rows read u and v at the neighbours, no derivative there). The default Rayleigh beta
comes from the largest omega_max of the ranks, the energy watch and the energy diagnostics sum
the owned rows of all ranks, and the written points are the deformed ones, as on one process.
With the same dt every supported field model equals the single process to round-off
(tests/test_decomposition.py: 1e-16 relative on the built-in scenes; elasticity 1e-15 in the
displacement, 1.5e-14 in the velocity, the rounding carried by its fastest modes).

Moving tracer particles (:class:`DecomposedTracers`) keep the slab cuts and change owner at
each frame. The moving-particle fluid ``wcsph`` (one or several phases, particle shifting) is split by
:class:`~pntwrks_warp.decomposed_wcsph.DecomposedWCSPH`: halo rows refreshed inside the step
where a neighbour pass reads them, a new split once a particle has moved dx/2.

:meth:`DecomposedSimulation.restart` continues a run written by one process or by any number of
ranks on any rank count: rank 0 alone reads the file and sends each rank the rows it holds. Field
models restart from the frame's fields (the Adams-Bashforth history restarts); wcsph, lagrangian_ns
and the tracers from the frame's restart state (positions, velocities, densities and the first half
kick's accelerations, or the AB2 history; the clock and the run's dt), which the decomposed runs
write in the one-process layout: the continuation is the uninterrupted run's to round-off.

The total-Lagrangian SPH solid ``solid`` is split by
:class:`~pntwrks_warp.decomposed_solid.DecomposedSolid`: its lists, corrected gradients L_i and
volumes are made once in the reference configuration, so the slabs are cut once, there, and
kept (no migration); the halo is 2 supports wide (the force reads F_j and L_j, sums over the
neighbours' neighbours), so one refresh of the halo positions after the drift (and velocities,
which the artificial viscosity reads) gives every owned particle the single domain's force; the
watch, energies and maxima are reduced, the deformed points and outputs gathered to rank 0; it
restarts from its restart state in the one-process layout (tests/test_decomposed_solid.py:
round-off, 3e-11 relative in the stress, 2e-12 in the velocity after 200 steps of the plate).

The projection model ``navier_stokes`` solves its pressure system inside every step of each
rank (:meth:`~pntwrks_warp.models.navier_stokes.ModelNavierStokes.start_split`, ``_solve_split``):
BiCGSTAB with Jacobi (GMRES where it breaks down, as on one process, or from the start with
``physics.solver = 'gmres'``) over the ranks' own rows, halo refreshes of a float64 vector before
each product, dot products by ``rank_allreduce``, the pure-Neumann bordered system's lambda held
by every rank alike and its mean-value row reduced; with ``physics.viscosity = 'implicit'`` its
Helmholtz solves the same way (``'auto'`` is refused where the ranks' own spectrum estimates
decide differently). Transported scalars (energy, species) need no more than the halo; the
free-fall velocity scale takes the global temperature range, and the heat diagnostics are reduced
(``owned_diagnostics``): the Nusselt numbers as sums over the owned wall points with the single
process's trapezoidal weights, the midline maxima from samples interpolated by the rank that owns
each sample's nearest point. The start-up projection runs once the ranks can talk. A run equals
the single process to the solver tolerance (tests/test_decomposition.py: Taylor-Green 9e-8
relative at tol 1e-8, 2e-11 at 1e-11; the cavity 9e-7 at 1e-8; tests/test_decomposed_solves.py:
Poiseuille with implicit viscosity 4e-11 at viscous_tol 1e-10, natural convection 3e-5 in the
pressure and 4e-9 in the Nusselt number at tol 1e-8, static elasticity 3e-11 at tol 1e-10).

The projection on moving particles ``lagrangian_ns`` is split by
:class:`~pntwrks_warp.decomposed_lagrangian.DecomposedLagrangianNS` (the wcsph split, a halo of
R + 2 spacings, a new split before a step that could carry a particle a spacing from where the
split saw it; halo refreshes after the predictor, the explicit update and every boundary sweep,
the pressure solve and the corrector; the initial projection and the dt of a one-process model on
rank 0): equal to the single process to the solver tolerance (tests/test_decomposed_lagrangian.py:
Taylor-Green 1.3e-9 relative at tol 1e-10, 2.7e-11 at 1e-12; a walled box 1.2e-7 in the pressure at
1e-10; a free-surface tank, unpreconditioned, 1.8e-8 at 1e-11; the dam break with Jacobi 4.4e-8
at 1e-10), restarts too.

Initial expressions that draw ``rand()``/``randn()`` are evaluated by rank 0 on the global set as
the single-domain model does (the scene's seed, in the internal order of the same neighbour build)
and each rank gets its rows (:meth:`DecomposedModel._random_initial`): the start is the
single-domain draw bit for bit (the built-in spinodal scene). Boundary values and physics
expressions with ``rand()`` are still drawn per rank at each evaluation (same distribution, other
numbers): their draws follow the order of each rank's rows and evaluations, which a decomposed
run cannot reproduce without sending every evaluation from rank 0.

Not supported (clear errors naming the reason, :func:`_check_supported`): the AMG preconditioner
(``navier_stokes``, ``poisson``, ``elasticity`` static; the default of the built-in plate_hole
scene): its hierarchy (smoothed aggregation, ``warp.optim.linear``) is built from the whole
assembled matrix on one process and a distributed AMG is not implemented: the decomposed solve
takes Jacobi ('diag') or none, which the scene must ask for (it is not swapped in silently:
plate_hole at h = 1/8 takes 100 AMG iterations on one process, 250 Jacobi ones); Poisson's ``cg``
and ``cr`` (symmetric matrices only) and ``relaxation`` solvers; ``solid`` with ``time.graph =
'on'`` (its CUDA-graph replay is one-process only; ``'auto'`` steps directly). (``lagrangian_ns``
with energy/species, refused before, runs: the scalars travel with the rows and are refreshed in
the halo with the velocity, the heat diagnostics are the ranks' owned shares reduced.
Free-surface tanks with the Jacobi preconditioner, refused before, run: the distributed GMRES now
stops on the true residual, not on the Jacobi-scaled one, which ended far from the solution on
their systems.)
"""

from __future__ import annotations

import copy
import hashlib
import json
import math
import time
from dataclasses import dataclass
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import warp as wp
import warp.sparse as wsp
from scipy.spatial import cKDTree

from .errors import (
    ConvergenceError,
    InvalidInputError,
    InvalidSceneError,
    NonFiniteError,
    OutputError,
    StabilityError,
    TooFewNeighborsError,
)
from .kernels import fields as KF
from .models import MODELS
from .particles import ParticleSet
from .runtime import init, launch, resolve_device
from .scene import Scene, load_scene
from .simulation import Simulation, _scene_dict, build_particles
from .transport import MPITransport, ThreadTransport, under_mpi

__all__ = ["SUPPORTED_MODELS", "DecomposedModel", "DecomposedSimulation", "DecomposedTracers", "SlabDecomposition",
           "decompose"]

SUPPORTED_MODELS = ("heat", "advection_diffusion", "reaction_diffusion", "burgers", "poisson", "level_set",
                    "allen_cahn", "cahn_hilliard", "dendrite", "artificial_compressibility", "elasticity",
                    "navier_stokes")


# ---------------------------------------------------------------------------------- decomposition
@dataclass
class SlabDecomposition:
    """Owned and halo points of each rank (global = original indices of the global point set).

    Attributes:
        axis: the cut axis (longest domain extent); cuts: the R - 1 cut coordinates.
        owner: ``(N,)`` rank owning each point.
        owned, halo: per rank, sorted global indices; ``local(q)`` = owned then halo.
    """

    axis: int
    cuts: np.ndarray
    owner: np.ndarray
    owned: list
    halo: list

    @property
    def ranks(self) -> int:
        return len(self.owned)

    def local(self, q: int) -> np.ndarray:
        return np.concatenate([self.owned[q], self.halo[q]])


def _pairs_within(x: np.ndarray, lo, hi, periodic, radius: float) -> np.ndarray:
    """All pairs (i, j), i != j, within ``radius`` (minimum image on periodic axes), both
    orders: periodic images of the points near a periodic face join the tree."""
    pts, ids = x, np.arange(len(x))
    for a, per in enumerate(periodic):
        if not per:
            continue
        L = hi[a] - lo[a]
        near_lo, near_hi = pts[:, a] < lo[a] + radius, pts[:, a] > hi[a] - radius
        up, down = pts[near_lo].copy(), pts[near_hi].copy()
        up[:, a] += L
        down[:, a] -= L
        pts = np.concatenate([pts, up, down])
        ids = np.concatenate([ids, ids[near_lo], ids[near_hi]])
    p = cKDTree(pts).query_pairs(radius, output_type="ndarray")
    i, j = ids[p[:, 0]], ids[p[:, 1]]
    keep = i != j
    i, j = i[keep], j[keep]
    return np.stack([np.concatenate([i, j]), np.concatenate([j, i])], 1)


def decompose(points: np.ndarray, domain, ranks: int, radius: float) -> SlabDecomposition:
    """Slabs of equal point counts along the longest axis of ``domain``; halos of every point
    within ``radius`` of an owned point (a relative margin of 1e-6 covers rounding at the
    radius: a halo point too many is harmless, one too few would change a stencil)."""
    ranks = int(ranks)
    n = len(points)
    if ranks < 1 or ranks > max(n, 1):
        raise InvalidInputError(f"ranks must be between 1 and the number of points ({n}), got {ranks}")
    lo, hi = np.asarray(domain.lo, float), np.asarray(domain.hi, float)
    axis = int(np.argmax(hi - lo))
    c = points[:, axis]
    order = np.argsort(c, kind="stable")
    chunks = np.array_split(order, ranks)
    owner = np.empty(n, dtype=np.int64)
    for q, ch in enumerate(chunks):
        owner[ch] = q
    cuts = np.array([0.5 * (c[chunks[q][-1]] + c[chunks[q + 1][0]]) for q in range(ranks - 1)])
    r = radius * (1 + 1e-6)
    # A pair across slabs has a cut between its points (or, on a periodic cut axis, the seam), both
    # within r of it: the pairs are searched among the points of those bands only (the same halos,
    # without the pairs of the whole set in memory).
    band = np.zeros(n, dtype=bool)
    for cut in cuts:
        band |= np.abs(c - cut) <= 1.01 * r
    per = list(domain.periodic or [])
    if axis < len(per) and per[axis]:
        band |= (c <= lo[axis] + 1.01 * r) | (c >= hi[axis] - 1.01 * r)
    sub = np.flatnonzero(band)
    pairs = sub[_pairs_within(points[sub], lo, hi, domain.periodic, r)] if sub.size else np.empty((0, 2), np.int64)
    oi, oj = owner[pairs[:, 0]], owner[pairs[:, 1]]
    cross = oi != oj
    halo = [np.unique(pairs[cross & (oi == q), 1]) for q in range(ranks)]
    owned = [np.sort(ch) for ch in chunks]
    return SlabDecomposition(axis, cuts, owner, owned, halo)


# ---------------------------------------------------------------------------------- support checks
def _check_supported(scene: Scene) -> None:
    name = scene.scene.model
    phys = scene.physics or {}
    why = None
    if name == "navier_stokes":
        why = _check_navier_stokes(scene)
    elif (name == "elasticity" and phys.get("solver", "dynamic") == "static"
          and phys.get("preconditioner", "diag") not in ("diag", "none")):
        why = (f"physics.solver = 'static' with physics.preconditioner = {phys.get('preconditioner')!r}: its "
               "distributed solve of the global stiffness system takes the Jacobi preconditioner ('diag') or none "
               "(--set physics.preconditioner=diag: more iterations, the same solution to the tolerance); "
               f"{AMG_REFUSED}")
    elif name == "solid":
        from .decomposed_solid import check_solid

        why = check_solid(scene)
    elif name == "lagrangian_ns":
        from .decomposed_lagrangian import check_lagrangian

        why = check_lagrangian(scene)
    elif name == "poisson" and phys.get("solver", "bicgstab") not in ("bicgstab", "gmres"):
        why = (f"physics.solver = {phys.get('solver')!r}: its distributed solve is BiCGSTAB or GMRES (cg and cr "
               "assume a symmetric matrix, the meshfree Laplacian is not; the relaxation solver's sweeps are not "
               "distributed)")
    elif name == "poisson" and phys.get("preconditioner", "diag") not in ("diag", "none"):
        why = (f"physics.preconditioner = {phys.get('preconditioner')!r}: its distributed solve takes the Jacobi "
               f"preconditioner ('diag') or none; {AMG_REFUSED}")
    elif name == "wcsph":
        from .decomposed_wcsph import check_wcsph

        why = check_wcsph(scene)
    elif name not in SUPPORTED_MODELS and name not in ("tracers", "solid"):
        why = "it is not verified under decomposition yet"
    if why:
        raise InvalidSceneError(
            f"scene.model = {name!r} cannot run decomposed across ranks: {why}; supported: "
            f"{', '.join(SUPPORTED_MODELS)}, tracers, wcsph, solid, lagrangian_ns (run it with ranks = 1 through "
            "Simulation)")


def _check_navier_stokes(scene: Scene) -> str | None:
    """Why a navier_stokes scene cannot run decomposed (None: it can). Its pressure solve and the
    implicit viscous (Helmholtz) solves run distributed inside every step
    (:func:`pntwrks_warp.distributed.solve`: BiCGSTAB or GMRES with Jacobi or no preconditioner);
    the AMG preconditioner is refused (:data:`AMG_REFUSED`)."""
    phys = scene.physics or {}
    pre = phys.get("preconditioner", "diag")
    if pre not in ("diag", "none"):
        return (f"physics.preconditioner = {pre!r}: its distributed pressure solve (BiCGSTAB or GMRES) takes the "
                f"Jacobi preconditioner ('diag') or none; {AMG_REFUSED}")
    return None


#: why the AMG preconditioner is not distributed (the message of every refusal naming it)
AMG_REFUSED = ("the AMG hierarchy (smoothed aggregation, warp.optim.linear) is built from the whole assembled "
               "matrix on one process, and a distributed AMG (aggregates and coarse levels across ranks) is not "
               "implemented: use preconditioner = 'diag' (Jacobi) decomposed, or run AMG with ranks = 1")


def _global_info(p) -> SimpleNamespace:
    """What every rank needs of the global point set besides its own rows (O(1))."""
    return SimpleNamespace(n=p.n, dim=p.dim, spacing=p.spacing, domain=p.domain, tag_names=dict(p.tag_names),
                           dtype=p.dtype)


def _from_root(tr, fn, *, share: bool = False):
    """``fn()`` on the root process, its value there (and on every rank with ``share``; else None
    elsewhere); an error it raises is raised on every rank (one small collective), so the others
    do not wait for rows that never come."""
    got, err = None, None
    if tr.is_root:
        try:
            got = ("ok", fn())
        except Exception as e:  # noqa: BLE001 - re-raised below, on every rank
            err, got = e, ("error", type(e), str(e))
    sent = ("ok", None) if err is None and tr.is_root and not share else got  # the value stays on the root
    first = tr.allgather([sent] + [None] * (len(tr.local_ranks()) - 1))[0]
    if err is not None:
        raise _all_ranks(err)
    if first[0] == "error":
        try:
            e = first[1](first[2])
        except Exception:  # noqa: BLE001 - an error type that needs more arguments
            e = InvalidInputError(first[2])
        raise _all_ranks(e)
    return got[1] if tr.is_root else first[1]


def quantile_cuts(tr, coords) -> np.ndarray:
    """The R - 1 cuts that split the coordinates ``coords`` (one array per local rank) into R
    equal counts: midway between neighbours at the split. Computed on the root (a gather of the
    coordinates to it; it holds O(N) anyway) and sent to every rank (R - 1 numbers)."""
    parts = tr.gather(list(coords))
    cuts = None
    if parts is not None:
        c = np.sort(np.concatenate(parts))
        ends = np.cumsum([len(ch) for ch in np.array_split(c, tr.size)])[:-1]
        cuts = 0.5 * (c[ends - 1] + c[ends])
    return next(v for v in tr.allgather([cuts for _ in tr.local_ranks()]) if v is not None)


def _tag_codes(tags, names) -> set | None:
    """Tag codes a condition's ``tags`` name (None when a name is unknown: BoundarySet reports it)."""
    codes = set()
    for t in tags:
        if t == "boundary":
            codes |= {c for k, c in names.items() if k != "interior"}
        elif t in names and t != "interior":
            codes.add(names[t])
        else:
            return None
    return codes


# ---------------------------------------------------------------------------------- one rank
def _rank_rows(glob: ParticleSet, dec: SlabDecomposition, q: int) -> dict:
    """What rank q builds its model and exchange plan from (root; O(its owned + halo points)):
    ``gidx`` (owned then halo, global indices), ``n_own``, the rows' point data, ``halo_owner``
    (owner of each halo row) and ``send`` {rank d: positions in q's owned list of d's halo
    points q owns, in d's (sorted) halo order}."""
    g = dec.local(q)
    rows = {"gidx": g, "n_own": len(dec.owned[q]), "x": glob.positions()[g],
            "normals": glob.get("normals")[g] if glob.normals is not None else None,
            **{k: glob.get(k)[g] for k in ("tags", "phase", "volume", "mass")},
            "halo_owner": dec.owner[dec.halo[q]], "send": {}}
    for d in range(dec.ranks):
        h = dec.halo[d]
        h = h[dec.owner[h] == q]
        if d != q and h.size:
            rows["send"][d] = np.searchsorted(dec.owned[q], h)  # owned lists are sorted
    return rows


class _Rank:
    """The model of one rank on its owned + halo points, and its exchange plan, from its rows
    (:func:`_rank_rows`) and the global set's ``info`` (:func:`_global_info`)."""

    def __init__(self, q, device, scene, rows: dict, info):
        self.q, self.device = q, device
        self.gidx = g = rows["gidx"]
        self.n_own = rows["n_own"]
        self.halo_owner, self.send_owned = rows["halo_owner"], rows["send"]
        self.particles = ParticleSet.from_numpy(
            rows["x"], normals=rows["normals"], tags=rows["tags"], tag_names=info.tag_names, phase=rows["phase"],
            volume=rows["volume"], mass=rows["mass"], spacing=info.spacing, domain=info.domain,
            device=device, dtype=info.dtype)
        sc = copy.deepcopy(scene)
        sc.neighbors.min_neighbors = 0  # halo rows at the rim have short rows: checked on owned rows below
        local_tags = set(np.unique(rows["tags"]).tolist())
        self.kept = []  # conditions with points on this rank (BoundarySet refuses one with none)
        for k, bc in enumerate(scene.boundary):
            codes = _tag_codes(bc.tags, info.tag_names)
            if codes is None or codes & local_tags:
                self.kept.append(k)
        sc.boundary = [scene.boundary[k] for k in self.kept]
        cls = MODELS[scene.scene.model]
        # poisson: a slab may hold no Dirichlet row (checked over all ranks); the GFDM/MLS stencils of
        # rim halo rows may fail (truncated neighbourhoods: no owned row reads them), owned rows are checked below
        cls = type(cls.__name__, (cls,), {"check_fixed": False, "stencils_may_fail": True, "rank_part": True})
        self.model = cls(sc, self.particles)
        p = self.particles
        self.perm = p.perm  # internal row -> local index
        self.inv = np.empty_like(self.perm)
        self.inv[self.perm] = np.arange(self.perm.size)
        self.own_rows = self.inv[: self.n_own]  # internal rows of the owned points, local order
        self.halo_local_rows = self.inv[self.n_own:]
        k = scene.neighbors.min_neighbors
        if k > 0:
            cnt = self.model.neighbors.counts_within().numpy()[self.own_rows]
            bad = np.flatnonzero(cnt < k)
            if bad.size:
                raise TooFewNeighborsError(
                    f"{bad.size} particles have fewer than neighbors.min_neighbors = {k} neighbours within the "
                    f"support (fewest: {int(cnt.min())}); original indices: "
                    f"{', '.join(map(str, np.sort(g[bad])[:20]))}", particles=np.sort(g[bad]), required=k)
        status = getattr(self.model.op, "status", None)
        if getattr(self.model.op, "allow_failed", False) and status is not None:
            bad = np.flatnonzero(status.numpy()[self.own_rows])
            if bad.size:
                orig = np.sort(g[bad])
                raise TooFewNeighborsError(
                    f"rank {q}: the {type(self.model.op).__name__} stencils of {bad.size} owned particles cannot be "
                    "solved (too few "
                    f"or degenerate neighbours within the support); original indices: "
                    f"{', '.join(map(str, orig[:20]))}{' ...' if bad.size > 20 else ''}; a larger neighbors.support "
                    "gives them more", particles=orig, required=self.model.op.unknowns)
        nf, n = len(self.model.fields), p.n
        self.halo_rows = self._wp_rows(np.concatenate([f * n + self.halo_local_rows for f in range(nf)]))
        self._own_mask = np.zeros(n, bool)
        self._own_mask[self.own_rows] = True
        self.groups = []  # boundary conditions restricted to owned rows
        for gr in self.model.bcs.groups:
            rows = gr["rows"].numpy()
            m = self._own_mask[rows]
            if not m.any():
                continue
            full_eval = gr["eval"]
            s = p.dtype
            self.groups.append({
                "field": gr["field"], "n": int(m.sum()), "rows": self._wp_rows(rows[m]), "expr": gr["expr"],
                "a": wp.array(gr["a"].numpy()[m], dtype=s, device=device), "b": wp.array(gr["b"].numpy()[m], dtype=s, device=device),
                "g": wp.array(gr["g"].numpy()[m], dtype=s, device=device), "new": wp.empty(int(m.sum()), dtype=s, device=device),
                "eval": (lambda t, fe=full_eval, m=m: fe(t)[m])})

    def _wp_rows(self, rows) -> wp.array:
        return wp.array(np.asarray(rows, dtype=np.int32), dtype=wp.int32, device=self.device)

    def owned_values(self, y_internal: np.ndarray) -> np.ndarray:
        """Rows of the owned points, local (= global owned) order, of an internal-order array."""
        return y_internal[self.own_rows]


# ---------------------------------------------------------------------------------- helpers
def _transport(transport, ranks, staged: bool = False):
    """A transport object from ``'mpi'`` or ``'thread'`` (the in-process test harness), or the
    object given; None: MPI under a launcher with several processes, else threads."""
    if transport is None:
        transport = "mpi" if under_mpi() else "thread"
    if transport == "thread":
        return ThreadTransport(2 if ranks is None else int(ranks), staged=staged)
    if transport == "mpi":
        tr = MPITransport()
        if ranks is not None and int(ranks) != tr.size:
            raise InvalidInputError(f"ranks = {ranks} but the MPI job has {tr.size} processes: one rank per process")
        return tr
    if isinstance(transport, str):
        raise InvalidInputError(f"transport = {transport!r}: use 'thread' or 'mpi'")
    return transport


def _devices(scene: Scene, devices, tr) -> dict:
    """Device of each local rank: ``devices`` (list, cycled over the ranks, or one for all), else
    the scene's; under MPI an unset or plain 'cuda' device is ``cuda:<rank on this host>`` (cycled
    over the host's GPUs) when CUDA is present, else the CPU."""
    if devices is None:
        devices = [None if scene.scene.device == "auto" else scene.scene.device]
    if isinstance(devices, (str, wp.Device)):
        devices = [devices]
    init()  # Warp's own start-up banner otherwise (get_cuda_device_count would start it)
    out = {}
    for q in tr.local_ranks():
        d = devices[q % len(devices)]
        if tr.kind == "mpi" and (d is None or d == "cuda"):
            n = wp.get_cuda_device_count()
            d = f"cuda:{tr.local_rank % n}" if n else "cpu"
        out[q] = resolve_device(d)
    return out


def _all_ranks(err: BaseException) -> BaseException:
    """Mark an error that every rank raises at the same point (the CLI ends such a run
    normally on every rank; an error of one rank alone aborts the MPI job)."""
    err.all_ranks = True
    return err


def _collective_check(tr, items, check) -> None:
    """``check(item)`` on each local rank; the first NonFiniteError/StabilityError of any rank
    is raised on every rank, naming the rank."""
    def one(pair):  # on the rank's thread: a check may hold a collective (elasticity's global energy)
        q, item = pair
        try:
            check(item)
        except (NonFiniteError, StabilityError) as e:
            return q, type(e).__name__, str(e)
        return None

    local = tr.run_all(one, list(items))
    bad = [e for e in tr.allgather(local) if e is not None]
    if bad:
        q, kind, msg = bad[0]
        cls = NonFiniteError if kind == "NonFiniteError" else StabilityError
        raise _all_ranks(cls(f"rank {q} of {tr.size}: {msg}"))


def _assemble(n: int, parts) -> np.ndarray | None:
    """Global array (N, ...) from ``[(global indices, values), ...]``; None off the root."""
    if parts is None:
        return None
    first = np.asarray(parts[0][1])
    out = np.empty((n, *first.shape[1:]), dtype=first.dtype)
    for idx, v in parts:
        out[idx] = v
    return out


# ---------------------------------------------------------------------------------- all ranks
class DecomposedModel:
    """The ranks' models behind the interface :class:`Simulation` uses of one model (``step``,
    ``t``, ``dt_limit``, ``check``, ``output``, ``diagnostics``, ``summary``): outputs are the
    owned values of every rank gathered in the global (original) order (on rank 0 under MPI;
    the other processes get None and take part in the gathers).

    Args:
        scene: the scene (model on fixed points, one of ``SUPPORTED_MODELS``).
        particles: the global point set (from ``build_particles``; not reordered), read on the
            root process only (the other MPI processes may pass None: they get their rows).
        ranks: number of ranks R (threads; under MPI the job's size).
        devices: per rank device (list, cycled) or one device for all; default the scene's.
        staged: copy halo values through a receive buffer on the holder's device even when
            owner and holder share a device (the path of two devices; for tests; threads).
        transport: 'mpi', 'thread' (the in-process test harness) or a transport object
            (:mod:`pntwrks_warp.transport`); default MPI under a launcher, else threads.
    """

    fixed_points = True

    def __init__(self, scene: Scene, particles: ParticleSet, ranks: int | None = None, devices=None, *,
                 staged: bool = False, transport=None):
        _check_supported(scene)
        if scene.scene.model == "tracers":
            raise InvalidInputError("tracers move: decompose them with DecomposedTracers (DecomposedSimulation picks it)")
        if getattr(MODELS[scene.scene.model], "fixed_points", False) is not True:  # pragma: no cover - guarded above
            raise InvalidSceneError(f"scene.model = {scene.scene.model!r} is not a model on fixed points")
        self.transport = tr = _transport(transport, ranks, staged)
        devs = _devices(scene, devices, tr)

        def split():  # the root decomposes the set; each rank gets its rows and plan (and the counts)
            # a halo of halo_supports supports: what the owned rows' right-hand side reads (FieldModel)
            radius = MODELS[scene.scene.model].halo_supports * scene.neighbors.support * particles.spacing
            dec = decompose(particles.positions(), particles.domain, tr.size, radius)
            info = SimpleNamespace(glob=_global_info(particles), axis=dec.axis, owned=[len(o) for o in dec.owned],
                                   halo=[len(h) for h in dec.halo])
            return [(info, _rank_rows(particles, dec, q)) for q in range(tr.size)]

        mine = tr.scatter(_from_root(tr, split))
        self.split_info = mine[0][0]  # the cut axis, owned and halo counts of every rank
        self.scene = scene
        self.glob = particles if tr.is_root else self.split_info.glob  # the set on the root (outputs)
        self.ranks = [_Rank(q, devs[q], scene, rows, self.split_info.glob)
                      for q, (_, rows) in zip(tr.local_ranks(), mine)]
        del mine
        self.name = self.ranks[0].model.name
        self.fields = self.ranks[0].model.fields
        if scene.output.fields is None:  # the model's default outputs (elasticity sets them on its copy of the scene)
            scene.output.fields = list(self.ranks[0].model.scene.output.fields)
        # A condition held by no rank has no points at all: the single-domain error.
        held = set().union(*tr.allgather([set(r.kept) for r in self.ranks]))
        for k, bc in enumerate(scene.boundary):
            if k not in held:
                raise _all_ranks(InvalidSceneError(f"boundary[{k}].tags {list(bc.tags)}: no points carry these tags"))
        if self.name == "poisson" and not tr.allreduce([r.model.fixed() for r in self.ranks], "or"):
            raise _all_ranks(InvalidSceneError(
                "poisson: no Dirichlet or Robin condition (a != 0) and shift = 0: u is fixed only up to a constant; "
                "add a Dirichlet condition on some boundary points"))
        neumann = tr.allreduce([any(g["b"].numpy().any() for g in r.model.bcs.groups) for r in self.ranks], "or")
        any_bc = tr.allreduce([bool(r.model.bcs.groups) for r in self.ranks], "or")
        self.sweeps = (self.ranks[0].model.bcs.sweeps if neumann else 1) if any_bc else 0
        self._plan_exchange()
        tr.plan(self.ranks)
        self._random_initial(particles)
        # a model with its own step (elasticity's velocity Verlet) refreshes its halo rows itself, through
        # split_here's sync, and starts again from its initial state there; the others through the integrator's hooks
        own_step = getattr(self.ranks[0].model, "own_step", False)
        for r in self.ranks:  # compile/load every kernel module on this thread: first launches would race
            m = r.model
            if own_step:
                m.load_kernels()
                continue
            tmp = wp.empty_like(m.integrator.y)
            m._rhs(0.0, m.integrator.y, tmp)
            m.integrator._combine(m.integrator.y, [tmp], [0.0], 1.0)
            m.integrator.rhs, m.integrator.constrain = self._rhs_of(r), self._constrain_of(r)
        if not own_step:
            for r in self.ranks:  # undo the model's own start-up constraint (its Jacobi sweeps saw wrong halos)
                r.model.integrator.y.assign(r.model._initial_state())
            self._run_all(lambda r: r.model.integrator.constrain(0.0, r.model.integrator.y))
            for r in self.ranks:
                m = r.model
                m.integrator.reset_history()
                m._y_prev = wp.clone(m.integrator.y)
        # the halo rows are not integrated here: every spectral estimate and stencil maximum leaves them out,
        # global quantities (max |V|, volume sums) are reduced over the ranks (FieldModel.split_here)
        self._run_all(lambda r: r.model.split_here(
            r.halo_local_rows, lambda v, op, q=r.q: tr.rank_allreduce(q, v, op),
            lambda r=r: self._exchange(r, r.model.integrator.y)))
        if self.name == "navier_stokes":  # its pressure solve inside each step: halo refreshes of one float64 vector
            vec = self._vec_plan()
            self._run_all(lambda r: r.model.start_split(
                lambda x, v=vec[self.ranks.index(r)]: tr.exchange(v, x), r.q == 0, conditions=r.kept))
        if self.name == "elasticity" and self.ranks[0].model.params.solver == "static":  # its distributed solve
            vec = self._vec_plan(self.ranks[0].particles.dim)  # halo refreshes of the dim x n displacement unknowns
            for r, v in zip(self.ranks, vec):
                r.model.split_vector_exchange = lambda x, v=v: tr.exchange(v, x)
        self.rank_devices = tr.allgather([str(r.device) for r in self.ranks])
        self.info = None  # poisson: the distributed solve's SolveInfo
        if hasattr(self.ranks[0].model, "output_positions"):  # elasticity writes the deformed points
            self.output_positions = self._output_positions
        self.initial = self.diagnostics()

    def _run_all(self, fn) -> list:
        return self.transport.run_all(fn, self.ranks)

    def _random_initial(self, particles) -> None:
        """Initial expressions that draw ``rand()``/``randn()``: rank 0 evaluates them as the
        single-domain model does (the scene's seeded generator, one draw per point in the internal
        order of that model's first neighbour build, field after field) on the global set, and
        sends each rank the values of its rows (``initial_rows`` of its model: its
        ``_initial_state`` uses them), so the decomposed start equals the single domain's draw."""
        from .expressions import Expression
        from .neighbors import NeighborList

        m0, sc, tr = self.ranks[0].model, self.scene, self.transport
        initial = sc.initial or {}
        exprs = {f: Expression(initial.get(f, m0.defaults.get(f, 0.0)), f"initial.{f}") for f in m0.fields}
        drawn = [f for f, e in exprs.items() if e.uses_random]
        if not drawn:
            return
        held = tr.gather([r.gidx for r in self.ranks])
        send = [[None] * tr.size for _ in tr.local_ranks()]
        if held is not None:  # rank 0: the single-domain internal order from the same neighbour build (O(N))
            g = ParticleSet.from_numpy(particles.positions(), spacing=particles.spacing, domain=particles.domain,
                                       device=self.ranks[0].device, dtype=particles.dtype)
            nb = sc.neighbors
            NeighborList(g, nb.support * g.spacing, reorder=nb.reorder and not m0.moves_points, grid=nb.grid,
                         cell_split=nb.cell_split)
            perm, x = g.perm, g.x.numpy().astype(np.float64)
            rng = np.random.default_rng(sc.scene.seed)
            center = [0.5 * (lo + hi) for lo, hi in zip(sc.domain.lo, sc.domain.hi)]
            values = {}
            for f, e in exprs.items():  # every field in order: the draws of one follow those of the last
                v = e(x, 0.0, center=center, rng=rng)
                if f in drawn:
                    values[f] = np.empty(len(perm))
                    values[f][perm] = v
            send[0] = [{f: v[idx] for f, v in values.items()} for idx in held]
        for r, parts in zip(self.ranks, tr.alltoall(send)):
            r.model.initial_rows = parts[0]

    # ------------------------------------------------------------------ halo exchange
    def _plan_exchange(self):
        """Each local rank's ``recv_plan`` {owner: rows of its state to fill} and ``send_plan``
        {holder: rows of its state to send}, over all fields; both sides list the points in the
        holder's (sorted) halo order (from the rank's rows: :func:`_rank_rows`)."""
        nf = len(self.fields)
        for r in self.ranks:
            n = r.particles.n
            own = r.halo_owner
            r.recv_plan = {}
            for src in np.unique(own):
                rows = r.halo_local_rows[own == src]
                r.recv_plan[int(src)] = r._wp_rows(np.concatenate([f * n + rows for f in range(nf)]))
            r.send_plan = {}
            for dst, pos in r.send_owned.items():
                rows = r.own_rows[pos]
                r.send_plan[dst] = r._wp_rows(np.concatenate([f * n + rows for f in range(nf)]))

    def _exchange(self, r: _Rank, y: wp.array) -> None:
        self.transport.exchange(r, y)

    def _constrain_of(self, r: _Rank):
        m, p = r.model, r.particles

        def constrain(t, y):
            self._exchange(r, y)
            if not self.sweeps:
                return
            views = m.views(y)
            for g in r.groups:
                if g["expr"].uses_time:
                    g["g"].assign(g["eval"](t))
            op = m.op
            cols = m.bcs._gcols()
            for _ in range(self.sweeps):  # Jacobi sweeps as BoundarySet.apply, halos refreshed after each
                for g in r.groups:
                    launch(KF.robin_values, g["n"], [g["rows"], g["a"], g["b"], g["g"], *op.rows(), *cols, p.dim,
                                                     p.normals if p.normals is not None else p.x,
                                                     views[g["field"]], g["new"]], p.device)
                for g in r.groups:
                    launch(KF.scatter_rows, g["n"], [g["rows"], g["new"], views[g["field"]]], p.device)
                self._exchange(r, y)

        return constrain

    def _rhs_of(self, r: _Rank):
        m = r.model

        def rhs(t, y, out):
            m._rhs(t, y, out)
            launch(KF.zero_rows, r.halo_rows.shape[0], [r.halo_rows, out], r.device)  # halos are copied, not integrated

        return rhs

    # ------------------------------------------------------------------ the model interface
    @property
    def t(self) -> float:
        return self.ranks[0].model.t

    @property
    def n(self) -> int:
        return self.glob.n

    @property
    def state_fields(self) -> tuple:
        return self.ranks[0].model.state_fields

    @property
    def output_fields(self) -> tuple:
        return self.ranks[0].model.output_fields

    def step(self, dt: float) -> None:
        if self.name == "poisson":  # steady: one distributed solve, then the clock
            if self.info is None:
                self.solve()
            for r in self.ranks:
                m = r.model
                m.integrator.t += dt
                m.steps += 1
                m.dt_used = dt
            return
        self._run_all(lambda r: r.model.step(dt))

    def _vec_plan(self, fields: int = 1) -> list:
        """Per local rank, the exchange plan of a float64 vector of ``fields`` x n values (the rows
        of the state's first ``fields`` fields) with its own buffers: ``transport.exchange(plan, x)``
        refreshes the halo rows of ``x``."""
        nf = len(self.fields)

        def first(plan):  # a plan lists the rows field by field, the same count for each
            return {k: v if nf == fields else wp.array(v.numpy()[: v.shape[0] // nf * fields], dtype=wp.int32,
                                                       device=v.device) for k, v in plan.items()}

        vec = [SimpleNamespace(q=r.q, device=r.device, particles=SimpleNamespace(dtype=wp.float64),
                               send_plan=first(r.send_plan), recv_plan=first(r.recv_plan)) for r in self.ranks]
        self.transport.plan(vec)
        return vec

    # ------------------------------------------------------------------ the distributed solve (poisson)
    def solve(self):
        """Assemble each rank's rows (owned + halo points, float64, ``linear.assemble``) and solve
        the global system by BiCGSTAB (right Jacobi preconditioner, as ``linear.solve``'s
        default): the halo of every vector the matrix multiplies is refreshed from its owners,
        halo rows of the products are zeroed, dot products are sums over owned rows reduced
        across ranks. Vector updates are NumPy on the host (device products). Returns and keeps
        the :class:`~pntwrks_warp.linear.SolveInfo` (``residual``: the true relative residual)."""
        from . import distributed, linear

        tr = self.transport
        p = self.ranks[0].model.params
        t0 = time.perf_counter()
        if not hasattr(self, "_vec"):
            self._vec = self._vec_plan()
        sys_ = []
        for r in self.ranks:
            kw, b = r.model._system()
            A = linear.assemble(r.model.op, **kw)
            own = np.zeros(r.particles.n, bool)
            own[r.own_rows] = True
            d = np.zeros(r.particles.n)  # the diagonal of the owned rows (Jacobi)
            rows = np.repeat(np.arange(A.nrow), np.diff(A.offsets.numpy()[: A.nrow + 1]))
            cols, vals = A.columns.numpy()[: A.nnz], A.values.numpy()[: A.nnz].reshape(-1)
            on = rows == cols
            d[rows[on]] = vals[on]
            minv = np.where(own & (d != 0), 1.0 / np.where(d != 0, d, 1.0), 0.0) if p.preconditioner == "diag" \
                else own.astype(float)
            sys_.append({"A": A, "b": np.where(own, b.numpy(), 0.0), "own": own, "minv": minv,
                         "xw": wp.zeros(A.nrow, dtype=wp.float64, device=r.device),
                         "yw": wp.zeros(A.nrow, dtype=wp.float64, device=r.device),
                         "x0": np.where(own, r.model.state["u"].numpy().astype(np.float64), 0.0)})

        maxiter = p.maxiter or self.glob.n
        pre = "diag" if p.preconditioner == "diag" else None

        def one(r):  # on the rank's thread: every rank runs the same iterations (global dot products)
            k = self.ranks.index(r)
            s, vec = sys_[k], self._vec[k]

            def matvec(v):
                s["xw"].assign(v)
                tr.exchange(vec, s["xw"])
                wsp.bsr_mv(s["A"], s["xw"], s["yw"], alpha=1.0, beta=0.0)
                return np.where(s["own"], s["yw"].numpy(), 0.0)

            x, info = distributed.solve(matvec, lambda v: tr.rank_allreduce(r.q, v, "sum"), s["own"].astype(float),
                                        s["b"], s["x0"], s["minv"], methods=(p.solver,), tol=p.tol, maxiter=maxiter,
                                        preconditioner=pre)
            s["xw"].assign(x)  # owned values; the halo from the owners
            tr.exchange(vec, s["xw"])
            return info

        info = self._run_all(one)[0]
        info.time_s = time.perf_counter() - t0
        if not math.isfinite(info.residual):
            raise _all_ranks(NonFiniteError(f"poisson: the distributed {info.method} residual became NaN or infinite "
                                            f"after {info.iterations} iterations"))
        if not info.converged:
            raise _all_ranks(ConvergenceError(
                f"poisson: the distributed {info.method} reached a true relative residual of {info.residual:.3g} after "
                f"{info.iterations} iterations (physics.tol = {p.tol:g}, maxiter {maxiter})", info))
        for r, s in zip(self.ranks, sys_):
            r.model.state["u"].assign(s["xw"].numpy().astype(np.float64))
            r.model.info = info
        self.info = info
        return info

    def dt_limit(self) -> tuple[float, str]:
        lims = self.transport.allgather([r.model.dt_limit() for r in self.ranks])
        k = int(np.argmin([lim for lim, _ in lims]))
        return lims[k][0], f"{lims[k][1]} (rank {k} of {len(lims)})"

    def check(self) -> None:
        """Every rank's blow-up check; a failure of any rank is raised on every rank."""
        _collective_check(self.transport, [(r.q, r) for r in self.ranks], lambda r: r.model.check())

    def output(self, names) -> dict | None:
        """``{name: (N, ...) array}`` in the original order (one gather); None off the root."""
        names = list(names)
        parts = self.transport.gather([(r.gidx[: r.n_own], {k: np.asarray(v)[: r.n_own] for k, v in
                                                              r.model.output(names).items()}) for r in self.ranks])
        if parts is None:
            return None
        return {k: _assemble(self.glob.n, [(idx, o[k]) for idx, o in parts]) for k in names}

    def _output_positions(self) -> np.ndarray | None:
        """The points written (N, dim) [m], float64, original order, as the model's
        ``output_positions``: elasticity's deformed x0 + u (one gather); None off the root."""
        d = self.output(["displacement"])
        return None if d is None else self.glob.positions() + d["displacement"].astype(np.float64)

    def state(self, which: str = "y") -> np.ndarray | None:
        """The packed state ``(fields, N)`` in global order (``which`` 'y' or '_y_prev'); None off the root."""
        local = []
        for r in self.ranks:
            m = r.model
            a = (m.integrator.y if which == "y" else m._y_prev).numpy().astype(np.float64).reshape(len(m.fields), m.n)
            local.append((r.gidx[: r.n_own], a[:, r.own_rows].T))
        out = _assemble(self.glob.n, self.transport.gather(local))
        return None if out is None else out.T

    def diagnostics(self) -> dict | None:
        """Global mass, min, max and max change per field, as FieldModel.diagnostics, and the
        model's ``owned_diagnostics`` reduced across ranks (elasticity: energies, maxima); None off
        the root."""
        own = [getattr(r.model, "owned_diagnostics", None) for r in self.ranks]
        extra = {}
        if own[0] is not None:
            parts = [f() for f in own]
            extra = {k: self.transport.allreduce([p[k][0] for p in parts], op) for k, (_, op) in parts[0].items()}
            extra = {k: float(v) if np.ndim(v) == 0 else np.asarray(v) for k, v in extra.items()}
            finish = getattr(self.ranks[0].model, "finish_owned_diagnostics", None)  # arrays -> numbers
            if finish is not None:
                extra = finish(extra)
        y, y0 = self.state("y"), self.state("_y_prev")
        if y is None:
            return None
        vol = self.glob.get("volume").astype(np.float64)
        m = self.ranks[0].model
        out = {"t": self.t, "step": m.steps, "dt": m.dt_used}
        for k, f in enumerate(self.fields):
            out[f"mass_{f}"] = float((vol * y[k]).sum())
            out[f"min_{f}"] = float(y[k].min())
            out[f"max_{f}"] = float(y[k].max())
            out[f"max_change_{f}"] = float(np.abs(y[k] - y0[k]).max())
        out.update(extra)
        return out

    def summary(self) -> dict | None:
        d = self.diagnostics()
        lim, what = self.dt_limit()
        tr = self.transport
        exact = self.name == "poisson" and self.ranks[0].model.params.exact is not None
        err = self.output(["error"]) if exact else None  # (a gather: on every rank)
        if d is None:
            return None
        out = {"final": d, "initial": self.initial, "points": self.glob.n, "stable_dt": lim, "stability": what,
               "ranks": tr.size, "transport": tr.kind, "processes": tr.processes, "rank_devices": self.rank_devices,
               "owned": list(self.split_info.owned), "halo": list(self.split_info.halo),
               "cut_axis": "xyz"[self.split_info.axis]}
        if tr.kind == "mpi":
            out["cuda_aware_mpi"] = tr.cuda_aware
        for f in self.fields:
            out[f"mass_change_{f}"] = d[f"mass_{f}"] - self.initial[f"mass_{f}"]
        if self.initial.get("energy"):
            out["energy_change_relative"] = (d["energy"] - self.initial["energy"]) / self.initial["energy"]
        if self.name == "navier_stokes":  # the same on every rank (global residuals)
            m = self.ranks[0].model
            out.update({k: d[k] for k in ("nusselt_hot", "nusselt_cold") if k in d})
            out["pressure_solve"] = {"solves": m.solves, "iterations": m.solve_iterations, "method": m.solver,
                                     "switched_to_gmres": m.solver_switched, "bordered": m.bordered, "distributed": True}
        i = self.info if self.info is not None or self.name != "elasticity" else self.ranks[0].model.info
        if i is not None:  # poisson; elasticity's static solve
            out["solve"] = {"method": i.method, "iterations": i.iterations, "residual": i.residual,
                            "time_s": i.time_s, "distributed": True}
        if err is not None:
            e = err["error"]
            out["error_max"] = float(np.abs(e).max())
            out["error_rms"] = float(np.sqrt(np.mean(e * e)))
        return out

    def close(self) -> None:
        self.transport.close()


# ---------------------------------------------------------------------------------- moving particles
_CARRIED = ("_velocity_prev", "_x0")  # ModelTracers state that travels with a particle (besides x, phase, tags)


class DecomposedTracers:
    """Tracer particles split into slabs that keep their cuts while the particles move: at each
    frame (:meth:`migrate`) every particle goes to the rank whose slab holds it now (an
    ``alltoall`` of the leaving particles' index, position, phase, tags, start position and AB2
    velocity history); a rank whose set changed rebuilds its model from what it holds
    (``ModelTracers.load_state`` and the shared clock). Load balance: when the largest slab
    would hold more than ``1 + imbalance`` times the mean count (default 10 %), the slabs are cut
    again at the quantiles of the particles' positions (an ``allgather`` of one coordinate) before
    the particles move (``recuts`` counts it). Tracers need no halo (each moves by the
    prescribed velocity alone); the ``color`` output, the only part using neighbours, is
    computed on rank 0 on the gathered global set at frames, as the single-domain model does.
    Interface as :class:`DecomposedModel`."""

    fixed_points = False

    def __init__(self, scene: Scene, particles: ParticleSet, ranks: int | None = None, devices=None, *,
                 transport=None, imbalance: float = 0.1):
        from .models.tracers import ModelTracers

        if not imbalance >= 0:
            raise InvalidInputError(f"imbalance must be >= 0, got {imbalance!r}")
        self.imbalance, self.recuts = float(imbalance), 0

        self._cls = ModelTracers
        self.scene = scene
        self.transport = tr = _transport(transport, ranks)
        self.devices = _devices(scene, devices, tr)

        def split():  # the root cuts the slabs and sends each rank its particles
            dec = decompose(particles.positions(), particles.domain, tr.size, 1e-9 * particles.spacing)
            x = particles.positions()
            owner = np.searchsorted(dec.cuts, x[:, dec.axis], side="right")
            info = (_global_info(particles), dec.axis, dec.cuts)
            return [(info, {"gidx": idx, "x": x[idx], "phase": particles.get("phase")[idx],
                            "tags": particles.get("tags")[idx]})
                    for idx in (np.flatnonzero(owner == q) for q in range(tr.size))]

        mine = tr.scatter(_from_root(tr, split))
        info, self.axis, self.cuts = mine[0][0]
        self.glob = particles if tr.is_root else info  # the set on the root (outputs, color)
        self.migrations = 0
        self.color_model = ModelTracers(scene, particles) if "color" in scene.output.fields and tr.is_root else None
        self.owner = self._owners(particles.positions()) if tr.is_root else None  # (the root's, for the outputs)
        self.models = {}  # local rank -> (global indices, model or None)
        for q, (_, data) in zip(tr.local_ranks(), mine):
            self.models[q] = (data.pop("gidx"), self._make(q, data, None))
        del mine
        self._idle_t = 0.0
        self.rank_devices = tr.allgather([str(d) for d in self.devices.values()])

    def _owners(self, x):
        return np.searchsorted(self.cuts, x[:, self.axis], side="right")

    def _make(self, q, data, clock):
        """Rank q's model on its particles (data: x, phase, tags and, with a clock, the carried state)."""
        if len(data["x"]) == 0:
            return None
        g = self.glob
        ps = ParticleSet.from_numpy(data["x"], tags=data["tags"], tag_names=g.tag_names, phase=data["phase"],
                                    spacing=g.spacing, domain=g.domain, device=self.devices[q], dtype=g.dtype)
        m = self._cls(self._rank_scene(), ps)
        if clock is not None:
            t, dt, steps, t0, n = clock
            m.load_state({k: data[k] for k in _CARRIED if k in data}, t, dt, steps)  # (no history: AB2 restarts)
            m.advection.set_clock(t0, n)  # the same t = t0 + n dt as never split
        return m

    def _rank_scene(self):
        sc = copy.copy(self.scene)
        sc.output = copy.copy(self.scene.output)
        sc.output.fields = [f for f in self.scene.output.fields if f != "color"]  # color: on the global set
        return sc

    @property
    def _live(self):
        return [m for _, m in self.models.values() if m is not None]

    def _run_all(self, fn):
        return self.transport.run_all(fn, self._live)

    @property
    def t(self) -> float:
        live = self._live
        return live[0].t if live else self._idle_t

    @property
    def state_fields(self) -> tuple:
        return self._cls.state_fields

    @property
    def output_fields(self) -> tuple:
        return self._cls.output_fields

    def step(self, dt: float) -> None:
        if not self._live:
            self._idle_t += dt  # a rank without particles keeps the clock for the frames
        self._run_all(lambda m: m.step(dt))

    def dt_limit(self):
        lims = self.transport.allgather([m.dt_limit() for m in self._live])
        return min(lims, key=lambda v: v[0]) if lims else (float("inf"), "no particles")

    def check(self) -> None:
        _collective_check(self.transport, [(q, m) for q, (_, m) in self.models.items() if m is not None],
                          lambda m: m.check())

    def _gather(self, per: dict) -> np.ndarray | None:
        """Global array on the root from each local rank's values in its global-index order."""
        parts = self.transport.gather([(self.models[q][0], v) for q, v in per.items() if v is not None])
        return _assemble(self.glob.n, parts) if parts else None

    def positions(self) -> np.ndarray | None:
        return self._gather({q: None if m is None else m.particles.positions() for q, (_, m) in self.models.items()})

    def output(self, names) -> dict | None:
        names = list(names)
        local = [n for n in names if n != "color"]
        per = {q: None if m is None else m.output(local) for q, (_, m) in self.models.items()}
        parts = self.transport.gather([(self.models[q][0], o) for q, o in per.items() if o is not None])
        if parts is None:
            return None
        out = {k: _assemble(self.glob.n, [(idx, o[k]) for idx, o in parts]) for k in local}
        if "color" in names:
            out["color"] = self.color_model.output(["color"])["color"]
        return out

    def migrate(self) -> None:
        """Send every particle to the rank whose slab holds it; positions into the global set (root)."""
        tr = self.transport
        clocks = tr.allgather([(m.advection.t, m.advection._last_dt, m.advection.steps, m.advection._t0,
                                m.advection._n) for m in self._live[:1]])
        clock = clocks[0]
        xs = {q: m.particles.positions() for q, (_, m) in self.models.items() if m is not None}
        counts = tr.allreduce([np.bincount(self._owners(x), minlength=tr.size) for x in xs.values()]
                              or [np.zeros(tr.size, np.int64)], "sum")
        if counts.max() > (1 + self.imbalance) * counts.mean():  # re-cut: equal counts at the positions now
            self.cuts = quantile_cuts(tr, [x[:, self.axis] for x in xs.values()])
            self.recuts += 1
        packets, left = [], {}
        for q, (idx, m) in self.models.items():
            left[q] = False
            if m is None:
                packets.append([None] * tr.size)
                continue
            p = m.particles
            data = {"gidx": idx, "x": xs[q], "phase": p.get("phase"), "tags": p.get("tags"),
                    **m.output(list(_CARRIED))}
            new = self._owners(data["x"])
            left[q] = bool((new != q).any())
            packets.append([{k: v[new == d] for k, v in data.items()} if (new == d).any() else None
                            for d in range(tr.size)])
        for q, got in zip(list(self.models), tr.alltoall(packets)):
            came = any(g is not None for s, g in enumerate(got) if s != q)
            if not (came or left[q]):
                continue  # the same particles: the model goes on as it is
            got = [g for g in got if g is not None]
            if not got:
                self.models[q] = (np.empty(0, np.int64), None)
                self._idle_t = clock[0]  # no particles left here: the clock goes on without them
                continue
            data = {k: np.concatenate([g[k] for g in got]) for k in got[0]}
            order = np.argsort(data["gidx"], kind="stable")  # the set in global order, as a fresh split
            data = {k: v[order] for k, v in data.items()}
            self.models[q] = (data["gidx"], self._make(q, data, clock))
        if tr.allreduce(list(left.values()), "or"):
            self.migrations += 1
        x = self.positions()
        o = self.scene.output
        if o.restart_data and o.hdf5:  # what restart_state writes on the root: the AB2 history and the clock
            hist = self._gather({q: None if m is None else m.particles.get(_CARRIED[0])
                                 for q, (_, m) in self.models.items()})
            self._saved = (hist, clock)
        if x is not None:
            g = self.glob
            pad = np.zeros((g.n, 3))
            pad[:, : g.dim] = x
            g.x.assign(pad[g.perm].astype(np.float64 if g.dtype == wp.float64 else np.float32))
            self.owner = self._owners(x)

    # ------------------------------------------------------------------ restart
    def restart_state(self) -> tuple[dict, dict]:
        """Rank 0, after :meth:`migrate`: :meth:`ModelTracers.restart_state`'s layout in the
        original order (``perm`` the identity; no colour lists: a restart builds them), so a
        decomposed run's file restarts on one process or on any rank count."""
        hist, (t, last_dt, steps, t0, n) = self._saved
        g = self.glob
        arrays = {"perm": np.arange(g.n, dtype=np.int32), "x": g.to_original(g.x), _CARRIED[0]: hist}
        adv = {"t": t, "t0": t0, "n": n, "last_dt": last_dt, "steps": steps, "rebuilds": 0,
               "clock": 0 if n is None else int(n)}
        return arrays, {"advection": adv}

    def load_restart(self, arrays: dict | None, attrs: dict) -> None:
        """Continue from :meth:`ModelTracers.restart_state` (of a one-process run, or of
        :meth:`restart_state`): ``arrays`` (positions and AB2 history in the saved order) on rank
        0 only, None on the others; ``attrs`` on every rank. With ``arrays`` lacking the history
        (a frame's positions alone) AB2 restarts with an Euler step. Rank 0 cuts the slabs at the
        saved positions and sends each rank its particles with their start positions (the scene's
        set, as generated) and history; the clock is the saved one."""
        tr, g = self.transport, self.glob
        a = attrs["advection"]
        exact = arrays is None or _CARRIED[0] in arrays
        clock = (float(a["t"]), None if a["last_dt"] is None else float(a["last_dt"]), int(a["steps"]),
                 float(a["t0"]), None if a["n"] is None else int(a["n"]))
        send = [None] * tr.size
        if arrays is not None:
            perm = np.asarray(arrays["perm"], dtype=np.int64)  # (checked by DecomposedSimulation.restart)
            state = {}
            for k in ("x", _CARRIED[0]):
                if k in arrays:
                    v = np.asarray(arrays[k])
                    state[k] = np.empty_like(v)
                    state[k][perm] = v
            x = state["x"][:, : g.dim].astype(np.float64)
            self.cuts = decompose(x, g.domain, tr.size, 1e-9 * g.spacing).cuts
            owner = self._owners(x)
            data = {"gidx": np.arange(g.n), "x": x, "phase": g.get("phase"), "tags": g.get("tags"),
                    _CARRIED[1]: g.to_original(g.x)}  # the start positions: the scene's set, not moved yet
            if exact:
                data[_CARRIED[0]] = state[_CARRIED[0]]
            send = [{k: v[owner == d] for k, v in data.items()} for d in range(tr.size)]
        self.cuts = tr.allgather([self.cuts for _ in tr.local_ranks()])[0]
        first = tr.local_ranks()[0]
        got = tr.alltoall([send if q == first else [None] * tr.size for q in tr.local_ranks()])
        if not exact:
            clock = (clock[0], None, clock[2], clock[0], None)  # AB2 starts again with an Euler step
        for q, parts in zip(tr.local_ranks(), got):
            data = parts[0]
            self.models[q] = (data["gidx"], self._make(q, data, clock))
            if self.models[q][1] is None:
                self._idle_t = clock[0]
        if arrays is not None:
            self.owner = owner

    def summary(self) -> dict | None:
        out = self.output(["displacement"])
        owned = self.transport.allgather([len(idx) for idx, _ in self.models.values()])
        if out is None:
            return None
        d = out["displacement"]
        h = self.glob.spacing
        phase = self.glob.get("phase")
        tr = self.transport
        return {
            "return_error_max": float(d.max()), "return_error_mean": float(d.mean()),
            "return_error_rms": float(np.sqrt((d * d).mean())), "return_error_max_over_spacing": float(d.max() / h),
            "particles": int(d.size),
            "phase_counts": {int(k): int(v) for k, v in zip(*np.unique(phase, return_counts=True))},
            "ranks": tr.size, "transport": tr.kind, "processes": tr.processes, "migrations": self.migrations,
            "recuts": self.recuts, "owned": owned, "rank_devices": self.rank_devices,
        }

    def close(self) -> None:
        self.transport.close()


# ---------------------------------------------------------------------------------- runner
class DecomposedSimulation(Simulation):
    """:class:`Simulation` of a field model split into ``ranks`` slabs: same time step logic
    and the same outputs (HDF5, XDMF, USD, PNG, diagnostics.jsonl, summary.json), written from
    the gathered global arrays in the original point order. Under MPI (``transport='mpi'``, one
    process per rank) rank 0 writes every output from arrays gathered to it; the other ranks
    step and take part in the gathers (:meth:`run` returns None there). Rank 0 alone builds the
    scene's point set (``particles``; O(N) host memory there) and sends each rank its rows; on
    the other ranks ``particles`` is only its sizes (n, dim, spacing, domain, tag names, dtype).

    Args:
        scene: a :class:`Scene`, a path or a built-in name.
        ranks: number of ranks (slabs); threads: default 2; MPI: the job's size.
        devices: device per rank (list, cycled) or one for all (default the scene's device;
            under MPI ``cuda:<rank on the host>`` when CUDA is present).
        dtype, out, progress: as for :class:`Simulation`.
        transport: 'mpi' (one process per rank: the way to run) or 'thread' (every rank a
            thread of this process: the tests' harness, slower); default MPI under a launcher.
        imbalance: tracers: re-cut the slabs when the largest would hold more than
            ``1 + imbalance`` times the mean count (:class:`DecomposedTracers`).
    """

    def __init__(self, scene, *, ranks: int | None = None, devices=None, dtype=None, out=None,
                 progress: bool = True, transport=None, imbalance: float = 0.1):
        if not isinstance(scene, Scene):
            scene = load_scene(scene)
        self.scene = scene
        if dtype is not None:
            scene.scene.dtype = str(dtype)
        if scene.scene.dtype not in ("float32", "float64"):
            raise InvalidSceneError(f"scene.dtype: {scene.scene.dtype!r} is not 'float32' or 'float64'")
        _check_supported(scene)
        self.out_dir = Path(out if out is not None else scene.output.dir)
        tr = _transport(transport, ranks)
        self.progress_enabled = progress and tr.is_root
        # the ranks must run one scene (each loaded its own): a digest of its settings, O(1)
        digest = hashlib.sha1(json.dumps(_scene_dict(scene), sort_keys=True, default=str).encode()).hexdigest()
        if len(set(tr.allgather([digest for _ in tr.local_ranks()]))) > 1:
            raise _all_ranks(InvalidInputError("the ranks loaded different scenes: run them with the same scene "
                                               "file and --set options"))
        # The global set lives on the host of rank 0 alone: generated there (from the scene's seed),
        # split, each rank sent its rows, and used for the outputs (rank 0 holds O(N), the others their share).
        self.particles = _from_root(tr, lambda: build_particles(scene, "cpu", scene.scene.dtype))
        from .decomposed_lagrangian import DecomposedLagrangianNS
        from .decomposed_solid import DecomposedSolid
        from .decomposed_wcsph import DecomposedWCSPH

        cls = {"tracers": DecomposedTracers, "wcsph": DecomposedWCSPH, "solid": DecomposedSolid,
               "lagrangian_ns": DecomposedLagrangianNS}.get(scene.scene.model, DecomposedModel)
        extra = {"imbalance": imbalance} if cls is not DecomposedModel else {}
        self.model = cls(scene, self.particles, devices=devices, transport=tr, **extra)
        if not tr.is_root:
            self.particles = self.model.glob  # n, dim, spacing, ...: rank 0 alone holds the set (and writes)
        first = next(iter(self.model.devices.values())) if cls is not DecomposedModel else self.model.ranks[0].device
        self.device = resolve_device(first)
        self.step_index = 0
        self.frame_index = 0
        self._writers = []
        self._dt = self._choose_dt()
        self._tell_model_dt()  # the blow-up watch: the dt and the limit it was checked against

    def _write_frame(self):
        sync = getattr(self.model, "migrate", None)
        if sync is not None:  # moving particles: change owners, positions into the global set for the writers
            sync()
        super()._write_frame()

    def _follow_frame(self):
        """What :meth:`_write_frame` does on rank 0, on the other ranks: the same collective calls
        in the same order (migrate, check, output, diagnostics), nothing written."""
        sync = getattr(self.model, "migrate", None)
        if sync is not None:
            sync()
        self.model.check()
        moved = getattr(self.model, "output_positions", None)  # elasticity's deformed points: a gather
        if moved is not None:
            moved()
        o = self.scene.output
        names = set(o.fields)
        self.model.output(sorted(names if "phase" in self.model.output_fields else names - {"phase"}))
        if getattr(self.model, "diagnostics", None) is not None and (o.hdf5 or o.usd):  # root: only with writers
            self.model.diagnostics()
        self.frame_index += 1

    def _metadata(self) -> dict:
        md = super()._metadata()
        md["device"] = ",".join(self.model.rank_devices)
        md["ranks"] = len(self.model.rank_devices)
        md["transport"] = self.model.transport.kind
        return md

    def run(self) -> dict | None:
        """Run to ``t_end`` (or ``max_steps``); rank 0 returns the summary (written to
        summary.json), the other MPI ranks None."""
        if self.model.transport.is_root:
            summary = super().run()
            summary["device"] = self._metadata()["device"]
            return summary
        s = self.scene
        full = s.output.frames * self.steps_per_frame
        total = full if s.time.max_steps is None else min(full, s.time.max_steps)
        if getattr(self, "_restart", None) is None:  # rank 0 writes the first frame of a fresh run only
            self._follow_frame()
        while self.step_index < total:
            self.model.step(self._dt)
            self.step_index += 1
            if self.step_index % self.steps_per_frame == 0 or self.step_index == total:
                self._follow_frame()
        self.model.summary()
        return None

    @classmethod
    def restart(cls, path, *, frame: int = -1, ranks: int | None = None, devices=None, progress: bool = True,
                max_steps: int | None = None, transport=None) -> "DecomposedSimulation":
        """Continue the run in HDF5 file ``path`` (a one-process or a decomposed run, any rank
        count) from ``frame`` (default the last) on ``ranks`` ranks, in the same folder. Rank 0
        alone reads the file (:func:`~pntwrks_warp.writers.find_restart`: checked frames, the
        salvage of a damaged end) and sends each rank only its rows.

        Field models take their owned and halo values from the frame's fields and the time
        integration starts again from them (as :meth:`Simulation.restart` from a frame without
        restart state: the Adams-Bashforth history restarts, so the continuation matches an
        uninterrupted run to the scheme's truncation error). ``wcsph``, ``solid`` and the tracers continue
        from the frame's restart state (``output.restart_data``: the newest frames of a run keep
        one; positions, velocities, densities, the first half kick's accelerations or the AB2
        history, the clock and the run's dt): the continuation is the uninterrupted run's to
        round-off (the neighbour sums run in another order). ``wcsph`` and ``solid`` are refused from a frame
        without it, as by :meth:`Simulation.restart`; tracers then restart AB2 from the frame's
        positions (``notes`` says so). Call :meth:`resume`."""
        from .simulation import scene_from_dict
        from .writers import find_restart

        path = Path(path)
        tr = _transport(transport, ranks)
        found = {}

        def read():  # rank 0: what every rank needs to know of the file (no arrays)
            point = find_restart(path, frame)
            found["point"] = point
            fr, st = point.frame, point.state
            md = fr.metadata
            if "scene_json" not in md:
                raise InvalidSceneError(f"{path} holds no pntwrks scene metadata: it cannot be restarted")
            return {"scene_json": md["scene_json"], "scene_toml": str(md.get("scene_toml", "")), "index": fr.index,
                    "step": fr.step, "time": fr.time, "fields": sorted(fr.fields), "notes": list(point.notes),
                    "salvage": point.salvage, "damaged": list(point.damaged),
                    "state": None if st is None else st.attrs, "static": point.static is not None}

        info = _from_root(tr, read, share=True)
        point = found.get("point")  # rank 0 only
        scene = scene_from_dict(json.loads(info["scene_json"]), info["scene_toml"])
        name, index, step = scene.scene.model, info["index"], info["step"]
        scene.time.max_steps = None
        if max_steps is not None:
            if int(max_steps) <= step:
                raise _all_ranks(InvalidInputError(f"max_steps = {max_steps} must be beyond the step {step} of the "
                                                   f"frame the restart continues from (frame {index})"))
            scene.time.max_steps = int(max_steps)
        moving = name in ("tracers", "wcsph", "solid", "lagrangian_ns")
        state = info["state"]
        if name in ("wcsph", "solid", "lagrangian_ns") and state is None:
            raise _all_ranks(OutputError(f"frame {index} of {path}: the {name} model restarts only from frames that keep "
                                         "the restart state (the newest frames of a run with output.restart_data = "
                                         "true)"))
        sim = cls(scene, ranks=ranks, devices=devices, out=path.parent, progress=progress, transport=tr)
        notes = list(info["notes"])
        if moving:
            if state is not None:
                run = state["run"]
                sim._dt, sim.steps_per_frame = float(run["dt"]), int(run["steps_per_frame"])
                sim.dt_limit, sim.dt_limit_reason = float(run["dt_limit"]), run["dt_limit_reason"]
                sim._tell_model_dt()
                arrays, attrs = (None if point is None else point.state.arrays), state["model"]
                how = (f"the restart state of frame {index} (the uninterrupted run's to "
                       f"{'the pressure solver tolerance' if name == 'lagrangian_ns' else 'round-off'})")
            else:  # tracers: the frame's positions, AB2 restarts
                attrs = {"advection": {"t": info["time"], "t0": info["time"], "n": None, "last_dt": None,
                                       "steps": step}}
                arrays = None if point is None else {"perm": np.arange(len(point.frame.positions)),
                                                     "x": point.frame.positions}
                how = f"the positions of frame {index} (no restart state: AB2 restarts with an Euler step)"

            def check_file():  # rank 0: the saved set is the scene's, as it started and as many
                n, dim, st = sim.particles.n, sim.particles.dim, point.static
                perm = np.asarray(arrays["perm"])
                if perm.shape != (n,) or not np.array_equal(np.sort(perm), np.arange(n)):
                    raise OutputError(f"{path}: the restart state of frame {index} holds {perm.shape[0]} particles, "
                                      f"the scene {n}")
                if st is not None and not (np.shape(st[0]["x"])[0] == n and np.array_equal(
                        np.asarray(st[0]["x"])[:, :dim].astype(np.float64), sim.particles.positions())):
                    raise OutputError(f"{path}: the particles the run started from (/restart/static) are not the "
                                      "ones its scene generates here (another package version?): it cannot be "
                                      "continued decomposed")

            try:
                _from_root(tr, check_file)
                sim.model.load_restart(arrays, attrs)
            except BaseException:
                tr.close()
                raise
        else:
            need = [f for f in sim.model.fields if f in info["fields"]]
            missing = [f for f in sim.model.fields if f not in info["fields"]]
            m0 = sim.model.ranks[0].model  # flow models write 'velocity', elasticity 'displacement' too: split
            for vec, comps in (("velocity", getattr(m0, "vel", ())), ("displacement", getattr(m0, "disp", ()))):
                if vec in info["fields"] and comps and set(comps) <= set(missing):
                    need, missing = need + [vec], [f for f in missing if f not in comps]
            if missing:
                raise _all_ranks(OutputError(f"frame {index} of {path} lacks the state field(s) {missing} (not in "
                                             "output.fields): it cannot be continued from"))
            # rank 0 sends each rank the frame's values of the points it holds
            held = tr.gather([r.gidx for r in sim.model.ranks])
            send = [[None] * tr.size for _ in tr.local_ranks()]
            if held is not None:
                fields = {f: np.asarray(point.frame.fields[f]) for f in need}
                send[0] = [{f: v[g] for f, v in fields.items()} for g in held]
            for r, parts in zip(sim.model.ranks, tr.alltoall(send)):
                r.model.load_state(parts[0], info["time"], sim._dt, step)
            how = f"the fields of frame {index} (the time integration restarts there)"
        sim.notes = notes + [f"continued on {tr.size} ranks from {how}"]
        sim.step_index = step
        sim.frame_index = index + 1
        sim._restart = (path, index, info["salvage"], set(info["damaged"]))
        return sim
