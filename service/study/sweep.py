"""Study sets: many studies run as one (``orthodem sweep``), and the paper's full sweep.

A set file is ``{"name": ..., "studies": [spec, ...]}`` (or a bare list of
specs); every spec is a study spec (docs/reference/spec.md). ``run_studies`` runs all
their runs as worlds of the same batches and shares packings between studies
of equal specimen geometry, so a set costs far less than its studies one by
one; each study's result is the one it gets alone, except ``timing``, which
is the whole set's (wall time, and bond-steps over the set's stepping time).

``paper_sweep`` is the whole paper as one set (``orthodem sweep --paper``,
docs/guides/studies.md#study-sets):

- the regular arrangement, in-axis X/Y/Z and off-axis 0-90 deg;
- the packed arrangement, each of the four laws, ``replicates`` packings,
  in-axis X/Y/Z and off-axis 0-90 deg (0 and 90 deg included so that each
  study carries its own Hankinson reference and NRMSE);
- the anisotropy sweep: ``E_bi`` in {5, 25, 50, 75, 100, 125} MPa with
  ``E_bj = 5`` MPa and ``E_bk = 1`` MPa, each law, in-axis X/Y/Z.

Every run is read at the paper's 5 % plate travel only (1,253 runs at paper size):
``small_strain`` adds the small-strain read of each run (``tests.small_strain``, a
default of a study spec) and doubles the runs.

The packed studies share one set of ``replicates`` packings (seeds 1...).
"""

from __future__ import annotations

from orthodem.paper import LAWS, PAPER_ANGLES
from orthodem.schemas.spec import SpecError, StudySpec, parse_spec

SWEEP_E_BI = (5e6, 25e6, 50e6, 75e6, 100e6, 125e6)


def paper_sweep(replicates: int = 10, size: float = 0.01, solver: dict | None = None,
                small_strain: float | None = None) -> list[StudySpec]:
    """The paper's studies as one set (see the module docstring); ``solver`` overrides solver fields,
    ``small_strain`` [1] adds each run's small-strain read (default: the paper's 5 % read alone)."""
    solver = solver or {}
    specimen = {"arrangement": "packed", "size": size, "replicates": replicates}
    specs = [{"name": "regular", "specimen": {"arrangement": "regular", "size": size},
              "tests": {"in_axis": ["x", "y", "z"], "off_axis_deg": PAPER_ANGLES}}]
    for law in LAWS:
        specs.append({"name": f"packed {law}", "specimen": specimen, "bonds": {"law": law},
                      "tests": {"in_axis": ["x", "y", "z"], "off_axis_deg": PAPER_ANGLES}})
    for law in LAWS:
        for e_bi in SWEEP_E_BI:
            specs.append({"name": f"sweep {law} E_bi={e_bi / 1e6:g} MPa", "specimen": specimen,
                          "bonds": {"law": law, "young_modulus": {"i": e_bi, "j": 5e6, "k": 1e6}},
                          "tests": {"in_axis": ["x", "y", "z"], "off_axis_deg": []}})
    return [parse_spec(dict(s, solver=solver, tests=dict(s["tests"], small_strain=small_strain))) for s in specs]


def parse_set(data, max_elements: int | None = None) -> tuple[str, list[StudySpec]]:
    """Name and specs of a set file's content (a dict with ``studies`` or a list)."""
    if isinstance(data, dict):
        unknown = set(data) - {"name", "studies"}
        if unknown:
            raise SpecError([f"{sorted(unknown)[0]}: unknown field of a study set (name, studies)"])
        name, studies = data.get("name", "set"), data.get("studies")
    else:
        name, studies = "set", data
    if not isinstance(studies, list) or not studies:
        raise SpecError(["studies: a study set needs a non-empty list of study specs"])
    specs, errors = [], []
    for k, s in enumerate(studies):
        try:
            specs.append(parse_spec(s, max_elements=max_elements))
        except SpecError as exc:
            errors += [f"studies.{k}.{m}" for m in exc.messages]
    if errors:
        raise SpecError(errors)
    return str(name), specs
