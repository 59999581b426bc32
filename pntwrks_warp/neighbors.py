"""Fixed-radius neighbour lists in CSR layout, built from ``wp.HashGrid`` or from a cell list of
our own (``grid``; "auto" takes the cell list on either device, :class:`CellGrid`).

Build, two methods of the same kernels (``method``; "auto" picks per device):

- ``one_pass`` (CPU): one query pass writes each row into a padded buffer (counting past its
  capacity, so an overflow is retried once with the true maximum) -> ``warp.utils.array_scan`` of
  the row lengths -> compaction into CSR. One query instead of two: 1.7x faster on the CPU.
  One host read (the pair count and the overflow word together).
- ``two_pass`` (CUDA): a count pass, the scan, a fill pass straight into CSR. On an H100 it was
  1.8x faster at 1e6 points in 3D (the padded rows cost more memory traffic than a second query
  costs arithmetic) and needs no padded buffer (1.8x the lists' memory). Two host reads: the
  pair count, and the fill's check flag after the build's last launch (so the host issues the
  reorder while the fill runs).

Periodic axes reuse the grid's own modulo wrap-around: grid coordinates are scaled on each
periodic axis so that its period spans a whole number of cells, making a wrapped cell exactly the
periodic image; distances are then taken with the minimum-image convention.

Moving points: lists hold every pair within ``radius + skin`` and are rebuilt by :meth:`update`
only once some point moved more than ``skin / 2`` since the last build (Verlet skin), so
consumers filter pairs by the true radius.

Sync-free updates (``update(sync=False)``, for CUDA graphs of whole steps): the skin test runs on
the device and sets a flag that ``wp.capture_if`` turns into a rebuild (a conditional graph node
on CUDA). That rebuild writes into buffers sized once (a total capacity of ``capacity_margin`` x the pairs
of the last host build, and row slots for ``one_pass``), scans with :class:`FixedScan` (CUB's
scan allocates, which a conditional body may not), reorders the particles in place, and counts
itself on the device, so no step reads anything back. Overflows and NaN positions set bits
of ``flags``; :meth:`check` (once per output frame, say) raises on them and brings the host's
counters up to date.
"""

from __future__ import annotations

import math
import numbers
import os
import warnings

import numpy as np
import warp as wp

from .errors import (
    InvalidInputError,
    NeighborError,
    NeighborOverflowError,
    NonFiniteError,
    TooFewNeighborsError,
)
from .kernels import cells as KC
from .kernels import neighbors as K
from .kernels.flags import FLAG_NEIGHBOR_OVERFLOW, FLAG_NONFINITE
from .particles import ParticleSet, _numbers
from .runtime import launch, launch_tiled, scalar
from .scan import FixedScan

__all__ = ["NeighborList"]

_EPS = 1e-6  # relative margin of the grid query over the list radius (rounding at cell faces)
_MAX_CELLS = 1 << 26
_INT32_MAX = (1 << 31) - 1


_MAX_CELL_COORD = 1 << 30  # cell coordinates are int32 in the grid kernels (wp.HashGrid's too)
# a build warns past both: more than 1024 neighbours per point on average (no stencil needs that
# many) and more than 2**24 pairs (64 MiB of indices; small global-support fits stay quiet)
_CROWDED, _CROWDED_PAIRS = 1024, 1 << 24


def _pair_budget(device) -> int:
    """Most pairs a list may hold: ``PNTWRKS_MAX_PAIRS`` if set, else the device's memory / 16 B
    (a pair's 4-byte index, and room for what operators keep per pair), and never past int32."""
    env = os.environ.get("PNTWRKS_MAX_PAIRS")
    if env is not None:
        try:
            budget = int(env)
        except ValueError:
            budget = 0
        if budget <= 0:
            raise InvalidInputError(f"PNTWRKS_MAX_PAIRS must be a whole number > 0, got {env!r}")
        return min(budget, _INT32_MAX)
    dev = wp.get_device(device)
    if dev.is_cuda:
        memory = int(dev.total_memory)
    else:
        try:
            memory = os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
        except (ValueError, OSError, AttributeError):
            memory = 16 << 30
    return min(memory // 16, _INT32_MAX)


def _real(name: str, value) -> float:
    """``value`` as a float if it is a real number (not a bool, string or None), else InvalidInputError."""
    if isinstance(value, np.ndarray) and value.ndim == 0:
        value = value.item()
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real):
        raise InvalidInputError(f"{name} must be a real number, got {value!r} ({type(value).__name__})")
    return float(value)


def _flag(name: str, value) -> bool:
    if not isinstance(value, (bool, np.bool_)):
        raise InvalidInputError(f"{name} must be True or False, got {value!r} ({type(value).__name__})")
    return bool(value)


_METHODS = ("auto", "one_pass", "two_pass")


def _padded_budget() -> int:
    """Largest padded buffer (entries) before ``one_pass`` falls back to two passes."""
    return int(os.environ.get("PNTWRKS_PADDED_ENTRIES", 1 << 30))


def _choice(value: str, choices: tuple, variable: str, what: str) -> str:
    """``value``, or for ``auto`` the environment ``variable`` if set, checked against ``choices``
    (the error names the variable when the value came from it); may still be ``auto``."""
    where = ""
    if value == "auto":
        value, where = os.environ.get(variable, "auto"), f" (from {variable})"
    if value not in choices:
        raise InvalidInputError(f"neighbour {what} must be one of {', '.join(choices)}, got {value!r}{where}")
    return value


