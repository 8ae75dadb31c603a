"""plir bench's online row (g): clamp_auto.toml through plir_twin.optimise.online, its share and per-evaluation time."""

import json

import pytest

from plir_twin.apps.bench import format_report
from plir_twin.optimise.online import PAYS_SHARE


def test_online_row_reports_the_share_and_the_cpu_time_per_evaluation(bench_json):
    rc, out, err = bench_json  # plir bench --json's online row: online_row() in a real process (conftest.bench_json)
    assert rc == 0, err
    o = json.loads(out)["online"]
    assert [p["gripper"] for p in o["passes"]] == ["front", "rear"]  # the automatic pass: both grippers
    assert o["evaluations"] == sum(p["evaluations"] for p in o["passes"]) > 0
    assert o["optimise_cpu_s"] == pytest.approx(sum(p["optimise_cpu_s"] for p in o["passes"]))
    assert o["cpu_per_evaluation_s"] == pytest.approx(o["optimise_cpu_s"] / o["evaluations"])
    for p in o["passes"]:
        assert p["cpu_per_evaluation_s"] == pytest.approx(p["optimise_cpu_s"] / p["evaluations"])
        assert p["computing_charge_C"] == pytest.approx(0.75 * p["optimise_cpu_s"])  # eq. 4.5 at I_C = 0.75 A
    assert o["computing_charge_C"] == pytest.approx(0.75 * o["optimise_cpu_s"])
    if o["saved_C"] > 0:
        assert o["computing_share"] == pytest.approx(o["computing_charge_C"] / o["saved_C"])
        assert o["pays"] == (o["computing_share"] <= PAYS_SHARE)
    else:
        assert o["computing_share"] is None and o["pays"] is False
    assert o["saved_C"] >= 0.0 and o["pays_share"] == PAYS_SHARE
    # the verdict is of a measured CPU time (a loaded machine may make a paying pass not pay): its reason says so
    assert o["success"] or "does not pay" in o["reason"]
    line = format_report.__globals__["_online_line"](o)
    assert line.startswith("  (g) online, ") and f"{o['evaluations']} evaluations" in line
