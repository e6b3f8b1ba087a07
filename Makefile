# shiprl: two commands on a fresh machine: `make train` (the main job) and `make test`.
# The virtual environment lives in .venv/ inside the checkout. The pinned CPU torch is
# installed first so that pip does not fetch a multi-GB CUDA build; override with e.g.
#   make install TORCH_SPEC="torch==2.14.1"   or   TORCH_SPEC="torch --index-url ..."

PYTHON     ?= python3
VENV       ?= .venv
TORCH_SPEC ?= torch==2.13.0
ARGS       ?=
SWEEP      ?= outputs/multirun/paper_sweep
BIN        := $(VENV)/bin
STAMP      := $(VENV)/.installed

.PHONY: install train test test-fast test-lowest lint bench sweep tune figures report docs clean

install: $(STAMP)

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet $(TORCH_SPEC)
	$(BIN)/python -m pip install --quiet -e ".[dev]"
	touch $(STAMP)

train: install  ## the main job: NAF from random starts (see conf/config.yaml); ARGS=... overrides
	$(BIN)/python -m shiprl $(ARGS)

# The optional integrations the suite tests too (README, "Beyond one machine"): the cluster
# launchers, the Optuna search and the ONNX export. The installed torch is pinned in the same
# pip call, so that pip keeps it; `make train` and the default path need none of them.
TEST_EXTRAS ?= slurm,ray,tune,onnx
TEST_STAMP  := $(VENV)/.installed-test
$(TEST_STAMP): pyproject.toml $(STAMP)
	$(BIN)/python -m pip install --quiet -e ".[dev,$(TEST_EXTRAS)]" \
		"torch==$$($(BIN)/python -c 'import torch; print(torch.__version__)')"
	touch $(TEST_STAMP)

# The suite runs on PYTEST_WORKERS processes (pytest-xdist; 0 = in this process), each test
# handed to the next idle worker, so the long learning tests run beside the rest.
PYTEST_WORKERS ?= 2
PYTEST_XDIST   := -n $(PYTEST_WORKERS) --dist worksteal

test: $(TEST_STAMP)  ## the whole suite, learning tests and the optional integrations included
	$(BIN)/python -m pytest $(PYTEST_XDIST) $(ARGS)

test-fast: install  ## the suite without the slow learning tests
	$(BIN)/python -m pytest $(PYTEST_XDIST) -m "not slow" $(ARGS)

# The oldest releases pyproject.toml admits: every direct dependency pinned at its floor
# (tools/lowest_constraints.py), in a virtual environment of its own, then the fast suite.
LOWEST_VENV ?= .venv-lowest
test-lowest:  ## the fast suite against the lowest declared dependency versions
	test -x $(LOWEST_VENV)/bin/python || $(PYTHON) -m venv $(LOWEST_VENV)
	$(LOWEST_VENV)/bin/python -m pip install --quiet --upgrade pip
	$(LOWEST_VENV)/bin/python tools/lowest_constraints.py pyproject.toml dev > $(LOWEST_VENV)/constraints.txt
	$(LOWEST_VENV)/bin/python -m pip install --quiet -c $(LOWEST_VENV)/constraints.txt -e ".[dev]"
	$(LOWEST_VENV)/bin/python -m pip list | grep -iE '^(torch|torchrl|tensordict|gymnasium|hydra|numpy|scipy|matplotlib|tqdm) '
	$(LOWEST_VENV)/bin/python -m pytest $(PYTEST_XDIST) -m "not slow" -p no:cacheprovider $(ARGS)

lint: install
	$(BIN)/ruff check .

# The bench extra brings stable-baselines3 (its DDPG, TD3 and SAC are timed beside the pipeline's);
# the installed torch is pinned in the same pip call, so that pip keeps it.
BENCH_STAMP := $(VENV)/.installed-bench
$(BENCH_STAMP): pyproject.toml $(STAMP)
	$(BIN)/python -m pip install --quiet -e ".[bench]" \
		"torch==$$($(BIN)/python -c 'import torch; print(torch.__version__)')"
	touch $(BENCH_STAMP)

