"""Spatio-temporal optimisation (plir_twin.optimise.spacetime): variables, bad input, guardrails, determinism, batches."""

import json
from dataclasses import replace

import numpy as np
import pytest

from plir_twin.exceptions import ScenarioError
from plir_twin.optimise import spacetime
from plir_twin.params import Params
from plir_twin.plan.clearance import clearance
from plir_twin.scenario import from_waypoints, load
from plir_twin.sim.evaluator import IDModelEvaluator
from tests.conftest import ROOT

TRAJ1 = [(0, 0, 0.15), (0, 0.1, 0.4), (0, 0, 0.6)]
CLAMP = load(ROOT / "experiments/scenarios/clamp.toml")


def test_the_variables_are_the_intermediate_waypoints_in_their_box_clipped_to_the_admissible_region_and_the_times():
    sp = spacetime.space(CLAMP, 0.05)
    assert sp.dim == 2 * 3 + 3 and sp.n_wp == 2 and sp.n == 3
    # waypoint 1 (0, 0.08, 0.23): x in [-0.05, 0] (x <= 0, below the line), y in [0.03, 0.13], z in [0.18, 0.28]
    assert np.allclose(sp.lo[:3], [-0.05, 0.03, 0.18]) and np.allclose(sp.hi[:3], [0.0, 0.13, 0.28])
    assert sp.physical_hi[0] and not sp.physical_lo[0] and not sp.physical_lo[1]  # x = 0 is the region's face, not the box's
    assert np.allclose(sp.lo[6:], 0.3) and np.allclose(sp.hi[6:], 2.0)  # ITO's bounds (Section 4.2.3)
    w, r = sp.decode(sp.encode(CLAMP.waypoints, [0.7, 0.6, 0.5]))
    assert np.allclose(w, CLAMP.waypoints) and np.allclose(r, [0.7, 0.6, 0.5])


def test_bad_input_a_box_with_no_admissible_point_a_clearance_no_path_meets_a_population_too_small():
    over = from_waypoints([(0, 0, 0.15), (0.2, 0.05, 0.4), (0, 0, 0.6)])  # 20 cm above the line: the 5 cm box stays above it
    with pytest.raises(ScenarioError, match=r"waypoints\[1\].*no admissible point"):
        spacetime.space(over, 0.05)
    with pytest.raises(ScenarioError, match="box"):
        spacetime.space(CLAMP, 0.0)
    # clamp.toml's final pose leaves about 1.1 cm between the front arm and the clamp (issue 16): 2 cm is impossible
    strict = replace(CLAMP, avoidance=replace(CLAMP.avoidance, clearance=0.02))
    with pytest.raises(ScenarioError, match=r"clearance 0.02 m cannot be met by any path: at the last waypoint .* 1[01]\.\d mm"):
        spacetime.optimise(strict, "id", max_generations=1)
    with pytest.raises(ScenarioError, match="population must be >= 4"):
        spacetime.optimise(from_waypoints(TRAJ1), "id", population=3)


def test_never_worse_than_the_start_seeded_and_deterministic_on_the_id_model():
    sc = from_waypoints(TRAJ1)
    a = spacetime.optimise(sc, "id", seed=3, population=6, max_generations=6)
    b = spacetime.optimise(sc, "id", seed=3, population=6, max_generations=6)
    c = spacetime.optimise(sc, "id", seed=4, population=6, max_generations=6)
    assert a.x == b.x and a.cost_C == b.cost_C and [g.best_C for g in a.history] == [g.best_C for g in b.history]
    assert a.trace != c.trace  # another seed draws other points
    assert a.cost_C <= a.start.cost_C and a.best.feasible and max(a.record.limit_ratio.values()) <= 1.0 + 1e-9
    assert a.generations == 6 and a.evaluations == len(a.trace)
    assert not a.success and "did not converge" in a.reason  # 6 generations: stopped on the budget, honestly
    w = np.asarray(a.record.waypoints)
    assert np.allclose(w[[0, -1]], np.asarray(TRAJ1)[[0, -1]])  # the ends stay
    assert np.all(np.abs(w[1] - np.asarray(TRAJ1[1])) <= spacetime.BOX_M + 1e-12) and w[1][0] <= 0 and w[1][1] >= 0
    assert all(0.3 <= r <= 2.0 for r in a.record.interval_times_s)


