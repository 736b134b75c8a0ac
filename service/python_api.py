"""The Python API: ``import orthodem`` then ``orthodem.run(spec)`` in a script or a notebook.

Every function takes a spec as a dict, as the pydantic model of
``orthodem.schemas`` or as the path of a JSON file, validates it (a bad spec
raises ``orthodem.schemas.SpecError`` naming the field and the rule, as the
CLI's exit code 2 and the API's 422 do) and returns a typed answer whose
``.result`` is the result JSON (docs/reference/result.md) as a dict:

- ``run(spec)`` -> ``Study``: one study (``.result``, ``.warnings``,
  ``.table()`` of the runs and ``.curve()`` of the off-axis curve as pandas
  DataFrames, ``.save(json=..., h5=...)``);
- ``sweep(studies)`` -> ``StudySet``: studies run as one (shared batches and
  packings), ``.studies`` one ``Study`` each;
- ``calibrate(target)`` -> ``Calibration``: bond moduli for target moduli, or
  with a ``search`` block the batched search (``.parameters``, ``.history()``);
- ``specimen(spec, replicate)`` -> ``Specimen``: one built specimen (arrays,
  ``.save(h5)``).

Progress: ``progress=True`` (default) draws a tqdm bar (``tqdm.auto``: a
widget in notebooks), ``False`` nothing, a callable gets ``(fraction,
message)``. ``device`` overrides ``solver.device`` (``"cpu"``, ``"cuda"``,
``"cuda:N"``). Specimens larger than ``ORTHODEM_MAX_ELEMENTS`` are refused as
by the CLI.
"""

from __future__ import annotations

import html
import json
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Union

from tqdm.auto import tqdm

from orthodem.schemas.result import CalibrationResult, SetResult, StudyResult
from orthodem.schemas.spec import CalibrationSpec, SpecError, StudySpec, parse_spec
from orthodem.service import study as study_code
from orthodem.service.settings import Settings

Progress = Union[bool, Callable[[float, str], None]]
SpecLike = Union[dict, StudySpec, str, Path]


def _data(spec, what: str) -> dict:
    """A spec as a plain dict: from a dict, a pydantic model or a JSON file."""
    if isinstance(spec, (StudySpec, CalibrationSpec)):
        return spec.model_dump(mode="json")
    if isinstance(spec, (str, Path)):
        try:
            spec = json.loads(Path(spec).read_text())
        except FileNotFoundError:
            raise SpecError([f"{what} file {str(spec)!r} not found"]) from None
        except json.JSONDecodeError as exc:
            raise SpecError([f"{what} file {str(spec)!r} is not valid JSON: {exc}"]) from None
    if not isinstance(spec, dict):
        raise SpecError([f"the {what} must be a JSON object (dict), not {type(spec).__name__}"])
    return spec


def _max_elements(max_elements: int | None) -> int:
    if max_elements is not None:
        return max_elements
    return Settings().max_elements


def load_spec(spec: SpecLike, device: str | None = None, max_elements: int | None = None) -> StudySpec:
    """The validated study spec of ``spec`` (SpecError naming the fields otherwise)."""
    data = dict(_data(spec, "spec"))
    if device is not None:
        data["solver"] = {**data.get("solver", {}), "device": device}
    return parse_spec(data, max_elements=_max_elements(max_elements))


class _Reporter:
    """The ``progress(fraction, message)`` callback of a ``progress`` argument, and its bar."""

    def __init__(self, progress: Progress, name: str):
        self.bar = None
        if callable(progress):
            self.callback = progress
        elif progress:
            self.bar = tqdm(total=1000, desc=name[:40], mininterval=0.5,
                            bar_format="{desc}: {percentage:3.0f}%|{bar}| {elapsed}<{remaining} {postfix}")
            self.callback = self._update
        else:
            self.callback = lambda fraction, message: None

    def _update(self, fraction: float, message: str) -> None:
        self.bar.set_postfix_str(message, refresh=False)
        self.bar.update(max(0, int(1000 * fraction) - self.bar.n))

    def __enter__(self):
        return self.callback

    def __exit__(self, *exc):
        if self.bar is not None:
            self.bar.close()


RUN_UNITS = {"angle_deg": "deg", "plate_strain": "1", "E": "Pa", "force": "N", "strain": "1", "steps": "1",
             "kinetic_to_elastic": "1", "rotation_deg": "deg", "rigid_work_share": "1", "dt": "s", "elements": "1",
             "bonds": "1"}
