# throwing-cgan: every stage is a target. `make demo` runs the main job, `make test` the tests.
# Each target installs what it needs (a local .venv with torch 2.13.0 CPU, libosmesa6).

VENV     ?= .venv
PY       := $(VENV)/bin/python
THROWING := $(VENV)/bin/throwing
OUT      ?= out
SEED     ?= 0
# Seed of the held-out reference throws of `make coverage` (the training data uses SEED).
HELDOUT_SEED ?= 7
# Extra arguments for the paper-scale training, e.g. TRAIN_ARGS="--max-steps 200" for a plumbing check.
TRAIN_ARGS ?=
export MUJOCO_GL ?= osmesa

STAMP := $(VENV)/.installed

.PHONY: install sysdeps test load serve ablation data-wide demo robot-experiments data data-paper data-heldout coverage primitives train train-diverse train-flow train-flow-corrected train-flow-surrogate evaluate search suite suite-mujoco suite-clutter suite-clutter-mujoco rooms suite-rooms suite-rooms-plan suite-rooms-methods suite-rooms-mujoco tune rooms-gap clutter-table compare render bench report reproduce sweep model clean help

help:  ## list the targets
	@grep -E '^[a-z-]+:.*## ' $(MAKEFILE_LIST) | sed 's/:.*## /\t/' | column -t -s "$$(printf '\t')"

$(STAMP): pyproject.toml
	@test -x $(PY) || python3 -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q torch==2.13.0
	$(PY) -m pip install -q -e ".[test,cluster,tensorboard,serve]"
	@touch $@

sysdeps:  ## install libosmesa6 (off-screen rendering) and headless Chromium (the studio's browser test) where missing
	@SUDO=$$( [ "$$(id -u)" = 0 ] || echo sudo ); PKGS=""; \
	ldconfig -p 2>/dev/null | grep -q libOSMesa || PKGS="$$PKGS libosmesa6"; \
	command -v chromium >/dev/null 2>&1 || PKGS="$$PKGS chromium"; \
	command -v chromedriver >/dev/null 2>&1 || PKGS="$$PKGS chromium-driver"; \
	if [ -n "$$PKGS" ]; then \
	  echo "installing$$PKGS"; \
	  ($$SUDO apt-get update -qq && $$SUDO apt-get install -y -qq $$PKGS >/dev/null) || \
	  echo "could not install$$PKGS: tests that need them are skipped"; \
	fi

install: $(STAMP) sysdeps  ## create .venv and install the project, torch and libosmesa6

# Test processes (pytest-xdist; each test file stays on one process). TEST_WORKERS=0 runs serially.
TEST_WORKERS ?= 2

test: install  ## run the test suite
	$(PY) -m pytest $(if $(filter 0,$(TEST_WORKERS)),,-n $(TEST_WORKERS) --dist loadfile)

data: install  ## the default training dataset (60,000 levelled motions) -> out/data.npz
	@mkdir -p $(OUT)
	$(THROWING) data --size 60000 --seed $(SEED) --out $(OUT)/data.npz

data-paper: install  ## the paper-scale dataset (282,500 levelled motions) -> out/data_paper.npz
	@mkdir -p $(OUT)
	$(THROWING) data --size 282500 --seed $(SEED) --out $(OUT)/data_paper.npz

data-heldout: install $(OUT)/data_heldout.npz  ## held-out reference throws for the coverage battery (282,500, seed 7) -> out/data_heldout.npz

$(OUT)/data_heldout.npz: | $(STAMP)
	@mkdir -p $(@D)
	$(THROWING) data --size 282500 --seed $(HELDOUT_SEED) --out $@

coverage: install $(OUT)/data_heldout.npz  ## coverage battery of every shipped generator, with and without 3 refinement steps -> out/coverage/
	$(THROWING) coverage --data $(OUT)/data_heldout.npz --refine-steps 0 3 --seed $(SEED) --out-dir $(OUT)/coverage

primitives: install  ## figure of the 10 motion primitives -> out/figures/primitives.png
	@mkdir -p $(OUT)/figures
	$(THROWING) config --primitives $(OUT)/figures/primitives.png > /dev/null
	@echo "wrote $(OUT)/figures/primitives.png"

$(OUT)/data.npz: | $(STAMP)
	@mkdir -p $(@D)
	$(THROWING) data --size 60000 --seed $(SEED) --out $@

