"""Meshfree operators: stencil weights built once per point layout and applied to fields."""

from .base import KINDS, Operator, components_for
from .gfdm import OperatorGFDM
from .mls import OperatorMLS
from .rbf import OperatorRBF
from .sph import OperatorSPH

__all__ = ["Operator", "OperatorGFDM", "OperatorMLS", "OperatorRBF", "OperatorSPH", "KINDS", "components_for"]