"""The unit of every number of a run record (docs/reference/result.md)."""


def _with_unit(key: str) -> str:
    return f"{key} [{RUN_UNITS[key]}]" if key in RUN_UNITS else key


def _display(value, unit: str = "Pa") -> str:
    """A figure for people: a modulus in MPa (labelled), a ratio as it is, "-" where null, and
    numerical noise (below 1e-12 of a unit) as 0."""
    if value is None:
        return "-"
    if unit == "Pa":
        return f"{value / 1e6:.4g} MPa"
    return "0" if abs(value) < 1e-12 else f"{value:.4g}"


def _frame(rows: list[dict]):
    try:
        import pandas as pd
    except ImportError:  # pragma: no cover - pandas is in the test extra
        raise ImportError("tables need pandas: pip install pandas (or orthodem[pandas])") from None
    return pd.DataFrame(rows)


@dataclass(repr=False)
class Study:
    """The answer of one study: ``result`` (the result JSON, docs/reference/result.md) and the arrays behind it
    (``outcome``: specimens, runs and per-run results, for files)."""

    result: dict
    outcome: object = field(repr=False, default=None)

    @property
    def spec(self) -> StudySpec:
        """The normalised spec, defaults filled in."""
        return StudySpec.model_validate(self.result["spec"])

    @property
    def model(self) -> StudyResult:
        """The result as its pydantic model."""
        if self.outcome is not None:
            return self.outcome.result
        return StudyResult.model_validate(self.result)

    @property
    def warnings(self) -> list[str]:
        """What the user must know about these numbers (unconverged runs, ...); empty when clean."""
        return list(self.result.get("warnings", []))

    def table(self):
        """One row per run (pandas DataFrame): test, axis, angle, replicate, E, force, strain, steps, ...,
        each number's column named with its unit (``E [Pa]``, ``force [N]``)."""
        return _frame([{_with_unit(k): v for k, v in r.items() if not isinstance(v, (dict, list))}
                       for r in self.result["runs"]])

    def constants_rows(self) -> list[dict]:
        """The engineering constants the study read: name, value, std over replicates, unit (SI)."""
        c, sd = self.result.get("constants") or {}, self.result.get("constants_std") or {}
        return [{"name": k, "value": v, "std": sd.get(k), "unit": "1" if k.startswith("nu") else "Pa"}
                for k, v in c.items() if v is not None]

    def constants(self):
        """``constants_rows`` as a pandas DataFrame (columns name, value, std, unit)."""
        return _frame(self.constants_rows())

    def __repr__(self) -> str:
        name = self.result.get("spec", {}).get("name", "study")
        moduli = ", ".join(f"E_{a} = {_display(v.get('E'))}" for a, v in self.result.get("in_axis", {}).items())
        return (f"Study({name!r}: {len(self.result.get('runs', []))} runs" + (f", {moduli}" if moduli else "")
                + f", {len(self.warnings)} warning(s))")

    def _repr_html_(self) -> str:
        """A notebook's view: the in-axis moduli and the constants (MPa shown, labelled), the warnings."""
        name = html.escape(str(self.result.get("spec", {}).get("name", "study")))
        rows = [(f"E_{a}", v.get("E"), v.get("E_std"), "Pa") for a, v in self.result.get("in_axis", {}).items()]
        rows += [(r["name"], r["value"], r["std"], r["unit"]) for r in self.constants_rows()
                 if not r["name"].startswith("E_")]
        cells = "".join(f"<tr><td>{html.escape(n)}</td><td>{_display(v, u)}</td><td>{_display(e, u)}</td></tr>"
                        for n, v, e, u in rows)
        warnings = "".join(f"<li>{html.escape(w)}</li>" for w in self.warnings)
        return (f"<b>{name}</b>: {len(self.result.get('runs', []))} runs<table><tr><th></th><th>value</th>"
                f"<th>std</th></tr>{cells}</table>" + (f"<ul>{warnings}</ul>" if warnings else ""))

    def curve_rows(self, plane: str = "ij") -> list[dict]:
        """The off-axis curve of ``plane``, one row per angle, each column named with its unit: angle
        [deg], E, E_std, E_small_strain, E_hankinson, E_fit (the orthotropic fit) [Pa] and
        relative_error [1] (a fraction; the dashboard shows it in %)."""
        off = (self.result.get("off_axis_planes") or {}).get(plane) or (self.result.get("off_axis") if plane == "ij"
                                                                        else None) or {}
        fit = (off.get("orthotropic_fit") or {}).get("E_fit")
        columns = {"E [Pa]": off.get("E"), "E_std [Pa]": off.get("E_std"), "E_small_strain [Pa]": off.get("E_small_strain"),
                   "E_hankinson [Pa]": off.get("E_hankinson"), "E_fit [Pa]": fit,
                   "relative_error [1]": off.get("relative_error")}
        columns = {k: v for k, v in columns.items() if v is not None}
        return [{"angle_deg [deg]": a, **{k: v[n] for k, v in columns.items()}} for n, a in enumerate(off.get("angles_deg", []))]

    def curve(self, plane: str = "ij"):
        """``curve_rows`` as a pandas DataFrame."""
        return _frame(self.curve_rows(plane))

    def summary_rows(self) -> list[dict]:
        """One row per tested axis: E, its std and the small-strain E [Pa], the replicates counted."""
        return [{"axis": a, "E [Pa]": v.get("E"), "E_std [Pa]": v.get("E_std"),
                 "E_small_strain [Pa]": v.get("E_small_strain"), "replicates": len(v.get("E_replicates") or [])}
                for a, v in self.result.get("in_axis", {}).items()]

    def summary(self):
        """``summary_rows`` as a pandas DataFrame."""
        return _frame(self.summary_rows())

    def plot(self, plane: str = "ij"):
        """A Plotly figure of the off-axis curve of ``plane`` in MPa (measured ± std, Hankinson, the
        orthotropic fit, small strain), as the dashboard draws it; ``fig.show()`` in a notebook."""
        import plotly.graph_objects as go  # noqa: PLC0415 (plotting is for notebooks: not every start)

        rows = self.curve_rows(plane)
        angles = [r["angle_deg [deg]"] for r in rows]
        fig = go.Figure()
        for key, name, dash in (("E [Pa]", "measured", None), ("E_hankinson [Pa]", "Hankinson (eq. 11)", "dash"),
                                ("E_fit [Pa]", "orthotropic fit", "dot"), ("E_small_strain [Pa]", "small strain", "dashdot")):
            if rows and key in rows[0]:
                error = [r.get("E_std [Pa]") or 0.0 for r in rows] if key == "E [Pa]" else None
                fig.add_scatter(x=angles, y=[None if r[key] is None else r[key] / 1e6 for r in rows], name=name,
                                line={"dash": dash}, error_y=None if error is None else
                                {"type": "data", "array": [e / 1e6 for e in error]})
        fig.update_layout(title=f"Off-axis modulus, plane {plane}", xaxis_title="angle α [deg]", yaxis_title="E [MPa]")
        return fig

    def save(self, json_path: str | Path | None = None, h5: str | Path | None = None) -> None:
        """Write the result JSON and/or the study's HDF5 file (docs/reference/files.md)."""
        if json_path is not None:
            study_code.write_json(json_path, self.result)
        if h5 is not None:
            study_code.write_study_h5(h5, self.outcome)


