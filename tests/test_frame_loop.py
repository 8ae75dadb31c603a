"""The closed loop's speed paths give the numbers of the general ones (plir_twin/sim/closed_loop.py, controller.py,
control.py, watch.py, torques.py, settle.py): the PID called directly, the single rollout's loop on plain floats against
the batch loop's arrays, the state checks in blocks, the record's forward passes on one thread, numpy's gradient,
median and norm by their own operations."""

import mujoco
import numpy as np
import pytest

import plir_twin.sim.backends as backends
import plir_twin.sim.settle as settle
import plir_twin.sim.torques as torques
from plir_twin.exceptions import SimulationError
from plir_twin.model.twin import Twin
from plir_twin.params import Params
from plir_twin.scenario import from_waypoints
from plir_twin.sim.closed_loop import Options, simulate, simulate_batch
from plir_twin.sim.control import PID, ScalarADC, ScalarPID, frame_maker, prefilter, quantise
from plir_twin.sim.controller import FrameController, SingleController
from plir_twin.sim.solver import solve

JOINTS = ("gripper", "rear_arm", "core", "front_arm")


def _controller(params=None, **options):
    p = params or Params()
    return FrameController([p], JOINTS, [Options(**options)], np.array([50]), 50)


def test_a_plain_controller_s_command_is_its_pid_s_output_bit_for_bit():
    errors = np.random.default_rng(4).normal(0.0, 0.05, (49, 1, 4))  # rad
    a, b = _controller(), _controller()
    assert a.plain
    via_command = np.array([a.command(k, e, np.zeros(1, bool)) for k, e in enumerate(errors)])
    direct = np.array([b.pid(e) for e in errors])
    assert via_command.tobytes() == direct.tobytes()
    assert np.abs(direct).max() > 0.1  # A: the errors drove the PID (Tables A.3/A.4's gains), not a constant


@pytest.mark.parametrize("options, params", [
    ({"faults": 0.5}, None),  # dropped packets replace commands
    ({"integrator_off_at_setpoint": True}, None),  # Section 6.1.1's switch
    ({"command_override": np.full((50, 4), np.nan)}, None),  # a replayed log's commands
    ({}, {"controller.delay_frames": 1}),  # each command one frame late (the default is 0)
])
def test_a_controller_that_does_more_than_its_pid_is_not_plain(options, params):
    assert not _controller(Params(params) if params else None, **options).plain


def _stiff_front_arm() -> Params:
    """tests/test_bounds.py's divergence: the stiffest motor on the lightest rotor with stiff bristles at 5 ms steps."""
    return Params({"simulation.timestep": 0.005, "front_arm.motor_constant": 0.04, "front_arm.resistance": 0.5,
                   "front_arm.armature": 2e-6, "front_arm.lugre_stiffness": 1e4})


def test_the_first_bad_frame_does_not_depend_on_the_state_check_block(monkeypatch):
    command = solve(from_waypoints([(0, 0, 0.15), (0, 0.0, 0.3)], interval_times=[1.0])).command
    assert (backends.STATE_CHECK_FRAMES, backends.SINGLE_STATE_CHECK_FRAMES) == (100, 1000)
    messages = []
    for block in (1, 100, 1000):  # the batch loop's block and the single rollout's
        monkeypatch.setattr(backends, "STATE_CHECK_FRAMES", block)
        monkeypatch.setattr(backends, "SINGLE_STATE_CHECK_FRAMES", block)
        for run in (lambda: simulate(command, _stiff_front_arm()), lambda: simulate_batch([command] * 2, _stiff_front_arm())):
            with pytest.raises(SimulationError) as err:
                run()
            messages.append(str(err.value))
    assert len(set(messages)) == 1, messages
    assert "simulation 0 went unstable between t = 0.045 s and 0.060 s: joint 'front_arm'" in messages[0]


