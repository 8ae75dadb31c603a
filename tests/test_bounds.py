"""Inputs that make no physical sense are refused, work is bounded before it starts, instability is reported.

Parameters (plir_twin.params: every one has physical bounds), scenario fields (plir_twin.scenario), zero backlash
(the rigid gear), the work limits (plir_twin.budget), instability detection in single and batched rollouts, and
the command line's answers to each: exit 2, one line on stderr naming the file, key and bound, no traceback.
"""

import dataclasses
import math
import os
import resource
import subprocess
import sys

import mujoco
import numpy as np
import pytest
from conftest import ROOT

from plir_twin import budget
from plir_twin.exceptions import ParameterError, ScenarioError, SimulationError, WorkLimitError
from plir_twin.model.kinematics import Kinematics
from plir_twin.model.mjcf import build_model
from plir_twin.params import ACTUATORS, NAMES, Params, read_overlay, spec
from plir_twin.scenario import from_waypoints
from plir_twin.sim.closed_loop import Options, rollout_signals, simulate, simulate_batch
from plir_twin.sim.dynamics import IDModel
from plir_twin.sim.solver import command_at, solve
from plir_twin.trajectory.command import joint_reference
from plir_twin.trajectory.spline import fit, waypoint_times

CLAMP = "experiments/scenarios/clamp.toml"
TRAJ = [(0, 0, 0.15), (0, 0.1, 0.4), (0, 0, 0.6)]
HOME = Kinematics().home


def _one_line_error(rc, err, *fragments):
    assert rc == 2, err
    assert len(err.strip().splitlines()) == 1, err
    assert "Traceback" not in err and "WARNING" not in err, err
    for f in fragments:
        assert f in err, (f, err)


def _plir_capped(*args, gib: float = 3.0):
    """The command line in a subprocess whose address space is capped at ``gib`` GiB (the refusals must come
    before any large allocation: the measured cases asked for 5-17 GB)."""
    cap = int(gib * 2**30)

    def limit():
        resource.setrlimit(resource.RLIMIT_AS, (cap, cap))

    proc = subprocess.run([sys.executable, "-m", "plir_twin", *map(str, args)], capture_output=True, text=True, cwd=ROOT,
                          env=dict(os.environ), preexec_fn=limit, timeout=300)
    return proc.returncode, proc.stdout, proc.stderr


def _overlay(tmp_path, text, name="o.toml"):
    f = tmp_path / name
    f.write_text(text)
    return f


# --------------------------------------------------------------------------- parameter bounds


def test_every_parameter_has_bounds_around_its_default_and_a_reason():
    for name in NAMES:
        s = spec(name)
        assert s.minimum is not None and s.maximum is not None, name
        assert math.isfinite(s.minimum) and math.isfinite(s.maximum) and s.minimum < s.maximum, name
        assert s.minimum <= s.default <= s.maximum, name
        assert s.bounds, name
    counts = {n for n in NAMES if spec(n).integer}
    assert counts == {"controller.delay_frames", "sensors.angle_bits", "sensors.current_bits"}
    assert (spec("controller.delay_frames").minimum, spec("controller.delay_frames").maximum) == (0, 1)
    assert (spec("sensors.angle_bits").minimum, spec("sensors.angle_bits").maximum) == (1, 24)
    assert (spec("core.backlash").minimum, spec("core.backlash").maximum) == (0.0, 0.5)
    assert (spec("simulation.timestep").minimum, spec("simulation.timestep").maximum) == (1e-5, 0.005)
    assert (spec("protocol.pre_hold").minimum, spec("protocol.pre_hold").maximum) == (0.0, 60.0)
    assert all((spec(f"mass.{k}").minimum, spec(f"mass.{k}").maximum) == (0.01, 50.0) for k in ("gripper", "arm", "core"))


def _beyond(name):
    s = spec(name)
    step = 1 if s.integer else max(abs(s.maximum) * 0.01, 1e-9)
    return s.minimum - (1 if s.integer else max(abs(s.minimum) * 0.01, 1e-9)), s.maximum + step


