"""Shared test fixtures: the per-device fixture and small helpers.

The Warp kernel cache is left alone (never cleared here): cold compiles take minutes on a CPU.
"""

import logging

import numpy as np
import pytest
import warp as wp

wp.config.log_level = logging.WARNING  # silence per-module load messages
wp.init()


def _devices():
    devices = ["cpu"]
    if wp.is_cuda_available():
        devices.append("cuda:0")
    return devices


@pytest.fixture(params=_devices())
def device(request):
    """Yields "cpu" always and "cuda:0" when Warp sees a GPU; the test body runs under that device."""
    with wp.ScopedDevice(request.param):
        yield request.param


@pytest.fixture
def rng():
    """A fresh, seeded NumPy generator per test."""
    return np.random.default_rng(12345)
