"""Least-squares operators with a complete polynomial basis: plain (``ls``), weighted (``wls``)
and moving (``mls``) least squares; formulas in :mod:`pntwrks_warp.kernels.mls`."""

from __future__ import annotations

import numpy as np  # noqa: F401  (used by the docstring example)
import warp as wp

from ..errors import InvalidInputError
from ..kernels import mls as KM
from ..kernels import smoothing as KW
from ..runtime import launch, scalar
from .base import Operator

__all__ = ["OperatorMLS", "MLS_METHODS", "MLS_WEIGHTS"]

MLS_METHODS = ("mls", "wls", "ls")
MLS_WEIGHTS = {"mls_gaussian": KW.WEIGHT_MLS_GAUSSIAN, "quartic": KW.WEIGHT_QUARTIC}


class OperatorMLS(Operator):
    r"""LS / WLS / MLS values and derivatives on the support radius R of the neighbour lists.

    The stencil of particle i is i itself and its neighbours within R; the basis is the
    complete polynomial of degree ``order`` (constant included) in :math:`(x - x_i)/R`.

    * ``ls``: unit weights; ``wls``: :math:`w_j = w(|x_j - x_i|)`. Value and derivatives are
      those of the fitted polynomial at :math:`x_i`, :math:`a = A^{-1} P^T W u`.
    * ``mls``: shape functions :math:`N_j(x) = p(x)^T A(x)^{-1} w(|x - x_j|) p_j` with the
      weight moving with x, differentiated exactly at :math:`x = x_i` (Belytschko, Krongauz,
      Fleming & Organ 1996). Value weights are a partition of unity, not interpolating.

    Args:
        neighbors: the :class:`NeighborList`; its ``radius`` is the stencil radius R.
        needs: any of ``"value"``, ``"gradient"``, ``"laplacian"``, ``"hessian"`` (the last
            two need ``order=2``).
        method: ``"mls"``, ``"wls"`` or ``"ls"``.
        order: 1 (3 terms in 2D, 4 in 3D: exact for linears, gradient O(h)) or 2 (6 / 10 terms:
            exact for quadratics, gradient O(h^2), second derivatives O(h)).
        weight: ``"mls_gaussian"`` (truncated Gaussian, shape parameter ``alpha``) or
            ``"quartic"`` :math:`(1-q)^3(1+3q)`; ignored by ``ls``.
        alpha: MLS Gaussian width relative to R.

    A stencil with fewer members than basis terms, or a singular / ill-conditioned moment
    matrix, raises :class:`TooFewNeighborsError` naming the particles and a radius that gives
    them twice as many neighbours as terms.

    Example:
        >>> import numpy as np
        >>> from pntwrks_warp.geometry import Box, generate
        >>> from pntwrks_warp.neighbors import NeighborList
        >>> from pntwrks_warp.particles import ParticleSet
        >>> ps = ParticleSet.from_cloud(generate(Box([0, 0], [1, 1]), 0.1, method="jittered"),
        ...                             dtype="float64", device="cpu")
        >>> op = OperatorMLS(NeighborList(ps, 0.3), ("value", "gradient"), method="mls")
        >>> x = ps.positions()  # the caller's order: operators take and return NumPy in it
        >>> g = op.gradient(3.0 * x[:, 0] - x[:, 1])
        >>> g.shape, bool(np.allclose(g, [3.0, -1.0]))
        ((121, 2), True)
    """

    supported = ("value", "gradient", "laplacian", "hessian")

    def __init__(self, neighbors, needs=("gradient", "laplacian"), *, method: str = "mls", order: int = 2,
                 weight: str = "mls_gaussian", alpha: float = 0.3, build: bool = True):
        if method not in MLS_METHODS:
            raise InvalidInputError(f"OperatorMLS method must be one of {', '.join(MLS_METHODS)}, got {method!r}")
        if order not in (1, 2):
            raise InvalidInputError(f"OperatorMLS order must be 1 or 2, got {order!r}")
        if weight not in MLS_WEIGHTS:
            raise InvalidInputError(f"OperatorMLS weight must be one of {', '.join(MLS_WEIGHTS)}, got {weight!r}")
        if not (float(alpha) > 0.0):
            raise InvalidInputError(f"OperatorMLS alpha must be > 0, got {alpha!r}")
        needs_t = (needs,) if isinstance(needs, str) else tuple(needs)
        if order == 1 and any(k in ("laplacian", "hessian") for k in needs_t):
            raise InvalidInputError(f"a first-order {method} basis has no second derivatives: use order=2")
        self.method, self.order, self.weight, self.alpha = method, order, weight, float(alpha)
        self.flags = wp.zeros(1, dtype=wp.int32, device=neighbors.device)
        super().__init__(neighbors, needs_t, build=build)

    @property
    def unknowns(self) -> int:
        return KM.TERMS[(self.dim, self.order)]

    partial_rebuild = True

    def _build_weights(self, x64, W, Ws, cols, rows):
        p, nl = self.particles, self.neighbors
        status = wp.zeros(p.n, dtype=wp.int32, device=p.device)
        self.flags.zero_()
        wkind = KM.WEIGHT_UNIT if self.method == "ls" else MLS_WEIGHTS[self.weight]
        launch(KM.make_mls_kernel(self.dim, self.order, self.method == "mls"), rows.shape[0],
               [rows, nl.offsets, nl.indices, x64, scalar(wp.float64, nl.radius), self.period64, wkind, scalar(wp.float64, self.alpha),
                cols, W, Ws, status, self.flags], p.device)
        if self.flags.numpy()[0]:
            self._raise_failed(status, f"{self.method.upper()} (order {self.order}): the moment matrix", self.unknowns)