def test_a_restart_cut_short_leaves_the_converged_run_standing_unless_it_was_still_improving():
    sc = from_waypoints(TRAJ1)
    kw = dict(seed=0, population=4, stall_generations=4, restarts=2, workers=1)
    one = spacetime.optimise(sc, "id", max_generations=9, **kw)  # run 1 stagnates in its 9th generation
    cut = spacetime.optimise(sc, "id", max_generations=10, **kw)  # run 2 gets one generation, and improves
    full = spacetime.optimise(sc, "id", max_generations=18, **kw)  # run 3 gets 4 of its generations, and finds nothing lower
    assert one.success and "run 2" not in one.message
    assert cut.cost_C < one.cost_C - 0.01  # the cut run was still finding lower costs
    assert not cut.success and "did not converge" in cut.reason and "run 2 (population 8): maxiter: 1" in cut.reason
    run2 = [g.best_C for g in full.history if g.run == 1]
    assert "run 3 (population 16): maxiter: 4" in full.message and "found nothing below run 2's converged" in full.message
    assert full.success and full.reason == "" and full.cost_C == run2[-1] == min(g.best_C for g in full.history)


class CountingID(IDModelEvaluator):
    def __init__(self):
        super().__init__()
        self.batches = []

    def evaluate_batch(self, commands):
        self.batches.append(len(commands))
        return super().evaluate_batch(commands)


def test_each_generation_is_one_batch():
    ev = CountingID()
    res = spacetime.optimise(from_waypoints(TRAJ1), ev, population=5, max_generations=4)
    i = ev.batches.index(5)
    assert ev.batches[:i] == [1] * i and ev.batches[i:i + 4] == [5] * 4  # the starts one by one, then a batch per generation
    assert sum(ev.batches) == res.evaluations == res.history[-1].evaluations + sum(ev.batches[i + 4:])


def test_a_generation_computed_in_two_worker_processes_gives_the_same_result(monkeypatch):
    """Batch.prefetch: the same points, in the same order, with the same costs, clearances and records as in one
    process; the parent computes only its share; the default is one process for every evaluator but the ID model's
    own, and there the idle cores (none idle: one process)."""
    kw = {"seed": 1, "population": 6, "max_generations": 4, "start_times": [0.7, 0.6, 0.5]}
    one = spacetime.optimise(CLAMP, "id", workers=1, **kw)
    computed = []
    here = spacetime.Batch.compute
    monkeypatch.setattr(spacetime.Batch, "compute", lambda self, k: computed.append(k) or here(self, k))
    two = spacetime.optimise(CLAMP, "id", workers=2, **kw)
    assert one.trace == two.trace and one.x == two.x and one.evaluations == two.evaluations
    assert [g.__dict__ for g in one.history] == [g.__dict__ for g in two.history]
    assert one.best.clearance_json() == two.best.clearance_json() and one.reason == two.reason
    for name in ("theta", "tau_dynamic", "current", "parts"):
        assert np.array_equal(getattr(one.record, name), getattr(two.record, name))
    assert 0 < len(computed) < two.evaluations - 2  # the other half in the worker process
    with pytest.raises(ScenarioError, match="workers must be >= 1"):
        spacetime.optimise(CLAMP, "id", workers=0, **kw)
    assert spacetime.default_workers(CountingID()) == 1 and spacetime.default_workers(spacetime.evaluator("full")) == 1
    monkeypatch.setattr(spacetime.os, "getloadavg", lambda: (64.0, 64.0, 64.0))
    assert spacetime.default_workers(IDModelEvaluator()) == 1
    monkeypatch.setattr(spacetime.os, "getloadavg", lambda: (0.0, 0.0, 0.0))
    assert spacetime.default_workers(IDModelEvaluator()) == len(spacetime.os.sched_getaffinity(0))


def test_the_batch_keeps_the_best_point_as_guard_best_point_finds_it():
    """Batch.best() (kept as points arrive) is guard.best_point over every point so far, after each generation of
    random points: feasible ones and ones that break a limit (short interval times), a repeated point counted once."""
    from plir_twin.optimise.guard import Constraint, best_point

    ev, sc = IDModelEvaluator(), from_waypoints(TRAJ1)
    sp = spacetime.space(sc)
    batch = spacetime.Batch(sp, ev, Constraint(sc, ev), 1)
    rng = np.random.default_rng(2)
    u0 = sp.encode(sc.waypoints, [1.0, 1.0])
    with pytest.raises(ValueError):
        batch.best()
    for spread in (0.02, 0.1, 0.3, 0.6):
        us = np.clip(u0 + rng.normal(0.0, spread, size=(8, sp.dim)), 0.0, 1.0)
        batch.evaluate(list(us) + [us[0]])
        assert batch.best() is best_point(batch.order)
    feasible = sum(p.feasible for p in batch.order)
    assert 0 < feasible < len(batch.order) <= 32  # both kinds met


