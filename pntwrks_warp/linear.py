"""Sparse linear solves on operator stencils: Poisson, Laplace, Helmholtz-type and pressure systems.

:func:`assemble` turns an operator's Laplacian stencil (plus boundary rows) into a
``warp.sparse.BsrMatrix``; :func:`solve` runs a ``warp.optim.linear`` Krylov solver on it and
checks the *true* residual; :func:`relax` is the explicit pseudo-time iteration of the original
Fortran solver, kept for comparison. Everything runs on the CPU and on CUDA with the same code.

Typical use (Dirichlet data ``g`` on boundary rows, source ``f`` inside)::

    op = OperatorGFDM(NeighborList(ps, 2.5 * h), ("gradient", "laplacian"))
    bc = np.flatnonzero(ps.tags.numpy() != 0)           # internal indices
    A = assemble(op, bc_rows=bc)                          # Dirichlet: a = 1, b = 0
    x, info = solve(A, rhs(f, bc, g))                     # f, g in internal order

Choice of method (measured on 2D GFDM Poisson matrices, jittered and scattered points, h = 0.02
and 0.01, Dirichlet or Dirichlet + one Neumann face, rtol 1e-10): GFDM / least-squares
Laplacians on irregular points are **not symmetric** (boundary rows break symmetry further),
and CG broke down (NaN) or diverged on all eight cases, CR made no progress. The default is
**BiCGSTAB with a Jacobi preconditioner**: it converged in all eight (90-270 iterations,
2 products each) and was the fastest, 2-4x ahead of GMRES. GMRES converged in all eight only
**left**-preconditioned (the default here): boundary rows (~1) and interior rows (~1/h^2)
differ in scale by 1e4, and right-preconditioned GMRES(50) stalled at a residual of 0.77 on
both h = 0.01 Neumann cases (GMRES(20) on every case). Use CG/CR for symmetric matrices,
e.g. a lattice 5-point Laplacian with the boundary eliminated.

**Multigrid.** Jacobi-BiCGSTAB iterations grow as about N^0.5 in 2D (160 -> 970 from 1e4 to 3e5
points). ``preconditioner="amg"`` (or a reusable ``make_preconditioner(A, "amg")``) is
smoothed-aggregation algebraic multigrid, one Jacobi-smoothed V-cycle per application
(:mod:`pntwrks_warp.amg`): 8-12 BiCGSTAB iterations from 1e4 to 1e6 points, N^0.09
(``benchmarks/bench_pressure.py``). BiCGSTAB (right-preconditioned, two V-cycles an iteration) is
its default too: GMRES(20) converged as well, in a similar time; CG and CR, which assume a
symmetric matrix and preconditioner, made no progress with it (no 1 % residual decrease in 1000
iterations on the 2D N = 1e5 matrix).

**The CPU fix.** As shipped, Warp 1.19's solvers compute every dot product with
``warp._src.optim.linear.TiledDot``, whose unbatched path launches ``num_blocks x 512``
CPU "threads" that each load and reduce a whole 512-element tile (CPU blocks run one thread
per tile), i.e. 512x redundant work: ~150 ms per 1e5-element dot. The batched path of the same
class (used when ``batch_offsets`` is given) reduces directly with ``batch_dot_kernel`` and
sets ``tile_size = 1`` on the CPU. Importing this module wraps ``TiledDot.__init__`` so that,
**on CPU devices only and only when no batch layout was given**, it passes
``batch_offsets = [0, max_length]``: one batch covering the whole array, which is the same
reduction mathematically (one subproblem, ``col()`` still returns one value per column) and
takes Warp's own direct path (``TiledDot.compute`` is wrapped too, only to move the batch end
if it is ever called with operands of another length, which the stock path allows). CUDA,
batched solves and every solver routine are untouched.
The wrapper is guarded: if ``TiledDot``'s signature or the batched kernel are missing, or a
first self-check against NumPy fails, the stock behaviour is kept and one warning is issued.
:func:`cpu_dot_hook` turns it off for a block (``with cpu_dot_hook(False): ...``).
"""

from __future__ import annotations

import contextlib
import functools
import inspect
import itertools
import math
import os
import threading
import time
import warnings
from dataclasses import dataclass, field

import numpy as np
import warp as wp
import warp.sparse as wsp
from warp.optim import linear as wl

from .errors import ConvergenceError, InvalidInputError, NonFiniteError
from .kernels import sparse as KSP
from .kernels import stencil as KS
from .runtime import _get_pool, cpu_threads, init, launch, resolve_device

__all__ = [
    "METHODS",
    "ConvergenceError",
    "RepeatedSolve",
    "SolveInfo",
    "assemble",
    "cpu_dot_hook",
    "cpu_dot_hook_status",
    "make_preconditioner",
    "relax",
    "rhs",
    "solve",
    "to_scipy",
]

METHODS = ("bicgstab", "gmres", "cg", "cr")


@dataclass
class SolveInfo:
    """What a solve did.

    Attributes:
        method, preconditioner: as used.
        iterations: iterations performed (GMRES: inner iterations, a multiple of ``restart``).
        maxiter: the iteration limit.
        solver_residual: the residual norm ``||r||`` the Warp solver reported (its recursively
            updated residual; absolute).
        residual: the **true** relative residual ``||b - A x|| / ||b||``, recomputed with
            ``warp.sparse.bsr_mv`` after the solve (``||b - A x||`` itself when ``b = 0``).
        residual_norm: ``||b - A x||``; b_norm: ``||b||``.
        tol: requested relative tolerance; converged: ``residual <= slack * tol``.
        time_s: wall time of the solve (solver set-up included, residual check excluded).
    """

    method: str
    preconditioner: str | None
    iterations: int
    maxiter: int
    solver_residual: float
    residual: float
    residual_norm: float
    b_norm: float
    tol: float
    converged: bool
    time_s: float = 0.0
    extra: dict = field(default_factory=dict)


# ---------------------------------------------------------------------------------------------
# the CPU dot-product hook


_hook_lock = threading.Lock()
_hook = {"installed": False, "enabled": True, "checked": False, "reason": None, "warned": False}
_HOOK_PARAMS = ("max_length", "scalar_type", "device", "batch_offsets", "max_batch_length")


def _warn_once(msg: str) -> None:
    if not _hook["warned"]:
        _hook["warned"] = True
        warnings.warn(f"pntwrks_warp.linear: {msg}; Warp's stock CPU dot products are used (slow)",
                      RuntimeWarning, stacklevel=3)


def _warp_solver_internals():
    """Warp's private solver module (``warp._src.optim.linear``, home of ``TiledDot``), or None
    if this Warp has moved it: the one place that names it, so tests reach it through here."""
    try:
        from warp._src.optim import linear as src
    except ImportError:
        return None
    return src


