"""``orthodem`` command line (docs/reference/cli.md)."""

from __future__ import annotations

import argparse
import json
import math
import re
import sys
import tempfile
from pathlib import Path

from pydantic import ValidationError

from orthodem.schemas.spec import Solver, SpecError, error_messages
import orthodem
from orthodem.service import python_api, reference, study
from orthodem.service.server import add_commands

EXIT_BAD_SPEC = 2
EXIT_UNCONVERGED = 3
"""Exit code when a run did not give a certified reading (docs/reference/cli.md)."""


def _progress(args) -> bool:
    return not getattr(args, "quiet", False)


def _exit_code(results: list[dict]) -> int:
    """0 clean, ``EXIT_UNCONVERGED`` when a run of any result did not give a certified reading."""
    return EXIT_UNCONVERGED if any(not r["converged"] for res in results for r in res.get("runs", [])) else 0


def _print_warnings(warnings: list[str]) -> None:
    for w in warnings:
        print(f"warning: {w}", file=sys.stderr)


def cmd_run(args) -> int:
    outcome = python_api.run(args.spec, device=args.device, progress=_progress(args), processes=args.processes)
    if args.out or args.h5:
        outcome.save(json_path=args.out, h5=args.h5)
    if args.vtk:
        study.write_study_vtk(args.vtk, outcome.outcome)
    print(format_summary(outcome.result))
    _print_warnings(outcome.warnings)
    return _exit_code([outcome.result])


def _mpa(x) -> str:
    return _fmt(x, "10.4f", 1e6)


def format_summary(result: dict) -> str:
    """A short human-readable table of a result: moduli at the test strain and at the small strain."""
    lines = []
    for axis, v in result.get("in_axis", {}).items():
        std = f"(std {v['E_std'] / 1e6:.4f})" if v["E_std"] is not None else f"({v.get('E_reason', '')})"
        small = f"   at small strain {_mpa(v['E_small_strain'])} MPa" if "E_small_strain" in v else ""
        lines.append(f"E_{axis} = {_mpa(v['E'])} MPa  {std}{small}")
    if result.get("anisotropy"):
        a = {k: _fmt(result["anisotropy"].get(k), ".3f") for k in ("Ei_Ej", "Ei_Ek", "Ej_Ek")}
        lines.append(f"E_i/E_j = {a['Ei_Ej']}   E_i/E_k = {a['Ei_Ek']}   E_j/E_k = {a['Ej_Ek']}")
    off = result.get("off_axis")
    if off:
        small = off.get("E_small_strain")
        lines.append("angle   E [MPa]   E_hankinson [MPa]   rel. error" + ("   E small strain [MPa]" if small else ""))
        for k, a in enumerate(off["angles_deg"]):
            th = _mpa(off["E_hankinson"][k]) if off["E_hankinson"] else _mpa(None)
            rel = _fmt(off["relative_error"][k], "+7.4f") if off["relative_error"] else _fmt(None, "7")
            lines.append(f"{a:5.1f}  {_mpa(off['E'][k])}   {th}          {rel}"
                         + (f"   {_mpa(small[k])}" if small else ""))
        if off.get("nrmse") is not None:
            lines.append(f"NRMSE (eq. 12) = {off['nrmse']:.4g}")
    t = result["timing"]
    lines.append(f"{_fmt(t['wall_s'], '.1f')} s on {t['device']}, {_fmt(t['bond_steps_per_s'], '.3g')} bond-steps/s")
    return "\n".join(lines)


