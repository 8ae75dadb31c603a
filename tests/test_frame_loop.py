"""The closed loop's speed paths give the numbers of the general ones (plir_twin/sim/closed_loop.py, controller.py,
watch.py, torques.py): the PID called directly, the state checks in blocks, the record's forward passes on one thread."""

import numpy as np
import pytest

import plir_twin.sim.closed_loop as closed_loop
import plir_twin.sim.torques as torques
from plir_twin.exceptions import SimulationError
from plir_twin.model.twin import Twin
from plir_twin.params import Params
from plir_twin.scenario import from_waypoints
from plir_twin.sim.closed_loop import Options, simulate
from plir_twin.sim.controller import FrameController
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
    messages = []
    for block in (1, closed_loop.STATE_CHECK_FRAMES):
        monkeypatch.setattr(closed_loop, "STATE_CHECK_FRAMES", block)
        with pytest.raises(SimulationError) as err:
            simulate(command, _stiff_front_arm())
        messages.append(str(err.value))
    assert closed_loop.STATE_CHECK_FRAMES == 100
    assert messages[0] == messages[1]
    assert "went unstable between t = 0.045 s and 0.060 s: joint 'front_arm'" in messages[0]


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
