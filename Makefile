# keyworld: two commands do all set-up on a fresh machine.
#   make run    create/reuse the venv, install, `dvc repro` the default profile
#   make test   same set-up, then the linter (make lint) and the whole test suite
# Use an existing environment (e.g. one with a CUDA torch) with: make test VENV=/path/to/env
SHELL := /bin/bash
PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.kw-installed
TEST_STAMP := $(VENV)/.kw-test-installed
TORCH_VERSION ?= 2.13.0
ROBOSUITE_VERSION ?= 1.5.2
# Offscreen MuJoCo rendering on the CPU: EGL through Mesa's llvmpipe (Debian packages).
GL_PACKAGES := libegl1 libegl-mesa0 libgl1-mesa-dri libgl1
# The report's browser test (tests/report/test_site.py): Debian's headless Chromium and its WebDriver; the remote
# test's real SSH server (tests/e2e/test_remote.py): OpenSSH's sshd.
TEST_PACKAGES := chromium chromium-driver openssh-server
PYTEST_ARGS ?=

.PHONY: install test-install gl run lint test fuzz params deps paper check-metrics smoke-baseline full-dry-run docs-assets clean-venv
SMOKE_DIR ?= /tmp/kw-smoke-$(shell id -u)
DRY_DIR ?= /tmp/kw-full-dry-$(shell id -u)
ENVPATH = PATH=$(abspath $(VENV))/bin:$$PATH MUJOCO_GL=egl

# install: what the pipeline needs (make run); test-install adds the test tools (pytest, hypothesis, selenium,
# deepspeed, dvc-ssh, ruff), which make run does not wait for.
install: $(STAMP)
test-install: $(TEST_STAMP)

$(STAMP): pyproject.toml Makefile
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	@# Keep a torch the environment already has (a GPU user's own build); else the CPU build.
	@if $(PY) -c "import torch" 2>/dev/null; then \
		echo "keeping installed torch $$($(PY) -c 'import torch; print(torch.__version__)')"; \
	else \
		$(PY) -m pip install --quiet "torch==$(TORCH_VERSION)"; \
	fi
	@# Pin the torch in place so that no dependency can pull a second (CUDA) build.
	@$(PY) -c "import importlib.metadata as m; print('torch==' + m.version('torch'))" > $(VENV)/kw-constraints.txt
	$(PY) -m pip install --quiet -c $(VENV)/kw-constraints.txt -e ".[sim]"
	$(PY) -m pip install --quiet --no-deps "robosuite==$(ROBOSUITE_VERSION)"
	@# A torchvision that matches the torch is kept; one that does not import beside it is refused, with the reason.
	@$(PY) -m kw.tools.env_check
	@touch $(STAMP)

$(TEST_STAMP): $(STAMP)
	$(PY) -m pip install --quiet -c $(VENV)/kw-constraints.txt -e ".[test,sim]"
	@touch $(TEST_STAMP)

# The Mesa/EGL packages the robosuite simulator renders with; only runs that simulate with it need them.
gl:
	@dpkg -s $(GL_PACKAGES) >/dev/null 2>&1 || { apt-get update -qq && apt-get install -y -qq $(GL_PACKAGES); } || \
		{ echo "could not install $(GL_PACKAGES) (needed to render the simulator offscreen)"; exit 1; }

# GL packages only when params.yaml simulates with robosuite (not for data.source=libero or the procedural backend).
run: install
	@if $(PY) -c "import sys, yaml; p = yaml.safe_load(open('params.yaml')) or {}; \
		sys.exit(1 if p.get('data', {}).get('source') == 'libero' or \
		p.get('simulate', {}).get('backend') == 'procedural' else 0)"; then $(MAKE) --no-print-directory gl; fi
	PATH=$(abspath $(VENV))/bin:$$PATH MUJOCO_GL=egl $(VENV)/bin/dvc repro

