"""The manoeuvre library (issue 29): known obstacle classes as data (:mod:`.classes`), the library directory
(:mod:`.store`), its offline build (:mod:`.build`) and figures (:mod:`.figures`). Layer: above ``identify``, below
``env`` (pyproject.toml's import-linter contract)."""

from plir_twin.library.classes import Dimension, ObstacleClass, get, load_classes
from plir_twin.library.store import FORMAT, Entry, Library, model_hash, params_hash, write_entry, write_index

__all__ = ["Dimension", "ObstacleClass", "get", "load_classes", "FORMAT", "Entry", "Library", "model_hash", "params_hash",
           "write_entry", "write_index"]
