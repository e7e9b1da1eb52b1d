# The two commands a newcomer runs: `make demo` and `make test`. Both set everything up.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.svkit-installed

.PHONY: demo test lint install web-deps vendor-three wheel-check clean

$(STAMP): pyproject.toml scripts/ensure-gl.sh
	bash scripts/ensure-gl.sh
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q -e '.[test]'
	# Bytecode for the editable sources, as pip writes it for an installed wheel: a process started where
	# PYTHONDONTWRITEBYTECODE is set (CI, this machine) would compile them again each time (0.2 s a command).
	$(BIN)/python -m compileall -q src cli
	touch $(STAMP)

install: $(STAMP)

demo: $(STAMP)
	$(BIN)/svkit demo

# Node, the pinned npm packages (three, gltf-validator) and Chromium, for the browser and glTF tests.
web-deps:
	bash scripts/ensure-web.sh

# Refresh the viewer's copy of three.js from the pinned npm package (tests/test_web.py checks they agree).
vendor-three: web-deps
	for f in LICENSE build/three.module.js build/three.core.js examples/jsm/controls/OrbitControls.js \
	         examples/jsm/loaders/GLTFLoader.js examples/jsm/utils/BufferGeometryUtils.js \
	         examples/jsm/utils/SkeletonUtils.js; do \
	    mkdir -p src/svrender/web/vendor/three/$$(dirname $$f); \
	    cp web/node_modules/three/$$f src/svrender/web/vendor/three/$$f; done

test: $(STAMP) web-deps
	$(BIN)/python -m pytest -q

# Build the wheel, install it into a fresh venv and run the README's commands with it (CI does).
wheel-check: $(STAMP)
	bash scripts/wheel-smoke.sh

lint: $(STAMP)
	$(BIN)/ruff check src cli tests bench

clean:
	rm -rf $(VENV) out
