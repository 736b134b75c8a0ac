"""The dashboard in a real browser: Playwright drives Debian's headless Chromium
against a real ``orthodem serve`` (uvicorn + worker) on a temporary data directory.

Every number checked on the page is checked against the result JSON fetched from
the API in the same test: the raw number a cell carries (``data-value``, exact) and
the text it shows (at the digits shown)."""

import json
import math
import os
import re
import shutil
import sqlite3
from pathlib import Path

import httpx
import numpy as np
import pytest

from orthodem.paper import PAPER_RADIUS
from orthodem.service.jobs.results import _write_checksums, result_paths
from orthodem.service.settings import Settings
from tests.test_service_http import Server

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
pytestmark = pytest.mark.skipif(CHROMIUM is None, reason="Debian's chromium is not installed (make test installs it)")
ARTIFACTS = Path(os.environ.get("ORTHODEM_TEST_ARTIFACTS", "test-artifacts"))
R = PAPER_RADIUS
DASH = "—"


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    s = Server(tmp_path_factory.mktemp("dash")).start()
    yield s
    s.stop()


@pytest.fixture(scope="module")
def browser():
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, headless=True, args=[
            "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run", "--disable-background-networking",
            "--disable-component-update", "--disable-sync"])
        yield b
        b.close()


@pytest.fixture
def page(browser, server):
    context = browser.new_context(viewport={"width": 1400, "height": 1800})
    page = context.new_page()
    page.console_errors = []
    page.outside_requests = []
    page.on("console", lambda m: m.type == "error" and page.console_errors.append(m.text))
    page.on("pageerror", lambda e: page.console_errors.append(str(e)))
    page.on("request", lambda r: (not r.url.startswith(server.url) and not r.url.startswith("data:"))
            and page.outside_requests.append(r.url))
    page.goto(server.url + "/")
    yield page
    assert page.console_errors == []
    assert page.outside_requests == []
    context.close()


# ---------------------------------------------------------------- helpers
def submit(page, name, timeout=120_000):
    """Submit the form as filled under ``name``; wait for the job to succeed; its row and id."""
    page.fill("input[name=name]", name)
    page.click("#submit")
    row = page.locator("#jobs tbody tr", has_text=name).first
    row.locator(".status", has_text="succeeded").wait_for(timeout=timeout)
    return row, row.get_attribute("data-job")


def view(page, server, row, job_id, panel="#result-panel"):
    """Click view; wait until the page has drawn the job's result; the result JSON from the API."""
    row.locator("button.view").click()
    page.locator(f"{panel}[data-shown='{job_id}']").wait_for(timeout=20_000)
    return httpx.get(f"{server.url}/v1/jobs/{job_id}/result").json()


def shown(text):
    """The number a cell shows ('32.760', '4.3 %'); None for the dash of a null."""
    t = text.strip()
    return None if t == DASH else float(t.split()[0])


def check_cell(page, key, expected, unit=1.0, digits=4, scope="#result-panel"):
    """The cell keyed ``key`` carries ``expected`` exactly and shows it in ``unit`` to ``digits`` digits."""
    cell = page.locator(f"{scope} td.value[data-key='{key}']")
    raw, text = cell.get_attribute("data-value"), cell.text_content()   # the runs table may be folded
    if expected is None:
        assert (raw, text) == ("", DASH), key
        return
    assert float(raw) == expected, key
    if shown(text) == 0.0 and expected != 0.0:                         # numerical noise is shown as 0
        assert abs(expected / unit) < 1e-12, (key, text)
        return
    assert shown(text) == pytest.approx(expected / unit, rel=10 ** (1 - digits), abs=1e-300), (key, text)


def plot_data(page, div_id):
    return page.evaluate(f"document.getElementById('{div_id}').data.map(t => ({{name: t.name, x: t.x, y: t.y, "
                         f"r: t.r, theta: t.theta, err: t.error_y && t.error_y.array}}))")


