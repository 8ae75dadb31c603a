"""One interface for every model a command can be evaluated on, and one cost rule.

An :class:`Evaluator` turns a :class:`~plir_twin.trajectory.command.Command` into a
:class:`~plir_twin.sim.record.TrajectoryRecord`, one at a time or as a batch. Two ship:

- :class:`IDModelEvaluator` (``"id"``): the dissertation's inverse-dynamics model (Section 2.4),
  the command's spline sampled at 15 ms, no protocol holds;
- :class:`ClosedLoopEvaluator` (``"full"``): the closed-loop twin (the Simulink model's
  replacement, :mod:`plir_twin.sim.closed_loop`), with the lab holds; batches run in ``mujoco.batch``.

Optimisers, sweeps, avoidance, identification and the applications take an evaluator, not a
model name; :func:`evaluator` makes one from its name (the command line's ``--model``).

:func:`cost` is the one place that says what is minimised: J (eq. 2.33) for TRO, whose time
scaling keeps every limit, and J^P (eq. 4.3) for ITO, whose interval times may break one.
"""

from __future__ import annotations

import time
from typing import Protocol, Sequence, runtime_checkable

from scipy.interpolate import BSpline

from plir_twin.choices import Method, Model, values
from plir_twin.exceptions import ScenarioError
from plir_twin.model.twin import Twin, Twins
from plir_twin.params import Params
from plir_twin.sim.closed_loop import Options, simulate, simulate_batch
from plir_twin.sim.record import TrajectoryRecord
from plir_twin.sim.solver import id_model, id_record
from plir_twin.trajectory.command import Command, as_command

METHODS = values(Method, Method.interval())  # the Nelder-Mead methods over interval times


@runtime_checkable
class Evaluator(Protocol):
    """A model that evaluates commands. ``name`` is what its records say in ``model``; ``closed_loop``
    says whether its records are rollouts of the closed loop (lab holds, measured signals)."""

    name: str
    closed_loop: bool
    params: Params
    twins: Twins  # the Twin of each configuration, built once and kept by the evaluator

    def evaluate(self, command: Command) -> TrajectoryRecord:
        """The record of one command on this model."""

    def evaluate_batch(self, commands: Sequence[Command]) -> list[TrajectoryRecord]:
        """Records of many commands (one configuration), as :meth:`evaluate` would give them."""


class IDModelEvaluator:
    """The ID model (:class:`plir_twin.sim.dynamics.IDModel`) of one parameter set."""

    name = "id"
    closed_loop = False

    def __init__(self, params: Params | Twins | None = None):
        self.twins = params if isinstance(params, Twins) else Twins(params)
        self.params = self.twins.params

    def evaluate(self, command: Command) -> TrajectoryRecord:
        t0 = time.perf_counter()
        c = as_command(command)
        ev = id_model(self.twins[c.gripper]).evaluate(c.trajectory)
        return id_record(c, ev, self.params, wall_s=time.perf_counter() - t0)

    def evaluate_batch(self, commands: Sequence[Command]) -> list[TrajectoryRecord]:
        """Every B-spline command of a gripper in one vectorised ID-model call (:meth:`IDModel.evaluate_many`; the same
        numbers as :meth:`evaluate` to round-off), joint paths one at a time; each record's ``wall_s`` its share."""
        cs = [as_command(c) for c in commands]
        out: list = [None] * len(cs)
        groups: dict[str, list[int]] = {}
        for i, c in enumerate(cs):
            if isinstance(c.trajectory, BSpline):
                groups.setdefault(c.gripper, []).append(i)
            else:
                out[i] = self.evaluate(c)
        for gripper, idx in groups.items():
            t0 = time.perf_counter()
            evs = id_model(self.twins[gripper]).evaluate_many([cs[i].trajectory for i in idx])
            share = (time.perf_counter() - t0) / len(idx)
            for i, ev in zip(idx, evs):
                out[i] = id_record(cs[i], ev, self.params, wall_s=share)
        return out

    def __repr__(self) -> str:
        return f"IDModelEvaluator({len(self.params.changed())} parameters changed)"


class ClosedLoopEvaluator:
    """The closed-loop twin of one parameter set, run with ``options`` (seed, sensors, faults, holds)."""

    name = "full"
    closed_loop = True

    def __init__(self, params: Params | Twins | None = None, options: Options = Options(), nthread: int | None = None):
        self.twins = params if isinstance(params, Twins) else Twins(params)
        self.params = self.twins.params
        self.options = options
        self.nthread = nthread

    def twin(self, command) -> Twin:
        return self.twins[as_command(command).gripper]

    def evaluate(self, command: Command) -> TrajectoryRecord:
        return simulate(command, self.twin(command), self.options)

    def evaluate_batch(self, commands: Sequence[Command]) -> list[TrajectoryRecord]:
        commands = list(commands)
        if len(commands) == 1:
            return [self.evaluate(commands[0])]
        return simulate_batch(commands, self.twin(commands[0]) if commands else self.params, self.options, nthread=self.nthread)

    def measure(self, commands: Sequence[Command], params_list: Sequence[Params] | None = None,
                options_list: Sequence[Options] | None = None) -> list[dict]:
        """What the lab would log of each rollout (``time_s``, ``theta_meas``, ``current_meas``, ``unstable``),
        without the record's bookkeeping; each rollout may have its own parameters and options (a fit's
        candidates, noise draws). Unstable candidates are flagged, not raised."""
        from plir_twin.sim.closed_loop import rollout_signals

        n = len(commands)
        ps = list(params_list) if params_list is not None else [self.twin(commands[0])] * n
        os_ = list(options_list) if options_list is not None else [self.options] * n
        return rollout_signals(list(commands), ps, os_, self.nthread)

    def __repr__(self) -> str:
        return f"ClosedLoopEvaluator({len(self.params.changed())} parameters changed, {self.options})"


#: The evaluator registry, keyed by :class:`plir_twin.choices.Model` (a str Enum: ``EVALUATORS["id"]`` works too); the
#: command line's ``--model`` choices are that registry's names (tests/test_cli_choices.py checks they agree).
EVALUATORS = {Model.ID: IDModelEvaluator, Model.FULL: ClosedLoopEvaluator}


def twin_of(model: Evaluator, gripper: str) -> Twin:
    """The Twin an evaluator keeps for ``gripper``'s configuration (a new one for an evaluator that keeps none)."""
    twins = getattr(model, "twins", None)
    return twins[gripper] if isinstance(twins, Twins) else Twin(model.params, gripper)


def evaluator(model: str | Evaluator = "id", params: Params | None = None, options: Options | None = None,
              nthread: int | None = None) -> Evaluator:
    """The evaluator named ``model`` ("id" or "full") for ``params``; an evaluator is returned as it is.
    ``options`` and ``nthread`` are the closed loop's (the ID model has neither)."""
    if not isinstance(model, str):
        return model
    cls = EVALUATORS.get(model)
    if cls is None:
        raise ScenarioError(f"model must be one of {', '.join(EVALUATORS)}, got {model!r}")
    if cls.closed_loop:
        return cls(params, options if options is not None else Options(), nthread)
    return cls(params)


def cost(record: TrajectoryRecord, method: str) -> float:
    """What an optimiser minimises: J for TRO (Section 4.1), J^P for ITO (eq. 4.3)."""
    if method == Method.TRO:
        return record.charge_C
    if method == Method.ITO:
        return record.charge_penalised_C
    raise ScenarioError(f"method must be 'tro' or 'ito', got {method!r}")
