"""Landscapes: the grid, the checkpoint that survives SIGKILL, local workers and a real Dask cluster."""

import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
from conftest import ROOT, RecordingProgress

from plir_twin.exceptions import SweepError
from plir_twin.optimise.sweep import SweepSpec, parse_grid, run, spec_from
from plir_twin.params import Params
from plir_twin.scenario import from_waypoints
from plir_twin.sim.evaluator import IDModelEvaluator

TRAJ1 = from_waypoints([(0, 0, 0.15), (0, 0.1, 0.4), (0, 0, 0.6)], name="traj 1")


def test_grid_parsing_and_points():
    assert parse_grid("0.1:4:0.1") == (0.1, 4.0, 0.1)
    spec = SweepSpec(TRAJ1, "ito", "id", (0.1, 4.0, 0.1), Params())
    assert spec.points().shape == (1600, 2)  # Section 4.2.1's 40 x 40 grid
    tro = SweepSpec(TRAJ1, "tro", "id", (0.015, 0.085, 0.001), Params())
    assert tro.points().shape == (71, 1) and tro.points()[0, 0] == 0.015 and tro.points()[-1, 0] == 0.085
    for bad, msg in (("1:2", "START:STOP:STEP"), ("a:b:c", "three numbers"), ("1:0:0.1", "empty"), ("0:1:0", "step must be > 0")):
        with pytest.raises(SweepError, match=msg):
            parse_grid(bad)
    with pytest.raises(SweepError, match="outside"):
        spec_from(TRAJ1, "tro", "id", "0.0:0.2:0.01").validate()


def test_local_landscape_matches_direct_evaluation(tmp_path):
    from plir_twin.optimise.intervals import Objective

    spec = spec_from(TRAJ1, "tro", "id", "0.03:0.08:0.01")
    result = run(spec, tmp_path / "a", workers=2, chunk=2)
    obj = Objective(TRAJ1, "tro", IDModelEvaluator())
    direct = [obj([x]) for x in (0.03, 0.04, 0.05, 0.06, 0.07, 0.08)]
    np.testing.assert_allclose(result["values"], direct, rtol=1e-12)
    assert result["global_min"]["charge_C"] == pytest.approx(min(direct))
    assert json.loads((tmp_path / "a" / "landscape.json").read_text())["values"] == result["values"]


def test_landscape_reports_the_points_it_computes_and_the_best_cost(tmp_path):
    spec = spec_from(TRAJ1, "tro", "id", "0.03:0.08:0.01")
    progress = RecordingProgress()
    result = run(spec, tmp_path / "p", workers=1, chunk=2, progress=progress)
    [t] = progress.tasks
    assert (t["total"], t["done"], t["updates"], t["desc"], t["closed"]) == (6, 6, 3, "landscape points", True)
    assert t["postfix"] == {"best_cost_C": result["global_min"]["cost_C"]}
    progress = RecordingProgress()
    again = run(spec, tmp_path / "p", workers=1, resume=True, progress=progress)  # all from the checkpoint
    assert again["values"] == result["values"]
    assert progress.tasks == [{"total": 0, "desc": "landscape points (6 from the checkpoint)", "done": 0, "updates": 0,
                               "postfix": {}, "closed": True}]


