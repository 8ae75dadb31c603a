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


def test_bad_landscape_input_exits_2(plir, tmp_path):
    rc, out, err = plir("landscape", "experiments/scenarios/tro_trajectory_1.toml", "--method", "tro", "--grid", "0.05:0.2:0.01", "--out", tmp_path / "x")
    assert rc == 2 and "outside" in err and len(err.strip().splitlines()) == 1
    rc, out, err = plir("landscape", "experiments/scenarios/tro_trajectory_1.toml", "--grid", "1:0.5:0.1", "--out", tmp_path / "y")
    assert rc == 2 and "empty" in err
    rc, out, err = plir("landscape", "experiments/scenarios/tro_trajectory_1.toml", "--grid", "0.5:0.7:0.1", "--scheduler", "tcp://127.0.0.1:9",
                        "--out", tmp_path / "z")
    assert rc == 2 and "cannot reach the Dask scheduler" in err and len(err.strip().splitlines()) == 1
    assert (tmp_path / "z" / "checkpoint.jsonl").exists()  # the (empty) checkpoint stays for a later run
