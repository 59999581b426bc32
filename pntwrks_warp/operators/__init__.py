"""Meshfree operators: stencil weights built once per point layout and applied to fields."""

from .base import KINDS, Operator, components_for
from .gfdm import OperatorGFDM
from .sph import OperatorSPH

__all__ = ["Operator", "OperatorGFDM", "OperatorSPH", "KINDS", "components_for"]
