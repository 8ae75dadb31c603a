"""plir library query (plir_twin.library.query): the nearest stored entry where it clears the instance, else the
neighbours interpolated and refined; a marked entry, another parameter set and bad [instance] keys refused.

The library here is tiny and built in the test: the suspension clamp at length 0.18 and 0.26 m (drop and width at
their defaults), both grippers, each the planner's waypoints at 2.5 times the ID model's time-scaled interval times
(slow enough for the closed loop's limits: the optimised entries of a real build take minutes each), rolled out once
on the closed loop and written with store.write_entry."""

import json
import shutil
from dataclasses import replace

import numpy as np
import pytest

from plir_twin.apps.cli.parser import main
from plir_twin.exceptions import ClassError, ScenarioError
from plir_twin.library.classes import get
from plir_twin.library.query import Querier, interpolate, nearest
from plir_twin.library.store import Library, write_entry, write_index
from plir_twin.model.twin import Twins
from plir_twin.params import Params
from plir_twin.plan.avoid import OK, avoid, rear_frame_boxes
from plir_twin.plan.clearance import checker_for
from plir_twin.scenario import parse
from plir_twin.sim.closed_loop import simulate
from plir_twin.sim.evaluator import IDModelEvaluator
from plir_twin.sim.settle import settle
from plir_twin.sim.solver import command_at

CLASS = "suspension_clamp"
LENGTHS = (0.18, 0.26)
SLOWER = 2.5
ENSEMBLE = {"samples": 8, "seed": 3, "p_limit": {"torque": 0.0, "speed": 0.125, "current": 0.0}, "p_collision": 0.0,
            "p_clearance_below": 0.25, "charge_p95_C": 27.5, "unstable": 0}  # stored figures a query passes through


def _dims(length, drop=0.09, width=0.10):
    return {"length": length, "drop": drop, "width": width}


@pytest.fixture(scope="module")
def twins():
    return Twins(Params())


@pytest.fixture(scope="module")
def library(tmp_path_factory, twins):
    """(folder, {entry id: the clearance of its own rollout from its own instance's boxes, m})."""
    folder = tmp_path_factory.mktemp("library")
    cls, entries, own = get(CLASS), [], {}
    for i, length in enumerate(LENGTHS):
        sc = cls.scenario(_dims(length))
        mans = avoid(sc, twins)
        assert [m.status for m in mans] == [OK, OK]
        z_front = float(mans[0].waypoints[-1][2])
        for m in mans:
            boxes = sc.obstacles if m.gripper == "front" else tuple(rear_frame_boxes(sc.obstacles, z_front))
            msc = replace(sc, gripper=m.gripper, waypoints=m.waypoints, obstacles=boxes)
            cmd = command_at(msc, SLOWER * m.record.interval_times_s, twins[m.gripper])
            sim = simulate(cmd, twins[m.gripper])
            eid = f"{CLASS}-{m.gripper}-{i}"
            own[eid] = checker_for(msc, twins[m.gripper]).path(sim).obstacles.distance_m
            metrics = {"charge_C": sim.charge_C, "limit_ratio": dict(sim.limit_ratio), "baseline_charge_C": 20.0, "ensemble": ENSEMBLE}
            entries.append(write_entry(folder, eid, CLASS, _dims(length), m.gripper, cmd, sim, metrics, "ok", [], twins.params))
    write_index(folder, twins.params, {"classes": [CLASS]}, entries)
    return folder, own


@pytest.fixture(scope="module")
def querier(library, twins):
    return Querier(Library.open(library[0], twins.params), twins)


def _instance(tmp_path, text, name="instance.toml"):
    f = tmp_path / name
    f.write_text(text)
    return f


def _toml(length, drop=0.09, width=0.10):
    return f'[instance]\nclass = "{CLASS}"\ndimensions = {{ length = {length}, drop = {drop}, width = {width} }}\n'


@pytest.fixture(scope="module")
def between(querier):
    """The answer at length 0.21 m: 0.375 of the way from the 0.18 m entries to the 0.26 m ones."""
    return querier.query(parse({"instance": {"class": CLASS, "dimensions": _dims(0.21)}}, "between"))


