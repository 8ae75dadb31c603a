"""Closed-loop behaviour the dissertation reports (Chapter 6), batch rollouts and determinism."""

from pathlib import Path

import numpy as np
import pytest

from plir_twin.exceptions import SimulationError
from plir_twin.model.kinematics import Kinematics
from plir_twin.params import Params
from plir_twin.scenario import from_waypoints, load
from plir_twin.sim.closed_loop import Options, simulate, simulate_batch
from plir_twin.sim.evaluator import IDModelEvaluator
from plir_twin.sim.solver import command_at, solve
from plir_twin.trajectory.command import joint_reference

SCENARIOS = Path(__file__).resolve().parent.parent / "experiments" / "scenarios"

JOINTS = ("gripper", "rear_arm", "core", "front_arm")
HOME = Kinematics().home


@pytest.fixture(scope="module")
def clamp_command():
    return solve(from_waypoints([(0, 0, 0.15), (0, 0.08, 0.23), (0, 0.08, 0.55), (0, 0, 0.6)], interval_times=[0.7, 0.6, 0.5]))


def test_static_friction_delays_the_start_of_motion():
    """A slow ramp on the core: no motion until the current reaches the break-away level, then the joint lags.
    The motor breaks away first (motor-side static friction); the link, held by its bearing, follows once the
    motor has taken up the gap (centred at the start, so half of it)."""
    p = Params()
    target = HOME.copy()
    target[2] += 0.02
    r = simulate(joint_reference([0.0, 1.0], [HOME, target]), p, Options(pre_hold_s=0.3, post_hold_s=0.3))
    t = r.time_s
    moved = r.theta[:, 2] - r.theta[0, 2]
    motor = r.signals["motor_angle"][:, 2] - r.signals["motor_angle"][0, 2]
    cmd = r.signals["theta_cmd"][:, 2] - r.theta[0, 2]
    current = np.abs(r.signals["current_signed"][:, 2])
    start = int(np.flatnonzero(np.abs(motor) > 2e-4)[0])
    breakaway_A = p["core.static_friction"] / p["core.motor_constant"]  # motor-side static friction / k_phi
    assert t[start] > 0.3 + 0.1  # the command started at 0.3 s and the motor waited
    assert cmd[start] > 3e-3  # the command ran ahead by more than 3 mrad meanwhile
    assert current[: start - 1].max() < 1.25 * breakaway_A
    assert current[start - 3 : start + 1].max() == pytest.approx(breakaway_A, rel=0.3)
    link = int(np.flatnonzero(np.abs(moved) > 1e-3)[0])
    assert t[link] > t[start] + 0.1  # the link waits while the motor takes up the gap
    assert motor[link] > 0.45 * p["core.backlash"]
    assert cmd[link] > 6e-3  # and lags the command by then


def test_speed_saturates_at_the_supply_voltage_limit():
    """The rear arm commanded at 2.7 rad/s cannot exceed about V_max / (k_phi r) (Figure 6.2)."""
    p = Params()
    target = HOME.copy()
    target[1] -= 0.8
    r = simulate(joint_reference([0.0, 0.3, 1.5], [HOME, target, target]), p, Options(pre_hold_s=0.3, post_hold_s=0.0))
    no_load = p["rear_arm.supply_voltage"] / (p["rear_arm.motor_constant"] * p["rear_arm.gear"])
    speed = np.abs(r.theta_dot[:, 1])
    assert 0.75 * no_load < speed.max() <= 1.02 * no_load
    k = int(np.argmax(speed))
    # at the peak the joint runs at the voltage limit for the current it draws (eq. 2.21)
    assert speed[k] == pytest.approx(r.speed_limit[k, 1], rel=0.1)


