"""Docstring examples run."""

import doctest
import importlib

import pytest

MODULES = ["pntwrks_warp.geometry", "pntwrks_warp.colormaps", "pntwrks_warp.writers"]


@pytest.mark.parametrize("name", MODULES)
def test_docstring_examples(name):
    result = doctest.testmod(importlib.import_module(name), optionflags=doctest.ELLIPSIS)
    assert result.attempted > 0 and result.failed == 0
