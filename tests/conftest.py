"""Shared fixtures: devices (CPU always, CUDA when present), dimensions and dtypes."""

import os
import sys

import numpy as np
import pytest

os.environ.setdefault("PNTWRKS_CPU_THREADS", "2")

from pntwrks_warp.runtime import init  # noqa: E402

init()
import warp as wp  # noqa: E402

DEVICES = ["cpu"] + (["cuda:0"] if wp.is_cuda_available() else [])


def _has_pxr() -> bool:
    try:
        import pxr  # noqa: F401
    except ImportError:
        return False
    return True


HAS_PXR = _has_pxr()


def pytest_collection_modifyitems(config, items):
    """Only tests whose subject is USD carry the ``usd`` marker, and only they are skipped where
    usd-core is missing (the GPU machines); see ``_pxr_only_for_usd_tests``."""
    if not HAS_PXR:
        skip = pytest.mark.skip(reason="usd-core (pxr) is not installed")
        for item in items:
            if item.get_closest_marker("usd") is not None:
                item.add_marker(skip)


@pytest.fixture(autouse=True)
def _pxr_only_for_usd_tests(request, monkeypatch):
    """A test without the ``usd`` marker cannot import pxr, even where it is installed: one that
    needs it (a verification that writes run.usd only to get an output folder, say) errors here
    on every machine instead of being skipped on the GPU machines, where its CUDA run would then
    never happen."""
    if request.node.get_closest_marker("usd") is None:
        monkeypatch.setitem(sys.modules, "pxr", None)  # `import pxr` raises ImportError


@pytest.fixture(params=DEVICES)
def device(request):
    return request.param


@pytest.fixture(params=[2, 3])
def dim(request):
    return request.param


@pytest.fixture(params=["float32", "float64"])
def dtype(request):
    return request.param


@pytest.fixture
def rng():
    return np.random.default_rng(12345)


@pytest.fixture
def host_reads(monkeypatch):
    """Shapes of the arrays read back to the host (``wp.array.numpy``) from here on."""
    reads = []
    numpy = wp.array.numpy
    monkeypatch.setattr(wp.array, "numpy", lambda a: reads.append(a.shape) or numpy(a))
    return reads


@pytest.fixture(params=["one_pass", "two_pass"])
def neighbor_method(request, monkeypatch):
    """Both list-build methods, whatever the device would pick ("auto" reads this variable)."""
    monkeypatch.setenv("PNTWRKS_NEIGHBOR_METHOD", request.param)
    return request.param


@pytest.fixture(params=["hash", "cells"])
def neighbor_grid(request, monkeypatch):
    """Both grids of the lists (``wp.HashGrid``, the cell list), whatever the device would pick."""
    monkeypatch.setenv("PNTWRKS_NEIGHBOR_GRID", request.param)
    return request.param
