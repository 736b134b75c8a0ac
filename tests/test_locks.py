"""The locks (requirements/*.lock, ``make lock``) pin a version of every dependency that
pyproject.toml declares, within its bounds: ``make run`` installs the runtime lock alone, ``make
test`` the test lock."""

import re
import tomllib
from pathlib import Path

from packaging.requirements import Requirement

ROOT = Path(__file__).resolve().parents[1]


def _pins(name: str) -> dict[str, str]:
    text = (ROOT / "requirements" / name).read_text()
    return {m.group(1).lower().replace("_", "-"): m.group(2) for m in re.finditer(r"^([\w.-]+)==(\S+)", text, re.M)}


def _check(requirements: list[str], pins: dict[str, str]) -> None:
    for line in requirements:
        req = Requirement(line)
        name = req.name.lower().replace("_", "-")
        assert name in pins, f"{name} is not in the lock: run make lock"
        assert req.specifier.contains(pins[name], prereleases=True), f"{name}=={pins[name]} is outside {req.specifier}"


def test_the_runtime_lock_pins_every_runtime_dependency_within_its_bounds():
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    runtime = _pins("runtime.lock")
    _check(project["dependencies"], runtime)
    assert not {"pytest", "playwright", "ray", "schemathesis"} & set(runtime)   # make run: the runtime alone


def test_the_test_lock_pins_the_test_extras_too():
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    _check(project["dependencies"] + project["optional-dependencies"]["test"], _pins("test.lock"))