def _install_cpu_dot_hook() -> None:
    """Wrap ``TiledDot.__init__`` / ``compute`` (see the module docstring); idempotent."""
    src = _warp_solver_internals()

    with _hook_lock:
        if _hook["installed"]:
            return
        cls = getattr(src, "TiledDot", None)
        try:
            params = inspect.signature(cls.__init__).parameters
            missing = [p for p in _HOOK_PARAMS if p not in params]
            if missing:
                raise AttributeError(f"TiledDot.__init__ has no parameter(s) {', '.join(missing)}")
            if not hasattr(src, "batch_dot_kernel") or not callable(getattr(cls, "compute", None)):
                raise AttributeError("warp._src.optim.linear has no batch_dot_kernel / TiledDot.compute")
            dofs = getattr(src, "_dofs_per_entry", None) or (lambda t: wp.types.type_length(t))
        except (AttributeError, TypeError, ValueError) as exc:
            _hook["reason"] = f"Warp's solver internals changed ({exc})"
            _warn_once(_hook["reason"])
            return
        sig = inspect.signature(cls.__init__)
        orig_init, orig_compute = cls.__init__, cls.compute

        @functools.wraps(orig_init)
        def __init__(self, *args, **kwargs):
            bound = sig.bind(self, *args, **kwargs)
            bound.apply_defaults()
            a = bound.arguments
            dev = a["device"]
            if (_hook["enabled"] and _hook["reason"] is None and a["batch_offsets"] is None
                    and isinstance(dev, wp.Device) and dev.is_cpu and int(a["max_length"]) > 0):
                n = int(a["max_length"])
                if not _hook["checked"] and not _self_check(orig_init, a["scalar_type"], dev):
                    orig_init(*bound.args, **bound.kwargs)
                    return
                a["batch_offsets"] = wp.array([0, n], dtype=wp.int32, device=dev)
                a["max_batch_length"] = n
                orig_init(*bound.args, **bound.kwargs)
                self._pntwrks_offsets, self._pntwrks_length = a["batch_offsets"], n
                return
            orig_init(*bound.args, **bound.kwargs)

        @functools.wraps(orig_compute)
        def compute(self, a, b, col_offset=0):
            n = getattr(self, "_pntwrks_length", None)
            if n is not None:
                m = int(a.shape[-1]) * int(dofs(a.dtype))
                if m != n:  # shorter/longer operands than allocated for: move the batch end
                    self._pntwrks_offsets[1:2].fill_(m)
                    self._pntwrks_length = m
            return orig_compute(self, a, b, col_offset)

        __init__._pntwrks_hook = True
        cls.__init__, cls.compute = __init__, compute
        _hook["installed"] = True


def _self_check(orig_init, scalar_type, dev) -> bool:
    """Compare one hooked dot product with NumPy once (called under construction)."""
    _hook["checked"] = True
    try:
        src = _warp_solver_internals()
        v = np.linspace(-1.0, 2.0, 1031)
        a = wp.array(v, dtype=scalar_type, device=dev)
        td = object.__new__(src.TiledDot)
        orig_init(td, 1031, scalar_type, device=dev, max_column_count=1,
                  batch_offsets=wp.array([0, 1031], dtype=wp.int32, device=dev), max_batch_length=1031)
        td.compute(a, a)
        got = float(td.col(0).numpy()[0])
        want = float(v.astype(np.float32 if scalar_type == wp.float32 else np.float64) @ v)
        if not abs(got - want) <= 1e-4 * abs(want):
            raise ValueError(f"direct-path dot {got!r} != {want!r}")
        return True
    except Exception as exc:  # noqa: BLE001 - any failure means: keep Warp's stock path
        _hook["reason"] = f"the direct-reduction self-check failed ({exc})"
        _warn_once(_hook["reason"])
        return False


@contextlib.contextmanager
def cpu_dot_hook(enabled: bool = True):
    """Turn the CPU dot-product hook on or off inside a ``with`` block (process-wide flag,
    read when a solver allocates its state)."""
    with _hook_lock:
        old = _hook["enabled"]
        _hook["enabled"] = bool(enabled)
    try:
        yield
    finally:
        with _hook_lock:
            _hook["enabled"] = old


def cpu_dot_hook_status() -> dict:
    """``{"installed", "enabled", "reason"}``: whether the hook is active and, if not, why."""
    return {k: _hook[k] for k in ("installed", "enabled", "reason")}


init()
_install_cpu_dot_hook()


# ---------------------------------------------------------------------------------------------
# assembly


def _per_row(name: str, value, m: int) -> np.ndarray:
    v = np.asarray(value, dtype=np.float64)
    if v.ndim == 0:
        v = np.full(m, float(v))
    if v.shape != (m,):
        raise InvalidInputError(f"{name} must be a number or an array of one value per boundary row ({m}), "
                                f"got shape {v.shape}")
    if not np.all(np.isfinite(v)):
        raise InvalidInputError(f"{name} contains NaN or infinity")
    return v


def _rows_array(rows, n: int) -> np.ndarray:
    r = rows.numpy() if isinstance(rows, wp.array) else np.asarray(rows)
    if r.dtype == bool:
        if r.shape != (n,):
            raise InvalidInputError(f"a boolean bc_rows mask must have shape ({n},), got {r.shape}")
        r = np.flatnonzero(r)
    r = np.asarray(r).reshape(-1)
    if r.size and not np.issubdtype(r.dtype, np.integer):
        raise InvalidInputError(f"bc_rows must be integer (internal) indices, got dtype {r.dtype}")
    r = r.astype(np.int64)
    if r.size and (r.min() < 0 or r.max() >= n):
        raise InvalidInputError(f"bc_rows must lie in [0, {n}), got values in [{r.min()}, {r.max()}]")
    if np.unique(r).size != r.size:
        raise InvalidInputError("bc_rows contains duplicate rows")
    return r.astype(np.int32)


def _normals64(normals, p, device) -> wp.array:
    if normals is None:
        normals = p.normals
        if normals is None:
            raise InvalidInputError("Neumann/Robin rows (bc_b != 0) need normals: the particle set has none; pass "
                                    "normals=(N, dim) unit vectors in internal order")
    if isinstance(normals, wp.array):
        if normals.shape != (p.n,) or normals.dtype not in (wp.vec3f, wp.vec3d):
            raise InvalidInputError(f"normals must be wp.array(vec3, {p.n}) in internal order")
        if normals.dtype == wp.vec3d:
            return normals
        out = wp.empty(p.n, dtype=wp.vec3d, device=device)
        launch(KS.widen_vec3, p.n, [normals, out], device)
        return out
    nrm = np.asarray(normals, dtype=np.float64)
    if nrm.ndim != 2 or nrm.shape[0] != p.n or nrm.shape[1] not in (p.dim, 3):
        raise InvalidInputError(f"normals must have shape ({p.n}, {p.dim}) (internal order), got {nrm.shape}")
    pad = np.zeros((p.n, 3))
    pad[:, : nrm.shape[1]] = nrm
    return wp.array(pad, dtype=wp.vec3d, device=device)


