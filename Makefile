# vil: every target creates .venv from pyproject.toml when it is missing, so a fresh clone needs
# nothing but `make test` or `make reproduce-table`.
SHELL := /bin/bash
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
export MUJOCO_GL ?= egl
export PYOPENGL_PLATFORM ?= egl
# Extra Hydra overrides for collect / reproduce-table, e.g. `make collect ARGS="data.num_episodes=10"`.
ARGS ?=
# Scale of `make reproduce-table`: smoke (minutes, plumbing) | quick (a CPU laptop) | paper (GPUs)
PRESET ?= quick
# pytest processes for the test targets (pytest-xdist; whole files per process, so module fixtures are
# built once): most tests use one core, so two processes on CI's two cores halve the wall time; each
# process gets its share of the cores for torch (tests/conftest.py sets VIL_THREADS, OMP_NUM_THREADS).
# `make test TEST_JOBS=1` runs them in one process.
TEST_JOBS ?= 2
PYTEST_JOBS := $(if $(filter-out 0 1,$(TEST_JOBS)),-n $(TEST_JOBS) --dist loadfile,)

.DEFAULT_GOAL := help
.PHONY: help install test test-all coverage lint collect train eval bench reproduce-table robustness pretrained clean gpu-wheels gpu-check lerobot-venv lerobot-check firmware-check slurm-up slurm-down slurm-check

help:  ## list the targets
	@grep -E '^[a-zA-Z_-]+:.*## ' $(MAKEFILE_LIST) | awk -F':.*## ' '{printf "  \033[36m%-16s\033[0m %s\n", $$1, $$2}'

$(STAMP): pyproject.toml
	@test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	# torch first, alone: the pair lies on this machine's disk and must not be re-resolved.
	$(BIN)/python -m pip install -q torch==2.14.1 torchvision==0.29.1
	# vil with its dev tools and the `sam2` extra (tests/align/test_sam2.py runs SAM2's model code). sam2
	# is an sdist whose setup.py imports torch: built against the torch above, without its CUDA extension
	# and without build isolation (which would install a torch of its own to build it), so the build
	# tools vil and sam2 declare come first. Nothing here re-resolves torch: vil pins it, sam2 wants >=2.5.1.
	$(BIN)/python -m pip install -q 'setuptools>=77' wheel
	SAM2_BUILD_CUDA=0 $(BIN)/python -m pip install -q --no-build-isolation -e '.[dev,sam2]'
	@touch $(STAMP)

install: $(STAMP)  ## create .venv and install vil with its dev tools and the sam2 extra

test: $(STAMP)  ## run the test suite CI runs (everything not marked slow/gpu/hardware)
	$(BIN)/python -m pytest -m "not slow and not gpu and not hardware" -q --durations=15 $(PYTEST_JOBS)

test-all: $(STAMP)  ## run every test, slow ones included
	$(BIN)/python -m pytest -m "not gpu and not hardware" -q $(PYTEST_JOBS)

coverage: $(STAMP)  ## `make test` with line coverage of vil/ (term summary + coverage.json)
	$(BIN)/python -m pytest -m "not slow and not gpu and not hardware" -q --cov=vil --cov-report=term:skip-covered --cov-report=json:coverage.json $(PYTEST_JOBS)

# The GPU check: `make gpu-wheels` here (network) fills $(WHEELS) with what a bare GPU machine lacks
# (mujoco, hydra, omegaconf, diffusers, gym-aloha, ...: wheels for CPython $(GPU_PY)); `make gpu-check`
# there uses its system python (torch, lightning, timm, h5py preinstalled) and installs them offline.
WHEELS ?= .whl
GPU_PY ?= 3.12
GPU_WHEELS := mujoco==3.8.1 hydra-core==1.3.8 omegaconf==2.3.1 diffusers==0.43.0 gymnasium==1.4.0 \
	gym-aloha==0.1.5 PyOpenGL==4.0.0 farama-notifications==0.0.6 importlib-metadata==10.2.0
