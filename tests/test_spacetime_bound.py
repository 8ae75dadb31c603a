"""J_LB (plir_twin.optimise.bound): each term against a hand computation from the parameters, and the bound below the
charge of every command tried (random feasible times, the time-scaled baseline, ITO, spacetime; ID model, perfect
tracking, closed loop)."""

import math

import numpy as np
import pytest
from conftest import ROOT

from plir_twin.exceptions import ScenarioError
from plir_twin.model.twin import Twin
from plir_twin.optimise import intervals, spacetime
from plir_twin.optimise.bound import lower_bound, scenario_bound
from plir_twin.params import Params
from plir_twin.scenario import load
from plir_twin.sim.dynamics import tracking_charge
from plir_twin.sim.evaluator import ClosedLoopEvaluator, IDModelEvaluator
from plir_twin.sim.solver import command_at, solve, waypoint_angles

SC = ROOT / "experiments" / "scenarios"
#: Table A.1 (gripper, rear and front arm) and A.2 (core), motor side, as models/README.md lists them: by hand here.
ARM = {"r": 488.0, "k": 0.019, "F_C": 0.0171, "B": 5.71e-5}
CORE = {"r": 516.0, "k": 0.007, "F_C": 0.002, "B": 2.2e-6}
V, I_C = 12.0, 0.75


@pytest.fixture(scope="module")
def twin():
    return Twin(Params(), "front")


@pytest.fixture(scope="module")
def clamp():
    return load(SC / "clamp.toml")


def _dq(twin, sc):
    q = waypoint_angles(twin.kinematics, sc.waypoints)
    return q[0], q[-1], np.abs(q[-1] - q[0])


def test_each_term_is_the_hand_computation_from_tables_a1_a2(twin, clamp):
    q0, q1, dq = _dq(twin, clamp)
    acts = [ARM, ARM, CORE, ARM]  # gripper, rear_arm, core, front_arm
    assert twin.joints == ("gripper", "rear_arm", "core", "front_arm")
    b = lower_bound(twin, q0, q1)
    t_min = max(d * a["r"] * a["k"] / V for d, a in zip(dq, acts))  # |dq| over the no-load speed V / (r k_phi)
    assert b.min_duration_s == pytest.approx(t_min, rel=1e-9)
    assert b.no_load_speed_rad_s[1] == pytest.approx(12.0 / (488 * 0.019), rel=1e-9)  # 1.294 rad/s
    e_coul = sum(a["F_C"] * a["r"] * d for d, a in zip(dq, acts))
    assert b.coulomb_C == pytest.approx(e_coul / V, rel=1e-9)
    c = sum(a["B"] * a["r"] ** 2 * d**2 for d, a in zip(dq, acts))
    t_star = math.sqrt(c / (V * I_C))  # d/dT (I_C T + c / (V T)) = 0; above T_min on the clamp
    assert t_star > t_min
    assert b.duration_s == pytest.approx(t_star, rel=1e-9)
    assert b.viscous_C == pytest.approx(c / (V * t_star), rel=1e-9)
    assert b.component_C == pytest.approx(I_C * t_star, rel=1e-9)
    assert b.charge_C == pytest.approx(I_C * t_star + (b.lift_J + e_coul + c / t_star) / V, rel=1e-9)
    assert b.load_C == pytest.approx(b.lift_J / V, rel=1e-12)
    # the magnitudes (clamp.toml, the defaults): 0.615 s, 1.31 C of Coulomb friction, 3.46 C in all
    assert (round(b.min_duration_s, 3), round(b.coulomb_C, 2), round(b.charge_C, 2)) == (0.615, 1.31, 3.46)


