"""Normalised (Shepard-corrected) SPH operators; formulas in :mod:`pntwrks_warp.kernels.sph`."""

from __future__ import annotations

import numpy as np
import warp as wp

from ..errors import InvalidInputError, NeighborError
from ..kernels import smoothing as KW
from ..kernels import sph as KSPH
from ..runtime import launch, scalar
from .base import Operator

__all__ = ["OperatorSPH", "SPH_KERNELS"]

SPH_KERNELS = {"gaussian": KW.KERNEL_GAUSSIAN, "cubic": KW.KERNEL_CUBIC, "wendland": KW.KERNEL_WENDLAND}
_GRAD = {"renormalized": KSPH.GRAD_RENORMALIZED, "difference": KSPH.GRAD_DIFFERENCE, "zero_order": KSPH.GRAD_ZERO_ORDER}
_LAP = {"taylor": KSPH.LAP_TAYLOR, "zero_order": KSPH.LAP_ZERO_ORDER}


class OperatorSPH(Operator):
    """SPH interpolation and derivatives on the neighbour lists' support radius.

    Args:
        neighbors: the :class:`NeighborList`; its ``radius`` is the kernel's support.
        needs: any of ``"value"``, ``"gradient"``, ``"laplacian"``.
        kernel: ``"gaussian"``, ``"cubic"`` or ``"wendland"``.
        gradient: ``"renormalized"`` (exact for linear fields), ``"difference"`` or ``"zero_order"``.
        laplacian: ``"taylor"`` (Brookshaw) or ``"zero_order"``.
    Orders: the renormalized gradient is exact for linear fields (first order on irregular
    points); the Laplacian forms are consistent on regular lattices only and lose consistency on
    irregular points (their error does not vanish with h there); Shepard interpolation is exact
    for constants.
    """

    method = "sph"
    supported = ("value", "gradient", "laplacian")

    def __init__(self, neighbors, needs=("gradient",), *, kernel="wendland", gradient="renormalized",
                 laplacian="taylor", build=True):
        for name, value, table in (("kernel", kernel, SPH_KERNELS), ("gradient", gradient, _GRAD),
                                   ("laplacian", laplacian, _LAP)):
            if value not in table:
                raise InvalidInputError(f"OperatorSPH {name} must be one of {', '.join(table)}, got {value!r}")
        self.kernel, self.gradient_form, self.laplacian_form = kernel, gradient, laplacian
        self.flags = wp.zeros(1, dtype=wp.int32, device=neighbors.device)
        super().__init__(neighbors, needs, build=build)

    partial_rebuild = True

    def _build_weights(self, x64, W, Ws, cols, rows):
        p, nl = self.particles, self.neighbors
        vol = wp.array(p.volume.numpy().astype(np.float64), dtype=wp.float64, device=p.device)
        self.flags.zero_()
        launch(KSPH.sph_weights, rows.shape[0],
               [rows, nl.offsets, nl.indices, x64, vol, scalar(wp.float64, nl.radius), self.period64,
                self.dim, SPH_KERNELS[self.kernel],
                _GRAD[self.gradient_form], _LAP[self.laplacian_form], cols, W, Ws, self.flags], p.device)
        if self.flags.numpy()[0]:
            counts = nl.counts_within().numpy()
            raise NeighborError(
                f"renormalisation matrix singular for some particles (fewest neighbours within the support: "
                f"{int(counts.min())}); use a larger support radius or gradient='difference'"
            )
