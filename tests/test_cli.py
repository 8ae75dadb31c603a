import json
import math
import os

import numpy as np
import pytest

from plir_twin.model.kinematics import Kinematics


@pytest.mark.process
def test_model_info_json(plir):
    rc, out, err = plir("model", "info", "--json")
    assert rc == 0, err
    info = json.loads(out)
    assert [j["name"] for j in info["joints"]] == ["gripper", "rear_arm", "core", "front_arm"]
    assert info["supply_voltage_V"] == 12.0
    assert info["torque_limits_Nm"] == {"gripper": 33.0, "rear_arm": 33.0, "core": 10.5, "front_arm": 33.0}
    assert info["total_mass_kg"] == pytest.approx(6.2)
    arm = info["actuators"][1]
    assert arm["gear"] == 488 and arm["breakaway_torque_joint_Nm"] == pytest.approx(488 * 0.04)
    assert arm["no_load_speed_rad_s"] == pytest.approx(12.0 / (0.019 * 488))


def test_model_info_rear_and_overlay(plir, tmp_path):
    f = tmp_path / "o.toml"
    f.write_text("[actuator.rear_arm]\nsupply_voltage = 14.0\n")
    rc, out, err = plir("--params", f, "model", "info", "--json", "--gripper", "rear")
    assert rc == 0, err
    info = json.loads(out)
    assert [j["name"] for j in info["joints"]] == ["gripper", "front_arm", "core", "rear_arm"]
    assert info["supply_voltage_V"] == 14.0
    rc2, out2, _ = plir("model", "info", "--json", "--params", f)  # --params after the subcommand too
    assert rc2 == 0 and json.loads(out2)["supply_voltage_V"] == 14.0


@pytest.mark.process
def test_the_in_process_command_line_gives_what_the_process_gives(plir, tmp_path):
    """conftest.call_plir (the ``plir`` fixture of the CLI tests not marked ``process``) against a real process: the same
    exit status, stdout and stderr for a result (0), bad input (2, one line naming the file and key) and a usage error."""
    from conftest import call_plir

    bad = tmp_path / "bad.toml"
    bad.write_text("[mass]\ncore = 500\n")
    for args, status in ((("ik", "0", "0.1", "0.4", "--json"), 0), (("ik", "0", "0", "0.4", "--params", bad), 2), (("ik", "0", "0.1"), 2)):
        rc, out, err = plir(*args)
        assert rc == status and bool(out) == (status == 0) and len(err.splitlines()) == (status != 0), (args, rc, err)
        assert call_plir(*args) == (rc, out, err), args


@pytest.mark.process
def test_ik_json(plir):
    rc, out, err = plir("ik", "0", "0.1", "0.4", "--json")
    assert rc == 0, err
    rec = json.loads(out)
    assert len(rec["theta"]) == 5 and rec["residual_m"] <= 1e-3
    theta = np.array(rec["theta"])
    k = Kinematics()
    np.testing.assert_allclose(k.forward(theta)["detached_gripper"], [0, 0.1, 0.4], atol=1e-3)
    assert rec["theta"][0] == pytest.approx(k.line_rotation(theta[1:]), abs=1e-8)


def test_ik_negative_coordinates_and_rear(plir):
    rc, out, err = plir("ik", "-0.27", "0", "0.5", "--gripper", "rear", "--json")
    assert rc == 0, err
    assert json.loads(out)["gripper"] == "rear"


def test_ik_text(plir):
    rc, out, err = plir("ik", "0", "0", "0.6")
    assert rc == 0, err
    assert "residual" in out and "line_rotation" in out and "front_arm" in out


