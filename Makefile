# Two entry points for a newcomer: `make demo` and `make test`. Both build .venv from nothing.
PYTHON ?= python3
VENV   ?= .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

.PHONY: demo test lint bench clean

# CONSTRAINTS pins this machine's torch (the CPU build of 2.13.0 lying on this disk); the package
# itself asks only a range. On a GPU machine: install your CUDA torch into $(VENV) first, then
# `make CONSTRAINTS=` keeps it (any torch in the [train] range is accepted, CPU or CUDA).
CONSTRAINTS ?= constraints/cpu.txt

$(STAMP): pyproject.toml $(CONSTRAINTS)
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet $(if $(CONSTRAINTS),-c $(CONSTRAINTS)) -e '.[train,dev,ray]'
	$(BIN)/python -c "import torch; print('torch', torch.__version__, 'CUDA ' + torch.version.cuda if torch.version.cuda else 'CPU build')"
	touch $(STAMP)

demo: $(STAMP)
	PATH=$(abspath $(BIN)):$$PATH bash scripts/demo.sh

test: $(STAMP)
	$(BIN)/ruff check lcprep lctrain tests benchmarks
	$(BIN)/python -m pytest -q

lint: $(STAMP)
	$(BIN)/ruff check lcprep lctrain tests benchmarks

clean:
	rm -rf $(VENV) demo
