"""plir view (plir_twin.apps.view, plir_twin.viz.replay): the replay logic with real numbers, without a display."""

import numpy as np
import pytest

from plir_twin.exceptions import RecordError, RenderError
from plir_twin.scenario import from_waypoints
from plir_twin.sim.solver import solve
from plir_twin.viz.replay import Playback, pose, record_qpos, replay, scene_model

FRAMES = np.arange(7) * 0.015  # 0 .. 90 ms: one pass lasts 7 frames of 15 ms = 105 ms


@pytest.fixture(scope="module")
def swing():
    return solve(from_waypoints([(0, 0, 0.15), (0, 0.1, 0.4), (0, 0, 0.6)], interval_times=[1.0, 1.0]))


def test_playback_shows_each_15_ms_frame_for_15_ms_looping_or_once():
    q = np.arange(7.0)[:, None]
    loop, once, fast = Playback(FRAMES + 2.0, q), Playback(FRAMES, q, loop=False), Playback(FRAMES, q, speed=2.0)
    assert loop.period_s == pytest.approx(0.105) and fast.period_s == pytest.approx(0.0525)
    assert [loop.index_at(t) for t in (0.0, 0.0149, 0.015, 0.046, 0.1049, 0.105, 0.121, 1.0)] == [0, 0, 1, 3, 6, 0, 1, 3]  # 1.0 s: 0.055 s in
    assert [once.index_at(t) for t in (0.0, 0.1049, 0.105, 5.0)] == [0, 6, None, None]
    assert [fast.index_at(t) for t in (0.0074, 0.0075, 0.05)] == [0, 1, 6]
    assert loop.next_change_s(0.004) == pytest.approx(0.011) and loop.next_change_s(0.1) == pytest.approx(0.005)  # to the wrap
    assert fast.next_change_s(0.0) == pytest.approx(0.0075)


class FakeViewer:
    """What replay needs of a mujoco.viewer handle; a sync costs ``cost_s`` of the fake clock; closed after ``syncs``."""

    def __init__(self, data, clock, syncs, cost_s=0.0):
        self.data, self.clock, self.left, self.cost_s, self.seen, self.locked = data, clock, syncs, cost_s, [], 0

    def is_running(self):
        return self.left > 0

    def lock(self):
        viewer = self

        class Lock:
            def __enter__(self):
                viewer.locked += 1

            def __exit__(self, *a):
                return False
        return Lock()

    def sync(self):
        self.seen.append((round(self.clock.t, 9), self.data.qpos.copy()))
        self.clock.t += self.cost_s
        self.left -= 1


class Clock:
    def __init__(self):
        self.t = 100.0

    def __call__(self):
        return self.t

    def sleep(self, dt):
        self.t += dt