@pytest.mark.parametrize("name", NAMES)
def test_just_beyond_each_bound_is_refused_naming_key_bound_and_value(name):
    s = spec(name)
    below, above = _beyond(name)
    with pytest.raises(ParameterError) as err:
        Params({name: above})
    msg = str(err.value)
    assert msg.startswith(f"{name}: must be <= "), msg
    assert float(msg.split("<= ")[1].split()[0]) == pytest.approx(s.maximum, rel=1e-5)
    assert float(msg.rsplit("got ", 1)[1]) == pytest.approx(above, rel=1e-5), msg
    with pytest.raises(ParameterError) as err:
        Params({name: below})
    msg = str(err.value)
    assert msg.startswith(f"{name}: must be ") and (">= " in msg or "> 0" in msg), msg
    assert float(msg.rsplit("got ", 1)[1]) == pytest.approx(below, rel=1e-5), msg


@pytest.mark.parametrize("name", NAMES)
def test_each_bound_itself_builds_a_model_or_names_the_rule_it_breaks(name):
    """A value on a bound is accepted, and the model builds (MuJoCo raises nothing) unless a rule between
    parameters refuses it with a ParameterError (the gripper must enclose its rollers, the ranges ordered, ...)."""
    s = spec(name)
    for value in (s.minimum, s.maximum):
        try:
            p = Params({name: value})
            build_model(p, "front")
            build_model(p, "front", rigid=True, scene=False, gravcomp=True)
        except ParameterError as exc:
            assert "\n" not in str(exc)


def test_overlay_bound_errors_name_file_table_key_bound_and_value(tmp_path):
    f = _overlay(tmp_path, "[actuator.core]\nbacklash = 1e20\n")
    with pytest.raises(ParameterError) as err:
        read_overlay(f)
    assert str(err.value).startswith(f"{f}: actuator.core.backlash: must be <= 0.5 rad (")
    assert str(err.value).endswith("got 1e+20")
    f = _overlay(tmp_path, "[controller]\ndelay_frames = 0.5\n")
    with pytest.raises(ParameterError, match=r"controller.delay_frames: must be a whole number of frames .*got 0.5"):
        read_overlay(f)
    assert read_overlay(_overlay(tmp_path, "[controller]\ndelay_frames = 1\n")) == {"controller.delay_frames": 1.0}


def test_rules_between_parameters_name_both_and_the_file(tmp_path):
    with pytest.raises(ParameterError, match=r"control_period \(0.015 s\) must be a whole number of simulation.timestep \(0.0007 s\)"):
        Params({"simulation.timestep": 0.0007})
    f = _overlay(tmp_path, "[scene]\nline_start = 2.0\n")
    with pytest.raises(ParameterError) as err:
        Params().with_overlay(f)
    assert str(err.value).startswith(f"{f}: scene.line_start must be < scene.line_end")
    with pytest.raises(ParameterError, match="gripper's housing lies below its rollers"):
        Params({"geometry.gripper_height": 0.03})


@pytest.mark.parametrize("text, fragment", [
    ("[actuator.core]\nbacklash = 1e20\n", "actuator.core.backlash: must be <= 0.5 rad"),
    ("[controller]\ndelay_frames = 0.5\n", "controller.delay_frames: must be a whole number"),
    ("[sensors]\nangle_bits = 2000\n", "sensors.angle_bits: must be <= 24.0 bits"),
    ("[simulation]\ntimestep = 1e-7\n", "simulation.timestep: must be >= 1e-05 s"),
    ("[protocol]\npre_hold = 1e7\n", "protocol.pre_hold: must be <= 60.0 s"),
    ("[mass]\ncore = 500\n", "mass.core: must be <= 50.0 kg"),
])
def test_cli_refuses_out_of_bound_overlays(plir, tmp_path, text, fragment):
    f = _overlay(tmp_path, text)
    rc, out, err = plir("simulate", CLAMP, "--params", f, "--sensors", "lab")
    _one_line_error(rc, err, str(f), fragment, "got ")


# --------------------------------------------------------------------------- zero backlash: the rigid gear


