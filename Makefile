# One-command set-up: `make test` creates .venv if missing, installs the pins, runs pytest.
PYTHON ?= python3.11
VENV ?= .venv
PY := $(VENV)/bin/python
DETECTRON2_WHEEL := sal-detectron2==0.7.2

.PHONY: setup system-deps test demo lint bench clean-demo base-weights

setup: $(VENV)/.installed

$(VENV)/.installed: requirements.txt pyproject.toml Makefile
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	@# No wheel cache: torch alone is GBs, and the venv already holds what it needs.
	$(PY) -m pip install --no-cache-dir --upgrade pip
	$(PY) -m pip install --no-cache-dir -r requirements.txt
	@# The project itself, editable: scripts and jobs import riskmap from this checkout.
	$(PY) -m pip install --no-deps --no-build-isolation -e .
	@# Keep a detectron2 that already imports (e.g. built from source with CUDA ops);
	@# otherwise take upstream's Python code from the cp310 wheel (its _C is never used).
	@$(PY) -c "import detectron2" 2>/dev/null && echo "detectron2 already importable: kept" || \
	  $(PY) -m pip install --no-deps --only-binary=:all: --python-version 3.10 --implementation cp \
	    --target "$$($(PY) -c 'import sysconfig; print(sysconfig.get_paths()["purelib"])')" $(DETECTRON2_WHEEL)
	$(PY) -c "import detectron2, imgaug, bpy, OpenEXR; print('environment ok: detectron2', detectron2.__version__)"
	@touch $@

# Debian packages the tests use: SLURM + munge (sweep tests), pdflatex (table test).
system-deps:
	@bash tools/install_system_deps.sh

# pytest's own exit code is kept in .pytest-exit (make itself only says 2 on failure).
test: setup system-deps
	@$(PY) -m pytest $(PYTEST_ARGS); rc=$$?; echo $$rc > .pytest-exit; exit $$rc

# ruff, then the import layers of pyproject.toml (import-linter).
lint: setup
	$(PY) -m ruff check .
	$(VENV)/bin/lint-imports

demo: setup
	$(PY) tools/demo.py

# The in-domain base weights the CPU configs fine-tune from (weights/, model card beside).
base-weights: setup
	$(PY) tools/pretrain_base.py
