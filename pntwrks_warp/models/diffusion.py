"""Heat (parabolic) equation on fixed points: du/dt = beta lap u + s(x, t)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Union

from ..config import spec
from ..kernels import fields as KF
from ..runtime import launch
from .field import FieldModel

__all__ = ["ModelHeat"]


@dataclass
class HeatParams:
    diffusivity: float = spec(1.0, min=0.0, doc="beta [m^2/s]")
    source: Union[float, str] = spec(0.0, doc="s(x, y, z, r, t): number or expression [u/s]")


class ModelHeat(FieldModel):
    """``du/dt = beta lap u + s``; dt limited by beta times the Laplacian's spectral radius."""

    name = "heat"
    fields = ("u",)
    needs = ("laplacian",)
    Params = HeatParams

    def rhs(self, t, u, du):
        p = self.params
        lap = self.laplacian(u["u"], du["u"])
        src = self.expression_field(p.source, "physics.source", t)
        launch(KF.axpy, self.n, [self._scalar(p.diffusivity), lap, src, du["u"]], self.particles.device)

    def rates(self):
        beta = self.params.diffusivity
        return {"real": (beta * self.laplacian_radius(), f"diffusion beta = {beta:g} m^2/s")}
