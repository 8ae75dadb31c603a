"""Work limits: how much one solve or rollout may do, checked before the work (and its memory) starts.

A scenario or parameter set within the physical bounds of :mod:`plir_twin.params` and
:mod:`plir_twin.scenario` can still ask for more work than any manoeuvre of the robot needs (a
two-minute trajectory on a 10 us step, a batch of long holds). Every stage that allocates per sample
or per step checks the number it would need against these limits first and raises
:class:`~plir_twin.exceptions.WorkLimitError` with that number and the option that raises the limit:

=====================  =========  ================================================================
limit                  default    what it bounds (command-line option)
=====================  =========  ================================================================
``trajectory_s``       120 s      a manoeuvre's trajectory, holds excluded: the solver's interval
                                  times and time scaling, the ID model's 15 ms samples
                                  (``--max-duration S``)
``steps``              10^6       physics steps of one closed-loop rollout, holds included
                                  (``--max-steps N``)
``frames``             10^5       controller frames of one rollout, holds included: its record
                                  (``--max-frames N``)
=====================  =========  ================================================================

No manoeuvre of the robot takes longer than a minute or two (the dissertation's take 1-5 s), and
the defaults allow a 120 s trajectory with a minute's hold either side at the 1 ms step. Change them
for one block of code with :func:`raised` (the command line does this for its options) or for the
process with :func:`configure`.
"""

from __future__ import annotations

import contextlib
import math
from dataclasses import dataclass, replace

from plir_twin.exceptions import WorkLimitError


@dataclass(frozen=True)
class Limits:
    trajectory_s: float = 120.0
    steps: int = 1_000_000
    frames: int = 100_000


DEFAULT = Limits()
_current = DEFAULT

#: What raises each limit on the command line.
OPTION = {"trajectory_s": "--max-duration", "steps": "--max-steps", "frames": "--max-frames"}


def current() -> Limits:
    return _current


def _validated(limits: Limits) -> Limits:
    for name, value in vars(limits).items():
        if not (isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value) and value > 0):
            raise WorkLimitError(f"work limit {name} must be a positive number, got {value!r}")
    return limits


def configure(**changes) -> Limits:
    """Change limits for the rest of the process (``trajectory_s=``, ``steps=``, ``frames=``); returns the old ones."""
    global _current
    old = _current
    _current = _validated(replace(_current, **{k: v for k, v in changes.items() if v is not None}))
    return old


@contextlib.contextmanager
def raised(**changes):
    """Limits changed inside a ``with`` block (``None`` leaves a limit as it is)."""
    old = configure(**changes)
    try:
        yield _current
    finally:
        configure(**vars(old))


def check_trajectory(duration_s: float, what: str) -> None:
    """Refuse a trajectory longer than the limit (or not finite) before it is sampled."""
    limit = _current.trajectory_s
    if not math.isfinite(duration_s) or duration_s > limit:
        raise WorkLimitError(
            f"{what} would last {duration_s:.6g} s, more than the {limit:g} s trajectory limit "
            f"(raise it with {OPTION['trajectory_s']} S or plir_twin.budget.raised(trajectory_s=...))"
        )


def check_rollout(steps: float, frames: float, what: str) -> None:
    """Refuse a rollout of more physics steps or controller frames than the limits, before it allocates."""
    for name, need in (("steps", steps), ("frames", frames)):
        limit = getattr(_current, name)
        if not math.isfinite(need) or need > limit:
            noun = "physics steps" if name == "steps" else "controller frames"
            raise WorkLimitError(
                f"{what} would need {need:.4g} {noun}, more than the limit of {limit:.4g} per rollout "
                f"(raise it with {OPTION[name]} N or plir_twin.budget.raised({name}=...))"
            )
