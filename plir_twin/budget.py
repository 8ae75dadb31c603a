"""Work limits: how much one solve or rollout may do, checked before the work (and its memory) starts.

Limits: ``trajectory_s`` (120 s of trajectory, ``--max-duration``), ``steps`` (10^6 physics steps of one rollout,
``--max-steps``) and ``frames`` (10^5 controller frames, ``--max-frames``); a stage that would need more raises
:class:`~plir_twin.exceptions.WorkLimitError` with the number and the option. Change them for a block with
:func:`raised` or for the process with :func:`configure`. Detail: docs/library.md#work-limits-plir_twinbudget.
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