def assemble(op, *, laplacian: float = 1.0, diagonal=0.0, bc_rows=None, bc_a=None, bc_b=None,
             normals=None, weights=None, _via: str = "csr") -> wsp.BsrMatrix:
    """The sparse matrix of ``laplacian * L + diagonal * I`` with boundary rows replaced.

    Interior row ``i``: ``laplacian * (Ws[i] e_i + sum_k W[k] e_{j_k}) + diagonal_i e_i`` with the
    float64 Laplacian weights of ``op`` (``op.weights64()``). Boundary row ``i``
    (``bc_rows``): the Robin row ``a_i u_i + b_i (n_i . grad u)_i`` with the operator's gradient
    weights; Dirichlet is ``a = 1, b = 0`` (the default), Neumann ``a = 0, b = 1``.

    Args:
        op: a built :class:`~pntwrks_warp.operators.base.Operator` with ``"laplacian"`` (and
            ``"gradient"`` where some ``bc_b != 0``).
        laplacian: factor of L (a number).
        diagonal: a number, or an array of N values (internal order), added on interior rows.
        bc_rows: internal indices of the boundary rows (integer array, or a boolean mask of N).
        bc_a, bc_b: numbers or arrays of one value per entry of ``bc_rows`` (default 1 and 0).
        normals: unit normals used by rows with ``b != 0``: per particle, internal order, as
            ``wp.array(vec3, N)`` or ``(N, dim)`` NumPy; default ``op.particles.normals``.
        weights: ``(W, Ws)`` float64 arrays laid out as ``op.weights64()`` to use instead of
            them (another Laplacian in the same columns, e.g. the Lagrangian model's SPH form).

    Returns:
        ``warp.sparse.BsrMatrix`` of float64 1x1 blocks, N x N, compact, columns sorted in each
        row, explicit zeros pruned (so a Dirichlet row holds its diagonal only).

    Built directly in CSR from the neighbour lists (``offsets[i] + i`` gives the row starts;
    a kernel writes each row, ``warp.sparse.bsr_compress`` sorts the rows natively): measured
    faster than writing triplets for ``bsr_from_triplets`` (see ``benchmarks/bench_poisson.py``).
    """
    from .operators.base import Operator

    if not isinstance(op, Operator):
        raise InvalidInputError(f"op must be an operator (OperatorGFDM, OperatorMLS, ...), got {type(op).__name__}")
    if op.Ws is None:
        raise InvalidInputError("the operator has no weights yet: call op.build()")
    if KS.LAPLACIAN not in op.columns:
        raise InvalidInputError(f"the operator was built for {', '.join(op.needs)}; assemble needs 'laplacian'")
    p, nl = op.particles, op.neighbors
    if op._built_for != (nl.n_builds, p.n_reorders):
        raise InvalidInputError("the operator's weights are older than its neighbour lists: call op.update()")
    dev, n, dim = p.device, p.n, p.dim
    lap = float(laplacian)
    if not math.isfinite(lap):
        raise InvalidInputError(f"laplacian must be a finite number, got {laplacian!r}")

    diag_rows = None
    if isinstance(diagonal, wp.array) or np.ndim(diagonal) > 0:
        d = diagonal.numpy() if isinstance(diagonal, wp.array) else np.asarray(diagonal, dtype=np.float64)
        if d.shape != (n,) or not np.all(np.isfinite(d)):
            raise InvalidInputError(f"diagonal must be a finite number or N = {n} finite values, got shape {d.shape}")
        diag_rows, diag_const = wp.array(d.astype(np.float64), dtype=wp.float64, device=dev), 0.0
    else:
        diag_const = float(diagonal)
        if not math.isfinite(diag_const):
            raise InvalidInputError(f"diagonal must be finite, got {diagonal!r}")

    rows = _rows_array(np.empty(0, np.int32) if bc_rows is None else bc_rows, n)
    m = rows.size
    a = _per_row("bc_a", 1.0 if bc_a is None else bc_a, m)
    b = _per_row("bc_b", 0.0 if bc_b is None else bc_b, m)
    is_bc = wp.zeros(n, dtype=wp.int32, device=dev)
    row_a = wp.zeros(n, dtype=wp.float64, device=dev)
    row_b = wp.zeros(n, dtype=wp.float64, device=dev)
    nrm = None
    cg = [0, 0, 0]
    if m:
        launch(KSP.scatter_bc, m, [wp.array(rows, dtype=wp.int32, device=dev), wp.array(a, dtype=wp.float64, device=dev),
                                   wp.array(b, dtype=wp.float64, device=dev), is_bc, row_a, row_b], dev)
        if np.any(b != 0.0):
            if KS.GRAD_X not in op.columns:
                raise InvalidInputError("Neumann/Robin rows (bc_b != 0) need the gradient: build the operator with "
                                        "needs including 'gradient'")
            nrm = _normals64(normals, p, dev)
            comps = (KS.GRAD_X, KS.GRAD_Y, KS.GRAD_Z)[:dim]
            cg = [op.columns[c] for c in comps] + [op.columns[comps[0]]] * (3 - dim)

    nnz = nl.nnz + n
    offsets = wp.empty(n + 1, dtype=wp.int32, device=dev)
    launch(KSP.offsets_with_diagonal, n + 1, [nl.offsets, offsets], dev)
    columns = wp.empty(nnz, dtype=wp.int32, device=dev)
    values = wp.empty(nnz, dtype=wp.float64, device=dev)
    W64, Ws64 = op.weights64() if weights is None else weights
    launch(KSP.assemble_rows, n,
           [nl.offsets, nl.indices, W64, Ws64, op.columns[KS.LAPLACIAN], cg[0], cg[1], cg[2], dim,
            wp.float64(lap), wp.float64(diag_const), diag_rows, is_bc, row_a, row_b, nrm, columns, values], dev)
    if _via == "triplets":
        rows_of = wp.empty(nnz, dtype=wp.int32, device=dev)
        launch(KSP.row_of_slot, n, [offsets, rows_of], dev)
        return wsp.bsr_from_triplets(n, n, rows_of, columns, values, prune_numerical_zeros=True)
    A = wsp.bsr_zeros(n, n, wp.float64, device=dev)
    A.offsets, A.columns, A.values, A.nnz = offsets, columns, values, nnz
    wsp.bsr_compress(A, prune_numerical_zeros=True, inplace=True)
    A.nnz_sync()
    return A