@pytest.mark.parametrize(
    "args, fragment",
    [
        (("ik", "zero", "0", "0.4"), "not a number: 'zero'"),
        (("ik", "0", "nan", "0.4"), "must be finite"),
        (("ik", "0", "0", "inf"), "must be finite"),
        (("ik", "0", "0", "2.0"), "not reachable"),
        (("ik", "0", "0"), "the following arguments are required"),
        (("ik", "0", "0", "0.4", "--elbow"), "unrecognized arguments: --elbow"),
        (("ik", "0", "0", "0.4", "--gripper", "middle"), "invalid choice: 'middle'"),
        (("model",), "missing subcommand"),
        (("--params", "/nonexistent/overlay.toml", "ik", "0", "0", "0.4"), "overlay file not found"),
    ],
)
def test_bad_input_exits_2_with_one_line(plir, args, fragment):
    rc, out, err = plir(*args)
    assert rc == 2
    assert fragment in err
    assert len(err.strip().splitlines()) == 1
    assert "Traceback" not in err


@pytest.mark.parametrize(
    "text, fragment",
    [
        ("[actuator.core\nbacklash = 1\n", "not valid TOML"),
        ("[actuator.core]\nbaclash = 0.03\n", "unknown key 'baclash' in [actuator.core]"),
        ("[actuator.core]\nbacklash = 'x'\n", "core.backlash: expected a number"),
    ],
)
def test_malformed_overlay_exits_2(plir, tmp_path, text, fragment):
    f = tmp_path / "bad.toml"
    f.write_text(text)
    rc, out, err = plir("ik", "0", "0", "0.4", "--params", f)
    assert rc == 2 and fragment in err and len(err.strip().splitlines()) == 1
    assert "Traceback" not in err


@pytest.mark.process
def test_solve_json_and_outputs(plir, tmp_path):
    rc, out, err = plir("solve", "experiments/scenarios/tro_trajectory_1.toml", "--json", "--out", tmp_path / "o")
    assert rc == 0, err
    s = json.loads(out)
    for key in ("gripper", "model", "waypoints", "interval_times_s", "duration_s", "charge_C", "limit_ratio", "binding_limit", "wall_s"):
        assert key in s
    assert s["model"] == "id" and s["gripper"] == "front"
    assert set(s["limit_ratio"]) == {"torque", "speed", "current"}
    assert max(s["limit_ratio"].values()) <= 1.0 and s["limit_ratio"][s["binding_limit"]] >= 0.98
    assert (tmp_path / "o" / "record.npz").exists() and (tmp_path / "o" / "command.csv").exists()


@pytest.mark.parametrize(
    "text, fragment",
    [
        ("waypoints = [[0, 0, 0.15]]\n", "need at least two waypoints"),
        ("waypoints = [[0, 0, 0.15], [0, 0, nan]]\n", "waypoints[1][2]: must be finite"),
        ("waypoints = [[0, 0, 0.15], [0, 0, 0.6], [0, 0, 2.5]]\n", "waypoints[2] (0.0, 0.0, 2.5)"),
        ("waypoints = [[0, 0, 0.15], [0, 0, 0.6]]\ninterval_times = [1, 1]\n", "need 1 interval times, got 2"),
        ("waypoints = [[0, 0, 0.15], [0, 0, 0.6]]\ninterval_times = [-1]\n", "interval_times[0]: must be > 0 s"),
        ("waypoints = [[0, 0, 0.15], [0, 0, 0.6]]\n[spline]\ndegree = 7\n", "spline.degree: must be 3 or 5"),
        ("waypoints = [[0, 0, 0.15], [0, 0, 0.6]]\n[[obstacle]]\nmin = [0, 0, 1]\nmax = [0, 0, 0]\n", "min > max on z"),
        ("waypoints = [[0, 0, 0.15], [0, 0, 0.6]]\ncolour = 'red'\n", "unknown key 'colour'"),
        ("<xml>not toml</xml>\n", "not valid TOML"),
    ],
)
def test_solve_bad_scenarios_exit_2(plir, tmp_path, text, fragment):
    f = tmp_path / "bad.toml"
    f.write_text(text)
    out_dir = tmp_path / "out"
    rc, out, err = plir("solve", f, "--out", out_dir)
    assert rc == 2, (out, err)
    assert fragment in err and len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert not out_dir.exists()  # nothing half-written


