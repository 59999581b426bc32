"""Domain decomposition of field models on fixed points across the devices of one host.

Each rank owns a slab of points along the domain's longest axis (equal point counts: cuts at
quantiles of that coordinate) and holds, besides them, halo points: every point within the
neighbour support radius of an owned point (minimum image on periodic axes). A rank builds the
scene's model on its owned + halo points with the same support radius, so every owned stencil
holds exactly the neighbours of the single-domain run (in another order: agreement to
round-off).

Ranks run in one Python thread each (Warp launches release the GIL), a rank per device or
several on one device; halo values travel as array copies (``wp.copy`` of gathered rows; a peer
copy between two CUDA devices) with a ``threading.Barrier`` between the phases: the pattern of
one MPI process per GPU, so the transport can later be swapped.

Halo points are not integrated: their time derivatives are zeroed after every right-hand side,
and after every new state (each step and Runge-Kutta stage: the integrator's ``constrain``
hook) their values are overwritten from their owners, before and after every Jacobi sweep of
the boundary conditions, which act on owned points only. The time step is the smallest
``dt_limit()`` of all ranks (each its own power iteration, halo rows held at zero), then the
frame logic of :class:`~pntwrks_warp.simulation.Simulation`, which also writes the outputs: the
gathered model looks like a single-domain model to it.

Moving tracer particles (:class:`DecomposedTracers`) keep the slab cuts and change owner at
each frame. Not supported yet (clear errors): models with global reductions (Cahn-Hilliard,
Allen-Cahn with conservation, the conservative level set) and global solves (poisson). Initial or boundary expressions with ``rand()``/``randn()`` draw per rank, so such
fields differ from the single-domain draw (same distribution).
"""

from __future__ import annotations

import copy
import threading
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import warp as wp
from scipy.spatial import cKDTree

from .errors import (
    InvalidInputError,
    InvalidSceneError,
    NonFiniteError,
    TooFewNeighborsError,
)
from .kernels import fields as KF
from .models import MODELS
from .models.field import spectral_radius
from .particles import ParticleSet
from .runtime import launch, resolve_device
from .scene import Scene, load_scene
from .simulation import Simulation, build_particles

__all__ = ["SUPPORTED_MODELS", "DecomposedModel", "DecomposedSimulation", "DecomposedTracers", "SlabDecomposition",
           "decompose"]

SUPPORTED_MODELS = ("heat", "advection_diffusion", "reaction_diffusion", "burgers")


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
    pairs = _pairs_within(points, lo, hi, domain.periodic, radius * (1 + 1e-6))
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
    if name == "cahn_hilliard":
        why = ("its right-hand side is fourth order (the Laplacian of the chemical potential needs a halo two "
               "supports wide) and physics.conserve removes the global volume-weighted mean of dpsi/dt every "
               "evaluation (a global reduction across ranks)")
    elif name == "allen_cahn" and phys.get("conservation", "none") != "none":
        why = (f"physics.conservation = {phys['conservation']!r} subtracts a Lagrange multiplier made of sums over "
               "all points every evaluation (a global reduction across ranks); conservation = 'none' is local but "
               "not verified under decomposition yet")
    elif name == "level_set" and phys.get("form", "standard") == "conservative":
        why = "the conservative form removes the global mass defect every evaluation (a global reduction)"
    elif name == "poisson":
        why = "it solves a global linear system"
    elif name not in SUPPORTED_MODELS and name != "tracers":
        why = "it is not verified under decomposition yet"
    if why:
        raise InvalidSceneError(
            f"scene.model = {name!r} cannot run decomposed across ranks: {why}; supported: "
            f"{', '.join(SUPPORTED_MODELS)} (run it with ranks = 1 through Simulation)")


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
class _Rank:
    """The model of one rank on its owned + halo points, and its exchange plan."""

    def __init__(self, q, device, scene, glob: ParticleSet, dec: SlabDecomposition):
        self.q, self.device = q, device
        self.gidx = dec.local(q)
        self.n_own = len(dec.owned[q])
        g = self.gidx
        x = glob.positions()[g]
        normals = glob.get("normals")[g] if glob.normals is not None else None
        self.particles = ParticleSet.from_numpy(
            x, normals=normals, tags=glob.get("tags")[g], tag_names=glob.tag_names, phase=glob.get("phase")[g],
            volume=glob.get("volume")[g], mass=glob.get("mass")[g], spacing=glob.spacing, domain=glob.domain,
            device=device, dtype=glob.dtype)
        sc = copy.deepcopy(scene)
        sc.neighbors.min_neighbors = 0  # halo rows at the rim have short rows: checked on owned rows below
        local_tags = set(np.unique(glob.get("tags")[g]).tolist())
        self.kept = []  # conditions with points on this rank (BoundarySet refuses one with none)
        for k, bc in enumerate(scene.boundary):
            codes = _tag_codes(bc.tags, glob.tag_names)
            if codes is None or codes & local_tags:
                self.kept.append(k)
        sc.boundary = [scene.boundary[k] for k in self.kept]
        self.model = MODELS[scene.scene.model](sc, self.particles)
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


