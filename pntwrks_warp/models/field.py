"""Field models on fixed points: the base class every PDE of the catalogue builds on.

A model names its state fields (``fields``), the operator kinds its right-hand side uses
(``needs``) and its physics parameters (``Params``, a dataclass filled from the scene's
``[physics]`` table), and implements :meth:`FieldModel.rhs` (time derivatives of the fields,
launched as kernels, no host synchronisation) and :meth:`FieldModel.rates` (what limits the
explicit step). The base class provides the rest:

- neighbour lists and one operator (``[operator]`` picks the method), weights built once;
- the state: all fields packed in one array, integrated by :class:`IntegratorAB` (Euler, AB2-4);
- boundary conditions (``[[boundary]]``) imposed after every step and start-up stage;
- the stable time step from the operator's measured spectral radius (power iteration on the
  Laplacian stencils) and the model's rates, a user's dt beyond it refused with the numbers;
- diagnostics (mass = sum V u, min/max, max |du| of the last step, energy where defined) and a
  device-side watch that records the first step at which a value became NaN, infinite or beyond
  the blow-up limit, read (one host sync) when a frame is written.
"""

from __future__ import annotations

import dataclasses
import math
import typing

import numpy as np
import warp as wp

from ..boundary import BoundaryCondition, BoundarySet
from ..config import from_dict
from ..errors import InvalidInputError, InvalidSceneError, NonFiniteError, StabilityError
from ..expressions import DeviceExpression, Expression
from ..integrators import IntegratorAB
from ..kernels import fields as KF
from ..kernels import stencil as KS
from ..kernels import watch as KW
from ..neighbors import NeighborList
from ..operators import OperatorGFDM, OperatorMLS, OperatorRBF, OperatorSPH
from ..runtime import launch, scalar
from ..scan import FixedReduce
from ..stability import REAL_AXIS_INTERVAL

__all__ = ["FieldModel", "ModelGraph", "make_operator", "spectral_radius"]

_NO_BAD_STEP = 2**31 - 1
GROWTH_STEPS = 2  # steps in a row whose change reverses and grows (kernels.watch) that stop a run


def make_operator(spec, neighbors, needs, keep_float64: bool = False, allow_failed: bool = False,
                  may_fail: bool = False):
    """The scene's ``[operator]`` method built on ``neighbors`` for the kinds ``needs``, its
    weights made once in the scene's layout (and kept in float64 CSR too with ``keep_float64``,
    for a model that assembles a matrix from them). ``allow_failed`` (GFDM only): stencils that
    cannot be solved get zero weights and are flagged in ``op.status`` instead of raising.
    ``may_fail``: the same for GFDM and MLS/WLS/LS where they can (a decomposed rank's model: its
    rim halo rows have truncated stencils; the caller checks the rows it uses)."""
    m = spec.method
    needs = tuple(needs)
    if m == "gfdm":
        op = OperatorGFDM(neighbors, needs, order=spec.order, weight=spec.weight or "quartic", build=False)
    elif m in ("mls", "wls", "ls"):
        op = OperatorMLS(neighbors, needs, method=m, order=spec.order, weight=spec.weight or "mls_gaussian",
                         build=False)
    elif m == "rbf":
        op = OperatorRBF(neighbors, needs, rbf=spec.rbf, epsilon=spec.epsilon, degree=spec.degree, build=False)
    elif m == "sph":
        op = OperatorSPH(neighbors, needs, kernel=spec.weight or "wendland", build=False)
    else:  # pragma: no cover - schema checks it
        raise InvalidSceneError(f"operator.method: unknown method {m!r}")
    if allow_failed:
        if m != "gfdm":
            raise InvalidSceneError(f"operator.method = {m!r}: this model needs 'gfdm' (it flags the stencils of "
                                    "isolated points instead of refusing them)")
        op.allow_failed = True
    elif may_fail and m in ("gfdm", "mls", "wls", "ls"):
        op.allow_failed = True
    # a model that assembles a matrix reads the float64 CSR weights: no SELL copy unless asked
    op.layout = "csr" if keep_float64 and spec.layout == "auto" else spec.layout
    op.keep_float64 = keep_float64
    op.build()
    return op


def spectral_radius(apply, n: int, device, dtype, *, mask_rows=None, iterations: int = 80, seed: int = 0) -> float:
    """Largest |eigenvalue| of the linear map ``apply(x) -> y`` on ``n`` values, by power
    iteration (rows in ``mask_rows`` held at zero: values set by boundary conditions). The
    estimate approaches from below; callers keep a safety factor."""
    rng = np.random.default_rng(seed)
    x = rng.standard_normal(n)
    if mask_rows is not None:
        x[mask_rows] = 0.0
    rho = 0.0
    for _ in range(iterations):
        x /= np.linalg.norm(x)
        y = apply(wp.array(x, dtype=dtype, device=device)).numpy().astype(np.float64)
        if mask_rows is not None:
            y[mask_rows] = 0.0
        rho = float(np.linalg.norm(y))
        if not math.isfinite(rho) or rho == 0.0:
            return rho
        x = y
    return rho


