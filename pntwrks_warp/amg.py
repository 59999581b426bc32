"""Smoothed-aggregation algebraic multigrid (AMG) as a preconditioner for ``warp.optim.linear``.

Why smoothed aggregation (Vanek, Mandel & Brezina 1996) and not classical Ruge-Stueben: GFDM /
least-squares Laplacians on scattered points are close to M-matrices but not quite -- some
off-diagonal weights are positive, rows are not symmetric, and boundary (Neumann) rows are
gradient rows of arbitrary sign. Ruge-Stueben's C/F splitting and interpolation formulas lean on
the M-matrix sign pattern; aggregation only needs the near-null space (constants) and a
sign-blind strength measure, its setup is a handful of sparse products that ``warp.sparse``
provides, and pyamg's ``smoothed_aggregation_solver`` is the CPU reference to compare with.

Set-up (once per matrix), for each level until at most ``max_coarse`` unknowns:

1. strength of connection ``|a_ij| >= theta sqrt(|a_ii a_jj|)`` on the device, S and its
   transpose (``warp.sparse.bsr_transposed``) forming the undirected graph; rows without
   off-diagonal entries -- Dirichlet rows -- are left out: the smoother solves them exactly;
2. greedy standard aggregation: a sequential graph pass, one Warp thread on the CPU device
   (:func:`kernels.amg.aggregate`), the only host-side step;
3. tentative prolongator T (one 1/sqrt(|aggregate|) per row: the constant vector, normalised);
4. smoothed prolongator ``P = (I - omega D^-1 A) T``, ``omega = (4/3) / rho(D^-1 A)`` (rho from a
   few power iterations), restriction ``R = P^T`` (``bsr_transposed``), Galerkin ``A_c = R A P``
   (``bsr_mm``): all ``warp.sparse`` on the matrix's device.

The coarsest matrix is inverted densely on the host (NumPy, a pseudo-inverse if it is singular,
e.g. a pure-Neumann pressure) and applied as a dense ``BsrMatrix`` product on the device. The
V-cycle is damped Jacobi pre/post smoothing (``omega_smooth / rho(D^-1 A)``), residuals,
restriction and prolongation: products and three small kernels, one code path for CPU and CUDA,
no host synchronisation (CUDA-graph capturable as the solvers require). On the CPU the products
use the threaded, replayed CSR product of :mod:`pntwrks_warp.linear`.

A V-cycle is a fixed linear operator but not a symmetric one for a non-symmetric A: use it with
BiCGSTAB or GMRES (the default of :func:`pntwrks_warp.linear.solve` is BiCGSTAB).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
import warp as wp
import warp.sparse as wsp
from warp.optim import linear as wl

from .errors import InvalidInputError
from .kernels import amg as KA
from .runtime import launch

__all__ = ["AMG"]


MAX_DENSE_COARSE = 2000  # largest coarsest level inverted densely (2500 unknowns took 7 s on this CPU)


@dataclass
class _Level:
    A: wsp.BsrMatrix
    dinv: wp.array
    omega: float  # smoother damping (already divided by rho)
    rho: float  # spectral radius estimate of D^-1 A
    P: wsp.BsrMatrix | None = None
    R: wsp.BsrMatrix | None = None
    x: wp.array | None = None
    b: wp.array | None = None
    r: wp.array | None = None


def _pruned(M: wsp.BsrMatrix) -> wsp.BsrMatrix:
    """Drop stored zeros: ``bsr_mm`` keeps every symbolic product entry, and the smoothed
    prolongator's cancellations left 45 % of P's and 80 % of R A P's entries exactly zero
    (2D GFDM Poisson, N = 1e4), a 5x denser coarse matrix than needed."""
    wsp.bsr_compress(M, prune_numerical_zeros=True, inplace=True)
    M.nnz_sync()
    return M


def _csr(A: wsp.BsrMatrix):
    n = A.nrow
    nnz = A.nnz_sync()
    return A.offsets[: n + 1], A.columns[:nnz], A.values[:nnz], nnz


class AMG:
    """Smoothed-aggregation AMG hierarchy of a square float64 ``BsrMatrix`` and its V-cycle.

    Use as ``linear.solve(A, b, preconditioner=amg)`` (or ``preconditioner="amg"`` to build one
    per solve); ``amg.operator`` is the ``warp.optim.linear.LinearOperator`` (``z = alpha M x + beta y``
    with M one V-cycle), ``amg.vcycle(b, x)`` applies it once.

    Args:
        A: square float64 1x1-block ``BsrMatrix`` (e.g. from :func:`pntwrks_warp.linear.assemble`).
        theta: strength threshold. 0 is pyamg's default (every non-zero coupling strong); on GFDM
            Laplacians (~20 neighbours in 2D, ~45 in 3D, each |a_ij| a few % of |a_ii|) 0.05 keeps
            the strongest couplings: smaller aggregates, denser coarse levels. Measured on the 2D
            Dirichlet benchmark (benchmarks/bench_pressure.py, N = 1e5 / 3e5 / 1e6) 0.05 took
            10 / 11 / 12 BiCGSTAB iterations against 17 / 23 / 23 and 2.1-2.5x less solve time,
            for a set-up 1.3-1.7x longer (``bsr_mm``-bound); on a Neumann boundary with one pinned
            point (N = 6.3e4) 38 iterations against 48. A model that solves with one matrix
            every step gains; one that rebuilds every step may prefer 0. Values of 0.25 and up
            leave most points without a strong neighbour (no coarse level).
        max_coarse: stop coarsening at this many unknowns (dense coarse solve).
        max_levels: at most this many levels.
        omega_p: prolongator smoothing weight, times 1 / rho(D^-1 A).
        omega_smooth: Jacobi smoother weight, times 1 / rho(D^-1 A).
        presmooth, postsmooth: Jacobi sweeps before / after the coarse correction.
        threads: CPU threads of each product (None: as ``linear.solve``, all threads from 5e5
            non-zeros up, one below).

    Attributes:
        levels: list of ``_Level`` (A, dinv, P, R, buffers); ``coarse_inverse`` the dense inverse.
        setup_s: wall time of the set-up [s]; ``stats()`` sizes and complexities.
    """

    def __init__(self, A: wsp.BsrMatrix, *, theta: float = 0.05, max_coarse: int = 300, max_levels: int = 12,
                 omega_p: float = 4.0 / 3.0, omega_smooth: float = 4.0 / 3.0, presmooth: int = 1, postsmooth: int = 1,
                 threads: int | None = None):
        if not isinstance(A, wsp.BsrMatrix):
            raise InvalidInputError(f"AMG needs a warp.sparse.BsrMatrix, got {type(A).__name__}")
        if A.scalar_type != wp.float64 or A.block_shape != (1, 1) or A.nrow != A.ncol:
            raise InvalidInputError(f"AMG needs a square float64 matrix of 1x1 blocks, got {A.shape} {A.block_shape}")
        if not (0.0 <= theta < 1.0):
            raise InvalidInputError(f"theta must lie in [0, 1), got {theta!r}")
        if int(max_coarse) < 1 or int(max_levels) < 1 or presmooth < 1 or postsmooth < 0:
            raise InvalidInputError("max_coarse, max_levels and presmooth must be >= 1, postsmooth >= 0")
        t0 = time.perf_counter()
        self.device = A.device
        self.n = A.nrow
        self.theta, self.max_coarse, self.max_levels = float(theta), int(max_coarse), int(max_levels)
        self.omega_p, self.omega_smooth = float(omega_p), float(omega_smooth)
        self.presmooth, self.postsmooth = int(presmooth), int(postsmooth)
        self._threads = threads
        self.levels: list[_Level] = []
        self.timings: dict[str, float] = {}
        Al = A
        while True:
            lvl = self._level(Al)
            self.levels.append(lvl)
            if Al.nrow <= self.max_coarse or len(self.levels) >= self.max_levels:
                break
            P = self._prolongator(lvl)
            if P is None or P.ncol >= Al.nrow:  # no coarsening possible
                break
            lvl.P = P
            lvl.R = wsp.bsr_transposed(P)
            t1 = time.perf_counter()
            Al = _pruned(wsp.bsr_mm(lvl.R, _pruned(wsp.bsr_mm(Al, P))))
            self._tick("galerkin_s", t1)
        nc = self.levels[-1].A.nrow
        if nc > max(4 * self.max_coarse, MAX_DENSE_COARSE):
            # a 3D GFDM Laplacian of 17,576 points (support 3 h) did not coarsen at all: the dense
            # inverse of the whole matrix ran for minutes
            raise InvalidInputError(f"AMG: the coarsening stopped at {nc} unknowns on level {len(self.levels) - 1} "
                                    f"(no aggregates form at theta = {self.theta:g}: too few strong couplings, as "
                                    "in a diagonal matrix), and its dense coarse solve would cost O(N^3): use the "
                                    "'diag' preconditioner")
        self.coarse_inverse = self._coarse_inverse(self.levels[-1].A)
        for lvl in self.levels:
            n = lvl.A.nrow
            lvl.x, lvl.b, lvl.r = (wp.zeros(n, dtype=wp.float64, device=self.device) for _ in range(3))
        self._products = {}
        for M in [self.coarse_inverse] + [m for lv in self.levels for m in (lv.A, lv.P, lv.R) if m is not None]:
            self._products[id(M)] = self._product(M)
        self._steps = self._record()
        self.operator = wl.LinearOperator(A.shape, wp.float64, self.device, self._matvec)
        wp.synchronize_device(self.device)
        self.setup_s = time.perf_counter() - t0

    # -- set-up --------------------------------------------------------------------------------

    def _tick(self, key, t1):
        self.timings[key] = self.timings.get(key, 0.0) + time.perf_counter() - t1

    def _level(self, A: wsp.BsrMatrix) -> _Level:
        dev, n = self.device, A.nrow
        dinv = wp.empty(n, dtype=wp.float64, device=dev)
        launch(KA.inverse_diagonal, n, [wsp.bsr_get_diag(A), dinv], dev)
        rho = self._rho(A, dinv)
        return _Level(A, dinv, self.omega_smooth / rho, rho)

    def _rho(self, A, dinv, iters: int = 15) -> float:
        """rho(D^-1 A) by power iteration (a random start; the ratio of successive norms)."""
        dev, n = self.device, A.nrow
        rng = np.random.default_rng(1)
        v = wp.array(rng.standard_normal(n), dtype=wp.float64, device=dev)
        w = wp.zeros_like(v)
        est = 1.0
        for _ in range(iters):
            nv = math.sqrt(float(wp.utils.array_inner(v, v)))
            if not nv > 0:
                break
            wsp.bsr_mv(A, v, w, alpha=1.0 / nv, beta=0.0)
            launch(KA.jacobi_start, n, [dinv, wp.float64(1.0), w, v], dev)  # v = D^-1 A v / |v|
            est = math.sqrt(float(wp.utils.array_inner(v, v)))
        return est if (est > 0 and math.isfinite(est)) else 1.0

    def _prolongator(self, lvl: _Level):
        A, dev, n = lvl.A, self.device, lvl.A.nrow
        t1 = time.perf_counter()
        offsets, columns, values, nnz = _csr(A)
        flag = wp.empty(n, dtype=wp.int32, device=dev)
        launch(KA.has_off_diagonal, n, [offsets, columns, values, flag], dev)
        mask = wp.empty(nnz, dtype=wp.float64, device=dev)
        launch(KA.strength, n, [offsets, columns, values, wsp.bsr_get_diag(A), flag, wp.float64(self.theta), mask],
               dev)
        # S on A's pattern, weak couplings and the diagonal pruned; aggregation walks S and S^T
        # (the undirected graph): 1.1 s against 2.4 s for assembling S + S^T from triplets (N = 3e5)
        S = wsp.bsr_zeros(n, n, wp.float64, device=dev)
        S.offsets, S.columns, S.values, S.nnz = wp.clone(offsets), wp.clone(columns), mask, nnz
        S = _pruned(S)
        St = wsp.bsr_transposed(S)
        St.nnz_sync()
        self._tick("strength_s", t1)
        t1 = time.perf_counter()
        cpu = wp.get_device("cpu")
        graph = []
        for G in (S, St):
            gnnz = G.nnz
            graph.append(wp.array(G.offsets.numpy()[: n + 1], dtype=wp.int32, device=cpu))
            graph.append(wp.array(G.columns.numpy()[:gnnz] if gnnz else np.zeros(1, np.int32), dtype=wp.int32,
                                  device=cpu))
        agg = wp.zeros(n, dtype=wp.int32, device=cpu)
        count = wp.zeros(1, dtype=wp.int32, device=cpu)
        wp.launch(KA.aggregate, dim=1, inputs=[n, *graph, agg, count], device=cpu)
        nagg = int(count.numpy()[0])
        a = agg.numpy()
        self._tick("aggregate_s", t1)
        if nagg == 0:
            return None
        t1 = time.perf_counter()
        members = np.flatnonzero(a >= 0)
        size = np.bincount(a[members], minlength=nagg).astype(np.float64)
        T = wsp.bsr_from_triplets(n, nagg, wp.array(members.astype(np.int32), dtype=wp.int32, device=dev),
                                  wp.array(a[members], dtype=wp.int32, device=dev),
                                  wp.array(1.0 / np.sqrt(size[a[members]]), dtype=wp.float64, device=dev))
        # P = T - omega_p / rho D^-1 A T, the row scaling by a kernel: with bsr_mm(bsr_diag(dinv), A)
        # this step took 0.82 s on the CPU at N = 1e5, with the kernel 0.35 s
        AT = wsp.bsr_mm(A, T)
        launch(KA.scale_rows, n, [AT.offsets, wp.float64(-self.omega_p / lvl.rho), lvl.dinv, AT.values], dev)
        P = _pruned(wsp.bsr_axpy(T, AT, alpha=1.0, beta=1.0))
        self._tick("prolongator_s", t1)
        return P

    def _coarse_inverse(self, A: wsp.BsrMatrix) -> wsp.BsrMatrix:
        t1 = time.perf_counter()
        n = A.nrow
        offsets, columns, values, nnz = _csr(A)
        off = offsets.numpy().astype(np.int64)
        dense = np.zeros((n, n))
        np.add.at(dense, (np.repeat(np.arange(n), np.diff(off)), columns.numpy()), values.numpy())
        try:
            inv = np.linalg.inv(dense)
            if not np.all(np.isfinite(inv)) or np.linalg.cond(dense) > 1e14:
                raise np.linalg.LinAlgError
        except np.linalg.LinAlgError:  # singular (e.g. pure Neumann): least-squares inverse
            inv = np.linalg.pinv(dense, rcond=1e-12)
        r, c = np.indices((n, n))
        dev = self.device
        M = wsp.bsr_from_triplets(n, n, wp.array(r.ravel().astype(np.int32), dtype=wp.int32, device=dev),
                                  wp.array(c.ravel().astype(np.int32), dtype=wp.int32, device=dev),
                                  wp.array(inv.ravel(), dtype=wp.float64, device=dev), prune_numerical_zeros=False)
        M.nnz_sync()
        self._tick("coarse_s", t1)
        return M

    def _product(self, M: wsp.BsrMatrix):
        """``f(x, y, z, alpha, beta)``: ``z = alpha M x + beta y`` (x must not be z)."""
        from .linear import _THREAD_MIN_NNZ, _CsrProduct
        from .runtime import cpu_threads

        if self.device.is_cpu:
            threads = self._threads if self._threads is not None else (
                cpu_threads() if M.nnz >= _THREAD_MIN_NNZ else 1)
            return _CsrProduct(M, max(1, int(threads)))

        def mv(x, y, z, alpha, beta):
            if beta != 0.0 and y.ptr != z.ptr:
                wp.copy(z, y)
            wsp.bsr_mv(M, x, z, alpha=alpha, beta=beta)
        return mv

    def _kernel(self, kernel, n, inputs):
        """A small kernel launch, recorded once on the CPU (the buffers never change)."""
        if self.device.is_cpu:
            cmd = wp.launch(kernel, dim=n, inputs=[0, *inputs], device=self.device, record_cmd=True)
            return cmd.launch
        return lambda: wp.launch(kernel, dim=n, inputs=[0, *inputs], device=self.device)

    def _record(self):
        """The V-cycle as a list of calls: level 0 reads ``levels[0].b``, writes ``levels[0].x``."""
        steps = []
        last = len(self.levels) - 1
        for k, lvl in enumerate(self.levels):
            if k == last:
                prod = self._products[id(self.coarse_inverse)]
                steps.append(lambda p=prod, lv=lvl: p(lv.b, lv.b, lv.x, 1.0, 0.0))
                break
            n, w = lvl.A.nrow, wp.float64(lvl.omega)
            pA, pR = self._products[id(lvl.A)], self._products[id(lvl.R)]
            steps.append(self._kernel(KA.jacobi_start, n, [lvl.dinv, w, lvl.b, lvl.x]))
            for _ in range(self.presmooth - 1):
                steps.append(lambda p=pA, lv=lvl: p(lv.x, lv.b, lv.r, -1.0, 1.0))
                steps.append(self._kernel(KA.jacobi_correct, n, [lvl.dinv, w, lvl.r, lvl.x]))
            steps.append(lambda p=pA, lv=lvl: p(lv.x, lv.b, lv.r, -1.0, 1.0))
            nxt = self.levels[k + 1]
            steps.append(lambda p=pR, lv=lvl, nx=nxt: p(lv.r, nx.b, nx.b, 1.0, 0.0))
        # back up: prolongate and post-smooth, coarse to fine
        for k in range(last - 1, -1, -1):
            lvl, nxt = self.levels[k], self.levels[k + 1]
            n, w = lvl.A.nrow, wp.float64(lvl.omega)
            pA, pP = self._products[id(lvl.A)], self._products[id(lvl.P)]
            steps.append(lambda p=pP, lv=lvl, nx=nxt: p(nx.x, lv.x, lv.x, 1.0, 1.0))
            for _ in range(self.postsmooth):
                steps.append(lambda p=pA, lv=lvl: p(lv.x, lv.b, lv.r, -1.0, 1.0))
                steps.append(self._kernel(KA.jacobi_correct, n, [lvl.dinv, w, lvl.r, lvl.x]))
        return steps

    # -- application -----------------------------------------------------------------------------

    def _run(self):
        for s in self._steps:
            s()

    def _matvec(self, x, y, z, alpha, beta):
        top = self.levels[0]
        wp.copy(top.b, x)
        self._run()
        launch(KA.axpby, self.n, [wp.float64(alpha), top.x, wp.float64(beta), y, z], self.device)

    def vcycle(self, b: wp.array, x: wp.array | None = None) -> wp.array:
        """One V-cycle from a zero guess: ``x = M b`` (``wp.array(float64, N)``)."""
        x = wp.empty_like(b) if x is None else x
        self._matvec(b, x, x, 1.0, 0.0)
        return x

    def stats(self) -> dict:
        """Unknowns and non-zeros per level, operator complexity (sum nnz / nnz of A), grid
        complexity (sum n / n), set-up time [s] and its parts."""
        ns = [lv.A.nrow for lv in self.levels]
        nnz = [lv.A.nnz for lv in self.levels]
        return {"levels": len(ns), "n": ns, "nnz": nnz, "operator_complexity": sum(nnz) / nnz[0],
                "grid_complexity": sum(ns) / ns[0], "rho": [float(lv.rho) for lv in self.levels],
                "setup_s": self.setup_s, "timings": dict(self.timings)}
