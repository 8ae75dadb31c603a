import fcntl
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from plir_twin.exceptions import RenderError
from plir_twin.viz.render import select_backend

# MuJoCo picks its OpenGL backend when first imported: choose it (EGL, else OSMesa) before any test imports it.
try:
    select_backend()
except RenderError:
    pass  # rendering tests then fail with the message that says which backends were tried

ROOT = Path(__file__).resolve().parent.parent


def run_plir(*args, cwd=None, env=None):
    """Run the command line in a subprocess: (returncode, stdout, stderr)."""
    full_env = dict(os.environ, **(env or {}))
    proc = subprocess.run(
        [sys.executable, "-m", "plir_twin", *map(str, args)],
        capture_output=True, text=True, cwd=cwd or ROOT, env=full_env, timeout=600,
    )
    return proc.returncode, proc.stdout, proc.stderr


#: A fresh interpreter's warning filters (``python -W`` unset): what ``python -m plir_twin`` starts with.
_FRESH_FILTERS = [("default", None, DeprecationWarning, "__main__", 0), ("ignore", None, DeprecationWarning, None, 0),
                  ("ignore", None, PendingDeprecationWarning, None, 0), ("ignore", None, ImportWarning, None, 0),
                  ("ignore", None, ResourceWarning, None, 0)]


def call_plir(*args, cwd=None, env=None):
    """The command line in this process: :func:`plir_twin.apps.cli.main` as ``python -m plir_twin`` calls it
    (``raise SystemExit(main())``), stdout and stderr captured: (returncode, stdout, stderr), as :func:`run_plir`
    gives them, without a new interpreter's start (about 1.5 s of CPU: numpy, scipy, MuJoCo, matplotlib imported
    again). A warning goes to the captured stderr as a fresh interpreter would print it, not to pytest's record; an
    uncaught exception is exit status 1 with its traceback on stderr. With ``env`` (the environment is read at import,
    e.g. ``MUJOCO_GL``) it runs :func:`run_plir`: only a process shows that. The package keeps no module-level state
    between calls (tests/test_twin.py checks), so one call cannot feed the next."""
    if env:
        return run_plir(*args, cwd=cwd, env=env)
    import contextlib
    import io
    import traceback
    import warnings

    from plir_twin.apps.cli import main

    out, err = io.StringIO(), io.StringIO()
    here = os.getcwd()
    os.chdir(cwd or ROOT)
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err), warnings.catch_warnings():
            warnings.filters[:] = list(_FRESH_FILTERS)
            warnings.showwarning = lambda message, category, filename, lineno, file=None, line=None: err.write(
                warnings.formatwarning(message, category, filename, lineno, line))
            try:
                rc = main([str(a) for a in args])
            except SystemExit as exc:  # argparse's usage errors (2), --help (0)
                rc = 0 if exc.code is None else exc.code
                if not isinstance(rc, int):  # SystemExit("text"): the text on stderr, status 1
                    err.write(f"{rc}\n")
                    rc = 1
            except Exception:  # what the interpreter does with an uncaught exception
                traceback.print_exc(file=err)
                rc = 1
    finally:
        os.chdir(here)
    return rc, out.getvalue(), err.getvalue()


@pytest.fixture
def plir(request):
    """The command line: in this process (:func:`call_plir`), or in a subprocess (:func:`run_plir`) for a test marked
    ``@pytest.mark.process``; each command keeps at least one such test (a real process: its exit status, stdout and
    stderr)."""
    return run_plir if request.node.get_closest_marker("process") else call_plir


