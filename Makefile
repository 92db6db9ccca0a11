# throwing-cgan: every stage is a target. `make demo` runs the main job, `make test` the tests.
# Each target installs what it needs (a local .venv with torch 2.13.0 CPU, libosmesa6).

VENV     ?= .venv
PY       := $(VENV)/bin/python
THROWING := $(VENV)/bin/throwing
OUT      ?= out
SEED     ?= 0
export MUJOCO_GL ?= osmesa

STAMP := $(VENV)/.installed

.PHONY: install sysdeps test demo data data-paper primitives compare render bench sweep model clean help

help:  ## list the targets
	@grep -E '^[a-z-]+:.*## ' $(MAKEFILE_LIST) | sed 's/:.*## /\t/' | column -t -s "$$(printf '\t')"

$(STAMP): pyproject.toml
	@test -x $(PY) || python3 -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q torch==2.13.0
	$(PY) -m pip install -q -e ".[test]"
	@touch $@

sysdeps:  ## install libosmesa6 (off-screen rendering) where missing
	@if ! ldconfig -p 2>/dev/null | grep -q libOSMesa; then \
	  echo "installing libosmesa6 (off-screen OpenGL)"; \
	  SUDO=$$( [ "$$(id -u)" = 0 ] || echo sudo ); \
	  $$SUDO apt-get update -qq && $$SUDO apt-get install -y -qq libosmesa6 >/dev/null; \
	fi

install: $(STAMP) sysdeps  ## create .venv and install the project, torch and libosmesa6

test: install  ## run the test suite
	$(PY) -m pytest

data: install  ## the default training dataset (60,000 levelled motions) -> out/data.npz
	$(THROWING) data --size 60000 --seed $(SEED) --out $(OUT)/data.npz

data-paper: install  ## the paper-scale dataset (282,500 levelled motions) -> out/data_paper.npz
	$(THROWING) data --size 282500 --seed $(SEED) --out $(OUT)/data_paper.npz

primitives: install  ## figure of the 10 motion primitives -> out/figures/primitives.png
	@mkdir -p $(OUT)/figures
	$(PY) -c "from throwing import primitives; primitives.plot('$(OUT)/figures/primitives.png')"
	@echo "wrote $(OUT)/figures/primitives.png"

$(OUT)/data.npz: | $(STAMP)
	$(THROWING) data --size 60000 --seed $(SEED) --out $@

compare: install $(OUT)/data.npz  ## analytic vs MuJoCo on 1,000 dataset throws -> out/compare/
	$(THROWING) compare --data $(OUT)/data.npz --n 1000 --seed $(SEED) --out-dir $(OUT)/compare

render: install $(OUT)/data.npz  ## snapshot sheets and videos of dataset throws at 0.85, 1.1, 1.35 m -> out/render/
	@mkdir -p $(OUT)/render
	@for x in 0.85 1.1 1.35; do \
	  $(THROWING) render $(OUT)/data.npz --near $$x --backend both --out $(OUT)/render/throw_$$x.png || exit $$?; \
	  $(THROWING) render $(OUT)/data.npz --near $$x --backend both --out $(OUT)/render/throw_$$x.mp4 || exit $$?; \
	done

model: install  ## regenerate models/*.xml from the task spec (and check they agree)
	$(PY) -m throwing.model
	$(PY) -m throwing.model --check

bench: install  ## throughput of every stage beside its baseline -> out/bench.json
	@mkdir -p $(OUT)
	$(THROWING) bench --out $(OUT)/bench.json

sweep: install  ## the geometry / weight-range measurement behind the spec's defaults
	$(PY) -m training.sweep

demo: install primitives data  ## the main job, end to end
	$(THROWING) config
	$(THROWING) simulate $(OUT)/data.npz --out $(OUT)/data_result.npz --json

clean:  ## remove generated outputs (keeps .venv)
	rm -rf $(OUT)