$(OUT)/data_paper.npz: | $(STAMP)
	@mkdir -p $(@D)
	$(THROWING) data --size 282500 --seed $(SEED) --out $@

compare: install $(OUT)/data.npz  ## analytic vs MuJoCo on 1,000 dataset throws -> out/compare/
	$(THROWING) compare --data $(OUT)/data.npz --n 1000 --seed $(SEED) --out-dir $(OUT)/compare

render: install $(OUT)/data.npz  ## snapshot sheets and videos of dataset throws at 0.85, 1.1, 1.35 m -> out/render/
	@mkdir -p $(OUT)/render
	@for x in 0.85 1.1 1.35; do \
	  $(THROWING) render $(OUT)/data.npz --near $$x --backend both --out $(OUT)/render/throw_$$x.png || exit $$?; \
	  $(THROWING) render $(OUT)/data.npz --near $$x --backend both --out $(OUT)/render/throw_$$x.mp4 || exit $$?; \
	done

model: install  ## regenerate models/*.xml from the task spec (and check they agree)
	$(THROWING) model
	$(THROWING) model --check

bench: install  ## throughput of every stage beside its baseline -> out/bench.json
	@mkdir -p $(OUT)
	$(THROWING) bench --out $(OUT)/bench.json

load: install  ## 8 clients x 200 plans against a local planning service, then its hostile phases: latency, errors, peak memory -> out/load.json
	@mkdir -p $(OUT)
	$(THROWING) load --clients 8 --plans 200 --out $(OUT)/load.json

serve: install  ## the planning service and the studio at http://127.0.0.1:8000/
	$(THROWING) serve

# The paper's cWGAN-GP, one open choice changed per variant (quick budget; about 1.5 h on 2 cores).
ablation: install $(OUT)/data.npz $(OUT)/data_heldout.npz  ## the cWGAN-GP ablation -> out/ablation/ABLATION.md
	$(THROWING) ablation --data $(OUT)/data.npz --heldout $(OUT)/data_heldout.npz \
	  $(if $(wildcard $(OUT)/data_w2.npz),--wide-data $(OUT)/data_w2.npz,) --seed $(SEED) --out-dir $(OUT)/ablation

data-wide: install  ## a dataset of the paper's weight range [-2, 2) (2e9 candidates, levelled to its rarest bin: 28,248 throws; about 1 h) -> out/data_w2.npz
	$(THROWING) data --recipe paper --size 60000 --seed $(SEED) --level-to-rarest --out $(OUT)/data_w2.npz

sweep: install  ## the geometry / weight-range measurement behind the spec's defaults
	$(THROWING) sweep

demo: install  ## the main job: latent search for l1 / l2, MuJoCo check, snapshots, videos, backend comparison (~1 min)
	$(THROWING) demo --out-dir $(OUT)/demo --seed $(SEED)

train: install $(OUT)/data.npz  ## train the cWGAN-GP "cgan" generator (config quick, ~5-8 min) and install it as the shipped one
	$(THROWING) train --data $(OUT)/data.npz --out $(OUT)/run-quick --config quick --seed $(SEED) \
	  $$(test -f $(OUT)/run-quick/state.pt && echo --resume)
	@mkdir -p training/checkpoints/cgan
	cd $(OUT)/run-quick && cp generator.pt config.json dataset_meta.json losses.csv losses.png \
	  $(CURDIR)/training/checkpoints/cgan/
	$(MAKE) evaluate

train-diverse: install $(OUT)/data.npz  ## train the shipped "diverse" generator (weak consistency: keeps l2 throws, ~3-6 min)
	$(THROWING) train --data $(OUT)/data.npz --out $(OUT)/run-diverse --config diverse --seed $(SEED) \
	  $$(test -f $(OUT)/run-diverse/state.pt && echo --resume)
	@mkdir -p training/checkpoints/diverse
	cd $(OUT)/run-diverse && cp generator.pt config.json dataset_meta.json losses.csv losses.png \
	  $(CURDIR)/training/checkpoints/diverse/
	$(THROWING) evaluate --checkpoint diverse --n 1000 --backend analytic --out-dir training/checkpoints/diverse
	$(THROWING) evaluate --checkpoint diverse --n 1000 --backend mujoco --out-dir training/checkpoints/diverse