def test_the_nearest_entry_is_the_one_nearest_in_the_normalised_dimensions(querier):
    cls = get(CLASS)
    entries = querier.library.entries_of(CLASS, "front")
    # length 0.21 m is (0.21 - 0.18) / 0.08 = 0.375 of its range from 0.18 m, 0.625 from 0.26 m; drop 0.10 m is 0.25 of its
    # 0.04 m range off both entries' 0.09 m
    ranked = nearest(cls, _dims(0.21, drop=0.10), entries)
    assert [e.id for _, e in ranked] == [f"{CLASS}-front-0", f"{CLASS}-front-1"]
    assert [d for d, _ in ranked] == pytest.approx([np.hypot(0.375, 0.25), np.hypot(0.625, 0.25)], abs=1e-12)
    ranked = nearest(cls, _dims(0.25, width=0.08), entries)  # 0.875 and 0.125 of the length's range, width 0.5 off
    assert [e.id for _, e in ranked] == [f"{CLASS}-front-1", f"{CLASS}-front-0"]
    assert [d for d, _ in ranked] == pytest.approx([np.hypot(0.125, 0.5), np.hypot(0.875, 0.5)], abs=1e-12)


def test_interpolation_weights_are_inverse_distances_over_the_varying_dimension(querier):
    cls = get(CLASS)
    ranked = nearest(cls, _dims(0.21), querier.library.entries_of(CLASS, "front"))
    waypoints, times, used = interpolate(ranked)
    # 1/d weights at d = 0.375 and 0.625: 0.625 and 0.375, linear interpolation along the length
    assert [(u["id"], u["weight"]) for u in used] == [(f"{CLASS}-front-0", pytest.approx(0.625)), (f"{CLASS}-front-1", pytest.approx(0.375))]
    a, b = (e.command() for _, e in ranked)
    assert waypoints == pytest.approx(0.625 * a.waypoints + 0.375 * b.waypoints, abs=1e-12)
    assert times == pytest.approx(0.625 * a.interval_times_s + 0.375 * b.interval_times_s, abs=1e-12)
    rear = nearest(cls, _dims(0.21), querier.library.entries_of(CLASS, "rear"))
    assert interpolate(rear, z_start=0.7)[0][0].tolist() == [0.0, 0.0, 0.7]  # the rear starts where the front left it


def test_an_instance_on_a_grid_point_gets_that_entry_unrefined(querier, library):
    r = querier.query(parse({"instance": {"class": CLASS, "dimensions": _dims(0.18)}}, "grid point"))
    assert r.success and r.reason == "" and r.verify_s == 0.0
    s = r.summary()
    assert [p["gripper"] for p in s["passes"]] == ["front", "rear"]
    stored = {e.id: e for e in querier.library.entries}
    for p in s["passes"]:
        eid = f"{CLASS}-{p['gripper']}-0"
        assert p["entry"] == {"id": eid, "class": CLASS, "dimensions": _dims(0.18), "status": "ok", "marks": []}
        assert p["distance"] == 0.0 and not p["refined"] and not p["interpolated"] and p["simulated_path"] == "stored"
        assert p["charge_C"] == stored[eid].metrics["charge_C"] and p["limit_ratio"]["closed_loop"] == stored[eid].metrics["limit_ratio"]
        # the stored frames give the clearance the entry's own rollout had from the same boxes
        assert p["clearance"]["simulated"]["distance_m"] == pytest.approx(library[1][eid], abs=1e-9)
        assert p["clearance"]["commanded"]["distance_m"] >= 0.02 and p["clearance"]["simulated"]["distance_m"] >= 0.02
        assert p["ensemble"] == {"entry": eid, **ENSEMBLE}
        assert p["settled_charge_C"] is None and p["lag_m"] is None  # these entries store none; no rollout to measure it
    assert s["computing_charge_C"] == pytest.approx(0.75 * s["query_s"])


