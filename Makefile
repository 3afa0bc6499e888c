# CoPAD for ROS 2 - the two commands: `make demo` and `make test` (both set the environment up first).
SHELL := /bin/bash
.SHELLFLAGS := -eu -o pipefail -c
VENV := .venv
PY := $(VENV)/bin/python
# Logs and build products of runs stay inside the tree.
export ROS_LOG_DIR := $(CURDIR)/build/ros_log
export PYTHONDONTWRITEBYTECODE := 1
export MPLBACKEND := Agg

.PHONY: setup test demo bench sample-bag checkpoint clean help fuzz training-mix junction-eval

help:
	@echo "make demo   - set up (if needed), then run the end-to-end demo"
	@echo "make test   - set up (if needed), then run the whole test suite"
	@echo "make bench  - benchmarks: writes build/bench/bench.json and build/bench/bench.md"
	@echo "make fuzz   - long fuzz: both nodes under a hostile mix (COPAD_FUZZ_SECONDS=300) + long property tests"
	@echo "make sample-bag - regenerate bags/sample (synthesized scenes -> mcap)"
	@echo "make checkpoint - retrain the shipped checkpoint (CPU, see MODEL_CARD.md)"
	@echo "make training-mix - generate the >= 20,000-scene city + hand-drawn training mix (.data/mix22, hours; in parts: rerun to go on)"
	@echo "make junction-eval - generate the evaluation set split by junction and city (.data/junction_eval)"
	@echo "make clean  - remove build/ (keeps .venv)"

setup:
	@bash tools/setup_env.sh

test: setup
	$(PY) -m pytest

demo: setup
	$(PY) tools/demo.py

bench: setup
	$(PY) tools/bench.py --out build/bench

# The long version of the fuzz and property tests that `make test` runs short (seeded).
FUZZ_SECONDS ?= 300
fuzz: setup
	COPAD_FUZZ_SECONDS=$(FUZZ_SECONDS) COPAD_HYPOTHESIS_PROFILE=long \
	HYPOTHESIS_STORAGE_DIRECTORY=$(CURDIR)/build/hypothesis \
	$(PY) -m pytest -s --timeout=$$(( $(FUZZ_SECONDS) + 900 )) tests/test_fuzz_nodes.py \
	  src/copad_fusion/test/test_properties_fusion.py src/copad_msgs_py/test/test_properties_msgs.py \
	  src/copad_predictor/test/test_properties_history.py bags/test/test_fuzz_readers.py
	$(PY) tools/fuzz_readers.py --n 500 --kills 20 --json build/fuzz_readers.json

sample-bag: setup
	bash tools/make_sample_bag.sh

checkpoint: setup
	bash tools/train_checkpoint.sh

training-mix: setup
	bash tools/make_training_mix.sh

junction-eval: setup
	bash tools/make_junction_eval.sh

clean:
	rm -rf build
