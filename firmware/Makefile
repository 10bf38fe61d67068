# raess firmware: native (Linux process), avr (ATmega328P), C unit tests, fuzzing.
# All output under build/; generated code (cantools C, raess_config.h, test vectors) in build/gen/.
SHELL := /bin/bash
PY ?= ../.venv/bin/python
FUZZ_SECONDS ?= 60
VECTORS ?= ../protocol/vectors
DBC := ../protocol/raess.dbc
TOML := ../config/raess.toml

B := build
GEN := $(B)/gen
LB := $(B)/lib
CORE_SRC := $(addprefix src/,kalman.c debounce.c force.c safety.c e2e.c slcan.c secoc.c)
CORE_LIB := $(LB)/libraess_core.so
# this checkout's host package, whatever the venv's editable install points at
PYENV := PYTHONPATH=$(abspath ../host)$${PYTHONPATH:+:$$PYTHONPATH}

WARN := -std=c11 -Wall -Wextra -Werror -pedantic -Wshadow -Wstrict-prototypes -Wdouble-promotion
INC := -Isrc -Ihal -Ihal/native -I$(GEN)
APP_SRC := $(wildcard src/*.c)
NATIVE_SRC := $(wildcard hal/native/*.c)
AVR_SRC := $(wildcard hal/avr/*.c)
TEST_SRC := $(wildcard tests/*.c)

CC ?= cc
NATIVE_CFLAGS := $(WARN) -O2 -g $(INC) -MMD -MP
# the application must not use floating point (the AVR cannot afford it): on x86 this makes any
# float operation in src/ a compile error. cantools' own encode/decode helpers are compiled apart.
NOFLOAT := -mgeneral-regs-only
SAN := -fsanitize=address,undefined -fno-sanitize-recover=all -fno-omit-frame-pointer

AVR_CC := avr-gcc
AVR_MCU := atmega328p
# -flto -mcall-prologues and no inlining of small functions: ~3.5 KB less flash (the budget is 16 KB of the 32 KB, leaving the rest to a
# bootloader and later features); -mstrict-X -fno-gcse -fno-tree-pre: another ~650 B (measured when the
# SipHash MAC went in). The timing markers (hal_mark) do not depend on symbols.
AVR_OPT := -Os -flto -mcall-prologues -fno-inline-small-functions -mrelax -fno-move-loop-invariants -fno-tree-scev-cprop \
           -mstrict-X -fno-gcse -fno-tree-pre
AVR_CFLAGS := $(WARN) -mmcu=$(AVR_MCU) -DF_CPU=16000000UL $(AVR_OPT) -ffunction-sections -fdata-sections \
              -Isrc -Ihal -Ihal/avr -I$(GEN)/avr -I$(GEN) -MMD -MP
AVR_LDFLAGS := -mmcu=$(AVR_MCU) $(AVR_OPT) -Wl,--gc-sections
# budgets (issue "Firmware: adaptive Kalman ..."): flash <= 16 KB, static RAM <= 1 KB
AVR_FLASH_MAX := 16384
AVR_RAM_MAX := 1024

FUZZ_CC := clang
FUZZ_CFLAGS := $(WARN) -O1 -g -fsanitize=fuzzer,address,undefined -fno-sanitize-recover=all $(INC) \
               -Itests

.PHONY: all native avr avr-board test fuzz gen clean core-lib FORCE
all: native

# ---- generated code -------------------------------------------------------------------------
GEN_C := $(GEN)/raess.c $(GEN)/raess.h
GEN_AVR_C := $(GEN)/avr/raess.c $(GEN)/avr/raess.h
CONFIG_H := $(GEN)/raess_config.h
KEY_H := $(GEN)/raess_key.h
GEN_H := $(CONFIG_H) $(KEY_H)
# the device key (secoc.h): a per-device file given at build time. Without KEY_FILE the build makes a
# development key for this tree (keys/dev.key, git-ignored); PRODUCTION=1 demands a provisioned one.
KEY_FILE ?= keys/dev.key
PRODUCTION ?=
VECTORS_C := $(GEN)/raess_vectors.c

gen: $(GEN_C) $(GEN_AVR_C) $(GEN_H)

$(GEN)/raess.h: $(GEN)/raess.c
$(GEN)/raess.c: $(DBC)
	@mkdir -p $(GEN)
	$(PY) -m cantools generate_c_source --use-round --database-name raess -o $(GEN) $(DBC)

$(GEN)/avr/raess.h: $(GEN)/avr/raess.c
$(GEN)/avr/raess.c: $(DBC)
	@mkdir -p $(GEN)/avr
	$(PY) -m cantools generate_c_source --use-round --no-floating-point-numbers \
	  --database-name raess -o $(GEN)/avr $(DBC)

$(CONFIG_H): $(TOML) $(DBC) tools/gen_config_header.py $(wildcard ../host/raess/config.py ../config/*.json)
	$(PYENV) $(PY) tools/gen_config_header.py --config $(TOML) --dbc $(DBC) -o $@

# always asked, rewritten only on change: a new KEY_FILE rebuilds what includes the key
$(KEY_H): FORCE
	@$(PYENV) $(PY) tools/gen_key_header.py --key-file $(KEY_FILE) -o $@ $(if $(PRODUCTION),--production)
FORCE:

$(VECTORS_C): tools/gen_vectors_c.py $(DBC) $(wildcard $(VECTORS)/*.json)
	@test -d $(VECTORS) || { echo "firmware: no test vectors in $(VECTORS) (protocol/tools/gen_vectors.py writes them)"; exit 1; }
	$(PYENV) $(PY) tools/gen_vectors_c.py --vectors $(VECTORS) --dbc $(DBC) -o $@

# ---- native ---------------------------------------------------------------------------------
NB := $(B)/native
NATIVE_OBJ := $(patsubst %.c,$(NB)/%.o,$(APP_SRC) $(NATIVE_SRC)) $(NB)/gen/raess.o

native: $(NB)/raess-fw
$(NB)/raess-fw: $(NATIVE_OBJ)
	$(CC) -o $@ $^ -lm
$(NB)/src/%.o: src/%.c $(GEN_C) $(GEN_H)
	@mkdir -p $(@D)
	$(CC) $(NATIVE_CFLAGS) $(NOFLOAT) -c -o $@ $<
$(NB)/hal/%.o: hal/%.c $(GEN_C) $(GEN_H)
	@mkdir -p $(@D)
	$(CC) $(NATIVE_CFLAGS) -c -o $@ $<
$(NB)/gen/raess.o: $(GEN)/raess.c
	@mkdir -p $(@D)
	$(CC) $(NATIVE_CFLAGS) -c -o $@ $<

# ---- avr ------------------------------------------------------------------------------------
AB := $(B)/avr
AVR_OBJ := $(patsubst %.c,$(AB)/%.o,$(APP_SRC) $(AVR_SRC)) $(AB)/gen/raess.o

avr: $(AB)/raess-fw.hex avr-board
	@avr-size -C --mcu=$(AVR_MCU) $(AB)/raess-fw.elf | grep -E 'Program|Data'
	@set -- $$(avr-size $(AB)/raess-fw.elf | tail -1); \
	  flash=$$(($$1 + $$2)); ram=$$(($$2 + $$3)); \
	  if [ $$flash -gt $(AVR_FLASH_MAX) ] || [ $$ram -gt $(AVR_RAM_MAX) ]; then \
	    echo "firmware: over budget: flash $$flash > $(AVR_FLASH_MAX) or static RAM $$ram > $(AVR_RAM_MAX)"; exit 1; fi
# the simavr board runner (an emulated UNO for this image): sim/avr_board/build/raess-avr-board
AVR_BOARD_DIR := ../sim/avr_board
avr-board:
	$(MAKE) -C $(AVR_BOARD_DIR)
$(AB)/raess-fw.hex: $(AB)/raess-fw.elf
	avr-objcopy -O ihex -R .eeprom $< $@
$(AB)/raess-fw.elf: $(AVR_OBJ)
	$(AVR_CC) $(AVR_LDFLAGS) -o $@ $^
	@if avr-nm $@ | grep -qE ' (__addsf3|__mulsf3|__divsf3|__fixsfsi|__floatsisf)$$'; then \
	  echo "firmware: floating point found in the AVR image"; exit 1; fi
$(AB)/src/%.o $(AB)/hal/%.o: $(GEN_AVR_C) $(GEN_H)
$(AB)/%.o: %.c $(GEN_AVR_C) $(GEN_H) Makefile
	@mkdir -p $(@D)
	$(AVR_CC) $(AVR_CFLAGS) -c -o $@ $<
$(AB)/gen/raess.o: $(GEN)/avr/raess.c
	@mkdir -p $(@D)
	$(AVR_CC) $(AVR_CFLAGS) -c -o $@ $<

# ---- unit tests (ASan + UBSan) --------------------------------------------------------------
TB := $(B)/test
TEST_OBJ := $(patsubst %.c,$(TB)/%.o,$(APP_SRC) $(TEST_SRC)) $(TB)/gen/raess.o $(TB)/gen/raess_vectors.o

test: $(TB)/raess-tests $(CORE_LIB)
	$(PYENV) $(PY) tools/check_config_header.py --config $(TOML) --header $(CONFIG_H)
	$(TB)/raess-tests
$(TB)/raess-tests: $(TEST_OBJ)
	$(CC) $(SAN) -o $@ $^ -lm
$(TB)/%.o: %.c $(GEN_C) $(GEN_H)
	@mkdir -p $(@D)
	$(CC) $(NATIVE_CFLAGS) $(SAN) -O1 -Itests -c -o $@ $<
$(TB)/gen/%.o: $(GEN)/%.c $(GEN_C) $(GEN_H)
	@mkdir -p $(@D)
	$(CC) $(NATIVE_CFLAGS) $(SAN) -O1 -Itests -c -o $@ $<

# ---- the pure cores as a shared library, for the Python tests (firmware/tests/py, ctypes) ------------
core-lib: $(CORE_LIB)
$(CORE_LIB): $(patsubst %.c,$(LB)/%.o,$(CORE_SRC)) $(LB)/tests/lib/core_api.o
	$(CC) -shared -o $@ $^
$(LB)/src/%.o: src/%.c $(GEN_C) $(GEN_H)
	@mkdir -p $(@D)
	$(CC) $(NATIVE_CFLAGS) $(NOFLOAT) -fPIC -c -o $@ $<
$(LB)/tests/lib/%.o: tests/lib/%.c $(GEN_C) $(GEN_H)
	@mkdir -p $(@D)
	$(CC) $(NATIVE_CFLAGS) -fPIC -c -o $@ $<

# ---- fuzzing --------------------------------------------------------------------------------
FB := $(B)/fuzz
FUZZ_TARGETS := $(patsubst fuzz/fuzz_%.c,%,$(wildcard fuzz/fuzz_*.c))
FUZZ_LIB := $(APP_SRC) tests/hal_fake.c $(GEN)/raess.c

fuzz: $(addprefix $(FB)/fuzz_,$(FUZZ_TARGETS)) $(FB)/accept_rate
	@set -e; for t in $(FUZZ_TARGETS); do \
	  rm -rf $(FB)/corpus/$$t; mkdir -p $(FB)/corpus/$$t $(FB)/artifacts/$$t; \
	  cp fuzz/corpus/$$t/* $(FB)/corpus/$$t/ 2>/dev/null || true; \
	  echo "== fuzz $$t for $(FUZZ_SECONDS) s"; \
	  $(FB)/fuzz_$$t -max_total_time=$(FUZZ_SECONDS) -print_final_stats=1 \
	    -artifact_prefix=$(FB)/artifacts/$$t/ $(FB)/corpus/$$t > $(FB)/$$t.log 2>&1 \
	    || { tail -40 $(FB)/$$t.log; echo "fuzz $$t: FAILED (crash input in $(FB)/artifacts/$$t/)"; exit 1; }; \
	  grep -E '^(Done|stat::number_of_executed_units|stat::new_units_added)' $(FB)/$$t.log || true; \
	  $(FB)/accept_rate; \
	done
$(FB)/fuzz_%: fuzz/fuzz_%.c $(FUZZ_LIB) $(GEN_C) $(GEN_H)
	@mkdir -p $(@D)
	$(FUZZ_CC) $(FUZZ_CFLAGS) -o $@ $< $(FUZZ_LIB) -lm
$(FB)/accept_rate: fuzz/accept_rate.c $(FUZZ_LIB) $(GEN_C) $(GEN_H)
	@mkdir -p $(@D)
	$(FUZZ_CC) $(WARN) -O2 $(INC) -Itests -o $@ $< $(FUZZ_LIB) -lm

clean:
	rm -rf $(B)

-include $(shell find $(B) -name '*.d' 2>/dev/null)
