"""Issue 31 (reliability, round two): each row of its table and each "also measured" bullet (but the physics one) as a test.

Every hostile input is refused with a PlirError (exit 2 and one line on the command line) or gives a correct result.

Hostile cases tried here and in tests/test_stability.py, by category (Acceptance: "the count of cases tried and passed").
Counted by hand from the test bodies: one case is one hostile input (or situation) tried on one entry point (a command
or a function); each parametrised case and each input of a loop counts once; a control that shows the good input still
works is not counted. Every case passes (pytest tests/test_reliability.py tests/test_stability.py).

| category | cases | what |
|---|---|---|
| outputs | 47 | a device, FIFO, socket, link or folder at an output (5); simulate --log and render --out into a FIFO (2); every |
| | | command's output option before the work: 2 file options x 1 + 6 folder options x 4 (26); --log FIFO before the |
| | | rollout (1); a SIGKILLed staging folder removed, a live one, a non-PID name and a link kept (4); a commit killed |
| | | between its renames (1); SIGINT mid-run and a re-run (2); a folder not a run's, half a run, under a file (3); |
| | | demo and reproduce into an unwritable folder (2); reproduce interrupted (1) |
| inputs | 34 | TOML 33/3000/5000 deep as scenario, overlay and --dist (9); valid brackets in strings and a 41-part key (2); |
| | | a TOML over 1 MiB (1); zero and 0.5 mm boxes on solve and avoid, 1 mm accepted (4); a near-zero grip, handle and |
| | | cable (3); a truncated and a missing record on load, render, ensemble (4) and view (2); actual logs of 2 frames, |
| | | 3 s gaps, 1.5 s (3); a log outside the trajectory window, no frame after the start (2); reproduce with a 2-frame |
| | | log (1); NaN in a JSON output (1); any JSON writer but the finite one (1); ik at 1e308 m (1) |
| work bounds | 7 | render at 100000 fps, at 100000x100000 px, a raised frame limit (3); spacetime population 1e7, identify 1e8 |
| | | starts, 20000 ensemble samples, and with --max-samples raised (4) |
| API / environment | 27 | Options out of bounds (9) and at its bounds (1); solve of a path, None, a path as params (3); environment |
| | | accessors before reset (3), malformed actions (6), load arguments (4); every new error a PlirError (1) |
| exit statuses | 6 | an all-unstable ensemble (1); a record with NaN angles (1); a speed ratio above stall current, below it, per |
| | | sample (3); automatic mode with the scenario's own waypoints (1) |
| physics | 31 + 516 | ctrlrange of 4 model files (4); Menagerie's noise on 4 files (4); uncapped bristle damping diverges (1); |
| | | bristle-damping numbers (1); 7 zero or small friction overlays on the clamp (7); the narrowed motor bounds |
| | | (6); the geometry and mass corners (4); two in-bound geometry corners the compiler refused, and just inside (4); |
| | | property examples: 208 actuator twins x 60 s, 208 geometry/mass/line twins x 5 s, 100 bristle-damping draws |

In all: 152 named cases (121 here, 31 in test_stability.py) and 516 property examples, all passed.
"""

import json
import os
import re
import socket
import warnings
from pathlib import Path

import numpy as np
import pytest

from plir_twin import budget
from plir_twin.apps.cli import main
from plir_twin.apps.cli.parser import OUTPUTS
from plir_twin.exceptions import LogFormatError, OutputError, ParameterError, PlirError, RecordError, ScenarioError, SimulationError, WorkLimitError
from plir_twin.io import StagedFolder, check_replaceable, read_toml, write_bytes_atomic, write_json_atomic
from plir_twin.params import Params
from plir_twin.scenario import load as load_scenario
from plir_twin.sim.closed_loop import Options
from plir_twin.sim.logs import LabLog
from plir_twin.sim.solver import solve

ROOT = Path(__file__).resolve().parent.parent
SHORT = "experiments/scenarios/ito_trajectory_1.toml"  # 1.9 s, no obstacles
CLAMP = "experiments/scenarios/clamp.toml"


def _cli(capsys, *args):
    rc = main([str(a) for a in args])
    out, err = capsys.readouterr()
    return rc, out, err


def _one_line(err: str) -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert "Traceback" not in err
    return lines[0]


@pytest.fixture
def record(tmp_path):
    """The clamp's ID-model record saved as record.npz (1.418 s)."""
    rec = solve(load_scenario(CLAMP))
    return rec, rec.save(tmp_path / "rec" / "record.npz")


# ------------------------------------------------------------------ row 1: outputs that are not regular files
def test_a_device_fifo_socket_or_link_at_an_output_is_never_replaced(tmp_path):
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    sock_path = tmp_path / "sock"
    sock = socket.socket(socket.AF_UNIX)
    sock.bind(str(sock_path))
    link = tmp_path / "link"
    link.symlink_to(tmp_path / "elsewhere")
    try:
        for path, kind in ((Path("/dev/null"), "a character device"), (fifo, "a FIFO"), (sock_path, "a socket"),
                           (link, "a symbolic link"), (tmp_path, "a folder")):
            with pytest.raises(OutputError, match=re.escape(f"cannot write {path}: it is {kind}")):
                write_bytes_atomic(path, b"x")
        assert Path("/dev/null").is_char_device() and fifo.is_fifo() and sock_path.is_socket() and link.is_symlink()
        assert sorted(p.name for p in tmp_path.iterdir()) == ["fifo", "link", "sock"]  # no temporary file left
    finally:
        sock.close()
    assert check_replaceable(tmp_path / "new.txt") == tmp_path / "new.txt"
    (tmp_path / "file.txt").write_text("old")
    write_bytes_atomic(tmp_path / "file.txt", b"new")
    assert (tmp_path / "file.txt").read_bytes() == b"new"