def cmd_sweep(args) -> int:
    overrides = {"preset": args.preset} if args.preset else {}
    overrides.update({k: v for k, v in (("device", args.device), ("time_step", args.time_step),
                                        ("precision", args.precision)) if v})
    if args.paper == (args.set is not None):
        raise SpecError(["give either a study set file or --paper"])
    studies = {"name": "paper sweep", "studies": study.paper_sweep(args.replicates, args.size)} if args.paper else args.set
    answer = python_api.sweep(studies, solver=overrides, progress=_progress(args), processes=args.processes)
    results = [s.result for s in answer.studies]
    model = answer.model
    if args.out:
        study.write_json(args.out, model)
    timing = model.timing.model_dump()
    print(format_set_summary(results))
    print(f"{len(results)} studies, {timing['runs']} runs in {answer.wall_s:.1f} s on {timing['device']}")
    _print_warnings(answer.warnings)
    return _exit_code(results)


def format_set_summary(results: list[dict]) -> str:
    """One line per study: in-axis moduli, anisotropy, NRMSE."""
    lines = [f"{'study':34s} {'E_x':>9s} {'E_y':>9s} {'E_z':>9s} [MPa]  {'Ei/Ej':>7s} {'Ei/Ek':>7s}  NRMSE"]
    for r in results:
        e = [_fmt(r["in_axis"].get(a, {}).get("E"), "9.4f", 1e6) for a in "xyz"]
        an = r.get("anisotropy") or {}
        lines.append(f"{r['spec']['name'][:34]:34s} {e[0]} {e[1]} {e[2]}        "
                     f"{_fmt(an.get('Ei_Ej'), '7.3f')} {_fmt(an.get('Ei_Ek'), '7.3f')}  "
                     + _fmt((r.get("off_axis") or {}).get("nrmse"), ".4f"))
    return "\n".join(lines)


def _fmt(value, spec: str, unit: float = 1.0) -> str:
    """``value / unit`` formatted by ``spec`` (e.g. "9.4f"); "-" in the same width where it was
    not measured (null or not finite): a table never prints nan."""
    if value is None or not math.isfinite(value):
        return "-".rjust(int(re.match(r"[+ ]?(\d*)", spec).group(1) or 0))
    return format(value / unit, spec)


def cmd_specimen(args) -> int:
    built = python_api.specimen(args.spec, args.replicate)
    built.save(args.out, vtk=args.vtk)
    s = built.result
    share = ", ".join(f"{a} {100 * v:.1f} %" for a, v in zip("ijk", s["fabric"]["axis_share"]))
    print(f"{s['elements']} elements, {s['bonds']} bonds, volume fraction {s['volume_fraction']:.4f}, "
          f"coordination {s['coordination']:.3f}, bonds within 10 deg of an axis: {share} -> {args.out}")
    return 0


def cmd_calibrate(args) -> int:
    answer = python_api.calibrate(args.target, device=args.device, progress=False).result
    if args.out:
        study.write_json(args.out, answer)
    e = answer["bond_young_modulus"]
    after = f"{answer['evaluations']} candidates in {answer['generations']} generation(s)" if "history" in answer \
        else f"{len(answer['iterations'])} iteration(s)"
    print(f"{'reachable' if answer['reachable'] else 'NOT reachable'}: E_bi = {e['i']:.4g} Pa, "
          f"E_bj = {e['j']:.4g} Pa, E_bk = {e['k']:.4g} Pa after {after}")
    if "history" in answer:
        print(format_search(answer))
    if answer["message"]:
        print(answer["message"])
    _print_warnings(answer.get("warnings", []))
    if "study" in answer:  # a search: its answer is the final run's; discarded candidates are in history
        return _exit_code([answer["study"]])
    return EXIT_UNCONVERGED if answer.get("unconverged_runs") else 0


def format_search(answer: dict) -> str:
    """The best parameters and, per target, what the search's final run read."""
    lines = ["  ".join(f"{k} = {v:.4g}" for k, v in answer["parameters"].items())]
    for name, target in answer["targets"].items():
        got, std, res = answer["achieved"][name], answer["achieved_std"][name], answer["residuals"][name]
        lines.append(f"{name:6s} target {target:10.4g}  achieved {_fmt(got, '10.4g')} (std {_fmt(std, '.3g')})  "
                     f"residual {_fmt(res, '+6.2f', 0.01)} %")
    return "\n".join(lines)


