"""Whether a library entry's robust step converged or ended on its budget (library/compute.search_converged,
stored_converged): docs/manoeuvre-library.md, "Does the robust step converge?"."""

import json
from types import SimpleNamespace

from plir_twin.library.compute import search_converged, search_start_json, stored_converged
from plir_twin.optimise.intervals import ITO_BOUNDS, optimise
from plir_twin.resources import data_path
from plir_twin.scenario import from_waypoints

TRAJ1 = [(0, 0, 0.15), (0, 0.1, 0.4), (0, 0, 0.6)]


def test_an_ito_stopped_by_its_budget_is_not_converged_and_one_stopped_by_its_tolerances_is():
    """ITO on Chapter 4's first trajectory (ID model, two intervals): a budget of 8 evaluations ends on the budget;
    the default 400 ends on Nelder-Mead's xatol/fatol (measured: 91 evaluations)."""
    short = optimise(from_waypoints(TRAJ1), "ito", "id", max_evaluations=8)
    full = optimise(from_waypoints(TRAJ1), "ito", "id")
    assert search_converged(short) is False and "did not converge" in short.reason
    assert search_converged(full) is True and full.evaluations < 400 and full.success
    assert search_converged(SimpleNamespace(message="CMA-ES: tolfun (12 generations)")) is None  # a robust spacetime's
    assert search_converged(SimpleNamespace(message="Maximum number of iterations has been exceeded.")) is False


def test_the_flag_is_read_from_the_entry_and_derived_for_the_shipped_entries_built_before_it():
    """Every shipped clamp_demo entry's robust ITO ended on its budget (108 to 113 of 120 evaluations): none reads as
    converged. An entry's own ``robust.converged`` wins; an entry without the robust step has none."""
    shipped = sorted((data_path("library", "clamp_demo") / "entries").glob("*.json"))
    assert len(shipped) == 6
    for name in shipped:
        m = json.loads(name.read_text())
        assert m["robust"]["used"] and 108 <= m["optimiser"]["evaluations"] <= 113, name.name
        assert stored_converged(m) is False, name.name
    ito = {"method": "ito", "reason": "", "evaluations": 71}
    assert stored_converged({"robust": {"used": True}, "optimiser": ito}) is True  # older entry, success: tolerances met
    assert stored_converged({"robust": {"used": True, "converged": False}, "optimiser": ito}) is False
    assert stored_converged({"robust": {"used": False}, "optimiser": ito}) is None
    assert stored_converged({"robust": {"used": True}, "optimiser": {"method": "spacetime", "reason": ""}}) is None


def test_the_search_start_says_whether_the_start_asked_for_was_replaced():
    """ITO on Chapter 4's first trajectory from both intervals at ITO's lower bound (0.3 s: a limit broken, so ITO
    starts from a fallback) and from 1 s each (feasible, kept)."""
    fast = optimise(from_waypoints(TRAJ1), "ito", "id", x0=[ITO_BOUNDS[0]] * 2, max_evaluations=30)
    slow = optimise(from_waypoints(TRAJ1), "ito", "id", x0=[1.0, 1.0], max_evaluations=30)
    assert fast.given_start == [0.3, 0.3]
    assert search_start_json(fast) == {"cost_C": fast.start.cost_C, "feasible": True, "replaced": True, "note": ""}
    s = search_start_json(slow)
    assert s["replaced"] is False and s["feasible"] and slow.start.x == [1.0, 1.0] and 6.0 < s["cost_C"] < 7.0
    assert search_start_json(SimpleNamespace(start=None)) is None


def test_a_query_says_that_its_entry_s_robust_step_ended_on_its_budget():
    """The shipped clamp_demo library at its 0.22 m grid point: both passes recalled as stored, each naming its
    entry's robust step as not converged, in the JSON (``robust_converged``) and the text."""
    from plir_twin.apps.cli.library_query import _pass_lines
    from plir_twin.library.query import Querier
    from plir_twin.library.store import Library
    from plir_twin.params import Params
    from plir_twin.scenario import parse

    p = Params()
    res = Querier(Library.open(data_path("library", "clamp_demo"), p), p).query(
        parse({"instance": {"class": "suspension_clamp", "dimensions": {"length": 0.22, "drop": 0.09, "width": 0.10}}}, "0.22 m"))
    for ps in res.passes:
        s = ps.summary()
        assert s["entry"]["id"] == f"suspension_clamp-{ps.gripper}-001" and s["distance"] == 0.0 and s["success"]
        assert s["robust_converged"] is False
        assert "  the entry's robust step ended on its evaluation budget, not converged" in _pass_lines(s)