def test_cli_log_and_render_into_a_fifo_exit_2(capsys, tmp_path, record):
    fifo = tmp_path / "n"
    os.mkfifo(fifo)
    rc, _, err = _cli(capsys, "--params", _holds(tmp_path), "simulate", SHORT, "--log", fifo)
    assert rc == 2 and f"{fifo}: it is a FIFO (named pipe), not a regular file" in _one_line(err)
    rc, _, err = _cli(capsys, "render", record[1], "--out", fifo)
    assert rc == 2 and "it is a FIFO" in _one_line(err)
    assert fifo.is_fifo() and sorted(p.name for p in tmp_path.iterdir()) == ["holds.toml", "n", "rec"]


def _holds(tmp_path) -> Path:
    f = tmp_path / "holds.toml"
    f.write_text("[protocol]\npre_hold = 0.1\npost_hold = 0.1\n")
    return f


# ------------------------------------------------------------------ Goal 1: every output path checked before the work
#: (the command's module and function, its arguments before the output option, the option, a file (None) or a folder's file)
OUTPUT_CASES = [
    ("solve", "cmd_solve", ["solve", SHORT], "--out", "record.npz"),
    ("simulate", "cmd_simulate", ["simulate", SHORT], "--out", "summary.json"),
    ("simulate", "cmd_simulate", ["simulate", SHORT], "--log", None),
    ("optimise", "cmd_optimise", ["optimise", SHORT, "--method", "ito"], "--out", "command.csv"),
    ("ensemble", "cmd_ensemble", ["ensemble", SHORT, "--dist", "models/uncertainty.toml", "--samples", "2"], "--out", "ensemble.json"),
    ("landscape", "cmd_landscape", ["landscape", SHORT, "--grid", "1.0:1.2:0.1"], "--out", "checkpoint.jsonl"),
    ("playback", "cmd_render", ["render", "REC"], "--out", None),
    ("model", "cmd_model_export", ["model", "export"], "--out", "README.md"),
]


def _never_run(monkeypatch, module: str, name: str) -> list:
    """Replace the command function by one that records a call (the work did not start if the list stays empty)."""
    import functools
    import importlib

    mod = importlib.import_module(f"plir_twin.apps.cli.{module}")
    calls = []
    real = getattr(mod, name)
    monkeypatch.setattr(mod, name, functools.wraps(real)(lambda args: calls.append(args) or 0))
    return calls


@pytest.mark.parametrize("module, name, args, option, inner", OUTPUT_CASES, ids=lambda v: v if isinstance(v, str) else None)
def test_every_output_path_is_checked_before_the_work(capsys, tmp_path, monkeypatch, module, name, args, option, inner):
    """A FIFO at the output (a file option), or at a file the folder option would get, and a regular file where a folder
    is asked for: exit 2 with one line naming it, the command never entered, nothing written."""
    calls = _never_run(monkeypatch, module, name)
    args = [str(tmp_path / "record.npz") if a == "REC" else a for a in args]
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    if inner is None:
        cases = [(fifo, f"cannot write {fifo}: it is a FIFO (named pipe)")]
    else:
        (tmp_path / "out").mkdir()
        os.mkfifo(tmp_path / "out" / inner)
        (tmp_path / "plain").write_text("mine\n")
        first = OUTPUTS[name]["out"][0]  # a folder's error names the first file it would get
        cases = [(tmp_path / "out", f"cannot write {tmp_path / 'out' / inner}: it is a FIFO (named pipe)"),
                 (fifo, f"cannot write {fifo / first}: {fifo} is a FIFO (named pipe), not a folder"),
                 (tmp_path / "plain", f"cannot write {tmp_path / 'plain' / first}: {tmp_path / 'plain'} is a file, not a folder"),
                 (tmp_path / "plain" / "sub", f"cannot write {tmp_path / 'plain' / 'sub' / first}: {tmp_path / 'plain'} is not a folder")]
    before = sorted(str(q.relative_to(tmp_path)) for q in tmp_path.rglob("*"))
    for path, message in cases:
        rc, out, err = _cli(capsys, *args, option, path)
        assert rc == 2 and message in _one_line(err) and out == ""
    assert calls == [] and sorted(str(q.relative_to(tmp_path)) for q in tmp_path.rglob("*")) == before
    assert inner is None or (tmp_path / "plain").read_text() == "mine\n"
    rc, _, _ = _cli(capsys, *args, option, tmp_path / "new" / ("file" if inner is None else "dir"))
    assert rc == 0 and len(calls) == 1 and not (tmp_path / "new").exists()  # a new path passes the check, which makes nothing


