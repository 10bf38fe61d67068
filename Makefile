# raess — top-level targets. `make run` and `make test` bootstrap what they need.
SHELL := /bin/bash
VENV  := .venv
PY    := $(VENV)/bin/python
export PATH := $(CURDIR)/$(VENV)/bin:$(PATH)
# fuzzing time per target (s); CI uses the full 60 s
FUZZ_SECONDS ?= 60

.PHONY: all bootstrap run test test-python test-firmware lint vectors vectors-check fuzz \
        hil hil-vcan soak bench lock clean firmware-native firmware-avr

all: test

bootstrap:
	@tools/bootstrap.sh

## the main job: the simulated operating room with the operator console
run: bootstrap firmware-native
	$(PY) -m raess run-or

## everything CI checks
test: bootstrap lint vectors-check test-firmware test-python soak fuzz hil-vcan
	@echo "make test: all suites passed"

lint: bootstrap
	$(VENV)/bin/ruff check host sim hil_tests protocol tools firmware/tools conftest.py
	$(VENV)/bin/ruff format --check host sim hil_tests protocol tools firmware/tools conftest.py

vectors: bootstrap
	$(PY) protocol/tools/gen_vectors.py

vectors-check: bootstrap
	$(PY) protocol/tools/gen_vectors.py --check

firmware-native: bootstrap
	$(MAKE) -C firmware native PY=$(CURDIR)/$(PY)

firmware-avr: bootstrap
	$(MAKE) -C firmware avr PY=$(CURDIR)/$(PY)

test-firmware: bootstrap
	$(MAKE) -C firmware test avr PY=$(CURDIR)/$(PY)

test-python: bootstrap firmware-native
	$(PY) -m pytest host/tests sim/tests protocol/tests $(wildcard firmware/tests/py) hil_tests -m "not vcan"

fuzz: bootstrap
	$(MAKE) -C firmware fuzz FUZZ_SECONDS=$(FUZZ_SECONDS) PY=$(CURDIR)/$(PY)

## the whole simulated OR round after round for SOAK_MINUTES; fails on any unplanned stop (docs/control-loop.md)
SOAK_MINUTES ?= 2
soak: bootstrap firmware-native
	$(PY) -m raess soak --minutes $(SOAK_MINUTES) --out build/soak

## end-to-end runs of the firmware binary against the simulators and the host
hil: bootstrap firmware-native
	@mkdir -p build
	RAESS_HIL_REPORT=reports/hil $(PY) -m pytest hil_tests -m "not vcan" --basetemp=build/hil-sessions \
		-o tmp_path_retention_policy=failed \
		|| { echo "make hil: failing tests keep their sessions in build/hil-sessions"; exit 1; }
	@echo "make hil: fault catalogue in reports/hil/fault_catalogue.md"

## the loopback suite on real SocketCAN (vcan0): directly with AF_CAN, else inside one VM boot
hil-vcan: bootstrap firmware-native
	tools/vm/with-vcan.sh $(PY) -m pytest hil_tests -m vcan -p no:cacheprovider

bench: bootstrap firmware-native
	$(PY) -m raess bench

lock:
	rm -rf /tmp/raess-lock && python3 -m venv /tmp/raess-lock && /tmp/raess-lock/bin/pip install -q -r requirements.in \
	  && { echo '# Pinned lock of requirements.in (make lock regenerates it).'; /tmp/raess-lock/bin/pip freeze; } > requirements.txt

clean:
	$(MAKE) -C firmware clean
	rm -rf .pytest_cache .hypothesis
