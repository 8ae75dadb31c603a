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


def emit(args, summary: dict, record, lines, scenario=None) -> int:
    """Write the record's files if --out (the record holding ``scenario``'s obstacles, so a video of it draws them), then
    print the JSON summary or the text lines (a callable)."""
    if getattr(args, "out", None):
        for path in (record.with_scene(scenario) if scenario is not None else record).write_outputs(args.out):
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

    from plir_twin.plan.avoid import OK, SHORT, avoid

    try:
        man = avoid(scenario, params)[0]
    except PlanningError as exc:
        raise UsageError(f"{scenario.source}: {exc}") from None
    if man.status not in (OK, SHORT):  # a plan short of the clearance is solved, and its text and JSON say so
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


def _mm(v: float) -> str:
    return f"{v * 1000:.1f} mm"


def clearance_lines(clearance: dict, required_m: float) -> list[str]:
    """One line per path of a JSON ``clearance`` (commanded, simulated): the robot's distance from the boxes (negative:
    a collision) with what was required and whether it was kept, and its distance from the line (negative: a strike)."""
    out = []
    for path, v in clearance.items():
        if v["distance_m"] is None:
            boxes = "no obstacle"
        else:
            d = v["distance_m"]
            kept = "kept" if d >= required_m else ("NOT KEPT: COLLISION" if d < 0 else "NOT KEPT")
            boxes = f"{_mm(d)} ({v['part']} to {v['obstacle']} at {v['time_s']:.2f} s), {required_m * 1000:.0f} mm required: {kept}"
        line = v.get("line") or {}
        if line.get("distance_m") is not None:
            strike = ": STRIKES THE LINE" if line["distance_m"] < 0 else ""
            boxes += f"; line {_mm(line['distance_m'])} ({line['part']} at {line['time_s']:.2f} s){strike}"
        out.append(f"  clearance, {path} path: {boxes}")
    return out


def limit_lines(summary: dict) -> list[str]:
    """Every limit ratio of a record's JSON (torque, speed, current; the simulated rollout's own beside the command's
    check with ``--limits command``), which is broken (ratio above 1), and the binding limit; a speed ratio at
    :data:`~plir_twin.sim.dynamics.SPEED_RATIO_ABOVE_STALL` reads "speed above stall current"."""
    from plir_twin.optimise.guard import LIMIT_TOL
    from plir_twin.sim.dynamics import above_stall_current

    def ratios(d: dict) -> str:
        broken = [k for k, v in d.items() if v > 1.0 + LIMIT_TOL]
        stall = above_stall_current(d)  # the speed "ratio" is then the cap, not a number to print
        shown = ", ".join("speed above stall current" if k == "speed" and stall else f"{k} {v:.3f}" for k, v in d.items())
        return shown + ("; broken: " + ", ".join(broken) if broken else "; none broken")

    checked = " (checked on the command, ID model)" if summary.get("limits") == "command" else ""
    out = [f"  limit ratios{checked}: {ratios(summary['limit_ratio'])}; binding: {summary['binding_limit']}"]
    if summary.get("limits") == "command":
        out.append(f"  the simulated rollout's own limit ratios: {ratios(summary['simulated_limit_ratio'])}")
    return out


def result_lines(summary: dict, required_m: float) -> list[str]:
    """What a record's JSON says about the result, as text: every limit ratio, each path's clearance, and whether any
    path collides with an obstacle or strikes the line (``required_m``: the scenario's ``[avoidance] clearance``)."""
    paths = summary.get("clearance") or {}
    hits = [p for p, v in paths.items() if v["distance_m"] is not None and v["distance_m"] < 0]
    strikes = [p for p, v in paths.items() if (v.get("line") or {}).get("distance_m") is not None and v["line"]["distance_m"] < 0]
    boxes = any(v["distance_m"] is not None for v in paths.values())
    struck = "; the " + " and ".join(strikes) + " path strikes the line" if strikes else ""
    if boxes:
        verdict = ("collision on the " + " and ".join(hits) + " path" if hits else "no collision with the obstacles") + struck
    else:  # not "no obstacle" again under "clearance, ... path: no obstacle": what it means for a collision
        verdict = "no obstacle in the scenario" + struck if strikes else "no collision (no obstacle in the scenario; the line not struck)"
    return [*limit_lines(summary), *clearance_lines(paths, required_m), f"  {verdict}"]