def test_the_record_s_forward_passes_give_the_same_torques_on_one_and_two_threads(monkeypatch):
    scenario = from_waypoints([(0.0, 0.0, 0.15), (0.0, 0.08, 0.23), (0.0, 0.08, 0.55), (0.0, 0.0, 0.6)], interval_times=[0.7, 0.6, 0.5])
    records = []
    for threshold in (10**9, 1):  # one thread; two (where the machine has them) from the first state
        monkeypatch.setattr(torques, "POST_THREAD_MIN_STATES", threshold)
        twin = Twin(Params(), "front")  # its own batches: they are kept per record length, made with the thread count
        records.append(simulate(solve(scenario, twin).command, twin, Options()))
    one, two = records
    assert len(one.time_s) == 321  # 1 s + 1.8 s + 2 s at 15 ms frames, fewer than POST_THREAD_MIN_STATES
    for name in ("tau_static", "tau_dynamic", "parts"):
        assert getattr(one, name).tobytes() == getattr(two, name).tobytes(), name
    assert np.asarray(one.signals["tau_mesh"]).tobytes() == np.asarray(two.signals["tau_mesh"]).tobytes()
    assert one.limit_ratio == two.limit_ratio and one.limit_ratio["torque"] > 0.3


def test_the_unconstrained_gravcomp_copy_gives_the_record_s_fields_bit_for_bit():
    """torques._unconstrained (mjDSBL_CONSTRAINT on a copy) against the Twin's gravity-compensated model itself at a
    rollout's states: the mass matrix, bias and gravity-compensation forces and positions frame_mean_torques reads."""
    import mujoco
    from mujoco import batch as mjbatch

    twin = Twin(Params(), "front")
    rec = simulate(solve(from_waypoints(CLAMP, interval_times=[0.7, 0.6, 0.5]), twin).command, twin, Options())
    qpos = np.column_stack([rec.theta0, rec.theta])
    qvel = torques.frame_gradient(qpos, 0.015)
    fields = ("M", "qfrc_bias", "qfrc_gravcomp", "xanchor", "site_xpos")
    out = []
    for model in (twin.gravcomp, torques._unconstrained(twin)):
        b = mjbatch.Batch(model, nsim=len(qpos), nthread=1)
        bound = {f: b.bind(f) for f in ("qpos", "qvel", *fields)}  # kept while the batch runs (a bound array is its view)
        bound["qpos"][:], bound["qvel"][:] = qpos, qvel
        b.forward(stage=mujoco.mjtStage.mjSTAGE_VEL)
        out.append({f: np.array(bound[f]) for f in fields})
    with_limits, without = out
    for f in fields:
        assert with_limits[f].tobytes() == without[f].tobytes(), f
    assert np.abs(with_limits["qfrc_gravcomp"]).max() > 1.0  # N m: the gravity torques, not zeros
    off = int(mujoco.mjtDisableBit.mjDSBL_CONSTRAINT)
    assert torques._unconstrained(twin) is torques._unconstrained(twin)  # kept by the Twin
    assert torques._unconstrained(twin).opt.disableflags & off and not twin.gravcomp.opt.disableflags & off  # the Twin's own untouched


# ---------------------------------------------------------------------------------- the single rollout on plain floats
CLAMP = [(0.0, 0.0, 0.15), (0.0, 0.08, 0.23), (0.0, 0.08, 0.55), (0.0, 0.0, 0.6)]  # Section 6.1's clamp, as plir bench
RECORD_ARRAYS = ("time_s", "theta", "theta_dot", "theta_ddot", "theta_dddot", "theta0", "tau_static", "tau_dynamic", "current",
                 "battery_current", "speed_limit", "parts")


@pytest.fixture(scope="module")
def clamp():
    twin = Twin(Params(), "front")
    return twin, solve(from_waypoints(CLAMP, interval_times=[0.7, 0.6, 0.5]), twin).command


