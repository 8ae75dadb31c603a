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


@pytest.fixture
def plir():
    return run_plir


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