# ---------------------------------------------------------------------------------- all ranks
class DecomposedModel:
    """The ranks' models behind the interface :class:`Simulation` uses of one model (``step``,
    ``t``, ``dt_limit``, ``check``, ``output``, ``diagnostics``, ``summary``): outputs are the
    owned values of every rank gathered in the global (original) order.

    Args:
        scene: the scene (model on fixed points, one of ``SUPPORTED_MODELS``).
        particles: the global point set (from ``build_particles``; not reordered).
        ranks: number of ranks R.
        devices: per rank device (list, cycled) or one device for all; default the scene's.
        staged: copy halo values through a receive buffer on the holder's device even when
            owner and holder share a device (the path of two devices; for tests).
    """

    fixed_points = True

    def __init__(self, scene: Scene, particles: ParticleSet, ranks: int, devices=None, *, staged: bool = False):
        _check_supported(scene)
        if scene.scene.model == "tracers":
            raise InvalidInputError("tracers move: decompose them with DecomposedTracers (DecomposedSimulation picks it)")
        self.staged = bool(staged)
        self.scene, self.glob = scene, particles
        if getattr(MODELS[scene.scene.model], "fixed_points", False) is not True:  # pragma: no cover - guarded above
            raise InvalidSceneError(f"scene.model = {scene.scene.model!r} is not a model on fixed points")
        if devices is None:
            devices = [None if scene.scene.device == "auto" else scene.scene.device]
        if isinstance(devices, (str, wp.Device)):
            devices = [devices]
        devs = [resolve_device(devices[q % len(devices)]) for q in range(int(ranks))]
        h = particles.spacing
        self.dec = decompose(particles.positions(), particles.domain, ranks, scene.neighbors.support * h)
        self.ranks = [_Rank(q, devs[q], scene, particles, self.dec) for q in range(self.dec.ranks)]
        self.name = self.ranks[0].model.name
        self.fields = self.ranks[0].model.fields
        # A condition held by no rank has no points at all: the single-domain error.
        held = set().union(*(r.kept for r in self.ranks))
        for k, bc in enumerate(scene.boundary):
            if k not in held:
                raise InvalidSceneError(f"boundary[{k}].tags {list(bc.tags)}: no points carry these tags")
        neumann = any(g["b"].numpy().any() for r in self.ranks for g in r.model.bcs.groups)
        any_bc = any(r.model.bcs.groups for r in self.ranks)
        self.sweeps = (self.ranks[0].model.bcs.sweeps if neumann else 1) if any_bc else 0
        self._plan_exchange()
        self.barrier = threading.Barrier(len(self.ranks))
        self.pool = ThreadPoolExecutor(max_workers=len(self.ranks), thread_name_prefix="pntwrks-rank")
        for r in self.ranks:  # compile/load every kernel module on this thread: first launches would race
            m = r.model
            tmp = wp.empty_like(m.integrator.y)
            m._rhs(0.0, m.integrator.y, tmp)
            m.integrator._combine(m.integrator.y, [tmp], [0.0], 1.0)
            m.integrator.rhs, m.integrator.constrain = self._rhs_of(r), self._constrain_of(r)
        for r in self.ranks:  # undo the model's own start-up constraint (its Jacobi sweeps saw wrong halos)
            r.model.integrator.y.assign(r.model._initial_state())
        self._run_all(lambda r: r.model.integrator.constrain(0.0, r.model.integrator.y))
        for r in self.ranks:
            m = r.model
            m.integrator.reset_history()
            m._y_prev = wp.clone(m.integrator.y)
            mask = np.unique(np.concatenate([m.bcs.rows(f) for f in m.fields] + [r.halo_local_rows]))
            p = r.particles
            m._rho_lap = spectral_radius(lambda x, m=m: m.laplacian(x, wp.empty_like(x)), m.n, p.device, p.dtype,
                                         mask_rows=mask, seed=scene.scene.seed)
        if self.name == "burgers":  # its shock-viscosity cap uses max |U| of the initial state: the global one
            umax = max(r.model._umax for r in self.ranks)
            for r in self.ranks:
                r.model._umax = umax
        self.initial = self.diagnostics()

    # ------------------------------------------------------------------ threads
    def _run_all(self, fn) -> list:
        """Run ``fn(rank)`` on every rank, one thread each; the first error (not the broken
        barriers it causes in the others) is raised."""
        def guarded(r):
            try:
                return fn(r)
            except BaseException:
                self.barrier.abort()
                raise

        futures = [self.pool.submit(guarded, r) for r in self.ranks]
        errors, out = [], []
        for f in futures:
            try:
                out.append(f.result())
            except BaseException as e:  # noqa: BLE001 - re-raised below
                errors.append(e)
        if errors:
            self.barrier.reset()
            first = next((e for e in errors if not isinstance(e, threading.BrokenBarrierError)), errors[0])
            raise first
        return out

    # ------------------------------------------------------------------ halo exchange
    def _plan_exchange(self):
        """For each (owner r -> holder q): rows of r's state to send, rows of q's state to fill,
        over all fields; a send buffer on r's device and, across devices, a receive buffer on q's."""
        dec = self.dec
        pos_in_owned = np.empty(len(dec.owner), dtype=np.int64)
        for q in range(dec.ranks):
            pos_in_owned[dec.owned[q]] = np.arange(len(dec.owned[q]))
        for r in self.ranks:
            r.sends, r.recvs = {}, []
        for q, rq in enumerate(self.ranks):
            halo = dec.halo[q]
            own = dec.owner[halo]
            nf, nq = len(rq.model.fields), rq.particles.n
            for src in np.unique(own):
                rs = self.ranks[src]
                sel = np.flatnonzero(own == src)
                src_rows = rs.own_rows[pos_in_owned[halo[sel]]]
                dst_rows = rq.halo_local_rows[sel]
                ns = rs.particles.n
                s_idx = rs._wp_rows(np.concatenate([f * ns + src_rows for f in range(nf)]))
                d_idx = rq._wp_rows(np.concatenate([f * nq + dst_rows for f in range(nf)]))
                dt = rs.particles.dtype
                send = wp.empty(s_idx.shape[0], dtype=dt, device=rs.device)
                rs.sends[q] = (s_idx, send)
                recv = None if rs.device == rq.device and not self.staged else wp.empty(d_idx.shape[0], dtype=dt, device=rq.device)
                rq.recvs.append((send, recv, d_idx))

    def _exchange(self, r: _Rank, y: wp.array) -> None:
        """Halo rows of ``y`` (rank r's state) from their owners: pack, barrier, copy + scatter,
        barrier (the send buffers are reused by the next exchange)."""
        for s_idx, send in r.sends.values():
            wp.copy(send, y[s_idx])
        if r.device.is_cuda:
            wp.synchronize_device(r.device)
        self.barrier.wait()
        for send, recv, d_idx in r.recvs:
            if recv is not None:
                wp.copy(recv, send)  # a peer copy between two CUDA devices
            launch(KF.scatter_rows, d_idx.shape[0], [d_idx, send if recv is None else recv, y], r.device)
        if r.device.is_cuda:
            wp.synchronize_device(r.device)
        self.barrier.wait()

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
        self._run_all(lambda r: r.model.step(dt))

    def dt_limit(self) -> tuple[float, str]:
        lims = [r.model.dt_limit() for r in self.ranks]
        k = int(np.argmin([lim for lim, _ in lims]))
        return lims[k][0], f"{lims[k][1]} (rank {k} of {len(lims)})"

    def check(self) -> None:
        for r in self.ranks:
            try:
                r.model.check()
            except NonFiniteError as e:  # the rank's own limit in the text; the global one is dt_limit()
                raise NonFiniteError(f"rank {r.q} of {len(self.ranks)}: {e}") from e

    def _gather(self, per_rank) -> np.ndarray:
        """Global (original order) array from each rank's values in its local original order."""
        first = np.asarray(per_rank[0])
        out = np.empty((self.glob.n, *first.shape[1:]), dtype=first.dtype)
        for r, v in zip(self.ranks, per_rank):
            out[self.dec.owned[r.q]] = np.asarray(v)[: r.n_own]
        return out

    def output(self, names) -> dict:
        names = list(names)
        per = [r.model.output(names) for r in self.ranks]
        return {k: self._gather([o[k] for o in per]) for k in names}

    def state(self, which: str = "y") -> np.ndarray:
        """The packed state ``(fields, N)`` in global order (``which`` 'y' or '_y_prev')."""
        out = np.empty((len(self.fields), self.glob.n))
        for r in self.ranks:
            m = r.model
            a = (m.integrator.y if which == "y" else m._y_prev).numpy().astype(np.float64).reshape(len(m.fields), m.n)
            out[:, self.dec.owned[r.q]] = a[:, r.own_rows]
        return out

    def diagnostics(self) -> dict:
        """Global mass, min, max and max change per field, as FieldModel.diagnostics (no energy)."""
        vol = self.glob.get("volume").astype(np.float64)
        y, y0 = self.state("y"), self.state("_y_prev")
        m = self.ranks[0].model
        out = {"t": self.t, "step": m.steps, "dt": m.dt_used}
        for k, f in enumerate(self.fields):
            out[f"mass_{f}"] = float((vol * y[k]).sum())
            out[f"min_{f}"] = float(y[k].min())
            out[f"max_{f}"] = float(y[k].max())
            out[f"max_change_{f}"] = float(np.abs(y[k] - y0[k]).max())
        return out

    def summary(self) -> dict:
        d = self.diagnostics()
        lim, what = self.dt_limit()
        out = {"final": d, "initial": self.initial, "points": self.glob.n, "stable_dt": lim, "stability": what,
               "ranks": len(self.ranks), "rank_devices": [str(r.device) for r in self.ranks],
               "owned": [int(r.n_own) for r in self.ranks],
               "halo": [len(h) for h in self.dec.halo], "cut_axis": "xyz"[self.dec.axis]}
        for f in self.fields:
            out[f"mass_change_{f}"] = d[f"mass_{f}"] - self.initial[f"mass_{f}"]
        return out

    def close(self) -> None:
        self.pool.shutdown(wait=True)



