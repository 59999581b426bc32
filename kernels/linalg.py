"""Small dense linear solves per particle: stencil weights of least-squares, GFDM and RBF-FD.

Two solvers, both callable from any kernel where thread ``i`` owns its system:

* :func:`make_spd_solver` — Cholesky ``A = L L^T`` of a fixed-size SPD moment matrix held in
  registers (``n`` = 2, 3, 5, 6, 9, 10 are linear/quadratic bases in 2D/3D without/with the
  constant term; any ``n`` works, loops are fully unrolled up to Warp's ``max_unroll`` = 16).
  Factor once, solve for as many right-hand sides as the stencil needs.
* :func:`lu_solve_inplace` — LU with partial pivoting of a variable-size (n up to ~100)
  indefinite system, e.g. the RBF-FD saddle point ``[[Phi, P], [P^T, 0]]``, in a global-memory
  workspace because such systems don't fit registers.

Failure is reported, never hidden: both return ``ok = False`` for a singular or badly
conditioned matrix and stay finite, and callers set ``FLAG_SINGULAR`` in the flags word
(``wp.atomic_or(flags, 0, FLAG_SINGULAR)``), as :func:`make_solve_spd_batch` and
:func:`solve_lu_batch` do.

Measured CPU times (Warp 1.19, float64, one thread, 2-core shared machine, single runs after a
warm-up launch, factor + one solve per system, via the batch kernels below):

==========================  =========
1e5 SPD 5x5                  ~8 ms
1e5 SPD 9x9                  ~22 ms
1e4 LU 30x30, 1 rhs           ~25 ms
==========================  =========
"""

import functools
from typing import Any

import warp as wp

from .common import overload_float
from .flags import FLAG_SINGULAR

# Pivot tolerance relative to the largest diagonal (SPD) or largest entry (LU): ~450 ulp in
# float64 (the brief's 1e-13); float32 uses the same margin in its own epsilon, so an exactly
# singular matrix whose rounded pivot lands a few ulp above zero is still caught.
SPD_TOL = {wp.float32: 1.0e-5, wp.float64: 1.0e-13}
LU_TOL = SPD_TOL


class SpdSolver:
    """The ``@wp.func`` s of one (n, dtype, tol), from :func:`make_spd_solver`.

    Attributes:
        n, dtype, tol: the system size, the Warp scalar type and the pivot tolerance.
        mat, vec: ``wp.types.matrix(shape=(n, n), dtype)`` and ``wp.types.vector(n, dtype)``.
        factor: ``factor(A: mat) -> (L: mat, ok: bool)``; only the lower triangle of ``A`` is
            read and ``L`` is lower triangular.
        solve: ``solve(L: mat, b: vec) -> vec``, ``x = L^-T L^-1 b`` (one call per rhs).
        cond: ``cond(L: mat) -> dtype``, ``(max_k L_kk / min_k L_kk)^2``.
    """

    def __init__(self, n, dtype, tol, mat, vec, factor, solve, cond):
        self.n, self.dtype, self.tol = n, dtype, tol
        self.mat, self.vec = mat, vec
        self.factor, self.solve, self.cond = factor, solve, cond

    def __repr__(self):
        return f"SpdSolver(n={self.n}, dtype={self.dtype.__name__}, tol={self.tol:g})"


