# damwatch: two commands on a fresh machine.
#   make demo        the main job on the digital twin
#   make test        lint, type-check and the whole test suite (what CI runs)
#   make test-fast   the inner loop: no SfM, no Prefect server (under 3 minutes)
# Each creates .venv and installs what it needs (system packages too, when root):
# libusb-1.0-0 for open3d, libimage-exiftool-perl to check the images' metadata,
# chromium to open the report page in a test (tests/test_report_browser.py).

PYTHON ?= $(shell command -v python3.11 || command -v python3)
VENV   ?= .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.damwatch-installed

.PHONY: demo test test-fast lint typecheck pytest bench clean system-packages

$(STAMP): pyproject.toml
	@$(PYTHON) -c 'import sys; assert sys.version_info[:2] == (3, 11), "damwatch needs Python 3.11, found " + sys.version' \
		|| { echo "damwatch: install Python 3.11 (python3.11) first"; exit 1; }
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[dev]'
	@$(MAKE) --no-print-directory system-packages
	$(BIN)/python -c 'import open3d, pycolmap, torch, prefect, pyproj'
	touch $(STAMP)

# Debian packages damwatch needs besides Python's (installed when root, else named);
# also checked before the tests, so that a .venv made before one was added gets it.
system-packages:
	@missing=""; \
	$(BIN)/python -c 'import open3d' 2>/dev/null || missing="$$missing libusb-1.0-0"; \
	command -v exiftool >/dev/null || missing="$$missing libimage-exiftool-perl"; \
	command -v chromium >/dev/null || missing="$$missing chromium"; \
	if [ -n "$$missing" ]; then \
		if [ "$$(id -u)" = 0 ]; then \
			echo "installing system packages:$$missing"; \
			apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq $$missing >/dev/null; \
		else \
			echo "damwatch needs system packages: sudo apt-get install -y$$missing"; exit 1; \
		fi; \
	fi

DEMO_OUT ?= demo-out

demo: $(STAMP)
	$(BIN)/damwatch demo --out $(DEMO_OUT)

lint: $(STAMP)
	$(BIN)/ruff check damwatch tasks flows cli tests benchmarks
	$(BIN)/ruff format --check damwatch tasks flows cli tests benchmarks

typecheck: $(STAMP)
	$(BIN)/mypy

pytest: $(STAMP)
	@$(MAKE) --no-print-directory system-packages
	$(BIN)/pytest -n 2 --dist loadgroup --durations=15

test-fast: $(STAMP)
	$(BIN)/pytest -n 2 --dist loadgroup -m "not sfm and not flow" --durations=10

test: lint typecheck pytest

bench: $(STAMP)
	$(BIN)/python benchmarks/transform_accuracy.py --out benchmarks/results/transform_accuracy.json

clean:
	rm -rf $(VENV) $(DEMO_OUT) .pytest_cache .mypy_cache .ruff_cache
