"""Lazy package attributes: ``from plir_twin.sim import simulate`` imports :mod:`plir_twin.sim.closed_loop` only then."""

from __future__ import annotations

import importlib


def attach(package: str, exports: dict):
    """``(__getattr__, __all__)`` for a package whose ``exports`` map a public name to the submodule that
    defines it (or to ``(submodule, attribute)``)."""

    def __getattr__(name: str):
        target = exports.get(name)
        if target is None:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        module, attr = (target, name) if isinstance(target, str) else target
        return getattr(importlib.import_module(f"{package}.{module}"), attr)

    return __getattr__, sorted(exports)