def _override() -> np.ndarray:
    u = np.full((321, 4), np.nan)
    u[50:60, 1] = 2.0  # A: a replayed log's spike on the rear arm, NaN elsewhere (the controller's own)
    return u


def _arrays(rec) -> dict:
    out = {k: np.asarray(getattr(rec, k)) for k in RECORD_ARRAYS}
    return out | {f"signals.{k}": np.asarray(v) for k, v in rec.signals.items()}


def _summary(rec) -> dict:
    return {k: v for k, v in rec.summary().items() if k != "wall_s"}


SINGLE_CASES = {  # name: (options, parameter overlay)
    "ideal": ({}, None),
    "noisy": ({"ideal_sensors": False, "seed": 3}, None),
    "faulty": ({"faults": 0.2, "seed": 5}, None),
    "delayed": ({}, {"controller.delay_frames": 1}),
    "integrator switch": ({"integrator_off_at_setpoint": True}, None),
    "override": ({"command_override": "spike"}, None),
    "rigid core": ({}, {"core.backlash": 0.0}),
    "all at once": ({"ideal_sensors": False, "faults": 0.1, "seed": 7, "integrator_off_at_setpoint": True}, {"controller.delay_frames": 1}),
}


@pytest.mark.parametrize("case", SINGLE_CASES)
def test_the_single_rollout_s_float_loop_gives_the_batch_loop_s_numbers_bit_for_bit(clamp, case):
    opts, overlay = SINGLE_CASES[case]
    opts = {**opts, "command_override": _override()} if "command_override" in opts else opts
    twin = Twin(Params(overlay), "front") if overlay else clamp[0]
    command = clamp[1]
    single = simulate(command, twin, Options(**opts))  # one rollout: SingleController, _single_loop
    batch = simulate_batch([command, command], twin, [Options(**opts), Options(**{**opts, "seed": 99})])[0]  # the batch loop
    a, b = _arrays(single), _arrays(batch)
    assert len(a) == 25 and a.keys() == b.keys()
    assert [k for k in a if a[k].dtype != b[k].dtype or a[k].shape != b[k].shape or a[k].tobytes() != b[k].tobytes()] == []
    assert _summary(single) == _summary(batch)
    ideal = simulate(command, clamp[0], Options())
    if case != "ideal":  # the case drove the controller off the ideal one's numbers
        assert np.abs(single.current - ideal.current).max() > 0.05  # A
    if "faults" in opts:
        assert single.closed_loop.dropped_packets > 10
    if opts.get("ideal_sensors") is False:
        assert 1e-4 < np.abs(single.signals["theta_meas"] - single.theta).max() < 0.02  # rad: the ADC's reading of angle + noise


def test_a_kept_controller_starts_each_rollout_anew(clamp):
    twin, command = clamp
    lab = Options(ideal_sensors=False, faults=0.05, seed=2)
    first = _arrays(simulate(command, twin, lab))
    simulate(command, twin, Options(seed=4, ideal_sensors=False))  # another controller of the same Twin in between
    again = _arrays(simulate(command, twin, lab))  # the kept one, reset
    assert all(first[k].tobytes() == again[k].tobytes() for k in first)
    assert np.abs(first["current"]).max() > 1.0  # A


def test_the_scalar_pid_is_the_vectorised_pid_bit_for_bit():
    """Row 1 of a batch of three PIDs against ScalarPID, through integrator saturation both ways and the switch."""
    params = [Params(), Params({"rear_arm.kp": 60.0, "core.integrator_limit": 2.0}), Params({"front_arm.integral_time": 0.05})]
    rng = np.random.default_rng(11)
    errors = np.concatenate([rng.normal(0.0, 0.05, (60, 3, 4)), np.full((60, 3, 4), 0.5), np.full((60, 3, 4), -0.5),
                             rng.normal(0.0, 0.002, (60, 3, 4))])  # rad: noise, saturating either way, near the set-point
    holding = np.arange(len(errors)) >= 180
    for switch in (False, True):
        vec = PID.from_params(params, JOINTS, switch)
        scalar = ScalarPID(PID.from_params(params, JOINTS, switch), row=1)
        u_vec = np.array([vec(e, np.full((3, 1), h)) for e, h in zip(errors, holding)])[:, 1]
        u_scalar = np.array([scalar(e[1].tolist(), bool(h)) for e, h in zip(errors, holding)])
        assert u_vec.tobytes() == u_scalar.tobytes()
        assert np.abs(u_vec[60:120]).max() > 5.0  # A: the integrator wound up to its limit
        if switch:
            assert scalar.state[0][3] and vec.switched_off[1].any()  # the hold's small errors switched it off


