# One command per job; each creates .venv first when it is missing.
PY     := .venv/bin/python
VENV   := .venv/.installed
ARGS   ?=
# pytest workers of `make test` (pytest-xdist): CI's machines have 2 cores
TEST_JOBS ?= 2

.PHONY: setup test test-slow lint bench train clean

$(VENV): pyproject.toml
	python3 -m venv .venv
	.venv/bin/pip install -q --upgrade pip
	.venv/bin/pip install -q -e '.[test,launchers,bench,dashboards]'
	touch $(VENV)

setup: $(VENV)

test: $(VENV)
	.venv/bin/lint-imports --no-cache
	OMP_NUM_THREADS=1 WANDB_MODE=disabled $(PY) -m pytest -q -n $(TEST_JOBS) --dist loadgroup $(ARGS)

test-slow: $(VENV)
	OMP_NUM_THREADS=1 WANDB_MODE=disabled $(PY) -m pytest -q -m slow $(ARGS)

lint: $(VENV)
	.venv/bin/ruff check src tests
	.venv/bin/lint-imports --no-cache

bench: $(VENV)
	$(PY) -m ebcadrl.bench $(ARGS)

train: $(VENV)
	$(PY) -m ebcadrl.train +experiment=eb_cadrl $(ARGS)

clean:
	rm -rf .venv outputs multirun .pytest_cache
