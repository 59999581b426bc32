"""The operator contract every meshfree method follows: build weights once, apply them often.

``build()`` computes stencil weights for just the requested kinds (``needs``) in the CSR layout
of the neighbour lists: ``W[k, c]`` for neighbour k and component c, ``Ws[i, c]`` for the
particle itself, so ``D_c f_i = Ws[i, c] f_i + sum_k W[k, c] f_{j_k}``. Weights are computed in
float64 (least-squares second derivatives lose about 1e-2 in float32, see WARP_NOTES) and
kept once, in the particle set's precision and the layout they are read from
(``Operator.layout``: CSR, or a SELL-32 copy on CUDA). Both layouts store the weights column
by column (``W`` is the ``(nnz, ncomp)`` view of a ``(ncomp, nnz)`` array), so that one
component's apply reads one contiguous column (``benchmarks/NOTES.md``). ``update()`` rebuilds
them only if the neighbour lists were rebuilt or the particles moved since the last build.
"""

from __future__ import annotations

import numpy as np
import warp as wp

from ..errors import InvalidInputError, TooFewNeighborsError
from ..kernels import stencil as KS
from ..neighbors import NeighborList
from ..runtime import launch

__all__ = ["Operator", "KINDS", "components_for", "SlicedEll"]

# kind -> components, by dimension
KINDS = {
    "value": {2: (KS.VALUE,), 3: (KS.VALUE,)},
    "gradient": {2: (KS.GRAD_X, KS.GRAD_Y), 3: (KS.GRAD_X, KS.GRAD_Y, KS.GRAD_Z)},
    "laplacian": {2: (KS.LAPLACIAN,), 3: (KS.LAPLACIAN,)},
    "hessian": {2: (KS.D_XX, KS.D_YY, KS.D_XY), 3: (KS.D_XX, KS.D_YY, KS.D_ZZ, KS.D_XY, KS.D_XZ, KS.D_YZ)},
}
COMPONENT_NAMES = {KS.VALUE: "value", KS.GRAD_X: "x", KS.GRAD_Y: "y", KS.GRAD_Z: "z", KS.LAPLACIAN: "laplacian",
                   KS.D_XX: "xx", KS.D_YY: "yy", KS.D_ZZ: "zz", KS.D_XY: "xy", KS.D_XZ: "xz", KS.D_YZ: "yz"}


def components_for(needs, dim: int) -> list[int]:
    """Component ids for the requested kinds (``value``, ``gradient``, ``laplacian``, ``hessian``)."""
    if isinstance(needs, str):
        needs = (needs,)
    comps = []
    for kind in needs:
        if kind not in KINDS:
            raise InvalidInputError(f"unknown operator kind {kind!r}; kinds: {', '.join(KINDS)}")
        comps += [c for c in KINDS[kind][dim] if c not in comps]
    if not comps:
        raise InvalidInputError("an operator needs at least one kind (value, gradient, laplacian, hessian)")
    return comps


