"""Interpolation of particle fields to arbitrary points (formulas in :mod:`pntwrks_warp.kernels.interp`)."""

from __future__ import annotations

import numpy as np
import warp as wp

from ..errors import InvalidInputError, TooFewNeighborsError
from ..kernels import interp as KI
from ..kernels import smoothing as KW
from ..neighbors import NeighborList
from ..runtime import launch, scalar
from .base import _to_float64

__all__ = ["Interpolator"]


class Interpolator:
    """Weights from the particles to fixed query points, built once and applied to any field.

    Args:
        neighbors: the particles' :class:`NeighborList`; its ``radius`` is the stencil radius.
        points: ``(M, dim)`` query points (NumPy) or ``wp.array(vec3, M)``.
        order: 0 (Shepard average: exact for constants), 1 (linear moving least squares) or 2
            (quadratic): exact for polynomials of that degree.
        weight: ``"mls_gaussian"`` (with ``alpha``) or ``"quartic"``.
    A query point with too few particles around it for the basis raises
    :class:`TooFewNeighborsError` naming the points.
    """

    def __init__(self, neighbors: NeighborList, points, *, order: int = 2, weight: str = "mls_gaussian",
                 alpha: float = 0.3):
        if order not in (0, 1, 2):
            raise InvalidInputError(f"Interpolator order must be 0, 1 or 2, got {order!r}")
        kinds = {"mls_gaussian": KW.WEIGHT_MLS_GAUSSIAN, "quartic": KW.WEIGHT_QUARTIC}
        if weight not in kinds:
            raise InvalidInputError(f"Interpolator weight must be one of {', '.join(kinds)}, got {weight!r}")
        self.neighbors = neighbors
        p = self.particles = neighbors.particles
        self.offsets, self.indices = neighbors.query(points)
        q = neighbors._as_vec3(points)
        m = q.shape[0]
        dev = p.device
        q64 = q if q.dtype == wp.vec3d else _to_float64(q)
        x64 = p.x if p.x.dtype == wp.vec3d else _to_float64(p.x)
        self.w = wp.zeros(self.indices.shape[0], dtype=wp.float64, device=dev)
        status = wp.zeros(m, dtype=wp.int32, device=dev)
        flags = wp.zeros(1, dtype=wp.int32, device=dev)
        launch(KI.make_interp_kernel(p.dim, order), m,
               [self.offsets, self.indices, q64, x64, scalar(wp.float64, neighbors.radius), wp.vec3d(*p.domain.period3()), kinds[weight],
                scalar(wp.float64, alpha), self.w, status, flags], dev)
        if flags.numpy()[0]:
            bad = np.flatnonzero(status.numpy())
            raise TooFewNeighborsError(
                f"{bad.size} of {m} query points have too few particles within radius {neighbors.radius:.6g} "
                f"for an order-{order} fit (query indices: {', '.join(map(str, bad[:20]))})",
                particles=bad, required=1 + p.dim * (order >= 1),
            )
        self._perm_at_build = p.n_reorders

    def __call__(self, f) -> np.ndarray:
        """Interpolate a particle field (NumPy in the caller's order, or a ``wp.array`` in the
        set's current internal order: :mod:`pntwrks_warp.particles`) to the query points."""
        p = self.particles
        if p.n_reorders != self._perm_at_build:
            raise InvalidInputError("the particles were reordered since the interpolator was built: rebuild it")
        f, _ = p.from_user(f, "field")
        if f.shape != (p.n,) or f.dtype != p.dtype:
            raise InvalidInputError(f"field must hold {p.n} scalar values, got a wp.array of shape {f.shape}")
        out = wp.empty(self.offsets.shape[0] - 1, dtype=wp.float64, device=p.device)
        launch(KI.apply_rows, out.shape[0], [self.offsets, self.indices, self.w, f, out], p.device)
        return out.numpy()
