# The two commands: `make train` and `make test`. Each creates .venv when missing and installs
# the project with the pinned constraints; a second run installs nothing.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed
CONFIG ?= zoo/ours.yml
ARGS   ?=
# pytest workers (pytest-xdist), each test file in one of them: two for the two cores of CI
WORKERS ?= 2

.PHONY: install train test lint bench clean

install: $(STAMP)

$(STAMP): setup.cfg pyproject.toml constraints.txt
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q -c constraints.txt -e ".[test]"
	touch $(STAMP)

train: $(STAMP)
	$(BIN)/gbsrl train $(CONFIG) $(ARGS)

lint: $(STAMP)
	$(BIN)/ruff check gbsrl_sb3 envs tests benchmarks

test: $(STAMP) lint
	$(BIN)/python -m pytest -q -n $(WORKERS) --dist loadfile $(ARGS)

bench: $(STAMP)
	for b in benchmarks/*.py; do $(BIN)/python $$b || exit 1; done

clean:
	rm -rf $(VENV) build *.egg-info .pytest_cache
