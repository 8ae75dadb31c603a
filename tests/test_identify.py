"""Identification from lab logs: recovery of known parameters, unidentifiable parameters, bad input."""

import json

import numpy as np
import pytest
from conftest import RecordingProgress

from plir_twin.apps.cli import main
from plir_twin.exceptions import ParameterError
from plir_twin.identify.fit import check_names, identify, identify_multistart, report_markdown, start_points
from plir_twin.model.kinematics import Kinematics
from plir_twin.params import Params, read_overlay
from plir_twin.sim.closed_loop import Options, simulate
from plir_twin.sim.logs import LabLog
from plir_twin.trajectory.command import joint_reference

HOME = Kinematics().home


def _front_arm_out_and_back(amp=0.3):
    """The front arm out and back twice at two speeds; the other joints hold."""
    out = HOME.copy()
    out[3] -= amp
    times = [0.0, 0.5, 1.5, 1.8, 2.8, 3.1, 3.7, 4.0, 4.6, 5.2]
    poses = [HOME, HOME, out, out, HOME, HOME, out, out, HOME, HOME]
    return joint_reference(times, poses)


def _log(params, reference, **options):
    return LabLog.from_record(simulate(reference, params, Options(**options)), source="twin (test)")


@pytest.fixture(scope="module")
def synthetic_log():
    """A noise-free log of a twin whose front-arm friction is 20% off the defaults."""
    truth = Params({"front_arm.coulomb_friction": 0.0171 * 1.2, "front_arm.static_friction": 0.04 * 0.85})
    return truth, _log(truth, _front_arm_out_and_back())


def test_recovers_known_friction_from_a_noise_free_log(synthetic_log, tmp_path):
    truth, log = synthetic_log
    names = ["front_arm.coulomb_friction", "front_arm.static_friction"]
    r = identify([log], names, sensors="ideal", current_cutoff_hz=None)
    for n in names:
        assert r.estimates[n] == pytest.approx(truth[n], rel=0.02)
        assert r.identifiable[n]
        lo, hi = r.ci95[n]
        assert lo <= r.estimates[n] <= hi  # (an exact fit of a noise-free log leaves no width)
    assert r.residual_rms["current.front_arm"] < 0.2 * r.residual_rms_start["current.front_arm"]
    assert r.rollouts >= 3 and r.wall_s > 0
    # the overlay it writes reads back as the estimates
    path = tmp_path / "id.toml"
    path.write_text(r.overlay())
    assert read_overlay(path) == pytest.approx(r.estimates)


def test_a_parameter_the_log_does_not_excite_is_reported_not_identifiable(synthetic_log):
    """Only the front arm moves: the core's friction cannot be learnt from this log."""
    _, log = synthetic_log
    r = identify([log], ["core.coulomb_friction", "front_arm.coulomb_friction"], sensors="ideal", max_iterations=5)
    assert not r.identifiable["core.coulomb_friction"]
    assert "do not depend" in r.notes["core.coulomb_friction"]
    assert r.estimates["core.coulomb_friction"] == Params()["core.coulomb_friction"]  # not a confident wrong value
    lo, hi = r.ci95["core.coulomb_friction"]
    assert lo <= 0.2 * r.estimates["core.coulomb_friction"] and hi >= 5 * r.estimates["core.coulomb_friction"]
    assert r.identifiable["front_arm.coulomb_friction"]


def test_names_are_checked():
    assert check_names(["core.backlash", " mass.core "]) == ("core.backlash", "mass.core")
    with pytest.raises(ParameterError, match="unknown parameter 'core.bogus'"):
        check_names(["core.bogus"])
    with pytest.raises(ParameterError, match="cannot be identified"):
        check_names(["simulation.timestep"])
    with pytest.raises(ParameterError, match="twice"):
        check_names(["core.backlash", "core.backlash"])


def test_start_points_are_seeded_and_inside_the_bounds():
    names = ("core.backlash", "mass.core")
    first = {"core.backlash": 0.033, "mass.core": 2.8}
    bounds = {"core.backlash": (0.0, 0.05), "mass.core": (2.0, 4.0)}
    a = start_points(names, first, bounds, 5, seed=3)
    assert a == start_points(names, first, bounds, 5, seed=3)
    assert a[0] == first and a != start_points(names, first, bounds, 5, seed=4)
    for pt in a:
        for n in names:
            assert bounds[n][0] < pt[n] < bounds[n][1]