def test_simulate_log_into_a_fifo_is_refused_before_the_rollout(capsys, tmp_path, monkeypatch):
    """The reproduction of item 1's leftover: no rollout runs (simulate is never called) for a --log FIFO."""
    import plir_twin.sim.closed_loop as closed_loop

    def rollout(*a, **k):
        raise AssertionError("the rollout ran")

    monkeypatch.setattr(closed_loop, "simulate", rollout)
    fifo = tmp_path / "log.csv"
    os.mkfifo(fifo)
    rc, _, err = _cli(capsys, "simulate", SHORT, "--log", fifo)
    assert rc == 2 and _one_line(err) == f"plir: error: cannot write {fifo}: it is a FIFO (named pipe), not a regular file " \
                                         "(only a regular file or a new path is replaced)"


_KILLED_RUN = """
import sys, time
from pathlib import Path
from plir_twin.io import StagedFolder
stage = StagedFolder(sys.argv[1], ("*.mp4", "metrics.json", "report.md"))
(stage.path / "video_side.mp4").write_bytes(b"half a video")
print(stage.path, flush=True)
time.sleep(600)
"""


def _staging_process(out: Path):
    import subprocess
    import sys

    proc = subprocess.Popen([sys.executable, "-c", _KILLED_RUN, str(out)], stdout=subprocess.PIPE, text=True)
    return proc, Path(proc.stdout.readline().strip())


def test_a_sigkilled_runs_staging_folder_is_removed_by_the_next_run(tmp_path):
    """A run killed by SIGKILL cannot discard its staging folder; the next run into the same output removes it, and
    leaves a live run's, a link, another name and the user's own files alone."""
    import signal

    out = tmp_path / "clamp_id"
    _finished_run(out)
    killed, killed_stage = _staging_process(out)
    live, live_stage = _staging_process(out)
    try:
        killed.send_signal(signal.SIGKILL)
        assert killed.wait(timeout=30) == -signal.SIGKILL
        assert killed_stage.is_dir() and (killed_stage / "video_side.mp4").read_bytes() == b"half a video"  # left behind
        assert killed_stage.name.startswith(f".clamp_id.partial-{killed.pid}-")
        (tmp_path / ".clamp_id.partial-notes").mkdir()  # not a staging folder's name (no process id)
        (tmp_path / ".clamp_id.partial-1-link").symlink_to(tmp_path / "clamp_id")  # a link, whatever its name says
        with StagedFolder(out, ("*.mp4", "metrics.json", "report.md")) as stage:
            assert stage.removed == [killed_stage]
            (stage.path / "metrics.json").write_text('{"run": 2}\n')
        assert not killed_stage.exists() and live_stage.is_dir()  # the live run's staging folder is kept
        assert sorted(q.name for q in tmp_path.iterdir()) == sorted(
            ["clamp_id", live_stage.name, ".clamp_id.partial-notes", ".clamp_id.partial-1-link"])
        assert json.loads((out / "metrics.json").read_text()) == {"run": 2} and not (out / "report.md").exists()
    finally:
        live.kill()
        live.wait(timeout=30)
        killed.stdout.close()
        live.stdout.close()


def test_a_commit_killed_between_its_renames_gets_the_previous_run_back(tmp_path):
    """A SIGKILL after the old run was moved aside and before the new one was moved in leaves no folder: the next run
    puts the previous run back (it is whole) and removes the unfinished one."""
    out = tmp_path / "clamp_id"
    _finished_run(out)
    dead, _ = _staging_process(tmp_path / "other")  # a process id that is dead once killed
    dead.kill()
    dead.wait(timeout=30)
    dead.stdout.close()
    aside = tmp_path / f".clamp_id.old-{dead.pid}-abc123"
    aside.mkdir()
    os.replace(out, aside / "run")
    stage = StagedFolder(out, ("*.mp4", "metrics.json", "report.md"))
    assert aside in stage.removed and not aside.exists()
    assert json.loads((out / "metrics.json").read_text()) == {"run": 1} and (out / "video_side.mp4").read_bytes() == b"old video"
    stage.discard()


# ------------------------------------------------------------------ row 8, row 10: staged output folders
def _finished_run(folder: Path) -> None:
    folder.mkdir(parents=True)
    (folder / "metrics.json").write_text('{"run": 1}\n')
    (folder / "report.md").write_text("run 1\n")
    (folder / "video_side.mp4").write_bytes(b"old video")


def test_staged_folder_swaps_a_whole_run_in_or_leaves_the_old_one(tmp_path):
    out = tmp_path / "clamp_id"
    _finished_run(out)
    with pytest.raises(KeyboardInterrupt):
        with StagedFolder(out, ("*.mp4", "metrics.json", "report.md")) as stage:
            (stage.path / "metrics.json").write_text('{"run": 2}\n')  # half of the second run, then SIGINT
            raise KeyboardInterrupt
    assert sorted(p.name for p in tmp_path.iterdir()) == ["clamp_id"]  # nothing partial left beside it
    assert (out / "metrics.json").read_text() == '{"run": 1}\n' and (out / "video_side.mp4").read_bytes() == b"old video"
    with StagedFolder(out, ("*.mp4", "metrics.json", "report.md")) as stage:
        (stage.path / "metrics.json").write_text('{"run": 2}\n')
        (stage.path / "report.md").write_text("run 2\n")
    assert sorted(p.name for p in out.iterdir()) == ["metrics.json", "report.md"]  # the old video is not mixed in
    assert (out / "metrics.json").read_text() == '{"run": 2}\n' and sorted(p.name for p in tmp_path.iterdir()) == ["clamp_id"]
    assert stage.final(stage.path / "report.md") == out / "report.md"


