"""Library code reports through plir_twin.progress and never prints; the command line's tqdm bar draws
only on a terminal."""

import ast
import io
import json
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import ROOT, RecordingProgress

from plir_twin.progress import NULL, Progress, task

PACKAGE = ROOT / "plir_twin"
# The command lines' own output: the plir command and the package's python -m entry points.
OWN_OUTPUT = set((PACKAGE / "apps" / "cli").glob("*.py")) | set(PACKAGE.rglob("__main__.py"))


def _prints(path: Path) -> list[int]:
    """Lines that call print or pass it around (``log=print``)."""
    tree = ast.parse(path.read_text(), str(path))
    return [n.lineno for n in ast.walk(tree) if isinstance(n, ast.Name) and n.id == "print" and isinstance(n.ctx, ast.Load)]


def test_library_code_never_prints():
    """No print() call, and no print passed on as a default (``log=print``), outside the command lines."""
    files = sorted(set(PACKAGE.rglob("*.py")) - OWN_OUTPUT)
    assert len(files) > 30 and PACKAGE / "optimise" / "sweep.py" in files and PACKAGE / "apps" / "demo.py" in files
    found = {str(f.relative_to(ROOT)): lines for f in files if (lines := _prints(f))}
    assert found == {}


def test_the_scan_finds_prints(tmp_path):
    f = tmp_path / "m.py"
    f.write_text("import sys\n\ndef f(log=print):\n    print('x', file=sys.stderr)\n")
    assert _prints(f) == [3, 4]
    assert _prints(PACKAGE / "apps" / "cli" / "simulate.py")  # the command line prints: excluded, not missed


def test_null_progress_and_task_close_on_error():
    assert isinstance(NULL, Progress)
    with task(None, 3, "x") as p:
        assert p is NULL
        p.update(2, best=1.0)
    rec = RecordingProgress()
    with pytest.raises(RuntimeError):
        with task(rec, 5, "steps") as p:
            p.update()
            raise RuntimeError("boom")
    assert rec.tasks == [{"total": 5, "desc": "steps", "done": 1, "updates": 1, "postfix": {}, "closed": True}]


class _Terminal(io.StringIO):
    def isatty(self):
        return True


def test_bar_draws_count_eta_and_postfix_on_a_terminal_only():
    from plir_twin.apps.progress_bar import Bar

    term = _Terminal()
    bar = Bar(stream=term)
    bar.start(3, "landscape points")
    for k in range(3):
        bar.update(best_cost_C=1.5 - k)
    bar.close()
    text = term.getvalue()
    assert "landscape points" in text and "3/3" in text and "<" in text  # elapsed<remaining: the ETA
    assert "best_cost_C=-0.5" in text
    for stream, quiet in ((io.StringIO(), False), (_Terminal(), True)):  # not a terminal; quiet (--json)
        bar = Bar(stream=stream, quiet=quiet)
        bar.start(3, "points")
        bar.update(3, best=1.0)
        bar.close()
        assert stream.getvalue() == ""


def test_landscape_is_silent_on_stderr_when_it_is_not_a_terminal(tmp_path):
    """plir landscape draws its bar on stderr only on a terminal: piped, stderr stays empty."""
    out = tmp_path / "l"
    proc = subprocess.run([sys.executable, "-m", "plir_twin", "landscape", "experiments/scenarios/tro_trajectory_1.toml",
                           "--method", "ito", "--model", "id", "--grid", "0.9:1.3:0.2", "--workers", "1", "--out", str(out)],
                          cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr == ""
    assert "global minimum" in proc.stdout
    assert len(json.loads((out / "landscape.json").read_text())["points"]) == 9
