import numpy as np
import pytest

from plir_twin.exceptions import ScenarioError
from plir_twin.optimise.intervals import Objective, optimise
from plir_twin.scenario import from_waypoints
from plir_twin.sim.evaluator import IDModelEvaluator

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