train-flow: install $(OUT)/data_paper.npz  ## train the shipped "flow" generator (conditional neural spline flow, ~30 min on 1 core)
	$(THROWING) train --data $(OUT)/data_paper.npz --out $(OUT)/run-flow --config flow --seed $(SEED) \
	  --device $(or $(DEVICE),cpu) $$(test -f $(OUT)/run-flow/state.pt && echo --resume)
	@mkdir -p training/checkpoints/flow
	cd $(OUT)/run-flow && cp generator.pt config.json dataset_meta.json losses.csv losses.png \
	  $(CURDIR)/training/checkpoints/flow/
	$(THROWING) evaluate --checkpoint flow --n 1000 --backend analytic --out-dir training/checkpoints/flow
	$(THROWING) evaluate --checkpoint flow --n 1000 --backend mujoco --out-dir training/checkpoints/flow

train-flow-corrected: install $(OUT)/data_paper.npz  ## train the shipped default "flow-corrected" (the shipped flow + a learned landing corrector, ~25 min on 1 core)
	$(THROWING) train --data $(OUT)/data_paper.npz --out $(OUT)/run-flow-corrected --config flow-corrected \
	  --seed $(SEED) --device $(or $(DEVICE),cpu) $$(test -f $(OUT)/run-flow-corrected/state.pt && echo --resume)
	@mkdir -p training/checkpoints/flow-corrected
	cd $(OUT)/run-flow-corrected && cp generator.pt config.json dataset_meta.json losses.csv losses.png \
	  $(CURDIR)/training/checkpoints/flow-corrected/
	$(THROWING) evaluate --checkpoint flow-corrected --n 1000 --backend analytic --out-dir training/checkpoints/flow-corrected
	$(THROWING) evaluate --checkpoint flow-corrected --n 1000 --backend mujoco --out-dir training/checkpoints/flow-corrected

#: The shipped flow-surrogate's base: config flow-long stopped at this step, before its sample terms start.
FLOW_MLE_STEPS = 8727

train-flow-surrogate: install $(OUT)/data_paper.npz  ## train "flow-surrogate": flow-long's likelihood phase (8,727 steps, ~1 h on 1 core), then its landing surrogate (~20 min)
	$(THROWING) train --data $(OUT)/data_paper.npz --out $(OUT)/run-flow-mle --config flow-long --seed $(SEED) \
	  --device $(or $(DEVICE),cpu) --until-step $(FLOW_MLE_STEPS) $$(test -f $(OUT)/run-flow-mle/state.pt && echo --resume)
	$(THROWING) train --data $(OUT)/data_paper.npz --out $(OUT)/run-flow-surrogate --config flow-surrogate \
	  --base $(OUT)/run-flow-mle --seed $(SEED) --device $(or $(DEVICE),cpu) \
	  $$(test -f $(OUT)/run-flow-surrogate/state.pt && echo --resume)
	@mkdir -p training/checkpoints/flow-surrogate
	cd $(OUT)/run-flow-surrogate && cp generator.pt base.pt config.json dataset_meta.json losses.csv losses.png \
	  $(CURDIR)/training/checkpoints/flow-surrogate/
	$(THROWING) evaluate --checkpoint flow-surrogate --n 1000 --backend analytic --out-dir training/checkpoints/flow-surrogate
	$(THROWING) evaluate --checkpoint flow-surrogate --n 1000 --backend mujoco --out-dir training/checkpoints/flow-surrogate

evaluate: install  ## accuracy of every shipped generator (1000 motions) on both backends, into its checkpoint folder
	for g in $(SHIPPED_NAMES); do \
	  $(THROWING) evaluate --checkpoint $$g --n 1000 --backend analytic --out-dir training/checkpoints/$$g || exit $$?; \
	  $(THROWING) evaluate --checkpoint $$g --n 1000 --backend mujoco --out-dir training/checkpoints/$$g || exit $$?; \
	done

robot-experiments: install $(OUT)/data.npz  ## the paper's real-robot Tables III and IV on the servo robot, a correction table (~1 min after the data) -> reports/ROBOT.md
	$(THROWING) robot --data $(OUT)/data.npz --n 2000 --seed $(SEED) --out-dir $(OUT)/robot
	$(THROWING) robot-experiments --out-dir $(OUT)/robot --measure $(OUT)/robot/robot.json --report reports/ROBOT.md

search: install $(OUT)/data.npz  ## the paper's search experiments: the suite's paper preset (l1, l2, compare at 1.0 m; 20 seeds) -> out/search/
	$(THROWING) suite --preset paper --seeds 20 --data $(SUITE_DATA) --out-dir $(OUT)/search