@pytest.mark.process
def test_simulate_json_and_log(plir, tmp_path):
    log = tmp_path / "lab.csv"
    rc, out, err = plir("simulate", "experiments/scenarios/ito_trajectory_1.toml", "--model", "full", "--seed", "2",
                        "--sensors", "lab", "--faults", "0.01", "--json", "--log", log)
    assert rc == 0, err
    s = json.loads(out)
    assert s["model"] == "full" and set(s["tracking_rmse_rad"]) == {"gripper", "rear_arm", "core", "front_arm"}
    assert s["charge_C"] > s["id_charge_C"] > 0 and s["duration_s"] == pytest.approx(1.9)
    from plir_twin.sim.logs import read

    assert read(log).joints == ("gripper", "rear_arm", "core", "front_arm")


@pytest.mark.parametrize("args, fragment", [
    (("--faults", "1.5"), "must be a probability"),
    (("--faults", "nan"), "must be finite"),
    (("--seed", "x"), "invalid int value"),
    (("--seed", "-1"), "--seed must be >= 0, got -1"),
    (("--model", "id"), "invalid choice: 'id'"),
    (("--pre-hold", "-1"), "must be >= 0"),
])
def test_simulate_bad_options(plir, args, fragment):
    rc, out, err = plir("simulate", "experiments/scenarios/ito_trajectory_1.toml", *args)
    assert rc == 2 and fragment in err and len(err.strip().splitlines()) == 1


@pytest.mark.process
def test_bench_json(bench_json):
    rc, out, err = bench_json  # a real process (conftest.bench_json), shared with tests/test_bench_online.py
    assert rc == 0, err
    b = json.loads(out)
    for key in ("rollout_overhead", "rollout_overhead_cpu", "batch_speedup", "id_speedup", "id_overhead", "cores"):
        assert key in b and b[key] > 0
    st = b["spacetime"]  # Section 4.3.3's online test of spacetime on the clamp: eq. 4.5 at I_C = 0.75 A
    assert st["evaluations"] > 100 and st["cost_C"] < st["start_cost_C"] and st["workers"] >= 1
    assert st["computing_charge_C"] == pytest.approx(0.75 * (st["ito_wall_s"] + st["spacetime_wall_s"]))
    assert st["saved_from_start_C"] == pytest.approx(st["start_cost_C"] - st["cost_C"])
    on = st["online"]  # the online budget beside the defaults: spacetime's SLSQP search (deterministic), the same test
    assert on["budget"] == {"search": "slsqp"} and on["generations"] < st["generations"] and on["workers"] == 1
    assert on["success"] and on["cost_C"] <= 1.02 * st["cost_C"] and 0 < on["spacetime_cpu_s"]
    assert on["cost_C"] < on["start_cost_C"] == st["start_cost_C"] and on["evaluations"] < st["evaluations"]
    assert on["computing_charge_C"] == pytest.approx(0.75 * (on["ito_wall_s"] + on["spacetime_wall_s"]))
    assert on["cost_above_default"] == pytest.approx(on["cost_C"] / st["cost_C"] - 1.0)
    ol = b["online"]  # (g): clamp_auto through plir_twin.optimise.online, both passes (tests/test_bench_online.py checks the numbers)
    assert [p["gripper"] for p in ol["passes"]] == ["front", "rear"] and ol["evaluations"] > 0
    assert ol["cpu_per_evaluation_s"] == pytest.approx(ol["optimise_cpu_s"] / ol["evaluations"]) and isinstance(ol["pays"], bool)


@pytest.mark.process
def test_optimise_json(plir):
    rc, out, err = plir("optimise", "experiments/scenarios/tro_trajectory_1.toml", "--method", "tro", "--model", "id", "--json")
    assert rc == 0, err
    s = json.loads(out)
    o = s["optimiser"]
    assert o["method"] == "tro" and o["evaluations"] >= o["iterations"] > 0
    assert o["baseline_charge_C"] > s["charge_C"] and len(o["trace"]) == o["evaluations"]
    assert max(s["limit_ratio"].values()) <= 1.0
    assert o["success"] is True and o["reason"] == "" and o["cost_C"] <= o["start_cost_C"] and err == ""
    assert s["clearance"]["commanded"]["distance_m"] is None  # no obstacle in the scenario