def test_backlash_reversal_link_stands_still_while_the_motor_crosses_the_gap():
    """The core (no gravity load, so a reversal opens its gap) out 0.1 rad and back: from the moment the gear
    leaves one flank to its arrival at the other, the motor turns through most of the gap and the link,
    held by its bearing, does not move (the Simulink model's Jukic-Peric backlash, Section 2.2.2)."""
    p = Params()
    out = HOME.copy()
    out[2] += 0.1
    r = simulate(joint_reference([0.0, 1.0, 2.0], [HOME, out, HOME]), p, Options(pre_hold_s=1.0, post_hold_s=1.0))
    gap, t = p["core.backlash"], r.time_s
    qb, qm, link = r.signals["backlash"][:, 2], r.signals["motor_angle"][:, 2], r.theta[:, 2]
    k = int(np.searchsorted(t, 2.0))  # the command reverses at 1 s + 1 s
    side = np.sign(qb[k])
    assert abs(qb[k]) > 0.45 * gap  # on the way out the gear was on one flank
    leave = k + int(np.flatnonzero(side * qb[k:] < 0.45 * gap)[0])
    arrive = leave + int(np.flatnonzero(-side * qb[leave:] > 0.45 * gap)[0])
    assert t[arrive] - t[leave] < 0.3  # it crosses within a few frames of the reversal
    assert abs(qm[arrive] - qm[leave]) > 0.85 * gap  # the motor crosses the gap
    assert np.ptp(link[leave : arrive + 1]) < 0.02 * gap  # while the link stands still
    assert np.ptp(link[arrive:]) > 0.05  # and then follows the command back


def test_holding_against_static_friction_winds_the_integrator_up_unless_switched_off():
    command = solve(from_waypoints([(0, 0, 0.15), (0, 0.0, 0.3)], interval_times=[1.0]))
    late = lambda rec: rec.time_s > 4.0  # noqa: E731
    wound = simulate(command, options=Options(post_hold_s=6.0))
    fixed = simulate(command, options=Options(post_hold_s=6.0, integrator_off_at_setpoint=True))
    i_wound = wound.signals["current_signed"][late(wound)]
    i_fixed = fixed.signals["current_signed"][late(fixed)]
    assert i_wound.std(axis=0).max() > 0.05  # the limit cycle of Section 6.1.1: current keeps changing
    assert i_fixed.std(axis=0).max() < 1e-3  # integrator off at the set-point: it stays put
    assert np.ptp(fixed.theta[late(fixed)], axis=0).max() < 1e-4


def test_line_rotation_swings_and_settles_at_its_equilibrium():
    k = Kinematics()
    command = solve(from_waypoints([(0, 0, 0.15), (0, 0.1, 0.4)], interval_times=[0.8]))
    r = simulate(command, options=Options(post_hold_s=5.0))
    equilibrium = np.array([k.line_rotation(q) for q in r.theta])
    assert np.abs(r.theta0 - equilibrium).max() > 0.02  # it swings while the gripper moves sideways
    assert equilibrium[-1] > 0.1  # and the final pose is rotated about the line (y = 0.1)
    assert abs(r.theta0[-1] - equilibrium[-1]) < 0.01  # it settles at eq. 2.1's equilibrium


def test_same_seed_is_bit_identical_and_another_seed_changes_only_the_noise(clamp_command):
    lab = lambda seed: Options(seed=seed, ideal_sensors=False, faults=0.01)  # noqa: E731
    a, b, c = simulate(clamp_command, options=lab(4)), simulate(clamp_command, options=lab(4)), simulate(clamp_command, options=lab(5))
    for name in ("theta", "current", "theta0", "battery_current"):
        assert np.array_equal(getattr(a, name), getattr(b, name))
    assert np.array_equal(a.signals["theta_meas"], b.signals["theta_meas"]) and a.charge_C == b.charge_C
    assert not np.array_equal(a.signals["theta_meas"], c.signals["theta_meas"])
    # same physics: the true motion differs only through the noise fed back (a few mrad)
    assert np.sqrt(np.mean((a.theta - c.theta) ** 2)) < 0.01


def test_batch_is_bit_identical_to_sequential_rollouts(clamp_command):
    other = solve(from_waypoints([(0, 0, 0.15), (0, 0.1, 0.4), (0, 0, 0.6)], interval_times=[1.2, 0.7]))
    perturbed = Params({"rear_arm.static_friction": 0.05, "core.backlash": 0.04, "gripper.coulomb_friction": 0.02})
    cmds = [clamp_command, other, clamp_command]
    params = [Params(), Params(), perturbed]
    opts = [Options(seed=1, ideal_sensors=False, faults=0.02), Options(seed=2), Options(seed=3, ideal_sensors=False)]
    batch = simulate_batch(cmds, params, opts, nthread=2)
    for c, p, o, rb in zip(cmds, params, opts, batch):
        rs = simulate(c, p, o)
        for name in ("time_s", "theta", "theta_dot", "current", "battery_current", "theta0", "tau_static", "parts"):
            assert np.array_equal(getattr(rs, name), getattr(rb, name)), name
        for name in ("qpos", "current_cmd", "theta_meas", "current_meas"):
            assert np.array_equal(rs.signals[name], rb.signals[name]), name
        assert rs.charge_C == rb.charge_C
    assert batch[2].charge_C != simulate(clamp_command, Params(), opts[2]).charge_C  # the per-simulation parameters acted