def test_between_the_points_the_nearest_entry_does_not_clear_and_the_refined_interpolation_does(querier, between, twins):
    cls = get(CLASS)
    front = cls.scenario(_dims(0.21))
    e0 = querier.library.entries_of(CLASS, "front")[0]
    id0 = IDModelEvaluator(twins).evaluate(e0.command())
    stored = checker_for(replace(front, gripper="front"), twins["front"]).path(id0).obstacles.distance_m
    assert stored < 0.02  # the 0.18 m clamp's front manoeuvre comes too close to a 0.21 m clamp
    assert between.success, between.reason
    for p in between.summary()["passes"]:
        assert p["entry"]["id"] == f"{CLASS}-{p['gripper']}-0" and p["distance"] == pytest.approx(0.375)
        assert p["interpolated"] and p["refined"] and p["simulated_path"] == "rollout"
        assert [n["weight"] for n in p["neighbours"]] == pytest.approx([0.625, 0.375])
        assert p["clearance"]["commanded"]["distance_m"] >= 0.02 and p["clearance"]["simulated"]["distance_m"] >= 0.02
        assert p["clearance"]["simulated"]["line"]["distance_m"] >= 0.0
        assert max(p["limit_ratio"]["closed_loop"].values()) <= 1.0  # the robot's limits: the closed loop's
        assert p["refinement"]["evaluations"] <= 12 and p["refinement"]["used"] in ("start", "refined")
    for p, block in zip(between.passes, between.summary()["passes"]):  # the answer's settled charge and lag: its rollout's
        own = settle(p.sim_record, 0.75)
        assert block["settled_charge_C"] == pytest.approx(own.charge_C, rel=1e-12) and block["lag_m"] == pytest.approx(own.lag_m, rel=1e-12)
        assert block["settled_charge_C"] >= block["charge_C"]
    f, r = between.passes
    assert r.command.waypoints[0].tolist() == [0.0, 0.0, f.command.waypoints[-1][2]]  # the rear starts where the front ends
    assert between.verify_s > 0.0
    from plir_twin.apps.cli.library_query import _lines

    text = "\n".join(_lines(between.summary()))  # the text says what the JSON does
    assert f"front gripper: nearest entry {CLASS}-front-0 (length 0.18, drop 0.09, width 0.1; ok), distance 0.375; answer interpolated and refined" in text
    assert f"interpolated from {CLASS}-rear-0 (distance 0.375, weight 0.625), {CLASS}-rear-1 (distance 0.625, weight 0.375)" in text
    assert text.count("acceptable") == 2 and "NOT ACCEPTABLE" not in text and "(rollout)" in text


def test_a_candidate_breaking_only_closed_loop_limits_is_slowed_by_its_largest_ratio(querier, between):
    f = between.passes[0]
    j = querier._judge(f, "start", f.id_record, f.sim_record)
    assert j["clear"] and j["problems"] == []
    broken = {**f.sim_record.limit_ratio, "speed": 1.2, "current": 1.1}  # as if the rollout had broken two limits
    out = querier._slowed(f, {**j, "sim": replace(f.sim_record, limit_ratio=broken)})
    assert out["label"] == "start slowed x1.212" and out["problems"] == []  # 1.2 x (1 + 1%)
    assert out["rec"].interval_times_s == pytest.approx(1.212 * f.id_record.interval_times_s, rel=1e-12)
    assert np.array_equal(out["rec"].command.waypoints, f.command.waypoints)
    assert out["sim"].charge_C != f.sim_record.charge_C and max(out["sim"].limit_ratio.values()) <= 1.0


def test_the_same_instance_gives_the_same_json_but_the_timings(querier, between):
    again = querier.query(parse({"instance": {"class": CLASS, "dimensions": _dims(0.21)}}, "between"))

    def untimed(s):
        s = json.loads(json.dumps(s))
        for k in ("query_s", "verify_s", "computing_charge_C"):
            s.pop(k)
        for p in s["passes"]:
            p.pop("query_s"), p.pop("verify_s")
        return s

    assert untimed(again.summary()) == untimed(between.summary())


def test_a_querier_reads_each_entry_once_and_answers_the_same_from_what_it_kept(library, twins, between, monkeypatch):
    """The Querier keeps each entry's NPZ, its command's ID-model record and its stored path after their first use: a
    fresh Querier reads each entry's file once over two queries, and both answers are the warm fixture's (every number
    but the timings), as are the records CappedIDModel keeps (the ID model's own, not recomputed)."""
    from plir_twin.library import query as Q

    reads = []
    monkeypatch.setattr(Q, "stored", lambda e, _f=Q.stored: reads.append(e.id) or _f(e))
    fresh = Querier(Library.open(library[0], twins.params), twins)
    first, again = (fresh.query(parse({"instance": {"class": CLASS, "dimensions": _dims(0.21)}}, "between")) for _ in range(2))
    assert sorted(reads) == sorted(set(reads)) and len(reads) == 4  # both lengths, both grippers: each file once
    strip = lambda s: {k: v for k, v in s.items() if k not in ("query_s", "verify_s", "computing_charge_C", "passes")}  # noqa: E731
    assert strip(first.summary()) == strip(again.summary()) == strip(between.summary())
    for a, b in zip(first.passes, between.passes):
        assert a.charge_C == b.charge_C and np.array_equal(a.command.interval_times_s, b.command.interval_times_s)
    cmd = first.passes[0].command
    capped = Q.CappedIDModel(twins, {"torque": 0.5, "speed": 0.8, "current": 1.0})
    raw, own = capped.raw(cmd), IDModelEvaluator(twins).evaluate(cmd)
    assert capped.raw(cmd) is raw and raw.charge_C == own.charge_C and raw.limit_ratio == own.limit_ratio
    assert capped.evaluate(cmd).limit_ratio["torque"] == own.limit_ratio["torque"] / 0.5