def test_zero_backlash_compiles_to_the_motor_hinge_alone():
    p = Params({f"{a}.backlash": 0.0 for a in ACTUATORS})
    for gripper in ("front", "rear"):
        m = build_model(p, gripper)
        assert m.nq == m.nv == 5  # line rotation and the four motor hinges
        assert all(mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, f"{a}_backlash") == -1 for a in ACTUATORS)
        assert m.ntendon == 4 and list(m.tendon_num) == [1, 1, 1, 1]
        mujoco.mj_resetDataKeyframe(m, mujoco.MjData(m), 0)  # the home keyframe fits the hinges
    one = build_model(Params({"core.backlash": 0.0}))
    assert one.nq == 8 and mujoco.mj_name2id(one, mujoco.mjtObj.mjOBJ_JOINT, "rear_arm_backlash") >= 0
    # a nonzero gap keeps the two-hinge joint: the same structure as the defaults, only the range differs
    m0, m1 = build_model(), build_model(Params({"core.backlash": 0.04}))
    assert (m0.nq, m0.ntendon) == (m1.nq, m1.ntendon) == (9, 4)
    np.testing.assert_array_equal(m1.joint("core_backlash").range, [-0.02, 0.02])
    assert np.array_equal(np.delete(m0.jnt_range, m0.joint("core_backlash").id, 0), np.delete(m1.jnt_range, m1.joint("core_backlash").id, 0))


def _reversal(p):
    """The core out 0.1 rad and back (tests/test_simulate.py's backlash reversal)."""
    out = HOME.copy()
    out[2] += 0.1
    return simulate(joint_reference([0.0, 1.0, 2.0], [HOME, out, HOME]), p, Options(pre_hold_s=1.0, post_hold_s=1.0))


def _first_move_back(x, k):
    """The first frame after k at which ``x`` has come back 0.5 mrad from its peak around the reversal."""
    peak = x[k - 5 : k + 40].max()
    after = k - 5 + int(np.argmax(x[k - 5 : k + 40]))
    return after + int(np.flatnonzero(x[after:] < peak - 5e-4)[0])


def test_zero_backlash_reversal_has_no_dead_zone():
    """With backlash = 0 the link is the motor: on a reversal it turns back in the same frame as the motor, and
    at every frame it is exactly the motor angle. With the default gap it stands still while the motor crosses."""
    rigid = _reversal(Params({"core.backlash": 0.0}))
    gap = _reversal(Params())
    k = int(np.searchsorted(rigid.time_s, 2.0))
    link, motor = rigid.theta[:, 2], rigid.signals["motor_angle"][:, 2]
    assert np.array_equal(link, motor)
    assert np.array_equal(rigid.signals["backlash"][:, 2], np.zeros(len(link)))
    assert _first_move_back(link, k) == _first_move_back(motor, k)
    assert np.ptp(link[k:]) > 0.09  # and it follows the command back
    g_link, g_motor = gap.theta[:, 2], gap.signals["motor_angle"][:, 2]
    assert _first_move_back(g_link, k) - _first_move_back(g_motor, k) >= 3  # the default's dead zone, 3+ frames


def test_batch_mixing_zero_and_nonzero_backlash_equals_single_rollouts():
    c = joint_reference([0.0, 0.5], [HOME, HOME + np.array([0.0, 0.0, 0.05, 0.0])])
    ps = [Params(), Params({"core.backlash": 0.0}), Params({"rear_arm.backlash": 0.04})]
    opt = Options(pre_hold_s=0.1, post_hold_s=0.2)
    batch = simulate_batch([c] * 3, ps, [opt] * 3, nthread=1)
    for p, rec in zip(ps, batch):
        solo = simulate(c, p, opt)
        assert np.array_equal(rec.theta, solo.theta) and rec.charge_C == solo.charge_C
    sig = rollout_signals([c] * 3, ps, [opt] * 3, nthread=1)
    assert [s["unstable"] for s in sig] == [False] * 3
    assert all(np.array_equal(s["theta_meas"], r.signals["theta_meas"]) for s, r in zip(sig, batch))


def test_cli_zero_backlash_simulates_and_reports(plir, tmp_path):
    f = _overlay(tmp_path, "[actuator.core]\nbacklash = 0\n")
    rc, out, err = plir("model", "info", "--json", "--params", f)
    assert rc == 0, err
    assert '"backlash_rad": 0.0' in out
    rc, out, err = plir("simulate", CLAMP, "--params", f, "--json")
    assert rc == 0 and err == "", err
    assert '"tracking_rmse_rad"' in out


