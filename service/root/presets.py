"""Solver presets: the one source of the numerical settings of a study
(docs/guides/studies.md#converged-by-default).

``converged`` (the default) reads a certified converged modulus: the step
from a power iteration of the bond stiffness, a mass-proportional damping at
0.7 of critical for the specimen's slowest axial mode (lowered, run by run, to
critical for a slower mode it overdamps: ``orthodem.kernels.measure.adapted_drag``), rigid plates (an exact
unilateral constraint), the specimen's rigid rotation suppressed, a
compression starting from the affine compression between the plates
(``orthodem.kernels.step``, "Loading"), and a reading only once
kinetic/elastic energy, out-of-balance force and the change of E over a
first-mode period are all small (``orthodem.kernels.measure``). ``paper`` is
the paper's literal method: the Gershgorin step, bond damping alone, penalty
plates, a free specimen, the plate ramped from rest, read at kinetic/elastic
energy below 1e-4 (``None``: a figure not checked).
The kernels' ``SolverOptions`` defaults are ``converged``; the study spec's
``solver`` fields default to the chosen preset's.
"""

SOLVER_PRESETS = {
    "converged": {
        "time_step": "power", "local_damping": 0.0, "mass_damping": 0.7, "mass_damping_adaptive": True,
        "safety": 0.9,
        "tolerance": 1.0e-6, "residual_tol": 1.0e-3, "e_change_tol": 1.0e-4,
        "contact": "rigid", "contact_stiffness": 1.0, "rotation": "suppressed",
        "load_periods": 3.0, "check_every": 50, "start": "affine",
    },
    "paper": {
        "time_step": "bound", "local_damping": 0.0, "mass_damping": 0.0, "mass_damping_adaptive": False,
        "safety": 0.9,
        "tolerance": 1.0e-4, "residual_tol": None, "e_change_tol": None,
        "contact": "penalty", "contact_stiffness": 1.0, "rotation": "free",
        "load_periods": 3.0, "check_every": 50, "start": "ramp",
    },
}
"""Solver fields of each preset; ``None`` leaves a certificate figure unchecked."""

DEFAULT_PRESET = "converged"
