# eyehand: `make demo` and `make test` set up .venv on a fresh machine, then run.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
DEBIAN_PACKAGES := libegl1 libegl-mesa0 libgl1 libgl1-mesa-dri graphviz xvfb xauth chromium
OUT ?= out/demo
DEMO ?= assembly-ibvs-eye-to-hand

.PHONY: demo test test-fast bench lint system-deps clean

system-deps:
	@missing=""; for p in $(DEBIAN_PACKAGES); do dpkg -s $$p >/dev/null 2>&1 || missing="$$missing $$p"; done; \
	if [ -n "$$missing" ]; then \
	  if [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null; then \
	    echo "installing Debian packages:$$missing"; \
	    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq $$missing >/dev/null; \
	  else \
	    echo "eyehand needs these Debian packages (headless rendering, diagram pictures):$$missing"; \
	    echo "install them with: sudo apt-get install$$missing"; exit 1; \
	  fi; \
	fi

$(STAMP): pyproject.toml
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e '.[dev]'
	@touch $(STAMP)

demo: system-deps $(STAMP)
	$(VENV)/bin/eyehand snapshot $(DEMO) --out $(OUT)
	$(VENV)/bin/eyehand describe $(DEMO) --out $(OUT)
	$(VENV)/bin/eyehand run $(DEMO) --out $(OUT)
	@echo "demo: $(DEMO), the shell picked and seated by the binocular IBVS on rendered stereo images. In $(OUT)/:"
	@echo "  left.png, right.png  what the two cameras see at t = 0 (cell.png: the cell; truth.json: K, X_WC, corners)"
	@echo "  replay.html          the run, to open in a browser (Meshcat recording)"
	@echo "  plots.png            shell height, suction pull and tool position over time, with the phases"
	@echo "  report.json          placement error, slip, servo error, phase log; diagram.png: the Diagram"

test: system-deps $(STAMP)
	$(VENV)/bin/ruff check .
	MPLBACKEND=Agg $(PY) -m pytest -q

# The unit, port-contract, scenario and command-line tests: everything but the whole-task simulations.
test-fast: system-deps $(STAMP)
	$(VENV)/bin/ruff check .
	MPLBACKEND=Agg $(PY) -m pytest -q -m "not simulation"

bench: system-deps $(STAMP)
	$(VENV)/bin/eyehand bench render

lint: $(STAMP)
	$(VENV)/bin/ruff check .

clean:
	rm -rf $(VENV) out .pytest_cache
