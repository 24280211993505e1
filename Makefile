# coupler: the two commands a fresh machine needs are `make demo` and `make test`.
PYTHON ?= python3
PIP := $(PYTHON) -m pip
DEMO_OUT ?= runs/demo
# `make demo` runs a short coarse window of the gravel flume (0.02 m cells, 0.4 s) and draws it;
# `make demo FULL=1` runs the whole case (0.01 m cells, 2 s).
DEMO_SET := $(if $(FULL),,--set domain.cell_size=0.02 --set time.end=0.4 --set output.interval=0.05)

.PHONY: install setup demo test test-full test-fast bench lint

install:
	$(PIP) install --quiet -e '.[test]'

# OpenFOAM + LIGGGHTS (Debian packages) and the OpenFOAM plugin (cached; rebuilt when its sources change).
setup: install
	$(PYTHON) -m coupler setup

demo: install
	$(PYTHON) -m coupler run cases/gravel_flume.toml --out $(DEMO_OUT) --force $(DEMO_SET)
	$(PYTHON) -m coupler.render $(DEMO_OUT)

# the whole suite less the four heavy validations (marker `heavy`: about 15 more minutes on 2 cores)
test: setup
	$(PYTHON) -m ruff check coupler tests benchmarks
	$(PYTHON) -m pytest tests -m "not heavy"

# everything, the heavy validations included
test-full: setup
	$(PYTHON) -m ruff check coupler tests benchmarks
	$(PYTHON) -m pytest tests

test-fast: install
	$(PYTHON) -m pytest tests/unit -q

bench: install
	for b in benchmarks/*.py; do echo "== $$b"; $(PYTHON) $$b || exit 1; done

lint:
	$(PYTHON) -m ruff check coupler tests benchmarks