def test_multistart_keeps_the_best_fit(synthetic_log):
    truth, log = synthetic_log
    progress = RecordingProgress()
    best, runs = identify_multistart([log], ["front_arm.coulomb_friction"], starts=2, seed=1, workers=1,
                                     sensors="ideal", current_cutoff_hz=None, max_iterations=8, progress=progress)
    assert len(runs) == 2 and runs[0].start != runs[1].start
    # fits one after another in this process: each reports its pattern-search iterations, with the cost
    assert [(t["total"], t["desc"], t["closed"]) for t in progress.tasks] == [(8, "fit iterations", True)] * 2
    for t in progress.tasks:
        assert 1 <= t["done"] <= 8 and t["postfix"]["cost"] > 0
    assert best.cost == min(r.cost for r in runs)
    assert best.rollouts == sum(r.rollouts for r in runs)
    assert best.estimates["front_arm.coulomb_friction"] == pytest.approx(truth["front_arm.coulomb_friction"], rel=0.03)


def test_cli_identify_json_and_overlay(synthetic_log, tmp_path, capsys):
    _, log = synthetic_log
    path = log.write(tmp_path / "log.csv")
    rc = main(["identify", str(path), "--fit", "front_arm.coulomb_friction", "--sensors", "ideal", "--cutoff", "0",
               "--max-iterations", "6", "--json", "--out", str(tmp_path / "out")])
    assert rc == 0
    doc = json.loads(capsys.readouterr().out)
    for key in ("estimates", "ci95", "residual_rms", "rollouts", "wall_s"):
        assert key in doc
    assert set(doc["estimates"]) == {"front_arm.coulomb_friction"}
    assert doc["estimates"]["front_arm.coulomb_friction"] == pytest.approx(0.0171 * 1.2, rel=0.03)
    assert "current.front_arm" in doc["residual_rms"] and "angle.core" in doc["residual_rms"]
    overlay = (tmp_path / "out" / "identified.toml").read_text()
    assert "[actuator.front_arm]" in overlay and "coulomb_friction" in overlay
    assert Params().with_overlay(tmp_path / "out" / "identified.toml")["front_arm.coulomb_friction"] == pytest.approx(
        doc["estimates"]["front_arm.coulomb_friction"])
    assert (tmp_path / "out" / "report.md").exists() and list((tmp_path / "out").glob("fit_*.png"))
    assert "spikes replayed" not in doc["message"]
    # with --replay-spikes the message says how many were put back (under the Table A.3 loop the loop's own
    # stick-slip kicks count too: hence the option is meant for the soft break-away loop)
    rc = main(["identify", str(path), "--fit", "front_arm.coulomb_friction", "--cutoff", "0", "--max-iterations", "2",
               "--replay-spikes", "1", "--json", "--out", str(tmp_path / "out2")])
    import re
    assert rc == 0 and re.search(r"; \d+ logged current spikes replayed$", json.loads(capsys.readouterr().out)["message"])