def test_the_cli_answers_with_json_and_text(library, tmp_path, capsys):
    f = _instance(tmp_path, _toml(0.18))
    assert main(["library", "query", str(library[0]), str(f), "--json"]) == 0
    s = json.loads(capsys.readouterr().out)
    assert s["class"] == CLASS and s["instance"] == _dims(0.18) and s["success"] and not s["refined"]
    assert [p["entry"]["id"] for p in s["passes"]] == [f"{CLASS}-front-0", f"{CLASS}-rear-0"]
    assert main(["library", "query", str(library[0]), str(f)]) == 0
    out = capsys.readouterr().out
    assert f"front gripper: nearest entry {CLASS}-front-0 (length 0.18, drop 0.09, width 0.1; ok), distance 0.000; answer as stored" in out
    assert "P(limit broken) torque 0.000, speed 0.125, current 0.000; P(collision) 0.000; P(clearance below) 0.250" in out


def test_a_marked_nearest_entry_is_no_answer_exit_3(library, tmp_path, capsys):
    marked = tmp_path / "marked"
    shutil.copytree(library[0], marked)
    index = json.loads((marked / "index.json").read_text())
    index["entries"][0].update(status="marked", marks=["P(speed limit broken) = 0.312 > 0.05 over 16 perturbed twins (seed 0)"])
    (marked / "index.json").write_text(json.dumps(index))
    assert main(["library", "query", str(marked), str(_instance(tmp_path, _toml(0.18))), "--json"]) == 3
    out, err = capsys.readouterr()
    s = json.loads(out)
    assert not s["success"] and s["passes"][0]["entry"]["status"] == "marked" and s["passes"][1]["success"]
    assert "the nearest entry suspension_clamp-front-0 is marked (P(speed limit broken) = 0.312" in s["reason"]
    assert err.count("\n") == 1 and err.startswith("plir: no acceptable answer: front: the nearest entry suspension_clamp-front-0 is marked")


def test_another_parameter_set_is_refused_exit_2_naming_the_parameter(library, tmp_path, capsys):
    overlay = _instance(tmp_path, "[actuator.rear_arm]\nstatic_friction = 0.045\n", "overlay.toml")
    assert main(["--params", str(overlay), "library", "query", str(library[0]), str(_instance(tmp_path, _toml(0.18)))]) == 2
    out, err = capsys.readouterr()
    assert out == "" and err.count("\n") == 1 and "Traceback" not in err
    assert "built for another parameter set (rear_arm.static_friction: library default, asked 0.045)" in err


@pytest.mark.parametrize("text, named", [
    (f'[instance]\nklass = "{CLASS}"\n', "[instance] unknown key 'klass'"),
    (f'[instance]\nclass = "{CLASS}"\ndimensions = {{ length = "long", drop = 0.09, width = 0.1 }}\n', "instance.dimensions.length: expected a number"),
    (f'waypoints = [[0, 0, 0.15], [0, 0, 0.6]]\n{_toml(0.2)}', "waypoints: not allowed beside [instance]"),
    ('[instance]\nclass = "insulator"\ndimensions = { length = 0.2 }\n', "unknown obstacle class 'insulator' (known: dead_end"),
    (_toml(0.2).replace("width", "height"), "class suspension_clamp: unknown dimension 'height'"),
    (_toml(0.30), "class suspension_clamp: dimension 'length' = 0.3 m is outside its range 0.18 to 0.26 m"),
    ('[instance]\nclass = "spacer"\ndimensions = { length = 0.08, reach = 0.25, drop = 0.05 }\n',
     "no front entry of class spacer (the library's classes: suspension_clamp)"),
])
def test_a_bad_instance_is_refused_exit_2_naming_the_key(library, tmp_path, capsys, text, named):
    assert main(["library", "query", str(library[0]), str(_instance(tmp_path, text))]) == 2
    out, err = capsys.readouterr()
    assert out == "" and err.count("\n") == 1 and named in err, err


