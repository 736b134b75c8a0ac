# Two commands: `make run` and `make test`. Both create .venv and install what they need:
# `make run` the runtime alone (requirements/runtime.lock), `make test` the test extras too
# (requirements/test.lock); `make lock` regenerates both locks from pyproject.toml.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
RUNTIME_STAMP := $(VENV)/.runtime
TEST_STAMP    := $(VENV)/.installed
LOWEST := .venv-lowest
HOST ?= 127.0.0.1
PORT ?= 8000

# the smoke subset run against the lowest versions pyproject.toml allows (lowest-direct)
SMOKE := tests/test_lattice.py tests/test_result_models.py tests/test_front_door.py tests/test_reliability.py \
         tests/test_api_routes.py tests/test_worker.py tests/test_queue.py tests/test_study_cli.py \
         tests/test_h5_layout.py tests/test_calibrate.py
SMOKE_DESELECT := --deselect tests/test_result_models.py::test_the_reference_pages_in_the_docs_are_generated_from_the_models

.PHONY: run test test-lowest install lock bench clean

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip

$(RUNTIME_STAMP): pyproject.toml requirements/runtime.lock | $(BIN)/python
	$(BIN)/python -m pip install -q -r requirements/runtime.lock
	$(BIN)/python -m pip install -q --no-deps -e .
	touch $@

$(TEST_STAMP): pyproject.toml requirements/test.lock | $(BIN)/python
	$(BIN)/python -m pip install -q -r requirements/test.lock
	$(BIN)/python -m pip install -q --no-deps -e .
	touch $(RUNTIME_STAMP) $@

install: $(TEST_STAMP)

run: $(RUNTIME_STAMP)
	$(BIN)/orthodem serve --host $(HOST) --port $(PORT)

# the dashboard tests drive Debian's Chromium through Playwright
CHROMIUM := $(shell command -v chromium 2>/dev/null)

test: $(TEST_STAMP)
ifeq ($(CHROMIUM),)
	-(apt-get update -qq && apt-get install -y -qq chromium) >/dev/null 2>&1 || echo "warning: could not install chromium; dashboard browser tests will be skipped"
endif
	$(BIN)/python -m pytest -q $(PYTEST_ARGS)
	$(MAKE) --no-print-directory test-lowest

# the lowest versions of every direct dependency pyproject.toml allows, in an environment of their own
test-lowest: $(TEST_STAMP)
	rm -rf $(LOWEST)
	$(BIN)/uv venv -q --python $(PYTHON) $(LOWEST)
	$(BIN)/uv pip install -q --python $(LOWEST)/bin/python --resolution lowest-direct -e . "pytest>=8" "httpx>=0.27"
	$(LOWEST)/bin/python -m pytest -q -p no:cacheprovider $(SMOKE) $(SMOKE_DESELECT)

lock: $(TEST_STAMP)
	$(BIN)/uv pip compile -q pyproject.toml --python-version 3.11 -o requirements/runtime.lock
	$(BIN)/uv pip compile -q pyproject.toml --extra test --python-version 3.11 -o requirements/test.lock

bench: $(TEST_STAMP)
	$(BIN)/orthodem bench

clean:
	rm -rf $(VENV) $(LOWEST) *.egg-info
