"""The total-Lagrangian SPH solid ``solid`` split into slabs over ranks (threads of one process
or MPI processes, :mod:`pntwrks_warp.transport`).

The solid's neighbour lists, corrected kernel gradients L_i and volumes are made once in the
reference configuration X and never change (:mod:`pntwrks_warp.models.solid`), so the split is
made once, on X, and kept for the whole run: no particle changes owner. Rank 0 builds the
scene's reference lattice and cuts it into slabs of equal counts along its longest axis
(:func:`~pntwrks_warp.decomposition.decompose`, as for the field models); each rank gets its
owned rows and a halo of every particle within 2 R of an owned one (R the support radius),
with the exchange plan (the owner of each halo row; for each other rank, which owned rows it
holds). Each rank steps its own :class:`~pntwrks_warp.models.solid.ModelSolid` on its owned +
halo rows (owned first; lists without reordering).

What the force on an owned particle i reads at its neighbours j (within R): x_j, v_j (the
artificial viscosity), and F_j, P_j, L_j (the stress term and the hourglass penalty's pair mean
F), where F_j and L_j are sums over j's own neighbours, within 2 R of i. With the halo 2 R wide
every such j (the first ring) has all its neighbours on the rank, so its L_j (made once) and its
F_j, P_j (made each step from the positions) are the single domain's; the outer ring's rows have
truncated lists and are never read by an owned row. So a step is the one-process step with one
halo refresh: after the first half kick and the drift (both on owned rows only) the halo rows'
positions are copied from their owners (and their velocities, with ``physics.viscosity`` > 0),
then F, P on every row, the forces and the closing half kick on the owned rows. The clamp, the
dead load and its ramp, gravity and damping act per owned particle as on one process; the
correction's singularity check and ``neighbors.min_neighbors`` look at owned rows (an error
of one rank is raised on every rank). The sums run in another neighbour order, so the
agreement with the single domain is to round-off (tests/test_decomposed_solid.py).

The watch (NaN, J <= 0) is every rank's, read at frames and raised on every rank
(:func:`~pntwrks_warp.decomposition._collective_check`); the energy diagnostics (kinetic,
strain, hourglass, load potential) are sums of every rank's owned rows, the maxima and min J
reductions; the dt limit cfl h / c is a constant of the scene, the same on every rank. At
frames the owned rows' positions are gathered to rank 0 into the global set (the written points
are the deformed ones, as on one process) and the outputs (displacement, velocity, stress, von
Mises, J, ...) in the one-process (original) order.

Restart: at frames rank 0 also keeps the gathered velocities and accelerations and writes the
restart state in the one-process layout (the particle order that a one-process build of the
reference lists gives, computed once), so one process or any rank count continues from it;
:meth:`DecomposedSolid.load_restart` sends each rank the saved rows it holds (owned and halo),
with the saved clock: the continuation is the uninterrupted run's to round-off. As on one
process the solid restarts only from frames that keep the restart state.

Not decomposed: the CUDA-graph replay (:class:`~pntwrks_warp.models.solid.SolidGraph`;
``time.graph = 'on'`` is refused, ``'auto'`` steps directly: each step holds a halo exchange).
Initial velocity expressions with ``rand()`` draw per rank (as for the field models).
"""

from __future__ import annotations

import copy
from types import SimpleNamespace

import numpy as np
import warp as wp

from .errors import InvalidInputError, InvalidSceneError, PntwrksError, TooFewNeighborsError
from .kernels import fields as KF
from .kernels import neighbors as KN
from .models.solid import ModelSolid
from .neighbors import NeighborList
from .particles import ParticleSet

__all__ = ["DecomposedSolid", "check_solid"]

HALO_SUPPORTS = 2  # the force reads F_j, L_j of neighbours j, sums over j's neighbours: two supports of halo


def check_solid(scene) -> str | None:
    """Why this solid scene cannot run decomposed (None: it can)."""
    if getattr(scene.time, "graph", "auto") == "on":
        return ("time.graph = 'on': the solid's CUDA-graph replay (SolidGraph) is one-process only (a decomposed "
                "step holds a halo exchange); time.graph = 'auto' or 'off' runs decomposed, stepping directly")
    return None