# The suite's dataset: the paper-scale one where it was made, else the default one.
SUITE_DATA = $(if $(wildcard $(OUT)/data_paper.npz),$(OUT)/data_paper.npz,$(OUT)/data.npz)
SUITE_SEEDS ?= 20
SUITE_MUJOCO_SEEDS ?= 3
SUITE_ARGS ?=

suite: install $(OUT)/data.npz  ## every search method on every battery cell, 20 seeds, analytic backend (resumable) -> reports/SUITE.md
	$(THROWING) suite --seeds $(SUITE_SEEDS) --backend analytic --data $(SUITE_DATA) --out-dir $(OUT)/suite \
	  --report reports/SUITE.md $(SUITE_ARGS)

suite-mujoco: install $(OUT)/data.npz  ## the same with MuJoCo in the loop, 3 seeds (SUITE_MUJOCO_SEEDS; resumable) -> reports/SUITE_mujoco.md
	$(THROWING) suite --seeds $(SUITE_MUJOCO_SEEDS) --backend mujoco --data $(SUITE_DATA) --out-dir $(OUT)/suite-mujoco \
	  --report reports/SUITE_mujoco.md $(SUITE_ARGS)

# The clutter battery (throwing/situations/clutter): the methods that the suite compares there.
CLUTTER_METHODS ?= latent-{default} latent-{default}-refine3 gradient-{default} random-{default} action-centre \
  action-ipop dataset-refine3 dataset-cma
CLUTTER_MUJOCO_METHODS ?= latent-{default} gradient-{default} action-centre dataset-cma

suite-clutter: install $(OUT)/data_paper.npz  ## the search methods on the clutter battery, 20 seeds, analytic (resumable) -> reports/SUITE_clutter.md
	$(THROWING) suite --situations clutter --seeds $(SUITE_SEEDS) --backend analytic --data $(OUT)/data_paper.npz \
	  --generators $(DEFAULT_GENERATOR) --methods $(CLUTTER_METHODS) --out-dir $(OUT)/suite-clutter \
	  --report reports/SUITE_clutter.md --figures figures/suite-clutter-analytic $(SUITE_ARGS)

suite-clutter-mujoco: install $(OUT)/data_paper.npz  ## the same with MuJoCo (solids as geoms) in the loop, 3 seeds (resumable) -> reports/SUITE_clutter_mujoco.md
	$(THROWING) suite --situations clutter --seeds $(SUITE_MUJOCO_SEEDS) --backend mujoco --data $(OUT)/data_paper.npz \
	  --generators $(DEFAULT_GENERATOR) --methods $(CLUTTER_MUJOCO_METHODS) --out-dir $(OUT)/suite-clutter-mujoco \
	  --report reports/SUITE_clutter_mujoco.md --figures figures/suite-clutter-mujoco $(SUITE_ARGS)

# Random rooms (throwing rooms; docs/rooms.md): the shipped splits, certified by the offline solver.
ROOM_WORKERS ?= 2
rooms: install $(OUT)/data_paper.npz  ## certify rooms-dev and rooms-test (resumable; hours on 2 cores) and install them in throwing/situations/
	$(THROWING) rooms certify --split rooms-dev --out-dir $(OUT)/rooms --workers $(ROOM_WORKERS) --install
	$(THROWING) rooms certify --split rooms-test --out-dir $(OUT)/rooms --workers $(ROOM_WORKERS) --install

