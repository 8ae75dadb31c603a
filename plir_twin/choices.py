"""The named choices a command or a library call takes, one registry each (str-valued Enums).

Each member is a ``str`` (``Model.ID == "id"``, ``f"{Method.ITO}"`` is ``"ito"``, a member hashes as its value),
so code that compares with or looks up by the plain strings keeps working. The command line's ``choices`` are
read from these registries (as dm_control's ``suite.SUITE`` lists its tasks), never from literal lists; the
evaluator registry :data:`plir_twin.sim.evaluator.EVALUATORS` is keyed by :class:`Model`.
This module imports nothing but :mod:`enum`, so the parser can use it without loading numpy or MuJoCo.
"""

from __future__ import annotations

from enum import StrEnum


class Model(StrEnum):
    """What a command is evaluated on (Sections 2.4 and 5.1.2): the ID model or the closed-loop twin."""

    ID = "id"  #: the inverse-dynamics model at 15 ms, no holds (the dissertation's Newton-Euler model)
    FULL = "full"  #: the closed-loop twin (PID, dcmotors, friction, backlash, lab holds; the Simulink model's replacement)


class Method(StrEnum):
    """How the interval times (and waypoints) are optimised (Chapter 4, issue 16)."""

    TRO = "tro"  #: time ratio optimisation, cost J (Section 4.1)
    ITO = "ito"  #: interval time optimisation, cost J^P (Section 4.2, eq. 4.3)
    SPACETIME = "spacetime"  #: intermediate waypoints and interval times with CMA-ES (plir_twin.optimise.spacetime)

    @classmethod
    def interval(cls) -> tuple[Method, ...]:
        """The Nelder-Mead methods over interval times alone (what a landscape enumerates)."""
        return (cls.TRO, cls.ITO)


class Gripper(StrEnum):
    """The detached gripper: the configuration of a manoeuvre (Section 3.2.1)."""

    FRONT = "front"  #: the front gripper moves, the rear one holds the line
    REAR = "rear"  #: the rear gripper moves (the rear frame, plir_twin.frames)


class Sensors(StrEnum):
    """The closed loop's sensors (Section 5.3.2)."""

    IDEAL = "ideal"  #: exact angles and currents
    LAB = "lab"  #: the lab's 10-bit ADCs with noise (sensors.* parameters)


class Limits(StrEnum):
    """Which check gives a closed-loop record's limit ratios and J^P penalties (Sections 5.1.2.3-5.1.2.5)."""

    SIMULATED = "simulated"  #: the rollout's own torque, speed and currents
    COMMAND = "command"  #: the ID model's check of the command (the dissertation's flow for its Simulink ITO)


def values(registry: type[StrEnum], members=None) -> tuple[str, ...]:
    """The plain string values of a registry's members (all, or ``members``), in declaration order, for argparse's ``choices``."""
    return tuple(m.value for m in (registry if members is None else members))


__all__ = ["Model", "Method", "Gripper", "Sensors", "Limits", "values"]
