"""Ensembles of perturbed twins: the distribution file, plir ensemble, the robust evaluator."""

import json
import math

import numpy as np
import pytest

from plir_twin.apps.cli import main
from plir_twin.exceptions import ParameterError
from plir_twin.optimise import distribution as D
from plir_twin.optimise import ensemble as E
from plir_twin.optimise import robust as R
from plir_twin.optimise import spacetime
from plir_twin.optimise.guard import Constraint
from plir_twin.params import Params
from plir_twin.scenario import Box
from plir_twin.scenario import load as load_scenario
from plir_twin.sim.closed_loop import Options, simulate
from plir_twin.sim.solver import solve

SHORT = "experiments/scenarios/ito_trajectory_1.toml"  # 1.9 s, no obstacles
CLAMP = "experiments/scenarios/clamp.toml"


@pytest.fixture
def holds(tmp_path):
    """An overlay with 0.1 s holds: short rollouts."""
    f = tmp_path / "holds.toml"
    f.write_text("[protocol]\npre_hold = 0.1\npost_hold = 0.1\n")
    return f


def _write(tmp_path, text, name="d.toml"):
    f = tmp_path / name
    f.write_text(text)
    return f


def _cli(capsys, *args):
    rc = main([str(a) for a in args])
    out, err = capsys.readouterr()
    return rc, out, err


# ------------------------------------------------------------------ the distribution file
@pytest.mark.parametrize("text, key", [
    ("[actuator.core]\nstatic_friction = { mean = 0.003, sd = -0.001 }\n", "actuator.core.static_friction.sd: must be >= 0"),
    ("[actuator.core]\nbacklash = { uniform = [0.036, 0.030] }\n", "actuator.core.backlash.uniform: empty or inverted range"),
    ("[actuator.core]\nbacklash = { uniform = [0.03, 0.03] }\n", "actuator.core.backlash.uniform: empty or inverted range"),
    ("[actuator.core]\nbacklash = { uniform = [] }\n", "actuator.core.backlash.uniform: expected [lo, hi]"),
    ("[actuator.core]\nbacklash = { mean = 0.03, sd = 0.001, lo = 0.04, hi = 0.02 }\n", "actuator.core.backlash: empty or inverted range"),
    ("[actuator.core]\nfriction_of_dreams = { mean = 1.0, sd = 0.1 }\n", "unknown key 'friction_of_dreams' in [actuator.core]"),
    ("[actuator.elbow]\nbacklash = 0.03\n", "unknown actuator [actuator.elbow]"),
    ("[mass]\ncore = { mean = 2.8, sigma = 0.1 }\n", "mass.core.sigma: unknown key of a distribution"),
    ("[mass]\ncore = { mean = -2.8, sd = 0.1 }\n", "mass.core.mean: must be"),
    ("[sensors]\nmode = \"noisy\"\n", "sensors.mode: must be one of"),
    ("[sensors]\nfaults = 1.5\n", "sensors.faults: must be a probability"),
    ("[sensors]\nangle_bits = { uniform = [10, 12] }\n", "sensors.angle_bits: cannot be distributed"),
    ("[simulation]\ntimestep = { mean = 0.001, sd = 0.0001 }\n", "simulation.timestep: cannot be distributed"),
])
def test_bad_distributions_exit_2_with_one_line_naming_the_file_and_key(capsys, tmp_path, text, key):
    f = _write(tmp_path, text)
    rc, out, err = _cli(capsys, "ensemble", SHORT, "--dist", f, "--samples", 4)
    assert rc == 2 and out == ""
    assert err.count("\n") == 1 and "Traceback" not in err
    assert str(f) in err and key in err, err


@pytest.mark.parametrize("n", ["1", "0", "-3"])
def test_a_sample_count_below_two_exits_2(capsys, tmp_path, n):
    f = _write(tmp_path, "[mass]\ncore = { mean = 2.8, sd = 0.1 }\n")
    rc, out, err = _cli(capsys, "ensemble", SHORT, "--dist", f, "--samples", n)
    assert rc == 2 and err.count("\n") == 1 and "--samples" in err