def test_an_output_folder_that_is_not_a_runs_is_refused_before_the_work(tmp_path):
    home = tmp_path / "home"
    home.mkdir()
    (home / "notes.txt").write_text("mine")
    with pytest.raises(OutputError, match=r"home: it holds notes.txt, which is not an output of this run"):
        StagedFolder(home, ("*.png", "metrics.json"))
    partial = tmp_path / "partial"
    partial.mkdir()
    (partial / "a.png").write_bytes(b"png")
    with pytest.raises(OutputError, match="no metrics.json"):
        StagedFolder(partial, ("*.png", "metrics.json"))
    (tmp_path / "file").write_text("x")
    with pytest.raises(OutputError, match=r"cannot write into .*file/out: .*file is not a folder"):
        StagedFolder(tmp_path / "file" / "out", ("*.png",))
    assert (home / "notes.txt").read_text() == "mine" and sorted(p.name for p in tmp_path.iterdir()) == ["file", "home", "partial"]


def test_demo_and_reproduce_refuse_an_unwritable_folder_before_any_work(tmp_path):
    from plir_twin.apps import demo, reproduce

    (tmp_path / "file").write_text("x")
    lines = []
    with pytest.raises(OutputError, match="is not a folder"):
        demo.run(tmp_path / "file" / "demo", log=lines.append)
    with pytest.raises(OutputError, match="is not a folder"):
        reproduce.run("clamp_id", tmp_path / "file" / "clamp_id", log=lines.append)
    assert lines == []  # no planning, no ITO: refused first


def test_reproduce_interrupted_leaves_the_previous_run_whole(tmp_path):
    from plir_twin.apps import reproduce

    out = tmp_path / "clamp_id"
    _finished_run(out)

    def interrupt(line):
        raise KeyboardInterrupt  # SIGINT at the first step of the second run

    with pytest.raises(KeyboardInterrupt):
        reproduce.run("clamp_id", out, log=interrupt)
    assert sorted(p.name for p in out.iterdir()) == ["metrics.json", "report.md", "video_side.mp4"]
    assert (out / "metrics.json").read_text() == '{"run": 1}\n' and sorted(p.name for p in tmp_path.iterdir()) == ["clamp_id"]


# ------------------------------------------------------------------ row 2: bounded TOML
@pytest.mark.parametrize("depth", [33, 3000, 5000])
def test_deep_toml_is_refused_before_parsing(capsys, tmp_path, depth):
    deep = "name = " + "[" * depth + "]" * depth + "\n"
    f = tmp_path / "deep.toml"
    f.write_text(deep)
    rc, _, err = _cli(capsys, "solve", f)
    assert rc == 2 and _one_line(err) == f"plir: error: {f}: line 1: nesting {depth} deep, more than the 32 levels a TOML input may have"
    rc, _, err = _cli(capsys, "--params", f, "solve", SHORT)
    assert rc == 2 and f"nesting {depth} deep" in _one_line(err)
    rc, _, err = _cli(capsys, "ensemble", SHORT, "--dist", f, "--samples", 2)
    assert rc == 2 and f"nesting {depth} deep" in _one_line(err)


def test_toml_within_the_bounds_still_parses(tmp_path):
    f = tmp_path / "ok.toml"
    f.write_text('a = "[[[[[[ # not nesting"  # [[[[\nb = [[1, 2], [3, 4]]\n[c.d]\ne = { f = { g = 1 } }\ns = """\n[[[[[\n"""\n')
    assert read_toml(f, "scenario", ScenarioError) == {"a": "[[[[[[ # not nesting", "b": [[1, 2], [3, 4]],
                                                       "c": {"d": {"e": {"f": {"g": 1}}, "s": "[[[[[\n"}}}
    f.write_text("k" + ".k" * 40 + " = 1\n")
    with pytest.raises(ScenarioError, match="a key of 41 dotted parts"):
        read_toml(f, "scenario", ScenarioError)


def test_a_toml_file_over_a_mebibyte_is_refused_unread(tmp_path):
    f = tmp_path / "big.toml"
    f.write_text("# " + "x" * (1 << 20) + "\n")
    with pytest.raises(ParameterError, match=r"big.toml: overlay file of 1048579 bytes, more than the 1048576 bytes"):
        read_toml(f, "overlay", ParameterError)


# ------------------------------------------------------------------ rows 3, 4: geometry the compiler would refuse
def _scenario(tmp_path, text: str) -> Path:
    f = tmp_path / "s.toml"
    f.write_text('waypoints = [[0.0, 0.0, 0.15], [0.0, 0.1, 0.4], [0.0, 0.0, 0.6]]\n' + text)
    return f