@dataclass
class StudySet:
    """The answer of a study set: ``studies`` (one ``Study`` each), ``result`` the set's JSON."""

    name: str
    studies: list[Study]
    wall_s: float

    @property
    def model(self) -> SetResult:
        """The set's result as its pydantic model (the studies' own models, not validated again)."""
        runs = sum(len(s.result["runs"]) for s in self.studies)
        device = self.studies[0].result["timing"]["device"] if self.studies else ""
        return SetResult(name=self.name, studies=[s.model for s in self.studies],
                         timing={"wall_s": self.wall_s, "runs": runs, "device": device})

    @property
    def result(self) -> dict:
        """The set's result JSON as a dict."""
        return self.model.json_dict()

    @property
    def warnings(self) -> list[str]:
        return [f"{s.result['spec']['name']}: {w}" for s in self.studies for w in s.warnings]

    def table(self):
        """The runs of every study, one row each, with the study's name (pandas DataFrame)."""
        return _frame([{"study": s.result["spec"]["name"], **row} for s in self.studies
                       for row in s.table().to_dict("records")])


@dataclass
class Calibration:
    """The answer of a calibration: ``result`` (its JSON as a dict) and ``model`` (its pydantic model)."""

    result: dict
    model: CalibrationResult | None = field(repr=False, default=None)

    @property
    def reachable(self) -> bool:
        return bool(self.result["reachable"])

    @property
    def bond_young_modulus(self) -> dict[str, float]:
        return dict(self.result["bond_young_modulus"])

    @property
    def parameters(self) -> dict[str, float]:
        """The best values of a search's parameters (empty for a calibration without a search)."""
        return dict(self.result.get("parameters") or {})

    def history(self):
        """A search's generations (pandas DataFrame): generation, evaluations, best and mean objective."""
        return _frame([{k: v for k, v in h.items() if k != "best_parameters"} for h in self.result.get("history", [])])