class DecomposedSolid:
    """``solid`` over ranks (see the module docstring); interface as
    :class:`~pntwrks_warp.decomposition.DecomposedModel`.

    Args:
        scene, particles: the scene and its global reference set (read on rank 0 only; the other
            MPI processes may pass None).
        ranks, devices, transport: as for :class:`~pntwrks_warp.decomposition.DecomposedModel`.
        imbalance: unused (the split never changes).
    """

    name = "solid"
    fixed_points = False
    uses_safety = True
    output_fields = ModelSolid.output_fields
    state_fields = ModelSolid.state_fields
    static_outputs = ModelSolid.static_outputs
    units = ModelSolid.units

    def __init__(self, scene, particles: ParticleSet | None, ranks=None, devices=None, *, transport=None,
                 imbalance: float = 0.1):
        from .decomposition import _all_ranks, _devices, _from_root, _global_info, _rank_rows, _transport, decompose

        why = check_solid(scene)
        if why:
            raise InvalidSceneError(f"scene.model = 'solid' cannot run decomposed across ranks: {why}")
        self.scene = scene
        self.transport = tr = _transport(transport, ranks)
        self.devices = _devices(scene, devices, tr)

        def split():  # the root cuts the reference set once; each rank gets its rows and plan
            radius = HALO_SUPPORTS * scene.neighbors.support * particles.spacing
            dec = decompose(particles.positions(), particles.domain, tr.size, radius)
            info = SimpleNamespace(glob=_global_info(particles), axis=dec.axis, owned=[len(o) for o in dec.owned],
                                   halo=[len(h) for h in dec.halo])
            return [(info, _rank_rows(particles, dec, q)) for q in range(tr.size)]

        mine = tr.scatter(_from_root(tr, split))
        self.split_info = info = mine[0][0]
        self.glob = particles if tr.is_root else info.glob
        self._X = particles.positions().copy() if tr.is_root else None  # the reference set (glob.x moves)
        self.models, self.gidx, self.plans, self._flat = {}, {}, {}, {}
        failed = []
        for q, (_, rows) in zip(tr.local_ranks(), mine):
            try:
                self._make(q, rows)
                failed.append(None)
            except PntwrksError as e:  # raised below on every rank, so none waits in a collective
                failed.append((q, type(e), str(e)))
        del mine
        bad = [b for b in tr.allgather(failed) if b is not None]
        if bad:
            q, cls, msg = bad[0]
            try:
                err = cls(f"rank {q} of {tr.size}: {msg}")
            except Exception:  # noqa: BLE001 - an error type that needs more arguments
                err = InvalidInputError(f"rank {q} of {tr.size}: {msg}")
            raise _all_ranks(err)
        tr.plan([self.plans[q] for q in tr.local_ranks()])
        for q, m in self.models.items():
            m._halo = lambda names, q=q: self._exchange(q, names)
            for mod in (KF, KN):  # the rank threads' first launches would race on loading a module
                wp.load_module(mod, device=m.particles.device)
        if scene.output.fields is None:
            scene.output.fields = list(self._m0.scene.output.fields)
        self.rank_devices = tr.allgather([str(d) for d in self.devices.values()])
        self.n_clamped = int(tr.allreduce([m.n_clamped for m in self.models.values()], "sum"))
        self._perm1 = None  # the one-process particle order (restart files), made once when needed
        self._saved = None
        self.initial = self.diagnostics()

    def _make(self, q: int, rows: dict) -> None:
        """Rank q's model on its owned + halo rows (:func:`~pntwrks_warp.decomposition._rank_rows`)
        and its exchange plan of vec3 rows (3 scalars a particle)."""
        from .decomposed_wcsph import _RankPlan

        g, dev = self.split_info.glob, self.devices[q]
        sc = copy.deepcopy(self.scene)
        sc.neighbors.reorder = False  # owned rows first, fixed: the halo plans' rows
        k = sc.neighbors.min_neighbors
        sc.neighbors.min_neighbors = 0  # the outer halo rows have truncated lists: owned rows checked below
        n_own = int(rows["n_own"])
        ps = ParticleSet.from_numpy(rows["x"], tags=rows["tags"], tag_names=g.tag_names, phase=rows["phase"],
                                    volume=rows["volume"], mass=rows["mass"], spacing=g.spacing, domain=g.domain,
                                    device=dev, dtype=g.dtype)
        m = ModelSolid(sc, ps, owned=n_own)
        gidx = rows["gidx"]
        if k > 0:
            cnt = m.neighbors.counts_within().numpy()[:n_own]
            low = np.flatnonzero(cnt < k)
            if low.size:
                raise TooFewNeighborsError(
                    f"{low.size} particles have fewer than neighbors.min_neighbors = {k} neighbours within the "
                    f"support (fewest: {int(cnt.min())}); original indices: "
                    f"{', '.join(map(str, np.sort(gidx[low])[:20]))}", particles=np.sort(gidx[low]), required=k)

        def vec_rows(v):  # rows of vec3 arrays as flat scalars
            return wp.array((3 * np.asarray(v)[:, None] + np.arange(3)).ravel().astype(np.int32), dtype=int,
                            device=dev)

        own = rows["halo_owner"]
        send = {int(d): vec_rows(pos) for d, pos in rows["send"].items()}  # owned rows = positions in the owned list
        recv = {int(s): vec_rows(n_own + np.flatnonzero(own == s)) for s in np.unique(own)}
        self.plans[q] = _RankPlan(q, dev, ps, send, recv)
        p = m.particles
        self._flat[q] = {name: wp.array(ptr=a.ptr, dtype=p.dtype, shape=(3 * p.n,), device=dev)
                         for name, a in (("x", p.x), ("velocity", p.fields["velocity"]))}
        self.models[q], self.gidx[q] = m, gidx

    def _exchange(self, q: int, names) -> None:
        """Halo rows of the vec3 fields ``names`` ('x', 'velocity') of rank q from their owners."""
        for name in names:
            self.transport.exchange(self.plans[q], self._flat[q][name])

    @property
    def _m0(self) -> ModelSolid:
        return self.models[self.transport.local_ranks()[0]]

    # ------------------------------------------------------------------ driving
    @property
    def t(self) -> float:
        return self._m0.t

    @property
    def n(self) -> int:
        return self.glob.n

    def step(self, dt: float) -> None:
        tr = self.transport
        tr.run_all(lambda q: self.models[q].step(dt), tr.local_ranks())

    def dt_limit(self) -> tuple[float, str]:
        return self._m0.dt_limit()  # cfl h / c: a constant of the scene, the same on every rank

    def set_step(self, dt, limit, what) -> None:
        for m in self.models.values():
            m.set_step(dt, limit, what)

    def check(self) -> None:
        """Every rank's watch; a failure of any rank is raised on every rank."""
        from .decomposition import _collective_check

        _collective_check(self.transport, list(self.models.items()), lambda m: m.check())

    def _gather(self, per: dict) -> dict | None:
        """``{name: (N, ...)}`` in the original order on rank 0 from each local rank's
        ``{name: owned rows}``; None elsewhere."""
        from .decomposition import _assemble

        parts = self.transport.gather([(self.gidx[q][: self.models[q].n_own], v) for q, v in per.items()])
        if parts is None:
            return None
        return {k: _assemble(self.glob.n, [(idx, o[k]) for idx, o in parts]) for k in parts[0][1]}

    def migrate(self) -> None:
        """At frames: the owned rows' positions to rank 0, into the global set (the written points
        are the deformed ones); with restart data, their velocities and accelerations too."""
        o = self.scene.output
        keep = o.restart_data and o.hdf5
        per = {}
        for q, m in self.models.items():
            n, p = m.n_own, m.particles
            per[q] = {"x": p.x.numpy()[:n]}
            if keep:
                per[q].update({k: m._f(k).numpy()[:n] for k in ModelSolid._STATE})
        first = np.min(self.transport.allgather([m._first.numpy() for m in self.models.values()]), axis=0)
        got = self._gather(per)
        if got is None:
            return
        g = self.glob
        g.x.assign(got["x"][g.perm])
        m0 = self._m0
        if keep:
            self._saved = (got, first, {"t0": m0.t0, "n_steps": m0.n_steps, "steps": m0.steps,
                                        "dt_used": m0.dt_used}, m0._clock.numpy().copy())

    def output(self, names) -> dict | None:
        """``{name: (N, ...) array}`` in the original order on rank 0 (one gather); None elsewhere."""
        names = list(names)
        per = {q: {k: np.asarray(v)[: m.n_own] for k, v in m.output(names).items()} for q, m in self.models.items()}
        return self._gather(per)

    def diagnostics(self) -> dict:
        """The single-domain diagnostics from every rank's owned-row sums, maxima and minimum (one
        allgather; on every rank)."""
        tr = self.transport
        parts = tr.allgather([m.partial_diagnostics() for m in self.models.values()])
        ops = {"sum": sum, "max": max, "min": min}
        red = {k: (float(ops[op](p[k][0] for p in parts)), op) for k, (_, op) in parts[0].items()}
        return self._m0.diagnostics(red)

    def summary(self) -> dict:
        d = self.diagnostics()
        m0, tr, info = self._m0, self.transport, self.split_info
        lim = m0.dt_limit()
        sent = tr.allreduce([self.plans[q].bytes_sent for q in tr.local_ranks()], "sum")
        return {"final": d, "initial": self.initial, "particles": self.glob.n, "clamped_particles": self.n_clamped,
                "wave_speed": m0.c, "h": m0.h, "lame_lambda": m0.lam, "lame_mu": m0.mu,
                "energy_change": d["energy"] - self.initial["energy"], "stable_dt": lim[0], "stability": lim[1],
                "ranks": tr.size, "transport": tr.kind, "processes": tr.processes, "owned": list(info.owned),
                "halo": list(info.halo), "cut_axis": "xyz"[info.axis], "rank_devices": self.rank_devices,
                "halo_bytes_per_step": sent / max(1, m0.steps)}

    # ------------------------------------------------------------------ restart
    def _one_process_order(self) -> np.ndarray:
        """Internal row -> original index of a one-process run of this scene (its reference lists
        reorder the set; built once on a copy of the reference set, on rank 0)."""
        if self._perm1 is None:
            g, nb = self.glob, self.scene.neighbors
            cp = ParticleSet.from_numpy(self._X, tags=g.get("tags"), tag_names=g.tag_names, phase=g.get("phase"),
                                        volume=g.get("volume"), mass=g.get("mass"), spacing=g.spacing,
                                        domain=g.domain, device=g.device, dtype=g.dtype)
            NeighborList(cp, self._m0.R, skin=0.0, reorder=nb.reorder, grid=nb.grid, cell_split=nb.cell_split)
            self._perm1 = cp.perm_wp.numpy()
        return self._perm1

    def restart_state(self) -> tuple[dict, dict]:
        """Rank 0, after :meth:`migrate`: :meth:`ModelSolid.restart_state`'s layout (the
        one-process order), so one process or any rank count continues from it."""
        got, first, attrs, clock = self._saved
        perm = self._one_process_order()
        g = self.glob
        order = perm.astype(np.int64)
        arrays = {"perm": perm, "x": g.to_original(g.x)[order], "first": first.astype(np.int32), "clock": clock}
        arrays.update({k: got[k][order] for k in ModelSolid._STATE})
        return arrays, dict(attrs)

    def load_restart(self, arrays: dict | None, attrs: dict) -> None:
        """Continue from :meth:`ModelSolid.restart_state` (of a one-process run, or of
        :meth:`restart_state`): ``arrays`` on rank 0 only (None elsewhere), ``attrs`` on every
        rank. Rank 0 puts the saved positions, velocities and accelerations in the original order
        and sends each rank the rows it holds (owned and halo), with the watch and the clock."""
        tr = self.transport
        send = [None] * tr.size
        if arrays is not None:
            perm = np.asarray(arrays["perm"], dtype=np.int64)  # (checked by DecomposedSimulation.restart)
            state = {}
            for k in ("x", *ModelSolid._STATE):
                v = np.asarray(arrays[k])
                state[k] = np.empty_like(v)
                state[k][perm] = v
            held = tr.gather([self.gidx[q] for q in tr.local_ranks()])  # every rank's rows, on the root
            send = [{**{k: v[gi] for k, v in state.items()}, "first": np.asarray(arrays["first"]),
                     "clock": np.asarray(arrays["clock"])} for gi in held]
        else:
            tr.gather([self.gidx[q] for q in tr.local_ranks()])
        first = tr.local_ranks()[0]
        got = tr.alltoall([send if q == first else [None] * tr.size for q in tr.local_ranks()])
        for q, parts in zip(tr.local_ranks(), got):
            self.models[q].set_state(parts[0], attrs)

    def close(self) -> None:
        self.transport.close()
