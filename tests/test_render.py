"""Off-screen video, contact sheets and figures: real content, not mere existence."""

import json
import os
import stat

import numpy as np
import pytest
from conftest import ROOT, RecordingProgress

from plir_twin.scenario import Box, from_waypoints
from plir_twin.sim.closed_loop import Options, simulate
from plir_twin.sim.solver import solve
from plir_twin.viz.render import contact_sheet, read_video, render_video, select_backend

BOX = [Box("clamp", (-0.09, -0.08, 0.23), (0.04, 0.08, 0.55))]


@pytest.fixture(scope="module")
def record():
    select_backend()
    cmd = solve(from_waypoints([(0, 0, 0.15), (0, 0.08, 0.23), (0, 0.08, 0.55), (0, 0, 0.6)], interval_times=[0.7, 0.6, 0.5]))
    return simulate(cmd, options=Options(pre_hold_s=0.3, post_hold_s=0.3))


def test_video_decodes_with_the_expected_frames_and_motion(record, tmp_path):
    path = render_video(record, tmp_path / "v.mp4", obstacles=BOX, fps=30, title="test")
    video = read_video(path)
    expected = len(np.arange(record.time_s[0], record.time_s[-1] + 1e-9, 1 / 30))
    assert video.shape == (expected, 480, 640, 3)
    assert video[len(video) // 2].std() > 20  # not blank
    first, last = video[0].astype(int), video[-1].astype(int)
    changed = np.abs(first - last).sum(axis=2) > 60
    assert changed.sum() > 2000  # the robot moved between the first and the last frame
    # the front (orange) gripper is elsewhere at the end than at the start
    orange = lambda f: (f[..., 0] > 200) & (f[..., 1] > 90) & (f[..., 1] < 215) & (f[..., 2] < 90)  # noqa: E731
    c0, c1 = np.argwhere(orange(video[0])).mean(0), np.argwhere(orange(video[-1])).mean(0)
    assert np.linalg.norm(c1 - c0) > 30


def test_render_reports_its_frames(record, tmp_path):
    progress = RecordingProgress()
    video = read_video(render_video(record, tmp_path / "p.mp4", fps=5, width=160, height=128, progress=progress))
    assert progress.tasks == [{"total": len(video), "desc": "p.mp4 frames", "done": len(video), "updates": len(video),
                               "postfix": {}, "closed": True}]


def test_follow_camera_and_contact_sheet(record, tmp_path):
    video = read_video(render_video(record, tmp_path / "f.mp4", camera="follow", fps=10, width=320, height=240))
    assert video.shape[1:] == (240, 320, 3) and video.std() > 15
    from PIL import Image

    sheet = np.asarray(Image.open(contact_sheet(record, tmp_path / "s.png", [0.0, 1.0, 2.0, 2.5], obstacles=BOX, width=320, height=240, title="t")))
    band = 8 + 15 + 5  # one title line of 15 px and its spacing
    assert sheet.shape == (2 * 240 + band, 2 * 320, 3)
    tiles = [sheet[band + r * 240: band + (r + 1) * 240, c * 320:(c + 1) * 320] for r in range(2) for c in range(2)]
    assert np.abs(tiles[0].astype(int) - tiles[3].astype(int)).sum() > 1e5
    # a heading wider than the sheet wraps onto more lines instead of running off its right edge
    long = " ".join(["suspension clamp, automatic pass, front gripper, from above the line"] * 4)
    wide = np.asarray(Image.open(contact_sheet(record, tmp_path / "w.png", [0.0, 1.0], obstacles=BOX, width=320, height=240, title=long,
                                               note="simulated: the twin (MuJoCo)")))
    head = wide.shape[0] - 240
    assert head >= 8 + 3 * 20 + 17  # three title lines at least (one would run off the edge) and the note's
    assert (wide[:head, -6:] == 255).all() and (wide[:head, :320] < 128).any()  # ink inside, none in the right margin


def test_figures_have_a_panel_per_joint(record):
    from plir_twin.viz.plots import joint_panels

    fig = joint_panels([("simulated", record)], "current", "test")
    assert len(fig.axes) == 4 and all(ax.get_ylabel() for ax in fig.axes)
    assert fig.axes[-1].get_xlabel() == "time [s]"


@pytest.mark.process
def test_demo_end_to_end(plir, tmp_path):
    """The main job: the automatic clamp pass, front then rear, planned, optimised, simulated, rendered, reported."""
    rc, out, err = plir("demo", "--out", tmp_path)
    # the step lines on stdout; the frames' progress bar only on a terminal (here stderr is a pipe: nothing)
    assert "[3/5] video of the whole pass" in out and "[5/5] metrics and report" in out and "frames" not in out
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    report = (tmp_path / "report.md").read_text()
    front, rear = metrics["manoeuvres"]
    # everything is written; an ITO that is not successful makes it exit 3 with the reasons on one line
    failed = [m for m in (front, rear) if not m["optimiser"]["success"]]
    assert (rc, err == "") == ((3, False) if failed else (0, True)), err
    for m in failed:
        assert m["optimiser"]["reason"] in err and len(err.strip().splitlines()) == 1
    for m in (front, rear):  # each path's clearance, in the JSON and the report
        for path in ("commanded", "simulated"):
            c = m["clearance"][path]
            assert c["obstacle"] == "suspension clamp" and f"{c['distance_m'] * 1000:.1f} mm ({c['part']}" in report
        assert m["clearance_required_m"] == 0.02
    assert (front["gripper"], rear["gripper"]) == ("front", "rear")
    assert front["waypoints"][0] == [0.0, 0.0, 0.15] and rear["waypoints"][-1] == [0.0, 0.0, 0.15]
    # every number of the report's table is the metrics JSON's
    for m in (front, rear):
        assert ", ".join(f"{v:.2f}" for v in m["interval_times_s"]) in report
        for key in ("duration_s", "charge_id_C", "charge_simulated_C", "charge_simulated_lab_sensors_C", "charge_actual_C"):
            assert f"{m[key]:.2f}" in report
        # the lab stand-in's charge lies nearer the prediction with the lab's sensor model than the ideal-sensor one
        assert abs(m["charge_actual_C"] - m["charge_simulated_lab_sensors_C"]) < abs(m["charge_actual_C"] - m["charge_simulated_C"])
    assert f"{front['charge_simulated_C'] + rear['charge_simulated_C']:.2f}" in report
    assert "lab stand-in" in report and "Nothing here is hardware data" in report
    # clearance: each path's first contact (or "no") is in the table, and a contact is explained
    for key in ("commanded_collision", "simulated_collision"):
        row = next(line for line in report.splitlines() if line.startswith(f"| {key.split('_')[0]} path collides"))
        for m in (front, rear):
            hit = m[key]
            assert (f"{hit['part']} with {hit['obstacle']} at {hit['time_s']:.2f} s" if hit else "| no") in row
    if any(m[k] for m in (front, rear) for k in ("commanded_collision", "simulated_collision")):
        assert "Figure 6.3" in report and "ITO chooses the" in report
    # the contact sheet's instants are the front manoeuvre's own (1 s lead-in hold, then the trajectory), said in the report
    sheet = metrics["contact_sheet"]
    kinds = [f["frame"].split(" ")[0].rstrip(":") for f in sheet]
    assert sorted(kinds) == sorted(["start", "passing", "touching" if "touching" in kinds else "closest", "end"])
    times = [f["time_s"] for f in sheet]
    assert times == sorted(times) and times[0] == 0.0 and times[-1] == pytest.approx(front["duration_s"] + 3.0, abs=0.02)
    passing = sheet[kinds.index("passing")]["time_s"]
    assert 1.0 < passing < 1.0 + front["duration_s"] + 0.5
    assert all(f"{f['frame']} at {f['time_s']:.2f} s" in report for f in sheet) and "Figures 6.4-6.7 are at 0, 2.09, 2.48, 4.5 s" in report
    # 64 perturbed twins per manoeuvre from the identification's uncertainty: P(collision) and the 95th-percentile charge
    for m in (front, rear):
        e = m["ensemble"]
        assert e["samples"] == 64 and e["distribution"] == "models/uncertainty.toml" and e["sensors"] == "lab"
        assert 0.0 <= e["p_collision"] <= 1.0 and e["charge_p95_C"] > e["charge_mean_C"] > 0.5 * m["charge_simulated_C"]
        assert f"{e['p_collision']:.3f}" in report and f"{e['charge_p95_C']:.2f}" in report
    assert "64 perturbed twins" in out and "perturbed twins" in report
    # every risk figure of each ensemble is in the report's risk table with the same number (issue 30), and what to conclude
    table = {line.split(" | ")[0].lstrip("| "): line.strip(" |").split(" | ")[1:] for line in report.splitlines() if line.startswith("| ")}
    for col, m in enumerate((front, rear)):
        e = m["ensemble"]
        want = {f"P({k} limit broken)": f"{v:.3f}" for k, v in e["p_limit"].items()}
        want.update({"P(collision)": f"{e['p_collision']:.3f}", "P(clearance below 20 mm)": f"{e['p_clearance_below']:.3f}",
                     "charge J mean [C]": f"{e['charge_C']['mean']:.2f}", "clearance 5th percentile [mm]": f"{e['clearance_m']['p5'] * 1000:.1f}",
                     "clearance 50th percentile [mm]": f"{e['clearance_m']['p50'] * 1000:.1f}"})
        want.update({f"charge J {q}th percentile [C]": f"{e['charge_C'][f'p{q}']:.2f}" for q in (5, 50, 95)})
        for x in e["sensitivity"]:
            for key, what in (("charge", "J"), ("clearance", "the clearance")):
                lo, hi = x[f"{key}_ci95"]
                want[f"rank correlation of {x['parameter']} with {what} [95% interval]"] = f"{x[key]:+.2f} [{lo:+.2f}, {hi:+.2f}]"
        assert len(e["sensitivity"]) == 2 and all(table[k][col] == v for k, v in want.items()), (want, table)
        assert f"- {m['gripper']} gripper: {e['conclusion']}" in report
        broken = [k for k, v in e["p_limit"].items() if v == 1.0]
        if broken:
            assert f"breaks the {' and '.join(broken)} limit" in e["conclusion"]
    # the README's opening image is this demo's front contact sheet (experiments/readme_image.py redraws it)
    readme = json.loads((ROOT / "renders" / "readme" / "clamp.json").read_text())
    assert [(f["time_s"], f["frame"]) for f in readme["contact_sheet"]] == [(f["time_s"], f["frame"]) for f in sheet]
    video = read_video(tmp_path / "pass_side.mp4")
    assert video.shape[1:] == (480, 640, 3)
    from plir_twin.apps.demo import VIDEO_FPS

    assert VIDEO_FPS == 24 and len(video) == pytest.approx(24 * (front["duration_s"] + rear["duration_s"] + 2 * 3.0), abs=4)  # both, holds included
    assert video[len(video) // 3].std() > 20 and np.abs(video[0].astype(int) - video[-1].astype(int)).sum() > 1e5
    for name in ("front_angle", "front_current", "rear_torque", "rear_velocity", "contact_sheet", "contact_sheet_top"):
        assert (tmp_path / f"{name}.png").stat().st_size > 20_000
    assert len(read_video(tmp_path / "pass_top.mp4")) == len(video)  # the camera above the line
    # the library's answers, what a robot would run: both passes rolled out, holds included
    answered = [x["library"]["duration_s"] for x in metrics["library"]["passes"]]
    library_video = read_video(tmp_path / "pass_library_side.mp4")
    assert len(answered) == 2 and len(library_video) == pytest.approx(24 * (sum(answered) + 2 * 3.0), abs=4)
    assert abs(sum(answered) - front["duration_s"] - rear["duration_s"]) > 0.05  # not the from-scratch pass drawn again
    assert "pass_library_side.mp4" in report and library_video[len(library_video) // 3].std() > 20
    # spacetime after ITO (issue 16): side by side in the report, never costlier than ITO's result it started from
    assert "Planner + ITO against spacetime" in report
    for m in (front, rear):
        o, ito = m["optimiser"], m["planner_ito"]
        assert o["method"] == "spacetime" and o["cost_C"] <= ito["cost_C"] + 1e-9 and np.allclose(o["start_waypoints"], m["planner_waypoints"], atol=1e-4)
        assert f"{ito['charge_simulated_C']:.2f}" in report and f"{m['charge_simulated_C']:.2f}" in report
    from plir_twin.sim.logs import read

    for g in ("front", "rear"):
        log = read(tmp_path / f"actual_log_{g}.csv")
        assert "not hardware" in log.source and log.meas_rad.shape[1] == 4


@pytest.mark.process
def test_reproduce_with_a_real_log_and_a_malformed_one(plir, tmp_path):
    from plir_twin.scenario import load
    from plir_twin.sim.labstandin import run as stand_in

    scenario = load(ROOT / "experiments" / "scenarios" / "jumper.toml")
    # any log in the format works as "actual"; a malformed one is refused with its line and column
    cmd = solve(scenario.__class__(**{**scenario.__dict__, "interval_times": (1.2, 0.6)}))
    real = stand_in(cmd)
    real.source = "hardware log of the test"
    path = real.write(tmp_path / "real.csv")
    rc, out, err = plir("reproduce", "jumper", "--actual", path, "--out-root", tmp_path / "r")
    # on the physical pistol grip (jumper_lab.toml, issue 27 Decision 4) the guarded ITO keeps the 2 cm clearance on both
    # paths (29.7 / 30.7 mm; on jumper.toml's chosen box it could not, and the reproduction exited 3), so it succeeds
    metrics = json.loads((tmp_path / "r" / "jumper" / "metrics.json").read_text())
    o = metrics["twin"]["optimiser"]
    assert rc == 0 and o["success"] and metrics["scenario"] == "jumper_lab.toml", err
    for which in ("commanded", "simulated"):
        assert metrics["twin"]["clearance"][which]["obstacle"] == "jumper pistol grip" and metrics["twin"]["clearance"][which]["distance_m"] >= 0.02
    report = (tmp_path / "r" / "jumper" / "report.md").read_text()
    assert "real.csv (source: hardware log of the test)" in report
    twin = json.loads((tmp_path / "r" / "jumper" / "metrics.json").read_text())["twin"]
    assert twin["final_gripper_to_cable_m"] < 0.03  # the videos and the sheet end with the gripper on the drawn jumper cable
    assert not (tmp_path / "r" / "jumper" / "actual_log.csv").exists()
    checks = twin["lab_checks"]  # Section 6.1.1's features, simulated and in the given log
    # the log's dropped packets show as one-frame spikes; the ideal-sensor run has none of them, but (issue 31's model) may
    # have one from its own dynamics: on this optimum, at 2.88 s, two joints' currents step one frame apart (3.4 A)
    sim_spikes = checks["simulated"]["current"]["isolated_spikes"]
    assert sim_spikes <= 1 and 0 < checks["actual"]["current"]["isolated_spikes"] and sim_spikes < checks["actual"]["current"]["isolated_spikes"]
    assert all(lag is not None and lag > 0 for lag in checks["actual"]["breakaway_lag_s"])
    assert checks["actual_to_simulated_charge"] == pytest.approx(twin["charge_actual_C"] / twin["charge_simulated_C"])
    # the prediction with the lab's sensor model (Section 5.3.2's Simulink had sensor noise and quantisation): the
    # Table A.3/A.4 lead turns its ADC steps into current, so it costs more than the ideal-sensor run
    assert twin["charge_simulated_lab_sensors_C"] > 1.1 * twin["charge_simulated_C"]
    assert checks["actual_to_simulated_lab_sensors_charge"] == pytest.approx(twin["charge_actual_C"] / twin["charge_simulated_lab_sensors_C"])
    assert "the lab's sensor model" in report
    assert "usually under 5 A (Section 2.6.2)" in report
    # the command tracked perfectly by Appendix A's actuators: dearer than the ID model, cheaper than the closed loop
    t = checks["perfect_tracking"]
    assert twin["charge_id_C"] < t["charge_C"] < twin["charge_simulated_C"] and f"{t['median_A']:.2f}, {t['under_5A']:.0%}, {t['charge_C']:.2f}" in report
    lines = path.read_text().splitlines()
    lines[8] = lines[8].replace(lines[8].split(",")[3], "oops", 1)
    bad = tmp_path / "bad.csv"
    bad.write_text("\n".join(lines) + "\n")
    rc, out, err = plir("reproduce", "jumper", "--actual", bad, "--out-root", tmp_path / "b")
    assert rc == 2 and f"{bad}:9: column" in err and "not a number" in err and len(err.strip().splitlines()) == 1


@pytest.mark.process
def test_render_command(plir, tmp_path, record):
    path = record.save(tmp_path / "rec.npz")
    rc, out, err = plir("render", path, "--camera", "follow", "--size", "320x240", "--fps", "10", "--out", tmp_path / "v.mp4")
    assert rc == 0, err
    assert read_video(tmp_path / "v.mp4").shape[1:] == (240, 320, 3)
    umask = os.umask(0)
    os.umask(umask)
    assert stat.S_IMODE((tmp_path / "v.mp4").stat().st_mode) == 0o666 & ~umask  # like every other output, not mkstemp's 0600
    rc, out, err = plir("render", tmp_path / "missing.npz")
    assert rc == 2 and "not a record" in err
    rc, out, err = plir("render", path, "--size", "big")
    assert rc == 2 and "WIDTHxHEIGHT" in err


def test_no_gl_backend_error_names_what_was_tried(plir, tmp_path):
    rc, out, err = plir("demo", "--out", tmp_path, env={"MUJOCO_GL": "nosuchgl"})
    assert rc == 2 and len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert "no off-screen OpenGL backend works (tried nosuchgl" in err and "apt-get install" in err
    assert not any(tmp_path.iterdir())  # nothing half-written


def test_the_trail_grows_per_frame_and_stays_bounded(record, monkeypatch):
    from plir_twin.viz import render

    sr = render.SceneRenderer(record, width=64, height=48)
    try:
        ts = np.arange(record.time_s[0], record.time_s[-1] + 1e-9, 1 / 30)
        grown = [sr.trail(t).copy() for t in ts]  # frame after frame, as a video draws it
        sr._trail_reset()
        fresh = sr.trail(ts[len(ts) // 2])  # the same instant from scratch
        np.testing.assert_array_equal(grown[len(ts) // 2], fresh)
        sr.trail(ts[-1])
        gaps = np.linalg.norm(np.diff(sr._trail[: sr._trail_n], axis=0), axis=1)
        assert (gaps >= render.TRAIL_SPACING_M - 1e-12).all()  # a point per few mm of path, not per sample: a hold adds none
        assert len(grown[0]) <= 2 and len(grown[-1]) > 20
        np.testing.assert_allclose(sr.trail(record.time_s[-1])[-1], record.ee_path[-1])  # the trail ends at the gripper
        assert sr.trail(ts[3]).shape == grown[3].shape  # drawn out of order: started again
        # a path longer than TRAIL_MAX points: every other one is dropped, the trail stays whole and bounded
        monkeypatch.setattr(render, "TRAIL_MAX", 40)
        sr._trail_reset()
        sr._path = np.cumsum(np.full((len(sr._time), 3), 0.05), axis=0) / 3 ** 0.5
        sr.trail(ts[-1])
        assert render.TRAIL_MAX // 2 <= sr._trail_n <= render.TRAIL_MAX
        np.testing.assert_allclose(sr._trail[0], sr._path[0])
    finally:
        sr.close()


def test_frames_are_streamed_to_the_encoder_as_they_are_drawn(record, tmp_path, monkeypatch):
    from plir_twin.viz import render

    sent, drawn = [], []
    real_send = render._Mp4Stream.send  # (plir_twin.viz.video._Mp4Stream, as render imports it)
    monkeypatch.setattr(render._Mp4Stream, "send", lambda self, frame: (sent.append(1), real_send(self, frame)))

    class Watch(RecordingProgress):
        def update(self, n=1, **postfix):
            drawn.append(len(sent))  # when a frame is counted, it has reached the encoder
            super().update(n, **postfix)

    path = render_video(record, tmp_path / "s.mp4", fps=5, width=96, height=64, progress=Watch())
    assert drawn == list(range(1, len(drawn) + 1)) and len(read_video(path)) == len(drawn)
    assert [p.name for p in tmp_path.iterdir()] == ["s.mp4"]  # the temporary file was renamed


def test_a_failed_render_leaves_no_file(record, tmp_path, monkeypatch):
    from plir_twin.viz import render

    calls = []

    def fail(self, t, *a, **k):
        calls.append(t)
        if len(calls) > 3:
            raise KeyboardInterrupt
        return real(self, t, *a, **k)

    real = render.SceneRenderer.frame
    monkeypatch.setattr(render.SceneRenderer, "frame", fail)
    with pytest.raises(KeyboardInterrupt):
        render_video(record, tmp_path / "x.mp4", fps=5, width=96, height=64)
    assert list(tmp_path.iterdir()) == []


def test_the_writer_is_h264_yuv420p_and_pads_an_odd_size(tmp_path):
    """mediapy's writer on imageio-ffmpeg's ffmpeg: H.264 in yuv420p; an odd frame size gets its last row/column repeated."""
    import subprocess

    import imageio_ffmpeg

    from plir_twin.viz import render

    frames = [np.full((61, 97, 3), 30 + 20 * k, np.uint8) for k in range(6)]
    for f in frames:
        f[:, 90:] = (250, 20, 20)  # a red band up to the last column
    stream = render._Mp4Stream(tmp_path / "odd.mp4", 10)
    for f in frames:
        stream.send(f)
    path = stream.finish()
    video = read_video(path)
    assert video.shape == (6, 62, 98, 3)
    assert np.abs(video[:, :61, :97].astype(int) - np.stack(frames)).mean() < 3  # the frames, not rescaled
    assert np.abs(video[:, 61, :97].astype(int) - video[:, 60, :97]).mean() < 3 and video[:, 30, 97, 0].min() > 200  # repeated edge
    info = subprocess.run([imageio_ffmpeg.get_ffmpeg_exe(), "-hide_banner", "-i", str(path)], capture_output=True, text=True).stderr
    stream_line = next(line for line in info.splitlines() if "Video:" in line)
    assert "h264" in stream_line and "yuv420p" in stream_line and "98x62" in stream_line and "10 fps" in stream_line


def test_an_encoder_failure_is_one_output_error(tmp_path, monkeypatch):
    """ffmpeg refusing the stream (here: an unknown encoder) is an OutputError naming the file, and no file is left."""
    from plir_twin.exceptions import OutputError
    from plir_twin.viz import render

    real = __import__("mediapy").VideoWriter
    monkeypatch.setattr("mediapy.VideoWriter", lambda *a, **k: real(*a, **{**k, "codec": "no_such_encoder"}))
    stream = render._Mp4Stream(tmp_path / "bad.mp4", 10)
    with pytest.raises(OutputError, match=r"cannot write .*bad\.mp4: .*[Ee]ncoder"):
        for _ in range(40):
            stream.send(np.zeros((64, 64, 3), np.uint8))
        stream.finish()
    stream.abort()
    assert list(tmp_path.iterdir()) == []


def test_sheet_times_come_from_the_manoeuvre():
    """The interpolating spline passes its middle waypoint (z = 0.4 m) at r_0 = 1.0 s: passing a box centred there is
    within a frame (15 ms) of 1.0 s; the closest approach is the smallest clearance (its first frame where it is 0)."""
    from plir_twin.viz.render import manoeuvre_times

    rec = solve(from_waypoints([(0, 0, 0.15), (0, 0.1, 0.4), (0, 0, 0.6)], interval_times=[1.0, 1.0]))
    t = rec.time_s - rec.time_s[0]
    assert rec.duration_s == pytest.approx(2.0)
    near, far = Box("clamp", (-0.05, 0.15, 0.35), (0.05, 0.25, 0.45)), Box("far", (-0.05, 0.5, 0.05), (0.05, 0.6, 0.15))
    clearance = np.stack([np.abs(t - 0.6) + 0.012, np.full(len(t), 0.3)], axis=1)
    (t0, l0), (t1, l1), (t2, l2), (t3, l3) = manoeuvre_times(rec, [far, near][::-1], clearance)
    assert (t0, l0) == (0.0, "start") and (t3, l3) == (pytest.approx(2.0), "end")
    assert t1 == pytest.approx(0.6, abs=0.0075) and l1 == "closest approach: 1.2 cm to the clamp"
    assert t2 == pytest.approx(1.0, abs=0.015) and l2 == "passing the clamp"
    # the box the robot comes closest to is the one passed; a clearance of 0 over frames 40..60 is touched from frame 40
    clearance = np.stack([np.full(len(t), 0.3), np.where((t >= t[40]) & (t <= t[60]), 0.0, 0.1)], axis=1)
    times = dict((label, v) for v, label in manoeuvre_times(rec, [near, far], clearance))
    assert times["touching the far"] == pytest.approx(t[40]) and times["passing the far"] == pytest.approx(0.0, abs=0.015)
    # no obstacles (or no clearance): mid-trajectory and the trajectory's end
    assert manoeuvre_times(rec) == [(0.0, "start"), (pytest.approx(1.0), "mid-trajectory"), (pytest.approx(2.0), "end of the trajectory"),
                                    (pytest.approx(2.0), "end")]


def test_a_contact_sheet_labels_its_tiles(record, tmp_path):
    from PIL import Image

    plain = np.asarray(Image.open(contact_sheet(record, tmp_path / "a.png", [0.5], width=160, height=120)))
    labelled = np.asarray(Image.open(contact_sheet(record, tmp_path / "b.png", [(0.5, "passing the clamp")], width=160, height=120)))
    assert plain.shape == labelled.shape == (120, 160, 3)
    differs = np.argwhere(np.abs(plain.astype(int) - labelled.astype(int)).sum(axis=2) > 60)
    assert len(differs) > 50 and 15 < differs[:, 0].min() and differs[:, 0].max() < 45  # a second text line under the time


# ------------------------------------------------------------------ issue 30: closest approach, follow camera, z-fighting, the README image
def test_the_closest_approach_marker_is_a_line_between_its_points_with_its_text_beside_it(record):
    from plir_twin.viz.overlay import MARKER_CORE_RGB
    from plir_twin.viz.render import SceneRenderer

    sr = SceneRenderer(record, obstacles=BOX, width=320, height=240)
    try:
        t = record.time_s[len(record.time_s) // 2]
        a, b = np.array([-0.55, 0.0, 0.25]), np.array([-0.55, 0.0, 0.65])  # below the robot, across the side view
        plain, marked = sr.frame(t, "side"), sr.frame(t, "side", marker=(a, b, "12.3 mm"))
        cam = sr.renderer.scene.camera
        core = (marked == MARKER_CORE_RGB).all(axis=-1) & (np.abs(marked.astype(int) - plain).sum(axis=-1) > 60)
        rows, cols = np.nonzero(core)
        (xa, ya), (xb, yb) = (SceneRenderer._pixel(cam, v, plain.shape) for v in (a, b))
        assert abs(ya - yb) < 1e-6 and xb - xa > 50  # a horizontal segment in the image (z is image right)
        on_line = np.abs(rows - ya) <= 4
        assert cols[on_line].min() == pytest.approx(xa, abs=3) and cols[on_line].max() == pytest.approx(xb, abs=3)
        assert len(set(cols[on_line])) > 0.95 * (xb - xa)  # drawn all along, from one end to the other
        ink = (marked < 60).all(axis=-1) & (plain > 60).any(axis=-1)  # the distance's dark text, above the line's middle
        ink[np.abs(np.arange(ink.shape[0]) - ya) <= 8] = False  # less the line's casing
        r_ink, c_ink = np.nonzero(ink)
        assert len(r_ink) > 20 and np.all(r_ink < ya) and abs(np.median(c_ink) - (xa + xb) / 2) < 60
        band = marked[r_ink.min():r_ink.max(), c_ink.min():c_ink.max()]
        assert (band > 200).all(axis=-1).mean() > 0.4  # on its light band
    finally:
        sr.close()


def test_the_overlay_falls_where_the_scene_draws_the_point_in_every_view(record):
    """The dots and the marker are drawn in the image at SceneRenderer._pixel of their points: a sphere MuJoCo draws at
    the same point (perspective side view, orthographic top view) is centred there."""
    import mujoco

    from plir_twin.viz.render import SceneRenderer

    sr = SceneRenderer(record, width=320, height=240)
    try:
        p = np.array([-0.3, 0.05, 0.45])
        for camera in ("side", "top", "oblique"):
            sr.pose(record.time_s[0])
            r = sr.renderer
            r.update_scene(sr.data, camera=camera, scene_option=sr.option)
            plain = r.render().astype(int)
            g = r.scene.geoms[r.scene.ngeom]
            mujoco.mjv_initGeom(g, mujoco.mjtGeom.mjGEOM_SPHERE, np.array([0.015, 0, 0]), p, np.eye(3).ravel(), np.array([0, 1, 0, 1], np.float32))
            r.scene.ngeom += 1
            drawn = r.render().astype(int)
            green = (drawn[..., 1] > drawn[..., 0] + 60) & (drawn[..., 1] > drawn[..., 2] + 60)  # the sphere, not its shadow
            rows, cols = np.nonzero(green & (np.abs(drawn - plain).sum(axis=-1) > 60))
            x, y = SceneRenderer._pixel(r.scene.camera, p, plain.shape)
            assert len(rows) > 10 and abs(cols.mean() - x) < 1.5 and abs(rows.mean() - y) < 1.5, camera
    finally:
        sr.close()


def test_the_contrast_ratio_is_wcag_s():
    from plir_twin.viz.overlay import contrast_ratio, relative_luminance

    assert contrast_ratio((255, 255, 255), (0, 0, 0)) == pytest.approx(21.0)
    assert contrast_ratio((119, 119, 119), (255, 255, 255)) == pytest.approx(4.48, abs=0.005)  # #777 on white, WCAG's example
    assert relative_luminance((255, 0, 0)) == pytest.approx(0.2126) and contrast_ratio((255, 0, 0), (255, 0, 0)) == 1.0


def test_the_distance_s_label_keeps_off_the_waypoints_dots():
    from plir_twin.viz.overlay import WAYPOINT_FILL_RGB, draw_overlay

    grey = np.full((200, 300, 3), 100, np.uint8)
    marker = ((140.0, 100.0), (160.0, 100.0), "29.2 mm")
    alone = draw_overlay(grey, [], marker)
    band = ((alone > 228) & (alone < 250)).all(axis=-1)  # the light band over the grey (the marker's core is 255)
    rows, cols = np.nonzero(band)
    assert rows.max() < 100 and cols.min() > 150  # alone: above and right of the marker's middle
    dot = (int(np.median(cols)), int(np.median(rows)))  # a waypoint where that label would go
    beside = draw_overlay(grey, [dot], marker)
    assert tuple(beside[dot[1], dot[0]]) == WAYPOINT_FILL_RGB  # the dot stays in sight
    moved = np.nonzero((np.abs(beside.astype(int) - alone).sum(axis=-1) > 60))
    assert moved[1].min() < 140  # the label went left of the marker's middle instead


def _grow(mask, px: int):
    """``mask`` dilated by ``px`` pixels (a square neighbourhood)."""
    out = mask.copy()
    for dy in range(-px, px + 1):
        for dx in range(-px, px + 1):
            out |= np.roll(np.roll(mask, dy, axis=0), dx, axis=1)
    return out


def _tones_against(overlaid, raw, changed, clamp):
    """The overlay's two tones (its most common light and dark colour) and, for the clamp's pixels and the background's
    beneath the overlay and 3 px round it, the smallest over those pixels of the better tone's contrast ratio."""
    from plir_twin.viz.overlay import contrast_ratio, relative_luminance

    colours, counts = np.unique(overlaid[changed].reshape(-1, 3), axis=0, return_counts=True)
    light = [(n, tuple(c)) for c, n in zip(colours, counts) if relative_luminance(c) > 0.4]
    dark = [(n, tuple(c)) for c, n in zip(colours, counts) if relative_luminance(c) < 0.1]
    tone_l, tone_d = max(light)[1], max(dark)[1]
    under = _grow(changed, 3)
    worst = {}
    for name, where in (("clamp", under & clamp), ("background", under & ~clamp)):
        px = np.unique(raw[where].reshape(-1, 3), axis=0)
        worst[name] = (int(where.sum()), min(max(contrast_ratio(tone_l, c), contrast_ratio(tone_d, c)) for c in px))
    return tone_l, tone_d, worst


@pytest.mark.parametrize("camera", ["side", "top"])
def test_the_marker_and_the_waypoint_dots_stand_out_from_the_clamp_and_the_background(record, camera):
    """Issue 30: the closest-approach marker and the waypoints' dots read against the red clamp and the background (the
    side view's sky, the top view's floor): measured on a README-sized tile, every pixel of the clamp and of the
    background under and round them has a WCAG contrast ratio of at least 3:1 with one of their two tones, and the two
    tones 3:1 with each other. The marker runs from the clamp's face out over the background; two waypoints lie on the
    clamp's ends."""
    from plir_twin.viz.overlay import contrast_ratio
    from plir_twin.viz.render import SceneRenderer

    width, height = 360, 270  # the README's tile (apps/demo.README_TILE)
    sr, bare = SceneRenderer(record, obstacles=BOX, width=width, height=height), SceneRenderer(record, width=width, height=height)
    try:
        t = record.time_s[0]
        raw = sr.frame(t, camera, trail=False, waypoints=False).astype(int)
        clamp = np.abs(raw - bare.frame(t, camera, trail=False, waypoints=False)).sum(axis=-1) > 30
        a = np.array([-0.025, 0.08, 0.39]) if camera == "side" else np.array([0.04, 0.0, 0.39])  # the box's face seen
        b = a + (np.array([-0.2, 0.0, 0.0]) if camera == "side" else np.array([0.0, 0.2, 0.0]))  # out over the background
        results = {}
        for what, image in (("marker", sr.frame(t, camera, trail=False, waypoints=False, marker=(a, b, ""))),
                            ("dots", sr.frame(t, camera, trail=False))):
            changed = np.abs(image.astype(int) - raw).sum(axis=-1) > 30
            if what == "marker":  # the line and its end dots, not its (empty) label
                rows, cols = np.nonzero(changed)
                (xa, ya), (xb, yb) = (SceneRenderer._pixel(sr.renderer.scene.camera, v, raw.shape) for v in (a, b))
                d = np.array([xb - xa, yb - ya]) / np.hypot(xb - xa, yb - ya)
                rel = np.stack([cols - xa, rows - ya], axis=1)
                along, across = rel @ d, np.abs(rel @ np.array([-d[1], d[0]]))
                keep = (across <= 6) & (along >= -6) & (along <= np.hypot(xb - xa, yb - ya) + 6)
                changed = np.zeros_like(changed)
                changed[rows[keep], cols[keep]] = True
            light, dark, worst = _tones_against(image, raw, changed, clamp)
            results[what] = worst
            assert contrast_ratio(light, dark) >= 3.0, what
            for name, (n, ratio) in worst.items():
                assert n >= 30 and ratio >= 3.0, (what, name, n, ratio)  # on both, and clear of both
    finally:
        sr.close()
        bare.close()


def test_a_caption_wider_than_the_frame_wraps_instead_of_running_off_its_edge(record):
    from plir_twin.viz.render import SceneRenderer

    sr = SceneRenderer(record, width=320, height=240)
    try:
        t = record.time_s[0]
        plain = sr.frame(t, "side", trail=False)
        one, long = sr.frame(t, "side", ["Suspension clamp"], trail=False), sr.frame(
            t, "side", ["Suspension clamp (Section 6.1) (obstacles not drawn: the record holds none; give --scenario FILE)"], trail=False)
        band = lambda im: np.nonzero((np.abs(im.astype(int) - plain).sum(axis=-1) > 40).any(axis=1))[0].max()  # noqa: E731
        assert band(long) > band(one) + 15  # a second line under the first
        assert not (np.abs(long.astype(int) - plain)[:, -4:].sum(axis=-1) > 40).any()  # nothing in the right-hand 4 px
    finally:
        sr.close()


def test_the_top_video_marks_the_closest_approach_frame_by_frame(record, tmp_path):
    """render_pass's ``markers`` (the demo's top video: pipeline.marker_track) draw each frame's marker, and none where
    the function gives None."""
    from plir_twin.viz.render import render_pass

    a, b = np.array([0.0, 0.25, 0.3]), np.array([0.0, 0.25, 0.5])  # beside the line, seen from above
    mid = float(record.time_s[0] + record.time_s[-1]) / 2
    kw = dict(camera="top", fps=5, width=160, height=120)
    plain = read_video(render_pass([(record, BOX, None)], tmp_path / "p.mp4", **kw))
    marked = read_video(render_pass([(record, BOX, None)], tmp_path / "m.mp4", markers=[lambda t: (a, b, "25.0 mm") if t < mid else None], **kw))
    assert plain.shape == marked.shape
    t = record.time_s[0] + np.arange(len(plain)) / 5
    dark = lambda v: ((v < 70).all(axis=-1)).sum(axis=(1, 2))  # noqa: E731  (the casing and the label's text on the light floor)
    extra = dark(marked) - dark(plain)
    assert (extra[t < mid - 0.1] > 40).all() and (np.abs(extra[t > mid + 0.1]) < 10).all()


def test_the_manoeuvre_sheet_marks_its_closest_approach_tile_only(record, tmp_path):
    """pipeline.manoeuvre_sheet (the demo's and the reproductions' contact sheets, the README image): the tile of the
    closest approach carries the marker (its white core) with the distance its label gives; the others none."""
    from types import SimpleNamespace

    from PIL import Image

    from plir_twin.apps.pipeline import manoeuvre_sheet
    from plir_twin.params import Params
    from plir_twin.viz.overlay import MARKER_CASING_RGB, MARKER_CORE_RGB

    run = SimpleNamespace(sim=record, boxes=BOX, scenario=SimpleNamespace(gripper="front"))
    path, times = manoeuvre_sheet(run, tmp_path / "sheet.png", Params(), "test", width=240, height=180)
    sheet = np.asarray(Image.open(path))
    band = sheet.shape[0] - 2 * 180
    tiles = [sheet[band + r * 180: band + (r + 1) * 180, c * 240:(c + 1) * 240] for r in range(2) for c in range(2)]
    # the marker's two tones side by side: its core within 2 px of its casing (a highlight on the robot is white alone)
    cores = [int(((tile == MARKER_CORE_RGB).all(axis=-1) & _grow((tile == MARKER_CASING_RGB).all(axis=-1), 2)).sum()) for tile in tiles]
    close = [k for k, (_, label) in enumerate(times) if label.startswith(("closest approach", "touching"))]
    assert len(close) == 1 and cores[close[0]] > 10
    assert all(n < 3 for k, n in enumerate(cores) if k != close[0]), str(cores)


def test_the_follow_camera_keeps_the_line_horizontal_and_the_floor_below(record):
    from plir_twin.viz.render import FOLLOW_DISTANCE_M, SceneRenderer

    sr = SceneRenderer(record, width=320, height=240)
    try:
        for t in (record.time_s[0], record.time_s[len(record.time_s) // 2]):
            image = sr.frame(t, "follow", trail=False)
            d, m = sr.data, sr.model
            R = d.cam_xmat[m.camera("follow").id].reshape(3, 3)
            assert np.allclose(R[:, 0], [0, 0, 1]) and np.allclose(R[:, 1], [1, 0, 0])  # image right along the line, image up = +x
            gripper = d.xpos[m.body("front_gripper").id]
            assert np.allclose(d.cam_xpos[m.camera("follow").id], [gripper[0] / 2, gripper[1] + FOLLOW_DISTANCE_M, gripper[2]])
            line = (np.abs(image[..., 0].astype(int) - 110) < 40) & (image[..., 2] < 90) & (image[..., 0] > image[..., 2] + 20)
            rows, cols = np.nonzero(line)
            w = image.shape[1]
            left, right = rows[cols < w / 4], rows[cols > 3 * w / 4]  # the line's row at both sides of the image: level
            assert len(left) > 20 and len(right) > 20 and abs(np.median(left) - np.median(right)) <= 2
    finally:
        sr.close()


def test_coincident_visual_faces_are_drawn_apart():
    """The gripper's block and its plate share faces (x = -0.11 m, y = 0.03 m of the body): z-fighting in the videos."""
    import mujoco

    from plir_twin.model.mjcf import build_spec
    from plir_twin.params import Params
    from plir_twin.viz.render import FACE_INSET_M, _inset_coincident_faces

    def shared(m):
        boxes = [g for g in range(m.ngeom) if m.geom_type[g] == mujoco.mjtGeom.mjGEOM_BOX and m.geom_group[g] == 2]
        out = 0
        for i, a in enumerate(boxes):
            for b in boxes[i + 1:]:
                if m.geom_bodyid[a] == m.geom_bodyid[b]:
                    for ax in range(3):
                        for s in (-1, 1):
                            out += abs((m.geom_pos[a][ax] + s * m.geom_size[a][ax]) - (m.geom_pos[b][ax] + s * m.geom_size[b][ax])) < 1e-7
        return out

    m = build_spec(Params(), "front").compile()
    size = m.geom_size.copy()
    assert shared(m) >= 4  # two faces on each gripper
    _inset_coincident_faces(m)
    assert shared(m) == 0
    moved = np.abs(m.geom_size - size)
    assert set(np.round(moved[moved > 0] * 2, 12)) == {FACE_INSET_M} and (moved > 0).sum() == shared(build_spec(Params(), "front").compile())


def test_shadows_come_from_directional_lights_fitted_to_the_robot(record):
    """Issue 30's shadow artefacts: a spot light spreads its shadow map over its whole cone (jagged floor shadows, acne
    on the robot); the drawing model's shadow-casting lights are directional, a quarter dimmer, their map over +-0.6 m.
    The scene file keeps its lights."""
    import mujoco

    from plir_twin.viz.render import SceneRenderer
    from plir_twin.viz.replay import scene_model

    scene = scene_model(record)
    sr = SceneRenderer(record, width=160, height=120)
    try:
        m = sr.model
        casting = [k for k in range(m.nlight) if m.light_castshadow[k]]
        assert casting and all(m.light_type[k] == mujoco.mjtLightType.mjLIGHT_DIRECTIONAL for k in casting)
        assert any(scene.light_type[k] != mujoco.mjtLightType.mjLIGHT_DIRECTIONAL for k in casting)  # what the file has
        np.testing.assert_allclose(m.light_diffuse[casting], 0.75 * scene.light_diffuse[casting])
        assert m.vis.map.shadowclip == pytest.approx(0.6) and scene.vis.map.shadowclip != pytest.approx(0.6)
    finally:
        sr.close()


def test_a_lateral_gap_is_edge_on_from_the_side_and_seen_from_above():
    from plir_twin.apps.pipeline import edge_on

    lateral = (np.array([-0.09, 0.057, 0.278]), np.array([-0.09, 0.05, 0.28]), "7.3 mm")  # mostly across the line (y)
    vertical = (np.array([-0.10, 0.0, 0.3]), np.array([-0.08, 0.002, 0.3]), "20.1 mm")
    assert edge_on(lateral, "side") and not edge_on(lateral, "top")
    assert edge_on(vertical, "top") and not edge_on(vertical, "side") and not edge_on(None, "side")


def test_the_readme_caption_gives_the_numbers_of_its_image():
    """renders/readme/clamp.png and its sidecar come from experiments/readme_image.py (the demo's front manoeuvre); the
    README's caption under the image gives the same instants and the same closest approach (the demo test checks the
    sidecar against a fresh demo's metrics)."""
    import re

    doc = json.loads((ROOT / "renders" / "readme" / "clamp.json").read_text())
    readme = (ROOT / "README.md").read_text()
    caption = next(line for line in readme.splitlines() if "renders/readme/clamp.png" in line)
    times = [f"{f['time_s']:.2f}" for f in doc["contact_sheet"]]
    said = re.search(r"t = ([\d., and]+) s", caption).group(1).replace(" and ", ", ").split(", ")
    assert said == times
    assert f"closest approach {doc['closest_approach_cm']:.1f} cm" in caption and doc["image"] == "clamp.png"
    from PIL import Image

    assert Image.open(ROOT / "renders" / "readme" / "clamp.png").size[0] == 720  # two 360 px tiles a row
