"""The closed loop's objective choice, "window" (J / J^P, eqs. 2.33 and 4.3) or "settled" (sim/settle.py), and the lag
rule (issue 28, item 5): each cost against the record's own signals, computed here; every closed-loop optimiser picks
the evaluator's objective up; ``plir optimise --objective``; a command too fast to follow refused for its lag."""

import json

import numpy as np
import pytest

from plir_twin.apps.cli import optimise as cli_optimise
from plir_twin.exceptions import ScenarioError
from plir_twin.optimise import distribution as D
from plir_twin.optimise.guard import Constraint, Point, guard, lag_problem
from plir_twin.optimise.intervals import Objective
from plir_twin.optimise.robust import RobustEvaluator
from plir_twin.optimise.spacetime import space
from plir_twin.optimise.spacetime_batch import Batch
from plir_twin.params import Params
from plir_twin.scenario import load
from plir_twin.sim import evaluator as E
from plir_twin.sim.settle import LAG_TOL_M, settled_charge
from plir_twin.sim.solver import command_at

SHORT = "experiments/scenarios/ito_trajectory_1.toml"  # no obstacles, 1.9 s at its own interval times
FAST, SLOW = [0.4, 0.4], [1.3, 0.9]  # the same path: too fast for the PID (about 17 mm of lag), and slow (about 2 mm)
#: eq. 4.3's penalty coefficients k_tau, k_omega, k_I (Section 4.2.1), written out here
K = {"torque": 160.0, "speed": 160.0, "current": 10.0}


@pytest.fixture(scope="module")
def scenario():
    return load(SHORT)


@pytest.fixture(scope="module")
def records(scenario):
    """Closed-loop records of the path at FAST and SLOW, with the default holds (a 2 s final hold to settle in)."""
    ev = E.ClosedLoopEvaluator()
    twin = E.twin_of(ev, scenario.gripper)
    return {name: ev.evaluate(command_at(scenario, np.array(r), twin)) for name, r in (("fast", FAST), ("slow", SLOW))}


def _settled(rec):
    """The settled charge of a record from its own signals (sim/settle.settled_charge), I_C from its parameters."""
    return settled_charge(rec.time_s, rec.battery_current, rec.ee_path, rec.waypoints[-1], rec.theta, rec.command.waypoint_q[-1],
                          rec.trajectory_window_s, Params()["battery.component_current"])


def _penalties(rec) -> float:
    """eq. 4.3's limit penalties of a record from its scaling factors: (max(1 / lambda, 1) - 1) k per limit."""
    return sum((max(rec.scaling_factors[k], 1.0) - 1.0) * K[k] for k in K)


def _lag_m(rec) -> float:
    """The gripper centre's distance from the final waypoint at the window's end (the first sample at or after t_b)."""
    k = int(np.searchsorted(rec.time_s, rec.trajectory_window_s[1] - 1e-12))
    return float(np.linalg.norm(rec.ee_path[k] - rec.waypoints[-1]))


def _trapezoid(rec, t_end: float) -> float:
    """J over (t_a, t_end) by the trapezoid rule on the battery current, the ends interpolated (C)."""
    ta = rec.trajectory_window_s[0]
    t, i = rec.time_s, rec.battery_current
    inside = (t > ta) & (t < t_end)
    tt = np.concatenate(([ta], t[inside], [t_end]))
    ii = np.interp(tt, t, i)
    return float(np.sum(0.5 * (ii[1:] + ii[:-1]) * np.diff(tt)))


def test_the_window_objective_is_J_and_J_P(records):
    for rec in records.values():
        assert E.cost(rec, "tro") == rec.charge_C == E.cost(rec, "tro", "window")
        assert E.cost(rec, "ito") == rec.charge_penalised_C
        assert rec.charge_penalised_C == pytest.approx(rec.charge_C + _penalties(rec), rel=1e-12)


