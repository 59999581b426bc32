"""What the particle models that do not derive from FieldModel (``wcsph``, ``solid``) share."""

from __future__ import annotations

import math

import numpy as np
import warp as wp

from ..errors import InvalidSceneError

__all__ = ["ParticleModelBase"]


class ParticleModelBase:
    """The clock, field access and the range check of initial values (each subclass sets
    ``particles``, ``t0``, ``n_steps`` and ``dt_used``)."""

    def _check_output_fields(self, default) -> None:
        """``output.fields`` (``default`` where the scene gives none), each a field of the model."""
        out = self.scene.output
        if out.fields is None:
            out.fields = list(default)
        for name in out.fields:
            if name not in self.output_fields:
                raise InvalidSceneError(f"output.fields: the {self.name} model has no field {name!r}; it has "
                                        f"{', '.join(self.output_fields)}")

    def _fits(self, value: float, what: str) -> None:
        fi = np.finfo(np.float64 if self.particles.dtype == wp.float64 else np.float32)
        if not (math.isfinite(value) and float(fi.tiny) <= abs(value) <= float(fi.max)):
            raise InvalidSceneError(f"{what} = {value:g} is outside the range of {fi.dtype} (the precision of the "
                                    "scene's fields, scene.dtype)")

    @property
    def t(self) -> float:
        return self.t0 + self.n_steps * (self.dt_used or 0.0)

    def _f(self, name):
        return self.particles.fields[name]
