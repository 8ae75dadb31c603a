"""Files that ship with the package: the generated models, the bundled scenarios, the lab stand-in's overlay, the targets.

They are read through :mod:`importlib.resources`, so they are found the same way from a source checkout,
an editable install and a plain ``pip install .`` (in the repository they are the top-level ``models/``,
``experiments/scenarios/``, ``experiments/lab_standin/`` and ``experiments/targets/``, which ``plir_twin/data/`` links to).
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

from plir_twin.exceptions import PlirError


def data_path(*parts: str) -> Path:
    """The path of a packaged data file or folder, e.g. ``data_path("scenarios", "clamp.toml")``."""
    node = resources.files("plir_twin").joinpath("data", *parts)
    path = Path(str(node))
    if not path.exists():
        raise PlirError(f"packaged file {'/'.join(parts)} is missing from this installation ({path})")
    return path


def models_dir() -> Path:
    """The folder of the generated ``plir.xml``, ``scene.xml`` and ``README.md``."""
    return data_path("models")


def scenario_path(name: str) -> Path:
    """A bundled scenario by file name (``"clamp.toml"``); the name as it appears in the repository for reports."""
    return data_path("scenarios", name)


def scenario_label(name: str) -> str:
    """How reports name a bundled scenario: its place in the repository."""
    return f"experiments/scenarios/{name}"


def targets_path() -> Path:
    """The dissertation's published targets and hold-out checks (``experiments/targets/dissertation.toml``)."""
    return data_path("targets", "dissertation.toml")


def hidden_overlay() -> Path:
    """The lab stand-in's hidden parameter perturbation."""
    return data_path("lab_standin", "hidden.toml")
