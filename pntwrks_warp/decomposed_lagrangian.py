"""The moving-particle incompressible model ``lagrangian_ns`` split into slabs over ranks (threads
of one process or MPI processes, :mod:`pntwrks_warp.transport`), on the split machinery of
:class:`~pntwrks_warp.decomposed_wcsph.DecomposedWCSPH` (slabs of equal moving-particle counts,
one ``alltoall`` of rows at every split, re-cut beyond the imbalance, outputs gathered to rank 0).

Each rank owns the particles (moving and wall points) of its slab when the split is made and
holds every particle within ``W = R + 2 delta`` of it (R the support radius, delta one particle
spacing). A particle moves up to ``dt |U|`` in the predictor and about as much in the corrector,
so the split is made again *before* a step in which some particle (any rank: a max reduced over
the ranks) would be more than delta from where the split saw it: ``|x^n - x_split| + dt max|U^n|
> delta`` (the predicted positions are where every neighbour pass of the step reads positions:
stencils, pressure matrix, the shift's grad C). So every owned particle has the single-domain
neighbours at every stencil update.

Every rank steps its own :class:`~pntwrks_warp.models.lagrangian_ns.ModelLagrangianNS` on what it
holds, with the single-domain run's constants (the velocity scale, the walls of the whole box for
the shift's wall images and the wall stop, the dt limit: all from a one-process model built on
rank 0). Inside the step the halo rows are refreshed from their owners where a neighbour pass
reads them: the predicted positions before the stencils and the pressure matrix are rebuilt;
the new state (velocity, pressure) after the explicit update and after every Jacobi sweep of the
boundary rows (owned rows only, as :class:`~pntwrks_warp.decomposition.DecomposedModel`), before
the divergence and the gradients read it; phi after the distributed pressure solve (the
inherited :meth:`~pntwrks_warp.models.navier_stokes.ModelNavierStokes._solve_split`: BiCGSTAB
over the owned rows, halo refresh before every product, dot products and the bordered
pure-Neumann row reduced; its Jacobi preconditioner follows the matrix, rebuilt every step); and
after the corrector and the shift (whose grad C and Taylor corrections are right on owned rows
only) the velocity and pressure again, before the Adams-Bashforth right-hand side is stored. The
halo's corrected positions are wrong too, but nothing reads them before the next predictor, whose
positions are refreshed (measured, Taylor-Green on 3 ranks: without both position refreshes 7e-2
relative in the velocity after 20 steps, without the velocity/pressure one after the corrector
3.5e-5, without the refresh after each boundary sweep 4.6e-6 on a free-slip floor; 3.5e-11 and
8e-10 with them). A stencil of an owned particle that cannot be solved stops every rank, as one
process stops. The initial projection and the time step are the one-process model's on rank 0
(the ranks start from its state; its spectral estimate over the whole set); the pressure solves
are then distributed, so a run equals the one process to the solver tolerance (physics.tol), not
to round-off (tests/test_decomposed_lagrangian.py: Taylor-Green 1.3e-9 relative in the pressure at
tol 1e-10 and 2.7e-11 at 1e-12, a walled box 1.2e-7; float32, 4 ranks, tol 1e-6: 2.7e-4 in the
velocity, where the one process itself moves 3.7e-4 from tol 1e-6 to 1e-7).

A split carries each particle's state, Adams-Bashforth history and phi (the warm start), and the
clock, the solve counters and the kinetic-energy watch (the transported scalars are fields of the
state). Outputs: at frames the owned rows (state,
previous state, history, phi, velocity gradients) are gathered to rank 0 into the one-process
model there, which writes and reports in the one-process layout (divergence and vorticity from
the gathered gradients, the solver's iterations and residuals from the ranks' global solves).
Restart state is written in the one-process layout; :meth:`DecomposedLagrangianNS.load_restart`
continues a one-process or decomposed file on any rank count.

Costs beyond the one process's: a host read of the owned speeds and one reduction before each
step (the split test), the Jacobi diagonal read back after each matrix assembly, one reduction
after each stencil update (owned failures), the halo exchanges above, and a re-split (models
rebuilt) every few steps as the particles move a spacing. Not run on CUDA yet.

Free-surface tanks (``physics.fluid_lo``/``fluid_hi``): after each classification of the
pressure rows (the kernel ``free_surface``: div r over the neighbours) the halo's kinds and
pressures come from their owners and the dry walls' Shepard pressure is taken again on the
refreshed values; the kinds travel with the rows at a split. (In the runs tried the truncated
halo rim never flipped a kind an owned row reads: without these refreshes the results were the
same; they are there because a marginal div r near a cut would flip.) With the Jacobi
preconditioner (the default) BiCGSTAB breaks down on the tank's pressure system at step 1, on one
process as on the ranks, and both go on with GMRES; the distributed GMRES stops on the true
residual (:mod:`pntwrks_warp.distributed`; it used to stop on the Jacobi-scaled one, 5e2 x |b|
from the solution, and tanks were refused with Jacobi). Measured, the dam break on 2 ranks against
one process: at 2 x its spacing, 20 steps, tol 1e-10: velocity 4.0e-9, pressure 4.4e-8 relative
(tol 1e-12: 4.0e-11, 1.7e-10; 787 GMRES iterations on the ranks, 1000 by Warp's count); at its own
spacing, 5 steps, tol 1e-8: 9.6e-6 / 8.8e-5 (tol 1e-10: 1.7e-7 / 7.4e-7), 327 iterations for the 6
solves. Without a preconditioner (``'none'``) GMRES is slow: at the dam break's own spacing (tol
1e-8) 500 iterations a solve on one process, none converged in 5000 at tol 1e-11, dt 3e-4; the dam
break there on 2 ranks, 5 steps, tol 1e-8: velocity 1.5e-3, pressure 2.2e-3 relative to one
process (the solve's floor ``tol V / (h dt) sqrt(N)`` is large against |b| in a tank). Tests: a
shallow tank unpreconditioned, the dam break with Jacobi.

Several phases (``physics.densities``): the phase ids travel with the rows at every split (the
per-particle densities and viscosities follow from them). The interface geometry
(:class:`~pntwrks_warp.interface.InterfaceGeometry`: colour, one Shepard smoothing, GFDM gradient,
normals, band, curvature) chains neighbour passes, each reading the last one's result at the
neighbours; its ``halo`` hook refreshes the halo rows after the smoothing, the gradient (the
normals are pointwise from it) and the curvature (which the balanced surface tension's pair
jumps and the pairwise correction read at the neighbours), three messages per geometry, once a
step. (A halo wide enough for the chain instead, R + 2 delta + 3 R, would hold about three times
the rows, and every other pass of the step, the stencils, the matrix and each solve's products,
would pay for them; a refresh after each pass keeps the one-phase halo.) Its gradient stencils
may fail on the rim halo rows; a failed gradient or curvature of an owned row (summed over the
ranks) stops every rank (one host read of the two status arrays and one reduction a geometry,
where one process reads its flags once). The decisions a one-process run takes from the whole set are the whole
set's: the phase ids present (the interface's phase, whether the interface-preserving shift
exists, the reference density of the body force's hydrostatic, the surface-tension check), the
dt with its capillary limit (rank 0's model), and the benchmark diagnostics (centroid, rise
velocity, area, circularity or sphericity) from the gathered set. Measured
(tests/test_decomposed_multiphase_lagrangian.py, tol 1e-10, 3 ranks): the rising bubble 8.5e-11
relative in the velocity and 1.8e-10 in the pressure after 20 steps, the static droplet 4.5e-11 and
3.2e-10, the 3D rising bubble, Rayleigh-Taylor (He et al. 1999) and case 2 likewise (Rayleigh-Taylor
2.4e-8 in the velocity, 4.9e-11 at tol 1e-12); without the interface's refreshes the droplet is off
by 8e-2 in the velocity, the bubble by 8e-3 (without the curvature's alone 4e-6). The
geometry's ``smooth_curvature`` passes (not used by the model) are refused with a halo.

Transported scalars (``physics.energy``, ``physics.species``): they are fields of the state, so
they travel with the rows at every split (with their Adams-Bashforth history) and their halo
rows are refreshed with the velocity wherever a neighbour pass reads them: after the explicit
update and each boundary sweep (diffusion, Neumann rows on T) and after the shift, whose Taylor
correction ``c += d . grad c`` is right on owned rows only (the gradient itself reads values
refreshed after the update; the projection does not touch them). The buoyancy's free-fall
velocity scale (``sqrt(|g beta| dT L)`` of the global temperature range) is rank 0's one-process
model's, given to every rank as ``physics.velocity_scale``. The heat diagnostics (Nusselt numbers,
midline maxima) come from the ranks, not from the gathered model, whose stencils are those of the
start (measured: its Nusselt numbers 15 % and 3 % off after 20 steps): at each frame every rank
refreshes its halo's positions (left wrong by the corrector) and gives its owned share
(:meth:`~pntwrks_warp.models.navier_stokes.ModelNavierStokes.owned_diagnostics`: the wall sums on
its stencils of x*, the midline samples whose nearest point it owns; its ``[[boundary]]`` indices
in the scene name the hot and cold walls), reduced over the ranks. Measured
(tests/test_decomposed_lagrangian.py, tol 1e-10): two species and a buoyant T on the Taylor-Green
flow, 3 ranks, 20 steps, 60 particles changing rank: T 9.0e-11, the species 8.4e-11 and 1.1e-10
relative, velocity 2.9e-10; without the scalars' refresh after the shift T 2.1e-5, the species
1.1e-5 and 5.9e-5 (passive species alone: 2.1e-11 and 2.9e-11, 6.0e-6 and 3.4e-5 without the
refresh). The heated cavity (de Vahl Davis, Ra 1e3, h = 1/16) on 2
ranks: velocity 7.6e-9, T 9.9e-11, Nusselt 4.1e-11, midline maxima 1.3e-9 (tol 1e-12: 4.8e-11,
4.0e-13, 1.2e-12); its early flow is slow, no particle changed rank there. Not tried: scalars
with a free surface or several phases (the same refreshes apply).

Refused (:func:`check_lagrangian`): what ``navier_stokes`` refuses (the AMG preconditioner), and the
implicit viscous step on moving particles (``physics.viscosity`` other than 'explicit': not verified decomposed).
"""

