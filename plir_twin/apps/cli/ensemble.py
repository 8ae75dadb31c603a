"""``plir ensemble``: N perturbed closed-loop twins of one command and their statistics."""

from __future__ import annotations

import argparse
import sys

from plir_twin.apps.cli.common import bar, dumps, load_record, params_of, with_avoidance
from plir_twin.apps.cli.options import at_least_one, limits_parser, work_parser
from plir_twin.exceptions import UsageError


def _ensemble_input(args, p):
    """The command an ensemble plays (a scenario's, solved as plir simulate does, or a record's) and the obstacles
    and clearance it is checked against (the scenario's; a record's from --scenario)."""
    from plir_twin.scenario import load as load_scenario

    if args.input.endswith(".npz"):

        record = load_record(args.input)
        scenario = load_scenario(args.scenario) if args.scenario else None
        boxes = scenario.obstacles if scenario else ()
        return record.command, boxes, scenario.avoidance.clearance if scenario else 0.0, record.name or args.input
    if args.scenario:
        raise UsageError("--scenario goes with a RECORD.npz (a scenario file brings its own obstacles)")
    from plir_twin.sim.solver import solve

    scenario = with_avoidance(load_scenario(args.input), p)
    return solve(scenario, p).command, scenario.obstacles, scenario.avoidance.clearance, scenario.name or args.input


def cmd_ensemble(args) -> int:
    from plir_twin.optimise.distribution import read
    from plir_twin.optimise.ensemble import check_samples, run, text_lines, write_outputs

    check_samples(args.samples)
    if args.seed < 0:
        raise UsageError(f"--seed must be >= 0, got {args.seed}")
    at_least_one(workers=args.workers)
    p = params_of(args)
    dist = read(args.dist)
    command, boxes, clearance, name = _ensemble_input(args, p)
    result = run(command, dist, args.samples, args.seed, p, boxes, clearance, workers=args.workers, progress=bar(quiet=args.json), name=name)
    summary = result.summary()
    if args.out:
        summary["files"] = [str(f) for f in write_outputs(result, args.out, boxes)]
    if args.json:
        print(dumps(summary, indent=2))
        return _unacceptable(summary)
    print(f"{name}: {summary['samples']} perturbed twins from {args.dist} (seed {args.seed}; sensors {dist.sensors}, faults "
          f"{dist.faults:g}); {summary['unstable']} unstable; {summary['wall_s']:.1f} s on {summary['workers']} worker(s)")
    for line in text_lines(summary) + tracking_lines(summary):  # every risk figure, the ranking with its intervals, the conclusion
        print(line)
    for path in summary.get("files", []):
        print(f"  wrote {path}")
    print("  (simulated twins, not hardware)")
    return _unacceptable(summary)


def tracking_lines(summary: dict) -> list[str]:
    """The rest of what the JSON holds, as text: each joint's tracking RMSE and the final position error (median and
    95th percentile over the stable twins), and ``success`` with its reason."""
    rmse = [f"{j} {v['p50'] * 1000:.1f} / {v['p95'] * 1000:.1f}" for j, v in (summary.get("tracking_rmse_rad") or {}).items() if v.get("p50") is not None]
    out = ["  tracking RMSE p50 / p95 [mrad]: " + ", ".join(rmse)] if rmse else []  # none where every twin went unstable
    end = summary.get("final_error_m") or {}
    if end.get("p50") is not None:
        out.append(f"  final position error p50 / p95 [mm]: {end['p50'] * 1000:.2f} / {end['p95'] * 1000:.2f}")
    ok = summary.get("success", True)
    out.append(f"  success: a result ({summary['stable']} of {summary['samples']} twins stable); the manoeuvre's risks are the figures above"
               if ok else f"  UNSUCCESSFUL: {summary['reason']}")  # JSON success: the ensemble is a result, not the manoeuvre safe
    return out


def _unacceptable(summary: dict) -> int:
    """3 with the reason on stderr when the ensemble is no result (every twin went unstable), else 0."""
    if summary.get("success", True):
        return 0
    print(f"plir: ensemble: {summary['reason']}", file=sys.stderr)
    return 3


def add_ensemble_parser(sub, common: argparse.ArgumentParser) -> None:
    """The ``plir ensemble`` subcommand."""
    ens = sub.add_parser("ensemble", help="N perturbed closed-loop twins of one command: charge, limit, collision and clearance statistics",
                         parents=[common, limits_parser(True), work_parser("samples")])
    ens.add_argument("input", metavar="SCENARIO|RECORD", help="scenario file (TOML) or record.npz from plir solve/simulate/optimise --out")
    ens.add_argument("--dist", required=True, metavar="FILE", help="parameter distribution (TOML; identified.toml is accepted)")
    ens.add_argument("--samples", type=int, required=True, metavar="N", help="number of perturbed twins (>= 2)")
    ens.add_argument("--seed", type=int, default=0, help="seed of the samples (default 0; the same seed draws the same samples)")
    ens.add_argument("--scenario", metavar="FILE", help="for a RECORD: the scenario whose obstacles and clearance it is checked against")
    ens.add_argument("--workers", type=int, metavar="N", help="local worker processes (default: one per core)")
    ens.add_argument("--json", action="store_true", help="machine-readable output")
    ens.add_argument("--out", metavar="DIR", help="write ensemble.json, samples.csv and the figures here")
    ens.set_defaults(func=cmd_ensemble)