def test_optimise_exits_3_whenever_unsuccessful_and_every_manoeuvre_json_has_its_clearance(plir, tmp_path):
    """jumper.toml: the given waypoints cut the pistol grip's corner; ITO bends the spline but cannot keep 2 cm: the result
    is produced (JSON, --out) and not acceptable, exit 3 with the reason on one line."""
    rc, out, err = plir("optimise", "experiments/scenarios/jumper.toml", "--method", "ito", "--model", "id", "--json", "--out", tmp_path)
    assert rc == 3 and len(err.strip().splitlines()) == 1 and err.startswith("plir: optimisation unsuccessful: ")
    s = json.loads(out)
    o = s["optimiser"]
    assert o["success"] is False and o["reason"] and o["reason"] in err and (tmp_path / "record.npz").exists()
    c = s["clearance"]["commanded"]
    assert 0.0 < c["distance_m"] < 0.02 and c["obstacle"] == "jumper pistol grip" and c["part"].startswith("front_gripper_")
    assert "closer than the clearance" in o["reason"] and o["clearance_required_m"] == 0.02
    # solve: the commanded path at the time-scaled equal ratios goes 10.7 mm into the grip; simulate adds the simulated path
    rc, out, err = plir("solve", "experiments/scenarios/jumper.toml", "--json")
    assert rc == 0, err
    c = json.loads(out)["clearance"]
    assert c.keys() == {"commanded"} and c["commanded"]["distance_m"] == pytest.approx(-0.0107, abs=5e-4)
    assert c["commanded"]["line"]["distance_m"] > 0
    rc, out, err = plir("simulate", "experiments/scenarios/jumper.toml", "--json")
    assert rc == 0, err
    s = json.loads(out)
    c = s["clearance"]
    assert c["simulated"]["distance_m"] < 0 and c["simulated"]["obstacle"] == "jumper pistol grip"
    # the commanded path on the rollout's clock: the same minimum, 1 s (the lead-in hold) later than solve's
    assert c["commanded"]["time_s"] == pytest.approx(0.375 + s["trajectory_window_s"][0], abs=0.02)


@pytest.mark.parametrize("where", ["under_a_file", "a_file", "a_directory_in_the_way"])
def test_output_oserror_exits_2_with_one_line_naming_the_path(plir, tmp_path, where):
    existing = tmp_path / "existing"
    existing.write_text("keep me\n")
    out = {"under_a_file": existing / "sub", "a_file": existing, "a_directory_in_the_way": tmp_path / "o"}[where]
    if where == "a_directory_in_the_way":
        (out / "summary.json").mkdir(parents=True)  # a directory where an output file goes
    rc, stdout, err = plir("solve", "experiments/scenarios/clamp.toml", "--out", out)
    assert rc == 2, (stdout, err)
    lines = err.splitlines()
    assert len(lines) == 1 and "Traceback" not in err
    assert lines[0].startswith(f"plir: error: cannot write {out}{os.sep}")
    assert str(out) in lines[0] and stdout == ""
    assert existing.read_text() == "keep me\n"


def test_output_oserror_of_a_render_names_the_video(plir, tmp_path):
    rc, _, err = plir("solve", "experiments/scenarios/tro_trajectory_1.toml", "--out", tmp_path / "rec")
    assert rc == 0, err
    blocker = tmp_path / "file"
    blocker.write_text("")
    rc, stdout, err = plir("render", tmp_path / "rec" / "record.npz", "--fps", "2", "--size", "64x48", "--out", blocker / "v.mp4")
    assert rc == 2, (stdout, err)
    assert err.splitlines() == [f"plir: error: cannot write {blocker / 'v.mp4'}: {blocker} is not a folder"]