def test_the_instance_table_parses_to_the_class_key_and_float_dimensions():
    s = parse({"instance": {"class": CLASS, "dimensions": {"length": 0.2, "drop": 0.09, "width": 1}}}, "t")
    assert s.instance == {"class": CLASS, "dimensions": {"length": 0.2, "drop": 0.09, "width": 1.0}}
    assert type(s.instance["dimensions"]["width"]) is float and s.waypoints.shape == (0, 3)
    assert parse({"waypoints": [[0, 0, 0.15], [0, 0, 0.6]]}).instance is None
    with pytest.raises(ScenarioError, match=r"t: instance.dimensions: expected a table"):
        parse({"instance": {"class": CLASS, "dimensions": 0.2}}, "t")
    with pytest.raises(ScenarioError, match=r"t: interval_times: not allowed beside \[instance\]"):
        parse({"instance": {"class": CLASS, "dimensions": {"length": 0.2}}, "interval_times": [1.0]}, "t")
    with pytest.raises(ClassError, match="dimension 'drop' missing"):
        get(CLASS).check({"length": 0.2, "width": 0.1})


# ---------------------------------------------------------------- the shipped library (clamp_spacer.toml's build)
@pytest.fixture(scope="module")
def shipped(twins):
    from plir_twin.resources import data_path

    return Querier(Library.open(data_path("library", "clamp_spacer"), twins.params), twins)


def _ask(querier, cls, **dims):
    return querier.query(parse({"instance": {"class": cls, "dimensions": dims}}, "test"))


def test_of_entries_as_near_the_first_acceptable_as_stored_is_the_answer(shipped):
    """A clamp midway between four grid points (0.20 m long, 0.08 m deep): the four entries are as near (0.354 in the
    normalised space); the first by id, 0.22 x 0.07 m, does not clear it as stored (measured), the next, 0.22 x 0.09 m,
    does, as stored, with no rollout."""
    r = _ask(shipped, CLASS, length=0.20, drop=0.08, width=0.10)
    f = r.passes[0]
    assert r.success and f.entry.dimensions == {"length": 0.22, "drop": 0.09, "width": 0.10}
    assert f.distance == pytest.approx(np.hypot(0.25, 0.25), abs=1e-9) and f.sim_record is None and not f.refined
    assert f.note == f"entry {CLASS}-front-004 as stored (as near as {CLASS}-front-003, which does not clear it)"
    assert f.clearance["commanded"]["distance_m"] >= 0.02 and f.clearance["simulated"]["distance_m"] >= 0.02
    assert r.verify_s == 0.0


def test_an_answer_from_the_neighbours_is_checked_on_the_entries_twins_and_a_failing_one_gives_way_to_a_stored_entry(shipped):
    """A spacer 0.10 m long reaching 0.15 m: the rear pass's nearest entry (0.09 x 0.15 m) does not clear it; the
    neighbours' refined and slowed answer keeps the clearance and the nominal twin's limits but breaks the speed limit on
    30 of the entry's 32 perturbed twins (measured: P 0.938), so it is not acceptable; the nearest entry that is,
    0.09 x 0.25 m as stored, answers instead, and the failed answer's figures are kept."""
    r = _ask(shipped, "spacer", length=0.10, reach=0.15, drop=0.05)
    rear = r.summary()["passes"][1]
    assert r.success and rear["entry"]["id"] == "spacer-rear-004" and rear["simulated_path"] == "stored"
    assert rear["refinement"]["used"] == "stored (fallback)" and rear["answer_ensemble"] is None
    failed = rear["refinement"]["answer_ensemble"]
    assert failed["samples"] == 32 and failed["p_limit"]["speed"] == pytest.approx(30 / 32) and failed["p_collision"] == 0.0
    assert "the answer from the neighbours was not acceptable: the refined slowed x1.033 answer is not checked by the library's build" in rear["note"]
    assert "P(speed limit broken) = 0.938 > 0.05 over 32 perturbed twins" in rear["note"]
    assert rear["charge_C"] == shipped.library.entries_of("spacer", "rear")[4].metrics["charge_C"]


def test_where_neither_pass_of_the_neighbours_serves_both_come_from_one_grid_point(shipped):
    """A clamp 0.19 m long: the front pass recalls 0.18 x 0.09 m as stored, but no rear answer starts where that one ends
    and clears it (the interpolation comes 7.1 mm from the clamp, measured); the nearest grid point whose two entries
    both clear it as stored, 0.22 x 0.09 m, answers both passes."""
    r = _ask(shipped, CLASS, length=0.19, drop=0.09, width=0.10)
    assert r.success, r.reason
    assert [p.entry.id for p in r.passes] == [f"{CLASS}-front-004", f"{CLASS}-rear-004"]
    assert all(p.note.startswith(f"entries {CLASS}-front-004 and {CLASS}-rear-004 as stored, the nearest grid point") for p in r.passes)
    assert "7.1 mm" in r.passes[1].note
    f, b = r.passes
    assert b.command.waypoints[0].tolist() == [0.0, 0.0, f.command.waypoints[-1][2]]  # the rear starts where the front ends