def test_identified_toml_intervals_become_distributions(tmp_path):
    """plir identify's overlay: an identifiable estimate's 95% interval v +- 1.96 sd becomes normal(v, sd); a
    non-identifiable one's interval a uniform; an estimate without an interval stays fixed."""
    f = _write(tmp_path, "# Identified by plir identify from: a.csv\n"
                         "# core.coulomb_friction: 95% interval [0.0016, 0.0024]\n"
                         "# core.static_friction: 95% interval [0.0003, 0.03]  NOT IDENTIFIABLE from these logs: flat\n\n"
                         "[actuator.core]\ncoulomb_friction = 0.002  # N m\nstatic_friction = 0.004\nbacklash = 0.031\n",
               "identified.toml")
    d = D.read(f)
    m = {x.name: x for x in d.marginals}
    assert d.fixed == {"core.backlash": 0.031}
    assert m["core.coulomb_friction"].kind == "normal" and m["core.coulomb_friction"].mean == 0.002
    assert m["core.coulomb_friction"].sd == pytest.approx(0.0004 / 1.959964, rel=1e-6)
    assert (m["core.static_friction"].kind, m["core.static_friction"].lo, m["core.static_friction"].hi) == ("uniform", 0.0003, 0.03)
    draws = np.array([d.values(0, i)["core.coulomb_friction"] for i in range(4000)])
    assert abs(draws.mean() - 0.002) < 1e-5 and abs(draws.std() - 0.0004 / 1.96) < 1e-5
    inside = np.mean([(0.0016 <= v <= 0.0024) for v in draws])
    assert 0.94 < inside < 0.96


def test_truncation_and_physical_bounds(tmp_path):
    f = _write(tmp_path, "[actuator.core]\nstatic_friction = { mean = 0.0, sd = 0.01 }\n"
                         "backlash = { mean = 0.03, sd = 0.01, lo = 0.025, hi = 0.035 }\n")
    d = D.read(f)
    vals = [d.values(7, i) for i in range(500)]
    friction = np.array([v["core.static_friction"] for v in vals])
    backlash = np.array([v["core.backlash"] for v in vals])
    assert friction.min() >= 0.0 and friction.mean() == pytest.approx(0.01 * math.sqrt(2 / math.pi), rel=0.1)  # half-normal
    assert backlash.min() >= 0.025 and backlash.max() <= 0.035


def test_same_seed_same_samples_whatever_their_number(tmp_path):
    f = _write(tmp_path, "[actuator.core]\nstatic_friction = { mean = 0.003, sd = 0.0003 }\nbacklash = { uniform = [0.030, 0.036] }\n")
    a, b = D.read(f), D.read(f)
    assert [a.values(3, i) for i in range(5)] == [b.values(3, i) for i in range(5)]
    assert a.values(3, 0) != a.values(4, 0) and a.values(3, 0) != a.values(3, 1)
    assert D.noise_seed(0, 0) == 0 and D.noise_seed(1, 0) == D.SEED_STRIDE


def test_a_sample_that_breaks_a_rule_between_parameters_is_refused(tmp_path):
    f = _write(tmp_path, "[actuator.core]\nrange_min = { uniform = [1.0, 1.4] }\nrange_max = { uniform = [1.1, 1.5] }\n")
    d = D.read(f)
    bad = next(i for i in range(50) if d.values(0, i)["core.range_min"] >= d.values(0, i)["core.range_max"])
    with pytest.raises(ParameterError, match=rf"{f}: sample {bad} of seed 0 is not a valid parameter set"):
        d.sample(Params(), 0, bad)