class FieldModel:
    """Base class of PDE models on fixed points (see the module docstring).

    Subclasses set ``name``, ``fields``, ``needs``, ``Params`` and implement ``rhs`` and
    ``rates``; optional: ``defaults`` (initial values per field), ``derived`` outputs via
    :meth:`derived_field`, :meth:`energy`, :meth:`after_step`.
    """

    name = "field"
    fields: tuple = ("u",)
    needs: tuple = ("laplacian",)
    Params = None
    defaults: dict = {}
    derived: tuple = ()
    units: dict = {"tags": "1"}  # output field -> unit (the HDF5 ``units`` attribute) where the model knows it
    static_outputs = ("positions", "tags")  # outputs that never change: fixed points, their tags
    fixed_points = True  # the points are the scene's (built from it again at a restart)
    moves_points = False  # they move with the flow (lagrangian_ns): lists with a skin, no reorder
    isolated_points = False  # points may lose their stencils (a free surface: splashes, dry walls)
    assembles = False  # builds a sparse matrix from the float64 weights (Operator.weights64)
    reads_motion = False  # reads the scene's [motion] velocity field
    motion_switch = None  # or the boolean physics key that decides it (e.g. "advect")
    # Domain decomposition (pntwrks_warp.decomposition): how many neighbour supports wide a rank's
    # halo must be for the right-hand side of its owned rows to be the single domain's (2: the rhs
    # reads a derivative at the neighbours, e.g. grad f_j or mu_j), and the cached spectral
    # estimates that split_here() measures again without the halo rows.
    halo_supports = 1
    estimates: tuple = ("_rho_lap",)
    stencils_may_fail = False  # a rank's model: rim halo GFDM/MLS stencils may fail (owned rows are checked)
    #: a rank's model: {field: (n,) initial values in the set's original order} that replace the
    #: initial expression (those drawing rand()/randn(): the single domain's draw, from rank 0)
    initial_rows = None

    def __init__(self, scene, particles):
        self.scene, self.particles = scene, particles
        p = particles
        self.params = from_dict(self.Params, scene.physics or {}, "physics") if self.Params else None
        why = {"motion": f" with physics.{self.motion_switch} = false"} if self.motion_switch else {}
        scene.check_tables(self.tables_read(), self.name, why)
        self._check_physics()
        self.check_params()
        nb = scene.neighbors
        h = p.spacing
        # points that move with the flow keep a skin, and are not reordered at rebuilds (the
        # state and its Adams-Bashforth history stay in the order of the start)
        moving = self.moves_points
        self.neighbors = NeighborList(p, nb.support * h, skin=nb.skin * h if moving else 0.0,
                                      min_neighbors=nb.min_neighbors, reorder=nb.reorder and not moving,
                                      grid=nb.grid, cell_split=nb.cell_split)
        conditions = [BoundaryCondition(b.type, tuple(b.tags), b.value, b.field, b.a, b.b) for b in scene.boundary]
        needs = set(self.needs)
        if any(c.coefficients()[1] != 0 for c in conditions):
            needs.add("gradient")
        self.skip_rows = np.empty(0, dtype=np.int64)  # rows not integrated here: a rank's halo (split_here)
        self._reduce = self._sync = None  # decomposed: collectives across ranks (split_here)
        self.op = make_operator(scene.operator, self.neighbors, sorted(needs), keep_float64=self.assembles,
                                allow_failed=self.isolated_points, may_fail=self.stencils_may_fail)
        self.n = p.n
        center = [0.5 * (lo + hi) for lo, hi in zip(scene.domain.lo, scene.domain.hi)]
        self.bcs = BoundarySet(conditions, self.op, self.fields, seed=scene.scene.seed, center=center)
        y0 = self._initial_state()
        self.order = scene.time.order
        self.integrator = IntegratorAB(self._rhs, y0, order=self.order, constrain=self._constrain)
        self._constrain(0.0, self.integrator.y)
        self._y_prev = wp.clone(self.integrator.y)
        init_max = float(np.abs(self.integrator.y.numpy()).max()) if self.n else 0.0
        self.blowup_limit = scene.time.blowup * max(1.0, init_max)
        self._first_bad = wp.array([_NO_BAD_STEP], dtype=wp.int32, device=p.device)
        self._growth = None  # the growth watch's buffers, when stepping beyond the limit (set_step)
        self._step_limit = None
        self._host_time_terms = set()  # expressions of t evaluated on the host (see graph_blockers)
        self.steps = 0
        self._rho_lap = None
        self.dt_used = None
        self.initial = self.diagnostics()
        if scene.output.fields is None:  # the scene's default: the state
            scene.output.fields = list(self.fields)

    # ------------------------------------------------------------------ subclass hooks
    def tables_read(self) -> set:
        """The optional scene tables (:data:`pntwrks_warp.scene.OPTIONAL_TABLES`) the model reads;
        a scene that gives another is refused, since the model would silently ignore it."""
        out = {"neighbors", "operator", "initial", "boundary"}
        if self.Params is not None:
            out.add("physics")
        uses = getattr(self.params, self.motion_switch) if self.motion_switch else self.reads_motion
        if uses:
            out.add("motion")
        return out

    def check_params(self) -> None:
        """Raise :class:`InvalidSceneError` for parameter combinations the dataclass cannot check
        (and for coefficients derived from them that the field dtype cannot hold: :meth:`coefficient`)."""

    def _check_physics(self) -> None:
        """Every number of ``[physics]`` within the field dtype (:meth:`coefficient`), every
        expression of it (a str where a number may stand, or ``exact``) valid and finite at the
        points at t = 0: what the first step or frame would otherwise find."""
        if self.params is None:
            return
        hints = typing.get_type_hints(type(self.params))
        x = None
        for f in dataclasses.fields(self.params):
            v = getattr(self.params, f.name)
            where = f"physics.{f.name}"
            if isinstance(v, float):
                self.coefficient(v, where)
            elif isinstance(v, str) and (float in typing.get_args(hints[f.name]) or f.name == "exact"):
                if x is None:
                    x = self.particles.x.numpy().astype(np.float64)
                    d = self.scene.domain
                    center = [0.5 * (lo + hi) for lo, hi in zip(d.lo, d.hi)]
                self._fits(Expression(v, where)(x, 0.0, center=center, rng=np.random.default_rng(self.scene.scene.seed)),
                           where)

    def _fits(self, values: np.ndarray, where: str) -> np.ndarray:
        """``values`` (float64) if the field dtype holds them, else :class:`InvalidSceneError`."""
        big = float(np.finfo(np.float64 if self.particles.dtype == wp.float64 else np.float32).max)
        top = float(np.abs(values).max()) if values.size else 0.0
        if top > big:
            raise InvalidSceneError(f"{where}: values up to {top:.3g} overflow {self.scene.scene.dtype} (largest "
                                    f"{big:.3g}); use scene.dtype = 'float64' or rescale")
        return values

    def coefficient(self, value: float, what: str, zero_ok: bool = True) -> float:
        """``value`` if it is a normal number of the field dtype (what a kernel receives) or, with
        ``zero_ok``, 0; else :class:`InvalidSceneError` naming ``what``: a parameter that overflows,
        or underflows to 0 or a subnormal, would silently change the equation."""
        fi = np.finfo(np.float64 if self.particles.dtype == wp.float64 else np.float32)
        a = abs(value)
        if not (math.isfinite(value) and ((a == 0 and zero_ok) or float(fi.tiny) <= a <= float(fi.max))):
            raise InvalidSceneError(f"{what} = {value:g} is outside the range of {fi.dtype} ({'0 or ' * zero_ok}"
                                    f"{fi.tiny:.3g} to {fi.max:.3g} in magnitude), the precision of the scene's fields "
                                    "(scene.dtype)")
        return value

    def rhs(self, t: float, u: dict, du: dict) -> None:  # pragma: no cover - abstract
        """Write the time derivative of every state field ``du[name]`` from the fields ``u``."""
        raise NotImplementedError

    def rates(self) -> dict:  # pragma: no cover - abstract
        """What limits the explicit step: ``{"real": (rate, what), "speed": (V, what)}`` with
        ``rate`` the largest |eigenvalue| [1/s] of the model's dissipative (real-axis) terms and
        ``V`` the largest transport speed [m/s]; either may be absent."""
        raise NotImplementedError

    def energy(self):
        """The model's free energy now, or None when it has none."""
        return None

    def derived_field(self, name: str) -> np.ndarray:  # pragma: no cover - models with derived outputs override
        raise KeyError(name)

    # ------------------------------------------------------------------ state
    def _initial_state(self) -> wp.array:
        p, sc = self.particles, self.scene
        x = p.x.numpy().astype(np.float64)
        rng = np.random.default_rng(sc.scene.seed)
        d = sc.domain
        center = [0.5 * (lo + hi) for lo, hi in zip(d.lo, d.hi)]
        initial = sc.initial or {}
        if not isinstance(initial, dict):
            raise InvalidSceneError("initial: expected a table of field = number or expression")
        for key in initial:
            if key not in self.fields:
                raise InvalidSceneError(f"initial.{key}: not a field of the {self.name} model ({', '.join(self.fields)})")
        y0 = np.zeros(len(self.fields) * self.n)
        given = self.initial_rows or {}
        for k, f in enumerate(self.fields):
            if f in given:  # a rank of a decomposed run: the single domain's random draw, sent by rank 0
                y0[k * self.n:(k + 1) * self.n] = np.asarray(given[f], np.float64)[p.perm]
                continue
            expr = Expression(initial.get(f, self.defaults.get(f, 0.0)), f"initial.{f}")
            y0[k * self.n:(k + 1) * self.n] = self._fits(expr(x, 0.0, center=center, rng=rng), f"initial.{f}")
        return wp.array(y0, dtype=p.dtype, device=p.device)

    def views(self, y: wp.array) -> dict:
        """Field name -> view of the packed state (or time-derivative) array ``y``."""
        n = self.n
        return {f: y[k * n:(k + 1) * n] for k, f in enumerate(self.fields)}

    @property
    def state(self) -> dict:
        """Field name -> the state array (internal order, accepted by the operators' public
        methods until the particles are reordered)."""
        p = self.particles
        return {f: p.internal_array(v) for f, v in self.views(self.integrator.y).items()}

    @property
    def t(self) -> float:
        return self.integrator.t

    def _rhs(self, t, y, out):
        du = self.views(out)
        self.rhs(t, self.views(y), du)
        self.bcs.zero_rows(du)

    def _constrain(self, t, y):
        self.bcs.apply(t, self.views(y))

    def set_field(self, name: str, values) -> None:
        """Overwrite state field ``name`` (NumPy in the caller's order, or a ``wp.array`` in the
        internal order: see :mod:`pntwrks_warp.particles`) and restart the integrator history."""
        if name not in self.fields:
            raise InvalidInputError(f"the {self.name} model has no state field {name!r}; fields: {', '.join(self.fields)}")
        a, _ = self.particles.from_user(values, f"values of {name!r}")
        wp.copy(self.state[name], self.op._scalar_field(a))
        self.integrator.reset_history()

    # ------------------------------------------------------------------ operator helpers
    def _scalar(self, v):
        return scalar(self.particles.dtype, v)

    def apply(self, f: wp.array, comp: int, out: wp.array) -> wp.array:
        """``out = D_comp f`` with the model's operator (difference form for derivatives)."""
        return self.op._apply(f, comp, out)

    def laplacian(self, f, out):
        return self.op._apply(f, KS.LAPLACIAN, out)

    def gradient(self, f, out):
        """``out`` (vec3 array) = grad f."""
        return self.op._gradient(f, out)

    def expression_field(self, source, where: str, t: float = 0.0):
        """A number or expression of (x, y, z, r, t) as a field array (internal order); constant
        and time-independent ones are evaluated once and cached, time-dependent ones on the host
        at each call (cheap for sources on the CPU; on a GPU a host-to-device copy per call)."""
        p = self.particles
        if self.__dict__.get("_x64_for") != p.n_reorders:  # cached arrays follow the current internal order
            self._x64, self._x64_for = p.x.numpy().astype(np.float64), p.n_reorders
            self._expr_cache = {}
        cache = self._expr_cache
        key = (where, repr(source))
        if key not in cache:
            cache[key] = (Expression(source, where), None, None)
        expr, arr, dx = cache[key]
        if arr is not None and not expr.uses_time:
            return arr
        d = self.scene.domain
        center = [0.5 * (lo + hi) for lo, hi in zip(d.lo, d.hi)]
        if arr is None or dx is None:
            values = expr(self._x64, t, center=center, rng=np.random.default_rng(self.scene.scene.seed))  # checks it
            self._fits(values, where)
            arr = wp.array(values, dtype=p.dtype, device=p.device) if arr is None else arr
            if expr.uses_time and expr.program() is not None:
                dx = DeviceExpression(expr, p.x, center=center)  # from now on evaluated on the device
            else:
                arr.assign(values)
                if expr.uses_time:
                    self._host_time_terms.add(where)  # a recorded graph would replay these values frozen
            cache[key] = (expr, arr, dx)
        if dx is not None:
            dx(t, arr)
        return arr

    # ------------------------------------------------------------------ rows integrated here
    def split_here(self, skip_rows, reduce, sync=None) -> None:
        """Make this model one rank's part of a decomposed run: ``skip_rows`` (internal rows) are
        halo copies, not integrated here, and every spectral estimate and stencil-based maximum
        leaves them out (:meth:`held_rows`, :meth:`integrated`); ``reduce(value, op)`` ('sum',
        'max', 'min', 'or') is a collective over all ranks, called by every rank at once (here and
        inside ``rhs``), for the global quantities a model keeps; ``sync()`` refreshes the halo rows
        of the state from their owners (for iterations outside the integrator's steps, e.g. a
        reinitialisation). Subclasses with such quantities extend this."""
        self.skip_rows = np.asarray(skip_rows, dtype=np.int64)
        self._skip_wp = wp.array(self.skip_rows.astype(np.int32), dtype=wp.int32, device=self.particles.device)
        self._reduce, self._sync = reduce, sync
        for a in self.estimates:
            setattr(self, a, None)

    def zero_skip_rows(self, f: wp.array) -> wp.array:
        """Zero the rows of ``f`` (one field, internal order) not integrated here (:attr:`skip_rows`)."""
        if self.skip_rows.size:
            launch(KF.zero_rows, self.skip_rows.size, [self._skip_wp, f], self.particles.device)
        return f

    def global_sum(self, sums: wp.array) -> wp.array:
        """Sums over this model's rows made global across ranks in place (decomposed runs; a
        host round trip), else unchanged."""
        if self._reduce is not None:
            sums.assign(self._reduce(sums.numpy(), "sum"))
        return sums

    def held_rows(self, fields=None) -> np.ndarray | None:
        """Rows a spectral estimate holds at zero: those boundary conditions set (of ``fields``,
        default all) and the rows not integrated here (:attr:`skip_rows`); None when there are none."""
        rows = [self.bcs.rows(f) for f in (self.fields if fields is None else fields)] + [self.skip_rows]
        mask = np.unique(np.concatenate(rows)).astype(np.int64)
        return mask if mask.size else None

    def integrated(self) -> np.ndarray:
        """``(n,)`` bool: True on the rows integrated here (all but :attr:`skip_rows`)."""
        m = np.ones(self.n, dtype=bool)
        m[self.skip_rows] = False
        return m

    def laplacian_radius(self) -> float:
        """Largest |eigenvalue| of the discrete Laplacian on the points whose values are
        integrated (boundary-condition rows held fixed), measured once by power iteration."""
        if self._rho_lap is None:
            p = self.particles
            mask = self.held_rows()
            self._rho_lap = spectral_radius(lambda x: self.laplacian(x, wp.empty_like(x)), self.n, p.device, p.dtype,
                                            mask_rows=mask, seed=self.scene.scene.seed)
        return self._rho_lap

    # ------------------------------------------------------------------ time step
    def dt_limit(self) -> tuple[float, str]:
        """Largest stable dt [s] (no safety factor) and what sets it."""
        r = self.rates()
        interval = REAL_AXIS_INTERVAL[self.order]
        best, what = math.inf, "no limit"
        if r.get("real") and r["real"][0] > 0:
            rate, desc = r["real"]
            best, what = interval / rate, (f"{desc}: |lambda|max = {rate:.4g} 1/s and AB{self.order} is stable for "
                                            f"|lambda dt| <= {interval:.4g}")
        if r.get("speed") and r["speed"][0] > 0:
            v, desc = r["speed"]
            cfl = self.scene.time.cfl
            lim = cfl * self.particles.spacing / v
            if lim < best:
                best, what = lim, f"CFL {cfl:g}: {desc} V = {v:.4g} m/s, spacing h = {self.particles.spacing:.4g} m"
        return best, what

    def step(self, dt: float) -> None:
        self._y_prev = self.integrator.y
        self.integrator.step(dt)
        self.steps += 1
        self.dt_used = dt
        self.after_step()
        self._watch()

    def _watch(self) -> None:
        integ, dev = self.integrator, self.particles.device  # the step number: the integrator's device count
        y = integ.y
        launch(KF.watch_finite, y.shape[0], [y, self._scalar(self.blowup_limit), integ.steps_dev, self._first_bad], dev)
        g = self._growth
        if g is not None:
            launch(KW.increment_terms, y.shape[0], [y, self._y_prev, g["free"], g["d_prev"], g["dot"], g["nn"]], dev)
            g["sum"](g["dot"], g["sums"], 0)
            g["sum"](g["nn"], g["sums"], 1)
            wp.launch(KW.growth_streak, dim=1, inputs=[g["sums"], g["state"], g["streak"], integ.steps_dev,
                                                      GROWTH_STEPS, g["first"]], device=dev)

    def set_step(self, dt: float, limit: float, what: str) -> None:
        """The run's dt and the stability limit it was checked against (:class:`Simulation` calls
        this). Beyond the limit (``time.force_dt``) the growth watch of :mod:`kernels.watch` runs
        at every step, on the device: :meth:`check` stops the run once the step-to-step change
        reversed and grew ``GROWTH_STEPS`` steps in a row."""
        self._step_limit = (float(dt), float(limit), what)
        if dt > limit * (1 + 1e-9) and self._growth is None:
            n, dev = self.integrator.y.shape[0], self.particles.device
            free = np.ones(n)
            for k, f in enumerate(self.fields):
                free[k * self.n + self.bcs.rows(f)] = 0.0
            self._growth = {
                "free": wp.array(free, dtype=self.integrator.y.dtype, device=dev),
                "d_prev": wp.zeros_like(self.integrator.y),
                "dot": wp.zeros(n, dtype=wp.float64, device=dev), "nn": wp.zeros(n, dtype=wp.float64, device=dev),
                "sum": FixedReduce(n, wp.float64, "sum", dev),
                "sums": wp.zeros(2, dtype=wp.float64, device=dev), "state": wp.zeros(2, dtype=wp.float64, device=dev),
                "streak": wp.zeros(1, dtype=wp.int32, device=dev),
                "first": wp.array([_NO_BAD_STEP], dtype=wp.int32, device=dev),
            }

    def graph_blockers(self) -> list[str]:
        """Why :meth:`step` cannot be recorded as a graph and replayed (empty: it can).

        A graph replays its launches with the arguments they were recorded with, so anything a
        step computes on the host per step would be frozen. Expressions of t and velocity fields
        read t from the integrator's device clock and replay correctly; expressions of t that
        draw random numbers are evaluated on the host (the scene's seeded generator) and block
        replay, as do what subclasses add (reinitialisation every k steps, a steady solve).
        Expressions that only :meth:`rhs` evaluates are known once it has run.
        """
        out = [f"boundary[{k}].value depends on t and is evaluated on the host (it draws random numbers)"
               for k, g in enumerate(self.bcs.groups) if g["expr"].uses_time and g["dx"] is None]
        terms = set(self._host_time_terms)  # seen by expression_field so far, and the usual one, known before
        source = getattr(self.params, "source", None)
        if source is not None:
            e = Expression(source, "physics.source")
            if e.uses_time and e.program() is None:
                terms.add("physics.source")
        out += [f"{w} depends on t and is evaluated on the host (it draws random numbers)" for w in sorted(terms)]
        return out

    def capture(self, dt: float, *, strict: bool = True) -> "ModelGraph":
        """Steps of size ``dt`` to be replayed as graphs (see :class:`ModelGraph`); ``strict``
        raises :class:`InvalidInputError` naming what prevents it (:meth:`graph_blockers`)."""
        return ModelGraph(self, dt, strict=strict)

    def after_step(self) -> None:
        """Hook run after each step (e.g. reinitialisation)."""

    def check(self) -> None:
        """Raise :class:`NonFiniteError` naming the step, field and likely cause if a value became
        NaN, infinite or beyond the blow-up limit since the start (one host sync)."""
        bad = int(self._first_bad.numpy()[0])
        if bad == _NO_BAD_STEP:  # (values that already blew up are reported as such, below)
            if self._growth is not None:
                self._check_growth()
                broken = self.bound_violation()
                if broken:
                    dt, limit, what = self._step_limit
                    raise StabilityError(
                        f"{self.name}: dt = {dt:.4g} s is {dt / limit:.3g}x the stability limit {limit:.4g} s ({what}), "
                        f"run with time.force_dt = true, and the solution broke a bound of the equation at step "
                        f"{self.steps} (t = {self.t:.6g} s): {broken}. Use time.dt <= {limit:.4g} s")
            return
        y = self.integrator.y.numpy().reshape(len(self.fields), self.n)
        worst = [f for k, f in enumerate(self.fields)
                 if not np.all(np.isfinite(y[k])) or np.abs(y[k]).max() > self.blowup_limit]
        limit, what = self.dt_limit()
        dt = self.dt_used or 0.0
        if dt > limit * (1 + 1e-9):
            cause = f"dt = {dt:.4g} s is {dt / limit:.3g}x the stability limit {limit:.4g} s ({what})"
        else:
            cause = (f"dt = {dt:.4g} s is within the linear stability limit {limit:.4g} s, so a nonlinear term or "
                     "an initial/boundary value outside the model's range grew, or the operator has growing modes "
                     "that no dt damps")
            if self.scene.operator.method in ("ls", "sph"):
                cause += (f" (operator.method = {self.scene.operator.method!r} gives Laplacians with eigenvalues of "
                          "positive real part on irregular points: use gfdm, wls or mls)")
            else:
                cause += "; try time.safety < 1 or check them"
        raise NonFiniteError(
            f"{self.name}: field {', '.join(map(repr, worst or self.fields))} became NaN, infinite or larger than "
            f"the blow-up limit {self.blowup_limit:.3g} at step {bad} (t = {bad * dt:.6g} s); likely cause: {cause}")

    def bound_violation(self) -> str | None:
        """Models whose equation bounds the solution (a maximum principle) say here, in words, how
        the current state breaks that bound, or return None. Checked at frames when the run
        steps beyond its stability limit (``time.force_dt``)."""
        return None

    def _check_growth(self) -> None:
        g = self._growth
        bad = int(g["first"].numpy()[0])
        if bad == _NO_BAD_STEP:
            return
        dt, limit, what = self._step_limit
        y = self.integrator.y.numpy().astype(np.float64).reshape(len(self.fields), self.n)
        d = g["d_prev"].numpy().astype(np.float64).reshape(len(self.fields), self.n)
        k = int(np.argmax(np.abs(d).max(axis=1))) if self.n else 0
        f = self.fields[k]
        raise StabilityError(
            f"{self.name}: dt = {dt:.4g} s is {dt / limit:.3g}x the stability limit {limit:.4g} s ({what}), run with "
            f"time.force_dt = true, and it is unstable: from step {bad - GROWTH_STEPS} to step {bad} (t = "
            f"{bad * dt:.6g} s) the step-to-step change reversed direction and grew at every step (by up to "
            f"{float(g['state'].numpy()[1]):.3g}x), the signature of the explicit scheme's unstable modes, found "
            f"before they blew up (max |{f}| = {np.abs(y[k]).max():.4g} at step {self.steps}). Use time.dt <= "
            f"{limit:.4g} s")

    # ------------------------------------------------------------------ output
    def diagnostics(self) -> dict:
        """Per-field mass (sum V u), min, max and max |du| over the last step; energy; dt."""
        p = self.particles
        vol = p.volume.numpy().astype(np.float64)
        y = self.integrator.y.numpy().astype(np.float64).reshape(len(self.fields), self.n)
        y0 = self._y_prev.numpy().astype(np.float64).reshape(len(self.fields), self.n) if hasattr(self, "_y_prev") else y
        out = {"t": self.t, "step": getattr(self, "steps", 0), "dt": self.dt_used}
        for k, f in enumerate(self.fields):
            out[f"mass_{f}"] = float((vol * y[k]).sum())
            out[f"min_{f}"] = float(y[k].min()) if self.n else 0.0
            out[f"max_{f}"] = float(y[k].max()) if self.n else 0.0
            out[f"max_change_{f}"] = float(np.abs(y[k] - y0[k]).max()) if self.n else 0.0
        e = self.energy()
        if e is not None:
            out["energy"] = float(e)
        return out

    @property
    def output_fields(self) -> tuple:
        return (*self.fields, *self.derived, "tags")

    @property
    def state_fields(self) -> tuple:
        return self.fields

    def output(self, names) -> dict:
        p = self.particles
        out = {}
        st = self.state
        for name in names:
            if name in st:
                out[name] = p.to_original(st[name])
            elif name == "tags":
                out[name] = p.get("tags")
            elif name in self.derived:
                out[name] = p.to_original(self.derived_field(name))
            else:
                raise InvalidSceneError(f"output.fields: the {self.name} model has no field {name!r}; it has "
                                        f"{', '.join(self.output_fields)}")
        return out

    def max_speed(self) -> float:
        r = self.rates().get("speed")
        return r[0] if r else 0.0

    def load_state(self, fields: dict, t: float, dt: float, steps: int) -> None:
        """Restore the fields (original order) of a frame; the Adams-Bashforth history restarts
        with the RK4 start-up, so the continuation agrees with an uninterrupted run to the scheme's
        truncation error, not bit for bit (:meth:`load_restart` is exact)."""
        p = self.particles
        missing = [f for f in self.fields if f not in fields]
        if missing:
            from ..errors import OutputError

            raise OutputError(f"the frame lacks the state field(s) {missing} of the {self.name} model (not in "
                              "output.fields): it cannot be continued from")
        y = np.concatenate([np.asarray(fields[f], dtype=np.float64)[p.perm] for f in self.fields])
        self.integrator.y.assign(y)
        self.integrator.t = t
        self.integrator.reset_history()
        self.steps = steps
        self.integrator.set_steps(steps)
        self._y_prev = wp.clone(self.integrator.y)

    #: attributes (plain numbers) a subclass changes while stepping, kept in the restart state
    restart_attrs: tuple = ()

    def restart_state(self) -> tuple[dict, dict]:
        """Everything the next steps depend on, for a bit-exact restart: ``(arrays, attrs)``
        (internal order; the points themselves are rebuilt from the run's start)."""
        arrays, integ = self.integrator.get_state()
        arrays = {f"integrator.{k}": v for k, v in arrays.items()}
        arrays["perm"] = self.particles.perm_wp.numpy()
        integrator = self.integrator
        if self._y_prev is not integrator._ys[1 - integrator._cur]:  # a copy (start, load_state, steady models)
            arrays["y_prev"] = self._y_prev.numpy()
        attrs = {"integrator": integ, "steps": self.steps, "dt_used": self.dt_used,
                 "first_bad": int(self._first_bad.numpy()[0]),
                 "rng": self.bcs.rng.bit_generator.state, **{k: getattr(self, k) for k in self.restart_attrs}}
        if self._growth is not None:
            for key in ("d_prev", "state", "streak", "first"):
                arrays[f"watch.{key}"] = self._growth[key].numpy()
        return arrays, attrs

    def load_restart(self, arrays: dict, attrs: dict) -> None:
        """Restore :meth:`restart_state`: the run goes on bit for bit as if never stopped."""
        if not np.array_equal(arrays["perm"], self.particles.perm_wp.numpy()):
            from ..errors import OutputError

            raise OutputError("the restarted points are not in the order of the saved run (the neighbour "
                              "lists sorted them differently): the restart state does not fit them")
        self.integrator.set_state({k[len("integrator."):]: v for k, v in arrays.items() if k.startswith("integrator.")},
                                  attrs["integrator"])
        integ = self.integrator
        # the previous state (diagnostics' max change): the other buffer, as step() leaves it, or a copy
        self._y_prev = integ._ys[1 - integ._cur]
        if "y_prev" in arrays:
            self._y_prev = wp.clone(integ.y)
            self._y_prev.assign(arrays["y_prev"])
        self.steps, self.dt_used = int(attrs["steps"]), attrs["dt_used"]
        self._first_bad.assign(np.array([attrs["first_bad"]], dtype=np.int32))
        self.bcs.rng.bit_generator.state = attrs["rng"]
        for k in self.restart_attrs:
            setattr(self, k, attrs[k])
        if self._growth is not None and "watch.d_prev" in arrays:
            for key in ("d_prev", "state", "streak", "first"):
                self._growth[key].assign(arrays[f"watch.{key}"])

    def summary(self) -> dict:
        d = self.diagnostics()
        out = {"final": d, "initial": self.initial, "points": self.n,
               "stable_dt": self.dt_limit()[0], "stability": self.dt_limit()[1]}
        for f in self.fields:
            m0 = self.initial[f"mass_{f}"]
            out[f"mass_change_{f}"] = d[f"mass_{f}"] - m0
        return out


