"""Shared fixtures: devices (CPU always, CUDA when present), dimensions and dtypes."""

import os

import numpy as np
import pytest

os.environ.setdefault("PNTWRKS_CPU_THREADS", "2")

from pntwrks_warp.runtime import init  # noqa: E402

init()
import warp as wp  # noqa: E402

DEVICES = ["cpu"] + (["cuda:0"] if wp.is_cuda_available() else [])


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