class Operator:
    """Base class: stencil storage, ``build`` / ``update`` / ``apply`` (subclasses provide
    :meth:`_build_weights` and the kinds they support).

    Args:
        neighbors: :class:`NeighborList` of the particle set (its support radius is the stencil's).
        needs: kinds to build: any of ``"value"``, ``"gradient"``, ``"laplacian"``, ``"hessian"``.

    Attributes:
        columns: component id -> column of ``W`` / ``Ws``.
        W: ``wp.array2d(dtype, (nnz, ncomp))``, stored column by column (with the SELL layout, a
            CSR copy made per access);
        Ws: ``wp.array2d(dtype, (N, ncomp))``, stored column by column.
    """

    method = "base"
    supported = ("value", "gradient", "laplacian", "hessian")

    def __init__(self, neighbors: NeighborList, needs=("gradient",), *, build: bool = True):
        if not isinstance(neighbors, NeighborList):
            raise InvalidInputError(f"neighbors must be a NeighborList, got {type(neighbors).__name__}")
        self.neighbors = neighbors
        self.particles = neighbors.particles
        self.dim = self.particles.dim
        needs = (needs,) if isinstance(needs, str) else tuple(needs)
        for kind in needs:
            if kind in KINDS and kind not in self.supported:
                raise InvalidInputError(f"{self.method} does not provide {kind!r}; it provides {', '.join(self.supported)}")
        self.needs = needs
        self.components = components_for(needs, self.dim)
        self.columns = {c: k for k, c in enumerate(self.components)}
        self._layout = "auto"
        self._W = self.Ws = None
        self._W64 = self._Ws64 = None
        self._sell, self._sell_for, self._sell_w = None, None, None
        self._col_views = {}  # {(id(array), col): array[:, col]} of the kept weights (_column)
        self._no_slices = wp.empty(0, dtype=wp.int32, device=self.particles.device)  # rows(): "CSR, no slices"
        self._built_for, self._x_built = None, None
        self.n_builds = 0
        if build:
            self.build()

    @property
    def layout(self) -> str:
        """Where :meth:`apply`, :meth:`gradient` and the fused model kernels (:meth:`rows`) read
        the weights from: ``"csr"`` (the lists' rows), ``"sell"`` (a SELL-32 copy,
        :class:`SlicedEll`: coalesced loads, 2-7x faster on an H100, slightly slower on the CPU),
        ``"auto"`` (sell on CUDA). The operator keeps its weights in that layout only (setting it
        converts them), and the float64 CSR ones too where ``keep_float64``."""
        return self._layout

    @layout.setter
    def layout(self, value: str) -> None:
        if value not in ("auto", "csr", "sell"):
            raise InvalidInputError(f"operator layout must be 'auto', 'csr' or 'sell', got {value!r}")
        self._layout = value
        self._settle_storage()

    @property
    def W(self) -> wp.array | None:
        """CSR weights ``(nnz, ncomp)``. When the operator keeps only its SELL-32 copy, this is a
        CSR copy made from it at each access (for readers on the host)."""
        if self._W is None and self._sell_w is not None:
            W = _column_major(self._sell.nnz, len(self.components), self.particles.dtype, self._sell.device)
            launch(KS.sell_to_csr, self._sell.n, [self._sell.offsets, self._sell.slice_ptr, self._sell_w, W],
                   self._sell.device)
            return W
        return self._W

    def _settle_storage(self) -> None:
        """The weights in the layout they are read from: the SELL copy is made here, after a
        build, outside any graph capture (so a step recorded later reads it), and the CSR weights
        are then dropped unless the float64 ones are kept for :meth:`weights64` (a float64
        scene's are the same array); with the CSR layout no SELL copy is kept."""
        self._col_views = {}  # the column views hold their arrays: dropped with them
        if self._W is None and self._sell_w is None:  # not built
            return
        if self.uses_sell():
            self._sell_weights()
            if not (self.keep_float64 and self._W is self._W64):  # else a float64 CSR kept for weights64()
                if self._W is self._W64:
                    self._W64 = self._Ws64 = None
                self._W = None
        else:
            if self._W is None:
                self._W = self.W
                if self.particles.dtype == wp.float64:
                    self._W64, self._Ws64 = self._W, self.Ws
            self._sell = self._sell_w = None

    @property
    def radius(self) -> float:
        return self.neighbors.radius

    @property
    def period64(self):
        """Periods of the periodic axes (0 elsewhere) as ``vec3d``, for the minimum image."""
        return wp.vec3d(*self.particles.domain.period3())

    def _column_map(self) -> wp.array:
        cols = np.full(KS.N_COMPONENTS, -1, dtype=np.int32)
        for c, k in self.columns.items():
            cols[c] = k
        return wp.array(cols, dtype=wp.int32, device=self.particles.device)

    # ------------------------------------------------------------------ build
    partial_rebuild = False  # subclasses whose kernels take a row list rebuild moved stencils only
    keep_float64 = False  # also keep the float64 CSR weights (for weights64(): the Poisson matrix)

    def build(self, rows: np.ndarray | None = None) -> None:
        """Compute the weights of every stencil (or of the internal ``rows`` only, keeping the
        others) from the current positions and lists.

        Weights are computed in float64 and kept once, in the scene's precision and the layout
        they are read from (:attr:`layout`); the float64 CSR weights are kept beside them only
        when :meth:`weights64` asked for them (``keep_float64``). A partial rebuild computes the
        listed rows in float64 and writes those rows only into the kept copy.
        """
        p, nl = self.particles, self.neighbors
        dev = p.device
        f64 = p.dtype == wp.float64
        full = (rows is None or (self._W is None and self._sell_w is None) or not self.partial_rebuild
                or (self.keep_float64 and self._W64 is None))
        if full:  # the old weights and their SELL copy go first (peak memory of a rebuild)
            rows = np.arange(p.n)
            self._col_views = {}
            self._W = self.Ws = self._W64 = self._Ws64 = self._sell_w = None  # _sell: reused if the lists stand
        if not full and self._W64 is not None:  # rewrite the kept float64 rows in place
            W64, Ws64 = self._W64, self._Ws64
        else:
            ncomp = len(self.components)
            W64 = _column_major(nl.nnz, ncomp, wp.float64, dev, zero=True)
            Ws64 = _column_major(p.n, ncomp, wp.float64, dev, zero=True)
        x64 = p.x if f64 else _to_float64(p.x)
        if self.partial_rebuild:
            rows_wp = wp.array(np.asarray(rows, dtype=np.int32), dtype=wp.int32, device=dev)
            self._build_weights(x64, W64, Ws64, self._column_map(), rows_wp)
        else:
            self._build_weights(x64, W64, Ws64, self._column_map())
        if full:
            self._W, self.Ws = (W64, Ws64) if f64 else (_to_float32(W64), _to_float32(Ws64))
        elif W64 is not self._W:  # the rows into the kept copy, CSR or SELL (same lists: same slots)
            dst, sp = (self._W, self._no_slices) if self._W is not None else (self._sell_w, self._sell.slice_ptr)
            launch(KS.copy_listed_rows, len(rows), [rows_wp, nl.offsets, sp, W64, dst, Ws64, self.Ws], dev)
        keep = self.keep_float64 or (f64 and self._W is W64)
        self._W64, self._Ws64 = (W64, Ws64) if keep else (None, None)
        del W64, Ws64, x64  # freed before the SELL copy below is made (peak memory)
        self._built_for = (nl.n_builds, p.n_reorders)
        # the SELL copy of the layout is made (again) now, outside any graph capture (making one
        # reads its size back): a step recorded later reads SELL, not CSR. Where the operator
        # keeps SELL only, a partial rebuild wrote into it in place.
        if self._sell_w is not None and self._W is not None:  # both kept: made again from CSR
            self._sell_w = None
        self._settle_storage()
        self._x_built = wp.clone(p.x)
        self.n_builds += 1
        self.rows_rebuilt = len(rows)

    @property
    def nbytes(self) -> int:
        """Bytes of the device arrays the operator keeps: its weights (float32 and, where kept,
        float64), the SELL-32 copy with its index arrays, and the positions it was built at."""
        kept = {id(a): a for a in (self._W, self.Ws, self._W64, self._Ws64, self._sell_w, self._x_built)
                if a is not None}
        if self._sell is not None:
            kept.update({id(a): a for a in (self._sell.slice_ptr, self._sell.cols)})
        # size x element bytes, not .capacity: Warp 1.19 gives a transposed view (the SELL
        # copy) the capacity of one of its rows
        return int(sum(a.size * wp.types.type_size_in_bytes(a.dtype) for a in kept.values()))

    def weights64(self) -> tuple[wp.array, wp.array]:
        """The float64 weights ``(W, Ws)`` of every stencil (what :func:`pntwrks_warp.linear.assemble`
        puts in its matrix). An operator that does not keep them (a float32 scene, or the SELL
        layout) computes them again once and keeps them from then on (``keep_float64``)."""
        if self._W64 is None:
            self.keep_float64 = True
            self.build()
        return self._W64, self._Ws64

    def _build_weights(self, x64, W, Ws, cols, rows=None) -> None:  # pragma: no cover - abstract
        raise NotImplementedError

    def _raise_failed(self, status: wp.array, what: str, unknowns: int) -> None:
        """Turn a per-particle status array (1 = the stencil could not be solved) into
        :class:`TooFewNeighborsError` naming the particles and a radius giving each of them
        twice ``unknowns`` neighbours."""
        p, nl = self.particles, self.neighbors
        bad = np.flatnonzero(status.numpy())
        counts = nl.counts_within().numpy()[bad]
        need = nl._radius_for(bad, 2 * unknowns)
        orig = np.sort(p.perm[bad])
        fix = (f"a support radius of at least {need:.6g} (now {nl.radius:.6g}) gives each of them "
               f"{2 * unknowns} neighbours" if need else "no radius gives them enough neighbours")
        raise TooFewNeighborsError(
            f"{what} of {bad.size} of {p.n} particles cannot be solved ({unknowns} unknowns; fewest neighbours "
            f"within the support: {int(counts.min())}): too few or degenerate (collinear, coplanar, duplicate) "
            f"neighbours; original indices: {', '.join(map(str, orig[:20]))}{' ...' if bad.size > 20 else ''}; {fix}",
            particles=orig, required=unknowns, suggested_radius=need or float("nan"),
        )

    def update(self) -> bool:
        """Bring the weights up to date; returns True if any were rebuilt.

        After a neighbour-list rebuild (or a reorder) every stencil is rebuilt; otherwise only the
        stencils whose point or a neighbour moved (``rows_rebuilt`` says how many).
        """
        nl, p = self.neighbors, self.particles
        if self._built_for != (nl.n_builds, p.n_reorders):
            self.build()
            return True
        moved = wp.empty(p.n, dtype=wp.int32, device=p.device)
        launch(KS.mark_moved, p.n, [p.x, self._x_built, moved], p.device)
        dirty = wp.empty(p.n, dtype=wp.int32, device=p.device)
        launch(KS.mark_dirty, p.n, [nl.offsets, nl.indices, moved, dirty], p.device)
        rows = np.flatnonzero(dirty.numpy())
        if rows.size == 0:
            return False
        self.build(rows)
        return True

    # ------------------------------------------------------------------ apply
    def _col(self, comp: int, kind: str) -> int:
        if comp not in self.columns:
            raise InvalidInputError(
                f"this {self.method} operator was built for {', '.join(self.needs)}; build it with needs "
                f"including {kind!r}"
            )
        return self.columns[comp]

    def _scalar_field(self, f) -> wp.array:
        p = self.particles
        if f.shape != (p.n,) or f.dtype != p.dtype or f.device != p.device:
            raise InvalidInputError(f"field must be wp.array({p.dtype.__name__}, {p.n}) on {p.device}, "
                                    f"got wp.array({wp.types.type_repr(f.dtype)}, {f.shape}) on {f.device}")
        return f

    def _vector_field(self, v) -> wp.array:
        p = self.particles
        if v.shape != (p.n,) or v.dtype != p.x.dtype or v.device != p.device:
            raise InvalidInputError(f"vector field must be wp.array({p.x.dtype.__name__}, {p.n}) on {p.device}")
        return v

    # The public methods below follow the particle set's order contract (pntwrks_warp.particles):
    # NumPy in the caller's order in, NumPy in the caller's order out; a wp.array only in the set's
    # current internal order (ps.to_internal / ps.internal_array / an operator's result), answered
    # in kind. Models call the underscored methods on their own internal buffers.
    def _public(self, method, f, what, *args, **kw):
        p = self.particles
        f, as_numpy = p.from_user(f, what)
        out = method(f, *args, **kw)
        if isinstance(out, dict):
            return {k: p.to_user(v, as_numpy) for k, v in out.items()}
        return p.to_user(out, as_numpy)

    def apply(self, f, comp: int, out: wp.array | None = None):
        """One component (``kernels.stencil.VALUE``, ``GRAD_X``, ``LAPLACIAN``, ``D_XY`` ...) of D f
        (into ``out`` when given: time steppers reuse their buffers)."""
        return self._public(self._apply, f, "field", comp, out)

    def value(self, f):
        """The operator's value (smoothed or interpolated) of a scalar field."""
        return self._public(self._apply, f, "field", KS.VALUE)

    def laplacian(self, f):
        """The Laplacian of a scalar field."""
        return self._public(self._apply, f, "field", KS.LAPLACIAN)

    def gradient(self, f, out: wp.array | None = None):
        """Gradient of a scalar field: ``(N, dim)`` NumPy, or ``wp.array(vec3, N)`` (z = 0 in 2D)
        for an internal-order ``wp.array``, into ``out`` when given."""
        return self._public(self._gradient, f, "field", out)

    def hessian(self, f) -> dict:
        """Second derivatives ``{"xx": ..., "yy": ..., "xy": ...}`` (and z terms in 3D)."""
        return self._public(self._hessian, f, "field")

    def jacobian(self, v):
        """``J[i][a, b] = d v_a / d x_b`` of a vector field (``(N, dim)`` NumPy or ``wp.array(vec3, N)``):
        ``(N, 3, 3)`` NumPy or ``wp.array(mat33, N)``."""
        return self._public(self._jacobian, v, "vector field")

    def divergence(self, v):
        """Divergence of a vector field, one value per particle."""
        return self._public(self._divergence, v, "vector field")

    def curl(self, v):
        """Curl of a vector field: ``(N, 3)`` NumPy in 3D and the z component ``(N,)`` in 2D, or
        ``wp.array(vec3, N)`` for an internal-order ``wp.array`` (in 2D only z is non-zero)."""
        p = self.particles
        v, as_numpy = p.from_user(v, "vector field")
        out = self._curl(v)
        if not as_numpy:
            return p.to_user(out, False)
        c = p.to_original(out)
        return c[:, 2] if self.dim == 2 else c

    def _apply(self, f: wp.array, comp: int, out: wp.array | None = None) -> wp.array:
        f = self._scalar_field(f)
        p, nl = self.particles, self.neighbors
        col = self._col(comp, COMPONENT_NAMES[comp])
        out = wp.empty(p.n, dtype=p.dtype, device=p.device) if out is None else out
        vals = self._sell_weights()
        if vals is not None and comp == KS.VALUE:
            launch(KS.apply_value_sell, p.n,
                   [self._sell.slice_ptr, self._sell.cols, self._column(vals, col), self._column(self.Ws, col), f, out],
                   p.device)
        elif vals is not None:
            self._sell.apply(self._column(vals, col), f, out)
        else:
            w, ws = self._csr_column(col)
            launch(KS.apply_scalar, p.n, [nl.offsets, nl.indices, w, ws, int(comp != KS.VALUE), f, out], p.device)
        return out

    def _column(self, a: wp.array, col: int) -> wp.array:
        """``a[:, col]`` of a kept weight array: a contiguous 1D view (column-major storage). Kernels
        of 1D arrays only are the kind Warp's CPU code generator specializes for unit strides
        (``apply_scalar``, ``apply_value_sell``, ``apply_scalar_sell``). Made once per column and
        array (a view costs ~12 us of Python); :meth:`build` and :meth:`_settle_storage` drop them
        with the weights (a view keeps its array alive)."""
        key = (id(a), col)  # the view holds ``a``: no other array can take its id meanwhile
        if key not in self._col_views:
            self._col_views[key] = a[:, col]
        return self._col_views[key]

    def _csr_column(self, col: int) -> tuple[wp.array, wp.array]:
        return self._column(self._W, col), self._column(self.Ws, col)

    def uses_sell(self) -> bool:
        """Whether the weights are kept in, and read from, the SELL-32 layout."""
        return self.layout == "sell" or (self.layout == "auto" and self.particles.device.is_cuda)

    def _sell_weights(self):
        """SELL-32 copy of every weight column (made by :meth:`_settle_storage` after a build, or
        here on first use), as the ``(stored, ncomp)`` view of a column-major array (``[:, c]`` is
        one contiguous column; :meth:`apply`, :meth:`gradient`, :meth:`jacobian` and :meth:`rows`
        read it). None for the CSR path (also while a graph is being recorded and the copy is not
        made yet: making it reads the stored size back)."""
        if not self.uses_sell():
            return None
        if self._sell_w is not None or self.particles.device.is_capturing:
            return self._sell_w
        nl, lists = self.neighbors, (self.neighbors.n_builds, self.particles.n_reorders)
        if self._sell is None or self._sell_for != lists:
            self._sell, self._sell_for = SlicedEll(nl.offsets, nl.indices), lists
        self._sell_w = self._sell.all_values(self._W)
        return self._sell_w

    def rows(self) -> list:
        """``[offsets, slice_ptr, indices, W]``: how the fused model kernels (``kernels.transport``,
        ``levelset``, ``phasefield``) walk the neighbours with :func:`kernels.stencil.row_start`,
        from the SELL-32 copy when :meth:`uses_sell` (coalesced on GPUs), else the CSR lists with
        an empty ``slice_ptr``. Both give the same result to the bit."""
        nl = self.neighbors
        vals = self._sell_weights()
        if vals is None:
            return [nl.offsets, self._no_slices, nl.indices, self._W]
        return [nl.offsets, self._sell.slice_ptr, self._sell.cols, vals]

    def _gradient(self, f: wp.array, out: wp.array | None = None) -> wp.array:
        f = self._scalar_field(f)
        p = self.particles
        col = self._col(KS.GRAD_X, "gradient")
        out = wp.empty(p.n, dtype=p.x.dtype, device=p.device) if out is None else out  # every entry written
        launch(KS.apply_gradient, p.n, [*self.rows(), col, self.dim, f, out], p.device)
        return out

    def _hessian(self, f: wp.array) -> dict:
        return {COMPONENT_NAMES[c]: self._apply(f, c) for c in KINDS["hessian"][self.dim]}

    def _jacobian(self, v: wp.array) -> wp.array:
        p = self.particles
        v = self._vector_field(v)
        col = self._col(KS.GRAD_X, "gradient")
        m33 = wp.types.matrix(shape=(3, 3), dtype=p.dtype)
        out = wp.zeros(p.n, dtype=m33, device=p.device)
        launch(KS.apply_jacobian, p.n, [*self.rows(), col, self.dim, v, out], p.device)
        return out

    def _divergence(self, v: wp.array) -> wp.array:
        p = self.particles
        out = wp.empty(p.n, dtype=p.dtype, device=p.device)
        launch(KS.jacobian_divergence, p.n, [self._jacobian(v), self.dim, out], p.device)
        return out

    def _curl(self, v: wp.array) -> wp.array:
        p = self.particles
        out = wp.empty(p.n, dtype=p.x.dtype, device=p.device)
        launch(KS.jacobian_curl, p.n, [self._jacobian(v), out], p.device)
        return out


