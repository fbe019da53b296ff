# The README's two commands, `make demo` and `make test`, bootstrap .venv themselves.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed-stamp

.PHONY: install fmus demo test bench clean chromium

install: $(STAMP)

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/pip install -q -e '.[train,fmu,dev]'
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

# headless Chromium for tests/test_report.py (Debian's package): installed when missing and apt-get is there
chromium:
	@command -v chromium >/dev/null || ! command -v apt-get >/dev/null || \
	  apt-get install -y -q chromium || (apt-get update -q && apt-get install -y -q chromium) || \
	  echo "chromium could not be installed: tests/test_report.py skips its browser tests"

test: $(STAMP) fmus chromium
	$(BIN)/python -m pytest -q

bench: $(STAMP)
	for b in benchmarks/bench_*.py; do $(BIN)/python $$b || exit 1; done

clean:
	rm -rf $(VENV) results/demo .pytest_cache
