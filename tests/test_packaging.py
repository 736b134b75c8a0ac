"""The installed package: one namespace, ``orthodem``, and the CLI running from a wheel.

The wheel is built from this checkout and installed (without dependencies) in a
fresh virtualenv whose dependencies come from the test environment's
site-packages through a ``.pth`` line, so that nothing of the source tree (nor
its editable install) is importable there; ``orthodem run`` then runs the quick
example from another directory.
"""

import json
import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
QUICK = ROOT / "examples" / "regular_in_axis_small.json"


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("wheel")
    subprocess.run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "-w", str(out),
                    str(ROOT)], check=True)
    return next(out.glob("orthodem-*.whl"))


def test_the_wheel_adds_one_top_level_package(wheel):
    with zipfile.ZipFile(wheel) as z:
        names = z.namelist()
    top = {n.split("/")[0] for n in names if not n.split("/")[0].endswith((".dist-info", ".data"))}
    assert top == {"orthodem"}
    for sub in ("kernels", "schemas", "service", "service/api/templates", "service/api/static"):
        assert any(n.startswith(f"orthodem/{sub}/") for n in names), sub
    assert "orthodem/paper.py" in names and "orthodem/__init__.py" in names


def test_orthodem_run_from_the_installed_wheel(wheel, tmp_path):
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True)
    py = venv / "bin" / "python"
    site = Path(subprocess.run([str(py), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                               check=True, capture_output=True, text=True).stdout.strip())
    (site / "test_dependencies.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    subprocess.run([sys.executable, "-m", "pip", "--python", str(py), "install", "-q", "--no-deps", str(wheel)],
                   check=True)
    work = tmp_path / "elsewhere"
    work.mkdir()
    found = subprocess.run([str(py), "-c", "import orthodem, orthodem.kernels; print(orthodem.__file__)"],
                           cwd=work, check=True, capture_output=True, text=True).stdout
    assert str(site) in found and str(ROOT) not in found
    out = work / "result.json"
    run = subprocess.run([str(venv / "bin" / "orthodem"), "run", str(QUICK), "--device", "cpu", "--quiet",
                          "--out", str(out)], cwd=work, capture_output=True, text=True)
    assert run.returncode == 0, run.stderr
    result = json.loads(out.read_text())
    assert result["anisotropy"]["Ei_Ej"] == pytest.approx(20.0, rel=5e-3)   # eq. 2: E_bi / E_bj
    assert result["anisotropy"]["Ei_Ek"] == pytest.approx(100.0, rel=5e-3)  # E_bi / E_bk


def test_the_package_declares_its_licence_and_ships_its_type_hints():
    import tomllib
    from importlib import resources

    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    assert project["license"] == "MIT" and project["license-files"] == ["LICENSE"]
    assert (ROOT / "LICENSE").read_text().startswith("MIT License") and "Typing :: Typed" in project["classifiers"]
    for name in ("orthodem", "orthodem.kernels", "orthodem.schemas", "orthodem.service"):
        assert resources.files(name).joinpath("py.typed").is_file(), name
    for doc in ("CHANGELOG.md", "CITATION.cff"):
        assert (ROOT / doc).is_file()
