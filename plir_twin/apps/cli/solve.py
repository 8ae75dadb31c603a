"""``plir solve``: IK of the waypoints, B-spline, ID model, time scaling to the limits, charge J (eq. 2.33)."""

from __future__ import annotations

import argparse

from plir_twin.apps.cli.common import clearance_json, emit, params_of, result_lines, with_avoidance
from plir_twin.apps.cli.options import limits_parser
from plir_twin.choices import Model, values


def cmd_solve(args) -> int:
    from plir_twin.scenario import load as load_scenario
    from plir_twin.sim.solver import solve

    scenario = with_avoidance(load_scenario(args.scenario), params_of(args))
    record = solve(scenario, params_of(args))
    summary = record.summary()
    summary["clearance"] = clearance_json(scenario, params_of(args), record)
    summary["clearance_required_m"] = scenario.avoidance.clearance
    return emit(args, summary, record, scenario=scenario, lines=lambda: [
        f"{scenario.name or scenario.source}: {record.gripper} gripper, {len(record.waypoints)} waypoints, ID model",
        f"  interval times {', '.join(f'{v:.3f}' for v in summary['interval_times_s'])} s -> duration {record.duration_s:.3f} s",
        f"  charge J = {record.charge_C:.3f} C (J^P = {record.charge_penalised_C:.3f} C)",
        *result_lines(summary, scenario.avoidance.clearance),
    ])


def add_solve_parser(sub, common: argparse.ArgumentParser) -> None:
    """The ``plir solve`` subcommand."""
    solve = sub.add_parser("solve", help="solve a scenario: IK, B-spline, ID model, time scaling, charge", parents=[common, limits_parser(False)])
    solve.add_argument("scenario", help="scenario file (TOML)")
    solve.add_argument("--model", choices=values(Model, [Model.ID]), default=Model.ID.value, help="model (default id)")
    solve.add_argument("--json", action="store_true", help="machine-readable output")
    solve.add_argument("--out", metavar="DIR", help="write record.npz, summary.json and command.csv here")
    solve.set_defaults(func=cmd_solve)
