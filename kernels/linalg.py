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

Measured CPU times, float64, one thread (plain ``wp.launch``) on the shared 2-core Xeon dev
machine, best of 7 after a warm-up, Warp 1.19:

======================================================  ========
1e5 SPD 5x5, factor + 1 solve                             5.7 ms
1e5 SPD 5x5, batch kernel (+ pivot_cond + cond_est)        14 ms
1e5 SPD 9x9, factor + 1 solve                              18 ms
1e5 SPD 9x9, batch kernel (+ pivot_cond + cond_est)        45 ms
1e4 LU 30x30, 1 rhs (``solve_lu_batch``)               235-260 ms
1e4 LU 30x30, 3 rhs                                       270 ms
1e3 LU 100x100, 1 rhs                                     770 ms
======================================================  ========

For scale, NumPy's batched LAPACK ``solve`` took 149 ms for the same 1e4 30x30 and 1e3 100x100
systems, and the same LU as plain C (gcc -O2) 70-90 ms: the Warp loop pays ~3x for array
indexing (stride and negative-index handling on every access). Unrolling the update loop by 4
gained only 15-20 %, -O3 nothing, so the simple loop stays.
"""

import functools
from typing import Any

import warp as wp

from .common import overload_float
from .flags import FLAG_SINGULAR

# Pivot tolerance relative to the largest diagonal (SPD) or largest entry (LU): ~450 ulp in
# float64, ~80 ulp in float32, so an exactly singular matrix whose rounded pivot lands a few ulp
# above zero is still caught, while kappa_2 up to ~1/tol (1e13, 1e5) passes.
SPD_TOL = {wp.float32: 1.0e-5, wp.float64: 1.0e-13}
LU_TOL = {wp.float32: 1.0e-5, wp.float64: 1.0e-13}  # literals in lu_solve_inplace: keep in step


class SpdSolver:
    """The ``@wp.func`` s of one (n, dtype, tol), from :func:`make_spd_solver`.

    Attributes:
        n, dtype, tol: the system size, the Warp scalar type and the pivot tolerance.
        mat, vec: ``wp.types.matrix(shape=(n, n), dtype)`` and ``wp.types.vector(n, dtype)``.
        factor: ``factor(A: mat) -> (L: mat, ok: bool)``; reads the lower triangle of ``A``.
        solve: ``solve(L: mat, b: vec) -> vec``, ``x = L^-T L^-1 b``; one call per rhs.
        pivot_cond: ``pivot_cond(L) -> dtype``, ``(max_k L_kk / min_k L_kk)^2``; n flops.
        cond_est: ``cond_est(L) -> dtype``, LINPACK-style estimate of ``kappa_2(A)``; two solves.

    Typical use in a stencil kernel (what :func:`make_solve_spd_batch` does)::

        L, ok = spd.factor(M)
        ok = ok and spd.cond_est(L) < inv_tol   # optional: catches near-singular M reliably
        if not ok:
            wp.atomic_or(flags, 0, FLAG_SINGULAR)
        c_dx = spd.solve(L, b_dx)
        c_dy = spd.solve(L, b_dy)
    """

    def __init__(self, n, dtype, tol, mat, vec, factor, solve, pivot_cond, cond_est):
        self.n, self.dtype, self.tol = n, dtype, tol
        self.mat, self.vec = mat, vec
        self.factor, self.solve = factor, solve
        self.pivot_cond, self.cond_est = pivot_cond, cond_est

    def __repr__(self):
        return f"SpdSolver(n={self.n}, dtype={self.dtype.__name__}, tol={self.tol:g})"


@functools.lru_cache(maxsize=None)
def make_spd_solver(n: int, dtype=wp.float64, tol: float | None = None) -> SpdSolver:
    r"""Cholesky factor/solve ``@wp.func`` s for an ``n x n`` SPD matrix (cached per arguments).

    ``factor``: a pivot :math:`d_k = A_{kk} - \sum_{j<k} L_{kj}^2` not above
    ``tol * max_i A_ii`` (or NaN) makes ``ok`` False: too few neighbours, or collinear/coplanar
    offsets, give a rank-deficient moment matrix and a rounding-level pivot. The failed pivot is
    replaced by that threshold so ``L`` and ``solve`` stay finite (and meaningless).

    Both condition numbers are lower bounds of :math:`\kappa_2(A)`, so testing them against
    ``1/tol`` never rejects a matrix with :math:`\kappa_2 < 1/tol`:

    * ``pivot_cond`` = :math:`\max_k d_k / \min_k d_k` (every :math:`d_k` lies in
      :math:`[\lambda_{min}, \lambda_{max}]`). Free, but loose: a 2x2 with eigenvectors at 45
      degrees has equal pivots whatever its :math:`\kappa`; at :math:`\kappa_2 = 10^6` it fell
      to :math:`10^{-6} \kappa_2`. For the same reason the pivot test alone let 2-8 % of random
      matrices with one eigenvalue :math:`10^{-16}` (n = 2..10) through.
    * ``cond_est`` = :math:`\max_k A_{kk}\, |z| / |y|` with :math:`y = A^{-1} e`,
      :math:`z = A^{-1} y` and the signs of :math:`e_k = \pm 1` chosen greedily (LINPACK DPOCO,
      Cline, Moler, Stewart & Wilkinson 1979); two extra solves. Measured at least
      :math:`\kappa_2 / 22` (median :math:`\kappa_2 / 3`) at :math:`\kappa_2 = 10^2, 10^6`,
      and ``cond_est < 1/tol`` flagged every one of those near-singular matrices.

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

    @wp.func(name=f"spd_solve_upper_{tag}")
    def solve_upper(L: mat, y: vec):
        x = y
        for i in range(last, -1, -1):
            s = x[i]
            for j in range(n):
                if j > i:
                    s -= L[j, i] * x[j]
            x[i] = s / L[i, i]
        return x

    @wp.func(name=f"spd_solve_{tag}")
    def solve(L: mat, b: vec):
        # Forward L y = b, then backward L^T x = y.
        x = vec()
        for i in range(n):
            s = b[i]
            for j in range(i):
                s -= L[i, j] * x[j]
            x[i] = s / L[i, i]
        return solve_upper(L, x)

    @wp.func(name=f"spd_pivot_cond_{tag}")
    def pivot_cond(L: mat):
        lo = L[0, 0]
        hi = L[0, 0]
        for k in range(n):
            lo = wp.min(lo, L[k, k])
            hi = wp.max(hi, L[k, k])
        r = hi / lo
        return r * r

    @wp.func(name=f"spd_cond_est_{tag}")
    def cond_est(L: mat):
        # LINPACK DPOCO: y = A^-1 e with e_k = +-1 chosen during the forward sweep so |y| grows
        # along A's weakest direction, then z = A^-1 y; |z| / |y| <= ||A^-1||_2, usually close.
        one = dtype(1.0)
        w = vec()
        for i in range(n):
            s = dtype(0.0)
            for j in range(i):
                s += L[i, j] * w[j]
            e = one
            if s > dtype(0.0):
                e = -one
            w[i] = (e - s) / L[i, i]
        y = solve_upper(L, w)
        z = solve(L, y)
        # max_k A_kk = max_k |row k of L|^2 <= lambda_max, so the estimate stays a lower bound.
        amax = dtype(0.0)
        for k in range(n):
            r = dtype(0.0)
            for j in range(n):
                if j <= k:
                    r += L[k, j] * L[k, j]
            amax = wp.max(amax, r)
        return amax * wp.length(z) / wp.length(y)

    return SpdSolver(n, dtype, tol, mat, vec, factor, solve, pivot_cond, cond_est)