def test_a_zero_thickness_box_is_refused_naming_its_key(capsys, tmp_path):
    f = _scenario(tmp_path, "[[obstacle]]\nmin = [-0.09, -0.05, 0.28]\nmax = [0.04, -0.05, 0.50]\n")
    for cmd in ("solve", "avoid"):
        rc, _, err = _cli(capsys, cmd, f)
        assert rc == 2 and "obstacle[0]: max[1] - min[1] is 0 m on y, less than the 1 mm a box must measure" in _one_line(err)
    f = _scenario(tmp_path, "[[obstacle]]\nmin = [-0.09, -0.05, 0.28]\nmax = [0.04, 0.05, 0.2805]\n")
    with pytest.raises(ScenarioError, match=r"obstacle\[0\]: max\[2\] - min\[2\] is 0.0005 m on z"):
        load_scenario(f)
    f = _scenario(tmp_path, "[[obstacle]]\nmin = [-0.09, -0.05, 0.28]\nmax = [0.04, 0.05, 0.281]\n")
    assert load_scenario(f).obstacles[0].hi[2] == 0.281  # 1 mm is a box


def test_a_near_zero_jumper_grip_is_refused_naming_its_key(capsys, tmp_path, record):
    jumper = '[scene.jumper]\ngrip = [0.31, 0.3100000001]\ncable = [[-0.06, 0.0, 0.34], [-0.25, 0.0, 0.9]]\nradius = 0.0125\n'
    f = _scenario(tmp_path, jumper)
    rc, _, err = _cli(capsys, "render", record[1], "--scenario", f, "--out", tmp_path / "v.mp4")
    assert rc == 2 and "scene.jumper.grip: to - from is 1e-10 m, less than the 1 mm a grip must measure" in _one_line(err)
    f = _scenario(tmp_path, jumper.replace("0.3100000001", "0.45").replace("[-0.06, 0.0, 0.34]", "[0.0, 0.0, 0.34]"))
    with pytest.raises(ScenarioError, match=r"scene.jumper.cable\[0\]: must be >= 0.001 m from the grip"):
        load_scenario(f)  # the handle from the line to the cable's end would have no length
    f = _scenario(tmp_path, jumper.replace("0.3100000001", "0.45").replace("[-0.25, 0.0, 0.9]", "[-0.0605, 0.0, 0.34]"))
    with pytest.raises(ScenarioError, match=r"scene.jumper.cable\[1\]: 0.0005 m from cable\[0\]"):
        load_scenario(f)


# ------------------------------------------------------------------ row 5: truncated records; non-finite records
def test_a_truncated_record_exits_2_naming_the_file(capsys, tmp_path, record):
    t = tmp_path / "t.npz"
    t.write_bytes(record[1].read_bytes()[:20000])
    with pytest.raises(RecordError, match=r"t.npz: not a record written by plir solve/simulate/optimise --out \(BadZipFile\)"):
        type(record[0]).load(t)
    rc, _, err = _cli(capsys, "render", t, "--out", tmp_path / "v.mp4")
    assert rc == 2 and f"{t}: not a record written by plir solve/simulate/optimise --out (BadZipFile)" in _one_line(err)
    rc, _, err = _cli(capsys, "ensemble", t, "--dist", "models/uncertainty.toml", "--samples", 2)
    assert rc == 2 and f"{t}: not a record written by plir solve/simulate/optimise --out (BadZipFile)" in _one_line(err)
    with pytest.raises(RecordError, match=r"absent.npz: not a record written by plir solve/simulate/optimise --out \(FileNotFoundError\)"):
        type(record[0]).load(tmp_path / "absent.npz")
    assert not (tmp_path / "v.mp4").exists()


def test_view_reads_records_through_the_records_own_error(tmp_path, record):
    """Item 4: apps/view.py's load wrapper (OSError, EOFError, ValueError, KeyError, TypeError -> UsageError) was dead,
    since TrajectoryRecord.load turns each of those into a RecordError; removed, and view gives the RecordError."""
    from plir_twin.apps.view import load_replay

    t = tmp_path / "t.npz"
    t.write_bytes(record[1].read_bytes()[:20000])
    for path, cause in ((t, "BadZipFile"), (tmp_path / "absent.npz", "FileNotFoundError")):
        with pytest.raises(RecordError, match=re.escape(f"{path}: not a record written by plir solve/simulate/optimise --out ({cause})")):
            load_replay(str(path), None)
    rec, boxes = load_replay(str(record[1]), None)
    assert rec.duration_s == pytest.approx(record[0].duration_s) and boxes == ()
    assert "except (OSError" not in (ROOT / "plir_twin/apps/view.py").read_text()


def test_a_record_with_nan_angles_is_refused_by_render(capsys, tmp_path, record):
    from dataclasses import replace

    rec = record[0]
    theta = rec.theta.copy()
    theta[40, 2] = np.nan
    bad = replace(rec, theta=theta).save(tmp_path / "nan.npz")
    rc, _, err = _cli(capsys, "render", bad, "--out", tmp_path / "v.mp4")
    assert rc == 2 and f"theta is not finite at frame 40 (t = {rec.time_s[40]:.3f} s)" in _one_line(err)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["nan.npz", "rec"]


