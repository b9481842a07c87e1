# dieselgov: the user's verbs. Every target installs what it needs into a project-local .venv.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

.PHONY: setup demo identify report test bench clean

setup: $(STAMP)

$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[test]'
	touch $(STAMP)

DESIGN := build/design/design.json

## demo: the main job: engine-model figures, then the software study, into build/report/
demo: $(STAMP)
	$(VENV)/bin/dieselgov demo --out build/report
	$(VENV)/bin/dieselgov identify --out $(DESIGN)
	$(VENV)/bin/dieselgov report --design $(DESIGN) --out build/report

## identify: the control models and the design file
identify: $(STAMP)
	$(VENV)/bin/dieselgov identify --out $(DESIGN)

## report: the software study (every controller over every scenario): metrics and Figs. 7-11
report: $(STAMP)
	$(VENV)/bin/dieselgov identify --out $(DESIGN)
	$(VENV)/bin/dieselgov report --design $(DESIGN) --out build/report

## test: the test suite
test: $(STAMP)
	$(PY) -m pytest -q

## bench: speed of the engine model and per-step time of the float controllers
bench: $(STAMP)
	$(VENV)/bin/dieselgov bench --design $(DESIGN)

clean:
	rm -rf build
