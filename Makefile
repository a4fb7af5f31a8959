# Quick start: `make run` and `make test`. Both create .venv on first use.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed
JOBS   ?= 2

.PHONY: run lint test test-slow test-huge docs docs-figure validate validate-quick bench clean

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test]'
	touch $(STAMP)

run: $(STAMP)
	$(BIN)/stickslip run couette-2006 --set V=0.001,0.01,0.1 --out out/couette-2006

lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .

test: lint
	$(BIN)/python -m pytest -n $(JOBS) --nbmake tests notebooks

# the slow statistical runs, not the huge ones (over 10 min or 4 GB each)
test-slow: $(STAMP)
	$(BIN)/python -m pytest -n $(JOBS) --runslow --nbmake tests notebooks

# the huge runs alone and one at a time (the largest needs ~13 GB): hours
test-huge: $(STAMP)
	$(BIN)/python -m pytest --runhuge -m huge tests

# docs/accuracy_and_cost.md and docs/api.md; after `make validate` or `make validate-quick`
# it first refreshes the snapshot docs/data/validation_results.json from validation/report
docs: $(STAMP)
	$(BIN)/python docs/generate.py $(if $(wildcard validation/report/results.json),--snapshot validation/report)

# the README's figure: the velocity distributions `make run` writes
docs-figure: run
	mkdir -p docs/figures
	cp out/couette-2006/velocity_pdf.png docs/figures/quickstart_velocity_pdf.png

validate: $(STAMP)
	$(BIN)/python -m pip install --quiet -e '.[test,bench]'
	$(BIN)/python -m validation.suite --out validation/report

validate-quick: $(STAMP)
	$(BIN)/python -m pip install --quiet -e '.[test,bench]'
	$(BIN)/python -m validation.suite --quick --out validation/report

bench: $(STAMP)
	$(BIN)/python -m pip install --quiet -e '.[test,bench]'
	$(BIN)/python -m validation.benchmarks

clean:
	rm -rf out $(VENV) .pytest_cache
