"""Every model a scene can name exists, documents its parameters and ships a built-in scene."""

import dataclasses

import pytest

from pntwrks_warp.models import MODEL_NAMES, model_class
from pntwrks_warp.scene import builtin_scenes, load_scene


@pytest.mark.parametrize("name", MODEL_NAMES)
def test_model_imports_and_documents_its_parameters(name):
    cls = model_class(name)
    params = getattr(cls, "Params", None)
    if params is not None:
        for f in dataclasses.fields(params):
            assert f.metadata.get("doc"), f"{name}: physics.{f.name} has no doc"


@pytest.mark.parametrize("name", MODEL_NAMES)
def test_model_has_a_builtin_scene(name):
    models = {n: load_scene(p).scene.model for n, p in builtin_scenes().items()}
    assert name in models.values(), f"no built-in scene runs model {name!r}"
