"""Meshfree operators: stencil weights built once per point layout and applied to fields."""

from .base import KINDS, Operator, components_for

__all__ = ["Operator", "KINDS", "components_for"]
