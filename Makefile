# Quick start: `make run` and `make test`. Both create .venv on first use.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed
JOBS   ?= 2

.PHONY: run lint test test-slow test-huge docs validate validate-quick bench clean

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test]'
	touch $(STAMP)

run: $(STAMP)
	$(BIN)/stickslip run couette-2006 --set V=0.001,0.01,0.1 --out out/couette-2006

lint: $(STAMP)
	$(BIN)/ruff check .

test: lint
	$(BIN)/python -m pytest -n $(JOBS) --nbmake tests notebooks

# the slow statistical runs, not the huge ones (over 10 min or 4 GB each)
test-slow: $(STAMP)
	$(BIN)/python -m pytest -n $(JOBS) --runslow --nbmake tests notebooks

# the huge runs alone and one at a time (the largest needs ~13 GB): hours
test-huge: $(STAMP)
	$(BIN)/python -m pytest --runhuge -m huge tests

validate: $(STAMP)
	$(BIN)/python -m pip install --quiet -e '.[test,bench]'
	$(BIN)/python validation/suite.py --out validation/report

validate-quick: $(STAMP)
	$(BIN)/python -m pip install --quiet -e '.[test,bench]'
	$(BIN)/python validation/suite.py --quick --out validation/report

bench: $(STAMP)
	$(BIN)/python -m pip install --quiet -e '.[test,bench]'
	$(BIN)/python validation/bench.py

clean:
	rm -rf out $(VENV) .pytest_cache