def traces_by_name(page, div_id):
    return {t["name"]: t for t in plot_data(page, div_id)}


def mpa(values):
    return [None if v is None else v / 1e6 for v in values]


def no_raw_nulls(page, panel="#result-panel"):
    body = page.locator(panel).text_content()
    assert not re.search(r"\bNaN\b|\bnull\b|\bundefined\b", body), "a null shown as text"


def check_planes(page, result):
    """Per plane: the off-axis plot (measured with error bars, Hankinson, fit, small strain) and the polar
    plot (the same curves mirrored to a full turn: 4 points an angle), and the plane's table row."""
    for plane, o in result["off_axis_planes"].items():
        n = len(o["angles_deg"])
        curve = traces_by_name(page, f"plot-offaxis-{plane}")
        assert list(curve) == ["measured", "Hankinson (eq. 11)", "orthotropic fit", "small strain"]
        np.testing.assert_allclose(curve["measured"]["x"], o["angles_deg"])
        np.testing.assert_allclose(curve["measured"]["y"], mpa(o["E"]), rtol=1e-12)
        np.testing.assert_allclose(curve["measured"]["err"], mpa(o["E_std"]), rtol=1e-12)
        np.testing.assert_allclose(curve["orthotropic fit"]["y"], mpa(o["orthotropic_fit"]["E_fit"]), rtol=1e-12)
        np.testing.assert_allclose(curve["small strain"]["y"], mpa(o["E_small_strain"]), rtol=1e-12)
        polar = traces_by_name(page, f"plot-polar-{plane}")
        assert list(polar) == list(curve)
        for name, source in [("measured", o["E"]), ("Hankinson (eq. 11)", o["E_hankinson"]),
                             ("orthotropic fit", o["orthotropic_fit"]["E_fit"]), ("small strain", o["E_small_strain"])]:
            assert len(polar[name]["r"]) == len(polar[name]["theta"]) == 4 * n
            np.testing.assert_allclose(polar[name]["r"][:n], mpa(source), rtol=1e-12)
            np.testing.assert_allclose(polar[name]["theta"][:n], o["angles_deg"])
        check_cell(page, f"nrmse_{plane}", o["nrmse"], digits=4)
        check_cell(page, f"G_fit_{plane}", o["orthotropic_fit"]["G"], 1e6, digits=4)


def check_in_axis(page, result):
    for axis, v in result["in_axis"].items():
        check_cell(page, f"E_{axis}", v["E"], 1e6, digits=5)
        check_cell(page, f"E_std_{axis}", v["E_std"], 1e6, digits=3)
        check_cell(page, f"E_small_{axis}", v.get("E_small_strain"), 1e6, digits=5)
        check_cell(page, f"nl_{axis}", v.get("nonlinearity"), 0.01, digits=3)


def check_runs(page, result):
    rows = page.locator("#runs tbody tr")
    assert rows.count() == len(result["runs"])
    bad = [n for n, r in enumerate(result["runs"]) if not r["certificate"]["converged"]]
    assert page.locator("#runs tbody tr.unconverged").count() == len(bad)
    for n, run in enumerate(result["runs"]):
        check_cell(page, f"E{n}", run["E"], 1e6, digits=5)
        check_cell(page, f"residual{n}", run["certificate"]["residual"], digits=2)
        check_cell(page, f"rotation{n}", run["rotation_deg"], digits=2)


