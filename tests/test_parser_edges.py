"""Parser edge cases found by the property tests: integers too large for a float, CSV cells past the csv module's
field limit, a log missing a joint's command column, reordered log columns (read by name, not position)."""

import numpy as np
import pytest

from plir_twin.exceptions import LogFormatError, ParameterError, ScenarioError
from plir_twin.params import Params
from plir_twin.scenario import load, parse
from plir_twin.sim.logs import read

HUGE = 10**400  # TOML integers are arbitrary precision in tomllib; float(HUGE) raises OverflowError
HEADER = ("time_s,gripper_cmd_rad,gripper_meas_rad,gripper_current_A,rear_arm_cmd_rad,rear_arm_meas_rad,rear_arm_current_A,"
          "core_cmd_rad,core_meas_rad,core_current_A,front_arm_cmd_rad,front_arm_meas_rad,front_arm_current_A,battery_current_A")


@pytest.mark.parametrize("data", [
    {"waypoints": [[0, 0, 0.15], [0, 0, HUGE]]},
    {"waypoints": [[0, 0, 0.15], [0, 0, 0.6]], "interval_times": [HUGE]},
    {"waypoints": [[0, 0, 0.15], [0, 0, 0.6]], "avoidance": {"clearance": HUGE}},
    {"waypoints": [[0, 0, 0.15], [0, 0, 0.6]], "obstacle": [{"min": [0, 0, 0], "max": [1, 1, HUGE]}]},
])
def test_scenario_integer_too_large_for_a_float_is_a_scenario_error(data):
    with pytest.raises(ScenarioError):
        parse(data, "huge.toml")


def test_scenario_file_with_a_huge_integer_is_a_scenario_error(tmp_path):
    f = tmp_path / "huge.toml"
    f.write_text(f"waypoints = [[0, 0, 0.15], [0, 0, {HUGE}]]\n")
    with pytest.raises(ScenarioError):
        load(f)


def test_overlay_with_a_huge_integer_is_a_parameter_error(tmp_path):
    f = tmp_path / "huge.toml"
    f.write_text(f"[mass]\ncore = {HUGE}\n")
    with pytest.raises(ParameterError):
        Params().with_overlay(f)


@pytest.mark.parametrize("text", [
    HEADER + "\n0," + "1" * 200000 + ",0,0,0,0,0,0,0,0,0,0,0,0\n0.015,0,0,0,0,0,0,0,0,0,0,0,0,0\n",  # one long cell
    "1" * 200000 + "\n",  # a long header line (e.g. binary junk without commas or newlines)
])
def test_log_with_a_cell_longer_than_the_csv_field_limit_is_a_log_format_error(tmp_path, text):
    f = tmp_path / "long.csv"
    f.write_text(text)
    with pytest.raises(LogFormatError):
        read(f)


def test_log_missing_a_joints_cmd_column_is_a_log_format_error(tmp_path):
    """The format requires NAME_cmd_rad, NAME_meas_rad, NAME_current_A for each joint of the gripper's chain; without
    gripper_cmd_rad the reader drops the gripper joint and returns a three-joint log."""
    header = HEADER.replace("gripper_cmd_rad,", "")
    row = ",".join(["0"] * 13)
    f = tmp_path / "three.csv"
    f.write_text(f"# gripper: front\n{header}\n{row}\n0.015{row[1:]}\n")
    with pytest.raises(LogFormatError, match="gripper_cmd_rad"):
        log = read(f)
        assert log.joints == ("gripper", "rear_arm", "core", "front_arm"), log.joints
        assert np.shape(log.cmd_rad) == (2, 4)


def test_a_log_with_reordered_columns_reads_the_same(tmp_path):
    """Columns are read by name: swapping two joints' columns in the file changes nothing."""
    from plir_twin.sim.logs import LabLog

    t = np.arange(5) * 0.015
    vals = np.arange(5 * 4, dtype=float).reshape(5, 4) / 100
    log = LabLog(time_s=t, joints=("gripper", "rear_arm", "core", "front_arm"), cmd_rad=vals, meas_rad=vals + 1,
                 current_A=vals + 2, battery_current_A=np.full(5, 0.75), gripper="front", source="test")
    path = log.write(tmp_path / "a.csv")
    lines = path.read_text().splitlines()
    i = next(k for k, ln in enumerate(lines) if ln.startswith("time_s"))
    cols = [row.split(",") for row in lines[i:]]
    order = [0] + list(range(4, 7)) + list(range(1, 4)) + list(range(7, len(cols[0])))  # rear_arm's columns before gripper's
    lines[i:] = [",".join(c[j] for j in order) for c in cols]
    swapped = tmp_path / "b.csv"
    swapped.write_text("\n".join(lines) + "\n")
    a, b = read(path), read(swapped)
    assert a.joints == b.joints == ("gripper", "rear_arm", "core", "front_arm")
    np.testing.assert_array_equal(a.cmd_rad, b.cmd_rad)
    np.testing.assert_array_equal(b.cmd_rad[:, 1], vals[:, 1])


def test_a_log_whose_gripper_label_contradicts_its_joint_order_is_refused(tmp_path):
    """A rear-gripper log (columns in the rear chain's order) labelled front, and the reverse."""
    from plir_twin.exceptions import LogFormatError
    from plir_twin.sim.logs import LabLog

    t = np.arange(4) * 0.015
    vals = np.zeros((4, 4))
    for gripper, joints, wrong in (("rear", ("gripper", "front_arm", "core", "rear_arm"), "front"),
                                   ("front", ("gripper", "rear_arm", "core", "front_arm"), "rear")):
        log = LabLog(time_s=t, joints=joints, cmd_rad=vals, meas_rad=vals, current_A=vals, battery_current_A=np.full(4, 0.75),
                     gripper=gripper, source="test")
        path = log.write(tmp_path / f"{gripper}.csv")
        assert read(path).joints == joints  # labelled right: fine
        text = path.read_text().replace(f"# gripper: {gripper}", f"# gripper: {wrong}")
        assert f"# gripper: {wrong}" in text
        bad = tmp_path / f"{gripper}_as_{wrong}.csv"
        bad.write_text(text)
        with pytest.raises(LogFormatError, match=f"in the {gripper} configuration's chain order .* but the log says gripper = {wrong}"):
            read(bad)