gpu-wheels:  ## download the wheels `make gpu-check` installs on a GPU machine without network -> .whl/
	mkdir -p $(WHEELS)
	$(PY) -m pip download -q --no-deps --only-binary=:all: --python-version $(GPU_PY) --implementation cp \
		--platform manylinux_2_28_x86_64 --platform manylinux_2_27_x86_64 --platform manylinux_2_17_x86_64 \
		--platform manylinux2014_x86_64 -d $(WHEELS) $(GPU_WHEELS)
	$(PY) -m pip wheel -q --no-deps -w $(WHEELS) antlr4-python3-runtime==4.9.3   # an sdist: built here, pure Python

gpu-check:  ## GPU machine: gpu tests + a short 480x640 paper-scale cell -> experiments/bench/gpu.json (DRY_RUN=1: CPU, smoke size)
ifeq ($(DRY_RUN),1)
	$(MAKE) --no-print-directory $(STAMP)
	$(BIN)/python -m experiments.bench.gpu_check --dry-run $(GPU_CHECK_ARGS)
else
	$(PY) -m experiments.bench.gpu_check --wheels $(WHEELS) $(GPU_CHECK_ARGS)
endif

# LeRobot's own check of vil's LeRobotDataset export/import (README, "LeRobot datasets"): lerobot 0.4.4
# needs torch < 2.11, so it lives in its own venv, from the package index (no hub: HF_HUB_OFFLINE=1).
# Its default video decoder, torchcodec, needs FFmpeg's shared libraries (Debian 12: apt-get install
# libavdevice59 libavfilter8); without them the check uses LeRobot's pyav backend alone and says so.
LEROBOT_VENV := .venv-lerobot
LEROBOT_STAMP := $(LEROBOT_VENV)/.installed
LEROBOT_CHECK_DIR ?= outputs/lerobot_check
LEROBOT_CHECK_RECORD ?= experiments/lerobot/check.json
LRPY := HF_HUB_OFFLINE=1 $(LEROBOT_VENV)/bin/python experiments/lerobot/check.py
LRD := $(LEROBOT_CHECK_DIR)
LRSRC := $(LRD)/data/transfer_cube/scripted_left_96x128
LREXP := $(LRD)/data/lerobot/transfer_cube/scripted_left_96x128
ALOHA_CAMERAS := 'format.cameras={wrist: observation.images.cam_left_wrist, left: observation.images.cam_high}'

$(LEROBOT_STAMP):
	@test -x $(LEROBOT_VENV)/bin/python || $(PY) -m venv $(LEROBOT_VENV)
	$(LEROBOT_VENV)/bin/python -m pip install -q lerobot==0.4.4 h5py
	@touch $(LEROBOT_STAMP)

lerobot-venv: $(LEROBOT_STAMP)  ## build .venv-lerobot (lerobot 0.4.4, its own torch): what make lerobot-check and served LeRobot policies run in

