"""Issue 28: online optimisation that pays for itself (Section 4.3.3), on the twin's closed loop.

Two parts, written to renders/online/ (metrics.json, report.md):

1. **Ranking**: for each case's planned path, ``--candidates`` interval-time vectors round the time-scaled baseline
   (uniform factors 0.8-1.5 x per-interval log-normal spread 0.15, seeded), each on the ID model, the on-board
   objective (plir_twin/optimise/onboard.py) and the closed loop; Spearman's rank correlation of each predictor (the
   ID model's J, the perfect-tracking charge, the on-board objective's J and settled charge) with the closed loop's J
   and settled charge, and the objective's median ratio to the closed loop.
2. **The online table**: ``plir optimise --online`` (plir_twin.optimise.online) on every case: plan_s, optimise_s (CPU),
   the computing charge, the baseline's and the result's closed-loop J and settled charge, the saving, the share by
   both accountings, pays, what was kept, and whether the on-board decision proved wrong.

Times are this machine's, measured under whatever load it has (``cat /proc/loadavg`` is recorded beside them).

    .venv/bin/python experiments/online.py [--quick] [--candidates N]
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
from _common import SCENARIOS, parse_args, table, write_metrics
from scipy.stats import spearmanr

from plir_twin.apps.cli.optimise import _planning_scenario
from plir_twin.io import write_text_atomic
from plir_twin.model.twin import Twins
from plir_twin.optimise.bound import scenario_bound
from plir_twin.optimise.onboard import Onboard
from plir_twin.optimise.online import _planned, online
from plir_twin.scenario import load
from plir_twin.sim.closed_loop import Options, simulate_batch
from plir_twin.sim.dynamics import tracking_charge
from plir_twin.sim.evaluator import IDModelEvaluator
from plir_twin.sim.solver import command_at

#: (key, scenario file, tuned on): the cases of the issue's acceptance; "no" marks the instances chosen after the
#: objective's settings were fixed (K_WINDOW, K_LAG_C_PER_M, the min rule of the decision, EVALUATION_S).
CASES = (
    ("clamp", "clamp.toml", "no"), ("clamp_lab", "clamp_lab.toml", "yes"), ("clamp_auto", "clamp_auto.toml", "yes"), ("trajectory_1", "tro_trajectory_1.toml", "yes"),
    ("trajectory_2", "tro_trajectory_2.toml", "yes"), ("spacer", "spacer_instance.toml", "yes"), ("damper", "damper_instance.toml", "yes"),
    ("clamp_0.20", "clamp_instance.toml", "no"), ("damper_b", "damper_instance_b.toml", "no"), ("spacer_b", "spacer_instance_b.toml", "no"),
)
QUICK_CASES = ("trajectory_2",)
NOTE = "simulated: the twin's closed loop stands in for the robot (no hardware)"


def _load() -> str:
    try:
        return " ".join(Path("/proc/loadavg").read_text().split()[:3])
    except OSError:
        return "unknown"


def _candidates(r0: np.ndarray, n: int, rng: np.random.Generator) -> list[np.ndarray]:
    out = [r0]
    for _ in range(n - 1):
        f = np.exp(rng.uniform(np.log(0.8), np.log(1.5))) * np.exp(rng.normal(0.0, 0.15, len(r0)))
        out.append(np.clip(r0 * f, 0.3, 2.0))
    return out


def ranking(key: str, scenario, twins: Twins, n: int, seed: int) -> list[dict]:
    """Part 1 (module docstring) for every pass of one case."""
    ev, rng, rows = IDModelEvaluator(twins), np.random.default_rng(seed), []
    for sc, base, _, _, _ in _planned(scenario, twins):
        if base is None:
            continue
        tw = twins[sc.gripper]
        q = base.command.waypoint_q
        recs = [ev.evaluate(command_at(sc, r, tw, q)) for r in _candidates(base.interval_times_s, n, rng)]
        ob = Onboard(tw, q[-1], sc.waypoints[-1])
        preds = [ob.predict(r) for r in recs]
        sims = simulate_batch([r.command for r in recs], tw, Options())
        cl = {"J": np.array([s.charge_C for s in sims]), "settled": np.array([s.closed_loop.settle["charge_C"] for s in sims])}
        pr = {"id_J": np.array([r.charge_C for r in recs]), "tracking": np.array([tracking_charge(r, tw.params) for r in recs]),
              "onboard_J": np.array([p.charge_C for p in preds]), "onboard_settled": np.array([p.settled_C for p in preds])}
        rho = {f"{a}_vs_{b}": float(spearmanr(pr[a], cl[b])[0]) for a in pr for b in cl}
        rows.append({"case": key, "gripper": sc.gripper, "candidates": len(recs), **rho,
                     "onboard_J_ratio": float(np.median(pr["onboard_J"] / cl["J"])),
                     "onboard_settled_ratio": float(np.median(pr["onboard_settled"] / cl["settled"]))})
    return rows


def online_rows(key: str, scenario, twins: Twins, tuned: str) -> list[dict]:
    """Part 2 (module docstring) for every pass of one case."""
    res = online(scenario, twins)
    s = res.summary()
    out = []
    for b, p in zip(s.get("passes", [s]), res.passes):
        lb = scenario_bound(p.scenario, twins[p.scenario.gripper]).charge_C  # issue 28 item 3's J_LB (perfect tracking)
        gap = None if b["baseline_charge_C"] is None else b["baseline_charge_C"] - lb
        out.append({"case": key, "tuned": tuned, "J_LB_C": lb, "achievable_share": (b["baseline_charge_C"] - b["charge_C"]) / gap if gap and
                    b["charge_C"] is not None else None, **{k: b[k] for k in (
            "gripper", "plan_s", "optimise_s", "optimise_cpu_s", "verify_s", "evaluations", "computing_charge_C", "baseline_charge_C", "charge_C",
            "baseline_settled_charge_C", "settled_charge_C", "saved_C", "computing_share", "computing_share_with_rollouts", "pays", "optimised",
            "candidate_saved_C", "candidate_share", "predicted_saved_C", "decision_wrong", "success", "reason", "note")}})
    return out


def report(rank: list[dict], rows: list[dict], load_avg: dict) -> str:
    rk = table(["case", "pass", "n", "ID J", "tracking", "on-board J", "on-board settled", "ID J", "tracking", "on-board J", "on-board settled",
                "J ratio", "settled ratio"],
               [[r["case"], r["gripper"], r["candidates"], r["id_J_vs_J"], r["tracking_vs_J"], r["onboard_J_vs_J"], r["onboard_settled_vs_J"],
                 r["id_J_vs_settled"], r["tracking_vs_settled"], r["onboard_J_vs_settled"], r["onboard_settled_vs_settled"], r["onboard_J_ratio"],
                 r["onboard_settled_ratio"]] for r in rank], ".2f")
    f = lambda v: "-" if v is None else v  # noqa: E731
    on = table(["case", "tuned", "pass", "plan_s", "optimise CPU s", "computing C", "baseline J", "result J", "baseline settled", "result settled",
                "saved C", "share (on board)", "share (with rollouts)", "pays", "kept", "decision wrong", "candidate saved C", "J_LB", "share of (baseline - J_LB)", "note / reason"],
               [[r["case"], r["tuned"], r["gripper"], r["plan_s"], r["optimise_cpu_s"], r["computing_charge_C"], f(r["baseline_charge_C"]), f(r["charge_C"]),
                 f(r["baseline_settled_charge_C"]), f(r["settled_charge_C"]), r["saved_C"], f(r["computing_share"]), f(r["computing_share_with_rollouts"]),
                 "yes" if r["pays"] else "no", "optimised" if r["optimised"] else "baseline", "yes" if r["decision_wrong"] else "no",
                 f(r["candidate_saved_C"]), r["J_LB_C"], f(r["achievable_share"]), r["reason"] or r["note"]] for r in rows])
    wrong = sum(r["decision_wrong"] for r in rows)
    above = sum(1 for r in rows if r["charge_C"] is not None and r["baseline_charge_C"] is not None and r["charge_C"] > r["baseline_charge_C"])
    return f"""# Online optimisation that pays for itself (issue 28, Section 4.3.3)

