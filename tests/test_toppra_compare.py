"""benchmarks/toppra_compare.py's toppra-free parts: the constraint rows against eqs. 2.19, 2.21 and 2.31, the path
dynamics against the ID model, the retiming, and the one-line exit without toppra (the main suite never needs toppra)."""

import itertools
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "benchmarks"))

import toppra_compare as T  # noqa: E402

from plir_twin.model.twin import Twin  # noqa: E402
from plir_twin.params import Params  # noqa: E402
from plir_twin.scenario import from_waypoints  # noqa: E402
from plir_twin.sim.dynamics import Limits  # noqa: E402
from plir_twin.sim.solver import id_model, solve  # noqa: E402

JOINTS = ("gripper", "rear_arm", "core", "front_arm")  # any order: the limits are per joint


def _rows_value(a, b, c, F, g, u, x):
    v = a * u + b * x + c
    return np.einsum("km,m->k", F, v) - g


def test_rows_are_the_torque_current_and_speed_limits_exactly_at_the_tangent_point():
    p = Params()
    lim = Limits.from_params(p, JOINTS)
    rng = np.random.default_rng(3)
    dyn = {"a": rng.normal(0, 5, (1, 4)), "b": rng.normal(0, 5, (1, 4)), "c": rng.normal(0, 3, (1, 4)), "qs": rng.normal(0, 0.8, (1, 4))}
    u, x = 0.7, 1.9
    a, b, c, F, g = (arr[0] for arr in T.constraint_rows(dyn, lim, np.array([x])))
    val = _rows_value(a, b, c, F, g, u, x)
    tau = dyn["a"][0] * u + dyn["b"][0] * x + dyn["c"][0]
    kr = lim.motor_constant * lim.gear
    np.testing.assert_allclose(val[:8].reshape(2, 4).max(axis=0), np.abs(tau) - lim.torque_Nm, rtol=1e-12)  # eq. 2.19
    battery = np.abs(tau / kr).sum() - (lim.peak_current_A - lim.component_current_A)  # eq. 2.31: the worst sign row
    assert val[8:24].max() == pytest.approx(battery, rel=1e-12)
    speed = kr * np.abs(dyn["qs"][0]) * np.sqrt(x) + lim.resistance * np.abs(tau) / kr - lim.supply_voltage  # eq. 2.21 x r k_phi
    np.testing.assert_allclose(val[24:].reshape(2, 4).max(axis=0), speed, rtol=1e-12)


@pytest.mark.parametrize("x0", [0.2, 1.0, 5.0])
def test_tangent_rows_are_inside_the_speed_limit_for_any_tangent_point(x0):
    lim = Limits.from_params(Params(), JOINTS)
    dyn = {"a": np.full((1, 4), 2.0), "b": np.full((1, 4), -1.0), "c": np.full((1, 4), 0.5), "qs": np.array([[0.3, -0.6, 1.2, 0.0]])}
    kr = lim.motor_constant * lim.gear
    for x in (0.1, 1.0, 3.0):
        a, b, c, F, g = (arr[0] for arr in T.constraint_rows(dyn, lim, np.array([x0])))
        val = _rows_value(a, b, c, F, g, 0.0, x)[24:].reshape(2, 4).max(axis=0)
        tau = dyn["b"][0] * x + dyn["c"][0]
        true = kr * np.abs(dyn["qs"][0]) * np.sqrt(x) + lim.resistance * np.abs(tau) / kr - lim.supply_voltage
        assert np.all(val >= true - 1e-12)  # sqrt(x) <= its tangent line: never looser than eq. 2.21
        assert (abs(x - x0) > 1e-12) == bool(np.any(val > true + 1e-9))  # and exact only at the tangent point (q' != 0)


def test_battery_rows_are_every_sign_pattern():
    lim = Limits.from_params(Params(), JOINTS)
    F = T.constraint_rows({k: np.zeros((1, 4)) for k in ("a", "b", "c", "qs")}, lim, np.ones(1))[3][0]
    kr = lim.motor_constant * lim.gear
    patterns = {tuple(np.sign(row[:4] * kr).astype(int)) for row in F[8:24]}
    assert patterns == set(itertools.product((1, -1), repeat=4))


def test_path_dynamics_give_the_id_models_torque_along_any_retiming():
    """tau = a s'' + b s'^2 + c equals mj_inverse at q(s), q' s', q' s'' + q'' s'^2 (theta0 at its equilibrium)."""
    twin = Twin(Params(), "front")
    idm = id_model(twin)
    spline = solve(from_waypoints([(0.0, 0.0, 0.15), (0.0, 0.1, 0.4), (0.0, 0.0, 0.6)]), twin).command.trajectory
    s = np.linspace(spline.t[0], spline.t[-1], 17)
    sd, sdd = 0.4 + 0.9 * s, 0.9 * (0.4 + 0.9 * s)  # s' = 0.4 + 0.9 s along the path, s'' = s' ds'/ds
    dyn = T.path_dynamics(idm, spline, s)
    inv = idm.inverse(dyn["q"], dyn["qs"] * sd[:, None], dyn["qs"] * sdd[:, None] + dyn["qss"] * (sd**2)[:, None])
    direct = inv["tau_static"] + inv["tau_dynamic"]
    np.testing.assert_allclose(dyn["a"] * sdd[:, None] + dyn["b"] * (sd**2)[:, None] + dyn["c"], direct, rtol=1e-9, atol=1e-9 * np.abs(direct).max())
    assert np.abs(direct).max() > 1.0  # a real torque (N m), not zeros


def test_retiming_of_constant_acceleration_from_rest():
    t, s = T.retimed([0.0, 1.0], [0.0, 2.0], dt=0.01)  # s'' = 1 from rest: s = t^2 / 2, reached at t = sqrt(2)
    assert t[-1] == pytest.approx(np.sqrt(2.0), rel=1e-12) and s[-1] == 1.0
    np.testing.assert_allclose(s[:-1], 0.5 * t[:-1] ** 2, rtol=1e-12)
    np.testing.assert_allclose(T.gridpoint_times([0.0, 1.0, 3.0], [1.0, 1.0, 1.0]), [0.0, 1.0, 3.0])  # s' = 1: t = s


def test_without_toppra_it_exits_2_with_one_line(tmp_path):
    code = ("import sys, runpy; sys.modules['toppra'] = None; sys.argv = ['toppra_compare.py', '--out', sys.argv[1]]; "
            "runpy.run_path(%r, run_name='__main__')" % str(ROOT / "benchmarks" / "toppra_compare.py"))
    proc = subprocess.run([sys.executable, "-c", code, str(tmp_path / "out")], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0] == f"toppra_compare: {T.INSTALL}" and "pip install -e '.[toppra]'" in lines[0]
    assert not (tmp_path / "out").exists()
