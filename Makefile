# softkoop: `make book` (main job) and `make test`. Both create .venv from environment.txt when missing.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

.PHONY: book test bench venv clean

venv: $(STAMP)

$(STAMP): environment.txt pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -r environment.txt
	$(PY) -m pip install --quiet --no-deps --config-settings editable_mode=compat -e .
	touch $(STAMP)

## Main job: execute every chapter notebook in full mode and build the HTML book (offline, warnings as errors).
book: $(STAMP)
	$(PY) book/build.py

## Unit tests plus every notebook executed by papermill in its fast mode.
test: $(STAMP)
	$(PY) -m pytest

## Speed and scale tables (not tests).
bench: $(STAMP)
	$(PY) -m pip install --quiet -r benchmarks/requirements.txt
	for b in benchmarks/bench_*.py; do echo "== $$b"; $(PY) -W ignore $$b || exit 1; done

clean:
	rm -rf book/_build book/chapters book/scorecard.md
