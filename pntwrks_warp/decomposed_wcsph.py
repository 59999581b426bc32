"""The moving-particle fluid ``wcsph`` (one or several phases) split into slabs over ranks (threads of one
process or MPI processes, :mod:`pntwrks_warp.transport`).

Each rank owns the particles (fluid and wall) whose coordinate along the cut axis lies in its
slab when the split is made, and holds besides them every particle within ``W = R + 2 delta`` of
the slab (R the support radius, delta = dx/2, 0.7 dx with particle shifting, which moves a particle
up to 0.2 dx a step besides its drift): while no particle has moved more than delta since
the split, every particle within R of an owned particle is held. The slabs are cut at quantiles
of the fluid particles' coordinate (each rank gets a share of the fluid) along the longest
non-periodic axis of the set (see the end for periodic sets).

Every rank steps its own :class:`~pntwrks_warp.models.wcsph.ModelWCSPH` on what it holds, with
the single-domain run's constants (c0 and the reference speed of the whole fluid). Inside the
step the halo rows are refreshed from their owners exactly where a neighbour pass reads them
(:meth:`ModelWCSPH._halo`): the velocity after the first half kick, the density gradient before
the continuity, positions and densities after the drift (with shifting, the shifted velocity
too), and the walls' extrapolated density, pressure and velocity before the momentum. Several
phases (``physics.densities``): the phase ids and masses are fixed and travel with the split;
inside the step the phase-restricted density gradient, and before the momentum the walls'
velocity and their pressure per phase (``n_phases`` values a wall particle, rows of that width in
the halo plans); the fluid's pressure is the EOS of the refreshed density on every rank. So every owned particle sees the single-domain
neighbours with the single-domain values; the sums run in another neighbour order, so the
agreement is to round-off. Halo rows past the first neighbour pass are not exact between
refreshes (their own neighbours are missing) and are never read by an owned particle.

When a particle has moved more than delta since the split (a max reduced over the ranks after
each step) the split is made again from the current state: the fluid counts of the slabs are
reduced over the ranks (R numbers), the slabs are re-cut when the largest would hold more than
``1 + imbalance`` times the mean fluid count (the fluid's coordinates along the cut axis gathered
to rank 0, which sends back the R - 1 cuts), each rank sends every other the rows of its owned
particles that the other now holds (one ``alltoall``: a rank holds a
particle when it owns it or the particle lies within W of its slab, which the sender decides
from the particle's coordinate alone), and each rank builds its model again on its new set with
the carried state and clock. Each side of a halo plan lists the rows in global order (the
owner: its owned rows within W of the holder's slab; the holder: its halo rows of that owner),
so no rank needs a global array.

Outputs: at frames the owned rows are gathered to rank 0 into a host copy of the single-domain
model, which writes and reports (diagnostics, summary) as a one-process run does. That copy and
the scene's point set are built on rank 0 alone (the constants c0, the reference speed and the
start), which makes the first split as the only source of rows. The particles' tags, masses and
phases travel with their rows at every split, so a rank other than 0 holds host memory in
proportion to what it holds (owned + halo rows, O(R) plan metadata); rank 0 holds O(N) (the host
model it writes from).

Restart: at frames rank 0 writes the restart state of the gathered set in the one-process layout
(order and lists of a one-process build there), so one process or any rank count continues from it;
:meth:`DecomposedWCSPH.load_restart` makes a new split at the saved positions, rank 0 sending each
rank its rows of the saved state, with the saved clock.

The cut axis is the longest non-periodic one; with every axis periodic the longest, and then the
first and the last slab meet through the seam (a particle's images one period either side count
for the halos, a wrapped particle's displacement is taken through the seam). Nothing is refused.
"""

from __future__ import annotations

import copy

import numpy as np
import warp as wp

from .errors import InvalidSceneError
from .kernels import neighbors as KNB
from .models.wcsph import WALL_TAG, ModelWCSPH
from .neighbors import NeighborList
from .particles import ParticleSet
from .runtime import launch_tiled

__all__ = ["DecomposedWCSPH", "check_wcsph"]

_POINT = ("tags", "mass", "phase")  # fixed per particle: they travel with its rows at every split


def check_wcsph(scene) -> str | None:
    """Why this wcsph scene cannot run decomposed (None: it can; every wcsph scene can)."""
    return None


