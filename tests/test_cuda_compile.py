"""Every kernel compiles for a GPU, also on a machine without one: Warp's NVRTC compiles each
kernel's module for an NVIDIA architecture (sm_90, the H100's; codegen and compile, not a run),
so CI on a CPU catches a kernel that builds for the CPU only. ``pytest --device cuda`` runs the
kernels themselves through every other test."""

import tempfile

import pytest
import warp as wp

from orthodem.kernels.registry import all_kernels

ARCH = 90
"""The architecture compiled for (H100, H200)."""

MODULES: dict[str, object] = {}
"""Each Warp module once (the packing kernels share one), by the name of its first kernel."""
for _name, _kernel in all_kernels().items():
    if all(m is not _kernel.module for m in MODULES.values()):
        MODULES[_name] = _kernel.module


@pytest.fixture(scope="module")
def nvrtc():
    if ARCH not in wp.get_cuda_supported_archs():
        pytest.skip(f"this Warp build cannot compile for sm_{ARCH}")


@pytest.mark.parametrize("name", list(MODULES))
def test_the_kernel_compiles_for_the_gpu(nvrtc, name):
    with tempfile.TemporaryDirectory() as d:
        wp.compile_aot_module(MODULES[name], arch=ARCH, module_dir=d)


def test_the_launch_bounds_admit_the_blocks_launched():
    """A kernel compiled with ``launch_bounds = (threads, blocks)`` fails to launch with more than
    ``threads`` threads a block: each bounded step kernel carries its bound (``tuning.py``), the
    bound admits the block it is launched with (``elem_correct``: ``CUDA_ELEMENT_BLOCK``; the
    others: Warp's default, 256) and asks for at least two blocks an SM (one needs no bound)."""
    from orthodem.kernels.tuning import CUDA_ELEMENT_BLOCK
    from orthodem.kernels.tuning import LAUNCH_BOUNDS

    launched = {"elem_correct": CUDA_ELEMENT_BLOCK, "elem_predict": 256, "bond_forces": 256}
    kernels = all_kernels()
    for (name, precision), (threads, blocks) in LAUNCH_BOUNDS.items():
        (kernel,) = [k for key, k in kernels.items() if key.endswith(f".{name}[{precision}]")]
        assert kernel.options.get("launch_bounds") == (threads, blocks), (name, precision)
        assert threads >= launched[name] and blocks >= 2, (name, precision)