# ------------------------------------------------------------------ plir ensemble
def test_zero_spread_reproduces_plir_simulate_bit_for_bit(capsys, tmp_path, holds):
    f = _write(tmp_path, "[actuator.core]\nstatic_friction = { mean = 0.003, sd = 0.0 }\n[mass]\ncore = 2.8\n")
    rc, out, _ = _cli(capsys, "--params", holds, "simulate", SHORT, "--json")
    assert rc == 0
    sim = json.loads(out)
    rc, out, _ = _cli(capsys, "--params", holds, "ensemble", SHORT, "--dist", f, "--samples", 3, "--json")
    assert rc == 0
    ens = json.loads(out)
    assert {k: ens["charge_C"][k] for k in ("p5", "p50", "p95")} == {"p5": sim["charge_C"], "p50": sim["charge_C"], "p95": sim["charge_C"]}
    assert ens["charge_C"]["mean"] == pytest.approx(sim["charge_C"], rel=1e-15, abs=0)  # the mean of equal values: to the last bit or one
    assert ens["samples"] == 3 and ens["seed"] == 0 and ens["unstable"] == 0 and ens["sensitivity"] == []
    assert ens["p_limit"] == {k: float(sim["limit_ratio"][k] > 1.0) for k in ("torque", "speed", "current")}
    assert ens["p_clearance_below"] is None and ens["clearance_m"] == {"p5": None, "p50": None}  # no obstacles
    assert ens["tracking_rmse_rad"]["core"]["p50"] == sim["tracking_rmse_rad"]["core"]
    # a record's command (plir solve --out) plays the same; --scenario brings the obstacles of a record
    rc, _, _ = _cli(capsys, "--params", holds, "solve", SHORT, "--out", tmp_path / "rec")
    rc, out, _ = _cli(capsys, "--params", holds, "ensemble", tmp_path / "rec" / "record.npz", "--dist", f, "--samples", 2, "--json",
                      "--scenario", CLAMP)
    rec = json.loads(out)
    assert rc == 0 and rec["charge_C"]["mean"] == sim["charge_C"] and rec["clearance_required_m"] == 0.01
    rc, _, err = _cli(capsys, "ensemble", SHORT, "--dist", f, "--samples", 2, "--scenario", CLAMP)
    assert rc == 2 and "--scenario goes with a RECORD.npz" in err


def test_the_same_seed_gives_the_same_ensemble_and_sensitivity_finds_the_parameter(holds, tmp_path):
    """Only the rear arm's viscous friction moves the charge (1e-5..2e-4 N m s/rad at the motor: B r omega / k_phi is up
    to 5 A per rad/s of the arm); the battery's peak current changes only the current limit. (A static-friction range
    that crosses F_S/F_C = 4 also moves the bristle damping of the issue-31 cap, which cancels part of its charge: not
    a single-cause test any more.)"""
    f = _write(tmp_path, "[actuator.rear_arm]\nviscous_friction = { uniform = [1e-5, 2e-4] }\n[battery]\npeak_current = { uniform = [14.0, 16.0] }\n")
    p = Params().with_overlay(holds)
    c = solve(load_scenario(SHORT), p).command
    a = E.run(c, D.read(f), 8, seed=5, params=p)
    b = E.run(c, D.read(f), 4, seed=5, params=p)
    assert [o.charge_C for o in a.outcomes[:4]] == [o.charge_C for o in b.outcomes]  # common random numbers
    assert [o.values for o in a.outcomes[:4]] == [o.values for o in b.outcomes]
    s = a.summary()
    assert [x["parameter"] for x in s["sensitivity"]] == ["rear_arm.viscous_friction", "battery.peak_current"]
    assert s["sensitivity"][0]["charge"] > 0.9
    charges = a.charges()
    assert s["charge_C"]["p5"] < s["charge_C"]["p50"] < s["charge_C"]["p95"] and np.ptp(charges) > 0.3
    assert s["charge_C"]["mean"] == pytest.approx(charges.mean())


