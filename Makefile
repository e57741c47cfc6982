# gazelab: `make run` and `make test` do all the set-up on a fresh machine.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: setup run test test-slow bench clean

setup: $(STAMP)

# Every package at the version deploy/requirements.lock pins (the container image installs the same
# lock), without resolving again: sapien's own requirement would pull in opencv-python, which
# shadows opencv-python-headless in the same cv2/ folder. tests/deploy/test_docker.py checks the lock
# covers pyproject's requirements; `deploy/build.sh --relock` rewrites it from this venv.
$(STAMP): pyproject.toml deploy/requirements.lock
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q --no-deps -r deploy/requirements.lock
	$(BIN)/python -m pip install -q --no-deps -e .
	touch $(STAMP)

run: setup
	$(BIN)/gazelab sweep quick --resume
	$(BIN)/gazelab report --sweep quick --out report/
	@echo "report: $(CURDIR)/report/report.html (and report/report.md)"

# The suite runs on every core (pytest-xdist); TEST_WORKERS=0 runs it in one process. The slow
# tests run in one process by default: several kill and restart a router on a port they chose
# free, which a test running beside them could take in the gap (TEST_SLOW_WORKERS=auto to try).
TEST_WORKERS ?= auto
TEST_SLOW_WORKERS ?= 0

test: setup
	$(BIN)/python -m pytest -q -n $(TEST_WORKERS)

test-slow: setup
	$(BIN)/python -m pytest -q -m slow -n $(TEST_SLOW_WORKERS)

bench: setup
	$(BIN)/python benchmarks/trial.py
	$(BIN)/python benchmarks/sweep.py

clean:
	rm -rf $(VENV) *.egg-info