@pytest.mark.parametrize(
    "intervals, fragment",
    [
        # refused by the scenario's bounds now, before the spline sees them (scipy's ValueError once)
        ("[1e-300, 1e-300]", "interval_times[0]: must be >= 0.015 s (one controller frame), got 1e-300"),
        ("[1e308, 1e308]", "interval_times"),
    ],
)
def test_spline_errors_exit_2_with_one_line(plir, tmp_path, intervals, fragment):
    """interval_times that would break the spline (scipy's ValueError once): one line, no traceback."""
    f = tmp_path / "s.toml"
    f.write_text(f"waypoints = [[0, 0, 0.15], [0, 0.1, 0.4], [0, 0, 0.6]]\ninterval_times = {intervals}\n")
    rc, out, err = plir("solve", f)
    assert rc == 2, (out, err)
    assert len(err.splitlines()) == 1 and err.startswith("plir: error: ") and fragment in err
    assert "Traceback" not in err and "Warning" not in err


def test_render_rejects_a_zero_frame_rate_and_an_empty_record(plir, tmp_path):
    rc, _, err = plir("solve", "experiments/scenarios/tro_trajectory_1.toml", "--out", tmp_path / "rec")
    assert rc == 0, err
    rc, out, err = plir("render", tmp_path / "rec" / "record.npz", "--fps", "0", "--out", tmp_path / "v.mp4")
    assert rc == 2 and err.splitlines() == ["plir: error: --size and --fps must be positive, got '640x480' at 0 fps"]
    empty = tmp_path / "empty.npz"
    empty.write_bytes(b"")
    rc, out, err = plir("render", empty, "--out", tmp_path / "v.mp4")
    assert rc == 2 and err.splitlines() == [f"plir: error: {empty}: not a record written by plir solve/simulate/optimise --out (EOFError)"]


def test_a_design_error_exits_2_with_one_line(monkeypatch, capsys):
    """A DesignError raised by the library (an unknown joint) reaches the user as one line."""
    from plir_twin.apps import cli
    from plir_twin.apps.cli import ik as cli_ik
    from plir_twin.identify.design import actuator_model

    monkeypatch.setattr(cli_ik, "cmd_ik", lambda args: actuator_model(joint="elbow"))
    assert cli.main(["ik", "0", "0", "0.4"]) == 2
    out, err = capsys.readouterr()
    assert out == "" and err == "plir: error: unknown joint 'elbow' (one of gripper, rear_arm, core, front_arm)\n"


def _error_classes():
    from plir_twin import exceptions

    return [c for c in vars(exceptions).values() if isinstance(c, type) and issubclass(c, exceptions.PlirError)]


@pytest.mark.parametrize("cls", _error_classes(), ids=lambda c: c.__name__)
def test_every_plir_error_exits_2_with_one_line(monkeypatch, capsys, cls):
    """Bad input exits 2; a result that is not acceptable (UnacceptableResult) exits 3, also with one line."""
    from plir_twin.apps import cli
    from plir_twin.apps.cli import ik as cli_ik
    from plir_twin.exceptions import UnacceptableResult

    def boom(args):
        raise cls(f"{cls.__name__} at a place")

    monkeypatch.setattr(cli_ik, "cmd_ik", boom)
    unacceptable = issubclass(cls, UnacceptableResult)
    assert cli.main(["ik", "0", "0", "0.4"]) == (3 if unacceptable else 2)
    assert capsys.readouterr() == ("", f"plir: {'' if unacceptable else 'error: '}{cls.__name__} at a place\n")


def test_an_unnamed_oserror_exits_2_with_one_line_naming_the_file(monkeypatch, capsys):
    from plir_twin.apps import cli
    from plir_twin.apps.cli import ik as cli_ik

    def boom(args):
        raise PermissionError(13, "Permission denied", "/read-only/out.json")

    monkeypatch.setattr(cli_ik, "cmd_ik", boom)
    assert cli.main(["ik", "0", "0", "0.4"]) == 2
    assert capsys.readouterr() == ("", "plir: error: /read-only/out.json: Permission denied\n")


