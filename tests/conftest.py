"""Shared fixtures: ``pytest --device cuda`` runs the same tests on the GPU."""

import numpy as np
import pytest
import warp as wp


def pytest_addoption(parser):
    parser.addoption("--device", default="cpu", help="Warp device for kernel tests: cpu, cuda or cuda:N")


@pytest.fixture(scope="session")
def device(request) -> str:
    name = request.config.getoption("--device")
    wp.init()
    if name.startswith("cuda") and not wp.is_cuda_available():
        pytest.exit(f"--device {name} asked for, but Warp finds no CUDA device", returncode=2)
    return name


@pytest.fixture
def rng():
    return np.random.default_rng(12345)