# ---------------------------------------------------------------- tests
def test_submit_watch_and_read_a_result(page, server):
    page.click("button[data-preset=quick]")
    page.fill("input[name=angles]", "0, 45, 90")
    row, job_id = submit(page, "browser study")
    result = view(page, server, row, job_id)
    page.locator("#plot-polar-ij .main-svg").first.wait_for(timeout=20_000)

    spec = httpx.get(f"{server.url}/v1/jobs/{job_id}/spec").json()
    assert spec["tests"]["off_axis"] == {"planes": ["ij"], "angles_deg": [0.0, 45.0, 90.0]}
    assert page.locator("#result-warnings").is_hidden() == (result["warnings"] == [])
    check_in_axis(page, result)
    for k in ("Ei_Ej", "Ei_Ek", "Ej_Ek"):
        check_cell(page, k, result["anisotropy"][k], digits=5)
    check_planes(page, result)
    check_runs(page, result)
    for replicate, s in enumerate(result["specimens"]):
        check_cell(page, f"vf{replicate}", s["volume_fraction"], digits=4)
    assert page.locator("#plot-inaxis .gtitle").text_content() == "In-axis moduli"
    assert page.locator("#plot-inaxis .ytitle").text_content() == "E [MPa]"
    assert page.locator("#plot-inaxis .legendtext").all_text_contents() == ["E", "E small strain"]
    assert page.locator("#plot-offaxis-ij .xtitle").text_content() == "angle α [°] (α from i towards j)"
    assert page.locator("#plot-relerr .ytitle").text_content() == "relative error [%]"
    assert page.locator("#dl-h5").get_attribute("href") == f"/v1/jobs/{job_id}/result.h5"
    assert httpx.get(server.url + page.locator("#dl-vtk").get_attribute("href")).status_code == 200
    no_raw_nulls(page)

    page.click("#view3d")
    page.locator("#plot-3d .gl-container, #plot-3d .main-svg").first.wait_for(timeout=20_000)

    row.locator("input.pick").check()
    page.click("#compare-btn")
    page.locator("#compare-curve .main-svg").first.wait_for(timeout=20_000)
    ARTIFACTS.mkdir(exist_ok=True)
    page.screenshot(path=str(ARTIFACTS / "dashboard.png"), full_page=True)


def test_off_axis_planes_fabric_and_constants_without_shear(page, server):
    """A packing tested off-axis in the three planes (no shear): polar plots per plane, the fabric of every
    specimen, the constants it can give and a dash for the shear moduli it cannot."""
    page.click("button[data-preset=constants]")
    page.uncheck("input[name=constants]")
    for plane in ("ij", "ik", "jk"):
        page.uncheck(f"input[name=shear][value={plane}]")
        page.check(f"input[name=plane][value={plane}]")
    page.fill("input[name=angles]", "0, 45, 90")
    row, job_id = submit(page, "three planes")
    result = view(page, server, row, job_id)

    tests = httpx.get(f"{server.url}/v1/jobs/{job_id}/spec").json()["tests"]
    assert (tests["constants"], tests["shear"], tests["strain"]) == (False, [], 0.002)
    assert tests["off_axis"] == {"planes": ["ij", "ik", "jk"], "angles_deg": [0.0, 45.0, 90.0]}
    check_planes(page, result)
    check_in_axis(page, result)
    check_runs(page, result)
    assert page.locator("#runs tbody tr", has_text="small").count() == sum(
        r["strain_level"] == "small" for r in result["runs"]) > 0
    for s in result["specimens"]:
        rep = s["replicate"]
        for a in range(3):
            for b in range(3):
                check_cell(page, f"fabric{rep}_{a}{b}", s["fabric"]["tensor"][a][b], digits=3)
        share = page.locator(f"td.value[data-key=share{rep}]").inner_text()
        assert [float(x) for x in share.split(" / ")] == pytest.approx(
            [100 * x for x in s["fabric"]["axis_share"]], abs=0.051)

    c = result["constants"]
    assert c["G_ij"] is None and c["E_i"] is not None
    for key, value in c.items():
        check_cell(page, key, value, 1e6 if key[0] in "EG" else 1.0, digits=5 if key[0] in "EG" else 4)
    assert page.locator("#compliance").is_hidden()
    assert page.locator("#compliance-note").inner_text() == result["compliance_reason"]
    assert page.locator("#shear-block").is_hidden()
    no_raw_nulls(page)
    ARTIFACTS.mkdir(exist_ok=True)
    page.screenshot(path=str(ARTIFACTS / "dashboard-planes.png"), full_page=True)