{NOTE}. Load average before and after: {load_avg['before']} / {load_avg['after']} (2 cores).

## Ranking: Spearman's rank correlation with the closed loop

Columns 4-7 against the closed loop's J (eq. 2.33 over the window), 8-11 against its settled charge; the ratios are the
on-board objective's median over the closed loop's.

{rk}

## plir optimise --online

The computing charge is I_C x the on-board CPU time (the objective, ITO and the decision); the share with rollouts
counts the measuring closed-loop rollouts as well. J_LB: plir_twin/optimise/bound.py's lower bound (perfect tracking at the
speed limits' fastest times); the share of the achievable saving is (baseline J - result J) / (baseline J - J_LB). Passes whose on-board decision proved wrong on the closed loop: {wrong};
passes whose result's closed-loop J is above the baseline's: {above}.

{on}
"""


def main(argv=None) -> int:
    out, args = parse_args("online", argv, quick="one case, 6 candidates (for tests)", seed="seed of the ranking's candidates")
    n = 6 if args.quick else 30
    twins = Twins()
    cases = [c for c in CASES if not args.quick or c[0] in QUICK_CASES]
    load_avg = {"before": _load()}
    rank, rows = [], []
    for key, file, tuned in cases:
        sc = _planning_scenario(load(SCENARIOS / file))
        rows += online_rows(key, sc, twins, tuned)
        rank += ranking(key, sc, twins, n, args.seed)
        print(f"{key}: done", flush=True)
    load_avg["after"] = _load()
    write_metrics(out, {"simulated": NOTE, "load_average": load_avg, "candidates": n, "seed": args.seed, "ranking": rank, "online": rows})
    text = report(rank, rows, load_avg)
    write_text_atomic(out / "report.md", text)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
