"""``plir avoid``: planned waypoints round the obstacles, collision and clearance checks, re-planning (Chapter 3)."""

from __future__ import annotations

import argparse
import sys

from plir_twin.apps.cli.common import clearance_lines, dumps, params_of
from plir_twin.choices import Model, values

OK = "ok"  # plir_twin.plan.avoid.OK (not imported here: the parser must not import numpy or MuJoCo)


def cmd_avoid(args) -> int:
    from plir_twin.apps.cli.optimise import _planning_scenario
    from plir_twin.plan.avoid import run_cli_summary
    from plir_twin.scenario import load as load_scenario
    from plir_twin.sim.evaluator import evaluator

    scenario = _planning_scenario(load_scenario(args.scenario))  # an [instance] of a known class: its boxes, automatic mode
    p = params_of(args)
    summary = run_cli_summary(scenario, p, evaluator(Model.FULL, p) if args.model == Model.FULL else None)
    summary["clearance_required_m"] = scenario.avoidance.clearance
    status = _avoid_status(summary)
    if args.json:
        print(dumps(summary, indent=2))
        return status
    for m in summary["manoeuvres"]:
        print(f"{m['gripper']} gripper: {m['status']}{'' if m['status'] == OK else ' (unsuccessful)'} after {m['replans']} re-plan(s); waypoints "
              + ", ".join(f"({', '.join(f'{v:.2f}' for v in w)})" for w in m["waypoints"]))
        if m["path_length_m"] is not None:
            print(f"  path {m['path_length_m']:.3f} m (A* {m['astar_length_m']:.3f} m), planned in {m['plan_s'] * 1000:.0f} ms")
        if m["duration_s"] is not None:
            print(f"  trajectory {m['duration_s']:.2f} s, J = {m['charge_C']:.2f} C")
        for line in clearance_lines(m["clearance"] or {}, scenario.avoidance.clearance):
            print(line)
        if m["collision"]:
            c = m["collision"]
            print(f"  collision at t = {c['time_s']:.2f} s: {c['part']} with {c['obstacle']} ({c['path']} path)")
        if m["message"]:
            print(f"  {m['message']}")
    return status


def _avoid_status(summary: dict) -> int:
    """3 (with the reason on stderr) when a manoeuvre is not "ok": it needs operator assistance, has no admissible
    path, or is collision-free but does not reach the clearance."""
    bad = [m for m in summary["manoeuvres"] if m["status"] != OK]
    if not bad:
        return 0
    m = bad[0]
    print(f"plir: {m['gripper']} gripper: {m['status']}" + (f": {m['message']}" if m["message"] else ""), file=sys.stderr)
    return 3


def add_avoid_parser(sub, common: argparse.ArgumentParser) -> None:
    """The ``plir avoid`` subcommand."""
    av = sub.add_parser("avoid", help="obstacle avoidance: Lazy Theta* waypoints, FCL collision checks, re-planning", parents=[common])
    av.add_argument("scenario", help="scenario file with [avoidance] mode = manual or automatic and [[obstacle]] boxes")
    av.add_argument("--model", choices=values(Model), default=Model.ID.value, help="check the commanded path (id) or also the simulated one (full)")
    av.add_argument("--json", action="store_true", help="machine-readable output")
    av.set_defaults(func=cmd_avoid)
