# dieselgov: the user's verbs. Every target installs what it needs into a project-local .venv.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

.PHONY: setup demo test bench clean

setup: $(STAMP)

$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[test]'
	touch $(STAMP)

## demo: the main job: figures of the engine model into build/report/
demo: $(STAMP)
	$(VENV)/bin/dieselgov demo --out build/report

## test: the test suite
test: $(STAMP)
	$(PY) -m pytest -q

## bench: speed of the engine model (simulated seconds per wall second)
bench: $(STAMP)
	$(VENV)/bin/dieselgov bench

clean:
	rm -rf build
