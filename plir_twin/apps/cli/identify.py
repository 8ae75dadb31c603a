"""``plir identify``: fit the twin's parameters to lab logs."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from plir_twin.apps.cli.common import bar, dumps
from plir_twin.apps.cli.options import assignments, at_least_one, bound, finite, nonnegative, work_parser
from plir_twin.choices import Sensors, values
from plir_twin.exceptions import UsageError

#: plir_twin.identify.fit.SOLVERS (not imported here: the parser must not import numpy or MuJoCo)
IDENTIFY_SOLVERS = ("least_squares", "pattern")
IDENTIFY_DEFAULT_SOLVER = "pattern"  # plir_twin.identify.fit.DEFAULT_SOLVER


def _identify_base(args):
    """The parameters a fit starts from: the global ``--params`` overlay, then ``--base`` over it. A ``--params``
    that names parameters instead of a file is the old spelling of ``--fit``: said so in one line."""
    from plir_twin.params import NAMES, load

    given = getattr(args, "params", None)
    if given and not Path(given).exists() and all(n.strip() in NAMES for n in given.split(",") if n.strip()):
        raise UsageError(f"--params takes a parameter overlay FILE, and {given!r} is no file: name the parameters to fit with "
                         f"--fit {given}")
    base = load(given)
    return base.with_overlay(args.base) if args.base else base


def _identify_figures(args, logs, best, base, out: Path) -> list:
    """Measured vs simulated before and after the fit, one figure per log."""
    from plir_twin.identify.fit import fit_figure, simulated_signals
    from plir_twin.viz.plots import save_figure

    note = "logs: " + "; ".join(sorted({lg.source for lg in logs}))
    before = simulated_signals(logs, base.replace(best.start), args.sensors, args.integrator_off_at_setpoint, args.replay_spikes)
    after = simulated_signals(logs, base.replace(best.estimates), args.sensors, args.integrator_off_at_setpoint, args.replay_spikes)
    return [save_figure(fit_figure(lg, b, a, f"identification fit: {Path(args.logs[k]).name}", note), out / f"fit_{k}_{Path(args.logs[k]).stem}.png")
            for k, (lg, b, a) in enumerate(zip(logs, before, after))]


def cmd_identify(args) -> int:
    from plir_twin.identify.fit import identify_multistart, report_markdown
    from plir_twin.io import write_json_atomic, write_text_atomic
    from plir_twin.sim.logs import read as read_log

    if args.seed < 0:
        raise UsageError(f"--seed must be >= 0, got {args.seed}")
    at_least_one(starts=args.starts, workers=args.workers, max_iterations=args.max_iterations)
    if args.scheduler is not None:
        from plir_twin.optimise.sweep import check_scheduler

        check_scheduler(args.scheduler)
    names = [n for n in (args.fit or "").split(",") if n.strip()]
    start = assignments(args.start, "start", finite)
    bounds = assignments(args.bounds, "bounds", bound)
    base = _identify_base(args)
    logs = [read_log(path) for path in args.logs]
    best, runs = identify_multistart(
        logs, names, starts=args.starts, seed=args.seed, workers=args.workers, scheduler=args.scheduler, base=base,
        start=start, bounds=bounds, sensors=args.sensors, current_cutoff_hz=args.cutoff or None,
        integrator_off_at_setpoint=args.integrator_off_at_setpoint, max_iterations=args.max_iterations,
        log_names=[str(p) for p in args.logs], replay_spikes_A=args.replay_spikes, progress=bar(quiet=args.json), solver=args.solver,
    )
    doc = best.to_json()
    doc["overlay_files"] = [f for f in (getattr(args, "params", None), args.base) if f]
    doc["starts"] = [{"start": r.start, "estimates": r.estimates, "cost": r.cost} for r in runs]
    out = Path(args.out)
    model = getattr(args, "params", None)  # the model's overlay is kept in identified.toml, --base (the test's settings) is not
    carry = [n for n, src in best.base_sources.items() if model and src == str(model)]
    files = [write_text_atomic(out / "identified.toml", best.overlay("Overlay for --params, written by plir identify"
                                                                      + "".join(f" (started from {f})" for f in doc["overlay_files"]), carry))]
    files += _identify_figures(args, logs, best, base, out)
    note = "logs: " + "; ".join(sorted({lg.source for lg in logs}))
    files.append(write_text_atomic(out / "report.md", report_markdown(best) + f"\nData: {note}\n"))
    doc["files"] = [str(f) for f in files]
    files.append(write_json_atomic(out / "identification.json", doc))
    for warning in best.warnings:  # once everything is written: a failure above stays one line on stderr
        print(f"plir: warning: {warning}", file=sys.stderr)
    if args.json:
        print(dumps(doc, indent=2))
        return 0
    print(f"identified {len(best.names)} parameters from {len(logs)} logs ({best.solver}): {best.rollouts} rollouts, {best.wall_s:.1f} s")
    for n in best.names:
        lo, hi = best.ci95[n]
        flag = "" if best.identifiable[n] else f"  NOT IDENTIFIABLE: {best.notes[n]}"
        print(f"  {n} = {best.estimates[n]:.6g}  (start {best.start[n]:.6g}; 95% [{lo:.6g}, {hi:.6g}]){flag}")
    print("  residual RMS " + ", ".join(f"{k} {v:.3g}" for k, v in best.residual_rms.items()))
    for f in files:
        print(f"  wrote {f}")
    return 0


def add_identify_parser(sub, common: argparse.ArgumentParser) -> None:
    """The ``plir identify`` subcommand (``--params FILE``: the overlay the fit starts from, as for every command)."""
    idf = sub.add_parser("identify", help="fit twin parameters to lab logs (least squares on batched closed-loop rollouts)",
                         parents=[common, work_parser("starts")])
    idf.add_argument("logs", nargs="+", metavar="LOG.csv", help="lab logs (plir_twin.sim.logs format)")
    idf.add_argument("--fit", required=True, metavar="NAME[,NAME...]", help="parameters to fit, e.g. rear_arm.static_friction,core.backlash")
    idf.add_argument("--base", metavar="FILE", help="an overlay applied over --params for the fit only, e.g. the break-away test's "
                     "controller (identified.toml keeps --params' values, names --base's)")
    idf.add_argument("--solver", choices=IDENTIFY_SOLVERS, default=IDENTIFY_DEFAULT_SOLVER,
                     help=f"least_squares (scipy's trust-region reflective, soft-L1) or pattern (batched compass search); default {IDENTIFY_DEFAULT_SOLVER}")
    idf.add_argument("--start", action="append", metavar="NAME=VALUE", help="start value of a parameter (repeatable)")
    idf.add_argument("--bounds", action="append", metavar="NAME=LOW:HIGH", help="bounds of a parameter (repeatable; default start/10 .. 10 start)")
    idf.add_argument("--sensors", choices=values(Sensors), default=Sensors.IDEAL.value, help="sensor model in the simulated loop (default ideal)")
    idf.add_argument("--cutoff", type=nonnegative, default=2.0, metavar="HZ", help="low-pass of the currents before comparison (0: none; default 2 Hz)")
    idf.add_argument("--integrator-off-at-setpoint", action="store_true", help="the logs were recorded with Section 6.1.1's integrator switch-off")
    idf.add_argument("--replay-spikes", type=nonnegative, metavar="A", default=None,
                     help="replay the logs' one-frame current spikes above A amperes (dropped packets) into the simulated loop; "
                          "for logs of a soft loop such as the break-away test (plir_twin.identify.manoeuvres), not the Table A.3 loops")
    idf.add_argument("--max-iterations", type=int, default=30, metavar="N",
                     help="per start, at most N iterations: Jacobians (least_squares) or search steps (pattern) (default 30)")
    idf.add_argument("--starts", type=int, default=1, metavar="N", help="multi-start: N fits from the start and N-1 random starts (default 1)")
    idf.add_argument("--seed", type=int, default=0, help="seed of the random starts")
    idf.add_argument("--workers", type=int, default=None, metavar="N", help="local worker processes for multi-start")
    idf.add_argument("--scheduler", metavar="ADDRESS", help="Dask scheduler for multi-start (e.g. tcp://host:8786)")
    idf.add_argument("--json", action="store_true", help="print the result as JSON")
    idf.add_argument("--out", default="renders/identify", help="output folder (default renders/identify)")
    idf.set_defaults(func=cmd_identify)
