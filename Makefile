# safeyaw: one entry point for setting up, testing, the demo and the benchmarks.
# `make test` and `make demo` create .venv on a fresh machine.

PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed-stamp

CORE_INC := firmware/core/include
CORE_SRC := $(wildcard firmware/core/src/*.c)
CORE_HDR := $(wildcard firmware/core/include/safeyaw/*.h firmware/core/src/*.h)

# Host build of the core: strict warnings, no fast-math, no FMA contraction so
# host results are reproducible against the reference.
HOST_CC     ?= gcc
CORE_CFLAGS := -std=c99 -O2 -Wall -Wextra -Werror -Wdouble-promotion -Wfloat-conversion \
               -Wshadow -Wstrict-prototypes -fno-fast-math -ffp-contract=off -I$(CORE_INC)
CTEST_DIR   := tests/c/build
CTEST_SRC   := $(wildcard tests/c/test_*.c)
CTEST_BIN   := $(patsubst tests/c/%.c,$(CTEST_DIR)/%,$(CTEST_SRC))

.PHONY: all venv inplace test toolchains pytest ctest m4 lint format demo bench fuzz clean

all: test

$(PY):
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip

$(STAMP): $(PY) pyproject.toml setup.py bindings/build_core.py $(CORE_SRC) $(CORE_HDR) \
          $(shell find python -name '*.py' -o -name '*.toml')
	$(PY) -m pip install -q ".[test]"
	@touch $@

venv: $(STAMP)

# Development: build safeyaw._core next to the sources (use with PYTHONPATH=python).
DEV_PY ?= $(PY)
inplace:
	$(DEV_PY) bindings/build_core.py --inplace

# Everything CI checks: the toolchains (installed with apt as root, else a one-line
# hint), linters, C unit tests, the Cortex-M4 cross build, pytest.
test: toolchains
	$(MAKE) lint ctest m4 pytest

toolchains:
	@bash .ci/toolchains

pytest: $(STAMP)
	$(PY) -m pytest

$(CTEST_DIR)/%: tests/c/%.c $(CORE_SRC) $(CORE_HDR) tests/c/check.h
	@mkdir -p $(CTEST_DIR)
	$(HOST_CC) $(CORE_CFLAGS) -Wno-double-promotion -Wno-float-conversion -Itests/c -Ifirmware/core/src \
	    -o $@ $< $(CORE_SRC) -lm

# White-box tests include the source they test instead of linking it.
$(CTEST_DIR)/test_perception_internal: tests/c/test_perception_internal.c $(CORE_SRC) $(CORE_HDR) \
                                       tests/c/check.h
	@mkdir -p $(CTEST_DIR)
	$(HOST_CC) $(CORE_CFLAGS) -Wno-double-promotion -Wno-float-conversion -Itests/c -Ifirmware/core/src \
	    -o $@ $< $(filter-out %/perception.c,$(CORE_SRC)) -lm

ctest: $(CTEST_BIN)
	@set -e; for t in $(CTEST_BIN); do echo "== $$t"; $$t; done

m4:
	$(MAKE) -C firmware/m4

lint: $(STAMP)
	$(VENV)/bin/ruff check python tests bindings hil
	$(VENV)/bin/ruff format --check python tests bindings hil
	$(VENV)/bin/clang-format --dry-run -Werror $$(git ls-files '*.c' '*.h')
	$(VENV)/bin/mypy

format: $(STAMP)
	$(VENV)/bin/ruff format python tests bindings hil
	$(VENV)/bin/ruff check --fix python tests bindings hil
	$(VENV)/bin/clang-format -i $$(git ls-files '*.c' '*.h')

demo: $(STAMP)
	$(VENV)/bin/safeyaw demo --out figures --flights 5

bench: $(STAMP) m4
	$(VENV)/bin/safeyaw bench

clean:
	rm -rf $(CTEST_DIR) build *.egg-info python/*.egg-info
	$(MAKE) -C firmware/m4 clean

# libFuzzer targets fuzz/fuzz_*.c with ASan and UBSan (clang from apt), built against
# every core source into fuzz/build/, then each run for FUZZ_SECONDS. The corpus grows in
# fuzz/build/corpus_<name> (seeded from fuzz/corpus_<name> if that exists); crash files
# land in fuzz/build/. Every target runs; any finding makes the target fail at the end.
FUZZ_CC      ?= clang
FUZZ_SECONDS ?= 60
FUZZ_CFLAGS  := -g -O1 -fsanitize=fuzzer,address,undefined -fno-sanitize-recover=undefined \
                -I$(CORE_INC) -Ifirmware/core/src
FUZZ_SRC     := $(wildcard fuzz/fuzz_*.c)
FUZZ_BIN     := $(patsubst fuzz/%.c,fuzz/build/%,$(FUZZ_SRC))

fuzz/build/%: fuzz/%.c fuzz/fuzz_input.h $(CORE_SRC) $(CORE_HDR)
	@mkdir -p fuzz/build
	$(FUZZ_CC) $(FUZZ_CFLAGS) -o $@ $< $(CORE_SRC) -lm

fuzz: $(FUZZ_BIN)
	@failed=; for t in $(FUZZ_BIN); do \
	    name=$$(basename $$t); echo "== $$name for $(FUZZ_SECONDS) s"; \
	    mkdir -p fuzz/build/corpus_$$name; \
	    seed=; if [ -d fuzz/corpus_$$name ]; then seed=fuzz/corpus_$$name; fi; \
	    $$t -max_total_time=$(FUZZ_SECONDS) -print_final_stats=1 -artifact_prefix=fuzz/build/ \
	        fuzz/build/corpus_$$name $$seed || failed="$$failed $$name"; \
	done; \
	if [ -n "$$failed" ]; then echo "fuzz: findings in$$failed (inputs in fuzz/build/)"; exit 1; fi
