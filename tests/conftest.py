"""Shared fixtures: every kernel test runs on ``cpu`` and, when a GPU is present, on ``cuda:0``."""

import numpy as np
import pytest
import torch

from sandwarp.warp_bridge import init_warp

init_warp()


def _devices():
    import warp as wp

    out = ["cpu"]
    if wp.is_cuda_available() and torch.cuda.is_available():
        out.append("cuda:0")
    return out


DEVICES = _devices()


@pytest.fixture(params=DEVICES)
def device(request):
    """A torch device string: each test using it runs once per available device."""
    return request.param


@pytest.fixture
def rng():
    return np.random.default_rng(1234)