class DecomposedWCSPH:
    """``wcsph`` over ranks (see the module docstring); interface as
    :class:`~pntwrks_warp.decomposition.DecomposedTracers`.

    Args:
        scene, particles: the scene and its global particle set (host).
        ranks, devices, transport: as for :class:`~pntwrks_warp.decomposition.DecomposedModel`.
        imbalance: re-cut the slabs at a new split when the largest holds more than
            ``1 + imbalance`` times the mean fluid count.
    """

    fixed_points = False
    uses_safety = True
    _point_keys = _POINT  # per-particle data that travels with the rows (a subclass may carry more)

    def _fluid(self, tags) -> np.ndarray:
        """Which rows (by their tags) count for the slabs' shares: the fluid particles."""
        return tags != WALL_TAG

    def __init__(self, scene, particles: ParticleSet | None, ranks=None, devices=None, *, transport=None,
                 imbalance: float = 0.1):
        from .decomposition import _devices, _from_root, _global_info, _transport

        why = check_wcsph(scene)
        if why:
            raise InvalidSceneError(f"scene.model = 'wcsph' cannot run decomposed across ranks: {why}")
        self.scene = scene
        self.transport = tr = _transport(transport, ranks)
        self.devices = _devices(scene, devices, tr)
        self.imbalance = float(imbalance)
        # the single-domain model on the host, on rank 0 only: the constants and the start of every
        # rank, and the frames' state for the outputs (the other ranks hold only their particles)
        self.ref = _from_root(tr, lambda: ModelWCSPH(scene, particles))
        ref = self.ref
        mine = (ref.c0, ref.v_ref, ref.H, ref.R, sorted(ref.particles.fields), _global_info(particles)) \
            if ref is not None else None
        self.consts = tr.allgather([mine for _ in tr.local_ranks()])[0]
        # the global set on rank 0 (the outputs); elsewhere what a rank needs of it: n, dim, spacing, ...
        self.glob = g = particles if ref is not None else self.consts[5]
        # how far a particle may move before the split is made again; shifting adds up to 0.2 dx a step
        shift = (scene.physics or {}).get("shift", 0) > 0
        self.delta = (0.5 + (0.2 if shift else 0.0)) * g.spacing
        self.width = self.consts[3] + 2.0 * self.delta
        per = list(g.domain.periodic) if g.domain.periodic else [False] * g.dim
        ext = np.asarray(g.domain.extent3()[: g.dim], dtype=np.float64)
        per = np.asarray(per[: g.dim], dtype=bool)
        # the longest non-periodic axis; with every axis periodic the longest (the slabs wrap)
        self.axis = int(np.argmax(np.where(per, -1.0, ext))) if not per.all() else int(np.argmax(ext))
        self._period3 = g.domain.period3()
        self.period = float(self._period3[self.axis])  # 0: the cut axis is not periodic
        self.fields = self.consts[4]
        self.cuts, self.splits, self.recuts, self._step = None, 0, 0, None
        self.migrated, self.halo_bytes = 0, 0
        # rank 0 sends each rank its rows (with the particles' tags, masses and phases: they travel
        # with the rows at every split, so no rank keeps them for the whole set)
        start = (np.arange(g.n), {**self._ref_state(), **{k: g.get(k) for k in self._point_keys}}) if ref is not None \
            else None
        self._split({q: start if q == 0 else None for q in tr.local_ranks()}, None)
        self.rank_devices = tr.allgather([str(d) for d in self.devices.values()])

    # ------------------------------------------------------------------ the split
    def _ref_state(self) -> dict:
        """x (N, 3) and every field of the host model, in the original order."""
        p = self.ref.particles
        return {"x": p.to_original(p.x), **{k: p.to_original(p.fields[k]) for k in self.fields}}

    def _owned_state(self, q, point: bool = False) -> tuple:
        """Rank q's owned rows: global indices and {x, every field} (with ``point``, also the
        tags, masses and phases)."""
        m, n = self.models[q], self.n_owned[q]
        p = m.particles  # internal order = this rank's order (its lists do not reorder)
        st = {"x": p.x.numpy()[:n], **{k: p.fields[k].numpy()[:n] for k in self.fields}}
        if point:
            st.update({k: v[:n] for k, v in self._point[q].items()})
        return self.gidx[q][:n], st

    def _gathered(self, parts) -> dict:
        out = {}
        for idx, st in parts:
            for k, v in st.items():
                if k not in out:
                    out[k] = np.empty((self.glob.n, *v.shape[1:]), dtype=v.dtype)
                out[k][idx] = v
        return out

    def _near(self, c, d) -> np.ndarray:
        """Which coordinates ``c`` along the cut axis lie within ``width`` of rank d's slab (its
        images one period either side on a periodic cut axis)."""
        lo, hi = self._lo[d], self._hi[d]
        near = (c >= lo - self.width) & (c <= hi + self.width)
        if self.period:
            for k in (-1.0, 1.0):
                ck = c + k * self.period
                near |= (ck >= lo - self.width) & (ck <= hi + self.width)
        return near

    def _split(self, sources: dict, clock) -> None:
        """Owners, held sets, halo plans and the ranks' models from the rows of ``sources`` {local
        rank: (global indices, {x, every field, tags, mass, phase}) or None}: the owned rows of
        every rank (a re-split) or the whole set on rank 0 (the start). Each source sends each rank
        the rows it will hold (one ``alltoall``; the receiver finds each row's owner from its
        coordinate as the source did); the cuts are the only global
        reduction (fluid counts, and at a re-cut the fluid coordinates gathered to rank 0), so a
        rank's memory stays in proportion to its share."""
        from .decomposition import quantile_cuts

        tr, g = self.transport, self.glob
        src = {q: s for q, s in sources.items() if s is not None}
        cs = {q: np.asarray(st["x"][:, self.axis], dtype=np.float64) for q, (_, st) in src.items()}
        fluid = {q: self._fluid(st["tags"]) for q, (_, st) in src.items()}
        if self.cuts is not None:
            counts = tr.allreduce([sum((np.bincount(np.searchsorted(self.cuts, cs[q][fluid[q]], side="right"),
                                                    minlength=tr.size) for q in src), np.zeros(tr.size, np.int64))],
                                  "sum")
            if counts.max() > (1 + self.imbalance) * counts.mean():
                self.cuts = None
                self.recuts += 1
        if self.cuts is None:  # equal fluid counts
            self.cuts = quantile_cuts(tr, [cs[q][fluid[q]] if q in src else np.empty(0) for q in tr.local_ranks()])
        lo, hi = np.r_[-np.inf, self.cuts], np.r_[self.cuts, np.inf]
        if self.period:  # periodic cut axis: the end slabs end at the domain, and meet through the seam
            lo[0], hi[-1] = g.domain.lo3()[self.axis], g.domain.lo3()[self.axis] + self.period
        self._lo, self._hi = lo, hi
        owner = {q: np.searchsorted(self.cuts, cs[q], side="right") for q in src}
        if self.splits:  # particles that changed rank (a source's rows were its own)
            self.migrated += int(tr.allreduce([sum(int((owner[q] != q).sum()) for q in src)], "sum"))
        send = []
        for q in tr.local_ranks():  # to each rank the rows it will hold
            row = []
            for d in range(tr.size):
                if q not in src:
                    row.append(None)
                    continue
                gi, st = src[q]
                sel = np.flatnonzero((owner[q] == d) | self._near(cs[q], d))
                row.append((gi[sel], {k: v[sel] for k, v in st.items()}))
            send.append(row)
        del src, cs, fluid, owner, sources
        self.halo_bytes += sum(r.bytes_sent for r in getattr(self, "_plans", ()))  # the old plans' count
        got = dict(zip(tr.local_ranks(), tr.alltoall(send)))
        del send
        self.gidx, self.n_owned, self.models, self._x0, self._dmax, self._point = {}, {}, {}, {}, {}, {}
        self._plans = []
        no_fluid = []
        for q in tr.local_ranks():
            parts = [p for p in got.pop(q) if p is not None]  # (got no longer holds the messages)
            gi = np.concatenate([p[0] for p in parts])
            rows = {k: np.concatenate([p[1][k] for p in parts]) for k in parts[0][1]}
            del parts  # the received messages go before the models are built
            # each row's owner from its coordinate, as its source computed it
            owner = np.searchsorted(self.cuts, np.asarray(rows["x"][:, self.axis], dtype=np.float64), side="right")
            own = owner == q
            # owned first, then the halo, each in global order
            order = np.r_[np.flatnonzero(own)[np.argsort(gi[own], kind="stable")],
                          np.flatnonzero(~own)[np.argsort(gi[~own], kind="stable")]]
            got[q] = (gi[order], int(own.sum()), owner[order], {k: v[order] for k, v in rows.items()})
            del rows, gi, own, order, owner
            if not self._fluid(got[q][3]["tags"][: got[q][1]]).any():
                no_fluid.append(q)
        no_fluid = [q for q in tr.allgather(no_fluid) for q in q]
        if no_fluid:
            from .decomposition import _all_ranks

            raise _all_ranks(InvalidSceneError(f"rank {no_fluid[0]} of {tr.size} would own no fluid particle: use "
                                               "fewer ranks"))
        by_width = {}  # row width -> each local rank's plan
        for q in tr.local_ranks():
            idx, n_own, holder_owner, rows = got.pop(q)
            self.gidx[q], self.n_owned[q] = idx, n_own
            self._point[q] = {k: rows.pop(k) for k in self._point_keys}
            c_own = np.asarray(rows["x"][:n_own, self.axis], dtype=np.float64)  # as the sources saw it
            m = self._make(q, rows, self._point[q], clock)
            del rows
            self.models[q] = m
            self._x0[q] = wp.clone(m.particles.x[:n_own])
            self._dmax[q] = wp.zeros(1, dtype=m.particles.dtype, device=m.particles.device)
            plans = self._plan(q, c_own, holder_owner[n_own:], m)
            for w, r in plans.items():
                by_width.setdefault(w, []).append(r)
            m.halo = lambda names, q=q, plans=plans: self._exchange(q, plans, names)
        for w in sorted(by_width):
            tr.plan(by_width[w])
            self._plans += by_width[w]
        self.splits += 1

    def _plan(self, q, c_own, halo_owner, m) -> dict:
        """Rank q's send rows {holder: rows} and receive rows {owner: rows} for each row width:
        1 (scalars), 3 (vec3 rows seen as flat scalars) and, with several phases, the number of
        phases (the walls' per-phase pressure, ``n_phases`` scalars a particle). Both sides list
        the rows in global order: q sends rank d its owned rows near d's slab (``c_own``: their
        coordinates along the cut axis, as every source saw them), and receives from rank d its
        halo rows that d owns (``halo_owner``: the owner of each halo row)."""
        dev = m.particles.device
        n_own = len(c_own)
        send, recv = {}, {}
        for d in range(self.transport.size):
            if d == q:
                continue
            rows = np.flatnonzero(self._near(c_own, d))  # owned rows are in global order
            if len(rows):
                send[d] = rows
            rows = n_own + np.flatnonzero(halo_owner == d)  # so are the halo rows
            if len(rows):
                recv[d] = rows

        def plan(width):  # the rows of an array of `width` scalars a particle, seen as flat scalars
            def arr(v):
                return wp.array((width * v[:, None] + np.arange(width)).ravel().astype(np.int32), dtype=int, device=dev)

            return _RankPlan(q, dev, m.particles, {k: arr(v) for k, v in send.items()},
                             {k: arr(v) for k, v in recv.items()})

        widths = {1, 3} | ({len(m.rho0s)} if m.multiphase else set())
        return {w: plan(w) for w in sorted(widths)}

    def _make(self, q, state, point, clock) -> ModelWCSPH:
        """Rank q's model on its rows: their state (x, every field), ``point`` (tags, mass,
        phase) and the clock."""
        g = self.glob
        c0, v_ref, H = self.consts[:3]
        sc = copy.copy(self.scene)
        sc.physics = dict(self.scene.physics or {}, c0=c0)  # the whole fluid's c0, not this part's
        sc.neighbors = copy.copy(self.scene.neighbors)
        sc.neighbors.reorder = False  # fixed rows for the halo plans
        sc.output = copy.copy(self.scene.output)
        ps = ParticleSet.from_numpy(state["x"][:, : g.dim], tags=point["tags"], tag_names=g.tag_names,
                                    phase=point["phase"], volume=g.spacing**g.dim, mass=point["mass"],
                                    spacing=g.spacing, domain=g.domain, device=self.devices[q], dtype=g.dtype)
        m = ModelWCSPH(sc, ps)
        assert np.array_equal(ps.perm, np.arange(ps.n))
        m.v_ref, m.H = v_ref, H  # the whole fluid's reference speed (dt limit and watch)
        ps.x.assign(state["x"])
        for k in self.fields:
            ps.fields[k].assign(state[k])
        m._pressures_stale = m.verlet  # (the carried pressures are the last Verlet step's start's)
        if clock is not None:
            m.t0, m.n_steps, m.steps, m.dt_used, m.rebuilds = clock
            m._clock.assign(np.array([m.steps], dtype=np.int32))
        if self._step is not None:
            m.set_step(*self._step)
        return m

    def _exchange(self, q, plans, names) -> None:
        """Halo rows of the fields ``names`` of rank q's model from their owners (inside the step);
        ``_p_wall`` is the multiphase walls' per-phase pressure (n_phases scalars a particle)."""
        m = self.models[q]
        p = m.particles
        for name in names:
            a = {"x": p.x, "_p_wall": m._ph.p_wall if m.multiphase else None}.get(name, None)
            a = p.fields[name] if a is None else a
            flat = a.size * wp.types.type_size_in_bytes(a.dtype) // wp.types.type_size_in_bytes(p.dtype)
            if a.dtype == p.dtype and flat == p.n:
                self.transport.exchange(plans[1], a)
            else:  # rows of several scalars as a flat scalar view of the same memory
                self.transport.exchange(plans[flat // p.n], wp.array(ptr=a.ptr, dtype=p.dtype, shape=(flat,),
                                                                     device=a.device))

    def _resplit(self) -> None:
        tr = self.transport
        m0 = self.models[tr.local_ranks()[0]]
        clock = tr.allgather([(m0.t0, m0.n_steps, m0.steps, m0.dt_used, 0)])[0]
        del m0  # the old models go once the new ones are built, not later
        # each rank's owned rows travel only to the ranks that will hold them (no global array)
        self._split({q: self._owned_state(q, point=True) for q in tr.local_ranks()}, clock)

    # ------------------------------------------------------------------ driving
    @property
    def t(self) -> float:
        return self.models[self.transport.local_ranks()[0]].t

    @property
    def state_fields(self) -> tuple:
        return ModelWCSPH.state_fields

    @property
    def output_fields(self) -> tuple:
        return ModelWCSPH.output_fields

    static_outputs = ModelWCSPH.static_outputs

    def step(self, dt: float) -> None:
        tr = self.transport
        tr.run_all(lambda q: self.models[q].step(dt), tr.local_ranks())
        moved = []
        for q in tr.local_ranks():  # max |x - x0| of the owned rows on the device (minimum image): one value read
            m, n, out = self.models[q], self.n_owned[q], self._dmax[q]
            out.zero_()
            launch_tiled(KNB.displacement_max, -(-n // KNB.DISP_BLOCK), [m.particles.x[:n], self._x0[q], m._period, out],
                         m.particles.device)
            moved.append(float(np.sqrt(out.numpy()[0])))
        # past delta / (2 sqrt 3) (where a component max once tested): some |dx| may pass delta within the
        # next step; split again
        if tr.allreduce(moved, "max") > 0.5 * self.delta / np.sqrt(3.0):
            self._resplit()

    def dt_limit(self):
        lims = self.transport.allgather([m.dt_limit() for m in self.models.values()])
        return min(lims, key=lambda v: v[0])

    def set_step(self, dt, limit, what) -> None:
        self._step = (dt, limit, what)
        for m in self.models.values():
            m.set_step(dt, limit, what)
        if self.ref is not None:
            self.ref.set_step(dt, limit, what)

    def check(self) -> None:
        from .decomposition import _collective_check

        _collective_check(self.transport, list(self.models.items()), lambda m: m.check())

    def migrate(self) -> None:
        """At frames: the owned rows to rank 0, into the host model and the global set's positions."""
        tr = self.transport
        for q in tr.local_ranks():  # the Verlet scheme's pressures and wall state are its step's start's
            if self.models[q]._pressures_stale:
                self.models[q]._pressures()
        parts = tr.gather([self._owned_state(q) for q in tr.local_ranks()])
        m0 = self.models[tr.local_ranks()[0]]
        if parts is None:
            return
        state = self._gathered(parts)
        ref, p = self.ref, self.ref.particles
        p.x.assign(state["x"][p.perm])
        for k in self.fields:
            p.fields[k].assign(state[k][p.perm])
        ref.t0, ref.n_steps, ref.steps, ref.dt_used = m0.t0, m0.n_steps, m0.steps, m0.dt_used

    def output(self, names):
        return self.ref.output(names) if self.transport.is_root else None

    # ------------------------------------------------------------------ restart
    def restart_state(self) -> tuple[dict, dict]:
        """Rank 0, after :meth:`migrate`: the state in :meth:`ModelWCSPH.restart_state`'s layout,
        so one process (:meth:`ModelWCSPH.load_restart`) or any rank count continues from it: the
        order and lists are those a one-process build gives at the gathered positions (made on a
        copy of the set: the host model's own set and lists stay as they are)."""
        ref, m0 = self.ref, self.models[self.transport.local_ranks()[0]]
        p, nb = ref.particles, self.scene.neighbors
        cp = ParticleSet.from_numpy(p.positions(), tags=p.get("tags"), tag_names=p.tag_names, phase=p.get("phase"),
                                    volume=p.get("volume"), mass=p.get("mass"), spacing=p.spacing, domain=p.domain,
                                    device=p.device, dtype=p.dtype)
        nl = NeighborList(cp, ref.R, skin=nb.skin * p.spacing, reorder=nb.reorder, grid=nb.grid,
                          cell_split=nb.cell_split)
        nl.build()
        order = cp.perm  # the copy's internal order: internal row -> original index
        arrays = {"perm": cp.perm_wp.numpy(), "x": p.to_original(p.x)[order], **nl.restart_rows(),
                  "first": ref._first.numpy(), "clock": np.array([m0.steps], dtype=np.int32)}
        arrays.update({k: p.to_original(p.fields[k])[order] for k in ref._state_names()})
        attrs = {"t0": m0.t0, "n_steps": m0.n_steps, "steps": m0.steps, "dt_used": m0.dt_used,
                 "neighbor_builds": ref.neighbors.n_builds, "rebuilds": m0.rebuilds}
        return arrays, attrs

    def load_restart(self, arrays: dict | None, attrs: dict) -> None:
        """Continue from :meth:`ModelWCSPH.restart_state` (of a one-process run, or of
        :meth:`restart_state`): ``arrays`` on rank 0 only (None on the others), ``attrs`` on every
        rank. Rank 0 puts the saved positions, velocities, densities and accelerations (the first
        half kick's) in the original order and sends each rank the rows it holds, through a new
        split at the saved positions (slabs cut there, as at the start); the clock is the saved one. The fields a step computes before it reads
        them (pressure, the walls' state, the density gradient, the shift) start at zero."""
        tr = self.transport
        src = None
        if arrays is not None:
            perm = np.asarray(arrays["perm"], dtype=np.int64)  # (checked by DecomposedSimulation.restart)

            def orig(a):  # internal (saved) order -> original order
                a = np.asarray(a)
                out = np.empty_like(a)
                out[perm] = a
                return out

            p = self.ref.particles
            state = {"x": orig(arrays["x"])}
            for k in self.fields:
                state[k] = orig(arrays[k]) if k in self.ref._state_names() else np.zeros_like(p.fields[k].numpy())
            src = (np.arange(self.glob.n), {**state, **{k: self.glob.get(k) for k in self._point_keys}})
        clock = (float(attrs["t0"]), int(attrs["n_steps"]), int(attrs["steps"]),
                 None if attrs["dt_used"] is None else float(attrs["dt_used"]), int(attrs["rebuilds"]))
        self.cuts = None  # slabs of the saved positions (another rank count may read them)
        first = tr.local_ranks()[0]
        migrated = self.migrated  # rank 0 was the only source: no particle changed rank
        self._split({q: src if q == first else None for q in tr.local_ranks()}, clock)
        self.migrated = migrated

    def diagnostics(self):
        return self.ref.diagnostics() if self.transport.is_root else None

    def summary(self):
        owned = self.transport.allgather([int(self.n_owned[q]) for q in self.transport.local_ranks()])
        sent = self.transport.allreduce([self.halo_bytes + sum(r.bytes_sent for r in self._plans)], "sum")
        if not self.transport.is_root:
            return None
        tr = self.transport
        return {**self.ref.summary(), "ranks": tr.size, "transport": tr.kind, "processes": tr.processes,
                "splits": self.splits, "recuts": self.recuts, "migrated": self.migrated,
                "halo_bytes_per_step": sent / max(1, self.ref.steps), "owned": owned, "rank_devices": self.rank_devices}

    def close(self) -> None:
        self.transport.close()


class _RankPlan:
    """What a transport's ``plan``/``exchange`` need of one rank."""

    def __init__(self, q, device, particles, send, recv):
        self.q, self.device, self.particles = q, device, particles
        self.send_plan, self.recv_plan = send, recv
