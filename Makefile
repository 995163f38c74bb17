# Quick start: `make demo` and `make test`. Both run `make setup` first, which installs the Debian
# packages (only those missing), configures and builds the C++ core and the Python extension,
# and installs the eurocalib package into .venv (made from Debian's /usr/bin/python3, so that
# Debian's numpy, OpenCV and mrcal are visible). Each step is skipped when it is up to date.

SHELL := /bin/bash
APT_PACKAGES := build-essential cmake ninja-build pkg-config git \
  libapriltag-dev libopencv-dev libopencv-contrib-dev libceres-dev libeigen3-dev libmrcal-dev \
  libyaml-cpp-dev libpng-dev libdeflate-dev libgtest-dev pybind11-dev \
  python3-dev python3-venv python3-numpy python3-opencv python3-mrcal python3-matplotlib \
  python3-yaml python3-jsonschema python3-tqdm python3-scipy python3-pytest python3-pytest-xdist \
  python3-distributed \
  chromium clang-format
SYSTEM_PYTHON := /usr/bin/python3
VENV := .venv
PIP := $(VENV)/bin/python -m pip --disable-pip-version-check
BUILD := build
JOBS ?= $(shell nproc)
SUDO := $(shell [ "$$(id -u)" = 0 ] || echo sudo)

.PHONY: setup deps build build-tests venv test test-cpp test-python lint format demo bench studies clean

setup: deps build venv

deps:
	@missing=$$(dpkg-query -W -f='$${Status} $${Package}\n' $(APT_PACKAGES) 2>/dev/null \
	    | awk '$$3=="installed"{print $$4}' | sort | comm -13 - <(tr ' ' '\n' <<<"$(APT_PACKAGES)" | sed '/^$$/d' | sort)); \
	if [ -n "$$missing" ]; then \
	  echo "installing Debian packages: $$missing"; \
	  $(SUDO) apt-get update -q && DEBIAN_FRONTEND=noninteractive $(SUDO) apt-get install -y -q $$missing; \
	fi

$(BUILD)/build.ninja:
	cmake -S . -B $(BUILD) -G Ninja -DCMAKE_BUILD_TYPE=Release -DPython3_EXECUTABLE=$(SYSTEM_PYTHON) -DEUROCALIB_UNITY_BUILD=ON

# The libraries and the Python extension: all the CLI and the demo need.
build: deps $(BUILD)/build.ninja
	cmake --build $(BUILD) -j $(JOBS)

# The gtest binaries, for `make test` only.
# One ninja run for both, so that the tests' compiles fill the cores while the last library
# object and the Python module link.
build-tests: deps $(BUILD)/build.ninja
	cmake --build $(BUILD) -j $(JOBS) --target all eurocalib_tests

$(VENV)/bin/python:
	$(SYSTEM_PYTHON) -m venv --system-site-packages $(VENV)

$(VENV)/.installed: python/pyproject.toml | $(VENV)/bin/python
	$(PIP) install -q --no-build-isolation --no-deps -e python
	touch $@

# Pinned PyPI packages (python/requirements*.txt); numpy and friends stay Debian's.
$(VENV)/.requirements: python/requirements.txt python/requirements-nodeps.txt | $(VENV)/bin/python
	$(PIP) install -q -r python/requirements.txt
	$(PIP) install -q --no-deps -r python/requirements-nodeps.txt
	touch $@

venv: $(VENV)/.installed $(VENV)/.requirements

test-cpp: setup build-tests
	ctest --test-dir $(BUILD) --output-on-failure -j $(JOBS)

# One pytest worker per core (pytest-xdist); --dist loadfile keeps a file's tests on one worker,
# so its module fixtures (the real-data solves) are computed once.
test-python: setup
	$(VENV)/bin/python -m pytest -q -n $(JOBS) --dist loadfile --durations=15 tests

# The formatters' own configurations decide the style: .clang-format formats the C++, ruff.toml's
# lint rules (pyflakes, pycodestyle, import order, bugbear, pyupgrade) hold the Python.
CXX_SOURCES = $(shell git ls-files 'calib/*.cc' 'calib/*.h' 'python/bindings/*.cc' 'python/bindings/*.h')
PY_TREES := python tests bench

lint: venv
	clang-format --dry-run --Werror $(CXX_SOURCES)
	$(VENV)/bin/ruff check $(PY_TREES)

format: venv
	clang-format -i $(CXX_SOURCES)
	$(VENV)/bin/ruff check --fix $(PY_TREES)

# The venv (pip mostly waits on downloads) and the lint are made while the C++ compiles, the
# tests after both. The gtests (one at a time) run beside pytest: pytest's two workers leave a
# core idle a fifth of their time (subprocess start-up, files, the browser) and the gtests fill it;
# their output is printed once they end, after pytest's.
test:
	$(MAKE) deps
	$(MAKE) -j2 lint build-tests
	@ctest --test-dir $(BUILD) --output-on-failure > $(BUILD)/ctest.log 2>&1 & ctest_pid=$$!; \
	$(MAKE) test-python; py=$$?; wait $$ctest_pid; cpp=$$?; cat $(BUILD)/ctest.log; \
	echo "ctest exit $$cpp, pytest exit $$py"; [ $$cpp = 0 ] && [ $$py = 0 ]

demo: setup
	$(VENV)/bin/python tests/demo.py

# Timing benchmarks (bench/bench_*.py): ratios against a baseline measured in the same run.
# Every benchmark runs; the target fails at the end if any missed its target.
bench: setup
	@failed=""; for b in bench/bench_*.py; do echo "== $$b"; $(VENV)/bin/python $$b || failed="$$failed $$b"; done; \
	if [ -n "$$failed" ]; then echo "targets missed:$$failed"; exit 1; fi

# Accuracy and honesty studies over many seeds (bench/accuracy_*.py, bench/study_*.py): minutes each.
studies: setup
	@for b in bench/accuracy_*.py bench/study_*.py; do echo "== $$b"; $(VENV)/bin/python $$b || exit 1; done

clean:
	rm -rf $(BUILD) $(VENV)