def test_the_settled_objective_is_the_settled_charge_with_J_P_s_penalties(records):
    fast = records["fast"]
    q = _settled(fast)
    assert q.settled and q.time_s > 0.3  # the fast command settles well after its window ...
    assert E.cost(fast, "tro", "settled") == pytest.approx(q.charge_C, rel=1e-12)
    assert E.cost(fast, "ito", "settled") == pytest.approx(q.charge_C + _penalties(fast), rel=1e-12)
    assert _penalties(fast) > 50.0  # ... and breaks the speed limit: the penalties are J^P's, not zero
    # the settled charge is the battery current's integral to t_s, here by the trapezoid rule
    t_s = fast.trajectory_window_s[1] + q.time_s
    assert q.charge_C == pytest.approx(_trapezoid(fast, t_s), rel=1e-6)
    assert q.charge_C - fast.charge_C > 1.0  # the catching up the window's J does not see (about 5 C here)
    slow = records["slow"]
    assert E.cost(slow, "ito", "settled") - _penalties(slow) == pytest.approx(_settled(slow).charge_C, rel=1e-12)
    assert 0.0 <= _settled(slow).charge_C - slow.charge_C < 0.2  # a command it follows: settled at about the window's end


def test_the_settled_objective_is_refused_where_there_is_no_lag(scenario):
    with pytest.raises(ScenarioError, match="closed loop"):
        E.evaluator("id", objective="settled")
    with pytest.raises(ScenarioError, match="objective must be one of window, settled"):
        E.ClosedLoopEvaluator(objective="whole")
    id_rec = E.IDModelEvaluator().evaluate(command_at(scenario, np.array(SLOW)))
    with pytest.raises(ScenarioError, match="closed-loop record"):
        E.cost(id_rec, "ito", "settled")
    assert E.objective_of(E.IDModelEvaluator()) == "window" and E.evaluator("full", objective="settled").objective == "settled"


def test_ito_and_spacetime_minimise_the_evaluators_objective(scenario, records):
    fast = records["fast"]
    want = {"window": fast.charge_penalised_C, "settled": _settled(fast).charge_C + _penalties(fast)}
    for objective, value in want.items():
        ev = E.ClosedLoopEvaluator(objective=objective)
        assert Objective(scenario, "ito", ev).point(FAST).cost_C == pytest.approx(value, rel=1e-12)
        batch = Batch(space(scenario, 0.1), ev, Constraint(scenario, ev))  # spacetime's points (no obstacle: no clearance penalty)
        p = batch.evaluate([batch.space.encode(scenario.waypoints, FAST)])[0]
        assert p.cost_C == pytest.approx(value, rel=1e-9)
    assert want["settled"] - want["window"] > 1.0


def test_the_robust_evaluator_takes_the_objective_per_twin(scenario):
    dist = D.Distribution(marginals=(D.Marginal("core.static_friction", "uniform", 0.001, 0.1),), source="inline")
    c = command_at(scenario, np.array(FAST))
    got = {}
    for objective in ("window", "settled"):
        ev = RobustEvaluator(dist, 2, seed=1, objective=objective)
        rec = ev.evaluate(c)
        samples = ev._rollouts([(c, k) for k in (1, 2)])  # the same perturbed twins' rollouts, costed here
        each = [s.charge_penalised_C if objective == "window" else _settled(s).charge_C + _penalties(s) for s in samples]
        assert rec.charge_penalised_C == pytest.approx(np.mean(each), rel=1e-12)
        assert rec.extra["robust"]["objective"] == objective
        assert E.cost_on(ev, rec, "ito") == rec.charge_penalised_C
        got[objective] = rec.charge_penalised_C
    assert got["settled"] - got["window"] > 1.0