def test_the_error_classes_are_one_hierarchy():
    import plir_twin
    from plir_twin import exceptions
    from plir_twin.apps import cli
    from plir_twin.identify import calibrate, design, fit, frequency, manoeuvres
    from plir_twin.optimise import sweep
    from plir_twin.plan import graph

    classes = _error_classes()
    assert {c.__name__ for c in classes} >= {"DesignError", "EvaluationError", "IdentificationError", "PlanningError",
                                             "UsageError", "SweepError", "OutputError"}
    for c in classes:
        assert c.__module__ == "plir_twin.exceptions" and c.__doc__
        assert getattr(plir_twin, c.__name__) is c and c.__name__ in plir_twin.__all__
    assert fit.IdentificationError is frequency.IdentificationError is manoeuvres.IdentificationError
    assert issubclass(exceptions.EvaluationError, exceptions.IdentificationError)
    for module, name in ((calibrate, "EvaluationError"), (design, "DesignError"), (graph, "PlanningError"),
                         (sweep, "SweepError"), (cli, "UsageError")):
        assert getattr(module, name) is getattr(exceptions, name)


def test_every_option_of_every_command_has_help():
    import argparse

    from plir_twin.apps.cli import build_parser

    missing = []

    def walk(parser, path):
        for action in parser._actions:
            if isinstance(action, argparse._SubParsersAction):
                for name, sub in action.choices.items():
                    walk(sub, path + [name])
            elif action.help is None and action.dest != "help":
                missing.append(" ".join(path + [action.option_strings[0] if action.option_strings else action.dest]))

    walk(build_parser(), ["plir"])
    assert missing == []


@pytest.mark.parametrize("args", [
    ["solve", "experiments/scenarios/clamp.toml", "--json"],
    ["model", "info", "--json"],
    ["model", "info"],
    ["ik", "0", "0.1", "0.4", "--json"],
])
def test_a_closed_pipe_ends_quietly(args, tmp_path):
    """`plir ... | true`: the reader is gone before anything is written; no traceback, no "Exception ignored"."""
    import subprocess
    import sys

    from conftest import ROOT

    r, w = os.pipe()
    os.close(r)  # the reader went away
    proc = subprocess.run([sys.executable, "-m", "plir_twin", *args], cwd=ROOT, stdout=w, stderr=subprocess.PIPE, text=True, timeout=300)
    os.close(w)
    assert proc.returncode == 141 and proc.stderr == ""