def rhs(f, bc_rows=None, g=0.0, device=None) -> wp.array:
    """Right-hand side: ``f`` (N values, internal order) with ``g`` written on ``bc_rows``.

    ``g`` is a number or one value per boundary row. Returns ``wp.array(float64, N)``.
    """
    if isinstance(f, wp.array):
        device = device or f.device
        f = f.numpy()
    v = np.array(f, dtype=np.float64).reshape(-1)
    if bc_rows is not None:
        rows = _rows_array(bc_rows, v.size)
        v[rows] = _per_row("g", g, rows.size)
    return wp.array(v, dtype=wp.float64, device=resolve_device(device))


def to_scipy(A: wsp.BsrMatrix):
    """The matrix as ``scipy.sparse.csr_matrix`` (float64); needs SciPy."""
    import scipy.sparse as sp

    if A.block_shape != (1, 1):
        raise InvalidInputError(f"to_scipy handles 1x1 blocks, got {A.block_shape}")
    nnz = A.nnz_sync()
    off = A.offsets.numpy()[: A.nrow + 1].astype(np.int64)
    if A.row_counts is not None:
        raise InvalidInputError("to_scipy needs a compact matrix (bsr_compress it first)")
    cols = A.columns.numpy()[:nnz]
    vals = A.values.numpy()[:nnz].reshape(-1).astype(np.float64)
    return sp.csr_matrix((vals, cols, off), shape=A.shape)


# ---------------------------------------------------------------------------------------------
# solve


def _as_vector(v, n: int, device, name: str) -> wp.array:
    if isinstance(v, wp.array):
        if v.shape != (n,) or v.dtype != wp.float64:
            raise InvalidInputError(f"{name} must be wp.array(float64, {n}), got {v.dtype.__name__} {v.shape}")
        if v.device != device:
            raise InvalidInputError(f"{name} is on {v.device}, the matrix on {device}")
        return v
    a = np.asarray(v, dtype=np.float64).reshape(-1)
    if a.shape != (n,):
        raise InvalidInputError(f"{name} must have {n} values, got {a.size}")
    return wp.array(a, dtype=wp.float64, device=device)


def _norm(v: wp.array) -> float:
    return math.sqrt(max(float(wp.utils.array_inner(v, v)), 0.0))


def true_residual(A: wsp.BsrMatrix, x: wp.array, b: wp.array, op=None) -> tuple[float, float]:
    """``(||b - A x||, ||b||)`` with ``warp.sparse.bsr_mv`` (:class:`_LongRowProduct` where ``A``
    has long rows on a GPU), or with ``op``, the GPU operator of ``A`` a caller already has."""
    r = wp.clone(b)
    if op is None:
        op = _device_operator(A) if A.device.is_cuda else A
    if op is A:
        wsp.bsr_mv(A, x, r, alpha=-1.0, beta=1.0)
    else:
        op.matvec(x, r, r, -1.0, 1.0)
    return _norm(r), _norm(b)


# entries: a row longer than this gets a block of threads on a GPU (_LongRowProduct); the environment's
# PNTWRKS_LONG_ROW = 0 keeps Warp's bsr_mv for every matrix (the benchmarks' before/after switch)
LONG_ROW = int(os.environ.get("PNTWRKS_LONG_ROW", "256"))

# device alias -> why its solves run without a CUDA graph; PNTWRKS_SOLVER_GRAPH = 0 in the environment: none do
# (a benchmark switch: Warp records a new graph for every solve, which a solve of a few iterations may not repay)
_NO_SOLVER_GRAPH: dict = {}
SOLVER_GRAPH = os.environ.get("PNTWRKS_SOLVER_GRAPH", "1") != "0"


def _may_record(dev) -> bool:
    """Whether a solve on ``dev`` may record a CUDA graph here (see :func:`solve`)."""
    return SOLVER_GRAPH and threading.current_thread() is threading.main_thread() and dev.alias not in _NO_SOLVER_GRAPH


def _is_capture_error(exc: BaseException) -> bool:
    """Warp's errors from beginning or ending a graph capture."""
    msg = str(exc)
    return "unknown stream" in msg or "capture" in msg.lower()


class _LongRowProduct:
    """``z = alpha A x + beta y`` for a matrix with a few rows longer than :data:`LONG_ROW`: the
    others one thread each (:func:`kernels.sparse.csr_mv`, skipping the long ones), the long ones
    one block each (:func:`kernels.sparse.csr_mv_long_rows`).

    Why: the pure-Neumann pressure systems are bordered (a last row of the N volumes), and one
    thread per row walks that dense row alone. On an H200 (``benchmarks/probe_long_rows.py``)
    ``bsr_mv`` took 0.79 ms on a 10,001-row Taylor-Green matrix and 3.19 ms on 40,001 rows,
    against 0.09 and 0.10 ms for the same matrices without the dense row: it was 85 % of each
    BiCGSTAB iteration of the Lagrangian projection (1.8 ms an iteration at 100^2)."""

    BLOCK = 256

    def __init__(self, A: wsp.BsrMatrix, rows: np.ndarray):
        self.A, self.n, self.dev = A, A.nrow, A.device
        self.rows = wp.array(rows.astype(np.int32), dtype=int, device=self.dev)
        self.work = None

    def __call__(self, x, y, z, alpha, beta):
        A = self.A
        if x.ptr == z.ptr:  # the product reads x while it writes z
            if self.work is None:
                self.work = wp.empty_like(x)
            wp.copy(self.work, x)
            x = self.work
        a, b = wp.float64(alpha), wp.float64(beta)
        wp.launch(KSP.csr_mv, dim=self.n, inputs=[0, A.offsets, A.columns, A.values, x, a, b, y, z, LONG_ROW],
                  device=self.dev)
        wp.launch_tiled(KSP.csr_mv_long_rows, dim=[self.rows.shape[0]],
                        inputs=[self.rows, A.offsets, A.columns, A.values, x, a, b, y, z],
                        block_dim=self.BLOCK, device=self.dev)


def _device_operator(A: wsp.BsrMatrix):
    """``A`` itself (Warp's ``bsr_mv``), or a LinearOperator with :class:`_LongRowProduct` when a
    row is longer than :data:`LONG_ROW` (the row lengths are read on the host: one copy of the
    offsets a solve)."""
    if LONG_ROW <= 0:
        return A
    lens = np.diff(A.offsets.numpy()[: A.nrow + 1])
    rows = np.flatnonzero(lens > LONG_ROW)
    if rows.size == 0:
        return A
    return wl.LinearOperator(A.shape, A.dtype, A.device, _LongRowProduct(A, rows))


_THREAD_MIN_NNZ = 500_000  # below this the CPU product runs on one thread (measured hand-off cost)


