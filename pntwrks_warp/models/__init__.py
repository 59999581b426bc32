"""Models (PDEs and particle motions) that a scene can run, by name."""

from .tracers import ModelTracers

__all__ = ["MODELS", "ModelTracers"]

MODELS = {"tracers": ModelTracers}
