# The README's two commands, `make demo` and `make test`, bootstrap .venv themselves.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed-stamp

.PHONY: install fmus demo test bench clean

install: $(STAMP)

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/pip install -q -e '.[train,fmu,dev,ns3]'
	touch $(STAMP)

# plant FMUs from fmus/*.mo; `dmpc fmu build` itself also skips models whose inputs are unchanged
FMU_STAMP := fmus/build/.stamp.json
fmus: $(FMU_STAMP)

$(FMU_STAMP): $(STAMP) $(wildcard fmus/*.mo fmus/templates/*) fmus/modelica.py fmus/codegen.py fmus/builder.py
	$(BIN)/dmpc fmu build
	touch $@

# the paper's example with the shipped autoencoder (a run directory), then FC vs RC side by side
demo: $(STAMP) fmus
	$(BIN)/dmpc run configs/scenarios/paper_example_n2.yaml --set codec.name=autoencoder --out results/demo/run --force
	$(BIN)/dmpc experiment example --out results/demo/example --force

test: $(STAMP) fmus
	$(BIN)/python -m pytest -q

bench: $(STAMP)
	for b in benchmarks/bench_*.py; do $(BIN)/python $$b || exit 1; done

clean:
	rm -rf $(VENV) results/demo .pytest_cache