def _start(out, extra=()):
    cmd = [sys.executable, "-m", "plir_twin", "landscape", "experiments/scenarios/tro_trajectory_1.toml", "--method", "ito",
           "--model", "id", "--grid", "0.2:1.4:0.1", "--workers", "1", "--chunk", "1", "--out", str(out), *extra]
    return subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def test_sigkill_and_resume_lose_nothing_and_recompute_nothing(tmp_path):
    full = tmp_path / "full"
    proc = _start(full, ["--json"])
    out, err = proc.communicate(timeout=300)
    assert proc.returncode == 0, err
    reference = json.loads(out)

    part = tmp_path / "part"
    proc = _start(part)
    ck = part / "checkpoint.jsonl"
    deadline = time.time() + 120
    while time.time() < deadline:
        if ck.exists() and len(ck.read_text().splitlines()) > 40:
            break
        time.sleep(0.05)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    done_before = len([line for line in ck.read_text().splitlines()[1:] if line.strip()])
    assert 0 < done_before < 169 and not (part / "landscape.json").exists()

    proc = _start(part, ["--json"])  # without --resume the checkpoint is not touched
    _, err = proc.communicate(timeout=300)
    assert proc.returncode == 2 and "--resume" in err

    proc = _start(part, ["--resume", "--json"])
    out, err = proc.communicate(timeout=300)
    assert proc.returncode == 0, err
    resumed = json.loads(out)
    assert resumed["values"] == reference["values"] and resumed["points"] == reference["points"]
    assert resumed["reused"] >= done_before - 1  # at most the line cut by the kill is redone
    assert resumed["computed"] == len(reference["points"]) - resumed["reused"]


def test_dask_local_cluster(tmp_path):
    from distributed import LocalCluster

    spec = spec_from(TRAJ1, "tro", "id", "0.03:0.08:0.01")
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        result = run(spec, tmp_path / "d", scheduler=cluster.scheduler_address, chunk=2)
    local = run(spec, tmp_path / "l", workers=1)
    assert result["values"] == local["values"] and result["scheduler"]


def test_closed_loop_landscape_batches(tmp_path):
    spec = spec_from(TRAJ1, "ito", "full", "0.9:1.3:0.2")
    result = run(spec, tmp_path / "f", workers=1, chunk=9)
    assert len(result["values"]) == 9 and all(v is not None for v in result["values"])
    id_result = run(spec_from(TRAJ1, "ito", "id", "0.9:1.3:0.2"), tmp_path / "i", workers=1)
    assert min(result["charge_C"]) > min(id_result["charge_C"])


@pytest.fixture
def no_distributed(monkeypatch):
    """Dask's distributed package as if it were not installed (it is the optional [dask] extra): a None entry in
    sys.modules makes ``import distributed`` raise ImportError."""
    for name in [m for m in sys.modules if m == "distributed" or m.startswith("distributed.")]:
        monkeypatch.delitem(sys.modules, name)
    monkeypatch.setitem(sys.modules, "distributed", None)
    with pytest.raises(ImportError):
        import distributed  # noqa: F401


MISSING_DASK = "a Dask scheduler (--scheduler) needs Dask's 'distributed' package, which is not installed: pip install 'plir-twin[dask]'"


def test_a_scheduler_without_distributed_is_one_line_exit_2(no_distributed, tmp_path, capsys):
    from plir_twin.apps.cli import main
    from plir_twin.optimise.sweep import map_tasks

    rc = main(["landscape", "experiments/scenarios/tro_trajectory_1.toml", "--grid", "0.5:0.7:0.1", "--scheduler", "tcp://127.0.0.1:8786",
               "--out", str(tmp_path / "l")])
    err = capsys.readouterr().err
    assert rc == 2 and err.strip() == f"plir: error: {MISSING_DASK}" and not (tmp_path / "l").exists()
    log = tmp_path / "log.csv"  # a real log: identify's --scheduler is refused before the logs are read, but not instead of them
    assert main(["simulate", "experiments/scenarios/tro_trajectory_1.toml", "--log", str(log)]) == 0
    capsys.readouterr()
    rc = main(["identify", str(log), "--fit", "core.backlash", "--starts", "2", "--scheduler", "tcp://127.0.0.1:8786",
               "--out", str(tmp_path / "i")])
    err = capsys.readouterr().err
    assert rc == 2 and err.strip() == f"plir: error: {MISSING_DASK}" and not (tmp_path / "i").exists()
    with pytest.raises(SweepError) as exc:  # the library's entry points: a sweep and the executor of multi-start fits
        run(SweepSpec(TRAJ1, "tro", "id", (0.03, 0.05, 0.01), Params()), tmp_path / "r", scheduler="tcp://127.0.0.1:8786")
    assert str(exc.value) == MISSING_DASK and not (tmp_path / "r").exists()
    with pytest.raises(SweepError, match=r"pip install 'plir-twin\[dask\]'"):
        list(map_tasks(abs, [(-1,), (-2,)], scheduler="tcp://127.0.0.1:8786"))
    assert [r for _, r in map_tasks(abs, [(-1,), (-2,)], workers=1)] == [1, 2]  # without a scheduler nothing needs it


