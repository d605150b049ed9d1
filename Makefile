# The two README commands: `make demo` (main job) and `make test` (whole suite).
# Both create and reuse a local virtual environment in .venv by themselves.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: demo baselines test bench lint venv clean

venv: $(STAMP)

$(STAMP): pyproject.toml setup.py plant_emulator/plant/_lugre.c plant_emulator/plant/ros3p.h \
		plant_emulator/plant/ros3p_layout.h plant_emulator/plant/_lugre_batch.c csrc/pyext.h \
		controller/law/_batched.c
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[dev,plot,cluster]'
	@touch $(STAMP)

# The HIL harness on the thesis' task 1 with p.e., fixed-point controller, real time at
# 1 kHz, on vcan0 if present, else udp_multicast confined to lo in a private netns.
demo: $(STAMP)
	$(VENV)/bin/friction-hil hil --task ramp --controller adaptive --arith fixed \
	    --pe 0.01@2 --duration 30 --mode realtime --stale-cycles 50 --cmd-timeout-cycles 50 \
	    --out out/demo

# The chapter 2 PID baselines offline (figures 2-7, 2-8, 2-9).
baselines: $(STAMP)
	$(VENV)/bin/friction-hil baselines --out out/baselines

# Host suite (one test file per worker, a worker per core) and the HIL suite on a real
# vcan0: natively after the host suite, or in the one-vCPU QEMU guest beside it (then the
# HIL suite natively on udp).
test: $(STAMP)
	tools/run_hil_tests.sh --beside "$(PY) -m pytest -q -n auto --dist loadfile --durations=20" \
	    -q --durations=10

bench: $(STAMP)
	$(PY) benchmarks/bench_plant.py
	$(PY) benchmarks/bench_sweep.py
	$(PY) benchmarks/bench_step.py
	$(PY) benchmarks/bench_codec.py
	$(PY) benchmarks/bench_hil.py --duration 60 --rate 1000
	$(PY) benchmarks/bench_rt_ratio.py --duration 20 --rate 1000
	$(PY) benchmarks/bench_canopen_pdo.py --seconds 20
	$(PY) benchmarks/bench_thesis_cia402.py --duration 30

# ruff, then the import contracts of the layers (.importlinter) and the generated headers.
lint: $(STAMP)
	$(VENV)/bin/ruff check .
	$(VENV)/bin/lint-imports --no-cache
	$(PY) firmware_ref/gen_header.py --check
	$(PY) plant_emulator/plant/gen_layout.py --check

clean:
	rm -rf $(VENV) out build *.egg-info