def test_closed_loop_record_is_the_same_record(clamp_command, tmp_path):
    r = simulate(clamp_command)
    assert r.model == "full" and r.joints == clamp_command.joints
    assert r.duration_s == pytest.approx(clamp_command.duration_s)
    assert r.trajectory_window_s == pytest.approx((1.0, 1.0 + clamp_command.duration_s))
    assert r.time_s[-1] == pytest.approx(1.0 + clamp_command.duration_s + 2.0, abs=0.015)
    assert set(r.limit_ratio) == {"torque", "speed", "current"}
    s = r.summary()
    assert set(s["tracking_rmse_rad"]) == set(JOINTS) and s["charge_C"] == r.charge_C
    # friction and the controller cost charge the ID model does not see (the dissertation: about 3x)
    assert r.charge_C > 1.3 * clamp_command.charge_C
    back = type(r).load(r.save(tmp_path / "cl.npz"))
    assert np.array_equal(back.signals["qpos"], r.signals["qpos"]) and back.summary() == s


def test_unstable_simulation_stops_with_time_and_joint():
    # the stiffest motor the bounds allow on the lightest rotor at the 5 ms step (the timestep's bound): the back-EMF's
    # damping is beyond the explicit step and the integration blows up (the default motors are stable at 5 ms since
    # issue 31; the 15 ms step this test once took is outside simulation.timestep's bounds, tests/test_bounds.py)
    p = Params({"simulation.timestep": 0.005, "front_arm.motor_constant": 0.04, "front_arm.resistance": 0.5, "front_arm.armature": 2e-6})
    command = solve(from_waypoints([(0, 0, 0.15), (0, 0.0, 0.3)], interval_times=[1.0]))
    with pytest.raises(SimulationError) as err:
        simulate(command, p)
    msg = str(err.value)
    assert "went unstable between t = " in msg and "joint 'front_arm'" in msg
    assert "no charge is reported" in msg


def test_one_millisecond_step_has_converged(clamp_command):
    """The 1 ms physics step against a 0.25 ms one: the same charge, the same motion up to the end of the
    trajectory, and at the final hold the same limit cycle (the integrator against static friction, Section
    6.1.1: its mean and amplitude agree; its phase drifts, so the two are not compared sample by sample there).

    Since issue 31 the bristle damping depends on the step (sigma1 = min(2 sqrt(sigma0 J), 0.3 J/dt) with the
    defaults): 0.3 J/dt at 1 ms, 0.6 J/dt at 0.5 ms, the uncapped J/1 ms at 0.25 ms and below, so 1 ms against 0.25 ms
    is the step's error plus the cap's. Measured on this command (not an independent expectation): largest link
    difference while moving 1.50 mrad (1 ms vs 0.5 ms 0.87, 0.5 vs 0.25 ms 0.63, and 0.25 vs 0.125 ms, the same sigma1,
    0.16 mrad: the uncapped model has converged by 0.25 ms), charge 0.7%. The motion bound is 2 mrad (0.11 deg; it
    was 1.5 mrad when sigma1 was J/dt at every step)."""
    coarse = simulate(clamp_command, Params())
    fine = simulate(clamp_command, Params({"simulation.timestep": 0.00025}))
    assert coarse.charge_C == pytest.approx(fine.charge_C, rel=0.01)
    moving = coarse.time_s < coarse.trajectory_window_s[1]
    assert np.abs(coarse.theta - fine.theta)[moving].max() < 2e-3
    hold = ~moving
    assert np.abs(coarse.theta[hold].mean(axis=0) - fine.theta[hold].mean(axis=0)).max() < 5e-4
    ptp_c, ptp_f = np.ptp(coarse.theta[hold], axis=0), np.ptp(fine.theta[hold], axis=0)
    hunting = ptp_f > 1e-3  # the core and the front arm
    assert hunting.sum() >= 1
    np.testing.assert_allclose(ptp_c[hunting], ptp_f[hunting], rtol=0.25)