def test_follow_is_the_pid_on_the_link_angles_and_the_dcmotor_inputs():
    pid = PID.from_params([Params()], JOINTS)
    scalar = ScalarPID(PID.from_params([Params()], JOINTS))
    rng = np.random.default_rng(5)
    pairs = [(1, 2), (3, 4), (5, 9), (7, 8)]  # (motor, backlash); the core's backlash index 9 is the appended 0.0
    kphi = [0.0306, 0.0306, 0.0413, 0.0306]  # N m/A
    for _ in range(100):
        q = rng.normal(0.0, 0.3, 9).tolist() + [0.0]
        ref = rng.normal(0.0, 0.3, 4).tolist()
        link = np.array([[q[m] + q[b] for m, b in pairs]])
        u_vec = pid(np.array([ref]) - link)
        u, c = scalar.follow(ref, q, pairs, kphi)
        assert np.array(u).tobytes() == u_vec[0].tobytes()
        assert np.array(c).tobytes() == (u_vec * np.array(kphi))[0].tobytes()
    with pytest.raises(SimulationError):
        ScalarPID(PID.from_params([Params()], JOINTS, True)).follow(ref, q, pairs, kphi)


def test_the_generated_frame_is_follow_bit_for_bit():
    """ScalarPID.frame (the single rollout's generated frame function) against follow on the same qpos lists: the
    commands, the dcmotor inputs it writes and the PID state it ends in, through saturation either way, signed zeros and
    a joint without a backlash hinge (the core here: follow reads the 0.0 appended at index 9)."""
    params = [Params({"core.integrator_limit": 2.0})]
    ref_pid, gen_pid = ScalarPID(PID.from_params(params, JOINTS)), ScalarPID(PID.from_params(params, JOINTS))
    pairs = [(1, 2), (3, 4), (5, 9), (7, 8)]  # (motor, backlash); 9: no hinge
    kphi = [0.0306, 0.0306, 0.0413, 0.0306]  # N m/A
    rng = np.random.default_rng(7)
    qs = [rng.normal(0.0, 0.3, 9).tolist() for _ in range(40)] + [[0.5] * 9] * 40 + [[-0.5] * 9] * 40 + [[-0.0] * 9] * 5
    refs = [rng.normal(0.0, 0.3, 4).tolist() for _ in range(40)] + [[-0.5] * 4] * 40 + [[0.5] * 4] * 40 + [[0.0] * 4] * 5
    now, written = [], []
    frame, state = gen_pid.frame(lambda: now[-1], lambda *c: written.append(list(c)), [(m, None if b == 9 else b) for m, b in pairs], kphi)
    u_ref, c_ref, u_gen = [], [], []
    for q, ref in zip(qs, refs):
        u, c = ref_pid.follow(ref, q + [0.0], pairs, kphi)
        u_ref.append(u)
        c_ref.append(c)
        now.append(q)  # the generated frame reads the qpos list itself, without the appended 0.0
        u_gen.append(frame(ref))
    assert np.array(u_gen).tobytes() == np.array(u_ref).tobytes()
    assert np.array(written).tobytes() == np.array(c_ref).tobytes()
    assert np.abs(np.array(u_ref)[40:120]).max() > 5.0  # A: the integrators saturated both ways
    assert np.array(state()).tobytes() == np.array([s[:3] for s in ref_pid.state]).tobytes()
    gen_pid.store(state())
    assert gen_pid.state == ref_pid.state
    with pytest.raises(SimulationError):
        ScalarPID(PID.from_params(params, JOINTS, True)).frame(lambda: now[-1], print, pairs, kphi)
    with pytest.raises(SimulationError):
        gen_pid.frame(lambda: now[-1], print, pairs[:3], kphi)
    with pytest.raises(SimulationError):  # a function compiled for four hinges on pairs of which one has none
        gen_pid.frame(lambda: now[-1], print, [(m, None if b == 9 else b) for m, b in pairs], kphi, frame_maker((True,) * 4))