class _CsrProduct:
    """``z = alpha A x + beta y`` on the CPU, rows split over threads, from recorded launches.

    One recorded launch of :func:`kernels.sparse.csr_mv` per thread and per distinct
    ``(x, y, z, alpha, beta)`` (a solver cycles through a handful of buffer combinations), so a
    product costs a dict look-up and a replay instead of Warp's argument packing (~50-100 us a
    launch, paid once per chunk and per product before; it dominated at N = 1e4). The arrays
    of a cached entry are kept alive by the entry; at most ``_MAX`` entries, then plain packing.
    """

    _MAX = 32

    def __init__(self, A: wsp.BsrMatrix, threads: int):
        self.A, self.n, self.dev = A, A.nrow, A.device
        edges = np.linspace(0, self.n, max(1, threads) + 1).astype(np.int64)
        self.bounds = [(int(a), int(b)) for a, b in itertools.pairwise(edges) if b > a]
        self.pool = _get_pool(len(self.bounds)) if len(self.bounds) > 1 else None
        self.cache: dict = {}

    def _record(self, x, y, z, alpha, beta):
        A = self.A
        return [wp.launch(KSP.csr_mv, dim=b - a, inputs=[a, A.offsets, A.columns, A.values, x, wp.float64(alpha),
                                                          wp.float64(beta), y, z, 0], device=self.dev, record_cmd=True)
                for a, b in self.bounds]

    def __call__(self, x, y, z, alpha, beta):
        if x.ptr == z.ptr:  # aliasing: Warp's product handles it with a work buffer
            if y.ptr != z.ptr and beta != 0.0:
                wp.copy(src=y, dest=z)
            wsp.bsr_mv(self.A, x, z, alpha, beta)
            return
        key = (x.ptr, y.ptr, z.ptr, float(alpha), float(beta))
        entry = self.cache.get(key)
        if entry is None:
            entry = (self._record(x, y, z, alpha, beta), (x, y, z))
            if len(self.cache) < self._MAX:
                self.cache[key] = entry
        launches = entry[0]
        if self.pool is None:
            launches[0].launch()
            return
        futures = [self.pool.submit(cmd.launch) for cmd in launches[1:]]
        launches[0].launch()
        for f in futures:
            f.result()


def _threaded_operator(A: wsp.BsrMatrix, threads: int) -> wl.LinearOperator:
    """``A`` as a LinearOperator whose product runs on ``threads`` CPU threads."""
    return wl.LinearOperator(A.shape, A.dtype, A.device, _CsrProduct(A, threads))


class _NaNResidual(Exception):
    pass


class _Stopped(Exception):
    """The watch stopped a solve that diverged or stalled; ``args[0]`` says why."""


class _Watch:
    """Solver callback (host side, at each convergence check, every ``check_every`` iterations):

    - a NaN residual never meets the tolerance, so without this the solver would run to
      ``maxiter``: it stops with :class:`_NaNResidual`;
    - a residual ``diverge`` times the initial one (or ``||b||``, whichever is larger) stops it
      as diverging, and one that has not reached a new best (by 1 %) for ``stall`` iterations as
      stalled, both with :class:`_Stopped` (each of them would otherwise run to ``maxiter``: a 3D
      Poisson matrix with 64k rows and an ill-posed boundary ran for over 600 s);
    - ``progress(iteration, residual / ||b||)`` is called, if given.
    """

    def __init__(self, b_norm: float, diverge: float, stall: int, progress=None):
        self.b_norm, self.diverge, self.stall, self.progress = b_norm, diverge, stall, progress
        self.r0 = self.best = None
        self.best_it = 0
        self.history = []

    def __call__(self, iteration, residual, atol):
        if not math.isfinite(residual):
            raise _NaNResidual(iteration)
        self.history.append((int(iteration), float(residual)))
        if self.progress is not None:
            self.progress(int(iteration), residual / self.b_norm if self.b_norm > 0 else residual)
        if self.r0 is None:
            self.r0 = self.best = residual
            return
        if residual < 0.99 * self.best:
            self.best, self.best_it = residual, iteration
        scale = max(self.r0, self.b_norm)
        if residual > self.diverge * scale:
            raise _Stopped(f"diverging: the solver's residual grew to {residual / scale:.3e} x its start by iteration "
                           f"{iteration}")
        if iteration - self.best_it >= self.stall:
            raise _Stopped(f"stalled: no 1 % decrease of the solver's residual in {iteration - self.best_it} "
                           f"iterations (best {self.best / scale:.3e} x its start, at iteration {self.best_it})")


def _krylov(method: str, op, b, x, left_preconditioner, restart: int, **kw):
    """Warp's solver ``method`` on ``A x = b`` (``kw``: its tolerance, limit, preconditioner,
    checks and graph options; ``run=False``: its reusable state)."""
    if method == "cg":
        return wl.cg(op, b, x, **kw)
    if method == "cr":
        return wl.cr(op, b, x, **kw)
    if method == "bicgstab":
        return wl.bicgstab(op, b, x, is_left_preconditioner=bool(left_preconditioner), **kw)
    left = True if left_preconditioner is None else bool(left_preconditioner)
    return wl.gmres(op, b, x, restart=min(int(restart), int(kw["maxiter"])), is_left_preconditioner=left, **kw)