def test_unconverged_runs_are_flagged(page, server):
    """A step budget too small to converge: the warning box lists the result's warnings, the job row is
    flagged, every run is marked, and the moduli no run certified show a dash."""
    page.click("button[data-preset=quick]")
    page.fill("input[name=size]", str(4 * 2 * R))
    page.fill("input[name=max_steps]", "60")
    page.fill("input[name=strain]", "0.002")
    row, job_id = submit(page, "budget too small")
    job = httpx.get(f"{server.url}/v1/jobs/{job_id}").json()
    assert "did not converge" in job["message"]
    assert row.locator(".job-warning").inner_text() == "⚠ " + job["message"]
    result = view(page, server, row, job_id)

    assert result["warnings"] and page.locator("#result-warnings").is_visible()
    assert page.locator("#result-warnings li").all_inner_texts() == result["warnings"]
    flagged = page.locator(f"#jobs tr[data-job='{job_id}']")
    assert "has-warnings" in flagged.get_attribute("class")
    assert flagged.locator(".job-warning").get_attribute("title") == "\n".join(result["warnings"])
    check_in_axis(page, result)          # every E null: a dash
    for n, v in enumerate(result["in_axis"].values()):
        assert v["E"] is None and v["E_reason"] in page.locator("#in-axis tbody tr").nth(n).inner_text()
    check_runs(page, result)
    assert page.locator("#runs tbody tr.unconverged").count() == len(result["runs"])
    assert page.locator("#runs-block").get_attribute("open") is not None
    assert page.locator("#runs tbody tr", has_text="step_budget").count() == len(result["runs"])
    check_cell(page, "runs_unconverged", len(result["runs"]), digits=1)
    no_raw_nulls(page)
    ARTIFACTS.mkdir(exist_ok=True)
    page.screenshot(path=str(ARTIFACTS / "dashboard-warnings.png"), full_page=True)


def test_nine_constants(page, server):
    """The nine-constants preset: the constants ± std, the reverse Poisson ratios and reciprocity,
    positive definiteness, the 36 compliance cells and the direct shear moduli, against the JSON."""
    page.click("button[data-preset=constants]")
    assert page.locator("input[name=constants]").is_checked()
    row, job_id = submit(page, "nine constants")
    result = view(page, server, row, job_id)

    c, sd = result["constants"], result["constants_std"]
    note = page.locator("#constants-strain")
    assert float(note.get_attribute("data-value")) == result["constants_strain"]
    assert f"{100 * result['constants_strain']:.3g} % plate strain" in note.inner_text()
    for key in c:
        unit, digits = (1e6, 5) if key[0] in "EG" else (1.0, 4)
        check_cell(page, key, c[key], unit, digits)
        check_cell(page, f"{key}_std", sd[key], unit, 3 if key[0] in "EG" else 2)
    for plane in ("ij", "ik", "jk"):
        check_cell(page, f"reciprocity_{plane}", result["reciprocity"][plane], digits=3)
        check_cell(page, f"shear_G_{plane}", result["shear"][plane]["G"], 1e6, digits=5)
    pd = page.locator("[data-key=positive_definite]")
    assert (pd.get_attribute("data-value"), pd.inner_text()) == (str(result["positive_definite"]).lower(), "yes")
    assert page.locator("#compliance td.value").count() == 36
    for a in range(6):
        for b in range(6):
            check_cell(page, f"S{a}{b}", result["compliance"][a][b], 1e-9, digits=4)
    assert page.locator("#compliance thead th").all_inner_texts()[1:] == ["i", "j", "k", "jk", "ik", "ij"]
    check_runs(page, result)
    assert page.locator("#runs tbody tr", has_text="shear").count() == sum(r["test"] == "shear" for r in result["runs"])
    # the in-axis chart on a log axis with labelled ticks (E_z beside E_x stays visible)
    axis = page.evaluate("document.getElementById('plot-inaxis').layout.yaxis")
    assert axis["type"] == "log" and {1, 2, 5} <= {round(t / 10 ** math.floor(math.log10(t))) for t in axis["tickvals"]}
    # a wood engineer's axis names: the keys stay i, j, k, the labels read L, R, T
    page.select_option("#axis-names", "LRT")
    assert page.locator("#constants th", has_text="G_LR").count() == 1 and page.locator("#poisson th", has_text="RT").count()
    check_cell(page, "G_ij", c["G_ij"], 1e6, 5)
    page.select_option("#axis-names", "ijk")
    no_raw_nulls(page)
    ARTIFACTS.mkdir(exist_ok=True)
    page.screenshot(path=str(ARTIFACTS / "dashboard-constants.png"), full_page=True)