@dataclass
class Specimen:
    """One built specimen (``data``: position (N, 3) [m], radius (N,) [m], bond_pairs (B, 2),
    bond_radius (B,) [m], bond_young_modulus (B,) [Pa]) and the spec it was built from."""

    data: object = field(repr=False)
    spec: StudySpec = field(repr=False)

    @property
    def result(self) -> dict:
        d = self.data
        return {"replicate": d.replicate, "elements": int(len(d.radius)), "bonds": int(len(d.bond_pairs)),
                "volume_fraction": d.volume_fraction, "coordination": d.coordination, "fabric": d.fabric}

    def save(self, h5: str | Path, vtk: str | Path | None = None) -> None:
        """Write the specimen file (docs/reference/files.md) and a ParaView .vtu."""
        study_code.write_specimen_h5(h5, self.data, self.spec)
        if vtk is not None:
            study_code.write_specimen_vtk(vtk, self.data)


def run(spec: SpecLike, *, device: str | None = None, progress: Progress = True,
        cancelled: Callable[[], bool] | None = None, max_elements: int | None = None,
        processes: int | None = None) -> Study:
    """Run one study (all its runs batched as worlds): in this process, or for a large study over every
    GPU of the host or the cores of a CPU (``processes``: how many processes, 1 for this one alone)."""
    study = load_spec(spec, device, max_elements)
    with _Reporter(progress, study.name) as report:
        outcome = study_code.run_study(study, progress=report, cancelled=cancelled, processes=processes)
    return Study(outcome.result.json_dict(), outcome)


def sweep(studies, *, device: str | None = None, progress: Progress = True, solver: dict | None = None,
          max_elements: int | None = None, processes: int | None = None) -> StudySet:
    """Run a set of studies as one: ``studies`` a list of specs, a set ``{"name", "studies"}``
    or the path of a set file; ``solver`` overrides solver fields of every study; ``processes`` as
    for ``run``."""
    data = studies if isinstance(studies, (list, dict)) else _data(studies, "set")
    if isinstance(data, list):
        data = {"studies": data}
    overrides = {**(solver or {}), **({"device": device} if device else {})}
    listed = [_data(s, "spec") if isinstance(s, (StudySpec, str, Path)) else s for s in data.get("studies") or []]
    if overrides:
        listed = [{**s, "solver": {**s.get("solver", {}), **overrides}} if isinstance(s, dict) else s for s in listed]
    name, specs = study_code.parse_set({**data, "studies": listed}, _max_elements(max_elements))
    t0 = time.perf_counter()
    with _Reporter(progress, name) as report:
        outcomes = study_code.run_studies(specs, progress=report, processes=processes)
    return StudySet(name, [Study(o.result.json_dict(), o) for o in outcomes], time.perf_counter() - t0)


def calibrate(target: SpecLike, *, device: str | None = None, progress: Progress = True,
              max_iterations: int = 8, max_elements: int | None = None) -> Calibration:
    """Bond moduli that give target in-axis moduli (docs/guides/calibration.md); with a ``search``
    block, the batched search over the specimen space for any targets
    (docs/guides/calibration.md#the-search)."""
    data = _data(target, "target")
    with _Reporter(progress, str(data.get("name", "calibration"))) as report:
        answer = study_code.calibrate(data, device=device, progress=report, max_iterations=max_iterations,
                                   max_elements=_max_elements(max_elements))
    return Calibration(answer.json_dict(), answer)


def specimen(spec: SpecLike, replicate: int = 0, *, device: str | None = None,
             max_elements: int | None = None) -> Specimen:
    """Build one specimen of a spec (replicate ``replicate`` of a packed one), no test run."""
    study = load_spec(spec, device, max_elements)
    device = study_code.resolve_device(study.solver.device) if study.specimen.arrangement == "packed" else "cpu"
    return Specimen(study_code.build_specimen(study, replicate, device), study)
