"""Local RBF-FD operators with polynomial augmentation; formulas in :mod:`pntwrks_warp.kernels.rbf`."""

from __future__ import annotations

import numpy as np
import warp as wp

from ..errors import InvalidInputError
from ..kernels import rbf as KR
from ..runtime import launch, scalar
from .base import Operator

__all__ = ["OperatorRBF", "RBF_KINDS"]

RBF_KINDS = {"phs3": KR.RBF_PHS3, "phs5": KR.RBF_PHS5, "tps": KR.RBF_TPS, "tps4": KR.RBF_TPS4,
             "gaussian": KR.RBF_GAUSSIAN, "mq": KR.RBF_MQ, "imq": KR.RBF_IMQ}
# conditionally positive definite order: the polynomial degree must be at least this
_MIN_DEGREE = {"phs3": 1, "phs5": 2, "tps": 1, "tps4": 2, "gaussian": 0, "mq": 0, "imq": 0}
_WORKSPACE_BYTES = 256 << 20  # per chunk of points solved together


class OperatorRBF(Operator):
    """RBF-FD weights on the stencil {i} + neighbours within the support radius.

    Args:
        neighbors: the :class:`NeighborList`; its ``radius`` bounds the stencil.
        needs: any of ``"value"``, ``"gradient"``, ``"laplacian"``, ``"hessian"``.
        rbf: ``"phs3"`` (r^3, default), ``"phs5"``, ``"tps"`` (r^2 log r, gradients only),
            ``"tps4"`` (r^4 log r), ``"gaussian"``, ``"mq"``, ``"imq"``.
        epsilon: shape parameter of gaussian/mq/imq, in units of 1/R (coordinates are scaled by
            the support radius R); ignored by the polyharmonic splines, which have none.
        degree: degree of the appended polynomial (0, 1, 2): the operator is exact for
            polynomials up to it; at least the RBF's conditional-definiteness order.
    The value weights interpolate: the point's own weight is 1 and the others 0 (Kronecker delta).
    """

    method = "rbf"
    supported = ("value", "gradient", "laplacian", "hessian")

    def __init__(self, neighbors, needs=("gradient", "laplacian"), *, rbf: str = "phs3", epsilon: float = 1.0,
                 degree: int = 2, build: bool = True):
        if rbf not in RBF_KINDS:
            raise InvalidInputError(f"OperatorRBF rbf must be one of {', '.join(RBF_KINDS)}, got {rbf!r}")
        if degree not in (0, 1, 2):
            raise InvalidInputError(f"OperatorRBF degree must be 0, 1 or 2, got {degree!r}")
        if degree < _MIN_DEGREE[rbf]:
            raise InvalidInputError(f"{rbf} needs a polynomial of degree >= {_MIN_DEGREE[rbf]} (conditionally "
                                    f"positive definite of that order), got degree {degree}")
        needs_t = (needs,) if isinstance(needs, str) else tuple(needs)
        if rbf == "tps" and any(k in ("laplacian", "hessian") for k in needs_t):
            raise InvalidInputError("the r^2 log r spline has a singular Laplacian at its centre: use 'tps4' or 'phs3'")
        if not (np.isfinite(epsilon) and epsilon > 0):
            raise InvalidInputError(f"OperatorRBF epsilon must be > 0, got {epsilon!r}")
        self.rbf, self.epsilon, self.degree = rbf, float(epsilon), int(degree)
        self.flags = wp.zeros(1, dtype=wp.int32, device=neighbors.device)
        super().__init__(neighbors, needs_t, build=build)

    @property
    def monomials(self) -> int:
        d = self.dim
        return 1 + (d if self.degree >= 1 else 0) + (d * (d + 1) // 2 if self.degree >= 2 else 0)

    partial_rebuild = True

    def _build_weights(self, x64, W, Ws, cols, rows):
        p, nl = self.particles, self.neighbors
        dev = p.device
        q = self.monomials
        nmax = int(nl.counts_within().numpy().max(initial=0)) + 1 + q
        comps = wp.array(np.array(self.components, dtype=np.int32), dtype=wp.int32, device=dev)
        nrhs = len(self.components)
        m = rows.shape[0]
        chunk = max(1, min(m, _WORKSPACE_BYTES // (8 * nmax * (nmax + nrhs + 1))))
        work = wp.empty(chunk * nmax * nmax, dtype=wp.float64, device=dev)
        rhs = wp.empty(chunk * nmax * nrhs, dtype=wp.float64, device=dev)
        sel = wp.empty(chunk * nmax, dtype=wp.int32, device=dev)
        status = wp.zeros(p.n, dtype=wp.int32, device=dev)
        self.flags.zero_()
        common = [nl.offsets, nl.indices, x64, scalar(wp.float64, nl.radius), self.period64, self.dim, RBF_KINDS[self.rbf],
                  scalar(wp.float64, self.epsilon), self.degree, comps, cols, nmax, sel, work, rhs, W, Ws,
                  status, self.flags]
        for c0 in range(0, m, chunk):
            c1 = min(m, c0 + chunk)
            launch(KR.rbf_weights, c1 - c0, [rows, c0, *common], dev, base=c0)
        if self.flags.numpy()[0]:
            self._raise_failed(status, f"RBF-FD ({self.rbf}, degree {self.degree}): the saddle-point system", q)
