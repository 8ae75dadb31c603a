"""plir_twin.identify.checks: issue 27 Decision 3's held-out checks, judged on hand-made values."""

import pytest

from plir_twin.identify import checks


def _check(key):
    return next(c for c in checks.EFFECTIVE if c["key"] == key)


def test_the_targets_file_holds_decision_3s_checks():
    keys = [c["key"] for c in checks.EFFECTIVE]
    assert keys == ["ito1_full_r_s", "ito1_full_C", "ito1_full_limit_ratio", "congruity_ito1_s", "congruity_clamp_s", "clamp_full_r_s",
                    "lab_median_A", "lab_lag_s", "lab_windup_A", "lab_spikes", "lab_charge_ratio"]
    assert _check("ito1_full_r_s")["dissertation"] == [1.2, 0.7] and _check("ito1_full_C")["dissertation"] == 6.71
    assert _check("clamp_full_r_s")["dissertation"] == [0.7, 0.6, 0.5] and _check("lab_charge_ratio")["tolerance"] == 1.3


def test_judge_interval_times_per_interval():
    c = _check("ito1_full_r_s")
    j = checks.judge(c, [1.12, 0.79])
    assert j["met"] and j["miss"] == pytest.approx(0.09)
    j = checks.judge(c, [1.12, 0.81])
    assert not j["met"] and j["miss"] == pytest.approx(0.11)
    assert not checks.judge(c, [1.2, 0.7, 0.1])["met"]  # a different number of intervals


def test_judge_relative_charge_bounds_and_ratio():
    assert checks.judge(_check("ito1_full_C"), 6.71 * 0.86)["met"] and not checks.judge(_check("ito1_full_C"), 6.71 * 1.16)["met"]
    assert checks.judge(_check("ito1_full_C"), 6.04)["miss"] == pytest.approx(6.04 / 6.71 - 1)
    assert checks.judge(_check("ito1_full_limit_ratio"), 1.0)["met"] and not checks.judge(_check("ito1_full_limit_ratio"), 1.01)["met"]
    assert checks.judge(_check("lab_median_A"), 4.99)["met"] and not checks.judge(_check("lab_median_A"), 5.0)["met"]
    assert checks.judge(_check("lab_spikes"), 1)["met"] and not checks.judge(_check("lab_spikes"), 0)["met"]
    ratio = _check("lab_charge_ratio")
    assert checks.judge(ratio, 1.29)["met"] and checks.judge(ratio, 1 / 1.29)["met"]
    assert not checks.judge(ratio, 1.31)["met"] and not checks.judge(ratio, 0.76)["met"]


def _runs(clamp_lag, jumper_lag, windups, medians, ratios, spikes):
    lab = {}
    for name, lag, w, m, r, s in zip(("clamp", "jumper"), (clamp_lag, jumper_lag), windups, medians, ratios, spikes):
        lab[name] = {"breakaway_lag_s": lag, "hold_windup_A": w, "current": {"median_A": m, "isolated_spikes": s}, "charge_ratio": r}
    opt = lambda r, c=6.0: {"r_s": r, "charge_C": c, "limit_ratio": {"torque": 0.3, "speed": 0.99, "current": 0.7}}  # noqa: E731
    return {"ito1_full": opt([1.12, 0.79]), "ito1_id": opt([1.09, 0.66]), "clamp_full": opt([0.69, 0.85, 0.42]),
            "clamp_id": opt([0.60, 0.83, 0.46]), "lab": lab}


def test_effective_values_take_the_worse_lab_test():
    runs = _runs([0.2, None, 0.05, 0.1], [0.03, 0.06, 0.0, 0.02], ([0.1, 1.2, 0.0, -0.2], [0.3, 0.0, 0.0, 0.0]), (4.1, 6.7), (1.2, 0.7), (3, 0))
    v = checks.effective_values(runs)
    assert v["lab_median_A"] == 6.7 and v["lab_lag_s"] == 0.06 and v["lab_windup_A"] == 0.3 and v["lab_spikes"] == 0
    assert v["lab_charge_ratio"] == 0.7  # |log 0.7| > |log 1.2|
    assert v["congruity_ito1_s"] == pytest.approx(0.13) and v["congruity_clamp_s"] == pytest.approx(0.09)
    assert v["ito1_full_limit_ratio"] == 0.99
    judged = checks.effective(runs)
    assert [k for k, j in judged.items() if not j["met"]] == ["clamp_full_r_s", "lab_median_A", "lab_lag_s", "lab_spikes", "lab_charge_ratio"]


