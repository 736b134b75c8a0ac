"""``GET /``: the dashboard (Jinja2 page, plain JavaScript, Plotly from the installed package)."""

from __future__ import annotations

import json
from pathlib import Path

import plotly
from fastapi import APIRouter, Request
from fastapi.responses import FileResponse, HTMLResponse
from fastapi.templating import Jinja2Templates

from orthodem.paper import LAWS, PAPER_ANGLES, PAPER_BOND_MODULI, PAPER_RADIUS, PAPER_SIZE

HERE = Path(__file__).resolve().parent.parent
templates = Jinja2Templates(directory=str(HERE / "templates"))
PLOTLY_JS = Path(plotly.__file__).parent / "package_data" / "plotly.min.js"
router = APIRouter(include_in_schema=False)



def _preset(label, arrangement, law="on_off", size=PAPER_SIZE, replicates=10, angles=list(PAPER_ANGLES), solver=None,
            tests=None):
    return {"label": label, "spec": {
        "name": label, "specimen": {"arrangement": arrangement, "size": size, "element_radius": PAPER_RADIUS,
                                    "replicates": replicates, "seed": 1},
        "bonds": {"young_modulus": dict(zip("ijk", PAPER_BOND_MODULI)), "law": law},
        "tests": tests or {"in_axis": ["x", "y", "z"], "off_axis_deg": angles},
        "solver": {"device": "auto", **(solver or {})}}}


PRESETS = {
    "quick": _preset("quick regular 6³ (seconds)", "regular", size=6 * 2 * PAPER_RADIUS, replicates=1, angles=[]),
    # a 2 mm packing (4 diameters a side, 2 replicates) at a small strain: 12 runs of ~100 elements
    "constants": _preset("nine constants (small packing, seconds)", "packed", size=0.002, replicates=2,
                         tests={"constants": True, "strain": 0.002}),
    "regular": _preset("paper: regular", "regular", replicates=1),
    **{law: _preset(f"paper: packed, {law}", "packed", law)
       for law in LAWS},
}


@router.get("/", response_class=HTMLResponse)
def dashboard(request: Request):
    return templates.TemplateResponse(request, "index.html",
                                      {"presets": PRESETS, "presets_json": json.dumps(PRESETS)})


@router.get("/static/plotly.min.js")
def plotly_js():
    return FileResponse(PLOTLY_JS, media_type="text/javascript")


@router.get("/static/{name}")
def static(name: str):
    path = HERE / "static" / name
    if name not in ("dashboard.js", "dashboard.css") or not path.exists():
        return HTMLResponse("not found", status_code=404)
    return FileResponse(path, media_type="text/javascript" if name.endswith(".js") else "text/css")
