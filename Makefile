# The README's two commands, `make demo` and `make test`, bootstrap .venv themselves.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed-stamp

.PHONY: install fmus demo test bench clean deb-env test-deb chromium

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

# headless Chromium for tests/test_report.py (Debian's package): installed when missing and apt-get is there
chromium:
	@command -v chromium >/dev/null || ! command -v apt-get >/dev/null || \
	  apt-get install -y -q chromium || (apt-get update -q && apt-get install -y -q chromium) || \
	  echo "chromium could not be installed: tests/test_report.py skips its browser tests"

test: $(STAMP) fmus chromium
	$(BIN)/python -m pytest -q
	$(MAKE) test-deb

# The secure build and the Raspberry Pi route (docs/deploy-pi.md): Debian's Cyclone 0.10.2 with the
# DDS Security plugins, the binding built from source against it, the project without torch or FMU
# compilers. Needs apt-get and root (CI); elsewhere `make test` prints why and skips the DDS tests in it.
DEB_VENV  := .venv-deb
DEB_STAMP := $(DEB_VENV)/.installed-stamp
DEB_HOME  := $(DEB_VENV)/cyclonedds-home
# the DDS tests run again on the Debian build: engine equality, hosts in namespaces, faults, security
DEB_TESTS := tests/test_dds_engine.py tests/test_dds_netns.py tests/test_security.py $(wildcard tests/test_faults.py)
deb-env: $(DEB_STAMP)

$(DEB_STAMP): pyproject.toml
	apt-get install -y -q libddsc0debian cyclonedds-dev
	test -x $(DEB_VENV)/bin/python || $(PYTHON) -m venv $(DEB_VENV)
	# the binding's setup wants a Cyclone install tree: include/, lib/libddsc.so, lib/cmake, bin/idlc
	lib=$$(dirname $$(dpkg -L cyclonedds-dev | grep '/libddsc\.so$$')) && \
	  mkdir -p $(DEB_HOME)/lib $(DEB_HOME)/bin && \
	  ln -sfn /usr/include $(DEB_HOME)/include && ln -sf $$lib/libddsc.so $(DEB_HOME)/lib/libddsc.so && \
	  ln -sfn $$lib/cmake $(DEB_HOME)/lib/cmake && ln -sf $$(command -v idlc) $(DEB_HOME)/bin/idlc
	# --no-cache-dir: the built binding records the path of the libddsc it was built against; a wheel cached
	# from another checkout points at that checkout's home, and the plugins next to it are not found
	CYCLONEDDS_HOME=$(abspath $(DEB_HOME)) $(DEB_VENV)/bin/pip install -q --no-cache-dir --force-reinstall \
	  --no-binary cyclonedds cyclonedds==0.10.2
	$(DEB_VENV)/bin/pip install -q -e '.[dev]'
	$(DEB_VENV)/bin/python -c "import cyclonedds.core, netem.dds_security as s; d = s.plugin_dir(); \
	  assert d, f'no DDS Security plugins next to {s.loaded_library()}'; print('secure build:', d)"
	touch $@

test-deb:
	@if ! command -v apt-get >/dev/null; then echo "test-deb: skipped: no apt-get here (the secure build needs Debian's libddsc0debian)"; \
	elif [ "$$(id -u)" != 0 ] && [ ! -f $(DEB_STAMP) ]; then echo "test-deb: skipped: apt-get needs root (run make deb-env as root once)"; \
	else $(MAKE) deb-env && $(DEB_VENV)/bin/python -m pytest -q $(DEB_TESTS); fi

bench: $(STAMP)
	for b in benchmarks/bench_*.py; do $(BIN)/python $$b || exit 1; done

clean:
	rm -rf $(VENV) $(DEB_VENV) results/demo .pytest_cache