def test_a_closed_pipe_mid_output_ends_quietly(tmp_path):
    """A large JSON into `head -c 10`: the reader leaves after a few bytes."""
    import subprocess
    import sys

    from conftest import ROOT

    cmd = f"{sys.executable} -m plir_twin landscape experiments/scenarios/tro_trajectory_1.toml --grid 0.2:2:0.05 --workers 1 --json " \
          f"--out {tmp_path / 'l'} | head -c 10"
    proc = subprocess.run(["bash", "-o", "pipefail", "-c", cmd], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert len(proc.stdout) == 10 and proc.stderr == "" and proc.returncode in (0, 141)
    assert (tmp_path / "l" / "landscape.json").stat().st_size > 65536  # more than a pipe holds


def test_a_broken_pipe_that_is_not_stdout_is_an_error(monkeypatch, capsys):
    from plir_twin.apps import cli
    from plir_twin.apps.cli import ik as cli_ik

    def boom(args):
        raise BrokenPipeError(32, "Broken pipe")

    monkeypatch.setattr(cli_ik, "cmd_ik", boom)
    monkeypatch.setattr(cli.parser, "_stdout_closed", lambda: False)
    assert cli.main(["ik", "0", "0", "0.4"]) == 2
    assert capsys.readouterr().err == "plir: error: Broken pipe\n"


def test_non_finite_numbers_never_reach_json_output(monkeypatch, capsys, tmp_path):
    from plir_twin.apps import cli
    from plir_twin.apps.cli import ik as cli_ik
    from plir_twin.exceptions import OutputError
    from plir_twin.io import dumps_finite, non_finite, write_json_atomic

    assert non_finite({"a": [1.0, {"b": float("inf")}]}) == ("a[1].b", float("inf"))
    assert non_finite({"a": [1, "x", None, 2.5]}) is None
    with pytest.raises(OutputError, match=r"cannot write out.json: 'starts\[0\].cost' is nan \(JSON holds finite numbers only\)"):
        dumps_finite({"starts": [{"cost": float("nan")}]}, "out.json")
    with pytest.raises(OutputError, match="'x' is -inf"):
        write_json_atomic(tmp_path / "o.json", {"x": -math.inf})
    assert not (tmp_path / "o.json").exists()

    class Rec:
        def summary(self):
            return {"charge_C": float("inf")}

    monkeypatch.setattr(cli_ik, "cmd_ik", lambda args: cli.common.emit(args, Rec().summary(), Rec(), lambda: []))
    assert cli.main(["ik", "0", "0", "0.4", "--json"]) == 2
    out, err = capsys.readouterr()
    assert out == "" and err == "plir: error: cannot write standard output: 'charge_C' is inf (JSON holds finite numbers only)\n"


def test_limits_command_landscape_has_the_id_models_violations(plir, tmp_path):
    """--limits command: the closed-loop landscape's violated limits are the ID model's on the same grid (the command's
    check), its costs the closed loop's charge plus those penalties; the option needs the closed loop."""
    sc = "experiments/scenarios/tro_trajectory_1.toml"
    grid = "0.5:0.8:0.3"
    rc, out, err = plir("landscape", sc, "--model", "id", "--grid", grid, "--out", tmp_path / "id", "--json")
    assert rc == 0, err
    ident = json.loads(out)
    rc, out, err = plir("landscape", sc, "--model", "full", "--limits", "command", "--grid", grid, "--out", tmp_path / "cmd", "--json")
    assert rc == 0, err
    cmd = json.loads(out)
    assert cmd["violated"] == ident["violated"] and any(ident["violated"]) and not all(ident["violated"])
    assert all(c > i for c, i in zip(cmd["charge_C"], ident["charge_C"]))  # friction's charge: the closed loop's J
    rc, out, err = plir("optimise", sc, "--model", "id", "--limits", "command")
    assert rc == 2 and len(err.strip().splitlines()) == 1 and "--model full" in err


def test_sensors_lab_landscape_costs_the_noisy_closed_loop(plir, tmp_path):
    """--sensors lab: each landscape point is the closed loop with the lab's sensor model (seed 0), as plir simulate
    --sensors lab gives it; its checkpoint is not the ideal-sensor one's; the option needs the closed loop."""
    from plir_twin.optimise.sweep import SweepError, spec_from
    from plir_twin.scenario import load
    from plir_twin.sim.closed_loop import Options, simulate
    from plir_twin.sim.solver import command_at

    sc = "experiments/scenarios/tro_trajectory_1.toml"
    rc, out, err = plir("landscape", sc, "--model", "full", "--limits", "command", "--sensors", "lab", "--grid", "0.8:0.8:0.1",
                        "--out", tmp_path / "lab", "--json")
    assert rc == 0, err
    lab = json.loads(out)
    direct = simulate(command_at(load(sc), [0.8, 0.8]), options=Options(ideal_sensors=False, seed=0))
    ideal = simulate(command_at(load(sc), [0.8, 0.8]))
    assert lab["charge_C"] == [pytest.approx(direct.charge_C, rel=1e-12)] and direct.charge_C > 1.1 * ideal.charge_C
    # one point per axis: no contour plot, and the reason instead of a crash
    assert not any(f.endswith(".png") for f in lab["files"])
    assert lab["figure_note"] == "no figure: a contour plot needs at least 2 points per axis, this grid has 1"
    scenario = load(sc)
    fingerprint = lambda **kw: spec_from(scenario, "ito", "full", "0.8:0.8:0.1", **kw).fingerprint()  # noqa: E731
    assert fingerprint(sensors="lab") != fingerprint() == fingerprint(sensors="ideal")
    with pytest.raises(SweepError, match="sensors must be ideal or lab, got 'noisy'"):
        spec_from(scenario, "ito", "full", "0.8:0.8:0.1", sensors="noisy").validate()
    rc, out, err = plir("landscape", sc, "--model", "id", "--sensors", "lab", "--grid", "0.8:0.8:0.1", "--out", tmp_path / "x")
    assert rc == 2 and len(err.strip().splitlines()) == 1 and "--model full" in err
