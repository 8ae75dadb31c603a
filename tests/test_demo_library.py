"""The demo's recall from the shipped manoeuvre library (issue 29, item 5): the library the package ships answers for
the default parameters and model (it fails here when the physics moved without a rebuild), Section 6.1's clamp is
one of its entries, and the report's section carries every risk figure the JSON holds."""

import json

import pytest

from plir_twin.apps import demo_library
from plir_twin.exceptions import LibraryError
from plir_twin.library.store import Library
from plir_twin.params import Params
from plir_twin.resources import data_path


@pytest.fixture(scope="module")
def library():
    return Library.open(data_path(*demo_library.LIBRARY), Params())


def test_the_shipped_library_is_the_spec_built_for_the_default_parameters_and_model(library):
    from plir_twin.library.store import model_hash, params_hash

    assert library.index["params_hash"] == params_hash(Params()) and library.index["model_hash"] == model_hash(Params())
    clamp = [("suspension_clamp", {"length": a, "drop": b, "width": 0.10}) for a in (0.18, 0.22, 0.26) for b in (0.07, 0.09, 0.11)]
    spacer = [("spacer", {"length": a, "reach": b, "drop": 0.05}) for a in (0.06, 0.09, 0.12) for b in (0.15, 0.25, 0.35)]
    grid = sorted((c, sorted(d.items()), g) for c, d in clamp + spacer for g in ("front", "rear"))  # clamp_spacer.toml's
    got = sorted((e.cls, sorted(e.dimensions.items()), e.gripper) for e in library.entries)
    failed = sorted((f["class"], sorted(f["dimensions"].items()), f["gripper"]) for f in library.index["failed"])
    # the 0.26 m x 0.11 m clamp has no manoeuvre for either gripper: the planner keeps 16.2 mm of the 20 mm (measured)
    assert failed == [("suspension_clamp", sorted({"length": 0.26, "drop": 0.11, "width": 0.10}.items()), g) for g in ("front", "rear")]
    assert all("clearance not reached" in f["error"] for f in library.index["failed"])
    assert got == [x for x in grid if x not in failed] and len(got) == 34
    for e in library.entries:  # every entry is a closed-loop result checked on its perturbed twins
        m = e.metrics
        assert m["ensemble"]["samples"] == 32 and m["ensemble_lab_sensors"]["sensors"] == "lab"
        assert (e.status == "ok") == (not e.marks)
        if e.status == "ok":
            assert max(m["ensemble"]["p_limit"].values()) <= 0.05 and m["ensemble"]["p_collision"] <= 0.05
            assert m["ensemble"]["p_clearance_below"] <= 0.05


def test_the_shipped_library_refuses_another_parameter_set():
    with pytest.raises(LibraryError, match="core.backlash"):
        Library.open(data_path(*demo_library.LIBRARY), Params().replace({"core.backlash": 0.01}))


def _rows(library) -> list[dict]:
    """Demo rows (front, rear) with the figures a from-scratch pass has, taken from the stored nominal results."""
    rows = []
    for g in ("front", "rear"):
        e = next(x for x in library.entries_of("suspension_clamp", g) if (x.dimensions["length"], x.dimensions["drop"]) == (0.22, 0.09))
        m = e.metrics
        rows.append({"charge_simulated_C": m["charge_C"], "duration_s": m["duration_s"], "limit_ratio": m["limit_ratio"],
                     "clearance": m["clearance"], "plan_s": 0.5, "planner_ito": {"wall_s": 10.0}, "optimiser": {"wall_s": 20.0},
                     "ensemble": {**m["ensemble_lab_sensors"], "sensors": "lab"}})
    return rows


def test_recall_answers_section_6_1s_clamp_with_its_entry_and_the_report_shows_every_risk_figure(library):
    lines = []
    lib = demo_library.recall(_rows(library), Params(), lines.append)
    assert [p["gripper"] for p in lib["passes"]] == ["front", "rear"]
    for p in lib["passes"]:
        a = p["library"]
        assert a["entry"]["dimensions"] == {"length": 0.22, "drop": 0.09, "width": 0.10} and a["distance"] == 0.0
        assert not a["refined"] and not a["interpolated"]
        stored = next(e for e in library.entries if e.id == a["entry"]["id"]).metrics
        assert a["charge_C"] == stored["charge_C"] and a["ensemble"]["p_limit"] == stored["ensemble"]["p_limit"]
        assert p["scratch"]["computing_s"] == 30.5 and p["scratch"]["computing_charge_C"] == pytest.approx(0.75 * 30.5)
        assert a["computing_charge_C"] == pytest.approx(0.75 * a["computing_s"]) and a["computing_s"] < 5.0
    json.dumps(lib, allow_nan=False)
    text = demo_library.markdown(lib)
    for twins in ("checked twins", "lab-sensor twins"):
        for label in ("P(torque limit broken)", "P(speed limit broken)", "P(current limit broken)", "P(collision)", "P(clearance below)",
                      "J 95th percentile [C]"):
            assert f"| {twins}: {label} |" in text
    front = lib["passes"][0]["library"]
    assert f"{front['charge_C']:.2f}" in text and f"{front['ensemble']['p_limit']['speed']:.3f}" in text
    assert any(line.strip().startswith("front: entry") for line in lines)


def test_a_library_for_another_parameter_set_is_not_asked_and_the_report_says_why(library):
    lines = []
    lib = demo_library.recall(_rows(library), Params().replace({"core.backlash": 0.01}), lines.append)
    assert "core.backlash" in lib["skipped"] and "plir library build" in demo_library.markdown(lib)


def test_the_from_scratch_pass_is_played_to_the_twins_the_library_was_checked_on(library):
    """Like for like: a pass's command on the library's distribution, samples and held-out seed gives, for a stored
    entry's own command, exactly that entry's stored ensemble; the demo's lab-sensor twins stay beside it."""
    from plir_twin.library.compute import plan_entry

    runs, rows = [], _rows(library)
    for g in ("front", "rear"):
        e = next(x for x in library.entries_of("suspension_clamp", g) if (x.dimensions["length"], x.dimensions["drop"]) == (0.22, 0.09))
        sc, _ = plan_entry("suspension_clamp", e.dimensions, g, Params())
        runs.append((sc, e.command()))
    lib = demo_library.recall(rows, Params(), lambda line: None, runs=runs)
    for p, row in zip(lib["passes"], rows):
        stored = next(e for e in library.entries if e.id == p["library"]["entry"]["id"]).metrics["ensemble"]
        got = p["scratch"]["ensemble"]
        assert (got["samples"], got["seed"], got["sensors"]) == (32, 1, "ideal")
        assert {k: got[k] for k in ("p_limit", "p_collision", "p_clearance_below", "charge_p95_C")} == \
            {k: stored[k] for k in ("p_limit", "p_collision", "p_clearance_below", "charge_p95_C")}
        assert p["scratch"]["ensemble_lab_sensors"]["p_limit"] == row["ensemble"]["p_limit"]
