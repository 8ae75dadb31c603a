"""plir-twin: a MuJoCo digital twin of the power line inspection robot of Rowell (2012).

Public API (imported lazily, so that a rendering backend can be chosen before MuJoCo loads)::

    from plir_twin import Params, Kinematics, build_model
    k = Kinematics()                  # front configuration: rear gripper attached
    k.ik([0.0, 0.1, 0.4]).theta       # [theta0 (line rotation), theta1..theta4], rad
"""

from __future__ import annotations

import importlib

__version__ = "0.1.0"

_EXPORTS = {
    "Params": "params",
    "ACTUATORS": "params",
    "load_params": ("params", "load"),
    "build_model": "model.mjcf",
    "build_spec": "model.mjcf",
    "configuration": "model.mjcf",
    "Kinematics": "model.kinematics",
    "IKResult": "model.kinematics",
    "PlirError": "exceptions",
    "ParameterError": "exceptions",
    "ReachabilityError": "exceptions",
    "ScenarioError": "exceptions",
    "SimulationError": "exceptions",
    "LogFormatError": "exceptions",
    "RecordError": "exceptions",
    "RenderError": "exceptions",
    "PlanningError": "exceptions",
    "NoPathError": "exceptions",
    "UnacceptableResult": "exceptions",
    "WorkLimitError": "exceptions",
    "OutputError": "exceptions",
    "SweepError": "exceptions",
    "IdentificationError": "exceptions",
    "EvaluationError": "exceptions",
    "DesignError": "exceptions",
    "UsageError": "exceptions",
    "ClassError": "exceptions",
    "LibraryError": "exceptions",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    target = _EXPORTS.get(name)
    if target is None:
        raise AttributeError(f"module 'plir_twin' has no attribute {name!r}")
    module, attr = (target, name) if isinstance(target, str) else target
    return getattr(importlib.import_module(f".{module}", __name__), attr)
