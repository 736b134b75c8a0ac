"""The JSON Schema of every spec and result (``orthodem schema``), and the reference pages of the
docs generated from it (``docs/reference/spec.md``, ``docs/reference/result.md``).

The pydantic models of ``orthodem.schemas`` are the one source: a field's type, default and
description (with its unit) are written once, in the model.
"""

from __future__ import annotations

import json
from pathlib import Path

from pydantic import BaseModel

from orthodem.schemas.result import CalibrationResult, SetResult, StudyResult
from orthodem.schemas.sets import StudySetSpec
from orthodem.schemas.spec import CalibrationSpec, StudySpec

SPECS: dict[str, type[BaseModel]] = {"spec": StudySpec, "set": StudySetSpec, "calibration-target": CalibrationSpec}
"""What a user writes: a study spec, a study set, a calibration target (a search is a target with
a ``search`` block)."""
RESULTS: dict[str, type[BaseModel]] = {"study-result": StudyResult, "set-result": SetResult,
                                        "calibration-result": CalibrationResult}
"""What orthodem answers."""


def json_schemas() -> dict[str, dict]:
    """Every schema by file stem: the specs as they are validated, the results as they are written."""
    out = {name: model.model_json_schema(mode="validation") for name, model in SPECS.items()}
    out.update({name: model.model_json_schema(mode="serialization") for name, model in RESULTS.items()})
    return out


def write_schemas(folder: str | Path) -> list[Path]:
    """``<stem>.schema.json`` of every schema in ``folder``; returns the paths written."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    for name, schema in json_schemas().items():
        path = folder / f"{name}.schema.json"
        path.write_text(json.dumps(schema, indent=1, sort_keys=True) + "\n")
        paths.append(path)
    return paths


def _type(prop: dict, link) -> str:
    """A JSON Schema property's type in words, models linked."""
    if "$ref" in prop:
        name = prop["$ref"].split("/")[-1]
        return link(name)
    if "enum" in prop:
        return "one of " + ", ".join(f"`{json.dumps(v)}`" for v in prop["enum"])
    if "const" in prop:
        return f"`{json.dumps(prop['const'])}`"
    if "anyOf" in prop or "oneOf" in prop:
        return " or ".join(_type(p, link) for p in prop.get("anyOf", prop.get("oneOf")))
    kind = prop.get("type")
    if kind == "array":
        return f"list of {_type(prop.get('items', {}), link)}" if prop.get("items") else "list"
    if kind == "object":
        values = prop.get("additionalProperties")
        keys = prop.get("propertyNames", {})
        key = f" by {_type(keys, link)}" if keys else ""
        return f"map{key} of {_type(values, link)}" if isinstance(values, dict) and values else "object"
    return {"number": "number", "integer": "integer", "string": "string", "boolean": "boolean",
            "null": "null"}.get(kind, "any")


def _cell(text: str) -> str:
    return " ".join(str(text).split()).replace("|", "\\|")


def _model_section(name: str, schema: dict, link) -> list[str]:
    lines = [f"## {name}", ""]
    if schema.get("description"):
        lines += [" ".join(schema["description"].split()), ""]
    props = schema.get("properties", {})
    if not props:
        return lines
    required = set(schema.get("required", []))
    lines += ["| key | type | default | description |", "|---|---|---|---|"]
    for key, prop in props.items():
        default = "required" if key in required else f"`{json.dumps(prop.get('default'))}`" \
            if "default" in prop else ""
        lines.append(f"| `{key}` | {_cell(_type(prop, link))} | {_cell(default)} | "
                     f"{_cell(prop.get('description', ''))} |")
    return lines + [""]


def _page(title: str, intro: str, roots: dict[str, type[BaseModel]], mode: str, elsewhere: dict[str, str]) -> str:
    """A reference page: each root model, then every model it uses, each a section with a table."""
    sections: dict[str, dict] = {}
    for model in roots.values():
        schema = model.model_json_schema(mode=mode)
        defs = schema.pop("$defs", {})
        sections.setdefault(model.__name__, schema)
        for name, sub in sorted(defs.items()):
            if name not in elsewhere:
                sections.setdefault(name, sub)

    def link(name: str) -> str:
        return f"[{name}]({elsewhere[name]}#{name.lower()})" if name in elsewhere else f"[{name}](#{name.lower()})"

    lines = [f"# {title}", "", intro, "",
             "Generated from the models by `orthodem schema --docs docs/reference`; "
             "`orthodem schema --out DIR` writes the same as JSON Schema files.", ""]
    for name, schema in sections.items():
        lines += _model_section(name, schema, link)
    return "\n".join(lines).rstrip() + "\n"


def reference_pages() -> dict[str, str]:
    """The markdown of ``spec.md`` and ``result.md``."""
    spec_models = set()
    for model in SPECS.values():
        spec_models |= set(model.model_json_schema(mode="validation").get("$defs", {})) | {model.__name__}
    spec = _page("Spec reference", "Every field of a study spec, a study set and a calibration target, with its "
                 "type, default and unit. Every field has the paper's default, so `{}` is a valid study spec.",
                 SPECS, "validation", {})
    result = _page("Result reference", "Every key of the results orthodem writes: SI units (Pa, m, s; "
                   "ratios and strains [1]); a figure the data leave undefined is null, with a reason beside it.",
                   RESULTS, "serialization", {name: "spec.md" for name in spec_models})
    return {"spec.md": spec, "result.md": result}


def write_reference_pages(folder: str | Path) -> list[Path]:
    """Write ``spec.md`` and ``result.md`` into ``folder``; returns the paths written."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    for name, text in reference_pages().items():
        (folder / name).write_text(text)
        paths.append(folder / name)
    return paths
