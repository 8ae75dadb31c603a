import numpy as np
import pytest

from plir_twin.exceptions import ScenarioError
from plir_twin.optimise.intervals import Objective, optimise
from plir_twin.scenario import from_waypoints
from plir_twin.sim.evaluator import IDModelEvaluator
from plir_twin.trajectory.spline import KAPPA_S

TRAJ1 = [(0, 0, 0.15), (0, 0.1, 0.4), (0, 0, 0.6)]


def test_tro_finds_the_minimum_of_the_enumerated_landscape():
    """Section 4.1: Nelder-Mead within 2% of the landscape's global minimum (1 ms grid over 0.015..0.085 s)."""
    sc = from_waypoints(TRAJ1)
    res = optimise(sc, "tro", "id")
    obj = Objective(sc, "tro", IDModelEvaluator())
    grid = np.arange(0.015, 0.0851, 0.001)
    landscape = np.array([obj([x]) for x in grid])
    assert res.record.charge_C <= landscape.min() * 1.02
    assert abs(res.x[0] - grid[np.argmin(landscape)]) < 0.005
    # the trade-off of Figure 4.1: both extremes cost far more than the optimum
    assert landscape[0] > 2 * landscape.min() and landscape[-1] > 1.5 * landscape.min()
    assert res.reduction > 0.05 and res.baseline_charge_C > res.record.charge_C
    assert max(res.record.limit_ratio.values()) <= 1.0
    assert res.evaluations == len(res.trace) and res.iterations <= res.evaluations


def test_ito_on_the_id_model_reaches_the_tro_optimum_on_the_limit_boundary():
    sc = from_waypoints(TRAJ1)
    tro, ito = optimise(sc, "tro", "id"), optimise(sc, "ito", "id")
    assert ito.record.charge_C == pytest.approx(tro.record.charge_C, rel=0.03)
    assert ito.cost_C == pytest.approx(ito.record.charge_C)  # no penalty at the optimum
    assert max(ito.record.limit_ratio.values()) == pytest.approx(1.0, abs=0.03)  # on the limit boundary (Section 4.3.1)
    assert all(0.3 <= x <= 2.0 for x in ito.x)
    assert any(e.violated for e in ito.trace)  # the search crossed the boundary and was penalised


def test_closed_loop_optimisation_runs_and_costs_more():
    sc = from_waypoints(TRAJ1)
    res = optimise(sc, "ito", "full", max_evaluations=30)
    assert res.record.model == "full" and res.evaluations <= 30
    assert res.record.charge_C > optimise(sc, "ito", "id").record.charge_C


def test_bad_optimiser_input():
    with pytest.raises(ScenarioError, match="TRO needs at least three waypoints"):
        optimise(from_waypoints([(0, 0, 0.15), (0, 0, 0.6)]), "tro")
    with pytest.raises(ScenarioError, match="outside the bounds"):
        optimise(from_waypoints(TRAJ1), "ito", x0=[0.1, 0.5])
    with pytest.raises(ScenarioError, match="method must be"):
        Objective(from_waypoints(TRAJ1), "sgd", IDModelEvaluator())


# ------------------------------------------------------------------ guardrails (plir_twin.optimise.guard)
def test_an_infeasible_start_is_replaced_by_the_baseline_and_the_result_is_judged():
    """ito_trajectory_1 gives r = [1.3, 0.6] s; the default start 0.4, 0.4 s breaks a limit, so the simplex starts at the
    scenario's (time-scaled baseline's) interval times, and the result is feasible and no costlier."""
    from plir_twin.scenario import load

    res = optimise(load("experiments/scenarios/ito_trajectory_1.toml"), "ito", "id")
    assert res.trace[0].x == [0.4, 0.4] and res.trace[0].violated  # the given start, evaluated and refused
    assert res.given_start == [0.4, 0.4] and res.start.x == pytest.approx([1.3, 0.6]) and res.start.feasible
    assert res.success and res.reason == "" and res.start_note == ""
    assert res.cost_C <= res.start.cost_C and max(res.record.limit_ratio.values()) <= 1.0
    o = res.summary()["optimiser"]
    assert o["success"] is True and o["reason"] == "" and o["start_cost_C"] == res.start.cost_C and o["cost_C"] == res.cost_C
    assert res.summary()["clearance"]["commanded"]["distance_m"] is None  # no obstacle
    assert res.summary()["clearance"]["commanded"]["line"]["distance_m"] > 0.005