lerobot-check: $(STAMP) $(LEROBOT_STAMP)  ## lerobot 0.4.4 reads vil's exports frame by frame and writes a dataset vil imports and trains on -> experiments/lerobot/check.json
	rm -rf $(LRD)/data/lerobot $(LRD)/lerobot_written $(LRD)/data/transfer_cube/lerobot_written $(LRD)/train $(LRD)/*.json
	$(BIN)/python -m vil.collect paths.root_dir=$(LRD) data.num_episodes=2
	$(BIN)/python -m vil.export paths.root_dir=$(LRD) progress=false
	$(BIN)/python -m vil.export paths.root_dir=$(LRD) video=h264 progress=false \
		format.chunks_size=2 format.data_files_size_in_mb=0.05 format.video_files_size_in_mb=0.5
	$(LRPY) read --root $(LREXP)-lossless --source $(LRSRC) --json $(LRD)/read_lossless.json > /dev/null
	$(LRPY) read --root $(LREXP)-h264 --source $(LRSRC) --min-psnr 35 --json $(LRD)/read_h264.json > /dev/null
	$(LRPY) write --root $(LREXP)-lossless --out $(LRD)/lerobot_written --rename left=cam_high \
		--rename wrist=cam_left_wrist --json $(LRD)/write.json > /dev/null
	$(BIN)/python -m vil.export paths.root_dir=$(LRD) format=vil format.source=$(LRD)/lerobot_written \
		data=lerobot data.name=lerobot_written $(ALOHA_CAMERAS) progress=false
	$(LRPY) compare --imported $(LRD)/data/transfer_cube/lerobot_written --source $(LRSRC) --json $(LRD)/compare.json > /dev/null
	$(BIN)/python -m vil.train paths.root_dir=$(LRD) data=lerobot data.name=lerobot_written preset=quick \
		trainer.max_steps=2 trainer.ckpt_every=2 trainer.progress=false run_dir=$(LRD)/train
	$(LRPY) summary --dir $(LRD) --json $(LEROBOT_CHECK_RECORD)

# The trigger firmware on an emulated Arduino Nano (hardware/check_firmware.py): Debian 12's avr-gcc and
# Arduino AVR core build the sketch, simavr runs it against a modelled IR sensor during a scripted trigger
# pull, vil's trigger-log parser and two-point calibration read what it prints; broken copies of the
# sketch must fail. Its apt packages: hardware/install_firmware_deps.sh (.ci/run calls it).
firmware-check: $(STAMP)  ## build the trigger firmware for a Nano, run it in simavr, check its stream with vil's parser + calibration; broken builds must fail
	$(BIN)/python hardware/check_firmware.py

# A real one-node SLURM cluster on this Debian 12 host (experiments/slurm/cluster.sh): Debian's SLURM 22.05
# and munge, slurmdbd on a private MariaDB (submitit reads job states with sacct), the node as `slurmd -C`
# describes this host; installs the packages when missing (root); state, pid files and logs in
# $(SLURM_DIR) (git-ignored). `make slurm-check` submits vil's sweeps to it (experiments/slurm/check.py),
# starting it when it is not up and stopping it afterwards; .ci/run runs it after the firmware check.
SLURM_DIR ?= outputs/slurm
SLURM_CHECK_RECORD ?= experiments/slurm/check.json
slurm-up:  ## start a one-node SLURM cluster of this host (Debian's slurm + munge installed when missing; state in outputs/slurm/)
	SLURM_DIR=$(SLURM_DIR) experiments/slurm/cluster.sh up

slurm-down:  ## cancel the cluster's jobs and stop the daemons slurm-up started (pid files)
	SLURM_DIR=$(SLURM_DIR) experiments/slurm/cluster.sh down

slurm-check: $(STAMP)  ## sweeps as SLURM jobs: Table I cells, scancel + resume (bit-identical), a failed cell, 2-task DDP under srun -> experiments/slurm/check.json
	SLURM_DIR=$(SLURM_DIR) $(BIN)/python experiments/slurm/check.py --json $(SLURM_CHECK_RECORD)

lint: $(STAMP)  ## ruff lint + format check
	$(BIN)/ruff check vil tests experiments
	$(BIN)/ruff format --check vil tests experiments

collect: $(STAMP)  ## record scripted demos: make collect ARGS="task=insertion data.num_episodes=50"
	$(BIN)/python -m vil.collect $(ARGS)

train: $(STAMP)  ## train a policy: make train ARGS="experiment=vil task=transfer_cube seed=0"
	$(BIN)/python -m vil.train $(ARGS)

eval: $(STAMP)  ## evaluate a run: make eval ARGS="run_dir=outputs/train/vil/transfer_cube/seed0 viewpoints=[same,symmetric,novel]"
	$(BIN)/python -m vil.eval $(ARGS)

bench: $(STAMP)  ## simulation, collection, policy, evaluation, deployment, alignment, mechanism, backbone, LeRobot export/import and sweep figures -> experiments/bench/*.json
	$(BIN)/python -m experiments.bench.sim_bench
	$(BIN)/python -m experiments.bench.train_bench
	$(BIN)/python -m experiments.bench.eval_bench
	$(BIN)/python -m experiments.bench.deploy_bench
	$(BIN)/python -m experiments.bench.align_bench
	$(BIN)/python -m experiments.bench.mechanism_bench
	$(BIN)/python -m experiments.bench.backbone_bench
	$(BIN)/python -m experiments.bench.parallel_bench
	$(BIN)/python -m experiments.bench.lerobot_bench
	$(BIN)/python -m experiments.bench.sweep_bench --sweep outputs/sweeps/table1_$(PRESET)

# Table I cells whose folders are gone (another machine), kept as the table JSON they were in: read
# first, so a (method, task, seed) they hold is not retrained into the table twice
TABLE1_ARCHIVES = $(sort $(wildcard experiments/table1/results/$(PRESET)/archive/*.json))
reproduce-table: $(STAMP)  ## the main job: collect (reused) -> Table I sweep -> experiments/table1/results/$(PRESET)/
	$(BIN)/python -m vil.collect -m task=transfer_cube,insertion preset=$(PRESET)
	$(BIN)/python -m vil.sweep -m +sweep=table1 preset=$(PRESET) $(ARGS)
	$(BIN)/python -m vil.table $(TABLE1_ARCHIVES) outputs/sweeps/table1_$(PRESET) --out experiments/table1/results/$(PRESET)

robustness: $(STAMP)  ## the robustness study: data (reused) -> pretrain -> sweep -> experiments/robustness/results/
	$(BIN)/python -m vil.collect -m task=transfer_cube data=scripted,multiview preset=$(PRESET)
	for m in pretrain pretrain_wide pretrain_appearance pretrain_wide_appearance; do $(BIN)/python -m vil.pretrain mechanism=$$m || exit 1; done
	$(BIN)/python -m vil.sweep -m +sweep=robustness preset=$(PRESET) $(ARGS)
	$(BIN)/python -m vil.sweep -m +sweep=robustness preset=$(PRESET) experiment=vil mechanism=none $(ARGS)
# insertion for the best zero-shot mechanism measured on the cube (view_stable), its per-object
# variant (identical to it on the cube, so measured on insertion only), the multi-view upper bound
# (R12), 192x256 images (R13, mechanism=hires: its data recorded at that size) and both baselines
	$(BIN)/python -m vil.collect -m task=insertion data=scripted,multiview preset=$(PRESET)
	$(BIN)/python -m vil.collect task=insertion preset=$(PRESET) data.height=192 data.width=256
	$(BIN)/python -m vil.sweep -m +sweep=robustness preset=$(PRESET) task=insertion mechanism=none,view_stable,view_stable_objects,multiview,hires $(ARGS)
	$(BIN)/python -m vil.sweep -m +sweep=robustness preset=$(PRESET) task=insertion experiment=vil mechanism=none $(ARGS)
	$(BIN)/python -m experiments.robustness.invariance --no-progress
	$(BIN)/python -m experiments.robustness.report outputs/sweeps/robustness_$(PRESET) outputs/sweeps/table1_$(PRESET)

pretrained:  ## the pretrained-trunk study: data (reused) -> core-pair sweep -> ablation + grid -> experiments/pretrained/results/
	$(BIN)/python -m vil.collect -m task=transfer_cube,insertion preset=$(PRESET)
	$(BIN)/python -m vil.sweep -m +sweep=pretrained preset=$(PRESET) $(ARGS)
	for m in vil_effnet_imagenet vil_effnet_random; do for t in transfer_cube insertion; do for s in 0 1 2; do \
		$(BIN)/python -m vil.eval run_dir='"outputs/sweeps/pretrained_$(PRESET)/experiment='$$m',seed='$$s',task='$$t'"'  \
			'viewpoints=[same,symmetric,novel]' 'ablate=[exocentric]' n_trials=50 progress=false || exit 1; done; done; done
	for m in vil_effnet_imagenet vil_effnet_random; do \
		$(BIN)/python -m vil.eval run_dir='"outputs/sweeps/pretrained_$(PRESET)/experiment='$$m',seed=0,task=transfer_cube"'  \
			'viewpoints=[grid]' n_trials=20 progress=false || exit 1; done
	# quick: the report's default sources (these live folders, then its archives); another preset: its folders only
	$(BIN)/python -m experiments.pretrained.report $(if $(filter quick,$(PRESET)),,outputs/sweeps/pretrained_$(PRESET) outputs/sweeps/table1_$(PRESET))

clean:  ## remove caches and outputs (keeps .venv and data/)
	rm -rf outputs multirun .pytest_cache .ruff_cache
	find . -name __pycache__ -type d -prune -exec rm -rf {} +
