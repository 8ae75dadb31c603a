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
scaling keeps every limit, and J^P (eq. 4.3) for ITO, whose interval times may break one; on the closed loop,
with the ``"settled"`` objective (:data:`OBJECTIVES`), the settled charge (:mod:`plir_twin.sim.settle`) in J's place,
J^P's limit penalties kept. The closed-loop evaluator carries its objective and :func:`cost_on` reads it, so every
optimiser on it (TRO, ITO, spacetime; the robust evaluator over its twins) minimises the same thing.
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
from plir_twin.sim.dynamics import LIMITS
from plir_twin.sim.record import TrajectoryRecord
from plir_twin.sim.settle import settle_of
from plir_twin.sim.solver import id_model, id_record
from plir_twin.trajectory.command import Command, as_command

METHODS = values(Method, Method.interval())  # the Nelder-Mead methods over interval times
#: What a closed-loop optimiser minimises (:func:`cost`): "window", eq. 2.33's J over the command's window (J^P of eq. 4.3
#: for ITO); "settled", the settled charge (J until the robot is there and still, sim/settle.py; issue 28, item 5) with
#: the same limit penalties for ITO. The ID model tracks its command exactly (no lag, nothing after the window): "window" only.
WINDOW, SETTLED = "window", "settled"
OBJECTIVES = (WINDOW, SETTLED)


def check_objective(objective: str, closed_loop: bool = True) -> str:
    """``objective`` if it is one of :data:`OBJECTIVES` and the model can have it, else ScenarioError."""
    if objective not in OBJECTIVES:
        raise ScenarioError(f"objective must be one of {', '.join(OBJECTIVES)}, got {objective!r}")
    if objective == SETTLED and not closed_loop:
        raise ScenarioError("the settled objective needs the closed loop (model 'full'): the ID model follows its command exactly, "
                            "so nothing of its charge falls after the window")
    return objective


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
    """The closed-loop twin of one parameter set, run with ``options`` (seed, sensors, faults, holds); ``objective``
    (:data:`OBJECTIVES`): what an optimiser on it minimises (:func:`cost_on`)."""

    name = "full"
    closed_loop = True

    def __init__(self, params: Params | Twins | None = None, options: Options = Options(), nthread: int | None = None,
                 objective: str = WINDOW):
        self.twins = params if isinstance(params, Twins) else Twins(params)
        self.params = self.twins.params
        self.options = options
        self.nthread = nthread
        self.objective = check_objective(objective)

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
        return f"ClosedLoopEvaluator({len(self.params.changed())} parameters changed, {self.options}, objective {self.objective})"


#: The evaluator registry, keyed by :class:`plir_twin.choices.Model` (a str Enum: ``EVALUATORS["id"]`` works too); the
#: command line's ``--model`` choices are that registry's names (tests/test_cli_choices.py checks they agree).
EVALUATORS = {Model.ID: IDModelEvaluator, Model.FULL: ClosedLoopEvaluator}


def twin_of(model: Evaluator, gripper: str) -> Twin:
    """The Twin an evaluator keeps for ``gripper``'s configuration (a new one for an evaluator that keeps none)."""
    twins = getattr(model, "twins", None)
    return twins[gripper] if isinstance(twins, Twins) else Twin(model.params, gripper)


def evaluator(model: str | Evaluator = "id", params: Params | None = None, options: Options | None = None,
              nthread: int | None = None, objective: str = WINDOW) -> Evaluator:
    """The evaluator named ``model`` ("id" or "full") for ``params``; an evaluator is returned as it is.
    ``options``, ``nthread`` and ``objective`` (:data:`OBJECTIVES`) are the closed loop's (the ID model has none of
    them: "settled" is refused there)."""
    if not isinstance(model, str):
        return model
    cls = EVALUATORS.get(model)
    if cls is None:
        raise ScenarioError(f"model must be one of {', '.join(EVALUATORS)}, got {model!r}")
    check_objective(objective, cls.closed_loop)
    if cls.closed_loop:
        return cls(params, options if options is not None else Options(), nthread, objective)
    return cls(params)


def objective_of(model: Evaluator) -> str:
    """The objective an optimiser on ``model`` minimises (:data:`OBJECTIVES`; "window" for a model that carries none)."""
    return getattr(model, "objective", WINDOW)


def cost(record: TrajectoryRecord, method: str, objective: str = WINDOW) -> float:
    """What an optimiser minimises (C). "window": J for TRO (Section 4.1, eq. 2.33), J^P for ITO (eq. 4.3). "settled"
    (a closed-loop record): the settled charge Q_settled (``closed_loop.settle``, sim/settle.py) for TRO, and for ITO
    Q_settled plus eq. 4.3's limit penalties (``penalties_C`` torque, speed, current: J^P with Q_settled for J)."""
    if method not in (Method.TRO, Method.ITO):
        raise ScenarioError(f"method must be 'tro' or 'ito', got {method!r}")
    if check_objective(objective) == WINDOW:
        return record.charge_C if method == Method.TRO else record.charge_penalised_C
    settle = settle_of(record)
    if not settle:
        raise ScenarioError(f"the settled objective needs a closed-loop record (this one is the {record.model!r} model's)")
    q = float(settle["charge_C"])
    return q if method == Method.TRO else q + sum(float(record.penalties_C[k]) for k in LIMITS)


def cost_on(model: Evaluator, record: TrajectoryRecord, method: str) -> float:
    """What an optimiser on ``model`` minimises for ``record`` (C): the model's own rule where it has one (``cost_of``:
    the robust evaluator's statistic over its twins, each twin's cost by :func:`cost` with its objective), else
    :func:`cost` with the model's objective (:func:`objective_of`)."""
    own = getattr(model, "cost_of", None)
    return own(record, method) if own is not None else cost(record, method, objective_of(model))