def test_unstable_samples_are_counted_not_raised(capsys, holds, tmp_path):
    """A light rotor on the stiffest motor the bounds allow (k_phi 0.04 N m/A, R 0.5 ohm) at the 5 ms step (the timestep's
    bound; the motor bounds keep the 1 ms step stable, issue 31): the back-EMF's damping is beyond the step below about
    8 g cm^2."""
    holds.write_text(holds.read_text() + "[simulation]\ntimestep = 0.005\n[actuator.front_arm]\nmotor_constant = 0.04\nresistance = 0.5\n")
    f = _write(tmp_path, "[actuator.front_arm]\narmature = { uniform = [2e-6, 2e-5] }\n")
    p = Params().with_overlay(holds)
    r = E.run(solve(load_scenario(SHORT), p).command, D.read(f), 8, seed=0, params=p)
    s = r.summary()
    bad = [o for o in r.outcomes if o.unstable]
    good = [o for o in r.outcomes if not o.unstable]
    assert 0 < s["unstable"] == len(bad) < 8 and s["stable"] == len(good)
    assert s["unstable_samples"] == [o.index for o in bad]
    assert max(o.values["front_arm.armature"] for o in bad) < min(o.values["front_arm.armature"] for o in good)
    f2 = _write(tmp_path, "[actuator.front_arm]\narmature = { mean = 2e-6, sd = 0 }\n", "all.toml")
    rc, out, _ = _cli(capsys, "--params", holds, "ensemble", SHORT, "--dist", f2, "--samples", 2, "--json")
    doc = json.loads(out)
    # every twin unstable: no statistic, and no result (exit 3 with the reason; the JSON says it too)
    assert rc == 3 and doc["unstable"] == 2 and doc["charge_C"]["mean"] is None and doc["p_collision"] is None
    assert doc["success"] is False and "unstable" in doc["reason"]


def test_clamp_ensemble_with_lab_sensors_collisions_clearance_and_files(capsys, tmp_path, holds):
    f = _write(tmp_path, "[actuator.front_arm]\nbacklash = { uniform = [0.02, 0.05] }\n[sensors]\nmode = \"lab\"\nfaults = 0.02\n")
    out_dir = tmp_path / "ens"
    rc, out, _ = _cli(capsys, "--params", holds, "ensemble", CLAMP, "--dist", f, "--samples", 3, "--seed", 2, "--json", "--out", out_dir)
    assert rc == 0
    doc = json.loads(out)
    assert doc["sensors"] == "lab" and doc["faults"] == 0.02 and doc["p_collision"] == 0.0
    # the clamp is passed a few mm clear: short of clamp.toml's 1 cm on every sample
    assert 0.003 < doc["clearance_m"]["p5"] <= doc["clearance_m"]["p50"] < 0.01 and doc["p_clearance_below"] == 1.0
    names = {p.split("/")[-1] for p in doc["files"]}
    assert names == {"samples.csv", "currents_fan.png", "gripper_paths.png", "charge_histogram.png", "report.md", "ensemble.json"}
    report = (out_dir / "report.md").read_text()
    assert E.conclusion(doc) in report and f"P(clearance below 10 mm) | {doc['p_clearance_below']:.3f}" in report
    rows = (out_dir / "samples.csv").read_text().splitlines()
    assert len(rows) == 4 and rows[0].startswith("sample,noise_seed,front_arm.backlash")
    assert rows[1].split(",")[1] == str(2 * D.SEED_STRIDE)
    # sample 0 with its noise seed is plir simulate --sensors lab --faults 0.02 --seed 200000 with that backlash
    d = D.read(f)
    p = Params().with_overlay(holds)
    sim = simulate(solve(load_scenario(CLAMP), p).command, d.sample(p, 2, 0), Options(seed=D.noise_seed(2, 0), ideal_sensors=False, faults=0.02))
    assert float(rows[1].split(",")[4 + 0]) == sim.charge_C


