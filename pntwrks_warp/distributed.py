"""Krylov solves of a system split over ranks (:mod:`pntwrks_warp.decomposition`): each rank holds
its own rows of ``A x = b`` (owned rows; halo rows are copies of other ranks' owned rows) and
calls :func:`solve` at the same point as every other rank.

The caller gives, per rank: ``matvec(x)`` (NumPy float64 ``(m,)`` -> ``(m,)``: the rank's rows of
``A x``, the halo of ``x`` refreshed from its owners before the product, zeros in the halo rows),
``reduce(values)`` (the elementwise sum of a small float64 array over all ranks: ``rank_allreduce``)
and the owned-row weights ``w`` (1 on owned rows, 0 on halo rows; an unknown held by every rank
alike, the bordered pressure system's lambda, weighs 1 on one rank only), so a dot product is
``reduce([(a * w) @ b])``: every rank gets the same global value and takes the same decisions
(iteration counts, breakdowns, stopping). Vector updates are NumPy on the host; the products run
on the rank's device.

Methods (the Jacobi preconditioner ``minv`` = 1 / diag(A) on owned rows, 0 on halo rows, or 1
without one): BiCGSTAB preconditioned on the right (``linear.solve``'s default; it stops on the
recursive residual ``|r| <= tol |b|``) and GMRES(restart) preconditioned on the left as
``linear.solve``'s GMRES (classical Gram-Schmidt applied twice, one reduction per pass: boundary
rows (~1) and interior rows (~1/h^2) differ in scale by 1e4 and more, where right-preconditioned
GMRES stagnates, see :func:`pntwrks_warp.linear.solve`). GMRES stops, as Warp's, on the true
residual ``|b - A x| <= tol |b|``, formed whenever the Arnoldi estimate of the preconditioned
residual reaches the level that maps to it (:func:`gmres`); it stopped on ``|M^-1 r| <= tol
|M^-1 b|`` before, which does not bound the true residual where the diagonal spans many orders: on
the dam break's pressure system (diagonal 1 on free-surface rows, -6.6e4 inside) it stopped after 9
iterations 5.4e2 x |b| from the solution (Warp's GMRES there: 7e-8 after its 50-iteration cycle).
The returned :class:`~pntwrks_warp.linear.SolveInfo` holds the true relative residual
``|b - A x| / |b|``, recomputed after the solve.
"""

from __future__ import annotations

import math
import time

import numpy as np

from .linear import SolveInfo

__all__ = ["bicgstab", "gmres", "solve"]


def _dots(reduce, w):
    def dots(pairs):
        return reduce(np.array([float((a * w) @ b) for a, b in pairs]))
    return dots


def bicgstab(b, x, matvec, dots, minv, tol: float, bnorm: float, maxiter: int):
    """Right-Jacobi-preconditioned BiCGSTAB: ``(x, iterations, recursive residual norm)``; stops
    at ``|r| <= tol bnorm``, at ``maxiter``, at a breakdown (rho or omega 0) or a non-finite
    residual (the caller's true residual says how far it got)."""
    res = b - matvec(x)
    (rn2,) = dots([(res, res)])
    r0, rnorm = res.copy(), math.sqrt(rn2)
    rho = alpha = omega = 1.0
    v, pv = np.zeros_like(x), np.zeros_like(x)
    it = 0
    while rnorm > tol * bnorm and it < maxiter:
        it += 1
        (rho_new,) = dots([(r0, res)])
        if rho_new == 0 or omega == 0:
            break
        beta = (rho_new / rho) * (alpha / omega)
        pv = res + beta * (pv - omega * v)
        ph = minv * pv
        v = matvec(ph)
        (r0v,) = dots([(r0, v)])
        alpha = rho_new / r0v if r0v != 0 else 0.0
        sv = res - alpha * v
        sh = minv * sv
        tv = matvec(sh)
        ts, tt = dots([(tv, sv), (tv, tv)])
        omega = ts / tt if tt > 0 else 0.0
        x = x + alpha * ph + omega * sh
        res = sv - omega * tv
        (rn2,) = dots([(res, res)])
        rnorm = math.sqrt(rn2)
        if not math.isfinite(rnorm):
            break
        rho = rho_new
    return x, it, rnorm


