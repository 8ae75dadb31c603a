"""``plir simulate``: a closed-loop rollout of the solved command on the full twin, with the lab holds."""

from __future__ import annotations

import argparse

from plir_twin.apps.cli.common import clearance_json, dumps, params_of, result_lines, with_avoidance
from plir_twin.apps.cli.options import add_limits_option, hold, limits_parser, probability
from plir_twin.choices import Model, Sensors, values
from plir_twin.exceptions import UsageError


def cmd_simulate(args) -> int:
    from plir_twin.model.twin import Twin
    from plir_twin.scenario import load as load_scenario
    from plir_twin.sim.closed_loop import Options, simulate
    from plir_twin.sim.logs import LabLog
    from plir_twin.sim.solver import solve

    if args.seed < 0:
        raise UsageError(f"--seed must be >= 0, got {args.seed}")
    p = params_of(args)
    scenario = with_avoidance(load_scenario(args.scenario), p)
    twin = Twin(p, scenario.gripper)  # one Twin for the solve, the rollout and the clearance: each model compiled once
    command = solve(scenario, twin)
    options = Options(
        seed=args.seed,
        faults=args.faults,
        ideal_sensors=args.sensors == Sensors.IDEAL,
        integrator_off_at_setpoint=args.integrator_off_at_setpoint,
        pre_hold_s=args.pre_hold,
        post_hold_s=args.post_hold,
        limits=args.limits,
    )
    record = simulate(command.command, twin, options)
    summary = record.summary()
    summary["id_charge_C"] = command.charge_C
    summary["clearance"] = clearance_json(scenario, twin, command, record)
    summary["clearance_required_m"] = scenario.avoidance.clearance
    if args.out:
        for path in record.with_scene(scenario).write_outputs(args.out):
            summary.setdefault("files", []).append(str(path))
    if args.log:
        log = LabLog.from_record(record, source="plir-twin closed-loop simulation (not hardware)",
                                 meta={"seed": args.seed, "faults": args.faults, "sensors": args.sensors})
        summary.setdefault("files", []).append(str(log.write(args.log)))
    if args.json:
        print(dumps(summary, indent=2))
        return 0
    rm = summary["tracking_rmse_rad"]
    print(f"{scenario.name or scenario.source}: {record.gripper} gripper, closed loop (full twin), seed {args.seed}, "
          f"sensors {args.sensors}, faults {args.faults:g}")
    print(f"  trajectory {record.duration_s:.3f} s inside {summary['pre_hold_s']:.1f} s + {summary['post_hold_s']:.1f} s holds")
    print(f"  charge J = {record.charge_C:.3f} C over the trajectory (ID model: {command.charge_C:.3f} C); whole run {summary['charge_run_C']:.3f} C")
    print("  tracking RMSE " + ", ".join(f"{k} {v * 1000:.1f} mrad" for k, v in rm.items()))
    for line in result_lines(summary, scenario.avoidance.clearance):
        print(line)
    for path in summary.get("files", []):
        print(f"  wrote {path}")
    return 0


def add_simulate_parser(sub, common: argparse.ArgumentParser) -> None:
    """The ``plir simulate`` subcommand."""
    sim = sub.add_parser("simulate", help="closed-loop simulation of a scenario on the full twin", parents=[common, limits_parser(True)])
    sim.add_argument("scenario", help="scenario file (TOML)")
    sim.add_argument("--model", choices=values(Model, [Model.FULL]), default=Model.FULL.value, help="model (default full: the closed-loop twin)")
    sim.add_argument("--seed", type=int, default=0, help="seed of sensor noise and faults (default 0)")
    sim.add_argument("--faults", type=probability, default=0.0, metavar="P", help="probability of a dropped command packet per frame")
    sim.add_argument("--sensors", choices=values(Sensors), default=Sensors.IDEAL.value, help="ideal, or the lab's ADCs with noise (sensors.*; default ideal)")
    sim.add_argument("--integrator-off-at-setpoint", action="store_true", help="Section 6.1.1's improvement: stop integrating once the held set-point is met")
    add_limits_option(sim)
    sim.add_argument("--pre-hold", type=hold, metavar="S", help="seconds the initial angles are commanded first, 0..60 (default protocol.pre_hold)")
    sim.add_argument("--post-hold", type=hold, metavar="S", help="seconds the final angles are held after, 0..60 (default protocol.post_hold)")
    sim.add_argument("--json", action="store_true", help="machine-readable output")
    sim.add_argument("--out", metavar="DIR", help="write record.npz, summary.json and command.csv here")
    sim.add_argument("--log", metavar="FILE.csv", help="write a lab log (the CSV format of plir_twin.sim.logs)")
    sim.set_defaults(func=cmd_simulate)