def test_a_box_in_the_way_is_a_collision_and_the_clearance_zero(holds):
    p = Params().with_overlay(holds)
    c = solve(load_scenario(SHORT), p).command
    box = Box("wall", (-0.2, 0.0, 0.35), (0.2, 0.2, 0.45))  # across the path to (0, 0.1, 0.4)
    f_dist = D.Distribution(marginals=(D.Marginal("mass.core", "uniform", 2.7, 2.9),), source="inline")
    r = E.run(c, f_dist, 2, params=p, boxes=[box], clearance_m=0.02)
    s = r.summary()
    assert s["p_collision"] == 1.0 and s["p_clearance_below"] == 1.0 and -0.2 < s["clearance_m"]["p50"] < -0.005  # into the wall
    assert all(o.collision["obstacle"] == "wall" for o in r.outcomes)


# ------------------------------------------------------------------ robust ITO
def test_robust_cost_is_the_mean_of_the_samples_j_p(holds):
    """Computed again sample by sample with simulate(): the evaluator's cost is the mean J^P; a box in the way adds
    the clearance penalty of every violating sample."""
    p = Params().with_overlay(holds)
    c = solve(load_scenario(SHORT), p).command
    dist = D.Distribution(marginals=(D.Marginal("core.static_friction", "uniform", 0.001, 0.1),), source="inline")
    ev = E.RobustEvaluator(dist, 3, seed=1, params=p)
    rec = ev.evaluate(c)
    jp = [simulate(c, dist.sample(p, 1, i), Options(seed=D.noise_seed(1, i))).charge_penalised_C for i in range(3)]
    assert rec.charge_penalised_C == pytest.approx(np.mean(jp), rel=1e-12)
    assert rec.charge_C == simulate(c, p).charge_C  # the nominal J stays
    q = E.RobustEvaluator(dist, 3, seed=1, params=p, quantile=1.0).evaluate(c)
    assert q.charge_penalised_C == pytest.approx(max(jp), rel=1e-12)
    box = Box("wall", (-0.2, 0.0, 0.35), (0.2, 0.2, 0.45))
    hit = E.RobustEvaluator(dist, 3, seed=1, params=p, boxes=[box], clearance_m=0.0).evaluate(c)
    assert hit.extra["robust"]["violating_samples"] == 3
    depth = [-o.clearance_m for o in E.run(c, dist, 3, seed=1, params=p, boxes=[box]).outcomes]  # the same samples, ensemble path
    assert min(depth) > 0.005
    assert hit.charge_penalised_C == pytest.approx(np.mean(jp) + E.CLEARANCE_PENALTY_C * sum(1 + d / 0.01 for d in depth), rel=1e-9)
    # the clearance is required on every sample: a point whose samples break it is not feasible, whatever the nominal twin does
    problems = Constraint(load_scenario(SHORT), ev).problems(hit, {})
    assert problems[-1] == "3 of 3 perturbed twins collide, go unstable or come closer than the clearance"
    assert "perturbed" not in " ".join(Constraint(load_scenario(SHORT), ev).problems(rec, {}))


@pytest.mark.parametrize("args, fragment", [
    (["--method", "ito", "--model", "full", "--robust", "4"], "--robust needs --dist"),
    (["--method", "tro", "--model", "id", "--robust", "4", "--dist", "models/uncertainty.toml"], "--robust needs --method ito or spacetime with --model full"),
    (["--method", "ito", "--model", "full", "--robust", "1", "--dist", "models/uncertainty.toml"], "--robust"),
    (["--method", "ito", "--model", "id", "--dist", "models/uncertainty.toml"], "go with --robust"),
    (["--method", "spacetime", "--model", "id", "--robust", "2", "--dist", "models/uncertainty.toml"],
     "--robust needs --method ito or spacetime with --model full"),
    (["--method", "spacetime", "--model", "full", "--robust", "2"], "--robust needs --dist"),
])
def test_robust_usage_errors_exit_2(capsys, args, fragment):
    rc, out, err = _cli(capsys, "optimise", SHORT, *args)
    assert rc == 2 and err.count("\n") == 1 and fragment in err


def test_the_shipped_uncertainty_file_reads():
    d = D.read("models/uncertainty.toml")
    assert d.sensors == "lab" and d.faults == 0.01
    assert set(d.varied) == {"front_arm.coulomb_friction", "front_arm.backlash"}