bench: $(BENCH_STAMP)  ## environment and optimisation throughput (and SB3's), printed as tables
	$(BIN)/python -m shiprl.bench $(ARGS)

sweep: install  ## the results sweep: 4 learners x 2 inits x 5 seeds, two jobs at a time
	$(BIN)/python -m shiprl -m init=random,fixed algo=naf,ddpg,td3,sac seed=0,1,2,3,4 \
		hydra/launcher=joblib hydra.launcher.n_jobs=2 trainer.progress_bar=false \
		hydra.sweep.dir=$(SWEEP) $(ARGS)

# The tuning sweep (docs/results.md, "Choosing the defaults"): each setting of TUNE_SETTINGS changes one
# key from the defaults, over TUNE_SEEDS, two jobs at a time; the table judges them on the
# validation starts only (python -m shiprl.tuning), never on the test starts.
TUNE          ?= outputs/multirun/tuning
TUNE_ARGS     ?= algo=naf init=random
TUNE_SEEDS    ?= 0,1,2,3
TUNE_SETTINGS ?= defaults env.num_ships=16 algo.lr=5e-4 trainer.updates_per_frame=0.5 \
                 replay_buffer.batch_size=512
tune: install  ## the tuning sweep and its validation-only table (TUNE=folder)
	for s in $(TUNE_SETTINGS); do \
		o=$$(test "$$s" = defaults || echo "$$s"); \
		$(BIN)/python -m shiprl -m $(TUNE_ARGS) seed=$(TUNE_SEEDS) $$o \
			hydra/launcher=joblib hydra.launcher.n_jobs=2 trainer.progress_bar=false \
			trainer.figures=false hydra.sweep.dir=$(TUNE)/$$(echo "$$s" | tr '=' '_') \
			|| exit 1; \
	done
	$(BIN)/python -m shiprl.tuning $(TUNE)

figures: install  ## figures for a run or multirun folder: make figures RUN=outputs/...
	$(BIN)/python -m shiprl.plots $(RUN)

report: install  ## Markdown table of a multirun folder: make report RUN=outputs/multirun/...
	$(BIN)/python -m shiprl.report $(RUN)

# The figures are seed 0's, found by their summaries (SWEEP may also gather several sweeps:
# multirun folders inside it count too).
JOB = $(BIN)/python -m shiprl.report $(SWEEP) --job
docs: install  ## the results table (docs/report.md) and figures from the sweep folder SWEEP
	$(BIN)/python -m shiprl.plots $(SWEEP)
	$(BIN)/python -m shiprl.report $(SWEEP)
	cp $(SWEEP)/learning_curves.png docs/learning_curves.png
	cp $(SWEEP)/validation_curves.png docs/validation_curves.png
	cp $$($(JOB) ddpg fixed 0)/train_trajectories.png docs/ddpg_fixed_train_trajectories.png
	cp $$($(JOB) naf fixed 0)/train_trajectories.png docs/naf_fixed_train_trajectories.png
	cp $$($(JOB) ddpg random 0)/greedy_trajectories.png docs/ddpg_random_greedy_trajectories.png
	cp $$($(JOB) naf random 0)/greedy_trajectories.png docs/naf_random_greedy_trajectories.png
	cp $$($(JOB) td3 random 0)/greedy_trajectories.png docs/td3_random_greedy_trajectories.png
	cp $$($(JOB) sac random 0)/greedy_trajectories.png docs/sac_random_greedy_trajectories.png
	cp $$($(JOB) naf random 0)/success_map.png docs/naf_random_success_map.png
	cp $(SWEEP)/report.md docs/report.md

clean:
	rm -rf $(VENV) .pytest_cache .ruff_cache build *.egg-info
	find . -name __pycache__ -type d -prune -exec rm -rf {} +