def test_invalid_form_shows_the_errors_next_to_the_fields(page):
    page.click("button[data-preset=quick]")
    page.fill("input[name=element_radius]", "-1")
    page.fill("input[name=strain]", "0.5")
    page.click("#submit")
    for field, name, message in [("specimen.element_radius", "element_radius", "must be > 0"),
                                 ("tests.strain", "strain", "tests.strain must be <= 0.1")]:
        note = page.locator(f".field-error[data-error-for='{field}']")
        note.wait_for(timeout=10_000)
        assert message in note.inner_text()
        assert "invalid" in page.locator(f"input[name={name}]").get_attribute("class")
    ARTIFACTS.mkdir(exist_ok=True)
    page.screenshot(path=str(ARTIFACTS / "dashboard-invalid.png"))
    assert all("422" in e for e in page.console_errors)
    page.console_errors.clear()


def search_answer(answer):
    """The calibration answer with a batched search's fields (contract.md, "Wider specimens and search"):
    synthetic numbers in the format being built, on top of a real answer."""
    history = [{"generation": g, "evaluations": 8 * (g + 1), "best": 2.0 * 0.3 ** g, "mean": 5.0 * 0.5 ** g,
                "generation_best": 2.0 * 0.3 ** g, "failed": 0, "unconverged_runs": 0, "wall_s": 1.0,
                "best_parameters": {"young_modulus.i": 48.0 + g, "radius_ratio.i": 1.0 - 0.01 * g}} for g in range(6)]
    return {**answer, "history": history,
            "parameters": {"young_modulus.i": 48.46, "young_modulus.j": 4.923, "radius_ratio.i": 0.95},
            "targets": {"E_i": 5.0e7, "Ei_Ej": 10.0, "nu_ij": 0.3},
            "achieved": {**answer["achieved"], "Ei_Ej": 9.5, "nu_ij": None},
            "residuals": {"E_i": 0.002, "Ei_Ej": -0.051, "nu_ij": None}}


