VENV ?= .venv
PY := $(VENV)/bin/python
PYTHON ?= python3

.PHONY: demo test bench clean

$(VENV)/.installed: pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q -e '.[dev]'
	touch $@

demo: $(VENV)/.installed
	$(VENV)/bin/cellpuncture puncture --embryos 20 --out out/demo/puncture
	$(VENV)/bin/cellpuncture track --controller ff-pismc --reference sine --out out/demo
	$(VENV)/bin/cellpuncture reproduce table-4.1
	$(VENV)/bin/cellpuncture track --controller fontsm-tde --reference triangle-slow --conditions hil

test: $(VENV)/.installed
	$(PY) -m pytest -q

bench: $(VENV)/.installed
	$(PY) benchmarks/engine.py
	$(PY) benchmarks/controllers.py
	$(PY) benchmarks/biopsy.py

clean:
	rm -rf $(VENV) out build src/*.egg-info