from __future__ import annotations

import copy
from types import SimpleNamespace

import numpy as np
import warp as wp

from .decomposed_wcsph import DecomposedWCSPH, _RankPlan
from .errors import InvalidSceneError, StabilityError
from .kernels import fields as KF
from .kernels import navier_stokes as KN
from .kernels import neighbors as KNB
from .models.lagrangian_ns import SIDES, ModelLagrangianNS
from .models.navier_stokes import _DIRICHLET
from .particles import ParticleSet
from .runtime import launch, launch_tiled

__all__ = ["DecomposedLagrangianNS", "check_lagrangian"]

_CLOCK = ("steps", "dt_used", "solves", "solve_iterations", "solve_seconds", "solver", "solver_switched", "_ke_check")


def check_lagrangian(scene) -> str | None:
    """Why this lagrangian_ns scene cannot run decomposed (None: it can)."""
    from .decomposition import _check_navier_stokes

    phys = scene.physics or {}
    why = _check_navier_stokes(scene)
    if why:
        return why
    if phys.get("viscosity", "explicit") != "explicit":
        return (f"physics.viscosity = {phys.get('viscosity')!r}: the implicit viscous step on moving particles (its "
                "matrix assembled on every step's stencils, halo rows included) is not verified decomposed; use "
                "physics.viscosity = 'explicit'")
    return None


