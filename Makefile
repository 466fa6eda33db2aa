# eyehand: `make demo` and `make test` set up .venv on a fresh machine, then run.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
DEBIAN_PACKAGES := libegl1 libegl-mesa0 libgl1 libgl1-mesa-dri graphviz xvfb xauth chromium
OUT ?= out/demo

.PHONY: demo test bench lint system-deps clean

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
	$(VENV)/bin/eyehand snapshot pick-place-truth --out $(OUT)
	$(VENV)/bin/eyehand describe pick-place-truth --out $(OUT)
	$(VENV)/bin/eyehand run pick-place-truth --out $(OUT)
	@echo "demo outputs are in $(OUT)/: left.png, right.png, cell.png, truth.json (what the cameras see at t = 0),"
	@echo "  diagram.json, diagram.png (the Diagram), report.json, plots.png, replay.html (the pick and place)"

test: system-deps $(STAMP)
	$(VENV)/bin/ruff check .
	MPLBACKEND=Agg $(PY) -m pytest -q

bench: system-deps $(STAMP)
	$(VENV)/bin/eyehand bench render

lint: $(STAMP)
	$(VENV)/bin/ruff check .

clean:
	rm -rf $(VENV) out .pytest_cache