def test_bad_landscape_input_exits_2(plir, tmp_path):
    rc, out, err = plir("landscape", "experiments/scenarios/tro_trajectory_1.toml", "--method", "tro", "--grid", "0.05:0.2:0.01", "--out", tmp_path / "x")
    assert rc == 2 and "outside" in err and len(err.strip().splitlines()) == 1
    rc, out, err = plir("landscape", "experiments/scenarios/tro_trajectory_1.toml", "--grid", "1:0.5:0.1", "--out", tmp_path / "y")
    assert rc == 2 and "empty" in err
    rc, out, err = plir("landscape", "experiments/scenarios/tro_trajectory_1.toml", "--grid", "0.5:0.7:0.1", "--scheduler", "tcp://127.0.0.1:9",
                        "--out", tmp_path / "z")
    assert rc == 2 and "cannot reach the Dask scheduler" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "z").exists()  # refused before anything is written: nothing blocks the next run


@pytest.mark.parametrize("args, fragment", [
    (["--scheduler", "notanaddress"], "--scheduler must be a Dask scheduler address"),
    (["--scheduler", "tcp://host:99999"], "--scheduler must be a Dask scheduler address"),
    (["--chunk", "-1"], "--chunk must be >= 1, got -1"),
    (["--chunk", "0"], "--chunk must be >= 1"),
    (["--workers", "0"], "--workers must be >= 1"),
    (["--grid", "0.1:1:1e-9"], "needs 810,000,001,800,000,001 points (900,000,001 per axis, 2 axes), above the limit of 100,000"),
    (["--grid", "0.1:1:1e-320"], "needs"),
    (["--grid", "0.1:4:0.005", "--max-points", "1000"], "needs 609,961 points"),
])
def test_landscape_arguments_are_refused_before_anything_is_written(plir, tmp_path, args, fragment):
    rc, out, err = plir("landscape", "experiments/scenarios/tro_trajectory_1.toml", "--out", tmp_path / "o", *args)
    assert rc == 2 and fragment in err and len(err.strip().splitlines()) == 1 and out == "", err
    assert not (tmp_path / "o").exists()


def test_the_point_limit_can_be_raised_and_matches_the_command_line():
    from plir_twin.apps import cli
    from plir_twin.optimise import sweep

    assert cli.MAX_GRID_POINTS == sweep.MAX_POINTS
    spec = spec_from(TRAJ1, "ito", "id", "0.1:4:0.01")  # 391 x 391 = 152,881 points
    with pytest.raises(SweepError, match="152,881 points"):
        spec.validate()
    spec.check_size(200_000)


# ----------------------------------------------------------------------------- checkpoints that defend themselves

SPEC = spec_from(TRAJ1, "tro", "id", "0.03:0.08:0.01")  # 6 points


@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    """A finished 6-point sweep: its folder, result and checkpoint text."""
    out = tmp_path_factory.mktemp("finished")
    result = run(SPEC, out, workers=1, chunk=2)
    return out, result, (out / "checkpoint.jsonl").read_text()


def _copy(finished, tmp_path, extra_lines=(), edit=None):
    out, _, text = finished
    lines = text.splitlines()
    if edit:
        edit(lines)
    folder = tmp_path / "ck"
    folder.mkdir()
    (folder / "checkpoint.jsonl").write_text("\n".join([*lines, *extra_lines]) + "\n")
    return folder


def _sealed(rec):
    from plir_twin.optimise.sweep import checksum

    rec = dict(rec)
    rec["sum"] = checksum(rec)
    return json.dumps(rec)


