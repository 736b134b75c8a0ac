"""What a study (or a calibration) will cost before it runs: runs x elements x expected steps,
turned into seconds on the device the workers use (``POST /v1/estimate``, the dashboard's cost
line). A rule of thumb from the measured rates (docs/internals/study.md#cost-estimate), not a
promise: a run that converges slowly takes longer, a GPU's first process compiles its kernels."""

from __future__ import annotations

from orthodem.schemas.spec import CalibrationSpec, StudySpec

STEPS = {"regular in-axis": 600, "regular off-axis": 5_000, "packed": 2_000, "shear": 2_000}
"""Steps a run typically takes to its certified reading with the converged default (paper size:
a lattice along an axis 600, its off-axis cuts 2,450-19,250, packings 1,550-5,650)."""
BOND_STEPS_PER_S = {"cpu": 7.0e6, "cuda": 9.0e9}
"""Bond-steps per second of the stepping: one CPU process (the full step of a paper-size lattice in
float64, 7.3e6), one H100 (the paper's sweep launched 7.6e10 bond-steps in 8.4 s)."""
PACKING_S_PER_SPHERE = {"cpu": 1.1e-3, "cuda": 3.0e-6}
"""Packing [s per sphere]: a paper-size packing (11,538 spheres) takes 10-14 s on a CPU; the
sweep's 40 packings took 1.36 s together on an H100."""
START_S = 2.0
"""Kernel load from a warm cache and the specimens' set-up around the stepping [s]."""
NEWTON_POINTS = 8
"""Iterations a Newton calibration may take (its default ``max_iterations``)."""


def _kind(device: str) -> str:
    return "cuda" if device.startswith("cuda") else "cpu"


def study_cost(spec: StudySpec, device: str) -> dict:
    """``{"runs", "elements", "expected_steps", "seconds", "device"}`` of ``spec`` on ``device``:
    ``elements`` of one specimen, ``expected_steps`` summed over the runs, ``seconds`` the wall."""
    t, s = spec.tests, spec.specimen
    reads = 1 if t.small_strain is None else 2
    in_axis, off_axis = len(t.in_axis) * reads, sum(len(a) for a in t.planes().values()) * reads
    if s.arrangement == "regular":
        steps = in_axis * STEPS["regular in-axis"] + off_axis * STEPS["regular off-axis"]
        bonds_per_element = 3.0
    else:
        steps = (in_axis + off_axis) * STEPS["packed"]
        bonds_per_element = s.coordination / 2
    steps = (steps + len(t.shear) * STEPS["shear"]) * s.replicates
    elements = s.estimated_elements()
    kind = _kind(device)
    packing = s.replicates * elements * PACKING_S_PER_SPHERE[kind] if s.arrangement == "packed" else 0.0
    stepping = steps * elements * bonds_per_element / BOND_STEPS_PER_S[kind]
    return {"runs": spec.runs(), "elements": elements, "expected_steps": int(steps),
            "seconds": START_S + packing + stepping, "device": device}


def calibration_cost(cal: CalibrationSpec, device: str) -> dict:
    """The cost of a calibration: its generations (a search) or its Newton iterations, each a batch
    of ``cal.batch_runs()`` runs of the calibration's study, and a packed search's fresh packings."""
    study = cal.study()
    one = study_cost(study, device)
    if cal.search is not None:
        batches = cal.search.budget // cal.search.popsize + 1     # the generations and the final run
    else:
        batches = 1 if cal.specimen.arrangement == "regular" else NEWTON_POINTS  # eq. (2) and a check
    per_run = (one["seconds"] - START_S) / max(one["runs"], 1)
    runs = cal.batch_runs() * batches + cal.fresh_runs()
    return {"runs": runs, "elements": one["elements"],
            "expected_steps": int(one["expected_steps"] / max(one["runs"], 1) * runs),
            "seconds": START_S + per_run * runs, "device": device}
