"""orthodem from Python: a small regular lattice, its in-axis moduli against eq. (2), and a table.

    .venv/bin/python examples/python_api.py

Runs in about ten seconds on a CPU (CI runs it).
"""

import math

import orthodem

R = 2.381e-4  # element radius [m]
spec = {
    "name": "python API example",
    "specimen": {"arrangement": "regular", "size": 6 * 2 * R, "element_radius": R},
    "bonds": {"young_modulus": {"i": 1.0e8, "j": 5.0e6, "k": 1.0e6}},
    "tests": {"in_axis": ["x", "y", "z"], "off_axis_deg": [], "strain": 0.01},
    "solver": {"device": "cpu"},
}

study = orthodem.run(spec, progress=False)
for axis, bond_modulus in zip("xyz", (1.0e8, 5.0e6, 1.0e6)):
    measured = study.result["in_axis"][axis]["E"]
    closed_form = bond_modulus * math.pi / 4  # eq. (2) with r_b = r
    print(f"E_{axis} = {measured / 1e6:8.4f} MPa  (eq. 2: {closed_form / 1e6:8.4f} MPa)")
print("warnings:", study.warnings or "none")
try:
    print(study.table()[["test", "axis", "E [Pa]", "steps [1]", "converged"]])
except ImportError as exc:  # pandas is optional
    print(exc)
