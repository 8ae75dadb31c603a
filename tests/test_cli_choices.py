"""plir_twin.choices: the str-Enum registries, and the command line's choices read from them."""

import argparse
import json

import pytest

from plir_twin.choices import Gripper, Limits, Method, Model, Sensors, values


def _option(command: list[str], flag: str) -> argparse.Action:
    from plir_twin.apps.cli import build_parser

    parser = build_parser()
    for name in command:
        sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
        parser = sub.choices[name]
    return next(a for a in parser._actions if flag in a.option_strings)


def test_members_are_their_strings():
    assert Model.ID == "id" and Model.FULL == "full" and Method.SPACETIME == "spacetime" and Gripper.REAR == "rear"
    assert f"{Method.ITO}" == "ito" and str(Sensors.LAB) == "lab" and Method.TRO.upper() == "TRO"
    assert {"id": 1}[Model.ID] == 1 and {Model.FULL: 2}["full"] == 2  # a member hashes as its value
    assert json.dumps({Limits.COMMAND: Gripper.FRONT}) == '{"command": "front"}'
    assert Model("full") is Model.FULL
    with pytest.raises(ValueError):
        Model("rigid")


def test_registries_hold_what_exists_today():
    assert values(Model) == ("id", "full")
    assert values(Method) == ("tro", "ito", "spacetime") and values(Method, Method.interval()) == ("tro", "ito")
    assert values(Gripper) == ("front", "rear")
    assert values(Sensors) == ("ideal", "lab")
    assert values(Limits) == ("simulated", "command")


@pytest.mark.parametrize("command, flag, expected", [
    (["model", "info"], "--gripper", values(Gripper)),
    (["model", "export"], "--gripper", values(Gripper)),
    (["ik"], "--gripper", values(Gripper)),
    (["solve"], "--model", ("id",)),
    (["simulate"], "--model", ("full",)),
    (["simulate"], "--sensors", values(Sensors)),
    (["simulate"], "--limits", values(Limits)),
    (["optimise"], "--method", values(Method)),
    (["optimise"], "--model", values(Model)),
    (["landscape"], "--method", ("tro", "ito")),
    (["landscape"], "--model", values(Model)),
    (["landscape"], "--sensors", values(Sensors)),
    (["avoid"], "--model", values(Model)),
    (["identify"], "--sensors", values(Sensors)),
])
def test_the_command_lines_choices_come_from_the_registries(command, flag, expected):
    action = _option(command, flag)
    assert tuple(action.choices) == expected and action.default in expected


def test_the_evaluator_registry_is_keyed_by_the_model_registry():
    from plir_twin.sim import evaluator as ev

    assert set(ev.EVALUATORS) == set(Model) and all(isinstance(k, Model) for k in ev.EVALUATORS)
    assert isinstance(ev.evaluator("id"), ev.IDModelEvaluator) and isinstance(ev.evaluator(Model.FULL), ev.ClosedLoopEvaluator)
    assert ev.evaluator("full").name == "full" and ev.evaluator(Model.ID).name == Model.ID
    # every --model the command line offers has an evaluator
    assert set(_option(["optimise"], "--model").choices) <= set(ev.EVALUATORS)


def test_the_parser_still_loads_neither_numpy_nor_mujoco():
    import subprocess
    import sys

    code = ("import sys; from plir_twin.apps.cli import build_parser; build_parser(); "
            "print(sorted(m for m in ('numpy', 'mujoco') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"