class RepeatedSolve:
    """Solves of one matrix ``A`` for right-hand sides written into one array ``b``, each
    warm-started from the last solution in ``x`` (a fixed-point projection's pressure system at
    every step), recorded once as a CUDA graph and replayed: Warp's Krylov loop with its
    device-side stop (``check_every = 0``: ``wp.capture_while``), then the true residual
    ``b - A x`` and the norms, so that a solve costs one graph launch and one host read.

    Why: :func:`solve` records Warp's loop anew at every call, reads the residual every
    ``check_every`` iterations and allocates the solver's buffers each time; on an H100 a
    Taylor-Green step at 32^2 points spent 5.1 ms in its solve of ~6 iterations
    (``benchmarks/profile_step.py``), the GPU idle. The loop has no host watch (a diverging or
    NaN solve runs to ``maxiter`` and is then reported, not stopped early).

    Stops at ``||r|| <= max(rtol ||b||, atol)`` (Warp's recursive residual); converged where the
    true residual is within ``slack`` times that. :meth:`__call__` returns ``None`` where no graph
    can serve (a CPU device, a thread other than the main one, a failed recording: the caller
    then uses :func:`solve`)."""

    def __init__(self, A: wsp.BsrMatrix, b: wp.array, x: wp.array, *, method: str = "bicgstab",
                 preconditioner="diag", rtol: float, atol: float, maxiter: int, restart: int = 50,
                 left_preconditioner: bool | None = None, slack: float = 10.0):
        self.A, self.b, self.x, self.dev = A, b, x, A.device
        self.method, self.rtol, self.atol, self.maxiter, self.slack = method, float(rtol), float(atol), int(maxiter), slack
        self.graph, self.state, self.error, self.loaded = None, None, None, False
        if not self.dev.is_cuda:
            return
        self.M, self.pre_name, self.extra = _preconditioner(A, preconditioner)
        self.op = _device_operator(A)
        self.r, self.x0 = wp.empty_like(b), wp.empty_like(x)
        self.out = wp.zeros(5, dtype=wp.float64, device=self.dev)
        self.state = _krylov(method, self.op, b, x, left_preconditioner, restart, tol=self.rtol, atol=self.atol,
                             maxiter=self.maxiter, M=self.M, check_every=0, callback=None, use_cuda_graph=True,
                             run=False)

    def _launches(self) -> None:
        """The solve and its report (recorded, or run directly the first time: loads the kernels)."""
        wp.copy(self.x0, self.x)
        it, r_norm_sq, _ = self.state()
        wp.copy(self.r, self.b)
        if self.op is self.A:
            wsp.bsr_mv(self.A, self.x, self.r, alpha=-1.0, beta=1.0)
        else:
            self.op.matvec(self.x, self.r, self.r, -1.0, 1.0)
        self.out.zero_()
        n = self.b.shape[0]
        wp.launch(KSP.add_squares, dim=n, inputs=[0, self.r, self.out, 0], device=self.dev)
        wp.launch(KSP.add_squares, dim=n, inputs=[0, self.b, self.out, 1], device=self.dev)
        wp.launch(KSP.solve_report, dim=1, inputs=[0, it, r_norm_sq, self.x, self.out], device=self.dev)

    def restore(self) -> None:
        """``x`` back to the warm start of the last solve (after one that did not converge)."""
        wp.copy(self.x, self.x0)

    def __call__(self) -> SolveInfo | None:
        if self.state is None or self.error is not None or not _may_record(self.dev):
            return None
        t0 = time.perf_counter()
        try:
            if self.graph is not None:
                wp.capture_launch(self.graph)
            elif not self.loaded:  # the first solve runs directly (Warp records its own loop)
                self._launches()
                self.loaded = True
            else:
                with wp.ScopedCapture(device=self.dev) as cap:
                    self._launches()
                self.graph = cap.graph
                wp.capture_launch(self.graph)
        except RuntimeError as exc:  # e.g. "unknown stream" (see solve)
            if not _is_capture_error(exc):
                raise
            self.error = str(exc)
            wp.synchronize_device(self.dev)
            return None
        rn2, bn2, it, res2, last = (float(v) for v in self.out.numpy())
        rn, bn = math.sqrt(max(rn2, 0.0)), math.sqrt(max(bn2, 0.0))
        rel = rn / bn if bn > 0 else rn
        goal = max(self.rtol * bn, self.atol)
        tol = goal / bn if bn > 0 else self.rtol
        extra = dict(self.extra, x_last=last, recorded=self.graph is not None)
        return SolveInfo(self.method, self.pre_name, int(it), self.maxiter, math.sqrt(max(res2, 0.0)), rel, rn, bn,
                         tol, bool(math.isfinite(rn) and rn <= self.slack * goal), time.perf_counter() - t0, extra)