def _resolve_method(method: str, device) -> str:
    """``auto``: PNTWRKS_NEIGHBOR_METHOD if set, else two passes on CUDA and one on the CPU."""
    method = _choice(method, _METHODS, "PNTWRKS_NEIGHBOR_METHOD", "method")
    if method == "auto":
        method = "two_pass" if wp.get_device(device).is_cuda else "one_pass"
    return method


_GRIDS = ("auto", "hash", "cells")


def _resolve_grid(grid: str) -> str:
    """``auto``: PNTWRKS_NEIGHBOR_GRID if set, else the cell list on either device. Its builds
    (cells of r/2) took 0.79-0.96x the hash grid's on the CPU here, and on an H200 0.75-1.0x at
    1e6-1.6e7 points (1.07-1.11x at 1e5, about 1.3 ms either way), and a recorded moving step
    builds it inside its conditional body: 0.61x (2D) / 0.79x (3D) the time per step (NOTES)."""
    grid = _choice(grid, _GRIDS, "PNTWRKS_NEIGHBOR_GRID", "grid")
    return "cells" if grid == "auto" else grid


class CellGrid:
    """Points sorted by the cells of the hash grid, with every buffer made once for ``n`` points
    (``kernels.cells``): the grid of ``NeighborList(grid="cells")``, which a recorded sync-free
    rebuild can build inside its conditional graph body (``wp.HashGrid.build`` cannot go there).

    Attributes: ``ids`` (point of each sorted slot; the first ``n`` entries), ``xs`` (its
    position at the build), ``first`` (lower bound of each cell in the sorted keys,
    ``ncells + 1``), ``dims``, ``inv_w``.
    """

    def __init__(self, n: int, dims: tuple, w: float, dtype, device):
        self.n, self.dims, self.w, self.device = int(n), wp.vec3i(*dims), float(w), device
        self.ncells = int(np.prod(dims))
        self.inv_w = scalar(dtype, 1.0 / w)
        # radix_sort_pairs needs room for twice the keys
        self.keys = wp.empty(2 * max(self.n, 1), dtype=wp.int32, device=device)
        self.ids = wp.empty(2 * max(self.n, 1), dtype=wp.int32, device=device)
        self.xs = wp.empty(self.n, dtype=wp.vec3d if dtype == wp.float64 else wp.vec3f, device=device)
        self.first = wp.zeros(self.ncells + 1, dtype=wp.int32, device=device)

    def build(self, q: wp.array, x: wp.array) -> None:
        """Sort the points of grid coordinates ``q`` (positions ``x``) by cell (stable), find each
        cell's range and copy the positions into cell order."""
        n, dev = self.n, self.device
        launch(KC.cell_keys, n, [q, self.inv_w, self.dims, self.keys, self.ids], dev)
        if n > 1:
            wp.utils.radix_sort_pairs(self.keys, self.ids, n)
        launch(KC.cell_bounds, n + 1, [self.keys, n, self.ncells, self.first], dev)
        launch(KC.sorted_positions, n, [self.ids, x, self.xs], dev)

    def source(self) -> list:
        """The grid arguments of ``query_fill_cells``."""
        return [self.first, self.ids, self.xs, self.dims, self.inv_w]


