# Two-command start: `make demo` and `make test`. Both (re)build .venv when it
# is missing or older than pyproject.toml.
PYTHON ?= python3.11
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
PYTEST_ARGS ?=
# pytest-xdist workers for `make test`: one per logical CPU (each test file on one worker); 0 = all in one process
TEST_WORKERS ?= logical

PROFILE ?= cpu
DEMO := outputs/paper/demo
PAPER = outputs/paper/$(PROFILE)
DEMO_INJECT := 'inject=[{agent: ego, frame: 10, action: left_lane_change, frames: 30}]'
# PROFILE=womd_rehearsal: the WOMD-format rehearsal dataset (scripts/make_womd_rehearsal.py) and its prepared data
# live here, outside the project; the chain checks its submission against the rehearsal's validation files at the end.
WOMD_REHEARSAL ?= /tmp/arma-womd-rehearsal
ifeq ($(PROFILE),womd_rehearsal)
export ARMA_WOMD_REHEARSAL := $(WOMD_REHEARSAL)
PAPER_DATA := $(BIN)/python scripts/make_womd_rehearsal.py $(WOMD_REHEARSAL)
PAPER_ARGS := paths.data_dir=$(WOMD_REHEARSAL)/data
PAPER_CHECK := $(BIN)/python scripts/check_submission.py $(PAPER)/eval/realism --raw $(WOMD_REHEARSAL)/scenario/validation
endif

.PHONY: demo paper data test venv bench lint docs clean-venv

venv: $(STAMP)

$(STAMP): pyproject.toml
	@test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[dev]'
	@touch $(STAMP)

# The short chain: a small SUMO dataset, a short foundation + meta training, one decision evaluation, the tables,
# and injected vs sampled rollouts of one scene (picture and HTML viewer).
# The demo's rollouts: the released meta model once there is one, else the demo's own few-step model.
DEMO_CKPT = $(if $(wildcard release/meta.ckpt),release/meta.ckpt,$(DEMO)/train/meta-s0/checkpoints/last.ckpt)
# With the released model, a val scene whose ego turns right from the right lane, where the demo list names a left
# lane change as a counterfactual: of the list's four such scenes, the one where the injected run and the plain one
# differ most (5 of 6 samples change lanes against 0 of 6 at seed 0; the model's benchmark rates: docs/models.md).
DEMO_SCENE = $(if $(wildcard release/meta.ckpt),val/sumo-val-00000-01470-v198,val/0)
demo: $(STAMP)
	$(BIN)/python pipeline.py profile=demo variant=meta 'evals=[decision]' hydra.run.dir=$(DEMO)/pipeline
	$(BIN)/python tables.py profile=demo 'tables=[table2]' hydra.run.dir=$(DEMO)/tables/hydra \
		'caption="make demo: a few training steps on a small dataset; the numbers check that the chain runs and measure nothing"'
	$(BIN)/python generate.py data=sumo_demo ckpt=$(DEMO_CKPT) scene=$(DEMO_SCENE) \
		$(DEMO_INJECT) num_rollouts=6 viewer=true compare=true hydra.run.dir=$(DEMO)/generate
	@echo "demo done: table $(DEMO)/tables/tables.md, rollouts $(DEMO)/generate/rollouts_compare.png and viewer.html"

# Every paper table (sweeps/table/*.yaml) on the default SUMO data in the CPU profile (PROFILE=gpu: the paper's
# settings on WOMD; PROFILE=womd_rehearsal: that chain on a WOMD-format rehearsal dataset made here, on 2 cores):
# the data and the shared foundation first, then the four sweeps; resumable: finished runs are skipped.
paper: $(STAMP)
	$(PAPER_DATA)
	$(BIN)/python pipeline.py profile=$(PROFILE) variant=foundation 'evals=[]' $(PAPER_ARGS) hydra.run.dir=$(PAPER)/pipeline
	@for t in table1 table2 table3 table4 control; do \
		$(BIN)/python pipeline.py -m --config-dir sweeps +table=$$t profile=$(PROFILE) prepare=false $(PAPER_ARGS) \
			hydra.sweep.dir=$(PAPER)/sweeps/$$t || exit 1; done
	$(BIN)/python tables.py profile=$(PROFILE) hydra.run.dir=$(PAPER)/tables/hydra
	$(PAPER_CHECK)
	@echo "paper done: tables $(PAPER)/tables/tables.md (.tex, .json)"

# The full default dataset (data/sumo) alone.
data: $(STAMP)
	$(BIN)/python prepare.py data=sumo

test: $(STAMP)
	$(BIN)/python -m pytest -n $(TEST_WORKERS) --dist loadfile $(PYTEST_ARGS)

# Benchmarks that train for an hour or more run by hand (docs/benchmarks.md), not in make bench.
LONG_BENCH = benchmarks/meta_control.py
bench: $(STAMP)
	@for b in benchmarks/[!_]*.py; do case $$b in $(LONG_BENCH)) continue;; esac; \
		echo "== $$b"; $(BIN)/python $$b || exit 1; done

lint: $(STAMP)
	$(BIN)/ruff check src tests benchmarks scripts prepare.py

# The documentation site (mkdocs.yml, docs/) into site/; warnings fail it.
docs: $(STAMP)
	$(BIN)/mkdocs build --strict

clean-venv:
	rm -rf $(VENV)