def solve(A: wsp.BsrMatrix, b, x0=None, *, method: str = "bicgstab", preconditioner: str | None = "diag",
          tol: float = 1e-10, maxiter: int | None = None, restart: int = 50, check_every: int = 10,
          slack: float = 10.0, check: bool = True, threads: int | None = None, product: str = "csr",
          left_preconditioner: bool | None = None, diverge: float = 1e6, stall: int | None = None,
          progress=None):
    """Solve ``A x = b`` with a ``warp.optim.linear`` Krylov method, in float64.

    Args:
        A: square float64 ``BsrMatrix`` (e.g. from :func:`assemble`).
        b: right-hand side, ``wp.array(float64, N)`` or NumPy.
        x0: initial guess (copied; default zero).
        method: ``"bicgstab"`` (default: non-symmetric meshfree Laplacians), ``"gmres"``
            (restarted, ``restart`` inner iterations), ``"cg"`` / ``"cr"`` (symmetric matrices).
        preconditioner: ``"diag"`` (Jacobi, default), ``"amg"`` (smoothed-aggregation multigrid,
            built for this solve: its set-up time is in ``info.extra["amg_setup_s"]`` and
            ``info.time_s``), any other name ``warp.optim.linear.preconditioner`` accepts, None,
            or an object from :func:`make_preconditioner` (built once, reused).
        tol: relative tolerance on ``||b - A x|| / ||b||`` (Warp's ``atol`` is set to 0, so a small
            ``||b||`` does not loosen it).
        maxiter: iteration limit (default: Warp's, the system size).
        check_every: iterations between the solver's host-side convergence checks.
        slack: the solve counts as converged when the true relative residual is at most
            ``slack * tol`` (the recursive residual the solver stops on drifts a little from it).
        check: raise on failure (else return with ``info.converged = False``).
        threads: CPU threads for the matrix product (default: :func:`runtime.cpu_threads` from
            5e5 non-zeros up, one thread below).
        product: CPU matrix product: ``"csr"`` (default: :func:`kernels.sparse.csr_mv`, four
            partial sums a row, rows split over ``threads``, replayed launches) or ``"bsr_mv"``
            (``warp.sparse.bsr_mv``, one thread). CUDA uses ``bsr_mv``, or where a row is longer
            than :data:`LONG_ROW` (a bordered system) :class:`_LongRowProduct`.
        left_preconditioner: apply M on the left (GMRES default: True) or right (BiCGSTAB
            default). Boundary rows (~1) and interior rows (~1/h^2) differ in scale by 1e4 or
            more: right-preconditioned GMRES(20) stagnated at a residual of 0.8 on a 2D GFDM
            matrix where left-preconditioned GMRES(20) converged in 280 iterations.
        diverge: stop (ConvergenceError) once the solver's residual exceeds this multiple of its
            initial value or of ``||b||``, whichever is larger.
        stall: stop (ConvergenceError) after this many iterations without a 1 % decrease of the
            best residual so far (default 1000).
        progress: optional ``progress(iteration, relative_residual)``, called at each check.

    Returns:
        ``(x, info)``: ``wp.array(float64, N)`` and a :class:`SolveInfo` with the true residual.

    Raises:
        NonFiniteError: the solution or its residual is NaN/infinite.
        ConvergenceError: the true relative residual exceeds ``slack * tol``; the message names
            the method, iterations, both residuals and a likely cause.
        InvalidInputError: bad shapes, dtypes or options.
    """
    if not isinstance(A, wsp.BsrMatrix):
        raise InvalidInputError(f"A must be a warp.sparse.BsrMatrix, got {type(A).__name__}")
    if A.scalar_type != wp.float64 or A.block_shape != (1, 1) or A.nrow != A.ncol:
        raise InvalidInputError(f"A must be square with float64 1x1 blocks, got {A.shape} {A.block_shape} "
                                f"{A.scalar_type.__name__}")
    if method not in METHODS:
        raise InvalidInputError(f"method must be one of {', '.join(METHODS)}, got {method!r}")
    if not (tol > 0 and math.isfinite(tol)):
        raise InvalidInputError(f"tol must be a finite number > 0, got {tol!r}")
    if maxiter is not None and int(maxiter) < 1:
        raise InvalidInputError(f"maxiter must be >= 1, got {maxiter!r}")
    n, dev = A.nrow, A.device
    b = _as_vector(b, n, dev, "b")
    x = wp.zeros(n, dtype=wp.float64, device=dev) if x0 is None else wp.clone(_as_vector(x0, n, dev, "x0"))
    for name, v in (("b", b), ("x0", x)):
        if not math.isfinite(_norm(v)):
            raise NonFiniteError(f"{name} contains NaN or infinity")
    if threads is None:  # a thread hand-off costs ~0.1-0.2 ms: not worth it for small products
        nthreads = cpu_threads() if A.nnz >= _THREAD_MIN_NNZ else 1
    else:
        nthreads = max(1, int(threads))
    t0 = time.perf_counter()
    M, pre_name, extra = _preconditioner(A, preconditioner)
    if product not in ("csr", "bsr_mv"):
        raise InvalidInputError(f"product must be 'csr' or 'bsr_mv', got {product!r}")
    if dev.is_cpu:
        op = _threaded_operator(A, nthreads) if product == "csr" else A
    else:
        op = _device_operator(A)
    lim = int(maxiter) if maxiter is not None else n
    if not (diverge > 1 and math.isfinite(diverge)):
        raise InvalidInputError(f"diverge must be a finite number > 1, got {diverge!r}")
    stall_its = 1000 if stall is None else int(stall)
    if stall_its < 1:
        raise InvalidInputError(f"stall must be >= 1, got {stall!r}")
    # Warp records the iteration loop as a CUDA graph; two thread ranks of a decomposition
    # recording at once on one device broke it ("Warp error: unknown stream", H100): off the main
    # thread the loop runs its launches directly, and where recording fails on the main thread too
    # (seen after a decomposed artificial-compressibility run on thread ranks, H100) the solve goes
    # on without a graph, and so do the device's later solves.
    graph = _may_record(dev)

    def krylov(use_graph: bool):
        return _krylov(method, op, b, x, left_preconditioner, restart, tol=float(tol), atol=0.0, maxiter=lim, M=M,
                       check_every=int(check_every), callback=watch, use_cuda_graph=use_graph)

    stopped = None
    watch = _Watch(_norm(b), float(diverge), stall_its, progress)
    try:
        try:
            it, res, _ = krylov(graph)
        except RuntimeError as exc:
            if not (graph and _is_capture_error(exc)):
                raise
            _NO_SOLVER_GRAPH[dev.alias] = str(exc)
            warnings.warn(f"linear.solve: recording the solver loop as a CUDA graph failed on {dev.alias} ({exc}); this "
                          "and later solves on the device run without a graph", RuntimeWarning, stacklevel=2)
            wp.synchronize_device(dev)
            watch = _Watch(_norm(b), float(diverge), stall_its, progress)  # on from the iterate reached
            it, res, _ = krylov(False)
    except _Stopped as exc:
        stopped = str(exc.args[0])
        it, res = watch.history[-1]
    except _NaNResidual as exc:
        raise NonFiniteError(
            f"{method} produced a NaN or infinite residual by iteration {exc.args[0]} (likely cause: a singular "
            "matrix, a zero diagonal with the Jacobi preconditioner, or a breakdown of the method: try "
            "method='gmres')") from None
    wp.synchronize_device(dev)
    elapsed = time.perf_counter() - t0
    rn, bn = true_residual(A, x, b, op=None if dev.is_cpu else op)  # (the CPU checks with bsr_mv)
    rel = rn / bn if bn > 0 else rn
    if stopped:
        extra["stopped"] = stopped
    info = SolveInfo(method, pre_name, int(it), lim, float(res), rel, rn, bn, float(tol),
                     bool(rel <= slack * tol and stopped is None), elapsed, extra)
    if not math.isfinite(rn):
        raise NonFiniteError(
            f"{method} produced NaN or infinity after {it} iterations (likely cause: a singular matrix, a zero "
            "or NaN diagonal with the Jacobi preconditioner, a breakdown of the method, or a NaN in b)")
    if check and not info.converged:
        raise ConvergenceError(_failure_message(info), info)
    return x, info


def make_preconditioner(A: wsp.BsrMatrix, kind: str = "amg", **options):
    """A reusable preconditioner of ``A`` for :func:`solve` (``solve(A, b, preconditioner=M)``),
    so that a model solving with the same matrix every step builds it once.

    Args:
        A: the square float64 ``BsrMatrix`` to be solved with.
        kind: ``"amg"`` (smoothed-aggregation algebraic multigrid, one V-cycle per application:
            :class:`pntwrks_warp.amg.AMG`, ``options`` are its keyword arguments), or ``"diag"``
            and the other names of ``warp.optim.linear.preconditioner`` (no options).

    Returns:
        an :class:`~pntwrks_warp.amg.AMG` (its set-up time in ``.setup_s``, sizes in ``.stats()``)
        or a ``warp.optim.linear.LinearOperator``.

    The hierarchy holds the values of ``A`` when it was built: after the matrix changes, build a
    new one (an old one stays a valid but weaker preconditioner).
    """
    from .amg import AMG

    if not isinstance(A, wsp.BsrMatrix):
        raise InvalidInputError(f"A must be a warp.sparse.BsrMatrix, got {type(A).__name__}")
    if kind == "amg":
        return AMG(A, **options)
    if options:
        raise InvalidInputError(f"preconditioner {kind!r} takes no options, got {', '.join(options)}")
    try:
        return wl.preconditioner(A, kind)
    except ValueError as exc:
        raise InvalidInputError(f"unknown preconditioner {kind!r}: {exc}") from exc


def _preconditioner(A, preconditioner):
    """``(LinearOperator or None, name, extra info)`` for :func:`solve`."""
    from .amg import AMG

    if preconditioner in (None, "id"):
        return None, preconditioner, {}
    if isinstance(preconditioner, AMG):
        if preconditioner.n != A.nrow or preconditioner.device != A.device:
            raise InvalidInputError(f"the AMG preconditioner was built for {preconditioner.n} unknowns on "
                                    f"{preconditioner.device}, A has {A.nrow} on {A.device}")
        return preconditioner.operator, "amg", {}
    if isinstance(preconditioner, wl.LinearOperator):
        if tuple(preconditioner.shape) not in (A.shape, (A.nrow,)):  # Warp's diagonal ones report (n,)
            raise InvalidInputError(f"preconditioner shape {preconditioner.shape} != A's {A.shape}")
        return preconditioner, "operator", {}
    if not isinstance(preconditioner, str):
        raise InvalidInputError(f"preconditioner must be a name, an AMG or a LinearOperator, got "
                                f"{type(preconditioner).__name__}")
    M = make_preconditioner(A, preconditioner)
    if isinstance(M, AMG):
        return M.operator, "amg", {"amg_setup_s": M.setup_s, "amg_levels": len(M.levels)}
    return M, preconditioner, {}


