"""Shared fixtures: devices (CPU always, CUDA when present), dimensions and dtypes."""

import os

import numpy as np
import pytest

os.environ.setdefault("PNTWRKS_CPU_THREADS", "2")

from pntwrks_warp.runtime import init  # noqa: E402

init()
import warp as wp  # noqa: E402

DEVICES = ["cpu"] + (["cuda:0"] if wp.is_cuda_available() else [])


def pytest_collection_modifyitems(config, items):
    """usd-core is a dependency, so CI runs every ``usd`` test; the GPU machines lack it."""
    try:
        import pxr  # noqa: F401
    except ImportError:
        skip = pytest.mark.skip(reason="usd-core (pxr) is not installed")
        for item in items:
            if "usd" in item.keywords:
                item.add_marker(skip)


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