@pytest.mark.parametrize(
    "extra, message",
    [
        (["--fit", "core.bogus"], "unknown parameter 'core.bogus'"),
        (["--fit", "simulation.timestep"], "cannot be identified"),
        (["--fit", "core.backlash", "--bounds", "core.backlash=0.04:0.05"], "exclude its start value"),
        (["--fit", "core.backlash", "--bounds", "core.backlash=0.05"], "--bounds"),
        (["--fit", "core.backlash", "--start", "mass.core=3"], "not among the parameters"),
        (["--fit", "core.backlash", "--replay-spikes", "-1"], "--replay-spikes"),
    ],
)
def test_cli_identify_bad_input_exits_2_with_one_line(synthetic_log, tmp_path, capsys, extra, message):
    _, log = synthetic_log
    path = log.write(tmp_path / "log.csv")
    rc = main(["identify", str(path), *extra, "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err
    assert rc == 2 and message in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "out").exists()  # nothing half-written


def test_cli_identify_rejects_a_log_in_the_wrong_format(tmp_path, capsys):
    bad = tmp_path / "bad.csv"
    bad.write_text("time_s,gripper_cmd_rad\n0.0,0.1\n0.015,0.1\n")
    rc = main(["identify", str(bad), "--fit", "core.backlash"])
    err = capsys.readouterr().err
    assert rc == 2 and "bad.csv" in err and "missing column" in err and len(err.strip().splitlines()) == 1


def test_cli_identify_rejects_frames_that_are_not_15_ms(synthetic_log, tmp_path, capsys):
    import dataclasses

    _, log = synthetic_log
    log = dataclasses.replace(log, time_s=log.time_s * 2.0)  # a copy: the fixture is shared
    path = log.write(tmp_path / "slow.csv")
    rc = main(["identify", str(path), "--fit", "core.backlash"])
    err = capsys.readouterr().err
    assert rc == 2 and "15 ms" in err
    assert np.isfinite(log.time_s).all()


def test_logged_spikes_are_found_where_a_packet_was_dropped_and_replayed_they_reproduce_the_log():
    """A noise-free log with dropped packets: the one-frame current spikes are found at the faulty frames,
    and replayed into the simulated loop (the same parameters) they make it reproduce the log exactly;
    without them it does not."""
    from plir_twin.identify.fit import _Problem, logged_spikes
    from plir_twin.identify.manoeuvres import breakaway_controller

    p = Params(breakaway_controller())
    ref = _front_arm_out_and_back(0.1)
    rec = simulate(ref, p, Options(faults=0.05, seed=3, pre_hold_s=0.0, post_hold_s=0.0))
    log = LabLog.from_record(rec, source="twin (test)")
    spikes = logged_spikes(log, 1.0)
    found = np.argwhere(np.isfinite(spikes))
    assert len(found) >= 5
    # replayed, the same parameters reproduce the log; without the replay they do not
    with_replay = _Problem([log], ["front_arm.static_friction"], p, np.array([p["front_arm.static_friction"]]), "ideal", None, None,
                           replay_spikes_A=1.0)
    without = _Problem([log], ["front_arm.static_friction"], p, np.array([p["front_arm.static_friction"]]), "ideal", None, None)
    x = np.array([1.0])
    r_with, r_without = with_replay.residuals_many([x])[0], without.residuals_many([x])[0]
    assert with_replay.spikes_replayed == len(found)
    rms = lambda r: float(np.sqrt(np.mean(r ** 2)))  # noqa: E731
    assert rms(r_with) < 0.05 * rms(r_without)  # (a drop whose set-point is within 1 A of the controller's is not found)
    assert np.abs(r_without).max() > 10.0  # sensor resolutions: the unreplayed spikes are visible


@pytest.mark.parametrize("joint", ["front_arm", "core"])
def test_breakaway_log_of_one_joint_recovers_its_static_friction_from_the_stand_in(joint):
    """The break-away test (one joint's slow ramps under the soft loop) on the lab stand-in, its noise and dropped
    packets included: with the other parameters at the stand-in's values, the joint's static friction comes back
    within 10% of the hidden value (experiments/identify_lab.py's break-away stage, one joint)."""
    from plir_twin.identify.manoeuvres import breakaway_controller, breakaway_test
    from plir_twin.sim import labstandin

    soft = breakaway_controller()
    name = f"{joint}.static_friction"
    truth = labstandin.hidden_params()
    log = labstandin.run(breakaway_test("front", joint=joint), seed=2045, base=Params(soft))
    known = {k: truth[k] for k in (f"{joint}.coulomb_friction", f"{joint}.backlash", "mass.core")}
    r = identify([log], [name], base=Params(soft | known), max_iterations=40, replay_spikes_A=1.0)
    assert r.identifiable[name]
    assert r.estimates[name] == pytest.approx(truth[name], rel=0.10)
    assert abs(r.estimates[name] / Params()[name] - 1) > 0.05  # it moved from the default (0.04 / 0.003) towards the truth


def test_cli_identify_names_the_file_of_a_log_with_a_gap(synthetic_log, tmp_path, capsys):
    _, log = synthetic_log
    path = log.write(tmp_path / "gappy.csv")
    lines = path.read_text().splitlines()
    h = next(i for i, line in enumerate(lines) if line.startswith("time_s"))
    del lines[h + 20: h + 23]  # a 60 ms gap
    path.write_text("\n".join(lines) + "\n")
    rc = main(["identify", str(path), "--fit", "core.backlash"])
    err = capsys.readouterr().err
    assert rc == 2 and len(err.strip().splitlines()) == 1
    assert f"{path}:{h + 21}: column 'time_s'" in err and "is 60 ms: a gap (missing frames)" in err


def test_identification_errors_name_the_log_file(synthetic_log, tmp_path):
    from plir_twin.exceptions import IdentificationError
    from plir_twin.sim.logs import read

    _, log = synthetic_log
    path = log.write(tmp_path / "slow.csv")
    slow = read(path)
    slow.time_s = np.arange(len(slow.time_s)) * 0.030
    with pytest.raises(IdentificationError, match=f"log {path}: frames must be 15 ms apart"):
        identify([slow], ["core.backlash"])
    gappy = read(path)
    gappy.time_s = np.arange(len(gappy.time_s)) * 0.015
    gappy.time_s[40:] += 0.045  # in memory, past the reader's check
    with pytest.raises(IdentificationError, match=f"log {path}: .* is 60 ms after the one at"):
        identify([gappy], ["core.backlash"])


@pytest.mark.parametrize("extra, message", [
    (["--starts", "0"], "--starts must be >= 1, got 0"),
    (["--workers", "0"], "--workers must be >= 1, got 0"),
    (["--max-iterations", "0"], "--max-iterations must be >= 1, got 0"),
    (["--scheduler", "notanaddress"], "--scheduler must be a Dask scheduler address"),
])
def test_cli_identify_counts_and_scheduler_are_checked_first(synthetic_log, tmp_path, capsys, extra, message):
    _, log = synthetic_log
    path = log.write(tmp_path / "log.csv")
    rc = main(["identify", str(path), "--fit", "core.backlash", *extra, "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err
    assert rc == 2 and message in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "out").exists()


def _all_joints_out_and_back():
    """Every joint out and back twice, to two poses; holds of 0.5 s."""
    a, b = HOME.copy(), HOME.copy()
    a[[0, 1, 2, 3]] += [-0.1, 0.15, 0.3, -0.3]
    b[[0, 1, 2, 3]] += [0.1, -0.1, -0.2, -0.15]
    times = [0.0, 0.5, 1.5, 1.8, 2.8, 3.1, 3.7, 4.0, 4.6, 5.2]
    return joint_reference(times, [HOME, HOME, a, a, HOME, HOME, b, b, HOME, HOME])


def test_noise_free_log_recovers_five_parameters_within_a_tenth_of_a_percent():
    """Four Coulomb frictions and the core's mass, 4-17% off the defaults, from one noise-free log of all joints
    moving: least_squares recovers each within 0.1%, and each 95% interval (never narrower than the solver's
    resolution, 0.1%) covers the truth (measured: at most 0.025% off, 104 rollouts; the pattern search stops
    0.4-1.0% off, within its 1% resolution, after 133). Static friction is set to the Coulomb level in the twin and
    the truth alike: with a stiction peak the cost is rough at the 0.1-1% scale (each break-away moves by whole
    frames), which this test is not about."""
    from plir_twin.params import ACTUATORS

    no_stiction = {f"{a}.static_friction": Params()[f"{a}.coulomb_friction"] for a in ACTUATORS}
    base = Params(no_stiction)
    names = ["gripper.coulomb_friction", "rear_arm.coulomb_friction", "core.coulomb_friction", "front_arm.coulomb_friction", "mass.core"]
    truth = base.replace({n: base[n] * f for n, f in zip(names, (1.13, 0.92, 1.17, 1.08, 1.04))})
    log = _log(truth, _all_joints_out_and_back(), pre_hold_s=0.5, post_hold_s=0.5)
    r = identify([log], names, base=base, solver="least_squares")
    assert r.solver == "least_squares" and r.warnings == []
    for n in names:
        assert r.estimates[n] == pytest.approx(truth[n], rel=1e-3), n
        assert abs(r.estimates[n] / base[n] - 1) > 0.03  # it moved: the start was 4-17% off
        assert r.identifiable[n]
        lo, hi = r.ci95[n]
        assert lo <= truth[n] <= hi and hi - lo >= 2 * r.resolution[n] * (1 - 1e-9)


def test_no_interval_is_narrower_than_the_solvers_resolution(synthetic_log):
    """The pattern search cannot place an estimate closer than its finest step (1% of the start value), least_squares
    than 0.1% (ten times its step tolerance): the intervals say so even where an exact fit of a noise-free log leaves no width."""
    _, log = synthetic_log
    n = "front_arm.coulomb_friction"
    start = Params()[n]
    for solver, floor in (("pattern", 0.01 * start), ("least_squares", 0.001 * start)):
        r = identify([log], [n], sensors="ideal", current_cutoff_hz=None, max_iterations=6, solver=solver)
        assert r.resolution[n] == pytest.approx(floor, rel=1e-9)
        lo, hi = r.ci95[n]
        assert lo <= r.estimates[n] - floor * (1 - 1e-9) and hi >= r.estimates[n] + floor * (1 - 1e-9)
        assert "interval floor" in report_markdown(r)


def test_ideal_sensors_on_a_stand_in_log_warn_and_static_friction_without_breakaway_is_not_identifiable(tmp_path, capsys):
    """The stand-in's log (quantised, noisy) of a Table A.3-loop manoeuvre, fitted with --sensors ideal: one warning
    line on stderr and in the JSON and report; the front arm's static friction, which no break-away segment of the
    log shows, is reported as not identifiable with the reason and the whole admissible range as its interval."""
    from plir_twin.sim import labstandin

    path = labstandin.run(_front_arm_out_and_back(), seed=5).write(tmp_path / "lab.csv")
    rc = main(["identify", str(path), "--fit", "front_arm.static_friction,front_arm.coulomb_friction", "--max-iterations", "2",
               "--json", "--out", str(tmp_path / "out")])
    captured = capsys.readouterr()
    assert rc == 0
    doc = json.loads(captured.out)
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("plir: warning: --sensors ideal fitted to logs whose signals are quantised")
    assert doc["warnings"] == [lines[0].removeprefix("plir: warning: ")]
    assert doc["warnings"][0] in (tmp_path / "out" / "report.md").read_text()
    n = "front_arm.static_friction"
    assert doc["identifiable"][n] is False and "no break-away segment of front_arm" in doc["notes"][n]
    assert doc["ci95"][n] == doc["bounds"][n]
    assert "NOT IDENTIFIABLE" in (tmp_path / "out" / "identified.toml").read_text()


def test_cli_identify_starts_from_the_global_overlay_and_records_it(synthetic_log, tmp_path, capsys):
    """plir --params FILE identify ... --fit NAMES: the fit starts from the overlay (a fitted parameter's start value
    included), and identified.toml and the JSON record it, so that identified.toml is the identified model whole;
    --base (a test's settings, here a controller gain) applies to the fit too but is only named in identified.toml."""
    _, log = synthetic_log
    path = log.write(tmp_path / "log.csv")
    overlay, base = tmp_path / "lab.toml", tmp_path / "test_loop.toml"
    overlay.write_text("[actuator.front_arm]\ncoulomb_friction = 0.019\n\n[mass]\ncore = 2.9\n")
    base.write_text("[actuator.gripper]\nkp = 300.0\n")
    for argv in (["--params", str(overlay), "identify", str(path)], ["identify", str(path), "--params", str(overlay)]):
        out = tmp_path / f"out{len(argv[0])}"
        rc = main([*argv, "--fit", "front_arm.coulomb_friction", "--base", str(base), "--max-iterations", "3", "--cutoff", "0", "--json",
                   "--out", str(out)])
        doc = json.loads(capsys.readouterr().out)
        assert rc == 0
        assert doc["start"]["front_arm.coulomb_friction"] == 0.019
        assert doc["overlay"]["mass.core"] == {"value": 2.9, "source": str(overlay)}
        assert doc["overlay"]["gripper.kp"] == {"value": 300.0, "source": str(base)}
        assert doc["overlay_files"] == [str(overlay), str(base)]
        written = read_overlay(out / "identified.toml")
        assert written["mass.core"] == 2.9 and written["front_arm.coulomb_friction"] == pytest.approx(doc["estimates"]["front_arm.coulomb_friction"])
        assert "gripper.kp" not in written
        text = (out / "identified.toml").read_text()
        assert f"kept from {overlay}: mass.core" in text and f"not kept here: {base}: gripper.kp" in text


def test_cli_identify_params_with_names_says_to_use_fit(synthetic_log, tmp_path, capsys):
    _, log = synthetic_log
    path = log.write(tmp_path / "log.csv")
    rc = main(["identify", str(path), "--params", "core.backlash", "--fit", "core.backlash"])
    err = capsys.readouterr().err
    assert rc == 2 and len(err.strip().splitlines()) == 1 and "--params takes a parameter overlay FILE" in err and "--fit core.backlash" in err
    rc = main(["identify", str(path)])
    err = capsys.readouterr().err
    assert rc == 2 and len(err.strip().splitlines()) == 1 and "--fit" in err


def test_cli_identify_draws_a_progress_bar_with_eta_on_a_terminal(synthetic_log, tmp_path, capsys, monkeypatch):
    from plir_twin.apps import progress_bar

    _, log = synthetic_log
    path = log.write(tmp_path / "log.csv")
    monkeypatch.setattr(progress_bar, "_isatty", lambda stream: True)
    rc = main(["identify", str(path), "--fit", "front_arm.coulomb_friction", "--max-iterations", "3", "--cutoff", "0", "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert rc == 0 and "fit iterations" in err and "/3 [" in err and "<" in err  # count, elapsed<remaining (the ETA)


def test_cli_solvers_are_the_librarys():
    from plir_twin.apps import cli
    from plir_twin.identify import fit

    assert cli.IDENTIFY_SOLVERS == fit.SOLVERS and cli.IDENTIFY_DEFAULT_SOLVER == fit.DEFAULT_SOLVER