def test_replay_sets_every_frame_in_real_time_and_loops_until_the_window_closes(swing):
    import mujoco

    m = scene_model(swing)
    q = record_qpos(swing, m)
    d = mujoco.MjData(m)
    clock = Clock()
    n = len(swing.time_s)
    viewer = FakeViewer(d, clock, syncs=n + 5)
    assert replay(viewer, m, d, Playback(swing.time_s, q), swing.gripper, clock, clock.sleep) == n + 5
    assert viewer.locked == n + 5
    assert np.diff(swing.time_s)[:-1] == pytest.approx(0.015) and swing.time_s[-1] == pytest.approx(2.0)  # the last step is 5 ms
    for k, (t, qpos) in enumerate(viewer.seen):
        # frame k shown at its own time in the record, real time; from the start again 15 ms after the last one (2.015 s)
        assert t == pytest.approx(100.0 + swing.time_s[k % n] + 2.015 * (k // n), abs=1e-9)
        np.testing.assert_array_equal(qpos, q[k % n])
    # the pose drawn is the record's: the detached gripper's centre is where the ID model's kinematics put it
    pose(m, d, q[40], swing.gripper)
    np.testing.assert_allclose(d.xpos[m.body("front_gripper").id], swing.ee_path[40], atol=1e-9)
    np.testing.assert_array_equal(q[:, m.joint("line_rotation").qposadr[0]], swing.theta0)


def test_a_slow_viewer_skips_frames_and_a_single_pass_ends(swing):
    import mujoco

    m = scene_model(swing)
    q = record_qpos(swing, m)
    d = mujoco.MjData(m)
    clock = Clock()
    viewer = FakeViewer(d, clock, syncs=10_000, cost_s=0.05)  # 50 ms to draw a frame: every 4th frame at most
    shown = replay(viewer, m, d, Playback(swing.time_s, q, loop=False), swing.gripper, clock, clock.sleep)
    n = len(swing.time_s)
    assert shown == len(viewer.seen) and n / 5 < shown <= n / 3.3 + 1 and viewer.is_running()  # ended by itself
    idx = [int(np.flatnonzero((q == qpos).all(axis=1))[0]) for _, qpos in viewer.seen]
    assert idx[0] == 0 and all(3 <= b - a <= 5 for a, b in zip(idx, idx[1:])) and n - 5 <= idx[-1] <= n - 1
    assert clock.t - 100.0 == pytest.approx(swing.time_s[-1] + 0.015, abs=0.06)  # one pass of the record's length


def test_without_a_display_plir_view_exits_2_with_one_line(plir, tmp_path, swing):
    path = swing.save(tmp_path / "rec.npz")
    rc, out, err = plir("view", path, env={"DISPLAY": "", "WAYLAND_DISPLAY": ""})
    assert rc == 2 and out == "" and len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert "plir view needs a display (neither DISPLAY nor WAYLAND_DISPLAY is set)" in err and "plir render" in err
    rc, out, err = plir("view", path, "--speed", "0")
    assert rc == 2 and "--speed must be > 0" in err


def test_a_viewer_that_fails_to_open_is_one_render_error(swing, tmp_path, monkeypatch):
    import subprocess

    import mujoco.viewer

    from plir_twin.apps import view

    monkeypatch.setenv("DISPLAY", ":0")
    monkeypatch.setattr(view.subprocess, "run", lambda *a, **k: subprocess.CompletedProcess(a, 0, "", ""))  # GLFW "opens" it

    def refuse(*a, **k):
        raise RuntimeError("GLFW error 65544: X11: the DISPLAY is missing\nmore")

    monkeypatch.setattr(mujoco.viewer, "launch_passive", refuse)
    with pytest.raises(RenderError, match=r"^plir view: the viewer did not open \(RuntimeError: GLFW error 65544: X11: the DISPLAY is missing\)$"):
        view.run(str(swing.save(tmp_path / "r.npz")), None)
    monkeypatch.setattr(view.subprocess, "run", lambda *a, **k: subprocess.CompletedProcess(a, 1, "", ""))
    with pytest.raises(RenderError, match="GLFW cannot open the display ':0'"):
        view.run(str(tmp_path / "r.npz"), None)


def test_a_scenario_is_simulated_first_and_a_bad_record_is_refused(tmp_path):
    from plir_twin.apps.view import load_replay

    sc = tmp_path / "s.toml"
    sc.write_text('gripper = "front"\nwaypoints = [[0.0, 0.0, 0.15], [0.0, 0.05, 0.3]]\ninterval_times = [0.6]\n'
                  '[[obstacle]]\nname = "box"\nmin = [-0.1, 0.2, 0.2]\nmax = [0.0, 0.3, 0.3]\n')
    rec, boxes = load_replay(str(sc), None)
    assert rec.model == "full" and "qpos" in rec.signals and [b.name for b in boxes] == ["box"]
    assert rec.trajectory_start_s == pytest.approx(1.0) and rec.duration_s == pytest.approx(0.6)  # the lab's lead-in hold first
    (tmp_path / "bad.npz").write_bytes(b"not a record")
    # TrajectoryRecord.load's own RecordError naming the file (view.py's UsageError wrapper no longer sees the error)
    with pytest.raises(RecordError, match=r"bad.npz: not a record written by plir solve/simulate/optimise --out \(ValueError\)"):
        load_replay(str(tmp_path / "bad.npz"), None)