def test_the_scalar_adc_is_quantise_bit_for_bit():
    lo, span, bits = -2.5, 5.0, 12.0  # rad, rad, bits: the potentiometer ADC's defaults' shape
    lsb = span / 2.0**bits
    values = np.concatenate([np.linspace(-3.0, 3.0, 2001), lo + (np.arange(-3, 10) + 0.5) * lsb,  # beyond both ends; exact half steps
                             [0.0, -0.0, np.inf, -np.inf, np.nan]])
    adc = ScalarADC(lo, span, bits)
    expected = quantise(values, lo, span, bits)
    got = np.array([adc(float(v)) for v in values])
    assert got.tobytes() == expected.tobytes()
    assert got[0] == lo and got[2000] == lo + 4095 * lsb  # clipped to the range


def test_a_single_controller_refuses_a_batch():
    p = Params()
    ctl = FrameController([p, p], JOINTS, [Options(), Options()], np.array([50, 50]), 50)
    with pytest.raises(SimulationError):
        SingleController(ctl)


def test_one_bandwidth_s_prefilter_is_the_general_one_s_first_row():
    r = np.random.default_rng(2).normal(0.0, 0.4, (321, 1, 4)).cumsum(axis=0)  # rad
    one = prefilter(r, np.array([[40.0]]), 0.015)  # one bandwidth (rad/s): one filter call
    two = prefilter(np.concatenate([r, r], axis=1), np.array([[40.0], [25.0]]), 0.015)  # two: the general path
    assert one[:, 0].tobytes() == two[:, 0].tobytes()
    assert np.abs(two[:, 1] - two[:, 0]).max() > 0.01  # the second bandwidth filtered differently


def test_frame_gradient_and_the_settled_median_and_norm_are_numpy_s():
    rng = np.random.default_rng(8)
    for f in (rng.normal(size=(321, 4)), rng.normal(size=(2, 5)), rng.normal(size=(40, 6, 3)), np.arange(321) * 0.015):
        assert torques.frame_gradient(f, 0.015).tobytes() == np.gradient(f, 0.015, axis=0).tobytes()
    for x in (np.diff(np.arange(321) * 0.015), rng.normal(size=320), rng.normal(size=7), rng.choice([-0.0, 0.0, 1.0], 6),
              np.array([-0.0]), np.array([1.0, np.nan, 2.0]), np.array([np.inf, 1.0])):
        with np.errstate(all="ignore"):
            assert np.float64(settle._median(x)).tobytes() == np.float64(np.median(x)).tobytes(), x
    d = rng.normal(0.0, 0.3, (321, 3))  # m
    assert np.sqrt(np.add.reduce(d * d, axis=1)).tobytes() == np.linalg.norm(d, axis=1).tobytes()