def _failure_message(info: SolveInfo) -> str:
    msg = (f"{info.method} (preconditioner {info.preconditioner}) did not converge: true relative residual "
           f"||b - A x|| / ||b|| = {info.residual:.3e} after {info.iterations} iterations, tolerance {info.tol:.1e}")
    causes = []
    if info.extra.get("stopped"):
        msg += f" (stopped early, {info.extra['stopped']})"
    if info.iterations >= info.maxiter:
        causes.append(f"the iteration limit maxiter = {info.maxiter} was reached: raise maxiter")
    if info.solver_residual <= info.tol * max(info.b_norm, 1e-300) * 1.0001:
        causes.append(f"the solver's own residual ({info.solver_residual:.3e}) met the tolerance, the true one did "
                      "not: its recursive residual drifted (ill-conditioned matrix)")
    if info.method in ("cg", "cr"):
        causes.append("CG and CR need a symmetric matrix; meshfree Laplacians are not symmetric: use "
                      "method='bicgstab' or 'gmres'")
    elif info.method == "gmres":
        causes.append("a larger restart (Krylov subspace) may help")
    else:
        causes.append("BiCGSTAB may break down or stagnate: try method='gmres' with a large restart")
    causes.append("a matrix without Dirichlet rows (pure Neumann) is singular, and one whose boundary points have "
                  "no boundary condition is ill-posed")
    return msg + "; " + "; ".join(causes)


# ---------------------------------------------------------------------------------------------
# explicit pseudo-time relaxation


def relax(op, b, x0=None, *, bc_rows=None, bc_a=None, bc_b=None, normals=None, laplacian: float = 1.0,
          diagonal=0.0, dt_factor: float = 0.9, tol: float = 1e-8, maxiter: int = 200_000,
          check_every: int = 50, check: bool = True, A: wsp.BsrMatrix | None = None):
    """Explicit pseudo-time relaxation, as in the original Fortran solver.

    Interior rows: ``x_i <- x_i + tau ((A x)_i - b_i)`` with ``A = laplacian L + diagonal I`` (for
    Poisson, ``x <- x + tau (L x - f)``); boundary rows are re-imposed every sweep by solving the
    row for ``x_i`` with its neighbours' current values (Dirichlet: ``x_i = g_i``). The step is
    ``tau = dt_factor / max_i (|A_ii| + sum_k |A_ik|)`` over interior rows (Gershgorin; for
    ``A = L``, ``max |Ws_i| + sum_k |W_k|``), with the sign that makes the iteration decay for
    ``laplacian > 0``. Jacobi-style (double buffered), so the result does not depend on threads.

    Args:
        op, bc_rows, bc_a, bc_b, normals, laplacian, diagonal: as for :func:`assemble` (or pass
            the assembled matrix as ``A``, with the same ``bc_rows``).
        b, x0: right-hand side (boundary values on boundary rows) and start (default 0).
        dt_factor: safety factor of the step (stable below about 1; 0.9 by default).
        tol: stop when ``||b - A x|| / ||b|| <= tol`` (checked every ``check_every`` sweeps).
        maxiter: sweep limit.

    Returns:
        ``(x, info)``: the iterate and a :class:`SolveInfo` (``info.iterations`` = sweeps,
        ``info.extra["tau"]``). Raises :class:`ConvergenceError` at ``maxiter`` (with
        ``check``) and :class:`NonFiniteError` if the iteration blows up.

    It needs ``O(N^(2/dim))`` sweeps -- the point is comparison, not speed.
    """
    if A is None:
        A = assemble(op, laplacian=laplacian, diagonal=diagonal, bc_rows=bc_rows, bc_a=bc_a, bc_b=bc_b,
                     normals=normals)
    elif not isinstance(A, wsp.BsrMatrix):
        raise InvalidInputError(f"A must be a warp.sparse.BsrMatrix, got {type(A).__name__}")
    rows = _rows_array(np.empty(0, np.int32) if bc_rows is None else bc_rows, A.nrow)
    flag = np.zeros(A.nrow, np.int32)
    flag[rows] = 1
    is_bc = wp.array(flag, dtype=wp.int32, device=A.device)
    if not (dt_factor > 0 and math.isfinite(dt_factor)):
        raise InvalidInputError(f"dt_factor must be a finite number > 0, got {dt_factor!r}")
    n, dev = A.nrow, A.device
    b = _as_vector(b, n, dev, "b")
    x = wp.zeros(n, dtype=wp.float64, device=dev) if x0 is None else wp.clone(_as_vector(x0, n, dev, "x0"))
    x_new = wp.clone(x)
    diag = wsp.bsr_get_diag(A)
    gmax = wp.zeros(1, dtype=wp.float64, device=dev)
    launch(KSP.row_abs_sum_max, n, [A.offsets, A.values, is_bc, gmax], dev)
    g = float(gmax.numpy()[0])
    if not g > 0:
        raise InvalidInputError("relax: the interior rows are all zero (nothing to relax)")
    tau = dt_factor / g
    sign = 1.0 if float(laplacian) > 0 else -1.0
    step = wp.float64(sign * tau)
    t0 = time.perf_counter()
    bn = _norm(b)
    it, rel, rn = 0, float("inf"), float("inf")
    while it < maxiter:
        sweeps = min(check_every, maxiter - it)
        for _ in range(sweeps):
            launch(KSP.relax_sweep, n, [A.offsets, A.columns, A.values, diag, is_bc, b, step, x, x_new], dev)
            x, x_new = x_new, x
        it += sweeps
        rn, _ = true_residual(A, x, b)
        rel = rn / bn if bn > 0 else rn
        if not math.isfinite(rel):
            raise NonFiniteError(f"relax blew up after {it} sweeps (tau = {tau:.3e}): lower dt_factor "
                                 f"({dt_factor}), or the interior operator is not dissipative")
        if rel <= tol:
            break
    info = SolveInfo("relax", None, it, int(maxiter), rn, rel, rn, bn, float(tol), bool(rel <= tol),
                     time.perf_counter() - t0, {"tau": tau, "dt_factor": dt_factor})
    if check and not info.converged:
        raise ConvergenceError(f"relax did not converge: relative residual {rel:.3e} after {it} sweeps (tolerance "
                               f"{tol:.1e}, tau = {tau:.3e}): raise maxiter -- the pseudo-time iteration needs "
                               "O(N^(2/dim)) sweeps; a Krylov solve() is the fast path", info)
    return x, info
