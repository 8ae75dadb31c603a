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
