"""benchmarks/drake_compare.py's drake-free parts: the peer model, trajectories into commands, the twin's verdict, the table,
and the one-line exit without drake (the main suite has no drake: its wheels need Python >= 3.12)."""

import json
import subprocess
import sys

import mujoco
import numpy as np
import pytest
from conftest import ROOT

sys.path.insert(0, str(ROOT / "benchmarks"))
import drake_compare as D  # noqa: E402

from plir_twin.scenario import load  # noqa: E402

CLAMP = load(ROOT / "experiments" / "scenarios" / "clamp.toml")


def _clamped_knots(T, m, order):
    inner = np.linspace(0.0, T, m - order + 2)[1:-1]
    return np.concatenate((np.zeros(order), inner, np.full(order, T)))


def test_a_drake_bspline_becomes_the_commands_spline_exactly():
    # a clamped cubic B-spline whose control points sit on a line at their Greville abscissae is that line
    T, m, order = 1.2, 14, 4
    t = _clamped_knots(T, m, order)
    greville = np.array([t[i + 1:i + order].mean() for i in range(m)])
    a, b = np.array([-0.15, 0.15, 0.0, 0.15]), np.array([0.5, -0.4, 0.1, -0.6])
    cmd = D.command_from_bspline(t, a + np.outer(greville, b), order, CLAMP)
    ts = np.linspace(0.0, T, 97)
    assert cmd.duration_s == pytest.approx(1.2, abs=1e-12)
    assert np.abs(cmd.angles(ts) - (a + np.outer(ts, b))).max() < 1e-12
    assert cmd.degree == 3 and cmd.joints == ("gripper", "rear_arm", "core", "front_arm")
    assert np.allclose(cmd.waypoint_q, [a, a + T * b], atol=1e-12)
    assert np.allclose(cmd.waypoints, [[0.0, 0.0, 0.15], [0.0, 0.0, 0.6]])


def test_dense_samples_become_a_quintic_that_reproduces_them():
    # a quintic polynomial (the minimum-jerk rest-to-rest move) lies in the spline's space: the fit is exact
    T = 1.5
    ts = np.linspace(0.0, T, 151)
    q0, q1 = np.array([-0.153, 0.153, 0.0, 0.153]), np.array([0.430, -0.345, 0.0, -0.643])
    tau = ts / T
    s = 10 * tau**3 - 15 * tau**4 + 6 * tau**5
    theta = q0 + np.outer(s, q1 - q0)
    cmd = D.command_from_samples(ts, theta, CLAMP)
    mid = np.linspace(0.0, T, 1000)
    tm = mid / T
    exact = q0 + np.outer(10 * tm**3 - 15 * tm**4 + 6 * tm**5, q1 - q0)
    assert cmd.degree == 5 and cmd.duration_s == pytest.approx(T)
    assert np.abs(cmd.angles(mid) - exact).max() < 1e-9
    with pytest.raises(ValueError):
        D.command_from_samples(ts[::-1], theta, CLAMP)


def test_peer_model_has_the_twins_collision_geometry():
    from plir_twin.plan.clearance import checker_for

    xml = D.peer_mjcf(CLAMP)
    m = mujoco.MjModel.from_xml_string(xml)
    d = mujoco.MjData(m)
    assert [m.joint(j).name for j in range(m.njnt)] == ["line_rotation", "gripper", "rear_arm", "core", "front_arm", "upright"]
    assert all(m.geom_group[g] == 3 for g in range(m.ngeom))  # collision geoms only
    assert np.allclose(m.geom("obstacle_0").size, [0.065, 0.05, 0.11])
    # a pose on the clamp pass, theta0 at its equilibrium: the gripper housing's distance from the clamp as the twin measures it
    q = np.array([0.37128, -0.26731, -0.24155, -0.59514])
    from plir_twin.model.kinematics import Kinematics

    theta0 = Kinematics().line_rotation(q)
    d.qpos[:5] = [theta0, *q]
    mujoco.mj_kinematics(m, d)
    d.qpos[5] = D.upright_angle(d.xmat[m.body("front_gripper").id].reshape(3, 3))
    mujoco.mj_kinematics(m, d)
    peer = mujoco.mj_geomDistance(m, d, m.geom("front_gripper_housing").id, m.geom("obstacle_0").id, 1.0, None)
    checker = checker_for(CLAMP)
    full = np.zeros(checker.model.nq)
    full[checker.model.joint("line_rotation").qposadr[0]] = theta0
    for name, v in zip(("gripper", "rear_arm", "core", "front_arm"), q):
        full[checker.model.joint(f"{name}_motor").qposadr[0]] = v
    twin = checker.distances_at(full)[("front_gripper_housing", "suspension clamp")]
    assert peer == pytest.approx(twin, abs=1e-6)
    assert 0.0 < twin < 0.05


def test_no_load_speeds_are_eq_2_21_at_zero_current():
    from plir_twin.params import Params

    v = D.no_load_speeds(Params(), ("gripper", "core"))
    assert v[0] == pytest.approx(12.0 / (488.0 * 0.019))  # 1.294 rad/s: 12 V over 488:1 and 0.019 N m/A


def test_twin_verdict_of_the_clamp_baseline_and_the_table():
    from plir_twin.sim.solver import solve

    base = solve(CLAMP)
    v = D.twin_verdict(base.command, CLAMP)
    assert v["duration_s"] == pytest.approx(1.418, abs=1e-3)  # the time-scaled baseline (README: 1.418 s, speed-bound)
    assert v["id"]["J_C"] == pytest.approx(4.611, abs=1e-3)
    assert v["id"]["clearance"]["distance_m"] < 0  # the waypoints' spline cuts the clamp (issue 16)
    assert not v["feasible"] and any("collides" in p for p in v["problems"])
    rows = [{"method": "baseline", "success": True, "reason": "", "solve_s": 0.25, "verdict": v}]
    text = D.comparison_table(rows)
    assert "| baseline | yes | 0.25 | 1.418 |" in text and D._ratio(1.74e8) == "1.7e+08" and f"{v['full']['J_C']:.2f}" in text
    json.dumps(v, allow_nan=False)


def test_without_drake_it_exits_2_with_one_line(tmp_path):
    proc = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "drake_compare.py"), "--out", str(tmp_path)], cwd=ROOT,
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "pip install -e '.[compare]'" in lines[0]
    assert not list(tmp_path.iterdir())