def test_effective_table_one_column_per_set_with_the_reason_where_not_met():
    runs = _runs([0.2, None, 0.05, 0.1], [0.03, 0.06, 0.0, 0.02], ([0.1, 1.2, 0.0, -0.2], [0.3, 0.0, 0.0, 0.0]), (4.1, 6.7), (1.2, 0.7), (3, 0))
    good = _runs([0.2, 0.1, 0.1, 0.1], [0.15, 0.1, 0.1, 0.1], ([0.1, 1.2], [0.3, 0.2]), (4.1, 4.9), (1.2, 1.1), (3, 2))
    text = checks.effective_table({"one": checks.effective(runs), "two": checks.effective(good)})
    lines = text.splitlines()
    assert lines[0].count("|") == 6 and "one" in lines[0] and "two" in lines[0]
    median = next(row for row in lines if row.startswith("| lab stand-in, clamp and jumper tests"))
    assert "6.7: **not met**, 6.7 against below 5" in median and "4.9: met" in median
    clamp = next(row for row in lines if row.startswith("| closed-loop ITO of the clamp"))
    assert "**not met**, 0.25 s off on its worst interval (tolerance 0.1 s)" in clamp


def test_the_clamps_interval_2_is_set_by_the_front_arms_no_load_speed_on_the_overlay():
    """interval_scan on the effective-friction overlay (1.13 kg, V_max 8.40 V): at Section 6.1.1's r = [0.7, 0.6, 0.5] s
    the front arm is the fastest joint and needs more than 1.2 times its no-load speed V_max / (k_phi r) (eq. 2.21 at
    I = 0; the light robot draws almost no current, so its speed ratio is that quotient), while no torque is near its
    limit; with interval 2 at 0.9 s it is within its limit, and the 0.6 s point is penalised (eq. 4.3)."""
    from conftest import ROOT

    from plir_twin.identify.checks import interval_scan
    from plir_twin.params import load

    p = load(ROOT / "models" / "simulink_effective.toml")
    at, slow = interval_scan("clamp_lab.toml", p, (0.7, 0.6, 0.5), 1, [0.6, 0.9], closed_loop=False)
    no_load = p["front_arm.supply_voltage"] / (p["front_arm.motor_constant"] * p["front_arm.gear"])
    assert no_load == pytest.approx(0.906, abs=1e-3)
    assert at["r_s"] == [0.7, 0.6, 0.5] and slow["r_s"] == [0.7, 0.9, 0.5]
    assert at["speed_joint"] == "front_arm" and at["speed_joint_peak_rad_s"] > 1.2 * no_load
    assert max(at["id_speed_ratio"]) == pytest.approx(at["speed_joint_peak_rad_s"] / no_load, rel=0.02)
    assert at["id_limit_ratio"]["torque"] < 0.15 and at["id_cost_C"] > at["id_J_C"] + 10.0
    assert max(slow["id_speed_ratio"]) < 1.0 and slow["id_cost_C"] == slow["id_J_C"]
    assert "full_J_C" not in at