@functools.lru_cache(maxsize=None)
def make_spd_solver(n: int, dtype=wp.float64, tol: float | None = None) -> SpdSolver:
    r"""Cholesky factor/solve ``@wp.func`` s for an ``n x n`` SPD matrix (cached per arguments).

    A pivot :math:`d_k = A_{kk} - \sum_{j<k} L_{kj}^2` that is not above
    ``tol * max_i A_ii`` (or is NaN) makes ``ok`` False: the moment matrix is singular or so
    badly conditioned that the weights would be noise (too few neighbours, collinear or coplanar
    offsets). The failed pivot is then replaced by that threshold so ``L`` and ``solve`` stay
    finite; the result is meaningless and the caller must flag it.

    ``cond(L)`` is :math:`\max_k d_k / \min_k d_k`, a lower bound of :math:`\kappa_2(A)`
    (each :math:`d_k` lies in :math:`[\lambda_{min}, \lambda_{max}]`) for free; a well-conditioned
    factor has ``cond`` within a few orders of :math:`\kappa_2`.

    Args:
        n: system size, >= 1.
        dtype: ``wp.float32`` or ``wp.float64``.
        tol: pivot tolerance; default :data:`SPD_TOL` of the dtype.

    Example:
        >>> spd = make_spd_solver(5, wp.float64)
        >>> spd.mat, spd.vec  # doctest: +ELLIPSIS
        (<class 'warp...mat_t'>, <class 'warp...vec_t'>)
    """
    if dtype not in SPD_TOL:
        raise ValueError(f"dtype must be wp.float32 or wp.float64, got {dtype!r}")
    n = int(n)
    if n < 1:
        raise ValueError(f"n must be >= 1, got {n}")
    tol = float(SPD_TOL[dtype] if tol is None else tol)
    mat = wp.types.matrix(shape=(n, n), dtype=dtype)
    vec = wp.types.vector(n, dtype)
    # A unique key per (n, dtype, tol): functions sharing a name would override each other.
    tag = f"{n}_{dtype.__name__}_{tol:.6e}".replace(".", "p").replace("-", "m").replace("+", "")
    last = n - 1  # range() bounds must be plain constants for Warp to unroll the loop

    @wp.func(name=f"spd_factor_{tag}")
    def factor(A: mat):
        zero = dtype(0.0)
        dmax = A[0, 0]
        for k in range(n):
            dmax = wp.max(dmax, A[k, k])
        thresh = dtype(tol) * dmax
        if not (thresh > zero):  # zero, negative or NaN diagonal: keep the fallback pivot positive
            thresh = dtype(1.0)
        ok = dmax > zero
        L = mat()
        # Column k: pivot, then the entries below it. Every range() is constant and `i > k` is
        # a compile-time test, so the loops unroll and L stays in registers on the GPU.
        for k in range(n):
            d = A[k, k]
            for j in range(k):
                d -= L[k, j] * L[k, j]
            if not (d > thresh):  # also catches NaN
                ok = False
                d = thresh
            lkk = wp.sqrt(d)
            L[k, k] = lkk
            inv = dtype(1.0) / lkk
            for i in range(n):
                if i > k:
                    s = A[i, k]
                    for j in range(k):
                        s -= L[i, j] * L[k, j]
                    L[i, k] = s * inv
        return L, ok

    @wp.func(name=f"spd_solve_{tag}")
    def solve(L: mat, b: vec):
        # Forward L y = b, then backward L^T x = y, in place in x.
        x = vec()
        for i in range(n):
            s = b[i]
            for j in range(i):
                s -= L[i, j] * x[j]
            x[i] = s / L[i, i]
        for i in range(last, -1, -1):
            s = x[i]
            for j in range(n):
                if j > i:
                    s -= L[j, i] * x[j]
            x[i] = s / L[i, i]
        return x

    @wp.func(name=f"spd_cond_{tag}")
    def cond(L: mat):
        lo = L[0, 0]
        hi = L[0, 0]
        for k in range(n):
            lo = wp.min(lo, L[k, k])
            hi = wp.max(hi, L[k, k])
        r = hi / lo
        return r * r

    return SpdSolver(n, dtype, tol, mat, vec, factor, solve, cond)


@functools.lru_cache(maxsize=None)
def make_solve_spd_batch(n: int, dtype=wp.float64, tol: float | None = None):
    """Kernel ``(start, A, B, X, cond, ok, flags)`` solving ``A[i] X[i, r] = B[i, r]`` for every
    rhs ``r``: one factorisation per system, ``B.shape[1]`` solves.

    ``A``: ``array(mat)``, shape (count,); ``B``, ``X``: ``array2d(vec)``, shape (count, nrhs);
    ``cond``: ``array(dtype)``; ``ok``: ``array(int32)`` (1 or 0); ``flags``: ``array(int32)``,
    ``FLAG_SINGULAR`` or-ed into ``flags[0]`` when any system fails.
    """
    spd = make_spd_solver(n, dtype, tol)
    mat, vec = spd.mat, spd.vec
    factor, solve, cond_of = spd.factor, spd.solve, spd.cond

    @wp.kernel(module="unique")
    def solve_spd_batch(
        start: int,
        A: wp.array(dtype=mat),
        B: wp.array2d(dtype=vec),
        X: wp.array2d(dtype=vec),
        cond: wp.array(dtype=dtype),
        ok: wp.array(dtype=wp.int32),
        flags: wp.array(dtype=wp.int32),
    ):
        i = wp.tid() + start
        L, good = factor(A[i])
        for r in range(B.shape[1]):
            X[i, r] = solve(L, B[i, r])
        cond[i] = cond_of(L)
        if good:
            ok[i] = 1
        else:
            ok[i] = 0
            wp.atomic_or(flags, 0, FLAG_SINGULAR)

    return solve_spd_batch


