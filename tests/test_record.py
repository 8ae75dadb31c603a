import json

import numpy as np
import pytest

from plir_twin.scenario import from_waypoints
from plir_twin.sim.record import ARRAYS, TrajectoryRecord
from plir_twin.sim.solver import solve


@pytest.fixture(scope="module")
def record():
    return solve(from_waypoints([(0, 0, 0.15), (0, 0.1, 0.4), (0, 0, 0.6)], name="traj 1"))


def test_save_load_is_lossless(record, tmp_path):
    path = record.save(tmp_path / "r.npz")
    back = TrajectoryRecord.load(path)
    for name in ARRAYS:
        np.testing.assert_array_equal(getattr(back, name), getattr(record, name))
    assert back.summary() == record.summary()


def test_outputs(record, tmp_path):
    files = record.write_outputs(tmp_path / "out")
    assert sorted(p.name for p in files) == ["command.csv", "record.npz", "summary.json"]
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    for key in ("gripper", "model", "waypoints", "interval_times_s", "duration_s", "charge_C", "limit_ratio", "binding_limit", "wall_s"):
        assert key in summary
    lines = (tmp_path / "out" / "command.csv").read_text().splitlines()
    assert lines[0] == "time_s,gripper_rad,rear_arm_rad,core_rad,front_arm_rad"
    rows = np.array([[float(v) for v in line.split(",")] for line in lines[1:]])
    np.testing.assert_allclose(np.diff(rows[:-1, 0]), 0.015, atol=1e-6)
    assert rows[-1, 0] == pytest.approx(record.duration_s, abs=1e-6)
    np.testing.assert_allclose(rows[0, 1:], record.waypoint_theta[0, 1:], atol=1e-9)
    np.testing.assert_allclose(rows[-1, 1:], record.waypoint_theta[-1, 1:], atol=1e-9)


def test_record_end_effector_path_follows_waypoints(record):
    # the interpolating spline passes the waypoints: the path reaches the first and last exactly
    np.testing.assert_allclose(record.ee_path[0], [0, 0, 0.15], atol=1e-3)
    np.testing.assert_allclose(record.ee_path[-1], [0, 0, 0.6], atol=1e-3)
    assert record.ee_path[:, 1].max() > 0.09  # goes out to the intermediate waypoint's y = 0.1
