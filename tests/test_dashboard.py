"""The dashboard in a real browser: Playwright drives Debian's headless Chromium
against a real ``orthodem serve`` (uvicorn + worker) on a temporary data directory."""

import os
import shutil
from pathlib import Path

import httpx
import numpy as np
import pytest

from orthodem.paper import PAPER_RADIUS
from tests.test_service_http import Server

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
pytestmark = pytest.mark.skipif(CHROMIUM is None, reason="Debian's chromium is not installed (make test installs it)")
ARTIFACTS = Path(os.environ.get("ORTHODEM_TEST_ARTIFACTS", "test-artifacts"))
R = PAPER_RADIUS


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
    context.close()


def test_submit_watch_and_read_a_result(page, server):
    page.click("button[data-preset=quick]")
    page.fill("input[name=name]", "browser study")
    page.fill("input[name=angles]", "0, 45, 90")
    page.click("#submit")
    row = page.locator("#jobs tbody tr", has_text="browser study")
    row.locator(".status", has_text="succeeded").wait_for(timeout=120_000)
    row.locator("button.view").click()
    page.locator("#plot-inaxis .main-svg").first.wait_for(timeout=20_000)
    page.locator("#plot-polar .main-svg").first.wait_for(timeout=20_000)

    job_id = page.locator("#result-panel").get_attribute("data-job")
    result = httpx.get(f"{server.url}/v1/jobs/{job_id}/result").json()
    for axis in "xyz":
        shown = float(page.locator(f"td.value[data-key=E_{axis}]").get_attribute("data-value"))
        assert shown == result["in_axis"][axis]["E"]
    assert float(page.locator("td.value[data-key=Ei_Ej]").get_attribute("data-value")) == result["anisotropy"]["Ei_Ej"]
    assert float(page.locator("td.value[data-key=nrmse]").get_attribute("data-value")) == result["off_axis"]["nrmse"]
    assert page.locator("#plot-inaxis .gtitle").text_content() == "In-axis moduli"
    assert page.locator("#plot-inaxis .ytitle").text_content() == "E [MPa]"
    assert page.locator("#plot-offaxis .xtitle").text_content() == "angle α [°]"
    assert float(page.locator("td.value[data-key=G]").get_attribute("data-value")) == result["off_axis"]["orthotropic_fit"]["G"]
    assert page.locator("#plot-offaxis .legendtext").all_text_contents() == ["measured", "Hankinson (eq. 11)", "orthotropic fit"]
    drawn = page.evaluate("document.getElementById('plot-offaxis').data[2].y")
    np.testing.assert_allclose(drawn, np.array(result["off_axis"]["orthotropic_fit"]["E_fit"]) / 1e6, rtol=1e-12)
    assert page.locator("#plot-relerr .ytitle").text_content() == "relative error [%]"
    assert page.locator("#dl-h5").get_attribute("href") == f"/v1/jobs/{job_id}/result.h5"
    assert httpx.get(server.url + page.locator("#dl-vtk").get_attribute("href")).status_code == 200

    page.click("#view3d")
    page.locator("#plot-3d .gl-container, #plot-3d .main-svg").first.wait_for(timeout=20_000)

    row.locator("input.pick").check()
    page.click("#compare-btn")
    page.locator("#compare-curve .main-svg").first.wait_for(timeout=20_000)
    ARTIFACTS.mkdir(exist_ok=True)
    page.screenshot(path=str(ARTIFACTS / "dashboard.png"), full_page=True)
    assert page.console_errors == []
    assert page.outside_requests == []


def test_invalid_form_shows_the_error_next_to_the_field(page):
    page.click("button[data-preset=quick]")
    page.fill("input[name=element_radius]", "-1")
    page.click("#submit")
    note = page.locator(".field-error[data-error-for='specimen.element_radius']")
    note.wait_for(timeout=10_000)
    assert "must be > 0" in note.inner_text()
    assert "invalid" in page.locator("input[name=element_radius]").get_attribute("class")
    ARTIFACTS.mkdir(exist_ok=True)
    page.screenshot(path=str(ARTIFACTS / "dashboard-invalid.png"))
    assert page.console_errors == [] or all("422" in e for e in page.console_errors)


def test_calibration_form(page):
    page.fill("#calibrate-form input[name=size]", str(4 * 2 * R))
    page.click("#calibrate")
    row = page.locator("#jobs tbody tr", has_text="calibration regular on_off").first
    row.locator(".status", has_text="succeeded").wait_for(timeout=120_000)
    row.locator("button.view").click()
    verdict = page.locator("#calibration-verdict")
    verdict.wait_for(timeout=10_000)
    assert verdict.inner_text().startswith("reachable: E_bi = 63.662 MPa")   # 50 MPa * 4 / pi
    assert page.locator("#calibration-table tbody tr").count() == 1
    assert page.console_errors == []