def test_trajectory_1s_closed_loop_j_falls_past_the_front_arms_speed_boundary_on_the_overlay():
    """interval_scan on the effective-friction overlay at Table 4.2's interval 1 = 1.2 s: the front arm's speed binds on both
    models (eq. 2.21; no torque near its limit). At Table 4.2's r = [1.2, 0.7] s the ID model is inside its limits while the
    closed loop is on its boundary, its limit lowered by the armature current's I R, at least the overlay's friction current
    tau_C / k_phi + B r omega / k_phi at that speed (Table A.1 x the overlay's scale). Lengthening interval 2 to 0.825 s the
    ID model's J rises, the closed loop's falls: perfect tracking's load, Coulomb and viscous charges rise, the rotor
    inertia's (J_m r theta_ddot, Table A.1) falls by more."""
    from conftest import ROOT

    from plir_twin.identify.checks import interval_scan
    from plir_twin.params import load

    p = load(ROOT / "models" / "simulink_effective.toml")
    at, slow = interval_scan("tro_trajectory_1.toml", p, (1.2, 0.7), 1, [0.7, 0.825], terms=True)
    fa = {k: p[f"front_arm.{k}"] for k in ("supply_voltage", "motor_constant", "gear", "resistance", "coulomb_friction", "viscous_friction")}
    rk = fa["motor_constant"] * fa["gear"]
    for row in (at, slow):
        assert row["speed_joint"] == "front_arm" and row["full_speed"]["joint"] == "front_arm"
        assert row["id_limit_ratio"]["torque"] < 0.15 and row["full_limit_ratio"]["torque"] < 0.5
    assert max(at["id_speed_ratio"]) < 0.95 and at["id_cost_C"] == at["id_J_C"]
    f = at["full_speed"]
    assert 0.98 < max(f["ratio"]) < 1.02 and max(f["ratio"]) == pytest.approx(at["full_limit_ratio"]["speed"], rel=1e-9)
    assert f["limit_rad_s"] == pytest.approx((fa["supply_voltage"] - f["current_A"] * fa["resistance"]) / rk, rel=1e-9)
    friction_A = (fa["coulomb_friction"] + fa["viscous_friction"] * fa["gear"] * f["speed_rad_s"]) / fa["motor_constant"]
    assert 0.5 < friction_A < f["current_A"] and f["limit_rad_s"] < 0.95 * f["no_load_rad_s"]
    assert slow["id_J_C"] > at["id_J_C"] + 0.1 and slow["full_J_C"] < at["full_J_C"] - 0.1
    assert max(slow["full_limit_ratio"].values()) < 1.0
    ta, ts = at["tracking_C"], slow["tracking_C"]
    assert ta["load"] == pytest.approx(at["id_J_C"], rel=1e-6)
    assert ts["+viscous"] > ta["+viscous"] + 0.05
    assert (ts["+rotor"] - ts["+viscous"]) < (ta["+rotor"] - ta["+viscous"]) - 0.3


def test_scan_summary_finds_the_boundaries_floors_and_ripples():
    def row(r1, id_j, id_ratio, j, jp, ratio):
        return {"r_s": [1.2, r1], "id_J_C": id_j, "id_limit_ratio": {"speed": id_ratio}, "full_J_C": j, "full_cost_C": jp,
                "full_limit_ratio": {"speed": ratio, "torque": 0.3}}

    rows = [row(0.6, 2.0, 1.02, 7.0, 9.0, 1.05), row(0.7, 2.1, 0.99, 6.7, 6.8, 1.001), row(0.8, 2.2, 0.97, 6.5, 6.5, 0.99),
            row(0.9, 2.3, 1.01, 6.6, 6.6, 0.98), row(1.0, 2.4, 0.96, 6.55, 6.55, 0.97), row(1.1, 2.5, 0.95, 6.7, 6.7, 0.96)]
    s = checks.scan_summary(rows, 1)
    assert s["id_boundary_s"] == 1.0  # 0.9 breaks the ID limit again: the boundary is where every later value is within
    assert s["full_boundary_s"] == 0.8 and s["id_floor_s"] == 0.6 and s["id_floor_C"] == 2.0
    assert s["full_floor_s"] == 0.8 and s["full_optimum_C"] == 6.5 and s["full_J_range_C"] == (6.5, 6.7)
    assert s["full_local_minima_s"] == [0.8, 1.0]
    assert checks.scan_summary([row(0.6, 2.0, 1.1, 7.0, 9.0, 1.2)], 1)["full_boundary_s"] is None
