# Two entry points for a newcomer: `make demo` and `make test`. Both build .venv from nothing, each
# installing only what it runs: the demo the [train] extra, the tests also [dev,ray,onnx].
PYTHON ?= python3
VENV   ?= .venv
BIN    := $(VENV)/bin
DEMO_STAMP := $(VENV)/.installed-demo
STAMP  := $(VENV)/.installed

.PHONY: demo test lint dist clean

# CONSTRAINTS pins torch 2.13.0; on this project's machines a CPU build of it lies where pip finds
# it, elsewhere the pin takes the package index's build (on Linux a CUDA build of several GB). On
# any other machine install the torch you want into $(VENV) first, then `make CONSTRAINTS=` keeps
# it (any torch in the [train] range is accepted, CPU or CUDA).
CONSTRAINTS ?= constraints/cpu.txt
# -qq: pip's errors only (its warnings here are about this machine's package-index settings)
PIP_INSTALL = $(BIN)/pip install --quiet --quiet $(if $(CONSTRAINTS),-c $(CONSTRAINTS))

$(DEMO_STAMP): pyproject.toml $(CONSTRAINTS)
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --quiet --upgrade pip
	$(PIP_INSTALL) -e '.[train]'
	$(BIN)/python -c "import torch; print('torch', torch.__version__, 'CUDA ' + torch.version.cuda if torch.version.cuda else 'CPU build')"
	touch $(DEMO_STAMP)

# The test extras on top of the demo's install (so `make demo` then `make test` adds only them).
$(STAMP): $(DEMO_STAMP) pyproject.toml $(CONSTRAINTS)
	$(PIP_INSTALL) -e '.[train,dev,ray,onnx]'
	touch $(STAMP)

demo: $(DEMO_STAMP)
	PATH=$(abspath $(BIN)):$$PATH bash scripts/demo.sh

test: $(STAMP)
	$(BIN)/ruff check lcprep lctrain tests benchmarks
	$(BIN)/python -m pytest -q

lint: $(STAMP)
	$(BIN)/ruff check lcprep lctrain tests benchmarks

# dist/: the wheel and the sdist (whose tests run from the unpacked sdist: tests/** is in it).
dist: $(DEMO_STAMP)
	$(PIP_INSTALL) build
	rm -rf dist
	$(BIN)/python -m build --outdir dist .

clean:
	rm -rf $(VENV) demo dist
