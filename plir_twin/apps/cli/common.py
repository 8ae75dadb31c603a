"""What every command uses: JSON output, the ``--params`` overlay, records, ``[avoidance]`` waypoints, clearance, exit 3."""

from __future__ import annotations

import sys

from plir_twin.exceptions import PlanningError, UnacceptableResult, UsageError


def dumps(obj, **kwargs) -> str:
    """JSON for standard output; a non-finite number is refused (OutputError naming its key), never printed as NaN/Infinity."""
    from plir_twin.io import dumps_finite

    return dumps_finite(obj, "standard output", **kwargs)


def params_of(args):
    from plir_twin.params import load

    return load(args.params)


def bar(quiet: bool = False):
    """The progress bar of a long command (tqdm on stderr; drawn only when stderr is a terminal)."""
    from plir_twin.apps.progress_bar import Bar

    return Bar(quiet=quiet)


def load_record(path):
    """A record.npz, else UsageError naming the file (exit 2)."""
    from plir_twin.sim.record import TrajectoryRecord

    try:
        return TrajectoryRecord.load(path)
    except (OSError, EOFError, ValueError, KeyError, TypeError) as exc:
        raise UsageError(f"{path}: not a record written by plir solve/simulate/optimise --out ({exc.__class__.__name__})") from None


def round_list(x, n=6):
    return [round(float(v), n) for v in x]


def emit(args, summary: dict, record, lines) -> int:
    """Write the record's files if --out, then print the JSON summary or the text lines (a callable)."""
    if getattr(args, "out", None):
        for path in record.write_outputs(args.out):
            summary.setdefault("files", []).append(str(path))
    if args.json:
        print(dumps(summary, indent=2))
        return 0
    for line in lines():
        print(line)
    for path in summary.get("files", []):
        print(f"  wrote {path}")
    return 0


def with_avoidance(scenario, params):
    """``[avoidance] mode = manual|automatic``: the planner's front (or only) manoeuvre replaces the waypoints."""
    if scenario.avoidance.mode == "off":
        return scenario
    from dataclasses import replace

    from plir_twin.plan.avoid import OK, avoid

    try:
        man = avoid(scenario, params)[0]
    except PlanningError as exc:
        raise UsageError(f"{scenario.source}: {exc}") from None
    if man.status != OK:
        c = man.collision or {}
        raise UnacceptableResult(f"{scenario.source}: {man.status} ({man.message or 'collision'}"
                         + (f"; {c.get('part')} hits {c.get('obstacle')} at t = {c.get('time_s', 0):.2f} s" if c else "") + ")")
    return replace(scenario, waypoints=man.waypoints, gripper=man.gripper, interval_times=None if scenario.interval_times is None or
                   len(scenario.interval_times) != len(man.waypoints) - 1 else scenario.interval_times)


def clearance_json(scenario, params, commanded, simulated=None) -> dict:
    """The JSON ``clearance`` of a manoeuvre (plir_twin.plan.clearance): commanded and, for a rollout, simulated."""
    from plir_twin.plan.clearance import manoeuvre_clearance

    return manoeuvre_clearance(scenario, commanded, simulated, params)


def unsuccessful(summary: dict) -> int:
    """3 (with the reason on stderr, one line) when the optimiser's result is not acceptable, else 0."""
    o = summary["optimiser"]
    if o["success"]:
        return 0
    print(f"plir: optimisation unsuccessful: {o['reason']}", file=sys.stderr)
    return 3


def warn(message: str) -> None:
    """A library's warning line (the ``log`` of plir_twin.progress): on stderr, so that --json output stays JSON."""
    print(f"plir: warning: {message}", file=sys.stderr)
