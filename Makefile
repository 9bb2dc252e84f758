# The two set-up commands: `make run` and `make test`. Both build on `make install`.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
PACKAGES := -e sdk/python[worker,ros,docker] -e registry[s3] -e gateway -e services/pointcloud_filter \
            -e services/grasp_outcomes -e datasets[models,sim,browser] \
            -e services/cloth -e services/cloth_disambiguation -e services/cloth_reconfigure \
            -e services/recognition[scenes,bench] -e services/scanner_control
STAMP := $(VENV)/.installed

.PHONY: install run test test-all lint bench fuzz clean base-image

install: $(STAMP)

$(STAMP): $(wildcard */pyproject.toml sdk/python/pyproject.toml services/*/pyproject.toml) \
          requirements-dev.txt
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q $(PACKAGES) -r requirements-dev.txt
	touch $(STAMP)

# Start the embedded platform in the background (if it is not running), make one demo
# call and print its result. Stop it with `.venv/bin/brass down`.
run: install
	$(PY) examples/quickstart.py

test: install
	$(PY) -m pytest

# The Docker base images (brass/debian, brass/base, brass/base-sci) from Debian packages and
# a host wheel cache; unchanged images are kept (docker/build_base.py).
base-image: install
	$(PY) docker/build_base.py

lint: install
	$(VENV)/bin/ruff check .
	$(VENV)/bin/mypy

bench: install
	$(PY) bench/gateway.py

# The long fuzz run: thousands of schemathesis requests against the gateway's OpenAPI schema.
fuzz: install
	BRASS_FUZZ_EXAMPLES=200 $(PY) -m pytest tests/test_fuzz_api.py tests/test_malformed.py -q

clean:
	rm -rf $(VENV) build dist *.egg-info */*.egg-info
