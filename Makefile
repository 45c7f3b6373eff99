# Two entry points for a newcomer: `make demo` and `make test`. Both build .venv from nothing.
PYTHON ?= python3
VENV   ?= .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

.PHONY: demo test lint bench clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	# torch first, alone: pip then takes the CPU build of 2.13.0 and the project's pin
	# (torch==2.13.0 in [train]) is already satisfied, so no multi-GB CUDA wheel is pulled.
	$(BIN)/pip install --quiet 'torch==2.13.0'
	$(BIN)/python -c "import torch, sys; sys.exit(0 if not torch.version.cuda else 'CUDA torch installed; expected the CPU build')"
	$(BIN)/pip install --quiet -e '.[train,dev,ray]'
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