def test_a_bound_the_cost_falls_towards_is_reported():
    """The ID optimum of trajectory 1 lies near r = (0.67, 0.43) s: with bounds [0.3, 0.5] s the first interval ends on
    its upper bound and the probe 1% inside costs more; no start inside breaks no limit either."""
    res = optimise(from_waypoints(TRAJ1), "ito", "id", bounds=(0.3, 0.5))
    assert not res.success
    assert "interval 1 at its upper bound 0.5 s, where the cost still falls: a bound reached" in res.reason
    assert res.reason.startswith("no feasible start found") and "speed limit broken" in res.reason
    assert res.x[0] == 0.5


def test_the_clearance_is_a_constraint_of_ito():
    """jumper.toml's waypoints cut the pistol grip's corner at equal ratios (10.7 mm deep): ITO without the constraint
    keeps that shape; with 5 mm asked, a longer first interval bends the spline clear of it."""
    from dataclasses import replace

    from plir_twin.scenario import load

    sc = load("experiments/scenarios/jumper.toml")
    sc = replace(sc, avoidance=replace(sc.avoidance, clearance=0.005))
    free = optimise(sc, "ito", "id", clearance=False)
    kept = optimise(sc, "ito", "id")
    assert free.best.clearance["commanded"].obstacles.distance_m < -0.01 and not free.success
    assert "the commanded path collides" in free.reason and "5 mm required" in free.reason
    c = kept.best.clearance["commanded"].obstacles
    assert c.distance_m >= 0.005 and c.obstacle == "jumper pistol grip"
    assert "collides" not in kept.reason and "closer than the clearance" not in kept.reason
    # the penalty: 1000 C per metre short of the clearance (plus any depth into the line), continuous in the distance
    assert all(e.clearance_penalty_C >= 1000.0 * max(0.0, 0.005 - e.clearance_m["commanded"]) - 1e-9 for e in kept.trace)
    assert max(e.clearance_penalty_C for e in kept.trace) > 10.0 and kept.best.cost_C == pytest.approx(kept.record.charge_penalised_C)


def test_guard_verdicts():
    from plir_twin.optimise.guard import Point, best_point, guard, pick_start

    rec = object()
    good, bad = Point([1.0], 2.0, rec), Point([0.5], 1.5, rec, problems=["speed limit broken (ratio 1.100)"])
    assert guard(good, good) == (True, "")
    assert best_point([bad, good]) is good and best_point([bad]) is bad
    ok, why = guard(good, bad, pushed=["interval 1 at its upper bound 2 s"], converged=False, search_note="max evaluations")
    assert not ok and why == ("speed limit broken (ratio 1.100); interval 1 at its upper bound 2 s: a bound reached; "
                              "the search did not converge (max evaluations)")
    assert guard(bad, Point([1.0], 3.0, rec))[1] == "the cost 3.0000 C is worse than the start's 1.5000 C"
    points = {0.5: bad, 1.0: good}
    assert pick_start([0.5, 1.0], points.__getitem__) == (good, "")
    start, note = pick_start([0.5], points.__getitem__)
    assert start is bad and note == "no feasible start found (1 tried; the best: speed limit broken (ratio 1.100))"


def test_tro_with_three_intervals_keeps_every_ratio_inside_its_bounds():
    """Three intervals (Section 6.1's clamp waypoints, no obstacle): the box bounds alone cannot stop the last ratio
    kappa - r'_0 - r'_1 going negative (it used to raise 'unscaled ratios must be positive' mid-search); points past
    it are charged for the distance, so the search ends inside with every ratio at or above the lower bound."""
    sc = from_waypoints([(0, 0, 0.15), (0, 0.08, 0.23), (0, 0.08, 0.55), (0, 0, 0.6)])
    res = optimise(sc, "tro", "id")
    lo = 0.3 * KAPPA_S / 3
    ratios = list(res.x) + [KAPPA_S - sum(res.x)]
    assert all(r >= lo - 1e-9 for r in ratios), ratios
    assert res.record.charge_C < res.baseline_charge_C and res.success, res.reason


def test_optimise_counts_its_evaluations_on_a_progress_bar_with_the_best_cost():
    from conftest import RecordingProgress

    bar = RecordingProgress()
    res = optimise(from_waypoints(TRAJ1), "ito", "id", max_evaluations=60, progress=bar)
    (task,) = bar.tasks
    assert task["total"] == 60 and task["desc"] == "ITO evaluations" and task["closed"]
    assert task["done"] == res.evaluations == len(res.trace) <= 60
    assert task["postfix"]["best"] == f"{min(e.cost_C for e in res.trace):.3f} C"
