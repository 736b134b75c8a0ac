"""``registry.preload`` loads, before a batch runs, every kernel module the batch launches, each in
the block size it is launched with: a run after it loads nothing more (a module compiled in the
middle of the stepping costs its compile there, one module after another)."""

import json
from pathlib import Path

from orthodem.kernels.batch import Batch
from orthodem.kernels.tuning import bond_exchange
from orthodem.kernels.precision import precision
from orthodem.kernels.registry import batch_kernels, preload
from orthodem.kernels.types import SolverOptions
from orthodem.schemas.spec import parse_spec
from orthodem.service.study.driver import load_kernels, run_precision

from .helpers import lattice_world

EXAMPLE = Path(__file__).parent.parent / "examples" / "regular_in_axis_small.json"


def test_a_run_after_the_preload_loads_no_module(device):
    options = SolverOptions(precision="float64", time_step="power", max_steps=400)
    modules = list(dict.fromkeys(k.module for k in batch_kernels(precision("float64"), bond_exchange(device)).values()))
    for m in modules:
        m.unload()  # loaded by earlier tests: the preload must load them itself
    preload(device, precision("float64"), workers=2)
    loaded = {m.name: set(m.execs) for m in modules}
    assert all(loaded.values()), [name for name, execs in loaded.items() if not execs]
    results = Batch([lattice_world(3), lattice_world(4, axis=1)], options, device=device).run()
    assert all(r.steps > 0 for r in results)
    assert {m.name: set(m.execs) for m in modules} == loaded


def test_a_set_stepped_elsewhere_loads_no_batch_kernels(device):
    """Runs stepped in Ray tasks (``RayRunner.steps_here`` False) leave this process's batch
    modules unloaded; a set stepped here loads them all before it starts."""
    spec = parse_spec(json.loads(EXAMPLE.read_text()))
    kernels = batch_kernels(precision(run_precision(spec, device)), bond_exchange(device))
    modules = list(dict.fromkeys(k.module for k in kernels.values()))
    for m in modules:
        m.unload()
    load_kernels([spec], device, batches=False)
    assert not any(m.execs for m in modules)
    load_kernels([spec], device)
    assert all(m.execs for m in modules)


def test_the_kernels_launched_in_blocks_are_those_the_preload_loads_in_blocks(device, monkeypatch):
    """``registry.BLOCKED`` names every kernel launched through ``blocks.launch_blocked`` (a kernel
    left out is preloaded in Warp's default block size, and a GPU run then compiles it again in
    its own, mid-run: ``power_apply`` was, caught on an H200). On a CPU every block is one
    thread, so this checks the names; ``test_a_run_after_the_preload_loads_no_module`` the sizes
    on a GPU."""
    from orthodem.kernels import spectrum, stages
    from orthodem.kernels.registry import BLOCKED

    names = {id(k): name for name, k in batch_kernels(precision("float64")).items()}
    launched = set()
    for module in (stages, spectrum):
        real = module.launch_blocked

        def spy(kernel, *args, _real=real, **kwargs):
            launched.add(names[id(kernel)])
            return _real(kernel, *args, **kwargs)

        monkeypatch.setattr(module, "launch_blocked", spy)
    options = SolverOptions(precision="float64", time_step="power", max_steps=400)
    Batch([lattice_world(3)], options, device=device).run()
    assert launched == set(BLOCKED)
