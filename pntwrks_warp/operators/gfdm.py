"""Generalized finite differences (weighted least-squares Taylor); formulas in
:mod:`pntwrks_warp.kernels.gfdm`."""

from __future__ import annotations

import warp as wp

from ..errors import InvalidInputError
from ..kernels import gfdm as KG
from ..kernels import smoothing as KW
from ..runtime import launch, scalar
from .base import Operator

__all__ = ["OperatorGFDM", "GFDM_WEIGHTS"]

GFDM_WEIGHTS = {"quartic": KW.WEIGHT_QUARTIC, "mls_gaussian": KW.WEIGHT_MLS_GAUSSIAN}


class OperatorGFDM(Operator):
    """GFDM derivatives on the support radius of the neighbour lists.

    Args:
        neighbors: the :class:`NeighborList`; its ``radius`` is the stencil radius R.
        needs: ``"gradient"``, ``"laplacian"``, ``"hessian"`` (``"value"`` is the identity).
        order: 2 (quadratic Taylor basis: exact for quadratics, gradient error O(h^2),
            second derivatives O(h)) or 1 (linear basis, gradient only, exact for linears).
        weight: ``"quartic"`` (1 - 6q^2 + 8q^3 - 3q^4) or ``"mls_gaussian"`` (with ``alpha``).
    A stencil with fewer than 5 (2D) / 9 (3D) neighbours, or a singular moment matrix, raises
    :class:`TooFewNeighborsError` naming how many particles failed and a radius that gives them
    twice as many neighbours as unknowns.
    """

    method = "gfdm"
    supported = ("value", "gradient", "laplacian", "hessian")

    def __init__(self, neighbors, needs=("gradient", "laplacian"), *, order: int = 2, weight: str = "quartic",
                 alpha: float = 0.3, build: bool = True):
        if order not in (1, 2):
            raise InvalidInputError(f"OperatorGFDM order must be 1 or 2, got {order!r}")
        if weight not in GFDM_WEIGHTS:
            raise InvalidInputError(f"OperatorGFDM weight must be one of {', '.join(GFDM_WEIGHTS)}, got {weight!r}")
        needs_t = (needs,) if isinstance(needs, str) else tuple(needs)
        if order == 1 and any(k in ("laplacian", "hessian") for k in needs_t):
            raise InvalidInputError("a first-order GFDM stencil has no second derivatives: use order=2")
        self.order, self.weight, self.alpha = order, weight, float(alpha)
        self.flags = wp.zeros(1, dtype=wp.int32, device=neighbors.device)
        super().__init__(neighbors, needs_t, build=build)

    @property
    def unknowns(self) -> int:
        return KG.UNKNOWNS[(self.dim, self.order)]

    partial_rebuild = True

    allow_failed = False  # True: unsolvable stencils get zero weights and status 1 (no error)
    status = None  # with allow_failed: 1 where the stencil could not be solved (wp.array(int32, N))

    def _build_weights(self, x64, W, Ws, cols, rows):
        p, nl = self.particles, self.neighbors
        status = self.status if self.allow_failed and self.status is not None and self.status.shape[0] == p.n \
            else wp.zeros(p.n, dtype=wp.int32, device=p.device)  # kept: a partial rebuild writes its rows only
        self.flags.zero_()
        launch(KG.make_gfdm_kernel(self.dim, self.order), rows.shape[0],
               [rows, nl.offsets, nl.indices, x64, scalar(wp.float64, nl.radius), self.period64, GFDM_WEIGHTS[self.weight],
                scalar(wp.float64, self.alpha), cols, W, Ws, status, self.flags], p.device)
        if self.allow_failed:
            self.status = status
        elif self.flags.numpy()[0]:
            self._raise_failed(status, f"GFDM (order {self.order}): the moment matrix", self.unknowns)