def test_the_lift_is_the_gravity_work_along_any_path(twin, clamp):
    """E_lift (from the bodies' masses and heights at the two ends) against the work of the ID model's gravity torques
    integrated along two different paths (the baseline and ITO's times): the same to 1e-4 J, and the ID model's
    inertial torques do no net work from rest to rest."""
    q0, q1, _ = _dq(twin, clamp)
    b = lower_bound(twin, q0, q1)
    ev = IDModelEvaluator(twin.params)
    for r in (solve(clamp, twin).command.interval_times_s, [0.5, 1.2, 0.4]):
        rec = ev.evaluate(command_at(clamp, r, twin))
        w_static = np.trapezoid((rec.tau_static * rec.theta_dot).sum(axis=1), rec.time_s)
        w_dynamic = np.trapezoid((rec.tau_dynamic * rec.theta_dot).sum(axis=1), rec.time_s)
        assert w_static == pytest.approx(b.lift_J, abs=1e-4)
        assert abs(w_dynamic) < 1e-4
    assert b.lift_J == pytest.approx(1.4016, abs=1e-3)  # 6.2 kg's centre of mass 2.3 cm nearer the line


def test_id_bound_has_no_friction_and_a_lowered_end_gives_no_load_term(twin):
    sc = load(SC / "jumper.toml")
    q0, q1, dq = _dq(twin, sc)
    b = lower_bound(twin, q0, q1, "id")
    assert b.lift_J < 0  # the jumper ends lower: gravity pays, the ID model's bound is I_C T_min alone
    assert (b.coulomb_C, b.viscous_C) == (0.0, 0.0)
    assert b.duration_s == b.min_duration_s
    assert b.charge_C == pytest.approx(I_C * max(dq[1] * 488 * 0.019 / V, dq[3] * 488 * 0.019 / V, dq[0] * 488 * 0.019 / V), rel=1e-9)
    t = lower_bound(twin, q0, q1, "tracking")
    assert t.charge_C > b.charge_C
    assert t.load_C < 0 and t.charge_C == pytest.approx(t.component_C + t.coulomb_C + t.viscous_C + t.load_C, rel=1e-12)


def test_unknown_model_refused(twin, clamp):
    q0, q1, _ = _dq(twin, clamp)
    with pytest.raises(ScenarioError, match="bound model must be one of tracking, id"):
        lower_bound(twin, q0, q1, "closed")


@pytest.mark.parametrize("name", ["clamp", "ito_trajectory_1", "tro_trajectory_2", "jumper"])
def test_below_every_feasible_command_on_the_id_model_and_perfect_tracking(twin, name):
    """Random interval times (40 per case, seeded), those within every limit: the ID model's J above the ID bound,
    perfect tracking's charge above the tracking bound; the closest approach is printed into the assertion."""
    sc = load(SC / f"{name}.toml")
    ev = IDModelEvaluator(twin.params)
    b_id, b_tr = scenario_bound(sc, twin, "id"), scenario_bound(sc, twin)
    base = solve(sc, twin).command.interval_times_s
    rng = np.random.default_rng(0)
    gaps, n = [], 0
    for _ in range(40):
        rec = ev.evaluate(command_at(sc, np.clip(base * rng.uniform(0.5, 1.6, len(base)), 0.05, 3.0), twin))
        if max(rec.limit_ratio.values()) > 1.0:
            continue
        n += 1
        gaps.append(min(rec.charge_C - b_id.charge_C, tracking_charge(rec, twin.params) - b_tr.charge_C))
    assert n >= 10 and min(gaps) > 0, (n, min(gaps))


def test_below_baseline_ito_and_spacetime_on_the_id_model(twin):
    sc = load(SC / "ito_trajectory_1.toml")
    b = scenario_bound(sc, twin, "id")
    ev = IDModelEvaluator(twin.params)
    base = ev.evaluate(solve(sc, twin).command)
    ito = intervals.optimise(sc, "ito", ev)
    st = spacetime.optimise(sc, ev, seed=0, start_times=ito.x, population=4, max_generations=3, restarts=0)
    for J in (base.charge_C, ito.record.charge_C, st.record.charge_C):
        assert b.charge_C < J
    assert b.charge_C < 0.6 < 2.0 < st.record.charge_C  # the ID bound 0.55 C, ITO near 3.4 C: far below