class _CountingBatches:
    """simulate_batch that keeps the size of every batch."""

    def __init__(self, real):
        self.real, self.sizes = real, []

    def __call__(self, commands, *args, **kwargs):
        self.sizes.append(len(commands))
        return self.real(commands, *args, **kwargs)


def test_robust_spacetime_steps_a_generation_with_its_samples_in_one_batch_and_costs_their_mean(holds, monkeypatch):
    """Population 4 x (nominal + 2 samples) = 12 rollouts per generation in one simulate_batch; the optimum's cost is
    the mean J^P of its two perturbed twins, computed again here one rollout at a time with simulate()."""
    p = Params().with_overlay(holds)
    sc = load_scenario(SHORT)
    dist = D.Distribution(marginals=(D.Marginal("core.static_friction", "uniform", 0.001, 0.1),), source="inline")
    counting = _CountingBatches(R.simulate_batch)
    monkeypatch.setattr(R, "simulate_batch", counting)  # the robust evaluator lives in optimise/robust.py
    ev = E.RobustEvaluator(dist, 2, seed=1, params=p)
    res = spacetime.optimise(sc, ev, population=4, max_generations=2, seed=3)
    assert counting.sizes[0] == 3 and counting.sizes.count(12) == 2  # the start alone, then each generation in one batch
    assert sum(counting.sizes) == 3 * (res.evaluations + 1)  # every point once (+ the baseline)
    c = res.record.command
    jp = [simulate(c, dist.sample(p, 1, i), Options(seed=D.noise_seed(1, i))).charge_penalised_C for i in range(2)]
    assert res.cost_C == pytest.approx(np.mean(jp), rel=1e-12)  # no obstacle: no clearance penalty
    assert res.record.extra["robust"]["samples"] == 2 and res.record.charge_C == simulate(c, p).charge_C
    assert res.cost_C <= res.start.cost_C and res.generations == 2
    again = spacetime.optimise(sc, E.RobustEvaluator(dist, 2, seed=1, params=p), population=4, max_generations=2, seed=3)
    assert again.x == res.x and again.cost_C == res.cost_C  # same seeds, same result


def test_robust_spacetime_on_the_command_line(capsys, holds):
    rc, out, err = _cli(capsys, "--params", holds, "optimise", SHORT, "--method", "spacetime", "--model", "full", "--robust", 2,
                        "--dist", "models/uncertainty.toml", "--population", 4, "--generations", 1, "--start", "scenario", "--json")
    doc = json.loads(out)
    o, r = doc["optimiser"], doc["robust"]
    assert rc == 3 and "did not converge" in o["reason"] and err.count("\n") == 1  # one generation: the budget, honestly
    assert r["samples"] == 2 and r["seed"] == 0 and r["statistic"] == "mean" and o["cost_C"] == r["charge_penalised_C"]
    assert o["method"] == "spacetime" and o["generations"] == 1 and o["evaluations"] >= 1 + 4 and o["cost_C"] <= o["start_cost_C"]


def test_the_clearance_filter_gives_the_collision_checks_answers(holds, monkeypatch):
    """_checks measures the exact clearance first and walks FCL only near a box or the line: the same collision
    (first frame, part, obstacle) and clearance as the unfiltered checks, on a clear path and on one into a wall."""
    p = Params().with_overlay(holds)
    clamp = load_scenario(CLAMP)
    short = solve(load_scenario(SHORT), p).command
    box = Box("wall", (-0.2, 0.0, 0.35), (0.2, 0.2, 0.45))
    cases = [(clamp.obstacles, simulate(solve(clamp, p).command, p)), ([box], simulate(short, p))]
    for boxes, rec in cases:
        checker = E._Checkers(boxes, rec.gripper)(p)
        hit = checker.first_collision(rec)
        expected = (hit.as_dict() if hit else None, E._min_clearance(checker, rec))
        walks = []
        real = type(checker).first_collision
        monkeypatch.setattr(type(checker), "first_collision", lambda self, r: walks.append(1) or real(self, r))
        assert E._checks(checker, rec) == expected
        monkeypatch.undo()
        clear = expected[1] > E.COLLISION_FILTER_M and checker.clearance.path(rec).line.distance_m > E.COLLISION_FILTER_M
        assert walks == ([] if clear else [1])
    assert cases[0][1] is not None and E._checks(E._Checkers(clamp.obstacles, "front")(p), cases[0][1])[0] is None
    assert 0.005 < E._checks(E._Checkers(clamp.obstacles, "front")(p), cases[0][1])[1] < 0.01  # the clamp passed 5-10 mm clear
    wall = E._checks(E._Checkers([box], "front")(p), cases[1][1])
    assert wall[0]["obstacle"] == "wall" and wall[1] < -0.005  # into the wall: FCL's first contact