class _RankLNS(ModelLagrangianNS):
    """One rank's model (the driver sets ``halo``, ``_carry``, ``_sides`` and ``_n_own``)."""

    rank_part = True  # start_split starts it
    stencils_may_fail = True  # the rim halo rows' stencils are truncated; owned failures are checked
    halo = None  # halo(arrays): their halo rows from the owners (collective over the ranks)
    _carry = None  # (rows, clock) the model starts from (start_split calls _start)
    _sides = ()  # the planar walls of the whole box
    _phases = ()  # the phase ids of the whole set (a slab may hold one of them)
    _n_own = 0

    def _phases_present(self) -> np.ndarray:
        """The whole set's phase ids: whether the interface shift exists, the reference density
        and the surface-tension check are the one process's decisions, not this slab's."""
        return np.asarray(self._phases, dtype=np.int64)

    def _interface_geometry(self):
        """The one process's geometry (the highest phase id of the whole set), its GFDM gradient
        stencils allowed to fail (the rim halo rows'; owned failures are checked in
        :meth:`_interface`), the halo refreshed after each of its neighbour passes."""
        from .interface import InterfaceGeometry
        from .operators.gfdm import OperatorGFDM

        op = OperatorGFDM(self.neighbors, ("gradient",), order=1, build=False)
        op.allow_failed = True
        op.build()
        g = InterfaceGeometry(self.neighbors, op, present=self._phases)
        g.halo = lambda arrays: self.halo(arrays)  # (set by the driver after the model is built)
        return g

    def _interface(self, ifc=None) -> None:
        """The interface geometry on the current positions with a halo refresh after each neighbour
        pass (:meth:`InterfaceGeometry._compute`); a gradient or curvature stencil of an owned row
        that cannot be solved stops every rank, as one process stops (the rim halo rows' may fail)."""
        ifc = ifc or self._iface
        for op in (ifc.operator, ifc._smoother):
            if op is not None:
                op.update()
        ifc.flags.zero_()
        ifc._compute()
        n = self._n_own
        st = ifc.operator.status
        bad = int(ifc.status.numpy()[:n].sum()) + (int(st.numpy()[:n].sum()) if st is not None else 0)
        bad = self._reduce(bad, "sum")
        if bad:
            from .decomposition import _all_ranks

            raise _all_ranks(StabilityError(
                f"lagrangian_ns: at step {self.steps + 1} (t = {self.t:.6g} s) the interface geometry of {bad} "
                "particles could not be solved: the interface particles scattered; lower time.dt"))

    def _check_boundaries(self):
        super()._check_boundaries()
        if self.free_surface:  # (a tank's walls come from the scene)
            return
        # the walls of the whole set (a slab may hold none of a side's points); as the one process
        p, v3 = self.particles, self.particles.x.dtype
        self._walls = self._planar_walls(self._sides, p.domain.hi) if self._sides else (v3(), v3(), v3(), v3())
        self._images = 3 ** p.dim if self._sides and self._rho is None else 1  # (several phases: none, as one process)

    def _classify(self, y) -> None:
        """The base classification, then the halo's kinds and pressures from their owners and
        the dry walls' pressure again (it reads the moving neighbours' kinds and pressures, right
        on the halo only once refreshed; it depends on nothing it wrote), the halo refreshed once
        more. The constructor's classification (no halo yet) is replaced by the carried kinds."""
        super()._classify(y)
        if self.halo is None:
            return
        p, nl = self.particles, self.neighbors
        pr = self.views(y)["pressure"]
        kind = wp.array(self._kind.numpy().astype(np.float64), dtype=p.dtype, device=p.device)
        self.halo([kind, pr])
        self._kind.assign(np.rint(kind.numpy()).astype(np.int32))
        launch(KN.dry_wall_pressure, self.n, [nl.offsets, nl.indices, p.x, p.x.dtype(*p.domain.period3()),
                                              self._moving, self._kind, p.dim, self._scalar(nl.radius), pr], p.device)
        self.halo([pr])
        self._kind_np = self._kind.numpy().copy()
        self.surface_points = int((self._kind_np[: self._n_own] == _DIRICHLET).sum())

    def _start(self):
        """The carried state instead of the initial projection (rank 0's one-process model made it)."""
        rows, clock = self._carry
        self._carry = None
        n, nf, integ = self.n, len(self.fields), self.integrator
        ia = dict(clock["integ"])
        y = rows["y"].T.reshape(-1)
        arrays = {"y": y, "y_other": y}
        nh = int(ia["nhist"])
        if nh:
            arrays["history"] = rows["hist"][:, :nh, :].transpose(1, 2, 0).reshape(nh, nf * n)
        integ.set_state(arrays, ia)
        self._y_prev = wp.clone(integ.y)
        phi = np.zeros(self._phi.shape[0])
        phi[:n] = rows["phi"]
        if self.bordered:
            phi[n] = clock["lam"]
        self._phi.assign(phi)
        for k in _CLOCK:
            setattr(self, k, clock[k])
        self._frame = []
        self._ke0 = clock["ke0"]  # the run's initial kinetic energy (check(); start_split sets the present one)
        self.initial = {"kinetic_energy": self._ke0}

    def _assemble_pressure(self):
        """The base assembly, keeping the distributed system's phi/b (bordered size) and
        Jacobi preconditioner in step with the new matrix."""
        S = self._split_sys
        if S is None:
            return super()._assemble_pressure()
        keep = (self._phi, self._b, self.bordered)
        super()._assemble_pressure()
        self._phi, self._b, self.bordered = keep
        S["minv"][: self.n] = self._owned_jacobi(self._A, S["own"], self.params.preconditioner == "diag")

    def _before_step(self, dt: float) -> None:
        """The predictor, the halo's predicted positions from their owners, then lists, stencils
        and matrix there."""
        self._dt_shift = dt
        self._move(dt, 0.0, self._y_prev, False)
        self.halo([self.particles.x])
        self._moved()

    def _moved(self) -> None:
        super()._moved()
        if self.isolated_points:  # a free surface: failed stencils are splashes (Dirichlet rows), as one process
            return
        st = self.op.status
        bad = self._reduce(int(st.numpy()[: self._n_own].sum()) if st is not None else 0, "sum")
        if bad:  # an owned stencil failed somewhere: every rank stops, as one process
            from .decomposition import _all_ranks

            raise _all_ranks(StabilityError(
                f"lagrangian_ns: at step {self.steps + 1} (t = {self.t:.6g} s) the stencils of {bad} moving particles "
                f"degenerated (the particles clustered); raise physics.shift (now {self.params.shift:g}) or "
                "neighbors.support, or lower time.dt"))

    def _after_projection(self, dt: float, y) -> None:
        """The corrector and shift, then the halo's velocity and pressure from their owners (the
        shift's grad C and Taylor corrections are right on owned rows only). The halo's positions
        are wrong there too, but no pass reads them before the next predictor's refresh."""
        super()._after_projection(dt, y)
        self.halo(list(self.views(y).values()))