def test_the_clamp_on_the_id_model_keeps_the_clearance_itos_given_waypoints_cannot():
    """clamp.toml's waypoints hit the clamp at every interval time (guarded ITO is unsuccessful); moving them clears it."""
    ito, st = spacetime.after_ito(CLAMP, "id", seed=0, max_generations=15)
    assert not ito.success and "collides" in ito.reason
    assert st.best.feasible and st.cost_C < st.start.cost_C
    assert st.ito["success"] is False and st.start_x[-3:] == pytest.approx(ito.x)
    measured = clearance(st.record, CLAMP)  # measured again, independently of the optimiser
    assert measured.obstacles.distance_m >= 0.01 and measured.line.distance_m > 0
    assert all(d <= np.sqrt(3) * spacetime.BOX_M + 1e-9 for d in st.displacements_m()) and max(st.displacements_m()) > 0.005


def test_initial_steps_per_variable_type_1_cm_and_50_ms_over_their_spans():
    sp = spacetime.space(CLAMP, 0.1)
    st = spacetime.steps(sp)
    # waypoint 1 (0, 0.08, 0.23): x in [-0.1, 0] (10 cm span: the line's face), y in [0, 0.18] (y >= 0), z in [0.13, 0.33]
    assert st[:3] == pytest.approx([0.01 / 0.1, 0.01 / 0.18, 0.01 / 0.2])
    assert st[6:] == pytest.approx([0.05 / 1.7] * 3)  # interval times in [0.3, 2] s
    assert spacetime.steps(sp, sigma0=0.1) == [0.1] * 9  # the old setting: a tenth of every span


def test_restarts_double_the_population_from_the_best_point_within_the_generation_budget():
    ev = CountingID()
    res = spacetime.optimise(from_waypoints(TRAJ1), ev, seed=1, population=4, max_generations=30, stall_generations=3, restarts=1)
    runs = [g.run for g in res.history]
    assert runs[0] == 0 and 1 in runs and runs == sorted(runs) and len(runs) == res.generations <= 30
    first = runs.count(0)
    gens = [b for b in ev.batches if b > 1]  # the generations' batches (the starts and bound probes are one or two points)
    assert set(ev.batches[ev.batches.index(4):][:first]) == {4} and 8 in gens  # population 4, then 8 after the restart
    assert "run 1 (population 4)" in res.message and "run 2 (population 8)" in res.message
    assert res.summary()["optimiser"]["restarts"] == 1 and res.cost_C <= res.history[first - 1].best_C + 1e-12
    with pytest.raises(ScenarioError, match="restarts must be >= 0"):
        spacetime.optimise(from_waypoints(TRAJ1), "id", restarts=-1)


def test_the_trace_says_what_each_point_breaks():
    strict = replace(CLAMP, avoidance=replace(CLAMP.avoidance, clearance=0.01))
    res = spacetime.optimise(strict, "id", seed=0, population=6, max_generations=3, restarts=0)
    assert all(t["feasible"] == (t["breaks"] == []) for t in res.trace)
    assert {b for t in res.trace for b in t["breaks"]} <= {"torque", "speed", "current", "clearance commanded", "line commanded"}
    assert any(t["breaks"] for t in res.trace)  # clamp.toml's own waypoints hit the clamp (guarded ITO cannot clear it)
    assert all(set(t["limit_ratio"]) == {"torque", "speed", "current"} for t in res.trace)


def test_differential_evolution_runs_vectorised_and_seeded():
    sc = from_waypoints(TRAJ1)
    a = spacetime.optimise(sc, "id", search="de", population=10, max_generations=3, seed=1)
    b = spacetime.optimise(sc, "id", search="de", population=10, max_generations=3, seed=1)
    assert a.x == b.x and a.population == 10 and a.cost_C <= a.start.cost_C and a.search == "de"