def test_below_the_closed_loop_baseline(twin, clamp):
    """One closed-loop rollout of clamp.toml's time-scaled baseline: its J (eq. 2.33 over the window) above J_LB."""
    b = scenario_bound(clamp, twin)
    rec = ClosedLoopEvaluator(twin.params).evaluate(solve(clamp, twin).command)
    assert b.charge_C < rec.charge_C
    assert rec.charge_C > 2 * b.charge_C  # the closed loop pays far more friction (and lag) than the bound's minimum


def test_reference_is_ito_where_feasible_and_pushed_waypoints_on_the_clamp():
    """trajectory 1 (no obstacle): J_ref is guarded ITO's. clamp.toml on the ID model: ITO's own result runs the front
    arm into the clamp; the reference pushes the intermediate waypoints along the clearance gradient until ITO's result
    keeps the 10 mm, measured here again from its waypoints and times by the guard's own clearance check."""
    from dataclasses import replace

    from plir_twin.optimise.guard import Constraint
    from plir_twin.optimise.reference import clearance_gradient, feasible_reference

    ev = IDModelEvaluator()
    t1 = load(SC / "ito_trajectory_1.toml")
    ito = intervals.optimise(t1, "ito", ev)
    ref = feasible_reference(t1, ev, ito)
    assert (ref.kind, ref.push_m, ref.charge_C) == ("ito", 0.0, ito.record.charge_C)
    clamp = load(SC / "clamp.toml")
    ito = intervals.optimise(clamp, "ito", ev)
    assert not ito.best.feasible and "collides" in ito.reason
    ref = feasible_reference(clamp, ev, ito)
    assert ref.kind == "pushed" and ref.feasible and 0.0 < ref.push_m <= 0.08
    assert [s for s, ok, _ in ref.tried if not ok and s >= ref.push_m] == []  # every push at or past the one kept was not infeasible
    assert any(not ok and s < ref.push_m for s, ok, _ in ref.tried)  # a smaller push was tried and failed: the least push found
    moved = np.asarray(ref.waypoints) - np.asarray(clamp.waypoints)
    assert np.allclose(moved[[0, -1]], 0.0) and np.linalg.norm(moved) == pytest.approx(ref.push_m, rel=1e-9)
    sc = replace(clamp, waypoints=np.asarray(ref.waypoints))
    rec = ev.evaluate(command_at(sc, ref.interval_times_s))
    c = Constraint(sc, ev).measure(rec)["commanded"]
    assert c.obstacles.distance_m >= 0.010 and max(rec.limit_ratio.values()) <= 1.0 + 1e-9
    assert rec.charge_C == pytest.approx(ref.charge_C, rel=1e-9)
    # the gradient's direction raises the commanded clearance at ITO's times
    g = clearance_gradient(clamp, ev, ito.x)
    d = np.zeros((4, 3))
    d[1:-1] = g / np.linalg.norm(g)

    def dist(w):
        s2 = replace(clamp, waypoints=w)
        return Constraint(s2, ev).measure(ev.evaluate(command_at(s2, ito.x)))["commanded"].obstacles.distance_m

    w0 = np.asarray(clamp.waypoints, float)
    assert dist(w0 + 0.005 * d) > dist(w0) + 0.002


def test_rear_gripper_manoeuvre_bound_on_its_own_twin():
    """A rear pass (the demo's second) is bounded on the rear configuration's Twin, whose joints run the other way."""
    rear = Twin(Params(), "rear")
    sc = load(SC / "clamp.toml")
    q0, q1, dq = _dq(rear, sc)
    b = lower_bound(rear, q0, q1)
    assert b.joints == rear.joints and b.coulomb_C == pytest.approx(sum(0.0171 * 488 * d for d in np.delete(dq, 2)) / V + 0.002 * 516 * dq[2] / V)