def test_the_settled_mean_std_trailing_mean_and_charge_s_trapezoid_are_numpy_s():
    from plir_twin.sim.dynamics import _trapezoid

    rng = np.random.default_rng(9)
    for x in (rng.normal(4.0, 0.3, 34), rng.normal(size=1), rng.normal(size=7), rng.normal(3.0, 1.0, 1000), np.full(20, 4.1)):
        mean, std = settle._mean_std(x)
        assert np.float64(mean).tobytes() == np.float64(x.mean()).tobytes()
        assert np.float64(std).tobytes() == np.float64(x.std()).tobytes()
    for m in range(0, 40):  # the trailing mean against its gather form, every length against windows shorter and longer
        x = rng.normal(4.0, 1.0, m)
        for w in (1, 3, 10, 50):
            c = np.concatenate(([0.0], np.cumsum(x)))
            n = np.minimum(np.arange(1, len(c)), w)
            assert settle._trailing_mean(x, w).tobytes() == ((c[1:] - c[np.arange(1, len(c)) - n]) / n).tobytes(), (m, w)
    t = np.arange(321) * 0.015  # s
    for y in (rng.normal(4.0, 1.0, 321), np.array([1.0]), rng.normal(size=2)):
        assert np.float64(_trapezoid(y, t[:len(y)])).tobytes() == np.float64(np.trapezoid(y, t[:len(y)])).tobytes()


def test_the_record_s_window_slices_pick_the_frames_of_its_masks():
    from plir_twin.sim.closed_loop import _window_masks

    t = np.arange(321) * 0.015  # s
    for ta, tb in ((1.0, 2.8), (0.0, 4.8), (t[67], t[253]), (t[67] + 2e-12, t[253] - 2e-12), (1.0, 1.0), (4.8, 4.8), (2.0, 1.0)):
        track, win = _window_masks(t, ta, tb)
        mask = t >= ta - 1e-12
        assert np.array_equal(t[track], t[mask]) and np.array_equal(t[win], t[mask & (t <= tb + 1e-12)]), (ta, tb)


def test_the_single_backend_sees_a_divergence_warning_and_packs_its_records(clamp):
    twin, command = clamp
    from plir_twin.sim.closed_loop import initial_state

    _, _, state = initial_state(command, twin)
    backend = backends.SingleBackend(twin, state)
    assert backend.bad() is False
    bad_qpos = int(mujoco.mjtWarning.mjWARN_BADQPOS)
    backend.data.warning[bad_qpos].number = 1
    assert backend.bad() is True
    backend.data.warning[bad_qpos].number = 0
    rec = np.zeros((5, 1, 4))
    values = [0.1 * k + j for k in range(3) for j in range(4)]  # three frames of four joints
    backends._store_flat(rec, values)
    assert rec[:3, 0].tolist() == [values[4 * k:4 * k + 4] for k in range(3)] and not rec[3:].any()
    with pytest.raises(SimulationError):
        backends._store_flat(np.zeros((4, 5, 2))[:, ::2], values)


def test_the_record_s_lazy_signals_are_computed_from_the_recorded_state(clamp):
    twin, command = clamp
    from plir_twin.sim.layout import layout_of
    from plir_twin.sim.record import Lazy

    rec = simulate(command, twin, Options())
    lazy = {k for k in rec.signals if isinstance(dict.__getitem__(rec.signals, k), Lazy)}
    assert lazy == {"tau_mesh", "theta_meas", "motor_angle", "backlash"}
    layout, q = layout_of(twin), rec.signals["qpos"]
    assert rec.signals["theta_meas"].tobytes() == (q @ layout.link_matrix(q.shape[1])).tobytes()
    assert rec.signals["motor_angle"].tobytes() == q[:, layout.motor_q].tobytes()
    assert rec.signals["backlash"].tobytes() == layout.backlash(q).tobytes()
    assert np.abs(rec.signals["theta_meas"] - rec.theta).max() < 1e-12  # ideal sensors read the link angle
    noisy = simulate(command, twin, Options(ideal_sensors=False, seed=3))
    assert not isinstance(dict.__getitem__(noisy.signals, "theta_meas"), Lazy)
    assert 1e-4 < np.abs(noisy.signals["theta_meas"] - noisy.theta).max() < 0.05  # rad: the ADC's noise and steps