def gmres(b, x, matvec, dots, minv, tol: float, bnorm: float, maxiter: int, restart: int = 50):
    """Left-Jacobi-preconditioned GMRES(restart): ``(x, iterations, true residual norm)``; stops
    once the true residual ``|b - A x| <= tol bnorm`` (as Warp's GMRES, which tests it at every
    restart), at ``maxiter`` inner iterations or at a non-finite residual.

    The Arnoldi process minimises the preconditioned residual ``|M^-1 (b - A x)|``; its estimate
    stands in for the true residual between checks. Each cycle aims the estimate at ``tol bnorm``
    times the ratio ``|M^-1 r| / |r|`` measured at the cycle's start; when the estimate reaches
    that target, x and its true residual are formed (one product): done if the true residual is
    at most ``tol bnorm``, else the target is scaled down by the ratio just measured and the same
    cycle goes on (its Krylov space kept). The end of a cycle forms x and the residual alike."""
    goal = tol * bnorm
    r = b - matvec(x)
    (rn2,) = dots([(r, r)])
    rn, it = math.sqrt(max(rn2, 0.0)), 0
    while rn > goal and math.isfinite(rn) and it < maxiter:
        z = minv * r
        (beta2,) = dots([(z, z)])
        beta = math.sqrt(max(beta2, 0.0))
        if not (beta > 0 and math.isfinite(beta)):
            break
        target = beta * goal / rn
        m = min(restart, maxiter - it)
        V, H = [z / beta], np.zeros((m + 1, m))
        cs, sn, g = np.zeros(m), np.zeros(m), np.zeros(m + 1)
        g[0] = beta
        for j in range(m):
            it += 1
            wv = minv * matvec(V[j])
            for _ in range(2):  # classical Gram-Schmidt, twice
                h = dots([(vi, wv) for vi in V])
                wv = wv - sum(hi * vi for hi, vi in zip(h, V))
                H[: j + 1, j] += h
            (hn2,) = dots([(wv, wv)])
            H[j + 1, j] = hn = math.sqrt(max(hn2, 0.0))
            for i in range(j):  # the earlier Givens rotations
                H[i, j], H[i + 1, j] = cs[i] * H[i, j] + sn[i] * H[i + 1, j], -sn[i] * H[i, j] + cs[i] * H[i + 1, j]
            den = math.hypot(H[j, j], H[j + 1, j])
            cs[j], sn[j] = (H[j, j] / den, H[j + 1, j] / den) if den > 0 else (1.0, 0.0)
            H[j, j], H[j + 1, j] = den, 0.0
            g[j], g[j + 1] = cs[j] * g[j], -sn[j] * g[j]
            est = abs(g[j + 1])
            last = hn == 0 or j == m - 1
            if est <= target or last:
                k = j + 1
                y = np.zeros(k)
                for i in range(k - 1, -1, -1):  # back substitution
                    y[i] = (g[i] - H[i, i + 1:k] @ y[i + 1:]) / H[i, i] if H[i, i] != 0 else 0.0
                xc = x + sum(yi * vi for yi, vi in zip(y, V))
                rc = b - matvec(xc)
                (rc2,) = dots([(rc, rc)])
                rcn = math.sqrt(max(rc2, 0.0))
                if rcn <= goal or last or not math.isfinite(rcn):
                    x, r, rn = xc, rc, rcn
                    break
                target = est * goal / rcn  # the true residual is rcn / est x the estimate here
            V.append(wv / hn)
    return x, it, rn


def solve(matvec, reduce, w, b, x0, minv, *, methods=("bicgstab",), tol: float, maxiter: int, restart: int = 50,
          slack: float = 10.0, b_norm: float | None = None, preconditioner: str | None = "diag"):
    """Solve the split system (module docstring) on this rank; every rank calls it alike.

    Args:
        matvec, reduce, w: the rank's product, the global sum and the owned-row weights (module
            docstring); b, x0: its rows of the right-hand side and the initial guess (float64
            NumPy ``(m,)``; halo rows are ignored: weighted 0, and ``minv`` 0 there).
        minv: ``(m,)`` the Jacobi preconditioner (0 on halo rows).
        methods: tried in order from ``x0`` until one converges ('bicgstab', 'gmres').
        tol, maxiter, restart, slack: as :func:`pntwrks_warp.linear.solve`: converged when the
            true relative residual is at most ``slack * tol``.
        b_norm: ``|b|`` if the caller has it (else one reduction); 0 counts as 1.
        preconditioner: the name recorded in the SolveInfo.

    Returns:
        ``(x, info)``: this rank's rows of x (halo rows stale: refresh them from the owners) and
        the SolveInfo of the last method tried (``extra``: ``distributed`` and ``tried``, the
        methods run); the same info on every rank. It does not raise on failure: check
        ``info.converged`` (and a non-finite ``info.residual``).
    """
    dots = _dots(reduce, w)
    t0 = time.perf_counter()
    if b_norm is None:
        (bn2,) = dots([(b, b)])
        b_norm = math.sqrt(max(bn2, 0.0))
    bn = b_norm if b_norm > 0 else 1.0
    tried, x, info = [], x0, None
    for method in methods:
        tried.append(method)
        if method == "bicgstab":
            x, it, rnorm = bicgstab(b, x0.copy(), matvec, dots, minv, tol, bn, maxiter)
        elif method == "gmres":
            x, it, rnorm = gmres(b, x0.copy(), matvec, dots, minv, tol, bn, maxiter, restart)
        else:
            raise ValueError(f"method {method!r}: the distributed solve has 'bicgstab' and 'gmres'")
        tr = b - matvec(x)
        (t2,) = dots([(tr, tr)])
        rel = math.sqrt(t2) / bn
        info = SolveInfo(method, preconditioner, it, maxiter, rnorm, rel, math.sqrt(t2), b_norm, tol,
                         bool(rel <= slack * tol), time.perf_counter() - t0, {"distributed": True, "tried": list(tried)})
        if info.converged:
            break
    return x, info