class ModelGraph:
    """Steps of a :class:`FieldModel` recorded once and replayed (CUDA graphs; Warp records CPU
    graphs too), so ``period`` steps cost one graph launch and no host work.

    The integrator's buffers repeat every ``period = lcm(2, order)`` steps, so a graph holds
    ``period`` steps; one is recorded per buffer phase met (at most two), when first needed. The
    blow-up watch counts steps on the device. Steps a graph cannot take (the RK4 start-up after
    a change of dt or state, a remainder shorter than ``period``) are taken by
    :meth:`FieldModel.step`; the results are identical either way.

    Args:
        strict: raise :class:`InvalidInputError` naming what prevents replay
            (:meth:`FieldModel.graph_blockers`); otherwise step directly and say why in ``blocked``.
    """

    def __init__(self, model: FieldModel, dt: float, *, strict: bool = True):
        self.model, self.dt, self.strict = model, float(dt), strict
        self.period = math.lcm(2, model.integrator.order)
        self.graphs = {}
        self.replays = 0
        self.blocked = None
        self._check()

    def _check(self) -> bool:
        if self.blocked is None and (why := self.model.graph_blockers()):
            self.blocked = f"the {self.model.name} model's step cannot be replayed as a graph: {'; '.join(why)}"
            if self.strict:
                raise InvalidInputError(self.blocked)
        return self.blocked is None

    def _graph(self):
        """The graph for the integrator's current buffer phase, recorded on first use; None
        (and ``blocked`` says why) where something blocks replay or recording failed and
        ``strict`` is off."""
        m, integ = self.model, self.model.integrator
        key = (integ._cur, integ._head)
        if key not in self.graphs:
            if not self._check():  # checked when recording (the rhs has run by then), not per replay
                return None
            saved = (integ._t, integ.steps, integ.rhs_evaluations, integ._cur, integ._head, m.steps, m._y_prev)
            try:
                with wp.ScopedCapture(device=m.particles.device) as cap:  # records the launches; runs none
                    for _ in range(self.period):
                        m.step(self.dt)
                    assert (integ._cur, integ._head) == key  # the buffer pattern repeats after period steps
            except Exception as e:  # e.g. an operation a capture cannot hold: step directly instead
                self.blocked = f"recording the {m.name} model's step failed: {type(e).__name__}: {e}"
                if self.strict:
                    raise
                return None
            finally:  # the recording's host bookkeeping undone (the device clock did not move)
                integ._t, integ.steps, integ.rhs_evaluations, integ._cur, integ._head, m.steps, m._y_prev = saved
            self.graphs[key] = cap.graph
        return self.graphs[key]

    def run(self, steps: int) -> None:
        """Advance ``steps`` steps of ``dt``."""
        m, integ = self.model, self.model.integrator
        k = int(steps)
        while k > 0:
            # replay only once the start-up is done at this dt (its rhs calls also reveal the
            # expressions of t that _check looks for)
            graph = None
            if k >= self.period and integ._dt == self.dt and integ._nhist == integ.order and self.blocked is None:
                graph = self._graph()
            if graph is not None:
                wp.capture_launch(graph)
                self.replays += 1
                for _ in range(self.period):  # the recorded steps' host bookkeeping, summed as step() does
                    integ._t += self.dt
                integ.steps += self.period
                integ.rhs_evaluations += self.period
                m.steps += self.period
                m.dt_used = self.dt
                m._y_prev = integ._ys[1 - integ._cur]
                k -= self.period
            else:
                m.step(self.dt)
                k -= 1
