# `make demo` and `make test` build the virtual environment themselves on first use.
PYTHON ?= python3.11
VENV := .venv
PY := $(VENV)/bin/python
# Camera frames need a Vulkan device (a GPU driver's, or Mesa lavapipe on a CPU: docs/getting-started.md); without one
# the demo still simulates, inks and checks collisions, and says it skipped rendering.

$(VENV)/.installed: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	# torch is pinned to the 2.14 line that torchrl 0.14's C++ extension is built against.
	$(PY) -m pip install --quiet "torch==2.14.1"
	$(PY) -m pip install --quiet -e ".[test]"
	touch $@

venv: $(VENV)/.installed

demo: venv  ## TEO draws a test sketch with the shipped agent in SAPIEN -> outputs/execute/<date>/<time>/
	$(PY) -m torchrl_sketch.execute robot=sapien $(ARGS)

smoke: venv  ## a two-minute end-to-end training run
	$(PY) -m torchrl_sketch.train +experiment=smoke

test: venv  ## the whole test suite
	$(PY) -m pytest -q

# Ruff with the rule set pinned in pyproject.toml ([tool.ruff]); `ruff check --fix` mends most findings.
lint: venv  ## ruff over the package, tests and docs' scripts
	$(VENV)/bin/ruff check .

# The documentation site (mkdocs.yml, docs/) into $(SITE_DIR); --strict fails on a broken link or docstring.
SITE_DIR ?= site
docs: venv  ## the documentation site -> site/
	$(VENV)/bin/mkdocs build --strict --site-dir $(SITE_DIR)

bench: venv
	$(PY) -m torchrl_sketch.bench env
	$(PY) -m torchrl_sketch.bench learner
	$(PY) -m torchrl_sketch.bench ik

.PHONY: venv demo smoke test lint docs bench