def once(tmp_path_factory, name: str, compute):
    """``compute()`` (a JSON value) computed once per test session, whichever xdist worker asks first: the others wait
    for it under a file lock and read it (pytest-xdist's documented pattern for a session-wide fixture). Kept in the
    session's base temporary folder (shared by the workers), so never carried from one ``pytest`` run to the next;
    a ``compute()`` that raises leaves nothing, and the next test to ask computes it again."""
    root = tmp_path_factory.getbasetemp()
    if os.environ.get("PYTEST_XDIST_WORKER"):
        root = root.parent  # popen-gw0, popen-gw1, ...: their parent is this session's
    path = root / f"once-{name}.json"
    with open(root / f"once-{name}.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if path.exists():
            return json.loads(path.read_text())
        value = compute()
        path.write_text(json.dumps(value))
        return value


@pytest.fixture(scope="session")
def bench_json(tmp_path_factory):
    """``plir bench --json --repeats 1`` in a real process, once per session: (returncode, stdout, stderr). Its online
    row (g) is what tests/test_bench_online.py checks: one run of clamp_auto through plir_twin.optimise.online, not two."""
    return tuple(once(tmp_path_factory, "bench", lambda: run_plir("bench", "--json", "--repeats", "1")))


class RecordingProgress:
    """A :class:`plir_twin.progress.Progress` that keeps what it is told, one dict per task started."""

    def __init__(self):
        self.tasks = []

    def start(self, total, desc=""):
        self.tasks.append({"total": total, "desc": desc, "done": 0, "updates": 0, "postfix": {}, "closed": False})

    def update(self, n=1, **postfix):
        task = self.tasks[-1]
        assert not task["closed"], "update after close"
        task["done"] += n
        task["updates"] += 1
        task["postfix"] = postfix or task["postfix"]

    def close(self):
        self.tasks[-1]["closed"] = True


#: The suite's longest tests (wall seconds of each on the 2-core machine, ``make test``'s --durations), run first so that
#: the two xdist workers (``--maxschedchunk 1``: a test at a time) take them on at the start and the suite's tail is made
#: of short tests, not of one worker still in the demo while the other idles. Only tests that share no module-scoped
#: fixture with the rest of their module (moving one would build that fixture twice); a name not collected is ignored.
SLOW_FIRST = (
    "test_render.py::test_demo_end_to_end",  # 215 s (the last idle fresh-clone run's --durations)
    "test_stability.py::test_property_stable_for_every_in_bounds_actuator_and_any_control",  # 81 s
    "test_render.py::test_reproduce_with_a_real_log_and_a_malformed_one",  # 80 s
    "test_experiments.py::test_chapter4_quick",  # 48 s
    "test_calibrate.py::test_experiment_quick",  # 37 s
    "test_reproduce.py::test_clamp_id_reproduction_clears_the_physical_clamp_and_reports_the_bound_it_reaches",  # 31 s
    "test_cli.py::test_bench_json",  # 21 s
    "test_calibrate.py::test_fit_recovers_known_parameters_from_synthetic_targets",  # 20 s
    "test_calibrate.py::test_fit_improves_the_dissertation_residual_and_flags_what_it_cannot_see",  # 19 s
    "test_avoid.py::test_avoid_cli",  # 18 s
    "test_sweep.py::test_sigkill_and_resume_lose_nothing_and_recompute_nothing",  # 17 s
    "test_experiments_design.py::test_pid_design",  # 16 s
    "test_ensemble.py::test_the_robust_clamp_experiment_quick_compares_four_optima_over_fresh_samples",  # 16 s
    "test_spacetime.py::test_the_experiment_quick_writes_its_table_figures_and_report",  # 12 s
    "test_stability.py::test_property_stable_for_every_in_bounds_geometry_mass_and_line",  # 11 s
    "test_experiments_identify.py::test_identify_lab_quick",  # 11 s
)


def pytest_collection_modifyitems(session, config, items):
    """The tests of :data:`SLOW_FIRST` first, in that order; every other test keeps its place (collection order)."""
    rank = {name: k for k, name in enumerate(SLOW_FIRST)}
    key = lambda item: rank.get(f"{item.path.name}::{item.name}", len(rank))  # noqa: E731
    items.sort(key=key)  # stable: the rest keep their order