def test_without_friction_and_backlash_the_closed_loop_costs_what_inverse_dynamics_predicts():
    """Zero friction and (almost) zero backlash: the closed loop's charge equals the ID model's with the motors'
    reflected inertia (which the twin keeps: the Table A.3 loop needs it to be stable) within 2%."""
    from plir_twin.sim.dynamics import IDModel
    p = Params({f"{j}.{k}": 0.0 for j in JOINTS for k in ("static_friction", "coulomb_friction", "viscous_friction", "backlash_damping", "link_friction")}
               | {f"{j}.backlash": 1e-4 for j in JOINTS})
    command = solve(from_waypoints([(0, 0, 0.15), (0, 0.1, 0.4), (0, 0, 0.6)], interval_times=[1.3, 0.6]), p)
    id_with_motors = IDModel(p, include_armature=True).evaluate(command.command.trajectory)["charge_C"]
    closed = simulate(command, p)
    assert closed.charge_C == pytest.approx(id_with_motors, rel=0.02)
    assert id_with_motors > command.charge_C  # the motors' inertia is what separates it from the rigid-body ID model
    # with the default friction the same trajectory costs far more (the dissertation: about three times)
    assert simulate(command).charge_C > 1.5 * command.charge_C


# --------------------------------------------------------------------------- the gear mesh torque (Section 2.3.4.1)

_POSE = HOME + np.array([0.0, -0.3, 0.0, -0.4])  # arms off their home angles: every gravity-loaded joint holds a torque
_SLOW = _POSE + np.array([0.1, 0.2, 0.1, 0.2])  # 3 s away: 0.03-0.07 rad/s


def _rigid_load_torque(rec, params):
    """The rigid-body load torque on each joint along a record: mj_inverse of the rigid model on the simulated
    line rotation and link angles, their velocities and (15 ms central-difference) accelerations."""
    import mujoco

    from plir_twin.model.mjcf import build_model

    m = build_model(params, rec.gripper, rigid=True, scene=False)
    d = mujoco.MjData(m)
    q = np.column_stack([rec.theta0, rec.theta])
    v = np.column_stack([rec.signals["line_rotation_velocity"], rec.theta_dot])
    a = np.gradient(v, params["simulation.control_period"], axis=0)
    out = np.empty((len(q), 4))
    for k in range(len(q)):
        d.qpos[:], d.qvel[:], d.qacc[:] = q[k], v[k], a[k]
        mujoco.mj_inverse(m, d)
        out[k] = d.qfrc_inverse[1:]
    return out


@pytest.mark.parametrize("pose", [_POSE, HOME + np.array([-0.3, 0.3, 0.0, 0.6])], ids=["lower flanks", "both flanks"])
def test_mesh_torque_is_the_gravity_torque_in_a_static_hold(pose):
    """Held still, the gear meshes carry the gravity torque (the record's tau_static) and nothing else, on
    either flank (the second pose loads the gripper and the front arm the other way); the record's torque is
    the frame mean of the mesh torque, the same there, and k_phi r i (tau_motor) is kept beside it.

    The record's mesh torque is sampled at the frame instants, and each 15 ms control update excites a ripple of the
    motor side against the flank at about the frame rate (issue 31's capped bristle damping, 0.3 J/dt, damps it less
    than J/dt did): measured by stepping one held frame of the lower-flank pose 1 ms at a time, about +-2 mN m (0.03% of
    the 6.9 N m load) about a frame mean within 0.03 mN m of the record's torque, and the frame instants catch it at
    the same phase (+1.8 mN m). Hence 2.5 mN m here (it was 1 mN m before the cap); the rtol 1% gravity check stands."""
    r = simulate(joint_reference([0.0, 1.0], [pose, pose]), Params(), Options(pre_hold_s=0.5, post_hold_s=1.0))
    late = r.time_s > r.time_s[-1] - 0.5
    mesh, gravity = r.signals["tau_mesh"][late], r.tau_static[late]
    np.testing.assert_allclose(r.tau[late], mesh, atol=2.5e-3)
    loaded = np.abs(gravity).min(axis=0) > 1.0  # the gripper and both arms (the core's axis is vertical)
    assert loaded.sum() == 3
    assert np.all(np.sign(r.signals["backlash"][-1, loaded]) == -np.sign(gravity[-1, loaded]))  # the flank gravity presses
    np.testing.assert_allclose(mesh[:, loaded], gravity[:, loaded], rtol=0.01)
    assert np.abs(mesh[:, ~loaded]).max() < 0.05
    assert r.signals["tau_motor"].shape == r.tau.shape