# ruff's formatter and linter (pycodestyle errors, pyflakes, warnings; [tool.ruff] in pyproject.toml); make test
# runs it before pytest. `ruff format src stages tests benchmarks hydra_plugins` formats in place.
LINTED := src stages tests benchmarks hydra_plugins
lint: test-install
	$(ENVPATH) $(VENV)/bin/ruff format --check $(LINTED)
	$(ENVPATH) $(VENV)/bin/ruff check $(LINTED)

test: test-install gl lint
	@dpkg -s $(TEST_PACKAGES) >/dev/null 2>&1 || { apt-get update -qq && apt-get install -y -qq $(TEST_PACKAGES); } || \
		{ echo "could not install $(TEST_PACKAGES) (the report is tested in a real browser, the remote over real SSH)"; exit 1; }
	PATH=$(abspath $(VENV))/bin:$$PATH MUJOCO_GL=egl $(VENV)/bin/python -m pytest $(PYTEST_ARGS)

# The raw readers' seeded fuzz at length (make test runs 40 cases): counts of each outcome per mutation, as JSON.
FUZZ_CASES ?= 1000
fuzz: install
	$(ENVPATH) $(VENV)/bin/python tests/readers/fuzz_readers.py --cases $(FUZZ_CASES) --seed 1

# The README's pictures (docs/assets/) from the run's report: its teaser GIF and a screenshot in headless Chromium.
docs-assets: install
	@dpkg -s chromium >/dev/null 2>&1 || { apt-get update -qq && apt-get install -y -qq chromium; } || \
		{ echo "could not install chromium (it takes the report's screenshot)"; exit 1; }
	$(ENVPATH) $(VENV)/bin/kw docs-assets

# The paper's experiments (KeyWorld-10/20/40, Uniform-20, frame-to-frame) on DVC's queue, JOBS at once, and their
# report in reports/paper.
JOBS ?= 1
paper: install gl
	$(ENVPATH) $(VENV)/bin/kw paper --jobs $(JOBS)

# CI: the smoke profile's metrics against .ci/smoke_baseline.json (rules in .ci/metric_rules.yaml).
check-metrics: install
	rm -rf $(SMOKE_DIR)
	$(ENVPATH) $(VENV)/bin/kw smoke-copy $(SMOKE_DIR)
	cd $(SMOKE_DIR) && $(ENVPATH) $(abspath $(VENV))/bin/dvc repro --quiet
	$(ENVPATH) $(VENV)/bin/kw check-metrics --repo $(SMOKE_DIR) --baseline .ci/smoke_baseline.json \
		--rules .ci/metric_rules.yaml

# Refresh the committed baseline from a smoke run (after an intended change in results).
smoke-baseline: install
	rm -rf $(SMOKE_DIR)
	$(ENVPATH) $(VENV)/bin/kw smoke-copy $(SMOKE_DIR)
	cd $(SMOKE_DIR) && $(ENVPATH) $(abspath $(VENV))/bin/dvc repro --quiet
	cp $(SMOKE_DIR)/metrics/eval.json .ci/smoke_baseline.json

# The full profile's code path at toy widths, 144x256 frames, random weights in the real layouts, every stage once
# (a couple of minutes on 2 CPU cores; on a GPU machine the same stages run on CUDA). tests/e2e/test_full_dry_run.py
# runs the same in `make test`.
full-dry-run: install
	rm -rf "$(DRY_DIR)"
	$(ENVPATH) $(VENV)/bin/kw smoke-copy --profile full_dry "$(DRY_DIR)"
	cd "$(DRY_DIR)" && $(ENVPATH) $(abspath $(VENV))/bin/kw dry-weights && \
		$(ENVPATH) $(abspath $(VENV))/bin/dvc repro && $(ENVPATH) $(abspath $(VENV))/bin/dvc status

# Recompose params.yaml from conf/ (hydra); `dvc exp run -S ...` does this itself.
params: install
	$(VENV)/bin/kw params --output params.yaml

# Rewrite dvc.yaml's code deps from each stage script's import closure (after adding or removing an import).
deps: install
	$(VENV)/bin/kw deps

clean-venv:
	rm -rf $(VENV)