def _owned_groups(m, n_own: int) -> list:
    """The boundary conditions of model ``m`` (its merged rows per field) restricted to its owned
    rows (the first ``n_own``), with index arrays into the merged values for the time updates."""
    out, dev = [], m.particles.device
    for g in m.bcs._merged:
        idx = np.flatnonzero(g["rows"].numpy() < n_own).astype(np.int32)
        if not idx.size:
            continue
        iw = wp.array(idx, dtype=wp.int32, device=dev)
        out.append({"field": g["field"], "neumann": g["neumann"], "n": int(idx.size), "idx": iw, "src": g,
                    "rows": wp.array(g["rows"].numpy()[idx], dtype=int, device=dev),
                    **{k: wp.array(g[k].numpy()[idx], dtype=g[k].dtype, device=dev) for k in ("a", "b", "g", "new")}})
    return out


def _apply_owned(m, groups, t, views, sweeps: int, refresh) -> None:
    """:meth:`BoundarySet.apply` on the owned rows: the values at ``t``, then ``sweeps`` Jacobi
    sweeps (Dirichlet-only fields once), the halo refreshed (``refresh()``) after each."""
    bcs, p, op = m.bcs, m.particles, m.op
    for g in bcs.groups:
        if g["dx"] is not None:
            g["dx"](t, g["g"])
        elif g["expr"].uses_time:
            g["g"].assign(g["eval"](t))
    for og in groups:
        wp.copy(og["g"], og["src"]["g"][og["idx"]])
    for sweep in range(sweeps):
        for og in groups:
            if sweep and not og["neumann"]:
                continue
            launch(KF.robin_values, og["n"], [og["rows"], og["a"], og["b"], og["g"], *op.rows(), *bcs._gcols(), p.dim,
                                              p.normals if p.normals is not None else p.x, views[og["field"]],
                                              og["new"]], p.device)
        for og in groups:
            if sweep and not og["neumann"]:
                continue
            launch(KF.scatter_rows, og["n"], [og["rows"], og["new"], views[og["field"]]], p.device)
        refresh()