def test_mesh_torque_is_the_rigid_body_load_on_a_slow_frictionless_motion():
    """No friction (motor or bearing) and an almost rigid gear: the mesh torque is the rigid-body load torque
    (mj_inverse of the rigid model along the simulated motion) within 0.05 N m, 0.5% of the largest torque,
    away from the ramp's corners (the 15 ms differences miss the acceleration steps there); k_phi r i is
    larger by the rotor's inertia torque."""
    p = Params({f"{j}.{k}": 0.0 for j in JOINTS for k in ("static_friction", "coulomb_friction", "viscous_friction", "link_friction")}
               | {f"{j}.backlash": 1e-4 for j in JOINTS})
    r = simulate(joint_reference([0.0, 3.0], [_POSE, _SLOW]), p, Options(pre_hold_s=0.5, post_hold_s=0.5))
    ta, tb = r.trajectory_window_s
    mid = (r.time_s > ta + 0.5) & (r.time_s < tb - 0.5)
    load = _rigid_load_torque(r, p)
    assert np.abs(load[mid]).max() > 8.0
    np.testing.assert_allclose(r.signals["tau_mesh"][mid], load[mid], atol=0.05)


def test_mesh_torque_is_the_motor_torque_less_the_motor_friction_through_the_gear():
    """A slow constant-speed motion with the default friction: the motor's electromagnetic torque k_phi r i
    exceeds the mesh torque by the motor-side friction reflected through the gear, r (tau_C + B r omega)
    (Table A.1: 0.0171 N m Coulomb, 5.71e-5 N m s/rad at the motor, 488:1: about 8.8-9.3 N m at these
    speeds; Table A.2 for the core: about 1.05 N m), the torque the gearbox never sees."""
    p = Params()
    r = simulate(joint_reference([0.0, 3.0], [_POSE, _SLOW]), p, Options(pre_hold_s=0.5, post_hold_s=0.5))
    ta, tb = r.trajectory_window_s
    mid = (r.time_s > ta + 1.0) & (r.time_s < tb - 0.5)
    w = r.theta_dot[mid]
    assert np.all(np.abs(w) > 0.03)  # sliding, at steady speed
    gear = np.array([p[f"{j}.gear"] for j in JOINTS])
    friction = gear * (np.array([p[f"{j}.coulomb_friction"] for j in JOINTS])
                       + np.array([p[f"{j}.viscous_friction"] for j in JOINTS]) * gear * np.abs(w))
    gap = (r.signals["tau_motor"] - r.signals["tau_mesh"])[mid] * np.sign(w)
    np.testing.assert_allclose(gap[:, [0, 1, 3]], friction[:, [0, 1, 3]], rtol=0.01)
    np.testing.assert_allclose(gap[:, 2], friction[:, 2], rtol=0.02)  # the core: its gap damper's share of the mesh torque too
    assert friction[:, 1].mean() == pytest.approx(9.26, abs=0.05)
    assert np.all(np.abs(r.signals["tau_mesh"][mid]) < np.abs(r.signals["tau_motor"][mid]))


def test_a_batch_whose_simulations_differ_in_backlash_equals_their_single_rollouts():
    """Each simulation of a batch starts with its own gaps closed (a fit's candidates differ in backlash)."""
    command = solve(from_waypoints([(0, 0, 0.15), (0, 0.1, 0.4), (0, 0, 0.6)], interval_times=[1.3, 0.6])).command
    wide = Params({"front_arm.backlash": 0.05, "gripper.backlash": 0.02})
    batch = simulate_batch([command, command], [Params(), wide], nthread=1)
    for params, rec in zip((Params(), wide), batch):
        single = simulate(command, params)
        np.testing.assert_array_equal(rec.theta, single.theta)
        np.testing.assert_array_equal(rec.current, single.current)
    # at rest on the first angles each gravity-loaded gap is closed: its hinge sits on a flank, +-half its own
    # gap (the core's vertical axis carries no gravity torque: its gap starts centred)
    loaded = [0, 1, 3]
    for params, rec in zip((Params(), wide), batch):
        half = np.array([params[f"{j}.backlash"] for j in rec.joints]) / 2
        np.testing.assert_allclose(np.abs(rec.signals["backlash"][0, loaded]), half[loaded], rtol=1e-12)