# --------------------------------------------------------------------------- scenario bounds


@pytest.mark.parametrize("text, fragment", [
    ("waypoints = [[0, 0, 0.15], [0, 0, 150]]\n", "waypoints[1][2]: must be <= 3 m"),
    ("waypoints = [[0, 0, 0.15], [0, -4, 0.6]]\n", "waypoints[1][1]: must be >= -3 m"),
    ("waypoints = [[0, 0, 0.15], [0, 0, 0.6]]\ninterval_times = [1e-9]\n", "interval_times[0]: must be >= 0.015 s (one controller frame), got 1e-09"),
    ("waypoints = [[0, 0, 0.15], [0, 0.1, 0.4], [0, 0, 0.6]]\ninterval_times = [1e6, 1.0]\n",
     "interval_times: the trajectory would last 1e+06 s, more than the 120 s trajectory limit (raise it with --max-duration S)"),
    ("waypoints = [[0, 0, 0.15], [0, 0, 0.6]]\n[[obstacle]]\nmin = [0, 0, 0]\nmax = [0, 0, 1e9]\n", "obstacle[0].max[2]: must be <= 5 m"),
    ("waypoints = [[0, 0, 0.15], [0, 0, 0.6]]\n[avoidance]\ninflation = [0.1, 2, 0.1]\n", "avoidance.inflation[1]: must be <= 0.5 m"),
    ("waypoints = [[0, 0, 0.15], [0, 0, 0.6]]\n[avoidance]\nclearance = 1\n", "avoidance.clearance: must be <= 0.5 m"),
    ("waypoints = [" + ", ".join(f"[0, 0, {0.01 * i:.2f}]" for i in range(60)) + "]\n", "waypoints: at most 50"),
])
def test_cli_refuses_out_of_bound_scenarios(plir, tmp_path, text, fragment):
    f = _overlay(tmp_path, text, "bad.toml")
    rc, out, err = plir("solve", f)
    _one_line_error(rc, err, f"{f}: ", fragment)


def test_reachability_error_names_the_scenario_file(plir, tmp_path):
    f = _overlay(tmp_path, "waypoints = [[0, 0, 0.15], [0, 0, 0.6], [0, 0, 2.5]]\n", "far.toml")
    rc, out, err = plir("solve", f)
    _one_line_error(rc, err, f"{f}: waypoints[2] (0.0, 0.0, 2.5)", "not reachable")


# --------------------------------------------------------------------------- work bounded before it starts


def test_long_interval_times_are_refused_before_anything_is_sampled(tmp_path):
    """The measured case: interval_times = [1e6, 1] reached 17 GB; capped at 3 GB, the refusal comes first."""
    f = _overlay(tmp_path, "waypoints = [[0, 0, 0.15], [0, 0.1, 0.4], [0, 0, 0.6]]\ninterval_times = [1e6, 1.0]\n", "long.toml")
    for command in ("solve", "simulate"):
        rc, out, err = _plir_capped(command, f)
        _one_line_error(rc, err, str(f), "would last 1e+06 s", "120 s trajectory limit", "--max-duration")


def test_api_trajectory_limits_say_the_number_and_can_be_raised():
    s = from_waypoints(TRAJ)
    with pytest.raises(WorkLimitError, match=r"would last 200 s, more than the 120 s trajectory limit"):
        command_at(s, [100.0, 100.0])
    with budget.raised(trajectory_s=300.0):
        assert command_at(s, [100.0, 100.0]).duration_s == 200.0
    assert budget.current().trajectory_s == 120.0  # restored
    spline = fit(waypoint_times([100.0, 100.0]), np.array([HOME, HOME + 0.1, HOME]))
    with pytest.raises(WorkLimitError, match=r"the ID model's trajectory \(1.333e\+04 samples at 0.015 s\) would last 200 s"):
        IDModel().evaluate(spline)


def test_time_scaling_beyond_the_limit_is_refused_with_the_duration_it_would_need():
    with budget.raised(trajectory_s=1.0):
        with pytest.raises(ScenarioError, match=r"cannot be met within 1 s \(the next time scaling factor, 10, would make the trajectory 1 s"):
            solve(from_waypoints(TRAJ))