def test_every_checkpoint_line_carries_its_fingerprint_and_checksum(finished):
    from plir_twin.optimise.sweep import CHECKPOINT_FORMAT, checksum

    _, result, text = finished
    head, *points = [json.loads(line) for line in text.splitlines()]
    assert head["format"] == CHECKPOINT_FORMAT and head["fingerprint"] == SPEC.fingerprint() and head["points"] == 6
    assert len(points) == 6 and all(p["fp"] == SPEC.fingerprint() and p["sum"] == checksum(p) for p in points)
    assert result["checkpoint"] == {"rejected": 0, "reasons": {}, "duplicates": 0, "rejected_file": None} and result["failed"] == 0


def test_tampered_and_foreign_lines_are_rejected_reported_and_recomputed(finished, tmp_path):
    _, reference, text = finished
    first = json.loads(text.splitlines()[1])
    fp = SPEC.fingerprint()

    def edit(lines):
        faked = json.loads(lines[1])
        faked["cost_C"] = -5.0  # a faked cost: its checksum no longer matches
        lines[1] = json.dumps(faked)
        nan = json.loads(lines[2])
        nan["cost_C"] = float("nan")
        lines[2] = json.dumps(nan)

    bad = [
        '{"x": [0.05]}', "{}", "null", "[1, 2]", '{"x": "abc"}', "not json at all", '{"x": [0.05], "cost_C": 1e400}',
        _sealed({**first, "cost_C": -5.0}),  # a fake that even recomputed its checksum: an absurd (negative) charge
        _sealed({**first, "fp": "0123456789abcdef"}),  # another sweep's line
        _sealed({**first, "x": [0.035], "fp": fp}),  # off the grid
        _sealed({"x": [0.05], "fp": fp}),  # a point without numbers
        "[" * 100_000,  # nesting beyond the parser's recursion
        "1" * 5000,  # an integer of more digits than Python converts
        text.splitlines()[3],  # a duplicate of a good line
    ]
    folder = _copy(finished, tmp_path, bad, edit)
    warnings = []
    result = run(SPEC, folder, workers=1, resume=True, log=warnings.append)
    assert result["values"] == reference["values"] and result["global_min"] == reference["global_min"]
    assert result["computed"] == 2 and result["reused"] == 4  # the two edited points are recomputed
    ck = result["checkpoint"]
    assert ck["rejected"] == 2 + len(bad) - 1 and ck["duplicates"] == 1
    assert ck["reasons"]["checksum does not match the line"] == 1 and ck["reasons"]["a non-finite number (NaN)"] == 1
    assert ck["reasons"]["another sweep's fingerprint"] == 1 and ck["reasons"]["x is not a point of the grid"] == 1
    assert any(r.startswith("absurd cost_C") for r in ck["reasons"])
    assert len(warnings) == 1 and f"{ck['rejected']} line(s) rejected" in warnings[0] and "checkpoint.rejected.txt" in warnings[0]
    assert (folder / "checkpoint.rejected.txt").read_text().count("# line ") == ck["rejected"]
    again = run(SPEC, folder, workers=1, resume=True, log=warnings.append)  # compacted: clean now
    assert again["checkpoint"]["rejected"] == 0 and again["computed"] == 0 and len(warnings) == 1
    doc = json.loads((folder / "landscape.json").read_text(), parse_constant=lambda c: pytest.fail(f"{c} in landscape.json"))
    assert doc["values"] == reference["values"]