def test_checked_torque_is_continuous_across_interval_times_where_frame_samples_alias_flank_impacts():
    """Trajectory 1 at r0 = 1.0 s and r1 = 1.0 .. 1.4 s: the mesh torque sampled at the frame instants caught a
    few-millisecond flank impact at r1 = 1.2 and 1.4 s (torque ratio 4.26 and 4.19 against 0.57 either side, before
    the frame mean); the checked torque, the frame mean, is the rigid-body load: about the same ratio at all three (within 0.15), within
    0.05 of the ID model's on the commanded path on the gripper (0.54 of its limit, its static torque) and the arms,
    and no torque penalty (the core's checked torque also carries its output bearing's 3 N m friction, which the ID
    model has not)."""
    sc = load(SCENARIOS / "ito_trajectory_1.toml")
    cmds = [command_at(sc, (1.0, r1)) for r1 in (1.0, 1.2, 1.4)]
    full = simulate_batch(cmds, nthread=1)
    ids = IDModelEvaluator().evaluate_batch(cmds)
    limit = np.array([Params()[f"{j}.torque_limit"] for j in JOINTS])
    ratios = np.array([np.abs(f.tau).max(0) / limit for f in full])
    assert np.ptp(ratios, axis=0).max() < 0.15  # continuous: the three neighbours agree (the core, whose reversals cross its gap, varies most)
    for f, i, ratio in zip(full, ids, ratios):
        np.testing.assert_allclose(ratio[[0, 1, 3]], (np.abs(i.tau).max(0) / limit)[[0, 1, 3]], atol=0.05)
        assert f.penalties_C["torque"] == 0.0
    assert max(np.abs(f.signals["tau_mesh"]).max() for f in full) > 1.1 * max(np.abs(f.tau).max() for f in full)  # the samples still catch impacts


def test_limits_checked_on_the_command_take_the_id_models_penalties_and_keep_the_closed_loops_charge(clamp_command):
    """Options(limits="command"): the dissertation's flow for its Simulink ITO (Sections 5.1.2.3-5.1.2.5): the limit
    ratios and J^P penalties are the ID model's check of the command, the charge is the closed loop's; the simulated
    check is still reported. Both references come from independent paths (the default rollout, the ID model)."""
    p = Params()
    c = clamp_command.command
    own = simulate(c, p, Options())
    cmd = simulate(c, p, Options(limits="command"))
    ref = IDModelEvaluator(p).evaluate(c)
    assert cmd.charge_C == own.charge_C and np.array_equal(cmd.current, own.current)
    assert cmd.limit_ratio == pytest.approx(ref.limit_ratio, rel=1e-12)
    assert cmd.scaling_factors == pytest.approx(ref.scaling_factors, rel=1e-12)
    # at the dissertation's clamp times the closed loop saturates a joint (Section 6.1.1: a joint "reaching its velocity
    # limit"), which its own check penalises; the command itself is within the ID model's limits
    assert own.limit_ratio["speed"] > 1.0 and own.charge_penalised_C > own.charge_C
    assert max(ref.limit_ratio.values()) < 1.0 and cmd.charge_penalised_C == cmd.charge_C
    assert cmd.closed_loop.simulated_limit_ratio == own.limit_ratio and cmd.closed_loop.limits == "command"
    assert own.closed_loop.limits == "simulated"


def test_limits_on_the_command_need_a_spline_command_and_a_known_check():
    ref = joint_reference([0.0, 1.0], [HOME, HOME + 0.01])
    with pytest.raises(SimulationError, match="joint path"):
        simulate(ref, Params(), Options(limits="command", pre_hold_s=0.1, post_hold_s=0.1))
    with pytest.raises(SimulationError, match="simulated or command"):
        simulate(ref, Params(), Options(limits="id", pre_hold_s=0.1, post_hold_s=0.1))
