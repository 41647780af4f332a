# kflog: the two commands that matter are `make demo` and `make test`.
# Each creates .venv and installs what it needs when missing.
PY ?= python3.11
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.kflog-installed

.PHONY: demo test lint bench screenshots clean

$(STAMP): pyproject.toml scripts/sysdeps.sh
	bash scripts/sysdeps.sh
	@echo "kflog: installing into $(VENV) (about 80 s on a fresh machine; once)"
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	@# pip's own progress bars on a terminal, quiet in CI logs
	$(BIN)/python -m pip install $$([ -t 1 ] || echo -q) -e ".[test]"
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/python -m kflog.app.demo

test: $(STAMP)
	$(BIN)/ruff check kflog learners replay schemas tests benchmarks
	$(BIN)/python -m pytest -q -p no:cacheprovider -n auto --dist loadgroup

lint: $(STAMP)
	$(BIN)/ruff check kflog learners replay schemas tests benchmarks

bench: $(STAMP)
	for b in benchmarks/bench_*.py; do $(BIN)/python $$b || exit 1; done

screenshots: $(STAMP)
	PY=$(abspath $(BIN))/python bash scripts/screenshots.sh

clean:
	rm -rf $(VENV) build *.egg-info
