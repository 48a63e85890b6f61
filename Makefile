# ecnp — the two commands a user needs are `make reproduce` and `make test`; both set up first.
SHELL := /bin/bash
.DEFAULT_GOAL := help

TORCH_VERSION  := 2.13.0
MUJOCO_VERSION := 3.17.0
PRESET ?= quick
OUT    ?= runs/$(PRESET)

# What the Rust build needs: torch-sys asks the venv's python where libtorch lives; mujoco-rs links
# the libmujoco that setup unpacked. Build scripts add both to the binaries' rpath.
export LIBTORCH_USE_PYTORCH := 1
export VIRTUAL_ENV := $(CURDIR)/.venv
export PATH := $(CURDIR)/.venv/bin:$(PATH)
export MUJOCO_DYNAMIC_LINK_DIR := $(CURDIR)/.deps/mujoco-$(MUJOCO_VERSION)/lib
export TORCH_VERSION MUJOCO_VERSION
# libtorch's large CPU allocations on transparent huge pages (PyTorch's own switch; `ecnp` sets it
# itself, this covers the test binaries and the PyTorch bench): up to 1.6x training throughput on a
# VM whose page faults are costly, the same values (crates/vision/src/compute.rs).
export THP_MEM_ALLOC_ENABLE ?= 1

# Tests and CI may use the read-only copies beside the project; the product itself never does.
SHARED := $(abspath $(CURDIR)/../shared)
ifeq ($(ECNP_DATA_DIR),)
  ifneq ($(wildcard $(SHARED)/data/cifar-10-batches-bin/test_batch.bin),)
    TEST_DATA_DIR := $(SHARED)/data/cifar-10-batches-bin
  endif
else
  TEST_DATA_DIR := $(ECNP_DATA_DIR)
endif

# The product never looks beside the project: `make reproduce` finds CIFAR-10 and the Menagerie
# Panda through DATA_DIR / MODEL_DIR when given, else ECNP_DATA_DIR / ECNP_MENAGERIE_DIR, else the
# user cache, and fetches what is missing there (ECNP_CIFAR_URL / ECNP_MENAGERIE_URL name mirrors).
DATA_DIR ?=
MODEL_DIR ?=
# Side-by-side training: JOBS workers of THREADS threads each (empty: ecnp's defaults).
JOBS ?=
THREADS ?=

CARGO := cargo
BIN   := target/release/ecnp

.PHONY: help setup build lint test test-threads reproduce bench tables report verify clean-deps

help:
	@echo "make verify      set up, then re-score every kept model of measured/ here (no training)"
	@echo "make reproduce   set up, then run the main job (PRESET=$(PRESET), OUT=$(OUT))"
	@echo "make test        set up, check formatting and clippy, then run the whole test suite"
	@echo "make test-threads the tests that compute at libtorch's default thread count, at 1, 2 and 4 threads"
	@echo "make bench       training/eval throughput, ecnp vs PyTorch on this machine"

setup:
	@scripts/setup.sh

build: setup
	$(CARGO) build --release --workspace

ifeq ($(ECNP_MENAGERIE_DIR),)
  ifneq ($(wildcard $(SHARED)/models/franka_emika_panda/panda.xml),)
    TEST_MODEL_DIR := $(SHARED)/models/franka_emika_panda
  endif
else
  TEST_MODEL_DIR := $(ECNP_MENAGERIE_DIR)
endif

# Formatting and every clippy warning fail the build (rustfmt.toml holds the settings).
lint: setup
	$(CARGO) fmt --all --check
	$(CARGO) clippy --release --workspace --all-targets -- -D warnings

# --no-fail-fast: one red test binary does not hide the others' results.
test: lint
	ECNP_DATA_DIR="$(TEST_DATA_DIR)" ECNP_MENAGERIE_DIR="$(TEST_MODEL_DIR)" $(CARGO) test --release --workspace --no-fail-fast

# Every tolerance must hold at any thread count: the tests that compute in process at libtorch's
# default thread count (the libraries' unit tests and the PyTorch parity; the CLI tests fix
# --threads where they compare bits) at 1, 2 and 4 intra-op threads (4 oversubscribes a 2-core
# machine, as a busy one does). Run before every submission.
test-threads: setup
	@for t in 1 2 4; do \
		echo "=== OMP_NUM_THREADS=$$t"; \
		OMP_NUM_THREADS=$$t MKL_NUM_THREADS=$$t ECNP_DATA_DIR="$(TEST_DATA_DIR)" ECNP_MENAGERIE_DIR="$(TEST_MODEL_DIR)" \
			$(CARGO) test --release --workspace --no-fail-fast --lib --test pytorch_parity || exit 1; \
	done

reproduce: build
	$(BIN) reproduce all --preset $(PRESET) --out $(OUT) $(if $(MODEL_DIR),--model-dir $(MODEL_DIR)) $(if $(DATA_DIR),--data-dir $(DATA_DIR)) $(if $(JOBS),--jobs $(JOBS)) $(if $(THREADS),--threads $(THREADS))

# The project's own measurements: the run folders behind every published number, kept in git
# (models, evals, results; see DEVELOPERS.md), so that the documents and the report regenerate
# without training and a run cut off in one session resumes in the next.
MEASURED := measured
FROM ?= $(MEASURED)/$(PRESET)

# Regenerate the result documents of PRESET (their list, ids and headings:
# crates/report/src/documents.toml) from the measured run folders' result files (FROM= another
# run folder for the preset's own results). docs/claims.md judges the claims at both presets.
tables: build
	$(BIN) tables --documents $(PRESET) --measured $(MEASURED) $(if $(filter-out $(MEASURED)/$(PRESET),$(FROM)),--from $(FROM))

# Every kept model of measured/paper and measured/quick re-scored on this machine against its kept
# results (weights' checksums, the data's fingerprint, clean and sigma = 0.2 cells); no training.
verify: build
	$(BIN) verify $(foreach p,paper quick,--results $(MEASURED)/$(p)) $(if $(DATA_DIR),--data-dir $(DATA_DIR)) $(if $(THREADS),--threads $(THREADS))

# One page from the measured run folders: each experiment at the most faithful preset measured,
# the claims at each preset side by side (written to measured/report, not kept in git), and the
# README's figures (docs/figures/, kept in git: a test checks them against measured/).
report: build
	$(BIN) report $(foreach p,paper quick,$(if $(wildcard $(MEASURED)/$(p)/results/*.json),--results $(MEASURED)/$(p))) --out $(MEASURED)/report --front-figures docs/figures

# Throughput of ecnp beside PyTorch on this machine (same model, step, threads). BENCH_FORMAT is
# the memory format ecnp computes in (contiguous or channels_last), BENCH_REFERENCE_FORMAT
# PyTorch's (the same unless set: channels_last against contiguous compares with the paper's harness).
BENCH_FORMAT ?= contiguous
BENCH_REFERENCE_FORMAT ?= $(BENCH_FORMAT)
bench: build
	@mkdir -p runs/bench
	@# Five alternating pairs, so that a machine's drift falls on both sides equally.
	@for i in 1 2 3 4 5; do \
		$(BIN) bench --json --memory-format $(BENCH_FORMAT) > runs/bench/ecnp-$$i.json && \
		.venv/bin/python bench/reference_pytorch.py --memory-format $(BENCH_REFERENCE_FORMAT) > runs/bench/pytorch-$$i.json || exit 1; \
	done
	@.venv/bin/python bench/compare.py runs/bench
	$(BIN) bench --sweep $(if $(ECNP_DATA_DIR),--data-dir $(ECNP_DATA_DIR),)

clean-deps:
	rm -rf .deps .venv