def test_the_robust_clamp_experiment_quick_compares_four_optima_over_fresh_samples(tmp_path):
    """Nominal and robust ITO and spacetime on clamp.toml, each played to 8 fresh samples (seed 1). ITO keeps
    clamp.toml's waypoints, whose path comes closer than the 1 cm clearance at any interval times (issue 16)."""
    import subprocess
    import sys

    from tests.conftest import ROOT

    proc = subprocess.run([sys.executable, "experiments/robust_clamp.py", "--quick", "--out", str(tmp_path)], cwd=ROOT,
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    m = json.loads((tmp_path / "metrics.json").read_text())
    rows = {r["optimum"]: r for r in m["rows"]}
    assert list(rows) == ["nominal ITO", "robust (2 samples) ITO", "nominal spacetime", "robust (2 samples) spacetime"]
    for name, r in rows.items():
        assert r["fresh"]["samples"] == 8 and r["fresh"]["seed"] == 1 and r["fresh"]["charge_C"]["p95"] >= r["fresh"]["charge_C"]["p50"]
        assert ("robust" in r) == name.startswith("robust") and 0.0 <= r["fresh"]["p_collision"] <= 1.0
    assert rows["robust (2 samples) ITO"]["robust"]["samples"] == 2
    assert not rows["nominal ITO"]["success"] and rows["nominal ITO"]["fresh"]["p_clearance_below"] == 1.0
    waypoints = [[0.0, 0.0, 0.15], [0.0, 0.08, 0.23], [0.0, 0.08, 0.55], [0.0, 0.0, 0.6]]
    assert rows["nominal ITO"]["waypoints"] == waypoints
    report = (tmp_path / "report.md").read_text()
    assert "not hardware" in report and f"{rows['nominal ITO']['fresh']['charge_C']['p95']:.2f}" in report


# ------------------------------------------------------------------ the risk figures in words, the ranking's uncertainty
def _synthetic(n=64, seed=0, speed_broken=1.0):
    """An ensemble result without rollouts: J rises with 'a' (plus noise), the clearance falls with 'b', 'c' is noise;
    the speed limit broken on a fraction ``speed_broken`` of the samples, the current limit on all, the torque on none."""
    rng = np.random.default_rng(42)
    a, b, c = rng.random(n), rng.random(n), rng.random(n)
    outs = []
    for i in range(n):
        ratio = {"torque": 0.7, "speed": 1.05 if i < speed_broken * n else 0.95, "current": 1.2}
        outs.append(E.Outcome(i, i, {"a": a[i], "b": b[i], "c": c[i]}, charge_C=4.0 + a[i] + 0.3 * rng.random(), charge_penalised_C=5.0,
                              limit_ratio=ratio, clearance_m=0.03 - 0.02 * b[i] + 0.002 * rng.random(), final_error_m=0.001))
    dist = D.Distribution(marginals=tuple(D.Marginal(k, "uniform", 0.0, 1.0) for k in "abc"), source="inline")
    return E.EnsembleResult(outs, dist, seed, clearance_required_m=0.02, has_boxes=True), (a, b, c)


def test_the_sensitivity_ranking_has_seeded_bootstrap_intervals_that_agree_with_scipys():
    from scipy.stats import bootstrap, spearmanr

    res, (a, b, c) = _synthetic()
    s = res.summary()
    rank = {x["parameter"]: x for x in s["sensitivity"]}
    assert [x["parameter"] for x in s["sensitivity"]][:2] == ["b", "a"]  # the clearance's -0.99 before J's +0.96
    assert s["sensitivity_bootstrap"] == {"resamples": 1000, "interval": 0.95, "seed": 0}
    charges, clear = res.charges(), np.array([o.clearance_m for o in res.stable])
    for name, x, y, key in (("a", a, charges, "charge"), ("b", b, clear, "clearance"), ("c", c, charges, "charge")):
        e = rank[name]
        assert e[key] == pytest.approx(spearmanr(x, y).statistic, abs=1e-12)
        ref = bootstrap((x, y), lambda u, v: spearmanr(u, v).statistic, paired=True, vectorized=False, n_resamples=4000,
                        method="percentile", random_state=1).confidence_interval
        lo, hi = e[f"{key}_ci95"]
        assert lo <= e[key] <= hi and abs(lo - ref.low) < 0.05 and abs(hi - ref.high) < 0.05, (name, e, ref)
    assert rank["a"]["settled"] and rank["b"]["settled"] and rank["a"]["charge_ci95"][0] > 0.8 and rank["b"]["clearance_ci95"][1] < -0.9
    assert not rank["c"]["settled"] and rank["c"]["charge_ci95"][0] < 0.0 < rank["c"]["charge_ci95"][1]  # noise: its sign is the draw's
    again, other = _synthetic()[0].summary(), _synthetic(seed=1)[0].summary()
    assert again["sensitivity"] == s["sensitivity"]  # the same seed, the same intervals
    assert other["sensitivity"][0]["clearance_ci95"] != s["sensitivity"][0]["clearance_ci95"]


def test_the_conclusion_and_the_text_carry_every_risk_figure():
    res, _ = _synthetic(speed_broken=0.5)
    s = res.summary()
    said = E.conclusion(s)
    assert said.startswith("Every perturbed twin breaks the current limit; 50.0% of the perturbed twins break the speed limit; "
                           "none breaks the torque limit; none collides; ")
    below = np.mean([o.clearance_m < 0.02 for o in res.stable])
    assert s["p_clearance_below"] == below and f"{below:.1%} of the perturbed twins come closer than the 20 mm clearance" in said
    assert "Rank correlations the 64 samples can tell from zero: b (- with the clearance), a (+ with J)." in said
    both = E.conclusion(_synthetic()[0].summary())
    assert both.startswith("Every perturbed twin breaks the speed and current limits; none breaks the torque limit")
    text, md = "\n".join(E.text_lines(s)), E.markdown(s, "synthetic")
    for doc in (text, md):
        for k in ("torque", "speed", "current"):
            assert f"P({k} limit broken){' ' if doc is text else ' | '}{s['p_limit'][k]:.3f}" in doc
        for v in (s["p_collision"], s["p_clearance_below"]):
            assert f"{v:.3f}" in doc
        for q in ("mean", "p5", "p50", "p95"):
            assert f"{s['charge_C'][q]:.2f}" in doc
        for q in ("p5", "p50"):
            assert f"{s['clearance_m'][q] * 1000:.1f}" in doc
        for x in s["sensitivity"]:
            assert f"{x['charge']:+.2f} [{x['charge_ci95'][0]:+.2f}, {x['charge_ci95'][1]:+.2f}]" in doc
        assert said in doc
    none = E.EnsembleResult([E.Outcome(0, 0, {}, unstable=True)] * 2, res.distribution, 0, 0.02, True).summary()
    assert E.conclusion(none) == "All 2 perturbed twins went unstable: the ensemble gives no charge, limit or clearance figure."
    assert "n/a" in E.markdown(none)