# ------------------------------------------------------------------ rows 6, 7: actual logs
def _log(times) -> LabLog:
    t = np.asarray(times, float)
    z = np.zeros((len(t), 4))
    return LabLog(time_s=t, joints=("gripper", "rear_arm", "core", "front_arm"), cmd_rad=z, meas_rad=z, current_A=z,
                  battery_current_A=np.zeros(len(t)), source="test", path="two.csv")


@pytest.mark.parametrize("times, message", [
    ([0.0, 0.015], "two.csv: 2 frame(s): an actual log needs the frames of a whole manoeuvre"),
    ([0.0, 3.0, 6.0], "two.csv: frames 3 s apart, more than the 0.1 s an actual log may have"),
    (np.arange(100) * 0.015, "two.csv: spans 1.485 s, less than the 3 s of the lab protocol's holds"),
])
def test_an_actual_log_that_cannot_be_a_run_is_refused(times, message):
    from plir_twin.sim.labstandin import check_actual_log

    with pytest.raises(LogFormatError, match=re.escape(message)):
        check_actual_log(_log(times))


def test_an_actual_log_must_cover_the_trajectory_window():
    from plir_twin.sim.labstandin import breakaway_lag_s, check_actual_log, record_from_log

    log = _log(np.arange(300) * 0.015)  # 0 .. 4.485 s
    assert check_actual_log(log, (1.0, 2.8)) is log
    assert check_actual_log(log, (4.0, 6.0)) is log  # a log of another duration may stand as "actual"
    with pytest.raises(LogFormatError, match=r"2 frame\(s\) inside the trajectory window 4.460..6.000 s of the simulated run \(the log "
                                             r"covers 0.000..4.485 s\)"):
        check_actual_log(log, (4.46, 6.0))
    assert breakaway_lag_s(record_from_log(log), 10.0) == [None] * 4  # no frame after the start: no IndexError


def test_reproduce_refuses_a_two_frame_log_before_the_work(capsys, tmp_path):
    log = _log([0.0, 0.015])
    f = log.write(tmp_path / "two.csv")
    lines = []
    from plir_twin.apps import reproduce

    with pytest.raises(LogFormatError, match="2 frame"):
        reproduce.run("clamp_id", tmp_path / "out", actual=f, log=lines.append)
    assert lines == [] and not (tmp_path / "out").exists() and sorted(p.name for p in tmp_path.iterdir()) == ["two.csv"]


# ------------------------------------------------------------------ row 7: no NaN in any JSON
def test_json_outputs_refuse_nan_naming_the_key(tmp_path):
    from plir_twin.apps.pipeline import write_results

    with pytest.raises(OutputError, match=r"metrics.json: 'twin.lab_checks.actual.current.median_A' is nan"):
        write_results(tmp_path, {"twin": {"lab_checks": {"actual": {"current": {"median_A": float("nan")}}}}}, "report", [], 0.0)
    assert list(tmp_path.iterdir()) == []
    assert json.loads(write_json_atomic(tmp_path / "a.json", {"x": 1.5}).read_text()) == {"x": 1.5}


def test_no_json_is_written_but_through_the_finite_writer():
    """Every json.dump(s) in plir_twin/ outside io.py is a hash of the document (never written to a file)."""
    offenders = []
    for path in sorted((ROOT / "plir_twin").rglob("*.py")):
        if path.name == "io.py" and path.parent.name == "plir_twin":
            continue
        for n, line in enumerate(path.read_text().splitlines(), 1):
            if re.search(r"\bjson\.dumps?\(", line) and "hashlib" not in line:
                offenders.append(f"{path.relative_to(ROOT)}:{n}: {line.strip()}")
    assert offenders == []


# ------------------------------------------------------------------ row 11, 12: work bounds and sizes
def test_render_frames_and_size_are_bounded_before_the_file(capsys, tmp_path, record):
    out = tmp_path / "v.mp4"
    rc, _, err = _cli(capsys, "render", record[1], "--fps", 100000, "--out", out)
    assert rc == 2 and "would need 1.418e+05 frames, more than the limit of 2e+04 (raise it with --max-render-frames N" in _one_line(err)
    rc, _, err = _cli(capsys, "render", record[1], "--size", "100000x100000", "--out", out)
    line = _one_line(err)
    assert rc == 2 and "100000x100000 px is larger than the off-screen framebuffer of 1920x1080 px" in line and "EGL" not in line
    assert sorted(p.name for p in tmp_path.iterdir()) == ["rec"]  # no .v.*.mp4 left
    with budget.raised(render_frames=10):
        with pytest.raises(WorkLimitError, match="would need 44 frames"):
            budget.check_render(44, 640, 480)
    budget.check_render(44, 1920, 1080)


def test_spacetime_identify_and_ensemble_counts_are_bounded_before_the_work():
    from plir_twin.identify.fit import identify_multistart
    from plir_twin.optimise import ensemble, spacetime

    with pytest.raises(WorkLimitError, match=r"would need 4e\+07 rollouts \(population 10000000 x 1 generations, population doubled"):
        spacetime.optimise(load_scenario(CLAMP), "id", population=10_000_000, max_generations=1)
    with pytest.raises(WorkLimitError, match=r"--starts 100000000 would need 1e\+08 starts, more than the limit of 1000"):
        identify_multistart([], ["core.backlash"], starts=100_000_000)
    with pytest.raises(WorkLimitError, match=r"--samples 20000 would need 2e\+04 samples.*--max-samples"):
        ensemble.check_samples(20_000)
    with budget.raised(samples=20_000):
        assert ensemble.check_samples(20_000) == 20_000


