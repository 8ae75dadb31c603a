"""Argument types (finite numbers, probabilities, counts, holds) and the options several commands share (work limits, ``--limits``)."""

from __future__ import annotations

import argparse
import math

from plir_twin.choices import Limits, Model, values
from plir_twin.exceptions import UsageError


class Parser(argparse.ArgumentParser):
    def error(self, message: str):  # one line, exit 2
        raise UsageError(f"{message} (see '{self.prog} --help')")


def finite(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"must be finite, got {text!r}")
    return value


def probability(text: str) -> float:
    v = finite(text)
    if not 0.0 <= v <= 1.0:
        raise argparse.ArgumentTypeError(f"must be a probability in [0, 1], got {text!r}")
    return v


def nonnegative(text: str) -> float:
    v = finite(text)
    if v < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {text!r}")
    return v


def hold(text: str) -> float:
    """A hold in seconds, within the bounds of protocol.pre_hold / post_hold."""
    from plir_twin.params import spec

    v = nonnegative(text)
    top = spec("protocol.pre_hold").maximum
    if v > top:
        raise argparse.ArgumentTypeError(f"must be <= {top:g} s (the bound of protocol.pre_hold and post_hold), got {text!r}")
    return v


def positive(text: str) -> float:
    v = finite(text)
    if v <= 0:
        raise argparse.ArgumentTypeError(f"must be > 0, got {text!r}")
    return v


def nonnegative_int(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a whole number: {text!r}") from None
    if v < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {text!r}")
    return v


def count(text: str) -> int:
    try:
        v = int(float(text)) if "e" in text.lower() else int(text)
    except (ValueError, OverflowError):
        raise argparse.ArgumentTypeError(f"not a whole number: {text!r}") from None
    if v <= 0 or (("e" in text.lower()) and float(text) != v):
        raise argparse.ArgumentTypeError(f"must be a whole number > 0, got {text!r}")
    return v


def at_least_one(**values) -> None:
    """Counts given on the command line (--workers, --chunk, --starts, ...) must be whole numbers >= 1."""
    for name, v in values.items():
        if v is not None and v < 1:
            raise UsageError(f"--{name.replace('_', '-')} must be >= 1, got {v}")


def assignments(items, kind: str, parse) -> dict:
    out = {}
    for item in items or []:
        name, sep, value = item.partition("=")
        if not sep or not name.strip():
            raise UsageError(f"--{kind} expects NAME=VALUE, got {item!r}")
        try:
            out[name.strip()] = parse(value)
        except (ValueError, argparse.ArgumentTypeError):
            raise UsageError(f"--{kind} {item!r}: not a valid value") from None
    return out


def bound(text: str):
    lo, sep, hi = text.partition(":")
    if not sep:
        raise ValueError(text)
    return (finite(lo), finite(hi))


def limits_parser(rollouts: bool) -> argparse.ArgumentParser:
    """The work limits of plir_twin.budget as options (``rollouts``: also the closed loop's steps and frames)."""
    from plir_twin.budget import DEFAULT

    lim = argparse.ArgumentParser(add_help=False)
    group = lim.add_argument_group("work limits (checked before the work starts; a run that would exceed one exits 2)")
    group.add_argument("--max-duration", type=positive, metavar="S", dest="max_duration",
                       help=f"longest trajectory solved or time-scaled, holds excluded (default {DEFAULT.trajectory_s:g} s)")
    if rollouts:
        group.add_argument("--max-steps", type=count, metavar="N", dest="max_steps",
                           help=f"most physics steps of one closed-loop rollout, holds included (default {DEFAULT.steps:.0e})")
        group.add_argument("--max-frames", type=count, metavar="N", dest="max_frames",
                           help=f"most controller frames of one rollout, holds included (default {DEFAULT.frames:.0e})")
    return lim


#: the other work limits of plir_twin.budget as options: name -> (flag, what it bounds)
WORK_OPTIONS = {
    "render_frames": ("--max-render-frames", "most frames of one video (fps x duration)"),
    "evaluations": ("--max-evaluations", "most spacetime rollouts (population x generations, restarts included)"),
    "starts": ("--max-starts", "most identification starts"),
    "samples": ("--max-samples", "most perturbed twins of one ensemble (or of --robust)"),
    "entries": ("--max-entries", "most entries of one library build (grid points x grippers)"),
}


def work_parser(*names: str) -> argparse.ArgumentParser:
    """The named work limits of plir_twin.budget (:data:`WORK_OPTIONS`) as options."""
    from plir_twin.budget import DEFAULT

    lim = argparse.ArgumentParser(add_help=False)
    group = lim.add_argument_group("more work limits (checked before the work starts; a run that would exceed one exits 2)")
    for name in names:
        flag, what = WORK_OPTIONS[name]
        group.add_argument(flag, type=count, metavar="N", dest=f"max_{name}", help=f"{what} (default {getattr(DEFAULT, name):g})")
    return lim


LIMITS_HELP = ("which limit check gives the closed loop's limit ratios and J^P penalties: 'simulated' (default: its own "
               "simulated torque, speed and currents) or 'command' (the ID model's check of the command, the dissertation's "
               "flow for its Simulink ITO, Sections 5.1.2.3-5.1.2.5; the charge is still the closed loop's)")


def add_limits_option(parser) -> None:
    parser.add_argument("--limits", choices=values(Limits), default=Limits.SIMULATED.value, help=LIMITS_HELP)


def check_limits_option(args) -> None:
    if args.limits != Limits.SIMULATED and args.model != Model.FULL:
        raise UsageError("--limits command goes with --model full (the ID model checks the command anyway)")
    if args.limits != Limits.SIMULATED and getattr(args, "robust", None) is not None:
        raise UsageError("--limits command goes with the nominal twin: --robust judges every sample on its simulated limits")