# ---------------------------------------------------------------------------------- moving particles
class DecomposedTracers:
    """Tracer particles split into slabs that keep their cuts while the particles move: at each
    frame (:meth:`migrate`) every particle goes to the rank whose slab holds it now, carrying its
    state (phase, start position, the AB2 velocity history) through ``ModelTracers.load_state``,
    and the gathered positions go into the global set for the writers. Tracers need no halo
    (each moves by the prescribed velocity alone); the ``color`` output, the only part using
    neighbours, is computed on the gathered global set at frames, as the single-domain model
    does. Interface as :class:`DecomposedModel`."""

    fixed_points = False

    def __init__(self, scene: Scene, particles: ParticleSet, ranks: int, devices=None):
        from .models.tracers import ModelTracers

        self._cls = ModelTracers
        self.scene, self.glob = scene, particles
        if devices is None:
            devices = [None if scene.scene.device == "auto" else scene.scene.device]
        if isinstance(devices, (str, wp.Device)):
            devices = [devices]
        self.devices = [resolve_device(devices[q % len(devices)]) for q in range(int(ranks))]
        dec = decompose(particles.positions(), particles.domain, ranks, 1e-9 * particles.spacing)
        self.axis, self.cuts = dec.axis, dec.cuts
        self.migrations = 0
        self.color_model = ModelTracers(scene, particles) if "color" in scene.output.fields else None
        x = particles.positions()
        self._build(x, self._owners(x), None)
        self.pool = ThreadPoolExecutor(max_workers=len(self.models), thread_name_prefix="pntwrks-rank")

    def _owners(self, x):
        return np.searchsorted(self.cuts, x[:, self.axis], side="right")

    def _build(self, x, owner, state):
        """Rank sets and models for the owners ``owner`` (state: gathered fields, t, dt, steps, t0, n)."""
        g = self.glob
        tags, phase = g.get("tags"), g.get("phase")
        self.owner, self.gidx, self.models = owner, [], []
        for q, dev in enumerate(self.devices):
            idx = np.flatnonzero(owner == q)
            self.gidx.append(idx)
            if idx.size == 0:
                self.models.append(None)
                continue
            ps = ParticleSet.from_numpy(x[idx], tags=tags[idx], tag_names=g.tag_names, phase=phase[idx],
                                        spacing=g.spacing, domain=g.domain, device=dev, dtype=g.dtype)
            m = self._cls(self._rank_scene(), ps)
            if state is not None:
                fields, t, dt, steps, t0, n = state
                m.load_state({k: v[idx] for k, v in fields.items()}, t, dt, steps)
                m.advection.set_clock(t0, n)  # the same t = t0 + n dt as never split
            self.models.append(m)

    def _rank_scene(self):
        sc = copy.copy(self.scene)
        sc.output = copy.copy(self.scene.output)
        sc.output.fields = [f for f in self.scene.output.fields if f != "color"]  # color: on the global set
        return sc

    @property
    def _live(self):
        return [m for m in self.models if m is not None]

    def _run_all(self, fn):
        return list(self.pool.map(fn, self._live))

    @property
    def t(self) -> float:
        return self._live[0].t

    @property
    def state_fields(self) -> tuple:
        return self._cls.state_fields

    @property
    def output_fields(self) -> tuple:
        return self._cls.output_fields

    def step(self, dt: float) -> None:
        self._run_all(lambda m: m.step(dt))

    def dt_limit(self):
        lims = [m.dt_limit() for m in self._live]
        return min(lims, key=lambda v: v[0])

    def check(self) -> None:
        for m in self._live:
            m.check()

    def _gather(self, name, per):
        first = next(v for v in per if v is not None)
        out = np.empty((self.glob.n, *np.asarray(first).shape[1:]), dtype=np.asarray(first).dtype)
        for idx, v in zip(self.gidx, per):
            if v is not None:
                out[idx] = v
        return out

    def positions(self) -> np.ndarray:
        return self._gather("x", [None if m is None else m.particles.positions() for m in self.models])

    def output(self, names) -> dict:
        names = list(names)
        local = [n for n in names if n != "color"]
        per = [None if m is None else m.output(local) for m in self.models]
        out = {k: self._gather(k, [None if o is None else o[k] for o in per]) for k in local}
        if "color" in names:
            out["color"] = self.color_model.output(["color"])["color"]
        return out

    def migrate(self) -> None:
        """Send every particle to the rank whose slab holds it; positions into the global set."""
        x = self.positions()
        g = self.glob
        pad = np.zeros((g.n, 3))
        pad[:, : g.dim] = x
        g.x.assign(pad[g.perm].astype(np.float64 if g.dtype == wp.float64 else np.float32))
        owner = self._owners(x)
        if np.array_equal(owner, self.owner):
            return
        fields = self.output([f for f in self.state_fields if f != "phase"])
        a = self._live[0].advection
        self._build(x, owner, (fields, a.t, a._last_dt, a.steps, a._t0, a._n))
        self.migrations += 1

    def summary(self) -> dict:
        d = self.output(["displacement"])["displacement"]
        h = self.glob.spacing
        phase = self.glob.get("phase")
        return {
            "return_error_max": float(d.max()), "return_error_mean": float(d.mean()),
            "return_error_rms": float(np.sqrt((d * d).mean())), "return_error_max_over_spacing": float(d.max() / h),
            "particles": int(d.size),
            "phase_counts": {int(k): int(v) for k, v in zip(*np.unique(phase, return_counts=True))},
            "ranks": len(self.models), "migrations": self.migrations,
            "owned": [len(i) for i in self.gidx],
        }

    def close(self) -> None:
        self.pool.shutdown(wait=True)