def test_cli_json_contract_and_exit_statuses(plir):
    rc, out, err = plir("optimise", "experiments/scenarios/tro_trajectory_1.toml", "--method", "spacetime", "--model", "id",
                        "--generations", "3", "--population", "4", "--seed", "2", "--start", "scenario", "--json")
    s = json.loads(out)
    o = s["optimiser"]
    assert rc == 3 and o["success"] is False and "did not converge" in o["reason"] and o["reason"] in err
    assert len(err.strip().splitlines()) == 1
    for key in ("success", "reason", "start_cost_C", "cost_C", "start_waypoints", "generations", "evaluations", "history"):
        assert key in o
    assert o["generations"] == 3 and o["cost_C"] <= o["start_cost_C"] and o["method"] == "spacetime"
    assert s["waypoints"][1] != o["start_waypoints"][1] or o["cost_C"] == o["start_cost_C"]
    assert o["start_waypoints"] == [[0.0, 0.0, 0.15], [0.0, 0.1, 0.4], [0.0, 0.0, 0.6]]
    rc, out, err = plir("optimise", "experiments/scenarios/tro_trajectory_1.toml", "--method", "spacetime", "--population", "2")
    assert rc == 2 and err.count("\n") == 1 and "population must be >= 4" in err and out == ""
    rc, out, err = plir("optimise", "experiments/scenarios/tro_trajectory_1.toml", "--method", "spacetime", "--restarts", "-1")
    assert rc == 2 and err.count("\n") == 1 and "--restarts" in err and out == ""


def test_the_experiment_quick_writes_its_table_figures_and_report(tmp_path):
    import subprocess
    import sys

    proc = subprocess.run([sys.executable, "experiments/spacetime.py", "--quick", "--out", str(tmp_path)], cwd=ROOT, capture_output=True,
                          text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    m = json.loads((tmp_path / "metrics.json").read_text())
    (case,) = m["cases"]
    assert case["key"] == "trajectory_1" and case["spacetime"]["J_C"] <= case["ito"]["JP_C"] + 1e-9
    assert [t["clearance_m"] for t in m["trade_off"]] == [0.0, 0.01] and set(m["searches"]) == {"cma", "de"}
    assert m["bench"]["batched_per_s"] > 0 and m["bench"]["sequential_per_s"] > 0
    for name in ("tradeoff", "displacements", "convergence"):
        assert (tmp_path / f"{name}.png").stat().st_size > 10_000
    report = (tmp_path / "report.md").read_text()
    assert "not hardware" in report and f"{case['spacetime']['J_C']:.2f}" in report
    e = case["evidence"]  # the points 15% below ITO and what they break
    assert e["target_J_C"] == pytest.approx(0.85 * case["ito"]["J_C"]) and e["evaluations"] == case["spacetime"]["rollouts"]
    assert e["best_feasible"]["J_C"] == pytest.approx(case["spacetime"]["J_C"]) and "## Evidence" in report
    assert [x["seed"] for x in m["seeds"]] == [1] and m["rigid"]["overlay"]["core.backlash"] == 0.0 and "rigid gears" in report
    # Section 3.2.1's table: trajectory 1's waypoints were entered by hand; its commanded gripper path from (0, 0, 0.15)
    # through (0, 0.1, 0.4) to (0, 0, 0.6) is at least the two chords long (0.2693 + 0.2236 m) and its joints turn
    assert case["waypoints_from"] == "entered by hand (Chapter 4)" and "## Sections 2.6.2 and 3.2.1" in report
    assert case["path"]["ito"]["gripper_path_m"] >= 0.2693 + 0.2236 - 1e-3 and case["path"]["ito"]["joint_travel_rad"] > 0.5
    # issue 28 item 3: trajectory 1 has no obstacle, so J_ref is guarded ITO's J; J_LB (ID model) far below; the share
    t = case["targets"]
    assert case["reference"]["kind"] == "ito" and t["J_ref_C"] == pytest.approx(case["ito"]["J_C"])
    assert 0.5 < t["J_LB_C"] < 0.6 < t["J_C"] <= t["J_ref_C"] + 1e-9 and t["not_costlier"] and t["feasible"]
    assert t["share"] == pytest.approx((case["ito"]["J_C"] - case["spacetime"]["J_C"]) / (case["ito"]["J_C"] - t["J_LB_C"]))
    assert m["seeds"][0]["targets"]["J_ref_C"] == t["J_ref_C"] and "## Issue 28 item 3" in report


def test_a_camera_above_the_line_shows_the_lateral_side():
    """The scene's 'top' camera looks down (-x, against the line frame's up) with the line (z) across the image."""
    import mujoco

    from plir_twin.model.mjcf import build_spec

    m = build_spec(Params(), "front").compile()
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    cam = m.camera("top").id
    R = d.cam_xmat[cam].reshape(3, 3)  # columns: image right, image up, backwards
    assert d.cam_xpos[cam][0] > 0.5  # above the line
    assert np.allclose(R[:, 2], [1, 0, 0]) and np.allclose(R[:, 0], [0, 0, 1])  # looks down; the line runs left to right
    assert (ROOT / "models" / "scene.xml").read_text().count('name="top"') == 1