def test_cli_time_scaling_limit_option(plir):
    rc, out, err = plir("solve", CLAMP, "--max-duration", "1")
    _one_line_error(rc, err, "cannot be met within 1 s", "--max-duration")
    rc, out, err = plir("solve", CLAMP, "--max-duration", "0")
    _one_line_error(rc, err, "--max-duration: must be > 0")


def test_rollout_steps_and_frames_are_refused_before_allocating(tmp_path):
    """A 10 us step with minute-long holds: 1.2e7 physics steps, refused (the default limit is 1e6) within 3 GB."""
    f = _overlay(tmp_path, "[simulation]\ntimestep = 1e-5\n\n[protocol]\npre_hold = 60\npost_hold = 60\n")
    rc, out, err = _plir_capped("simulate", CLAMP, "--params", f)
    _one_line_error(rc, err, "would need 1.214e+07 physics steps, more than the limit of 1e+06 per rollout", "--max-steps")
    rc, out, err = _plir_capped("simulate", CLAMP, "--max-frames", "100")
    _one_line_error(rc, err, "would need 296 controller frames, more than the limit of 100", "--max-frames")


def test_api_rollout_limit_counts_the_holds_and_can_be_raised():
    c = joint_reference([0.0, 0.5], [HOME, HOME])
    with budget.raised(hold_s=1e7), pytest.raises(WorkLimitError, match=r"would need 1e\+10 physics steps"):  # Options refuses holds over 60 s
        simulate(c, options=Options(pre_hold_s=1e7, post_hold_s=0.0))
    with budget.raised(steps=500):
        with pytest.raises(WorkLimitError, match=r"\(1.5 s with its holds, at 0.001 s steps and 0.015 s frames\) would need 1500 physics steps"):
            simulate(c, options=Options(pre_hold_s=0.5, post_hold_s=0.5))
    assert simulate(c, options=Options(pre_hold_s=0.5, post_hold_s=0.5)).time_s[-1] == pytest.approx(1.5)


def test_cli_holds_are_bounded(plir):
    rc, out, err = plir("simulate", CLAMP, "--pre-hold", "1e7")
    _one_line_error(rc, err, "--pre-hold: must be <= 60 s")


# --------------------------------------------------------------------------- instability


def test_solver_refuses_an_absurd_charge():
    """interval_times below the scenario's bound (built past the parser): a J of order 1e32 C is refused, not reported.
    Its digits are rounding in a 1 ns interval's accelerations and move with the installed numerical libraries (2.8e32
    in earlier installs; 2.57e32 with numpy 2.4.6 and scipy 1.17.1 under MuJoCo 4.0.1 and 4.2.0 alike)."""
    s = dataclasses.replace(from_waypoints(TRAJ, interval_times=[1.0, 1.0]), interval_times=(1e-9, 1.0), source="short.toml")
    with pytest.raises(ScenarioError, match=r"^short.toml: the ID model's charge J = [1-9]\.\d+e\+3[0-4] C over the 1 s trajectory is not physical"):
        solve(s)


def _spike(joint: int, frame: int, amps: float = 1e13, frames: int = 200):
    e = np.full((frames, 4), np.nan)
    e[frame, joint] = amps
    return e


def test_huge_control_is_clipped_at_the_ctrlrange_and_warns_nothing(capfd):
    """A 1e13 A command (it was MuJoCo's BADCTRL and an instability): since issue 31 every dcmotor's ctrlrange is
    +-2 k_phi V_max / R, so it is clipped there. The rollout completes exactly as with a spike just over 2 V_max / R
    (the same clipped ctrl), a small spike moves the core differently, and MuJoCo prints nothing."""
    c = joint_reference([0.0, 0.5], [HOME, HOME])
    p = Params()
    clip_A = 2 * p["core.supply_voltage"] / p["core.resistance"]  # the ctrlrange in amps: ctrl is k_phi I_cmd
    before = mujoco.get_mju_user_warning()  # None, or dm_control's once it is imported
    run = lambda amps: simulate(c, p, Options(pre_hold_s=0.2, post_hold_s=0.2, command_override=None if amps is None else _spike(2, 40, amps)))  # noqa: E731
    huge, over, small, none = run(1e13), run(1.01 * clip_A), run(0.1 * clip_A), run(None)
    assert np.array_equal(huge.theta, over.theta) and np.array_equal(huge.current, over.current)
    assert not np.array_equal(small.theta[:, 2], huge.theta[:, 2])
    kick = np.abs(huge.theta - none.theta).max(axis=0)  # one 15 ms frame at the clip: the core knocked, not diverged
    assert 1e-3 < kick[2] < 0.05 and (kick[[0, 1, 3]] < 1e-4).all()
    captured = capfd.readouterr()
    assert "WARNING" not in captured.out + captured.err
    assert mujoco.get_mju_user_warning() is before  # the handler is restored