# ---------------------------------------------------------------------------------- runner
class DecomposedSimulation(Simulation):
    """:class:`Simulation` of a field model split into ``ranks`` slabs: same time step logic
    and the same outputs (HDF5, XDMF, USD, PNG, diagnostics.jsonl, summary.json), written from
    the gathered global arrays in the original point order.

    Args:
        scene: a :class:`Scene`, a path or a built-in name.
        ranks: number of ranks (slabs).
        devices: device per rank (list, cycled) or one for all (default the scene's device).
        dtype, out, progress: as for :class:`Simulation`.
    """

    def __init__(self, scene, *, ranks: int = 2, devices=None, dtype=None, out=None, progress: bool = True):
        if not isinstance(scene, Scene):
            scene = load_scene(scene)
        self.scene = scene
        if dtype is not None:
            scene.scene.dtype = str(dtype)
        if scene.scene.dtype not in ("float32", "float64"):
            raise InvalidSceneError(f"scene.dtype: {scene.scene.dtype!r} is not 'float32' or 'float64'")
        _check_supported(scene)
        self.out_dir = Path(out if out is not None else scene.output.dir)
        self.progress_enabled = progress
        # The global set lives on the host: it is generated once, split, and used for the outputs.
        self.particles = build_particles(scene, "cpu", scene.scene.dtype)
        cls = DecomposedTracers if scene.scene.model == "tracers" else DecomposedModel
        self.model = cls(scene, self.particles, ranks, devices)
        self.device = resolve_device(self.model.devices[0] if cls is DecomposedTracers else self.model.ranks[0].device)
        self.step_index = 0
        self.frame_index = 0
        self._writers = []
        self._dt = self._choose_dt()

    def _write_frame(self):
        sync = getattr(self.model, "migrate", None)
        if sync is not None:  # moving particles: change owners, positions into the global set for the writers
            sync()
        super()._write_frame()

    def _metadata(self) -> dict:
        md = super()._metadata()
        devs = self.model.devices if isinstance(self.model, DecomposedTracers) else [r.device for r in self.model.ranks]
        md["device"] = ",".join(map(str, devs))
        md["ranks"] = len(devs)
        return md

    def run(self, _restart_writer=None, _replay=None) -> dict:
        if _restart_writer is not None:
            raise InvalidInputError("a decomposed run cannot restart yet: restart it with Simulation.restart")
        summary = super().run()
        summary["device"] = self._metadata()["device"]
        return summary

    @classmethod
    def restart(cls, *args, **kwargs):
        raise InvalidInputError("DecomposedSimulation.restart is not implemented: use Simulation.restart")