def test_calibration_form_and_a_search_answer(page, server):
    page.fill("#calibrate-form input[name=size]", str(4 * 2 * R))
    page.click("#calibrate")
    row = page.locator("#jobs tbody tr", has_text="calibration regular on_off").first
    row.locator(".status", has_text="succeeded").wait_for(timeout=120_000)
    job_id = row.get_attribute("data-job")
    answer = view(page, server, row, job_id, "#calibration-panel")
    assert page.locator("#calibration-verdict").inner_text().startswith("reachable: E_bi = 63.662 MPa")  # 50 MPa 4/pi
    assert page.locator("#calibration-table tbody tr").count() == len(answer["iterations"]) == 1
    assert page.locator("#calibration-history").is_hidden()
    assert page.locator("#calibration-residuals-block").is_hidden()

    # the same job answering as a search would: the file the worker wrote, with the search's fields
    settings = Settings(data_dir=server.data_dir)
    path = result_paths(settings, job_id)[0]
    path.write_text(json.dumps(search_answer(answer)))
    digest = _write_checksums(settings, job_id, [path])            # as its worker would have
    with sqlite3.connect(settings.db_path) as db:
        db.execute("UPDATE jobs SET result_sha256=? WHERE id=?", (digest, job_id))
    page.evaluate("document.getElementById('calibration-panel').dataset.shown = ''")
    search = view(page, server, row, job_id, "#calibration-panel")
    page.locator("#calibration-history .main-svg").first.wait_for(timeout=20_000)
    drawn = traces_by_name(page, "calibration-history")
    assert list(drawn) == ["best", "mean"]
    for name in drawn:
        assert drawn[name]["x"] == [h["evaluations"] for h in search["history"]]
        np.testing.assert_allclose(drawn[name]["y"], [h[name] for h in search["history"]], rtol=1e-15)
    assert page.evaluate("document.getElementById('calibration-history').layout.yaxis.type") == "log"
    assert page.locator("#calibration-history .xtitle").text_content() == "evaluations"
    scope = "#calibration-panel"
    for key, residual in search["residuals"].items():
        unit, digits = (1e6, 5) if key.startswith("E_") else (1.0, 5)
        check_cell(page, f"target_{key}", search["targets"][key], unit, digits, scope)
        check_cell(page, f"achieved_{key}", search["achieved"][key], unit, digits, scope)
        check_cell(page, f"residual_{key}", residual, digits=4, scope=scope)
    for key, value in search["parameters"].items():
        check_cell(page, f"param_{key}", value, digits=5, scope=scope)
    no_raw_nulls(page, scope)
    ARTIFACTS.mkdir(exist_ok=True)
    page.locator(scope).screenshot(path=str(ARTIFACTS / "dashboard-calibration.png"))


@pytest.mark.parametrize("path, ready", [("/docs", ".swagger-ui .opblock"), ("/redoc", "[data-section-id]")])
def test_the_api_docs_work_offline(browser, server, path, ready):
    """Swagger UI and ReDoc are served from the package (no CDN): every request outside the server is
    refused, and the page still draws the API's operations. (ReDoc's footer asks for its maker's logo
    image from outside: refused, it is decoration; no script, style or font goes outside.)"""
    context = browser.new_context()
    page = context.new_page()
    outside = []

    def route(r):
        if r.request.url.startswith(server.url):
            r.continue_()
        else:
            outside.append((r.request.resource_type, r.request.url))
            r.abort()

    page.route("**/*", route)
    page.goto(server.url + path)
    page.locator(ready).first.wait_for(timeout=20_000)
    assert "/v1/jobs" in page.content()
    assert [url for kind, url in outside if kind != "image"] == []
    context.close()


def test_the_form_opens_on_a_quick_study_and_shows_its_cost_before_submit(page, server):
    """The default is the quick preset (seconds); its cost line is POST /v1/estimate's; a paper-size
    study, estimated at minutes on a CPU, asks before it is submitted (declined: no job)."""
    quick = httpx.post(f"{server.url}/v1/estimate", json=_preset_spec(page, "quick")).json()
    assert page.locator("input[name=name]").input_value() == "quick regular 6³ (seconds)"
    page.locator("#cost", has_text=f"≈ {quick['runs']} runs of {quick['elements']} elements").wait_for(timeout=10_000)
    assert quick["seconds"] < 60 and quick["device"] in page.locator("#cost").inner_text()
    page.click("button[data-preset=on_off]")
    page.locator("#cost", has_text="min on").or_(page.locator("#cost", has_text=" h on")).wait_for(timeout=10_000)
    asked = []
    page.once("dialog", lambda d: (asked.append(d.message), d.dismiss()))
    before = httpx.get(f"{server.url}/v1/jobs").json()["count"]
    page.click("#submit")
    page.wait_for_timeout(1500)
    assert asked and "Submit it?" in asked[0] and httpx.get(f"{server.url}/v1/jobs").json()["count"] == before


def _preset_spec(page, key):
    return page.evaluate(f"window.ORTHODEM_PRESETS['{key}'].spec")
