"""Models (PDEs and particle motions) that a scene can run, by name (``MODELS[name]``)."""

from __future__ import annotations

import importlib
from collections.abc import Mapping

from .registry import MODEL_NAMES, MODEL_PATHS

__all__ = ["MODELS", "MODEL_NAMES", "model_class"]


def model_class(name: str):
    """The class of model ``name`` (imports its module)."""
    module, cls = MODEL_PATHS[name].split(":")
    return getattr(importlib.import_module(module), cls)


class _Models(Mapping):
    def __getitem__(self, name):
        if name not in MODEL_PATHS:
            raise KeyError(name)
        return model_class(name)

    def __iter__(self):
        return iter(MODEL_PATHS)

    def __len__(self):
        return len(MODEL_PATHS)


MODELS = _Models()