def test_ik_of_a_huge_target_is_one_line_without_a_warning(capsys):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        rc, _, err = _cli(capsys, "ik", "1e308", "0", "0.4")
    assert rc == 2 and "more than 10 m from the attached gripper on an axis: out of the robot's reach" in _one_line(err)


# ------------------------------------------------------------------ library and environment arguments
@pytest.mark.parametrize("kwargs, message", [
    ({"pre_hold_s": -1.0}, "Options.pre_hold_s: a hold is a finite number of seconds >= 0, got -1.0"),
    ({"post_hold_s": 61.0}, "Options.post_hold_s: a hold of 61 s, more than the 60 s limit"),
    ({"pre_hold_s": 1e9}, "a hold of 1e+09 s"),
    ({"pre_hold_s": float("nan")}, "got nan"),
    ({"faults": 2.0}, "Options.faults must be a probability in [0, 1], got 2.0"),
    ({"faults": float("nan")}, "Options.faults must be a probability"),
    ({"seed": float("nan")}, "Options.seed must be a whole number >= 0"),
    ({"seed": -1}, "Options.seed must be a whole number >= 0, got -1"),
    ({"ideal_sensors": "no"}, "Options.ideal_sensors must be True or False"),
])
def test_options_validate_in_their_constructor(kwargs, message):
    with pytest.raises(SimulationError, match=re.escape(message)):
        Options(**kwargs)


def test_options_within_bounds_are_kept():
    o = Options(seed=3, faults=1.0, pre_hold_s=0.0, post_hold_s=60.0)
    assert (o.seed, o.faults, o.pre_hold_s, o.post_hold_s) == (3, 1.0, 0.0, 60.0)


def test_solve_takes_a_path_and_refuses_what_is_not_a_scenario():
    assert round(solve(CLAMP).charge_C, 3) == 4.611  # as the README's solve(load(...))
    with pytest.raises(ScenarioError, match="solve: scenario must be a Scenario or the path of a scenario file, got NoneType"):
        solve(None)
    with pytest.raises(ParameterError, match="solve: params must be a Twin, a Params or None, got str"):
        solve(load_scenario(CLAMP), "models/calibrated_thesis.toml")


@pytest.fixture(scope="module")
def environment():
    from plir_twin import env

    return env.load(SHORT, pre_hold_s=0.1, post_hold_s=0.1)


def test_environment_accessors_before_reset_say_so(environment):
    task = environment.task
    for call, name in ((task.history, "history()"), (task.charge_C, "charge_C()"), (lambda: task.episode_record(environment.physics), "episode_record()")):
        with pytest.raises(SimulationError, match=re.escape(f"{name}: no episode yet: call the environment's reset() first")):
            call()


@pytest.mark.parametrize("action, message", [
    (np.zeros(3), "action must have shape (4,) (one value per joint), got shape (3,)"),
    (np.zeros((2, 2)), "got shape (2, 2)"),
    (0.1, "got shape ()"),
    (None, "got None"),
    ("abcd", "action must be an array of 4 numbers"),
    ([0.0, np.nan, 0.0, 0.0], "action must be finite"),
])
def test_environment_step_refuses_a_malformed_action(environment, action, message):
    environment.reset()
    with pytest.raises(ParameterError, match=re.escape(message)):
        environment.step(action)
    ts = environment.step(environment.task.reference[1, 0])  # the same episode goes on with a good action
    assert ts.observation["angles"].shape == (4,) and environment.task.frame == 1


@pytest.mark.parametrize("kwargs, message", [
    ({"pre_hold_s": 1e9}, "pre_hold_s: a hold of 1e+09 s, more than the 60 s limit"),
    ({"post_hold_s": -1}, "post_hold_s: a hold is a finite number of seconds >= 0, got -1"),
    ({"seed": float("nan")}, "seed must be a whole number >= 0 (or None), got nan"),
    ({"faults": None}, "faults must be a probability in [0, 1], got None"),
])
def test_environment_load_refuses_bad_arguments_before_any_work(kwargs, message):
    from plir_twin import env

    with pytest.raises(ParameterError, match=re.escape(message)):
        env.load(SHORT, **kwargs)


# ------------------------------------------------------------------ results that are not results
def test_an_all_unstable_ensemble_is_not_successful(tmp_path):
    from plir_twin.optimise import distribution, ensemble

    f = tmp_path / "all.toml"
    # the lightest rotor on the stiffest motor the bounds allow, at the 5 ms step (tests/test_ensemble.py's unstable twins)
    f.write_text("[actuator.front_arm]\narmature = { mean = 2e-6, sd = 0 }\n")
    p = Params().with_overlay(_holds(tmp_path)).replace({"simulation.timestep": 0.005, "front_arm.motor_constant": 0.04,
                                                          "front_arm.resistance": 0.5})
    r = ensemble.run(solve(load_scenario(SHORT), p).command, distribution.read(f), 2, seed=0, params=p)
    s = r.summary()
    assert s["unstable"] == 2 and s["success"] is False and r.success is False
    assert s["reason"] == "ensemble: all 2 perturbed twins went unstable, so no charge, limit or clearance statistic exists " \
                          "(the distribution reaches parameters the twin cannot run)"