#: the stiffest motor the bounds allow (k_phi 0.04 N m/A, R 0.5 ohm) on the lightest rotor (2e-6 kg m^2) at the 5 ms step
#: (the timestep's bound): the back-EMF's damping is beyond the explicit step (tests/test_ensemble.py); the 1 ms step
#: and the default motors are stable at 5 ms (issue 31)
def _stiff(joint: str, **more) -> dict:
    return {"simulation.timestep": 0.005, f"{joint}.motor_constant": 0.04, f"{joint}.resistance": 0.5, f"{joint}.armature": 2e-6, **more}


def test_divergence_names_the_joint_that_diverged_at_the_first_bad_frame():
    """The stiff motor with the stiffest LuGre bristles (1e4) on the front arm at 5 ms steps: the first frame whose
    state is absurd is reported, with the joint whose link left its commanded range (not a stale frame's 0 rad/s).
    The window (0.045-0.060 s) is what the twin gives (a regression anchor); the joint is the one made unstable."""
    command = solve(from_waypoints([(0, 0, 0.15), (0, 0.0, 0.3)], interval_times=[1.0])).command
    p = Params(_stiff("front_arm", **{"front_arm.lugre_stiffness": 1e4}))
    with pytest.raises(SimulationError) as err:
        simulate(command, p)
    msg = str(err.value)
    assert "went unstable between t = 0.045 s and 0.060 s: joint 'front_arm' (at " in msg
    assert "outside the range" in msg and " 0 rad/s" not in msg


def test_batch_counts_unstable_samples_and_leaves_the_others_as_they_are():
    """Three twins at the 5 ms step, the middle one with the stiff rear-arm motor: it alone is flagged, the others'
    signals are those of a solo rollout, and simulate_batch raises naming it and its joint."""
    c = joint_reference([0.0, 0.5], [HOME, HOME + np.array([0.0, 0.0, 0.03, 0.0])])
    plain = Options(pre_hold_s=0.2, post_hold_s=0.2)
    ok, bad = Params({"simulation.timestep": 0.005}), Params(_stiff("rear_arm"))
    sig = rollout_signals([c] * 3, [ok, bad, ok], [plain] * 3, nthread=1)
    assert [s["unstable"] for s in sig] == [False, True, False]
    solo = rollout_signals([c], [ok], [plain])[0]
    assert np.array_equal(sig[0]["theta_meas"], solo["theta_meas"]) and np.array_equal(sig[2]["current_meas"], solo["current_meas"])
    with pytest.raises(SimulationError, match=r"^simulation 1 went unstable between t = \d\.\d{3} s and \d\.\d{3} s: joint 'rear_arm'"):
        simulate_batch([c] * 3, [ok, bad, ok], [plain] * 3, nthread=1)


def test_commands_far_outside_a_joint_range_are_refused():
    far = HOME.copy()
    far[1] += 1e15
    expected = r"^joint reference: joint 'rear_arm' is commanded to 5e\+12 rad at t = 0.005 s .* more than 3 rad outside its range \[-2.2, 2.2\] rad"
    with pytest.raises(ScenarioError, match=expected):
        simulate(joint_reference([0.0, 1.0], [HOME, far]))


def test_cli_instability_exits_2_with_one_line(plir, tmp_path):
    f = _overlay(tmp_path, "[simulation]\ntimestep = 0.005\n[actuator.front_arm]\nmotor_constant = 0.04\nresistance = 0.5\narmature = 2e-6\n")
    rc, out, err = plir("simulate", CLAMP, "--params", f)
    _one_line_error(rc, err, "went unstable between t = ", "joint 'front_arm'", "no charge is reported")
    assert out == ""