def _to_float64(x: wp.array) -> wp.array:
    out = wp.empty(x.shape[0], dtype=wp.vec3d, device=x.device)
    launch(KS.widen_vec3, x.shape[0], [x, out], x.device)
    return out


def _column_major(rows: int, ncomp: int, dtype, device, zero: bool = False) -> wp.array:
    """A ``(rows, ncomp)`` weight array stored column by column: the transposed view of a
    ``(ncomp, rows)`` array, indexed ``[k, c]`` like a row-major one by every kernel."""
    return (wp.zeros if zero else wp.empty)((ncomp, rows), dtype=dtype, device=device).transpose()


def _to_float32(a: wp.array) -> wp.array:
    out = _column_major(a.shape[0], a.shape[1], wp.float32, a.device)
    launch(KS.narrow_rows, a.shape[0], [a, out], a.device)
    return out


class SlicedEll:
    """The neighbour lists of fixed points in the sliced-ELL layout (SELL-32) for
    ``kernels.stencil.apply_scalar_sell``: coalesced index and weight loads on GPUs (on an H100
    0.15-0.5x the time of the CSR thread-per-row loop, `benchmarks/NOTES.md`), at the cost of
    padding each 32-row slice to its longest row (rows in hash-cell order have similar lengths,
    so the padding stays small: ``padding`` = stored / real entries). Built on the device from the
    CSR lists (one host read: the stored size); weights are added per column by :meth:`values`.

    Args:
        offsets, indices: CSR lists (Warp arrays, internal order, on one device).
    """

    def __init__(self, offsets: wp.array, indices: wp.array):
        dev = offsets.device
        n, c = offsets.shape[0] - 1, int(KS.SLICE)
        slices = -(-n // c)
        self.n, self.nnz, self.device = n, int(offsets[n:].numpy()[0]) if n else 0, dev
        if indices.shape[0] < self.nnz:
            raise InvalidInputError(f"the lists hold {self.nnz} pairs; got {indices.shape[0]} indices")
        self.offsets = offsets
        self.slice_ptr = wp.zeros(slices + 1, dtype=wp.int32, device=dev)
        sizes = wp.empty(slices, dtype=wp.int32, device=dev)
        launch(KS.sell_slice_sizes, slices, [offsets, n, sizes], dev)
        if slices:  # int64 total first: the int32 scan could wrap past 2^31 entries
            total = int(sizes.numpy().astype(np.int64).sum())
            if total >= 2**31:
                raise InvalidInputError(f"sliced-ELL layout needs {total} entries, past int32 indexing")
            wp.utils.array_scan(sizes, self.slice_ptr[1:], inclusive=True)
        else:
            total = 0
        self.stored = total
        self.padding = total / max(self.nnz, 1)
        self.cols = wp.empty(total, dtype=wp.int32, device=dev)
        launch(KS.sell_fill_cols, slices * c, [offsets, indices, n, self.slice_ptr, self.cols], dev)

    def values(self, W: wp.array, col: int = 0) -> wp.array:
        """Column ``col`` of CSR weights ``W`` (``(nnz, ncomp)``, or ``(nnz,)``) in this layout."""
        W2 = W.reshape((W.shape[0], 1)) if W.ndim == 1 else W
        if W2.shape[0] < self.nnz or not 0 <= col < W2.shape[1]:
            raise InvalidInputError(f"weights of shape {W.shape} and column {col} do not fit {self.nnz} pairs")
        return self.all_values(W2[:, col:col + 1])[:, 0]

    def all_values(self, W: wp.array) -> wp.array:
        """Every column of CSR weights ``W`` (``(nnz, ncomp)``) in this layout, as the
        ``(stored, ncomp)`` transposed view of a ``(ncomp, stored)`` array: ``[slot, c]`` indexes
        it like ``W``, and ``[:, c]`` is column ``c``, contiguous (what :meth:`apply` takes)."""
        if W.ndim != 2 or W.shape[0] < self.nnz:
            raise InvalidInputError(f"weights of shape {W.shape} do not fit {self.nnz} pairs")
        vals = wp.empty((W.shape[1], self.stored), dtype=W.dtype, device=self.device)
        launch(KS.sell_fill_all, -(-self.n // int(KS.SLICE)) * int(KS.SLICE),
               [self.offsets, W, self.n, self.slice_ptr, vals], self.device)
        return vals.transpose()

    def apply(self, vals: wp.array, f: wp.array, out: wp.array | None = None) -> wp.array:
        """``out_i = sum_k w_ik (f_{j_k} - f_i)`` (difference form) with weights ``vals``."""
        out = wp.empty_like(f) if out is None else out
        launch(KS.apply_scalar_sell, self.n, [self.slice_ptr, self.cols, vals, f, out], f.device)
        return out
