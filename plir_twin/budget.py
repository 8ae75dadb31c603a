"""Work limits: how much one solve or rollout may do, checked before the work (and its memory) starts.

Limits: ``trajectory_s`` (120 s of trajectory, ``--max-duration``), ``steps`` (10^6 physics steps of one rollout,
``--max-steps``), ``frames`` (10^5 controller frames, ``--max-frames``), ``render_frames`` (20 000 video frames),
``render_pixels`` (1920x1080, the off-screen framebuffer), ``evaluations`` (10^5 spacetime rollouts), ``starts`` (1000
identification starts), ``samples`` (10 000 ensemble twins), ``entries`` (1000 library entries of one build) and
``hold_s`` (60 s per hold); a stage that would need more raises :class:`~plir_twin.exceptions.WorkLimitError` with the
number and the option. Change them for a block with :func:`raised` or for the process with :func:`configure`. Detail:
docs/library.md#work-limits-plir_twinbudget.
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
    render_frames: int = 20_000
    evaluations: int = 100_000
    starts: int = 1_000
    samples: int = 10_000
    entries: int = 1_000
    hold_s: float = 60.0


DEFAULT = Limits()
_current = DEFAULT

#: What raises each limit on the command line.
OPTION = {"trajectory_s": "--max-duration", "steps": "--max-steps", "frames": "--max-frames", "render_frames": "--max-render-frames",
          "evaluations": "--max-evaluations", "starts": "--max-starts", "samples": "--max-samples", "entries": "--max-entries",
          "hold_s": "budget.raised(hold_s=S) (the command line's --pre-hold and --post-hold accept 0..60 s)"}
#: The scenes' off-screen framebuffer (plir_twin.model.mjcf: ``vis.global_.offwidth/offheight``): no video or still is larger.
FRAMEBUFFER_PX = (1920, 1080)
#: What the seed layout of :mod:`plir_twin.optimise.distribution` allows an ensemble (SEED_STRIDE - 1).
MAX_SAMPLES = 99_999


def current() -> Limits:
    return _current


def _validated(limits: Limits) -> Limits:
    for name, value in vars(limits).items():
        if not (isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value) and value > 0):
            raise WorkLimitError(f"work limit {name} must be a positive number, got {value!r}")
    return limits


def configure(**changes) -> Limits:
    """Change limits for the rest of the process (any field of :class:`Limits`: ``trajectory_s=``, ``steps=``,
    ``frames=``, ``render_frames=``, ...); returns the old ones."""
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


def _refuse(name: str, need: float, noun: str, what: str, unit: str = "N") -> None:
    limit = getattr(_current, name)
    if isinstance(need, bool) or not isinstance(need, (int, float)) or not math.isfinite(need) or need > limit:
        raise WorkLimitError(f"{what} would need {need:.4g} {noun}, more than the limit of {limit:.4g} "
                             f"(raise it with {OPTION[name]} {unit} or plir_twin.budget.raised({name}=...))")


def check_render(frames: float, width: int, height: int, what: str = "the video") -> None:
    """Refuse a video of more frames than ``render_frames`` (fps x duration) or larger than the off-screen framebuffer
    (:data:`FRAMEBUFFER_PX`, which no option raises), before its file is opened."""
    w_max, h_max = FRAMEBUFFER_PX
    for name, v, top in (("width", width, w_max), ("height", height, h_max)):
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 1 or v != int(v):
            raise WorkLimitError(f"{what}: {name} must be a whole number of pixels >= 1, got {v!r}")
        if v > top:
            raise WorkLimitError(f"{what}: {int(width)}x{int(height)} px is larger than the off-screen framebuffer of {w_max}x{h_max} px "
                                 "(the scenes' <global offwidth offheight>; --size WIDTHxHEIGHT within it)")
    _refuse("render_frames", frames, "frames", what)


def check_evaluations(population: int, generations: int, restarts: int = 0, what: str = "spacetime") -> None:
    """Refuse a spatio-temporal search of more rollouts than ``evaluations``: ``population`` x ``generations``, each IPOP
    restart doubling the population (at most the generations left, so the bound is population x 2^restarts x generations)."""
    need = float(population) * float(generations) * 2.0 ** min(max(int(restarts), 0), 64)
    _refuse("evaluations", need, f"rollouts (population {population} x {generations} generations"
            + (f", population doubled by up to {restarts} restart(s))" if restarts else ")"), what)


def check_count(name: str, n: int, what: str) -> int:
    """Refuse a count (``starts``, ``samples``) above its limit before the work: a whole number >= 1 is returned."""
    if isinstance(n, bool) or not isinstance(n, (int, float)) or not math.isfinite(n) or n != int(n) or n < 1:
        raise WorkLimitError(f"{what}: expected a whole number >= 1, got {n!r}")
    _refuse(name, n, name, what)
    return int(n)


def check_hold(value: float, what: str) -> float:
    """A lab-protocol hold (s): a finite number from 0 to ``hold_s`` (60 s), else :class:`~plir_twin.exceptions.WorkLimitError`."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value < 0:
        raise WorkLimitError(f"{what}: a hold is a finite number of seconds >= 0, got {value!r}")
    limit = _current.hold_s
    if value > limit:
        raise WorkLimitError(f"{what}: a hold of {value:.6g} s, more than the {limit:g} s limit "
                             f"(raise it with plir_twin.budget.raised(hold_s=...))")
    return float(value)