def test_a_non_finite_cost_is_a_failed_point_not_a_minimum(tmp_path, monkeypatch):
    from plir_twin.optimise import sweep

    real = sweep.evaluate_chunk

    def poisoned(doc, xs):
        out = real(doc, xs)
        for rec in out:
            if abs(rec["x"][0] - 0.05) < 1e-9:
                rec["cost_C"] = float("nan")
            if abs(rec["x"][0] - 0.06) < 1e-9:
                rec["cost_C"] = -1e-3
        return out

    monkeypatch.setattr(sweep, "evaluate_chunk", poisoned)
    result = run(SPEC, tmp_path / "n", workers=1, chunk=3)
    i, j = result["points"].index([0.05]), result["points"].index([0.06])
    assert result["values"][i] is None and result["errors"][i] == "non-finite cost_C (nan)"
    assert result["values"][j] is None and result["errors"][j].startswith("absurd cost_C")
    assert result["failed"] == 2 and result["global_min"]["x"] not in ([0.05], [0.06])
    assert all(v is None or np.isfinite(v) for v in result["values"])
    assert "NaN" not in (tmp_path / "n" / "landscape.json").read_text()


def test_an_odd_first_line_is_refused_with_one_line(plir, finished, tmp_path):
    folder = _copy(finished, tmp_path, edit=lambda lines: lines.__setitem__(0, "{not a header"))
    rc, out, err = plir("landscape", "experiments/scenarios/tro_trajectory_1.toml", "--method", "tro", "--grid", "0.03:0.08:0.01",
                        "--resume", "--out", folder)
    assert rc == 2 and err.splitlines() == [f"plir: error: {folder / 'checkpoint.jsonl'}:1: not a landscape checkpoint (its first line is "
                                            "not the header of one): use another --out, or remove the file"]


def test_a_header_without_points_does_not_block_a_new_run(finished, tmp_path):
    folder = _copy(finished, tmp_path, edit=lambda lines: lines.__delitem__(slice(1, None)))
    assert run(SPEC, folder, workers=1)["computed"] == 6


def test_a_second_writer_is_stopped_by_the_lock(plir, finished, tmp_path):
    from plir_twin.optimise.sweep import _Lock

    folder = _copy(finished, tmp_path)
    lock = _Lock(folder)  # as a running sweep holds it
    try:
        rc, out, err = plir("landscape", "experiments/scenarios/tro_trajectory_1.toml", "--method", "tro", "--grid", "0.03:0.08:0.01",
                            "--resume", "--out", folder)
        assert rc == 2 and err.splitlines() == [f"plir: error: {folder} is in use by another landscape run (pid {os.getpid()}): "
                                                "wait for it to finish, or use another --out"]
        with pytest.raises(SweepError, match="in use by another landscape run"):
            run(SPEC, folder, workers=1, resume=True)
    finally:
        lock.release()
    assert run(SPEC, folder, workers=1, resume=True)["reused"] == 6


# ----------------------------------------------------------------------------- workers end with their parent

def _children(pid):
    """PIDs whose parent is ``pid`` (from /proc)."""
    from pathlib import Path

    kids = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                fields = (d / "stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[1]) == pid:
                kids.append(int(d.name))
    return kids


def _alive(pid):
    from pathlib import Path

    try:
        return (Path("/proc") / str(pid) / "stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="parent-death signal and /proc: Linux")
@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGTERM], ids=["SIGKILL", "SIGTERM"])
def test_workers_die_with_their_parent(tmp_path, sig):
    out = tmp_path / "w"
    cmd = [sys.executable, "-m", "plir_twin", "landscape", "experiments/scenarios/tro_trajectory_1.toml", "--grid", "0.2:4:0.05",
           "--workers", "2", "--chunk", "4", "--out", str(out)]
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    ck = out / "checkpoint.jsonl"
    deadline = time.time() + 120
    while time.time() < deadline and not (ck.exists() and len(ck.read_text().splitlines()) > 1):
        time.sleep(0.05)
    workers = _children(proc.pid)
    assert len(workers) >= 2, "the workers did not start"  # the two workers (and the resource tracker)
    os.kill(proc.pid, sig)
    proc.wait(timeout=30)
    err = proc.stderr.read()
    if sig == signal.SIGTERM:
        assert proc.returncode == 143 and "Traceback" not in err, err
    deadline = time.time() + 10
    while time.time() < deadline and any(_alive(w) for w in workers):
        time.sleep(0.05)
    assert not [w for w in workers if _alive(w)], "workers outlived their parent"