def _trajectory1_at(tmp_path, r: float) -> Path:
    f = tmp_path / f"t1_{r}.toml"
    f.write_text((ROOT / SHORT).read_text().replace("interval_times = [1.3, 0.6]", f"interval_times = [{r}, {r}]"))
    return f


def test_a_speed_ratio_above_stall_current_is_reported_as_such(capsys, tmp_path):
    """Goal item 6: trajectory 1 in 2 x 0.07 s on the ID model draws more than the stall current V_max / R on a moving
    joint, where eq. 2.21's speed limit is negative: the JSON flags it (the ratio read 2.6e9 from a 1e-9 floor) and the
    text says so; J^P's penalty (from the scaling factors, eq. 4.3) is what it was (1509.387 C measured before)."""
    f = _trajectory1_at(tmp_path, 0.07)
    rc, out, _ = _cli(capsys, "solve", f, "--json")
    d = json.loads(out)
    rec = solve(load_scenario(f))
    p = Params()
    stall_A = np.array([p[f"{j}.supply_voltage"] / p[f"{j}.resistance"] for j in rec.joints])
    above = (rec.current > stall_A) & (np.abs(rec.theta_dot) > 0)
    assert rc == 0 and above.sum() >= 1  # the reproduction: a moving joint above its stall current
    assert d["speed_above_stall_current"] is True and d["limit_ratio"]["speed"] == 1e6  # the documented cap, not 2.6e9
    assert d["limit_ratio"]["torque"] == pytest.approx(5.7747, abs=1e-4) and d["binding_limit"] == "speed"
    assert 1.0 < d["scaling_factors"]["speed"] < 10.0  # the speed's time-scaling factor is finite: 8.909
    pen = {k: (max(d["scaling_factors"][k], 1.0) - 1.0) * c for k, c in (("torque", 160.0), ("speed", 160.0), ("current", 10.0))}
    assert d["charge_penalised_C"] == pytest.approx(d["charge_C"] + sum(pen.values()), rel=1e-12)
    assert d["charge_penalised_C"] == pytest.approx(1509.387, abs=1e-3)
    rc, out, _ = _cli(capsys, "solve", f)
    line = next(s for s in out.splitlines() if "limit ratios" in s)
    assert line == "  limit ratios: torque 5.775, speed above stall current, current 1.981; broken: torque, speed, current; binding: speed"


def test_a_speed_ratio_below_stall_current_is_still_a_ratio(capsys, tmp_path):
    """An ordinary broken speed limit (2 x 0.3 s) keeps its ratio |omega| / b, its text and its J^P."""
    rc, out, _ = _cli(capsys, "solve", _trajectory1_at(tmp_path, 0.3), "--json")
    d = json.loads(out)
    assert rc == 0 and d["speed_above_stall_current"] is False
    assert d["limit_ratio"]["speed"] == pytest.approx(2.12521, abs=1e-5) and d["charge_penalised_C"] == pytest.approx(181.3695, abs=1e-4)
    rc, out, _ = _cli(capsys, "solve", _trajectory1_at(tmp_path, 0.3))
    assert "limit ratios: torque 0.535, speed 2.125, current 0.319; broken: speed; binding: speed" in out


def test_speed_ratios_per_sample_at_and_above_stall():
    """sim/dynamics.speed_ratios: |omega| / b below stall, the cap where b <= 0 while moving or b < 0 at rest."""
    from plir_twin.sim.dynamics import SPEED_RATIO_ABOVE_STALL, above_stall_current, speed_ratios

    r = speed_ratios(np.array([1.0, 2.0, 0.0, 0.0, 1.0, 0.0, 1e-3]), np.array([2.0, 1.0, 1.0, -0.5, 0.0, 0.0, 1e-12]))
    assert r.tolist() == [0.5, 2.0, 0.0, SPEED_RATIO_ABOVE_STALL, SPEED_RATIO_ABOVE_STALL, 0.0, SPEED_RATIO_ABOVE_STALL]
    assert above_stall_current({"speed": 1e6}) and not above_stall_current({"speed": 999999.0})


def test_automatic_mode_with_own_waypoints_is_refused_naming_the_keys(capsys, tmp_path):
    f = tmp_path / "auto.toml"
    f.write_text('waypoints = [[0.0, 0.0, 0.15], [0.0, 0.0, 0.6]]\ninterval_times = [1.0]\n[[obstacle]]\nname = "vibration damper"\n'
                 '[avoidance]\nmode = "automatic"\n')
    rc, _, err = _cli(capsys, "avoid", f)
    assert rc == 2 and _one_line(err) == (
        f"plir: error: {f}: waypoints and interval_times: avoidance.mode = \"automatic\" plans its own waypoints and ignores these; "
        "remove them, or use mode = \"manual\" (which keeps the first and last waypoints)")


def test_every_new_error_is_a_plir_error():
    assert all(issubclass(e, PlirError) for e in (RecordError, WorkLimitError, OutputError, LogFormatError))
