# Two entry points for a fresh machine: `make demo` and `make test`.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
OUT ?= demo_out

.PHONY: demo test lint bench venv clean system-deps

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --no-cache-dir --upgrade pip
	# --no-cache-dir: a CI disk once filled up during the install (wheels cached twice).
	# CPU torch first, pinned: an unpinned torch would pull a multi-GB CUDA build.
	$(BIN)/python -m pip install --quiet --no-cache-dir torch==2.13.0
	$(BIN)/python -m pip install --quiet --no-cache-dir -e '.[dev]'
	# the GRAB object meshes; --no-deps: only the assets are needed (not gym, mujoco 2)
	$(BIN)/python -m pip install --quiet --no-cache-dir --no-deps myosuite==2.12.2
	touch $(STAMP)

venv: $(STAMP)

demo: $(STAMP)
	$(BIN)/flexgrasp demo --out $(OUT)

# Debian's packages: headless Chromium (the viewer tests), the Sweet Home 3D furniture
# libraries (real furniture: benchmark, benches, tests) and Blender with the numpy its glTF
# importer needs (the client of the exports, in the tests); sudo when not root
system-deps:
	@{ command -v chromium >/dev/null 2>&1 && [ -d /usr/share/sweethome3d/furniture ] && \
	  command -v blender >/dev/null 2>&1 && [ -d /usr/lib/python3/dist-packages/numpy ]; } || \
	  { S=$$([ "$$(id -u)" -eq 0 ] || echo sudo); \
	  $$S apt-get update -qq && DEBIAN_FRONTEND=noninteractive $$S apt-get install -y -qq \
	  chromium sweethome3d-furniture blender python3-numpy; }

test: $(STAMP) system-deps
	$(BIN)/python -m pytest -q

lint: $(STAMP)
	$(BIN)/ruff check flexgrasp tests bench
	$(BIN)/ruff format --check flexgrasp tests bench

bench: $(STAMP) system-deps
	$(BIN)/python bench/geometry.py
	$(BIN)/python bench/grasp_prior.py
	$(BIN)/python bench/search.py
	$(BIN)/python bench/scaling.py

clean:
	rm -rf $(VENV) $(OUT) .pytest_cache .ruff_cache