def cmd_bench(args) -> int:
    return study.bench(args)


def cmd_schema(args) -> int:
    for path in reference.write_schemas(args.out):
        print(path)
    if args.docs:
        for path in reference.write_reference_pages(args.docs):
            print(path)
    return 0


def _solver_fields(text: str) -> dict:
    """A JSON object of solver fields, checked against the spec's ``solver`` here (before any run)."""
    try:
        value = json.loads(text)
    except json.JSONDecodeError as exc:
        raise argparse.ArgumentTypeError(f"not JSON: {exc}") from None
    if not isinstance(value, dict):
        raise argparse.ArgumentTypeError(f"must be a JSON object of solver fields, not {text!r}")
    try:
        Solver.model_validate(value)
    except ValidationError as exc:
        raise argparse.ArgumentTypeError("; ".join(f"solver.{m}" for m in error_messages(exc))) from None
    return value


def _at_least_one(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        value = 0
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be a whole number >= 1, not {text!r}")
    return value


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="orthodem", description="Orthotropic DEM studies (beam-bonded spheres).")
    parser.add_argument("--version", action="version", version=f"orthodem {orthodem.__version__}",
                        help="print the version and exit")
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("run", help="run a study in this process")
    p.add_argument("spec", help="study spec JSON file (docs/reference/spec.md)")
    p.add_argument("--out", help="result JSON file")
    p.add_argument("--h5", help="study HDF5 file")
    p.add_argument("--vtk", help="VTK file prefix (specimens at their final state)")
    p.add_argument("--device", help="cpu, cuda or cuda:N (overrides solver.device)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--processes", type=_at_least_one, help="processes to step the runs in (default: every GPU of the "
                   "host, or the cores of a CPU, for a large enough set; 1: this process alone)")
    p.set_defaults(func=cmd_run)

    p = sub.add_parser("sweep", help="run a set of studies as one (or the paper's full sweep)")
    p.add_argument("set", nargs="?", help="study set JSON: {\"studies\": [spec, ...]}")
    p.add_argument("--paper", action="store_true", help="the paper's full sweep (docs/guides/studies.md)")
    p.add_argument("--replicates", type=int, default=10, help="packings per packed study (--paper)")
    p.add_argument("--size", type=float, default=0.01, help="specimen side [m] (--paper)")
    p.add_argument("--time-step", choices=["bound", "power"], help="solver.time_step of every study")
    p.add_argument("--precision", choices=["auto", "float64", "float32"], help="solver.precision of every study "
                   "(default: each study's own, auto: float32 on a GPU where it reads as float64; float32: the "
                   "state in float32, the sums in float64; docs/guides/studies.md)")
    p.add_argument("--preset", choices=["converged", "paper"], help="solver.preset of every study (default: "
                   "each study's own; the studies' other solver fields still apply)")
    p.add_argument("--device", help="solver.device of every study")
    p.add_argument("--out", help="results JSON file")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--processes", type=_at_least_one, help="processes to step the runs in (default: every GPU of the "
                   "host, or the cores of a CPU, for a large enough set; 1: this process alone)")
    p.set_defaults(func=cmd_sweep)

    p = sub.add_parser("specimen", help="build one specimen and write it as HDF5")
    p.add_argument("spec", help="study spec JSON file")
    p.add_argument("--out", required=True, help="specimen HDF5 file (docs/reference/files.md)")
    p.add_argument("--replicate", type=int, default=0, help="which replicate of a packed spec (default 0)")
    p.add_argument("--vtk", help="also write a VTK file")
    p.set_defaults(func=cmd_specimen)

    p = sub.add_parser("calibrate", help="bond moduli that give target in-axis moduli; with a search block, "
                                         "the batched search for any targets")
    p.add_argument("target", help="calibration target JSON file: a spec with bonds.target (and a search block)")
    p.add_argument("--out", help="calibration JSON file")
    p.add_argument("--device", help="cpu, cuda or cuda:N")
    p.set_defaults(func=cmd_calibrate)

    p = sub.add_parser("bench", help="performance benchmark")
    p.add_argument("--device", action="append", help="device(s) to measure (default: cpu, and cuda if present)")
    p.add_argument("--worlds", default="1,8,64", help="world counts for the batched CUDA figures")
    p.add_argument("--n", type=int, default=21, help="lattice spheres per side")
    p.add_argument("--steps", type=int, default=200, help="steps per kernel timing")
    p.add_argument("--skip-answer", action="store_true", help="skip the time-to-answer runs")
    p.add_argument("--packed", action="store_true", help="kernel figures on copies of a paper-size packed on-off "
                   "specimen (X) instead of the regular lattice")
    p.add_argument("--precision", default="auto", choices=["auto", "float32", "float64"],
                   help="the state's precision (auto: float32 on a GPU, float64 on a CPU, as the default solver)")
    p.add_argument("--sweep", action="store_true", help="also time the paper's full sweep (the default solver)")
    p.add_argument("--certificate", action="store_true", help="default and paper preset against a tight read at "
                   "paper size (X/Y/Z, 30/45/60 deg; --sweep-replicates packings per law)")
    p.add_argument("--certificate-solvers", default="default,paper",
                   help="which of default,paper to measure against the tight read")
    p.add_argument("--sweep-replicates", type=int, default=10, help="packings per packed study of the sweep")
    p.add_argument("--sweep-size", type=float, default=0.01, help="specimen side of the sweep [m]")
    p.add_argument("--sweep-solver", type=_solver_fields, default=None, help="solver fields of every study of "
                   "the sweep, a JSON object (e.g. '{\"mass_damping_adaptive\": false}')")
    p.add_argument("--sweep-small-strain", type=float, default=None,
                   help="also read every run of the sweep at this small strain [1] (doubles the runs)")
    p.add_argument("--search", action="store_true", help="also time a batched search at paper size (the default "
                   "relaxation): per generation and per candidate")
    p.add_argument("--search-size", type=float, default=0.01, help="packed specimen side of the search [m]")
    p.add_argument("--search-replicates", type=int, default=3, help="replicates per candidate of the search")
    p.add_argument("--search-popsize", type=int, default=8, help="candidates per generation of the search")
    p.add_argument("--search-generations", type=int, default=2, help="generations of the search")
    p.add_argument("--json", help="write the figures as JSON")
    p.set_defaults(func=cmd_bench)

    p = sub.add_parser("schema", help="write the JSON Schema of every spec and result")
    p.add_argument("--out", default="schema", help="folder of the <name>.schema.json files (default: schema)")
    p.add_argument("--docs", help="also write the reference pages spec.md and result.md into this folder")
    p.set_defaults(func=cmd_schema)

    add_commands(sub)
    return parser


OUTPUTS = ("out", "h5", "vtk", "json")
"""The options that name a file a command writes: checked before any work."""


def check_outputs(args) -> None:
    """SpecError naming the option for every output whose folder is missing or refuses a file, so
    that a long run never ends on a write it cannot make."""
    errors = []
    for name in OUTPUTS:
        value = getattr(args, name, None)
        if not value or args.func is cmd_schema:
            continue
        folder = Path(value).expanduser().resolve().parent
        try:
            with tempfile.NamedTemporaryFile(dir=folder, prefix=".orthodem-probe-"):
                pass
        except OSError as exc:
            errors.append(f"--{name} {value}: cannot write there ({exc.strerror or exc})")
    if errors:
        raise SpecError(errors)


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        check_outputs(args)
        return args.func(args)
    except SpecError as exc:
        for msg in exc.messages:
            print(f"error: {msg}", file=sys.stderr)
        return EXIT_BAD_SPEC
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
