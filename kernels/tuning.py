"""CUDA compile options of the step kernels: ``launch_bounds`` per kernel and precision.

``launch_bounds = (threads, blocks)`` tells the compiler that a block has at
most ``threads`` threads and that ``blocks`` of them should fit an SM at once,
so it caps the registers a thread may use (65,536 / (threads x blocks)). The
three step kernels use 84 to 124 registers a thread, so two blocks of 256 fit an
SM (25 % occupancy, ncu on an H200) and their memory latency is poorly hidden;
three blocks (85 registers) hide it better where the spills that the cap forces
cost less than the latency they hide. Only the pairs measured faster are listed;
the CPU ignores them.

Measured on one H200 (``orthodem bench --packed --worlds 400 --steps 100``,
10.45 M bonds, one launch of each kernel). "Without" and "with" come from two
calls on two machines of one kind, so the two columns are not from one call:

=============  =========  ============  ===============
kernel         precision  without [ms]  with (256, 3)
=============  =========  ============  ===============
elem_predict   float64    0.614         0.545
bond_forces    float64    1.087         0.860
elem_correct   float32    1.248         0.983
=============  =========  ============  ===============

Left out because they were not faster (three blocks against two, in one call;
measured on the CSR-slot layout that was reverted afterwards): ``elem_correct``
in float64 (1.280 against 1.513 ms: the spills cost more than they hide),
``bond_forces`` in float32 (0.751 against 0.826 ms) and ``elem_predict`` in
float32 (0.276 against 0.308 ms). Four blocks (64 registers), float64: ``bond_forces``
1.328 ms (three: 1.224, two: 1.429), ``elem_predict`` 0.713 and ``elem_correct``
1.589, both slower than with two (0.617, 1.244).
"""

LAUNCH_BOUNDS: dict[tuple[str, str], tuple[int, int]] = {
    ("elem_predict", "float64"): (256, 3),
    ("bond_forces", "float64"): (256, 3),
    ("elem_correct", "float32"): (256, 3),
}
"""(kernel name, precision name) -> (most threads per block, blocks per SM to fit)."""


def kernel_options(name: str, precision: str) -> dict:
    """The ``wp.kernel`` keyword options of kernel ``name`` in ``precision`` ("float32" or "float64")."""
    bounds = LAUNCH_BOUNDS.get((name, precision))
    return {"launch_bounds": bounds} if bounds else {}
