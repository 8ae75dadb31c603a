# Quick start: `make demo` (the main job) and `make test`. Both create .venv if it is missing.
# Also: `make test-fast` (the edit loop), `make docs` (the documentation site in build/site).
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test test-fast docs install models docs-commands clean compare

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip

# pip installs without byte-compiling (--no-compile), and the packages' .pyc are then compiled by compileall on every
# core (-j 0) while the vectorised ID model's numba kernels compile on another into their on-disk cache (about 15-30 s
# of one core; plir_twin/sim/batch_dynamics.warm), so that the test suite's two workers and the demo load them instead
# of each compiling them: the same .pyc and the same cache as one pip install then warm() one after the other, in about
# half the wall time of those two steps on two cores. -qq: compileall, like pip, says nothing of a file it cannot compile
# (a package's Python 2 templates); a real failure is the import's, later. plir_twin's own .pyc too (0.3 s of CPU): where
# PYTHONDONTWRITEBYTECODE is set, as on the shared machine, no process would keep them, and each of the test suite's
# `python -m plir_twin` and experiments processes compiled the package's modules again (about 0.15 s of CPU each); a
# .pyc older than its source is not used (Python compares the times), so editing the code leaves nothing stale. -x: not
# the packages' own test suites (a fifth of their source, never imported here), pip, setuptools and Cython (python-fcl's
# build-time need): 34 s of CPU for the compile where it was 46 s.
$(STAMP): pyproject.toml | $(BIN)/python
	$(BIN)/python -m pip install --quiet --no-compile -e '.[test]'
	$(BIN)/python -m compileall -qq -j 0 -x '/(tests|pip|setuptools|Cython|pyximport)/' plir_twin "$$($(BIN)/python -c 'import sysconfig; print(sysconfig.get_paths()["purelib"])')" & \
	  $(BIN)/python -c "from plir_twin.sim.batch_dynamics import warm; warm()"; warmed=$$?; wait; exit $$warmed
	touch $(STAMP)

install: $(STAMP)

demo: $(STAMP)
	$(BIN)/plir demo

# every test by name as it runs (PASSED/FAILED, the percentage done), on both cores (pytest-xdist, handed out one at a time,
# the longest first: tests/conftest.py SLOW_FIRST, so the run does not end on one worker alone), then the 20 slowest
test: $(STAMP)
	$(BIN)/ruff check plir_twin tests experiments benchmarks
	$(BIN)/lint-imports
	$(BIN)/python -m pytest -v -n 2 --maxschedchunk 1 --durations=20

# The edit loop: the unit tests of the core, model, trajectory, ID model, control, planning geometry and docs modules,
# on both cores (pytest-xdist), less their slowest few (the workspace-wide IK and statics sweeps, the landscape run, the
# automatic clamp's batched ID model, the README's CLI runs: about 100 s of the 2-core machine's time together). The
# closed-loop, optimiser, CLI and rendering tests, and those, are left to `make test`.
FAST_TESTS := test_frames test_io test_params test_scenario test_record test_progress test_trajectory test_kinematics \
  test_model test_dynamics test_batch_dynamics test_solver test_control test_collision test_planning test_logs \
  test_identify_core test_parser_edges test_cli_wording test_cli_docs test_layout test_readme test_readme_api test_docs
FAST_SKIP := round_trip_over_the_workspace or within_limits_over_the_workspace or landscape_is_silent or clamp_auto \
  or readme_s_closed_loop or plir_solve_prints
test-fast: $(STAMP)
	$(BIN)/ruff check plir_twin tests experiments benchmarks
	$(BIN)/python -m pytest -q -n 2 -k 'not ($(FAST_SKIP))' $(FAST_TESTS:%=tests/%.py)

# The documentation site (docs/, mkdocs.yml) in build/site; --strict: a broken link or a page left out of the nav fails
# it. mkdocs is in the test extra (tests/test_docs.py builds the site too); pip install '.[docs]' brings it alone.
docs: $(STAMP)
	NO_MKDOCS_2_WARNING=1 $(BIN)/mkdocs build --strict

models: $(STAMP)
	$(BIN)/python -m plir_twin.model --write

# docs/commands.md, the command reference, from the argparse parsers (tests/test_cli_docs.py fails when it is stale)
docs-commands: $(STAMP)
	$(BIN)/python -m plir_twin.apps.cli.docs

# The Drake peer comparison (benchmarks/drake_compare.py, issue 16): its own venv, since drake 1.58's wheels need
# Python >= 3.12. Never needed by demo or test. CASE=all adds the demo's planned front and rear manoeuvres.
COMPARE_VENV := .venv-compare
CASE ?= clamp

# the first Python >= 3.12: python3.12 or python3.13 on PATH, else pyenv's oldest 3.12+ (drake 1.58 was tried on 3.12; expanded only by make compare)
COMPARE_PY = $(shell for c in python3.12 python3.13; do \
  if $$c -c 'import sys; sys.exit(sys.version_info < (3, 12))' >/dev/null 2>&1; then command -v $$c; exit 0; fi; done; \
  v=$$(pyenv versions --bare 2>/dev/null | grep -E '^3[.]1[2-9][.][0-9]+$$' | head -1); \
  if [ -n "$$v" ]; then echo "$$(pyenv root)/versions/$$v/bin/python3"; fi)

$(COMPARE_VENV)/.installed: pyproject.toml
	$(if $(COMPARE_PY),,$(error make compare: no Python >= 3.12 found: tried python3.12 and python3.13 on PATH and pyenv; drake 1.58 needs one))
	$(COMPARE_PY) -m venv $(COMPARE_VENV)
	$(COMPARE_VENV)/bin/python -m pip install --quiet --upgrade pip
	$(COMPARE_VENV)/bin/python -m pip install --quiet -e '.[compare]'
	touch $@

compare: $(COMPARE_VENV)/.installed
	$(COMPARE_VENV)/bin/python benchmarks/drake_compare.py --case $(CASE)

clean:
	rm -rf $(VENV) $(COMPARE_VENV) renders/demo .pytest_cache build/site