class DecomposedLagrangianNS(DecomposedWCSPH):
    """``lagrangian_ns`` over ranks (module docstring); interface as
    :class:`~pntwrks_warp.decomposed_wcsph.DecomposedWCSPH`.

    Args:
        scene, particles: the scene and its global particle set (host).
        ranks, devices, transport: as for :class:`~pntwrks_warp.decomposition.DecomposedModel`.
        imbalance: re-cut the slabs at a new split when the largest holds more than
            ``1 + imbalance`` times the mean count of moving particles.
        delta: how far [spacings] a particle may move from where a split saw it (the halo is
            ``R + 2 delta`` wide).
    """

    static_outputs = ModelLagrangianNS.static_outputs

    def __init__(self, scene, particles: ParticleSet | None, ranks=None, devices=None, *, transport=None,
                 imbalance: float = 0.1, delta: float = 1.0):
        from .decomposition import _devices, _from_root, _global_info, _transport

        why = check_lagrangian(scene)
        if why:
            raise InvalidSceneError(f"scene.model = 'lagrangian_ns' cannot run decomposed across ranks: {why}")
        self.scene = scene
        self.transport = tr = _transport(transport, ranks)
        self.devices = _devices(scene, devices, tr)
        self.imbalance = float(imbalance)
        # the one-process model on rank 0: the initial projection, the constants (velocity scale, dt
        # limit, walls) and the frames' state for the outputs
        self.ref = ref = _from_root(tr, lambda: ModelLagrangianNS(scene, particles))
        mine = None
        if ref is not None:
            p = ref.particles
            tags, per = p.get("tags"), p.domain.periodic
            sides = [s for a in range(p.dim) for s in SIDES[2 * a: 2 * a + 2]
                     if not per[a] and s in p.tag_names and np.any(tags == p.tag_names[s])]
            keys = ("tags", "volume", *(("normals",) if p.normals is not None else ()),
                    *(("phase",) if ref._rho is not None else ()))
            mine = dict(vscale=ref._vscale, R=ref.neighbors.radius, sides=sides, keys=keys,
                        info=_global_info(particles), fields=ref.fields, phases=ref._phases_present().tolist())
        self.consts = c = tr.allgather([mine for _ in tr.local_ranks()])[0]
        self.glob = g = particles if ref is not None else c["info"]
        self._point_keys = c["keys"]
        self.delta = float(delta) * g.spacing
        self.width = c["R"] + 2.0 * self.delta
        per = np.asarray((list(g.domain.periodic) if g.domain.periodic else [False] * g.dim)[: g.dim], dtype=bool)
        ext = np.asarray(g.domain.extent3()[: g.dim], dtype=np.float64)
        # the longest non-periodic axis; with every axis periodic the longest (the slabs wrap)
        self.axis = int(np.argmax(np.where(per, -1.0, ext))) if not per.all() else int(np.argmax(ext))
        self._period3 = g.domain.period3()
        self.period = float(self._period3[self.axis])
        self.cuts, self.splits, self.recuts, self._step = None, 0, 0, None
        self.migrated, self.halo_bytes = 0, 0
        self._counts = (0, 0)  # neighbour builds (largest of the ranks), stencils rebuilt (sum): at frames
        start = None
        if ref is not None:
            start = (np.arange(g.n), {**self._ref_state(), **{k: g.get(k) for k in self._point_keys}})
        self._split({q: start if q == 0 else None for q in tr.local_ranks()},
                    self._clock_of(ref) if ref is not None else None)
        self.rank_devices = tr.allgather([str(d) for d in self.devices.values()])

    # ------------------------------------------------------------------ rows and clock
    def _fluid(self, tags) -> np.ndarray:
        """The moving particles (tag ``interior``) count for the slabs' shares."""
        return tags == self.glob.tag_names.get("interior", 0)

    @staticmethod
    def _rows_of(m, n=None) -> dict:
        """x, the state (n, fields), the AB history (n, order, fields; newest first, zeros past
        the stored ones) and phi of the first ``n`` rows of a model (internal order)."""
        n = m.n if n is None else n
        nf, integ = len(m.fields), m.integrator
        y = integ.y.numpy().reshape(nf, m.n)[:, :n].T
        hist = np.zeros((n, integ.order, nf), dtype=y.dtype)
        for k, h in enumerate(integ._history()):
            hist[:, k, :] = h.numpy().reshape(nf, m.n)[:, :n].T
        return {"x": m.particles.x.numpy()[:n], "y": y, "hist": hist, "phi": m._phi.numpy()[:n],
                "kind": m._kind.numpy()[:n]}

    @staticmethod
    def _clock_of(m) -> dict:
        """What a split carries besides the rows: the integrator's clock, lambda of the bordered
        system, the initial kinetic energy, the step and solve counters."""
        lam = float(m._phi.numpy()[m.n]) if m._phi.shape[0] > m.n else 0.0
        return {"integ": m.integrator.get_state()[1], "lam": lam, "ke0": m.initial["kinetic_energy"],
                **{k: getattr(m, k) for k in _CLOCK}}

    def _ref_state(self) -> dict:
        p = self.ref.particles
        return {k: p.to_original(v) for k, v in self._rows_of(self.ref).items()}

    def _owned_state(self, q, point: bool = False) -> tuple:
        m, n = self.models[q], self.n_owned[q]
        st = self._rows_of(m, n)
        if point:
            st.update({k: v[:n] for k, v in self._point[q].items()})
        return self.gidx[q][:n], st

    # ------------------------------------------------------------------ the split
    def _split(self, sources: dict, clock) -> None:
        """The split of :class:`DecomposedWCSPH` (rows, plans, models), then every rank's model
        started at once on its thread (the distributed solve's set-up is collective)."""
        tr = self.transport
        clock = tr.allgather([clock] + [None] * (len(tr.local_ranks()) - 1))[0]  # rank 0's, on every rank
        super()._split(sources, clock)
        tr.run_all(self._start_rank, tr.local_ranks())

    def _resplit(self) -> None:
        tr = self.transport
        clock = self._clock_of(self.models[tr.local_ranks()[0]])  # the same on every rank
        self._split({q: self._owned_state(q, point=True) for q in tr.local_ranks()}, clock)

    def _make(self, q, state, point, clock):
        """Rank q's model on its rows (state: x, y, hist, phi; point: tags, volume, normals); it
        starts from them in :meth:`_start_rank`."""
        from .decomposition import _tag_codes

        g, c = self.glob, self.consts
        sc = copy.deepcopy(self.scene)
        sc.physics = dict(self.scene.physics or {})
        if c["vscale"] > 0:  # the whole flow's (0: a flow at rest, no physics.velocity_scale; no shift, as one process)
            sc.physics["velocity_scale"] = c["vscale"]
        sc.neighbors.reorder = False  # fixed rows for the halo plans
        sc.neighbors.min_neighbors = 0  # the rim halo rows have short lists (owned stencils are checked)
        here = set(np.unique(point["tags"]).tolist())  # conditions with points here (BoundarySet refuses the others)
        codes = [_tag_codes(bc.tags, g.tag_names) for bc in self.scene.boundary]
        kept = [i for i, k in enumerate(codes) if k is None or k & here]
        sc.boundary = [self.scene.boundary[i] for i in kept]
        ps = ParticleSet.from_numpy(state["x"][:, : g.dim], normals=point.get("normals"), tags=point["tags"],
                                    phase=point.get("phase"),
                                    tag_names=g.tag_names, volume=point["volume"], spacing=g.spacing, domain=g.domain,
                                    device=self.devices[q], dtype=g.dtype)
        m = type("RankLagrangianNS", (_RankLNS,), {"_sides": tuple(c["sides"]), "_phases": tuple(c["phases"])})(sc, ps)
        assert np.array_equal(ps.perm, np.arange(ps.n))
        ps.x.assign(state["x"])
        m._kind.assign(state["kind"])  # the pressure rows' kinds (a free surface's classification) as carried
        m._kind_np = state["kind"].astype(np.int32)
        m._carry = (state, clock)
        m._kept = kept  # the scene's index of each of its conditions (the Nusselt walls of start_split)
        if self._step is not None:
            m.set_step(*self._step)
        return m

    def _plan(self, q, c_own, halo_owner, m) -> dict:
        """Rank q's plans, as :meth:`DecomposedWCSPH._plan`: width 1 (a field of the state), 3
        (positions) and a float64 one (the pressure solve's vectors)."""
        dev = m.particles.device
        n_own = len(c_own)
        m._n_own = n_own
        send, recv = {}, {}
        for d in range(self.transport.size):
            if d == q:
                continue
            rows = np.flatnonzero(self._near(c_own, d))  # owned rows are in global order, so are the halo rows
            if len(rows):
                send[d] = rows
            rows = n_own + np.flatnonzero(halo_owner == d)
            if len(rows):
                recv[d] = rows

        def plan(width, dtype):
            def arr(v):
                return wp.array((width * v[:, None] + np.arange(width)).ravel().astype(np.int32), dtype=int, device=dev)

            return _RankPlan(q, dev, SimpleNamespace(dtype=dtype), {k: arr(v) for k, v in send.items()},
                             {k: arr(v) for k, v in recv.items()})

        return {1: plan(1, m.particles.dtype), 3: plan(3, m.particles.dtype), 64: plan(1, wp.float64)}

    def _exchange(self, q, plans, arrays) -> None:
        """Halo rows of ``arrays`` (rank q's: fields of its state, its positions, float64 vectors
        of the pressure solve) from their owners."""
        p = self.models[q].particles
        for a in arrays:
            if a.dtype == p.dtype:
                self.transport.exchange(plans[1], a)
            elif a.dtype == wp.float64:
                self.transport.exchange(plans[64], a)
            else:  # vec3 rows as a flat scalar view of the same memory
                self.transport.exchange(plans[3], wp.array(ptr=a.ptr, dtype=p.dtype, shape=(3 * p.n,), device=a.device))

    def _start_rank(self, q) -> None:
        """On rank q's thread: the integrator's hooks (halo rows not integrated, copied from their
        owners with the conditions on owned rows), the split (halo rows, reductions) and the
        start from the carried rows (:meth:`ModelNavierStokes.start_split`)."""
        tr, m = self.transport, self.models[q]
        n_own, n, dev = m._n_own, m.n, m.particles.device
        halo_rows = np.concatenate([f * n + np.arange(n_own, n) for f in range(len(m.fields))]).astype(np.int32)
        halo_wp = wp.array(halo_rows, dtype=wp.int32, device=dev)
        groups = _owned_groups(m, n_own)
        # the sweeps of BoundarySet.apply, the same count on every rank (each sweep refreshes the halo)
        sweeps = m.bcs.sweeps if tr.rank_allreduce(q, any(g["neumann"] for g in m.bcs._merged), "or") else 1
        has_bc = tr.rank_allreduce(q, bool(m.bcs.groups), "or")

        def rhs(t, y, out):
            m._rhs(t, y, out)
            if halo_rows.size:
                launch(KF.zero_rows, halo_rows.size, [halo_wp, out], dev)

        def constrain(t, y):
            views = m.views(y)
            m.halo(list(views.values()))
            if has_bc:
                _apply_owned(m, groups, t, views, sweeps, lambda: m.halo(list(views.values())))

        m.integrator.rhs, m.integrator.constrain = rhs, constrain
        m.split_here(np.arange(n_own, n), lambda v, op: tr.rank_allreduce(q, v, op),
                     lambda: m.halo(list(m.views(m.integrator.y).values())))
        m.start_split(lambda x: m.halo([x]), q == 0, conditions=m._kept)
        m.initial["kinetic_energy"] = m._ke0

    # ------------------------------------------------------------------ driving
    @property
    def state_fields(self) -> tuple:
        return self.consts["fields"]

    @property
    def output_fields(self) -> tuple:
        m = self.models[self.transport.local_ranks()[0]]
        return m.output_fields

    def step(self, dt: float) -> None:
        """A new split first where some particle could end this step's predictor more than delta
        from where the last split saw it (``|x - x_split| + dt max |U|``, reduced over the ranks),
        then the step on every rank; refused where ``dt max |U|`` alone passes delta."""
        tr = self.transport
        reach = []
        for q in tr.local_ranks():  # max |x - x0| of the owned rows on the device (minimum image)
            m, n, out = self.models[q], self.n_owned[q], self._dmax[q]
            out.zero_()
            launch_tiled(KNB.displacement_max, -(-n // KNB.DISP_BLOCK),
                         [m.particles.x[:n], self._x0[q], m._period, out], m.particles.device)
            reach.append((float(np.sqrt(out.numpy()[0])), dt * float(m.speed()[:n].max(initial=0.0))))
        moved, step = (tr.allreduce([r[k] for r in reach], "max") for k in (0, 1))  # (scalars: MPI's max)
        if step > self.delta:  # even from a fresh split a particle could leave the halo's reach in this step
            from .decomposition import _all_ranks

            raise _all_ranks(StabilityError(
                f"lagrangian_ns decomposed: dt max|U| = {step:.4g} m exceeds the split margin delta = "
                f"{self.delta:.4g} m (one spacing): a particle could move beyond the halo within a step; lower "
                "time.dt"))
        if moved + step > self.delta:
            self._resplit()
        tr.run_all(lambda q: self.models[q].step(dt), tr.local_ranks())

    def dt_limit(self):
        """The one-process model's (rank 0): its spectral estimate over the whole set."""
        from .decomposition import _from_root

        return _from_root(self.transport, lambda: self.ref.dt_limit(), share=True)

    def migrate(self) -> None:
        """At frames: the owned rows (state, previous state, history, phi, velocity gradients) to
        rank 0, into its one-process model (which writes and reports), with the clock and the
        solves since the last frame."""
        tr = self.transport
        self._heat = self._owned_heat()
        local = []
        for q in tr.local_ranks():
            m, n = self.models[q], self.n_owned[q]
            st = self._rows_of(m, n)
            st["yp"] = m._y_prev.numpy().reshape(len(m.fields), m.n)[:, :n].T
            st["grad"] = np.stack([gr[:n] for gr in m._velocity_gradients()], axis=1)  # (n, vel, dim)
            local.append((self.gidx[q][:n], st, self._clock_of(m), list(m._frame),
                          (m.neighbors.n_builds, m.stencils_rebuilt, m.rebuilds)))
            m._frame = []
        parts = tr.gather(local)
        if parts is None:
            return
        state = self._gathered([(idx, st) for idx, st, *_ in parts])
        clock, frames = parts[0][2], parts[0][3]
        ref, p = self.ref, self.ref.particles
        perm, nf, n = p.perm, len(ref.fields), p.n
        ia = clock["integ"]
        arrays = {"y": state["y"][perm].T.reshape(-1), "y_other": state["yp"][perm].T.reshape(-1)}
        nh = int(ia["nhist"])
        if nh:
            arrays["history"] = state["hist"][perm][:, :nh, :].transpose(1, 2, 0).reshape(nh, nf * n)
        ref.integrator.set_state(arrays, ia)
        ref._y_prev = ref.integrator._ys[1 - ref.integrator._cur]
        p.x.assign(state["x"][perm])
        ref._kind.assign(state["kind"][perm])  # (a free surface's classification)
        ref._kind_np = state["kind"][perm].astype(np.int32)
        phi = np.zeros(ref._phi.shape[0])
        phi[:n] = state["phi"][perm]
        if phi.size > n:
            phi[n] = clock["lam"]
        ref._phi.assign(phi)
        for k in _CLOCK:
            setattr(ref, k, clock[k])
        ref._frame = frames
        grad = state["grad"][perm]
        ref._velocity_gradients = lambda: [grad[:, a, :] for a in range(grad.shape[1])]  # the ranks' stencils
        self._counts = (max(c[4][0] for c in parts), sum(c[4][1] for c in parts))
        ref.rebuilds = max(c[4][2] for c in parts)
        ref.stencils_rebuilt = self._counts[1]

    def _owned_heat(self) -> dict:
        """The heat diagnostics (Nusselt numbers, midline maxima) from the ranks' owned shares
        (:meth:`ModelNavierStokes.owned_diagnostics`, reduced over the ranks): their stencils are
        the one process's (of x*), the gathered model's are not rebuilt. The halo's positions are
        refreshed first (the corrector left them wrong; the midline samples read them; the next
        predictor computes the same values again). Empty without two wall temperatures."""
        tr = self.transport
        if self.models[tr.local_ranks()[0]]._nu_walls is None:  # (the same on every rank)
            return {}

        def share(q):
            m = self.models[q]
            m.halo([m.particles.x])
            m._midlines = None  # they follow the points
            return m.owned_diagnostics()

        parts = tr.run_all(share, tr.local_ranks())
        d = {k: tr.allreduce([p[k][0] for p in parts], op) for k, (_, op) in parts[0].items()}
        d = {k: float(v) if np.ndim(v) == 0 else np.asarray(v) for k, v in d.items()}
        return self.models[tr.local_ranks()[0]].finish_owned_diagnostics(d)

    def diagnostics(self):
        if not self.transport.is_root:
            return None
        d = self._without_heat(self.ref.diagnostics)
        if self.splits and "neighbor_builds" in d and self.ref.steps:
            d["neighbor_builds"] = self._counts[0]  # the largest of the ranks
        return d

    def _without_heat(self, fn):
        """``fn()`` with the gathered model's own heat diagnostics off (its stencils are stale)
        and the ranks' (:meth:`_owned_heat`, at the last frame) put into the result's diagnostics."""
        ref = self.ref
        if ref is None:
            return fn()
        nu_walls, ref._nu_walls = ref._nu_walls, None
        try:
            out = fn()
        finally:
            ref._nu_walls = nu_walls
        if out is not None:
            (out["final"] if "final" in out else out).update(getattr(self, "_heat", {}))
        return out

    def summary(self):
        out = self._without_heat(super().summary)
        if out is not None and self.ref.steps:
            out["neighbor_builds"] = self._counts[0]
        return out

    # ------------------------------------------------------------------ restart
    def restart_state(self) -> tuple[dict, dict]:
        """Rank 0, after :meth:`migrate`: :meth:`ModelLagrangianNS.restart_state` of the gathered
        one-process model (its neighbour lists built at the gathered positions), so one process or
        any rank count continues from it."""
        self.ref.neighbors.build()
        return self.ref.restart_state()

    def load_restart(self, arrays: dict | None, attrs: dict) -> None:
        """Continue from :meth:`ModelLagrangianNS.restart_state` (a one-process run's or
        :meth:`restart_state`'s): ``arrays`` on rank 0 only, ``attrs`` on every rank. Rank 0's
        one-process model loads it (positions, lists, stencils, the free surface's classification,
        state, history, phi, counters) and a new split at the saved positions sends each rank its
        rows, with the saved clock."""
        tr = self.transport
        src = clock = None
        if arrays is not None:
            self.ref.load_restart(arrays, attrs)
            g = self.glob
            src = (np.arange(g.n), {**self._ref_state(), **{k: g.get(k) for k in self._point_keys}})
            clock = self._clock_of(self.ref)
        self.cuts = None  # slabs of the saved positions (another rank count may read them)
        first = tr.local_ranks()[0]
        migrated = self.migrated
        self._split({q: src if q == first else None for q in tr.local_ranks()}, clock)
        self.migrated = migrated