def test_a_command_too_fast_to_follow_is_refused_for_its_lag_and_the_same_path_slower_is_not(records):
    fast, slow = records["fast"], records["slow"]
    assert _lag_m(fast) > LAG_TOL_M > 2.0 * _lag_m(slow)
    assert fast.closed_loop.settle["lag_m"] == pytest.approx(_lag_m(fast), rel=1e-12)
    why = lag_problem(fast)
    assert f"{_lag_m(fast) * 1000:.1f} mm" in why and "10 mm" in why
    assert lag_problem(slow) == ""
    assert lag_problem(E.IDModelEvaluator().evaluate(fast.command)) == ""  # the ID model has no lag
    start = Point([1.3, 0.9], 20.0, slow)
    ok, reason = guard(start, Point(FAST, 10.0, fast))  # feasible on every other count, cheaper: refused for the lag alone
    assert not ok and reason == why
    assert guard(start, Point(SLOW, 19.0, slow)) == (True, "")


def test_cli_objective_choices_agree_with_the_evaluators():
    assert cli_optimise.OBJECTIVES == E.OBJECTIVES and cli_optimise.WINDOW == E.WINDOW


@pytest.mark.parametrize("args, what", [
    (("--objective", "settled"), "--objective settled goes with --model full"),
    (("--objective", "window", "--method", "spacetime"), "--objective window goes with --model full"),
    (("--objective", "settled", "--online"), "--online does not go with --objective settled"),
])
def test_cli_objective_refused_on_the_id_model_and_online(plir, args, what):
    rc, out, err = plir("optimise", SHORT, *args)
    assert rc == 2 and out == ""
    assert err.count("\n") == 1 and what in err and "Traceback" not in err


def test_cli_objective_settled_json_says_what_was_minimised_and_both_charges(plir, tmp_path):
    sc = tmp_path / "one.toml"  # one interval: a one-variable ITO, quick on the closed loop
    sc.write_text('name = "one interval"\ngripper = "front"\nwaypoints = [[0.0, 0.0, 0.15], [0.0, 0.0, 0.4]]\n')
    docs = {}
    for objective in ("settled", None):
        rc, out, err = plir("optimise", sc, "--model", "full", "--json", *(("--objective", objective) if objective else ()))
        assert rc in (0, 3), err
        docs[objective] = json.loads(out)
    d, o = docs["settled"], docs["settled"]["optimiser"]
    settle = d["settle"]  # the record summary spreads closed_loop
    assert o["objective"] == "settled" and docs[None]["optimiser"]["objective"] == "window"
    assert o["settled_charge_C"] == settle["charge_C"] and o["lag_m"] == settle["lag_m"]
    pen = sum(d["penalties_C"][k] for k in K)
    assert o["cost_C"] == pytest.approx(settle["charge_C"] + pen, rel=1e-12)  # no obstacle: no clearance penalty
    assert o["baseline_settled_charge_C"] >= o["baseline_charge_C"] > 0.0
    assert o["settled_reduction"] == pytest.approx(1.0 - o["settled_charge_C"] / o["baseline_settled_charge_C"], rel=1e-12)
    w = docs[None]["optimiser"]
    assert w["cost_C"] == pytest.approx(docs[None]["charge_penalised_C"], rel=1e-12)
    assert w["baseline_settled_charge_C"] == o["baseline_settled_charge_C"]  # the same baseline, whatever the objective


def test_closed_loop_tro_where_no_scaling_meets_the_limits_is_judged_not_raised():
    """TRO's unscalable fallback (ratios scaled to the trajectory work limit) no longer rounds above that limit: on the
    closed loop, tro_trajectory_2's simplex reaches such ratios (it raised WorkLimitError) and ends unsuccessful."""
    from plir_twin.optimise.intervals import TRO_UNSCALABLE_C, optimise

    r = optimise(load("experiments/scenarios/tro_trajectory_2.toml"), "tro", "full")
    unscalable = [e for e in r.trace if e.cost_C >= TRO_UNSCALABLE_C]
    assert unscalable and all(e.duration_s <= 120.0 for e in unscalable)
    assert not r.success and "limit broken" in r.reason
    assert r.record.closed_loop.settle["lag_m"] < LAG_TOL_M  # unsuccessful for its limits on the closed loop, not for its lag