class NeighborList:
    """CSR neighbour lists of a :class:`ParticleSet` within a support radius.

    Row ``i`` (internal order) lists ``indices[offsets[i]:offsets[i+1]]``: every ``j != i``
    (``j == i`` too with ``include_self``) with ``|x_j - x_i| <= radius + skin`` at the last
    build, minimum image on periodic axes. Row order within a row is the grid's cell order.

    Args:
        particles: the set; with ``reorder=True`` each build permutes it into hash-cell order
            (``particles.perm`` keeps the original indices).
        radius: support radius r [m].
        skin: Verlet skin [m]; lists hold pairs within ``radius + skin``.
        min_neighbors: require at least this many neighbours within ``radius`` for every
            particle, else :class:`TooFewNeighborsError` (0 disables the check).
        include_self: list ``i`` in its own row.
        reorder: sort particles by hash cell at each build (memory coherence).
        capacity_margin: sync-free updates keep a total capacity of this many times the pairs of
            the last host build, and (``one_pass``) row slots this many times its largest row (>= 1).
        method: ``one_pass``, ``two_pass`` or ``auto`` (see the module notes).
        grid: ``hash`` (``wp.HashGrid``), ``cells`` (:class:`CellGrid`: the hash grid's cells,
            ``cell_split`` times finer, from Warp's radix sort into fixed buffers; a recorded
            sync-free rebuild builds it inside its conditional body instead of at every step) or
            ``auto`` (see :func:`_resolve_grid`).
        cell_split: ``grid="cells"`` only: cells per list radius along each axis. A query walks
            ``(2 k + 1)^(dim - 1)`` contiguous ranges covering ``(2 k + 1) / k`` radii per axis
            instead of 3, so fewer distance tests (3D: 0.58x at k = 2) for more ranges. Rows
            hold the same neighbours; their order within a row follows the finer cells.

    Memory: a build or query that would hold more pairs than ``PNTWRKS_MAX_PAIRS`` (default: the
    device's memory / 16 B, at most int32) raises :class:`NeighborOverflowError` naming the count,
    before the lists are allocated; one above 1024 neighbours per point and 2**24 pairs (duplicate
    points, a radius far above the spacing) warns with the count. Radii whose cells would overflow
    int32 coordinates, or that the positions' precision cannot resolve, are refused.

    Attributes:
        offsets: ``wp.array(int32, N + 1)``; indices: ``wp.array(int32, nnz)``;
        counts: ``wp.array(int32, N)`` row lengths; n_builds: number of builds so far.
    """

    def __init__(
        self,
        particles: ParticleSet,
        radius: float,
        *,
        skin: float = 0.0,
        min_neighbors: int = 0,
        include_self: bool = False,
        reorder: bool = True,
        build: bool = True,
        capacity_margin: float = 1.5,
        method: str = "auto",
        grid: str = "auto",
        cell_split: int = 2,
    ):
        if not (isinstance(particles, ParticleSet)):
            raise InvalidInputError(f"particles must be a ParticleSet, got {type(particles).__name__}")
        radius, skin = _real("radius", radius), _real("skin", skin)
        if not (math.isfinite(radius) and radius > 0):
            raise InvalidInputError(f"radius must be a finite number > 0, got {radius}")
        if not (math.isfinite(skin) and skin >= 0):
            raise InvalidInputError(f"skin must be a finite number >= 0, got {skin}")
        capacity_margin = _real("capacity_margin", capacity_margin)
        if not (math.isfinite(capacity_margin) and capacity_margin >= 1.0):
            raise InvalidInputError(f"capacity_margin must be a finite number >= 1, got {capacity_margin}")
        if isinstance(min_neighbors, (bool, np.bool_)) or not isinstance(min_neighbors, (int, np.integer)):
            raise InvalidInputError(f"min_neighbors must be a whole number, got {min_neighbors!r} "
                                    f"({type(min_neighbors).__name__})")
        if min_neighbors < 0:
            raise InvalidInputError(f"min_neighbors must be >= 0, got {min_neighbors}")
        self.particles = particles
        self.radius = radius
        self.skin = skin
        self.min_neighbors = int(min_neighbors)
        self.include_self = _flag("include_self", include_self)
        self.reorder = _flag("reorder", reorder)
        build = _flag("build", build)
        self.device = particles.device
        self.dtype = particles.dtype
        self._check_scale()
        self.method = _resolve_method(method, self.device)
        self.grid = _resolve_grid(grid)
        if isinstance(cell_split, bool) or not isinstance(cell_split, (int, np.integer)) or not 1 <= cell_split <= 4:
            raise InvalidInputError(f"cell_split must be an integer from 1 to 4, got {cell_split!r}")
        self.cell_split = int(cell_split)
        self._cells = None
        self.n_builds = 0
        self._cap = 0
        self._padded = None
        self._grid = None
        self._grid_numbering_stale = False
        self._grid_dims = None
        self._q = None
        self._x_build = None
        self._no_renumber = wp.empty(0, dtype=wp.int32, device=self.device)  # query_fill's "no renumbering"
        self.capacity_margin = float(capacity_margin)
        self._dev = None  # buffers of sync-free updates (see _reserve_device_updates)
        self._fill_pending = False  # a two-pass fill's flag not read yet (_check_fill)
        self._disp = wp.zeros(1, dtype=self.dtype, device=self.device)  # the host-synced skin test's word
        self.flags = wp.zeros(1, dtype=wp.int32, device=self.device)
        # callables run after every build (host, sync-free: inside a graph's rebuild node, and a
        # restart's restored rows), e.g. a model's pass over the new rows; launches only, no host read
        self.on_build: list = []
        self._setup_geometry()
        if build:
            self.build()

    # ------------------------------------------------------------------ geometry
    @property
    def list_radius(self) -> float:
        return self.radius + self.skin

    def _check_scale(self):
        """The list radius against the domain and the precision: its square must be finite, the
        grid's cell coordinates must fit int32, and positions must resolve it."""
        dom, r = self.particles.domain, self.list_radius
        fin = np.finfo(np.float64 if self.dtype == wp.float64 else np.float32)
        what = f"radius {self.radius:g}" + (f" + skin {self.skin:g}" if self.skin else "")
        if not r < math.sqrt(float(fin.max)) / 2:
            raise InvalidInputError(f"{what} is too large for {fin.dtype} (its square overflows)")
        ext = float(dom.extent3().max())
        if ext / r >= _MAX_CELL_COORD:
            raise InvalidInputError(
                f"{what} is {ext / r:.3g} times smaller than the domain (extent {ext:g}): grid cell "
                "coordinates would overflow int32; use a larger radius or a smaller domain")
        big = max(abs(v) for v in (*dom.lo, *dom.hi))
        step = float(np.spacing(fin.dtype.type(big)))
        if r < 8 * step:
            raise InvalidInputError(
                f"{what} is below the resolution of {fin.dtype} positions in this domain (coordinates up to "
                f"{big:g} are {step:g} apart): use float64 or a larger radius")

    def _check_pairs(self, nnz: int, m: int, r: float, self_query: bool) -> None:
        """Refuse lists past the pair budget and warn about crowded ones, before allocating them."""
        budget = _pair_budget(self.device)
        mean = nnz / max(m, 1)
        if nnz > budget:
            raise NeighborOverflowError(
                f"{nnz} neighbour pairs for {m} points ({mean:.0f} per point) within {r:g} exceed the budget of "
                f"{budget} pairs (PNTWRKS_MAX_PAIRS; default the device's memory / 16 B): duplicate points, or a "
                "radius much larger than the spacing?")
        if self_query and mean > _CROWDED and nnz > _CROWDED_PAIRS:
            warnings.warn(
                f"NeighborList: {nnz} pairs for {m} points, {mean:.0f} per point (radius + skin {r:g}; "
                f"{4 * nnz / 2**20:.0f} MiB of indices): no stencil needs that many; duplicate points, or a radius "
                "much larger than the spacing?", RuntimeWarning, stacklevel=4)

    def _setup_geometry(self):
        """Cell width, per-axis scale (periodic axes) and grid dimensions."""
        dom = self.particles.domain
        # Cell width = list radius measured fastest (27 cells visited; r/2 and r/3 were 1.4x, 2x slower).
        w = self.list_radius * (1.0 + _EPS)
        period = dom.period3()
        extent = dom.extent3()
        scale = np.ones(3)
        dims = [1, 1, 1]  # Python ints: their product must not wrap (points far apart, tiny radius)
        for a in range(self.particles.dim):
            if period[a] > 0:
                ncell = int(math.floor(period[a] / w))
                if period[a] < 3.0 * self.list_radius:
                    raise InvalidInputError(
                        f"periodic axis {'xyz'[a]} has length {period[a]:g}, shorter than 3 x the list radius "
                        f"{self.list_radius:g} (radius + skin): use a smaller radius/skin or a longer period"
                    )
                scale[a] = ncell * w / period[a]
                dims[a] = ncell
            else:
                dims[a] = max(1, int(math.ceil(extent[a] / w)) + 1)
        # Cap the cell count for sparse sets in huge boxes; the hash wrap-around keeps it correct.
        free = [a for a in range(3) if period[a] == 0 and dims[a] > 1]
        while math.prod(dims) > _MAX_CELLS and free:
            a = max(free, key=lambda k: dims[k])
            dims[a] = max(3, dims[a] // 2)
            if dims[a] == 3:
                free.remove(a)
        self._w = w
        self._scale = scale
        self._period = period
        v3 = wp.vec3d if self.dtype == wp.float64 else wp.vec3f
        self._v3 = v3
        self._lo_wp = v3(*dom.lo3())
        self._period_wp = v3(*period)
        self._scale_wp = v3(*scale)
        dims = tuple(int(d) for d in dims)
        if self._grid_dims != dims:  # the grid (hash or cells) is made for these dims at its next build
            self._grid, self._grid_dims = None, dims

    def _build_grid(self):
        """Grid of the current positions; the grid coordinates ``_q`` keep their array (sync-free
        rebuilds need a fixed address)."""
        x = self.particles.x
        if self._q is None or self._q.shape != x.shape:
            self._q = wp.empty_like(x)
        q = self._grid_coords(x, self._q)
        if self.grid == "hash":
            if self._grid is None:
                self._grid = wp.HashGrid(*self._grid_dims, device=self.device, dtype=self.dtype)
            self._grid.build(q, self._w)
            return
        # k cells per hash-grid cell along each axis that has more than one: the same scaled
        # coordinates, so periodic axes still hold whole cells; k = 1 past the cell budget
        k = self.cell_split
        dims = tuple(d * k if d > 1 else 1 for d in self._grid_dims)
        if np.prod(dims) > _MAX_CELLS:
            k, dims = 1, self._grid_dims
        c = self._cells
        if c is None or (c.n, tuple(c.dims), c.w) != (x.shape[0], dims, self._w / k):
            self._cells = CellGrid(x.shape[0], dims, self._w / k, self.dtype, self.device)
        self._cells.build(q, x)

    def _cell_order(self, order: wp.array, rank: wp.array) -> None:
        """``order`` = the points in cell order of the current grid, ``rank`` its inverse."""
        n = self.particles.n
        if self.grid == "hash":
            launch(K.cell_order_and_rank, n, [self._grid.id, order, rank], self.device)
        else:
            launch(KC.order_and_rank, n, [self._cells.ids, order, rank], self.device)

    def _grid_coords(self, x: wp.array, q: wp.array | None = None) -> wp.array:
        q = wp.empty_like(x) if q is None else q
        launch(K.grid_coordinates, x.shape[0], [x, self._lo_wp, self._period_wp, self._scale_wp, q], self.device)
        return q

    # ------------------------------------------------------------------ build
    def build(self) -> None:
        """Rebuild the lists (and reorder the particles, if asked) from the current positions.

        New arrays replace the old ones, so a CUDA graph captured before must be captured again.
        """
        if self._dev is not None:
            self.check()  # flags of earlier sync-free updates, before the build clears them
            self._dev = None
        p = self.particles
        n = p.n
        self._build_grid()
        order = None
        if self.reorder and n > 1:
            # one grid: the lists are written in hash-cell numbering (query_fill's renumber) from
            # the grid of the unsorted points, then the points are sorted to match
            order, rank = (wp.empty(n, dtype=wp.int32, device=self.device) for _ in range(2))
            self._cell_order(order, rank)
        self.offsets, self.indices, self.counts = self._query(p.x, self._q, self.list_radius, self_query=True,
                                                              renumber=None if order is None else rank,
                                                              check=False)
        if order is not None:
            p.reorder(order)
        self._grid_numbering_stale = order is not None  # the grid numbers the points the unsorted way
        # The padded rows were 1.8x the CSR lists' memory (3D, 53 neighbours: 400 of 620 B per
        # particle); a rebuild allocates them again (cheap from CUDA's pool). Sync-free updates
        # keep their own.
        self._padded = None
        self._x_build = wp.clone(p.x)
        self._after_build()
        self._check_fill()  # the build's one host read with two_pass after the nnz (all launched)
        self.n_builds += 1
        if self.min_neighbors > 0:
            self._check_min_neighbors()

    def _query(self, xq: wp.array, qq: wp.array, r: float, self_query: bool, window: float | None = None,
               renumber: wp.array | None = None, check: bool = True):
        """CSR lists of the particles within ``r`` of query points ``xq`` (grid coordinates ``qq``);
        ``window`` is the grid search radius (default ``r``, plus the rounding margin); ``renumber``
        (self queries): rows and neighbours written at ``renumber[i]`` instead of ``i``."""
        m = xq.shape[0]
        dev = self.device
        counts = wp.empty(m, dtype=wp.int32, device=dev)
        # the offsets, then the fill's overflow word: one host read after the scan gives both
        buf = wp.zeros(m + 2, dtype=wp.int32, device=dev)
        offsets, overflow = buf[: m + 1], buf[m + 1 :]
        common = self._query_args(xq, qq, r, self_query, window, renumber=renumber)
        if m == 0:
            return offsets, wp.empty(0, dtype=wp.int32, device=dev), counts
        cap = self._cap or self._estimate_cap()
        if self.method == "one_pass" and m * cap <= min(_padded_budget(), _INT32_MAX):
            # Point queries keep their own buffer: the lists' one is reserved by sync-free updates.
            name = "_padded" if self_query else "_padded_query"
            for attempt in range(2):
                if getattr(self, name, None) is None or getattr(self, name).shape[0] < m * cap:
                    setattr(self, name, wp.empty(m * cap, dtype=wp.int32, device=dev))
                padded = getattr(self, name)
                launch(self._fill, m, [*common, 0, cap, offsets, counts, padded, overflow], dev)
                wp.utils.array_scan(counts, offsets[1:], inclusive=True)
                nnz, flag = (int(v) for v in buf[m:].numpy())
                if attempt == 0:  # every pair is counted, even past the row capacity
                    self._check_pairs(self._checked_total(nnz), m, r, self_query)
                if not flag:
                    break
                # Overflow: the kernel counted every neighbour, so the retry cannot overflow.
                cap = int(counts.numpy().max())
                cap = cap + cap // 8 + 4
                overflow.zero_()
                if m * cap > min(_padded_budget(), _INT32_MAX):
                    return self._query_two_pass(common, m, counts, offsets, check)
            if self_query:
                self._cap = cap
            indices = wp.empty(self._checked_total(nnz), dtype=wp.int32, device=dev)
            launch(K.compact_rows, m, [cap, padded, offsets, indices], dev)
            return offsets, indices, counts
        return self._query_two_pass(common, m, counts, offsets, check, r, self_query)

    def _query_args(self, xq, qq, r: float, self_query: bool, window: float | None = None, renumber=None) -> list:
        """``query_fill``'s arguments up to ``csr_mode``."""
        r2 = scalar(self.dtype, r * r)
        rq = scalar(self.dtype, (r if window is None else window) * (1.0 + _EPS))
        renumber = self._no_renumber if renumber is None else renumber
        src = [wp.uint64(self._grid.id)] if self.grid == "hash" else self._cells.source()
        return [*src, int(self_query), int(self_query and not self.include_self), xq, qq,
                self.particles.x, r2, rq, self._period_wp, renumber]

    @property
    def _fill(self):
        """The query kernel of this list's grid (same arguments after the grid's)."""
        return K.query_fill if self.grid == "hash" else KC.query_fill_cells

    def _query_two_pass(self, common, m, counts, offsets, check: bool = True, r: float | None = None,
                        self_query: bool = False):
        """Count pass, scan, fill pass: the ``two_pass`` method, and ``one_pass`` past the padded
        budget. ``check=False`` leaves the fill's flag for :meth:`_check_fill` (``build`` reads it
        after its last launch, so the host issues the reorder while the fill runs). ``r`` and
        ``self_query`` are for :meth:`_check_pairs` (``r=None``: checked already)."""
        dev = self.device
        dummy = wp.empty(1, dtype=wp.int32, device=dev)
        self.flags.zero_()
        launch(self._fill, m, [*common, 0, 0, offsets, counts, dummy, self.flags], dev)
        wp.utils.array_scan(counts, offsets[1:], inclusive=True)
        nnz = self._total(offsets, m)
        if r is not None:
            self._check_pairs(nnz, m, r, self_query)
        indices = wp.empty(nnz, dtype=wp.int32, device=dev)
        launch(self._fill, m, [*common, 1, 0, offsets, counts, indices, self.flags], dev)
        self._fill_pending = True
        if check:
            self._check_fill()
        return offsets, indices, counts

    def _check_fill(self) -> None:
        """The two-pass fill's flag: rows must not change between the count and fill passes."""
        if self._fill_pending:
            self._fill_pending = False
            if self.flags.numpy()[0]:
                raise NeighborOverflowError("neighbour rows changed between the count and fill passes")

    def _total(self, offsets: wp.array, m: int) -> int:
        return self._checked_total(int(offsets[m : m + 1].numpy()[0]))

    @staticmethod
    def _checked_total(nnz: int) -> int:
        if nnz < 0:
            raise NeighborOverflowError(
                f"more than {_INT32_MAX} neighbour pairs: int32 offsets overflow; use a smaller radius or fewer points"
            )
        return nnz

    def _estimate_cap(self) -> int:
        """Padded row capacity from the mean density in the domain box (one retry fixes a miss)."""
        p = self.particles
        r = self.list_radius
        ext = np.maximum(p.domain.extent3()[: p.dim], r)
        # the ball's share of the box as a product of ratios <= 1: no overflow for any radius
        mean = p.n * (math.pi if p.dim == 2 else 4.0 / 3.0 * math.pi) * float(np.prod(r / ext))
        return int(min(p.n, 1.5 * mean + 16))

    # ------------------------------------------------------------------ moving points
    def max_displacement(self) -> float:
        """Largest displacement [m] of any particle since the last build (minimum image)."""
        self._disp.zero_()
        self._displacement_sq(self._disp)
        return math.sqrt(float(self._disp.numpy()[0]))

    def _displacement_sq(self, out: wp.array) -> None:
        """``out[0] = max(out[0], max_i |x_i - x_build_i|^2)`` (minimum image), one launch
        (capturable in a recorded step)."""
        p = self.particles
        blocks = -(-p.n // K.DISP_BLOCK)
        if blocks:
            launch_tiled(K.displacement_max, blocks, [p.x, self._x_build, self._period_wp, out], self.device)

    @property
    def sync_free(self) -> bool:
        """True once an ``update(sync=False)`` has reserved the device-side rebuild buffers (until
        the next host :meth:`build`): the lists may then have been rebuilt on the device without
        the host knowing, and their errors wait for :meth:`check`."""
        return self._dev is not None

    def update(self, sync: bool = True) -> bool | None:
        """Rebuild if some particle moved more than half the skin since the last build.

        Args:
            sync: False runs the skin test and the rebuild on the device (capturable in a CUDA
                graph, which then reads nothing back; outside a graph ``wp.capture_if`` reads
                the rebuild flag); errors surface at :meth:`check`.
        Returns:
            True if the lists were rebuilt; None with ``sync=False`` (the host does not know).
        """
        if self._x_build is None or self._x_build.shape[0] != self.particles.n:
            self.build()
            return True
        if not sync:
            self._update_on_device()
            return None
        if self.skin > 0:
            moved = self.max_displacement()
            if not math.isfinite(moved):
                raise NonFiniteError(
                    "particle positions became NaN or infinite since the last neighbour build "
                    "(likely cause: a time step beyond the stability limit, or a NaN velocity)"
                )
            if moved <= 0.5 * self.skin:
                return False
        self.build()
        return True

    def _reserve_device_updates(self):
        """Size the buffers of sync-free rebuilds from the last host build (host reads, once)."""
        if self._dev is not None and self._dev["n"] == self.particles.n:
            return
        p, dev = self.particles, self.device
        nnz = self._total(self.offsets, p.n)
        capacity = int(math.ceil(self.capacity_margin * nnz)) + 64
        cap = 0
        if self.method == "one_pass":
            longest = int(self.counts.numpy().max()) if p.n else 0
            cap = max(self._cap, int(math.ceil(self.capacity_margin * longest)) + 1)
        if p.n * cap > min(_padded_budget(), _INT32_MAX) or capacity > _INT32_MAX:
            raise NeighborOverflowError(
                f"sync-free neighbour updates need {p.n} x {cap} padded entries and {capacity} pairs, past the "
                "padded-buffer budget (PNTWRKS_PADDED_ENTRIES) or int32 indexing; use update(sync=True)"
            )
        if cap and (self._padded is None or self._padded.shape[0] < p.n * cap):
            self._padded = wp.empty(p.n * cap, dtype=wp.int32, device=dev)
        indices = wp.empty(capacity, dtype=wp.int32, device=dev)
        wp.copy(indices, self.indices, count=nnz)
        self.indices = indices
        self._dev = {
            "n": p.n, "cap": cap, "capacity": capacity, "nnz_host": nnz,
            "scan": FixedScan(p.n, dev),
            "disp": wp.zeros(1, dtype=self.dtype, device=dev),
            "rebuild": wp.zeros(1, dtype=wp.int32, device=dev),
            "order": wp.empty(p.n, dtype=wp.int32, device=dev),
            "rank": wp.empty(p.n, dtype=wp.int32, device=dev),
            "builds": wp.zeros(1, dtype=wp.int32, device=dev),
        }
        if self.reorder:
            p.reserve_scratch()
        self._displacement_sq(self._dev["disp"])  # loads the skin test's module before any capture

    def _update_on_device(self):
        self._reserve_device_updates()
        d = self._dev
        if self.skin == 0:
            self._build_grid()
            self._rebuild_from_grid()
            return
        d["disp"].zero_()
        self._displacement_sq(d["disp"])
        wp.launch(K.skin_exceeded, dim=1, inputs=[d["disp"], scalar(self.dtype, 0.25 * self.skin**2), d["rebuild"],
                  self.flags], device=self.device)
        if wp.get_device(self.device).is_capturing and self.grid == "hash":
            # The hash grid's build cannot be recorded in a conditional body: CUDA refuses to
            # instantiate the graph (benchmarks/probe_graphs.py). So a recorded step builds the
            # grid at every step, and the body works from it (grid="cells" builds in the body).
            self._build_grid()
            wp.capture_if(d["rebuild"], on_true=self._rebuild_from_grid)
        else:  # outside a graph capture_if reads the flag on the host: the grid only when needed
            wp.capture_if(d["rebuild"], on_true=lambda: (self._build_grid(), self._rebuild_from_grid()))

    def _rebuild_from_grid(self):
        """:meth:`build` from a grid of the current positions, into the reserved buffers: fixed
        addresses, no allocation, no host read, no grid build. With ``reorder`` the lists are
        written in hash-cell numbering (``query_fill``'s ``renumber``) from the grid of the
        unsorted points, then the points are sorted in place: one grid build instead of two.
        Overflows are flagged for :meth:`check`; the lists stay in bounds meanwhile (short rows)."""
        d, p, dev = self._dev, self.particles, self.device
        n, cap, capacity = p.n, d["cap"], d["capacity"]
        renumber = None
        if self.reorder and n > 1:
            self._cell_order(d["order"], d["rank"])
            renumber = d["rank"]
        common = self._query_args(p.x, self._q, self.list_radius, True, renumber=renumber)
        out = self._padded if cap else self.indices  # one_pass: padded rows; two_pass: a count pass
        launch(self._fill, n, [*common, 0, cap, self.offsets, self.counts, out, self.flags], dev)
        if cap:
            launch(K.clip_counts, n, [cap, self.counts], dev)
        d["scan"](self.counts, self.offsets[1:])
        wp.launch(K.capacity_check, dim=1, inputs=[self.offsets, n, capacity, self.flags], device=dev)
        launch(K.clamp_offsets, n, [capacity, self.offsets], dev)
        if cap:
            launch(K.compact_rows_capped, n, [cap, self._padded, self.offsets, capacity, self.indices], dev)
        else:  # the fill pass writes each row up to its (clamped) offsets
            launch(self._fill, n, [*common, 1, 0, self.offsets, self.counts, self.indices, self.flags], dev)
        if renumber is not None:
            p.reorder(d["order"], in_place=True)
        wp.copy(self._x_build, p.x)
        self._after_build()
        wp.launch(K.tick, dim=1, inputs=[d["builds"]], device=dev)

    def _after_build(self) -> None:
        for f in self.on_build:
            f()

    def check(self) -> int:
        """After sync-free updates: raise on what the device flagged, bring ``n_builds`` and the
        particles' ``perm`` up to date, and re-check ``min_neighbors`` if a rebuild happened.

        Returns:
            the number of sync-free rebuilds since the last check.
        """
        if self._dev is None:
            return 0
        word = int(self.flags.numpy()[0])
        d = self._dev
        builds = int(d["builds"].numpy()[0])
        d["builds"].zero_()
        self.n_builds += builds
        self.particles.reordered_on_device(builds if self.reorder else 0)
        if word:
            self.flags.zero_()  # reported once: a build() after catching the error starts clean
        if word & FLAG_NEIGHBOR_OVERFLOW:
            raise NeighborOverflowError(
                f"a sync-free neighbour rebuild overflowed its buffers ({d['capacity']} pairs in all"
                + (f", {d['cap']} entries per row" if d["cap"] else "")
                + f", from capacity_margin = {self.capacity_margin:g} x the last host build's "
                f"{d['nnz_host']} pairs): the lists, and anything computed from them since the last check, are "
                "incomplete; use a larger capacity_margin or update(sync=True)"
            )
        if word & FLAG_NONFINITE:
            raise NonFiniteError(
                "particle positions became NaN or infinite since the last check (seen by the skin test; likely "
                "cause: a time step beyond the stability limit, or a NaN velocity)"
            )
        if builds and self.min_neighbors > 0:
            self._check_min_neighbors()
        return builds

    # ------------------------------------------------------------------ queries and checks
    def query(self, points) -> tuple[wp.array, wp.array]:
        """CSR lists (offsets, indices) of the particles within ``radius`` of arbitrary points.

        Args:
            points: ``(M, dim)`` NumPy array or ``wp.array(vec3, M)`` of query points.
        Returns:
            ``offsets (M + 1,)`` and ``indices`` into the particles' internal order.
        """
        if self._x_build is None:
            raise NeighborError("the neighbour list has not been built yet")
        xq = self._as_vec3(points)
        self.check()  # pending flags of sync-free updates first: the query clears the word
        # after a reorder the grid numbers points the old way; the cell list reads positions of
        # its own build, so it is made from the current ones
        if self._dev is not None or self._grid_numbering_stale or self.grid == "cells":
            self._build_grid()
            self._grid_numbering_stale = False
        # The hash grid holds positions of the last build (or newer); particles moved at most skin/2 since.
        offsets, indices, _ = self._query(
            xq, self._grid_coords(xq), self.radius, self_query=False, window=self.radius + 0.5 * self.skin
        )
        return offsets, indices

    def _as_vec3(self, points) -> wp.array:
        if isinstance(points, wp.array):
            if points.dtype != self._v3 or points.device != self.device:
                raise InvalidInputError(f"query points must be wp.array({self._v3.__name__}) on {self.device}")
            return points
        pts = _numbers("query points", points)  # real, finite: else InvalidInputError
        if pts.ndim != 2 or pts.shape[1] != self.particles.dim:
            raise InvalidInputError(f"query points must have shape (M, {self.particles.dim}), got {pts.shape}")
        pad = np.zeros((pts.shape[0], 3))
        pad[:, : pts.shape[1]] = pts
        return wp.array(pad, dtype=self._v3, device=self.device)

    def counts_within(self, radius: float | None = None) -> wp.array:
        """Row lengths counting only pairs within ``radius`` (default: the support radius)."""
        r = self.radius if radius is None else _real("radius", radius)
        if not (math.isfinite(r) and r >= 0):
            raise InvalidInputError(f"radius must be a finite number >= 0, got {r}")
        out = wp.empty(self.particles.n, dtype=wp.int32, device=self.device)
        launch(
            K.count_within,
            self.particles.n,
            [self.offsets, self.indices, self.particles.x, self.particles.x, scalar(self.dtype, r * r),
             self._period_wp, out],
            self.device,
        )
        return out

    def _check_min_neighbors(self):
        k = self.min_neighbors
        counts = (self.counts_within() if self.skin > 0 else self.counts).numpy()
        bad = np.flatnonzero(counts < k)
        if bad.size == 0:
            return
        p = self.particles
        orig = np.sort(p.perm[bad])
        need = self._radius_for(bad, k)
        listed = ", ".join(str(i) for i in orig[:20]) + (" ..." if bad.size > 20 else "")
        fix = (f"a support radius of at least {need:.6g} (now {self.radius:.6g}) gives every particle {k}"
               if need is not None else f"no radius gives {k} neighbours (the set has {p.n} particles)")
        raise TooFewNeighborsError(
            f"{bad.size} of {p.n} particles have fewer than {k} neighbours within radius {self.radius:.6g} "
            f"(fewest: {int(counts[bad].min())}); original indices: {listed}; {fix}",
            particles=orig,
            required=k,
            suggested_radius=need or float("nan"),
        )

    def _radius_for(self, rows: np.ndarray, k: int) -> float | None:
        """Smallest radius giving each of ``rows`` at least ``k`` neighbours (exact k-th distance),
        from lists of a doubling radius; None if no radius below the period limit does."""
        p = self.particles
        if p.n - (0 if self.include_self else 1) < k:
            return None
        kk = k if self.include_self else k + 1  # probe rows of these points hold the point itself
        rows_wp = wp.array(rows.astype(np.int32), dtype=wp.int32, device=self.device)
        xq = wp.empty(rows.size, dtype=self._v3, device=self.device)
        wp.copy(xq, p.x[rows_wp])
        x = p.x.numpy().astype(np.float64)
        r = 2.0 * self.radius
        diag = float(np.linalg.norm(p.domain.extent3())) + self.radius
        while True:
            try:
                probe = NeighborList(p, r, include_self=self.include_self, reorder=False, build=False)
            except InvalidInputError:  # radius past a third of a period
                return None
            probe._build_grid()
            off, idx, _ = probe._query(xq, probe._grid_coords(xq), r, self_query=False)
            off, idx = off.numpy(), idx.numpy()
            if np.all(np.diff(off) >= kk) or r > diag:
                break
            r *= 2.0
        if not np.all(np.diff(off) >= kk):
            return None
        d = x[idx] - np.repeat(x[rows], np.diff(off), axis=0)
        for a in range(3):
            if self._period[a] > 0:
                d[:, a] -= self._period[a] * np.round(d[:, a] / self._period[a])
        dist = np.sqrt((d * d).sum(axis=1))
        kth = max(float(np.partition(dist[off[i] : off[i + 1]], kk - 1)[kk - 1]) for i in range(rows.size))
        return kth * (1.0 + 1e-6)

    # ------------------------------------------------------------------ restart
    def restart_rows(self) -> dict:
        """The lists as they stand, for a bit-exact restart of moving particles: the positions of
        the last build (``x_build``, the skin test's reference) and the rows (``offsets``,
        ``indices``), copies in the internal order."""
        nnz = int(self.offsets.numpy()[-1])
        return {"x_build": self._x_build.numpy().copy(), "offsets": self.offsets.numpy().copy(),
                "indices": self.indices.numpy()[:nnz].copy()}

    def restore_rows(self, arrays: dict, n_builds: int) -> None:
        """Undo :meth:`restart_rows` on the set in its saved order: build from ``x_build`` (the
        grid and buffers; with ``reorder`` the caller checks that the order stood), then the saved
        rows themselves, since a build may order a row's neighbours differently and sums in another
        order differ in the last bits. The particles are left at ``x_build``."""
        p = self.particles
        p.x.assign(arrays["x_build"])
        self.build()
        self.n_builds = int(n_builds)
        offsets = np.asarray(arrays["offsets"], dtype=np.int32)
        self.offsets = wp.array(offsets, dtype=wp.int32, device=p.device)
        self.indices = wp.array(np.asarray(arrays["indices"], dtype=np.int32), dtype=wp.int32, device=p.device)
        self.counts = wp.array(np.diff(offsets).astype(np.int32), dtype=wp.int32, device=p.device)
        self._after_build()

    # ------------------------------------------------------------------ export
    def to_numpy(self, original: bool = True) -> tuple[np.ndarray, np.ndarray]:
        """``(offsets, indices)``; with ``original`` rows and indices use the caller's order."""
        off = self.offsets.numpy().astype(np.int64)
        idx = self.indices.numpy().astype(np.int64)
        if not original:
            return off, idx
        perm = self.particles.perm
        inv = np.empty_like(perm)
        inv[perm] = np.arange(perm.size)
        counts = np.diff(off)[inv]  # row of original particle a is internal row inv[a]
        new_off = np.zeros_like(off)
        np.cumsum(counts, out=new_off[1:])
        starts = off[inv]
        take = np.repeat(starts - new_off[:-1], counts) + np.arange(new_off[-1])
        return new_off, perm[idx[take]]

    @property
    def nnz(self) -> int:
        """Number of stored pairs (after sync-free updates ``indices`` is a larger buffer: one host read)."""
        if self._dev is None:
            return self.indices.shape[0]
        return self._total(self.offsets, self.particles.n)