# The methods on the rooms: the default planner, the paper's latent CMA-ES and every baseline.
ROOM_METHODS ?= plan-{default} latent-{default} dataset-cma action-centre random-{default} dataset-refine3
ROOM_MUJOCO_METHODS ?= plan-{default} latent-{default} action-centre dataset-cma
#: Seeds of the planner on every room of rooms-test, and of every method on the first ROOM_METHOD_ROOMS rooms
#: (the issue's full measure: ROOM_PLAN_SEEDS=20 ROOM_METHOD_SEEDS=20 ROOM_METHOD_ROOMS=200).
ROOM_PLAN_SEEDS ?= 3
ROOM_METHOD_SEEDS ?= 1
ROOM_METHOD_ROOMS ?= 40
#: The first N rooms of rooms-test (names sorted: draw order).
room_cells = $$(ls throwing/situations/rooms-test/*.toml | head -$(1) | xargs -n1 basename | sed 's/\.toml$$//')

suite-rooms-plan: install $(OUT)/data_paper.npz  ## the default planner on every room of rooms-test, ROOM_PLAN_SEEDS seeds (resumable) -> reports/SUITE_rooms.md
	$(THROWING) suite --situations rooms-test --seeds $(ROOM_PLAN_SEEDS) --backend analytic --data $(OUT)/data_paper.npz \
	  --generators $(DEFAULT_GENERATOR) --methods 'plan-{default}' --out-dir $(OUT)/suite-rooms \
	  --report reports/SUITE_rooms.md --figures figures/suite-rooms-plan $(SUITE_ARGS)

suite-rooms-methods: install $(OUT)/data_paper.npz  ## every method on the first ROOM_METHOD_ROOMS rooms of rooms-test, ROOM_METHOD_SEEDS seeds -> reports/SUITE_rooms_methods.md
	$(THROWING) suite --situations rooms-test --cells $(call room_cells,$(ROOM_METHOD_ROOMS)) --seeds $(ROOM_METHOD_SEEDS) \
	  --backend analytic --data $(OUT)/data_paper.npz --generators $(DEFAULT_GENERATOR) --methods $(ROOM_METHODS) \
	  --out-dir $(OUT)/suite-rooms --report reports/SUITE_rooms_methods.md --figures figures/suite-rooms-methods $(SUITE_ARGS)

suite-rooms-mujoco: install $(OUT)/data_paper.npz  ## the methods with MuJoCo in the loop, 40 rooms, 3 seeds (resumable) -> reports/SUITE_rooms_mujoco.md
	$(THROWING) suite --situations rooms-test --cells $(call room_cells,40) --seeds $(SUITE_MUJOCO_SEEDS) --backend mujoco \
	  --data $(OUT)/data_paper.npz --generators $(DEFAULT_GENERATOR) --methods $(ROOM_MUJOCO_METHODS) \
	  --out-dir $(OUT)/suite-rooms-mujoco --report reports/SUITE_rooms_mujoco.md --figures figures/suite-rooms-mujoco $(SUITE_ARGS)

suite-rooms: suite-rooms-plan suite-rooms-methods suite-rooms-mujoco  ## all three on rooms-test

tune: install $(OUT)/data_paper.npz  ## the planner's variants on rooms-dev (never rooms-test), 3 seeds (resumable) -> out/tune
	$(THROWING) rooms tune --seeds 3 --out-dir $(OUT)/tune

rooms-gap: install $(OUT)/data_paper.npz  ## the analytic-vs-MuJoCo gap on throws in rooms, term by term (docs/rooms.md)
	$(THROWING) rooms gap --split rooms-dev --rooms 40 --per-room 50 --data $(OUT)/data_paper.npz

clutter-table: install $(OUT)/data_paper.npz  ## witness counts of the clutter battery's cells on the stored throws (docs/clutter.md)
	$(THROWING) clutter table --data $(OUT)/data_paper.npz

# The shipped generators present (training.generators.shipped_names), for the batteries of `report`.
SHIPPED_NAMES = $$($(THROWING) generators --names)
DEFAULT_GENERATOR = $(shell $(THROWING) generators --default 2>/dev/null)

R := $(OUT)/report
report: install $(OUT)/data.npz $(OUT)/data_heldout.npz  ## quick reproduction report from the shipped generators (~5 min plus the coverage and search batteries) -> reports/REPORT.md
	@mkdir -p $(R)
	$(THROWING) config --primitives $(R)/primitives.png > /dev/null
	$(THROWING) evaluate --n 1000 --backend analytic --out-dir $(R)
	$(THROWING) evaluate --n 1000 --backend mujoco --out-dir $(R)
	cp training/checkpoints/$(DEFAULT_GENERATOR)/losses.png $(R)/losses.png
	$(THROWING) diversity-sheet --target 1.1 --n 6 --out $(R)/diversity.png
	$(THROWING) compare --data $(OUT)/data.npz --n 1000 --seed $(SEED) --out-dir $(R)/compare
	$(THROWING) suite --preset paper --seeds 20 --quiet --data $(SUITE_DATA) --out-dir $(R)/search
	$(THROWING) bench --out $(R)/bench.json
	$(THROWING) coverage --data $(OUT)/data_heldout.npz --refine-steps 0 3 --seed $(SEED) --out-dir $(R)/coverage
	@rm -rf $(R)/search_battery && mkdir -p $(R)/search_battery
	@# search-battery exits 1 when not every run solved: that is a result for the report, not a failure
	for g in $(SHIPPED_NAMES); do \
	  $(THROWING) search-battery --checkpoint $$g --seeds 20 --quiet --out $(R)/search_battery/$$g.json || { rc=$$?; [ $$rc -eq 1 ] || exit $$rc; }; \
	done
	@# the clutter battery's suites where they were run (make suite-clutter / suite-clutter-mujoco: about an hour)
	@for d in suite-clutter suite-clutter-mujoco; do \
	  if [ -f $(OUT)/$$d/suite.json ]; then mkdir -p $(R)/$$d && cp $(OUT)/$$d/suite.json $(R)/$$d/; fi; done
	$(THROWING) clutter render --out-dir $(R)/clutter-figures \
	  $$(test -d $(OUT)/suite-clutter/runs && echo --runs $(OUT)/suite-clutter/runs --methods latent-$(DEFAULT_GENERATOR))
	$(THROWING) report --inputs $(R) --out reports/REPORT.md --data $(OUT)/data.npz \
	  $$(test -f $(OUT)/data_paper.npz && echo --data-paper $(OUT)/data_paper.npz)

P := $(OUT)/reproduce
# The training config of `make reproduce`: paper (Table II) or paper-best (Table II with the ablation's
# best open choices, docs/generators.md "Ablation: the paper's losses alone"). Each has its own run folder, resumable.
PAPER_CONFIG ?= paper
RUN := $(P)/run-$(PAPER_CONFIG)
reproduce: install $(OUT)/data_heldout.npz  ## every stage at paper scale (dataset 282,500; config paper: HOURS on a CPU, resumable) -> reports/REPORT_paper.md
	@echo "make reproduce: the paper config trains 1000 epochs of 282,500 motions (about 55,000 generator steps, 276,000 critic steps);"
	@echo "  expect many hours on this 2-core CPU (about 15 min on one GPU with DEVICE=cuda). Interrupt and rerun to resume."
	@mkdir -p $(P)
	test -f $(OUT)/data_paper.npz || $(THROWING) data --size 282500 --seed $(SEED) --out $(OUT)/data_paper.npz
	$(THROWING) train --data $(OUT)/data_paper.npz --out $(RUN) --config $(PAPER_CONFIG) --seed $(SEED) \
	  --device $(or $(DEVICE),cpu) $(TRAIN_ARGS) $$(test -f $(RUN)/state.pt && echo --resume)
	$(THROWING) config --primitives $(P)/primitives.png > /dev/null
	$(THROWING) evaluate --checkpoint $(RUN) --n 1000 --backend analytic --out-dir $(P)
	$(THROWING) evaluate --checkpoint $(RUN) --n 1000 --backend mujoco --out-dir $(P)
	cp $(RUN)/losses.png $(P)/losses.png
	$(THROWING) diversity-sheet --checkpoint $(RUN) --target 1.1 --n 6 --out $(P)/diversity.png
	$(THROWING) compare --data $(OUT)/data_paper.npz --n 1000 --seed $(SEED) --out-dir $(P)/compare
	$(THROWING) suite --preset paper --seeds 20 --quiet --generators $(RUN) $(SHIPPED_NAMES) \
	  --data $(OUT)/data_paper.npz --out-dir $(P)/search
	$(THROWING) bench --out $(P)/bench.json
	$(THROWING) coverage --checkpoint $(RUN) \
	  $$(for g in $(SHIPPED_NAMES); do echo --checkpoint $$g; done) \
	  --data $(OUT)/data_heldout.npz --refine-steps 0 3 --seed $(SEED) --out-dir $(P)/coverage
	@rm -rf $(P)/search_battery && mkdir -p $(P)/search_battery
	for g in $(RUN) $(SHIPPED_NAMES); do \
	  $(THROWING) search-battery --checkpoint $$g --seeds 20 --quiet --out $(P)/search_battery/$$(basename $$g).json \
	    || { rc=$$?; [ $$rc -eq 1 ] || exit $$rc; }; \
	done
	$(THROWING) report --inputs $(P) --out reports/REPORT_paper.md --data $(OUT)/data.npz \
	  --data-paper $(OUT)/data_paper.npz --figures figures_paper --note "Paper-scale run: the paper's dataset size and training config."

clean:  ## remove generated outputs (keeps .venv)
	rm -rf $(OUT)