@functools.lru_cache(maxsize=None)
def make_solve_spd_batch(n: int, dtype=wp.float64, tol: float | None = None):
    """Kernel ``(start, A, B, X, pivot_cond, cond_est, ok, flags)`` solving
    ``A[i] X[i, r] = B[i, r]`` for every rhs ``r``: one factorisation, ``B.shape[1]`` solves.

    ``A``: ``array(mat)``, shape (count,); ``B``, ``X``: ``array2d(vec)``, shape (count, nrhs);
    ``pivot_cond``, ``cond_est``: ``array(dtype)``; ``ok``: ``array(int32)``, 1 when the pivots
    pass and ``cond_est < 1/tol``; ``flags``: ``array(int32)``, ``FLAG_SINGULAR`` or-ed into
    ``flags[0]`` when any system fails.
    """
    spd = make_spd_solver(n, dtype, tol)
    mat, vec = spd.mat, spd.vec
    factor, solve, pivot_ratio, estimate = spd.factor, spd.solve, spd.pivot_cond, spd.cond_est
    inv_tol = 1.0 / spd.tol

    @wp.kernel(module="unique")
    def solve_spd_batch(
        start: int,
        A: wp.array(dtype=mat),
        B: wp.array2d(dtype=vec),
        X: wp.array2d(dtype=vec),
        pivot_cond: wp.array(dtype=dtype),
        cond_est: wp.array(dtype=dtype),
        ok: wp.array(dtype=wp.int32),
        flags: wp.array(dtype=wp.int32),
    ):
        i = wp.tid() + start
        L, good = factor(A[i])
        for r in range(B.shape[1]):
            X[i, r] = solve(L, B[i, r])
        c = estimate(L)
        pivot_cond[i] = pivot_ratio(L)
        cond_est[i] = c
        if good and c < dtype(inv_tol):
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
    zero = type(tol)(0.0)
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
                    # Swap only the active columns: the rhs is eliminated along, so L is not kept.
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
    triangle holds U on return, neither L nor the permutation is kept); ``B`` is the row-major
    ``n x nrhs`` block ``rhs[rhs_offset : rhs_offset + n*nrhs]``, overwritten with ``X``; n >= 1. ``ok``
    is False when a pivot column's largest entry is not above ``tol * max |A_ij|`` (default
    :data:`LU_TOL` of the dtype: 1e-13, or 1e-5 in float32) or is NaN; the rhs block is then
    zeroed. Like the SPD pivot test this catches rank deficiency (a rounding-level pivot), not
    every large condition number. Cost ~ 2n^3/3 flops on a block the calling thread owns;
    offsets are ``int``, so one workspace array holds fewer than 2^31 entries.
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