@wp.func
def lu_solve_inplace_tol(
    work: wp.array(dtype=Any), offset: int, n: int, rhs: wp.array(dtype=Any), rhs_offset: int, nrhs: int,
    tol: Any,
):
    """:func:`lu_solve_inplace` with an explicit pivot tolerance ``tol`` (same scalar type)."""
    zero = tol * type(tol)(0.0)
    # Largest |entry| sets the scale of "zero pivot" (the saddle point mixes r^3 and monomials).
    amax = zero
    for e in range(n * n):
        amax = wp.max(amax, wp.abs(work[offset + e]))
    thresh = tol * amax
    ok = amax > zero  # False for a zero or NaN block
    for k in range(n):
        if ok:
            # Partial pivoting: the largest |a_ik| of the column below the diagonal.
            p = k
            pmax = wp.abs(work[offset + k * n + k])
            for i in range(k + 1, n):
                v = wp.abs(work[offset + i * n + k])
                if v > pmax:
                    pmax = v
                    p = i
            if not (pmax > thresh):  # also catches NaN
                ok = False
            else:
                if p != k:
                    # Swap only the active columns: L is not kept, the rhs is eliminated along.
                    for j in range(k, n):
                        t = work[offset + k * n + j]
                        work[offset + k * n + j] = work[offset + p * n + j]
                        work[offset + p * n + j] = t
                    for r in range(nrhs):
                        t = rhs[rhs_offset + k * nrhs + r]
                        rhs[rhs_offset + k * nrhs + r] = rhs[rhs_offset + p * nrhs + r]
                        rhs[rhs_offset + p * nrhs + r] = t
                rk = offset + k * n
                bk = rhs_offset + k * nrhs
                inv = type(tol)(1.0) / work[rk + k]
                for i in range(k + 1, n):
                    ri = offset + i * n
                    bi = rhs_offset + i * nrhs
                    l = work[ri + k] * inv
                    if l != zero:  # skips the zero block of a saddle point
                        work[ri + k] = l
                        # Plain load/store: `a[i] -= x` on a wp.array is an atomic in Warp.
                        for j in range(k + 1, n):
                            work[ri + j] = work[ri + j] - l * work[rk + j]
                        for r in range(nrhs):
                            rhs[bi + r] = rhs[bi + r] - l * rhs[bk + r]
    if ok:
        # Back substitution with U, in place in the rhs.
        for ii in range(n):
            i = n - 1 - ii
            ri = offset + i * n
            inv = type(tol)(1.0) / work[ri + i]
            for r in range(nrhs):
                s = rhs[rhs_offset + i * nrhs + r]
                for j in range(i + 1, n):
                    s -= work[ri + j] * rhs[rhs_offset + j * nrhs + r]
                rhs[rhs_offset + i * nrhs + r] = s * inv
    else:
        # A zero answer, not NaN, for a caller that flags and carries on.
        for e in range(n * nrhs):
            rhs[rhs_offset + e] = zero
    return ok


@wp.func
def lu_solve_inplace(
    work: wp.array(dtype=Any), offset: int, n: int, rhs: wp.array(dtype=Any), rhs_offset: int, nrhs: int
):
    """Solve ``A X = B`` by LU with partial pivoting, in place in global memory; returns ok.

    ``A`` is the row-major ``n x n`` block ``work[offset : offset + n*n]`` (destroyed: its upper
    triangle holds U on return, the row permutation is not kept); ``B`` is the row-major
    ``n x nrhs`` block ``rhs[rhs_offset : rhs_offset + n*nrhs]``, overwritten with ``X``. ``ok``
    is False when a pivot column's largest entry is not above ``tol * max |A_ij|`` (default
    :data:`LU_TOL` of the dtype) or is NaN; the rhs block is then zeroed. Cost ~ 2n^3/3 flops,
    reading and writing the block, which each thread owns.
    """
    one = type(work[offset])(1.0)
    tol = type(work[offset])(1.0e-13)  # LU_TOL
    if one + type(work[offset])(1.0e-10) == one:  # float32 (1 + 1e-10 rounds to 1): its own margin
        tol = type(work[offset])(1.0e-5)
    return lu_solve_inplace_tol(work, offset, n, rhs, rhs_offset, nrhs, tol)


@wp.kernel
def solve_lu_batch(
    start: int,
    work: wp.array(dtype=Any),
    offsets: wp.array(dtype=int),
    sizes: wp.array(dtype=int),
    rhs: wp.array(dtype=Any),
    rhs_offsets: wp.array(dtype=int),
    nrhs: int,
    ok: wp.array(dtype=wp.int32),
    flags: wp.array(dtype=wp.int32),
):
    """System ``i`` of size ``sizes[i]``: matrix at ``work[offsets[i]:]``, ``nrhs`` right-hand
    sides at ``rhs[rhs_offsets[i]:]`` (both row-major), solved in place; ``ok[i]`` 1 or 0."""
    i = wp.tid() + start
    if lu_solve_inplace(work, offsets[i], sizes[i], rhs, rhs_offsets[i], nrhs):
        ok[i] = 1
    else:
        ok[i] = 0
        wp.atomic_or(flags, 0, FLAG_SINGULAR)


overload_float(
    solve_lu_batch,
    lambda s, v: [int, wp.array(dtype=s), wp.array(dtype=int), wp.array(dtype=int), wp.array(dtype=s),
                  wp.array(dtype=int), int, wp.array(dtype=wp.int32), wp.array(dtype=wp.int32)],
)
