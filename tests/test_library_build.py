"""plir library build (plir_twin.library.build): the tiny spec built, resumed with nothing recomputed, resumed after a
simulated kill with only the rest computed, the same entries with 2 workers; bad specs exit 2 naming the key; the
library refuses another parameter set. The whole module: about a minute of one core (the tiny spec's budgets)."""

import json
import shutil

import numpy as np
import pytest

from plir_twin.exceptions import LibraryError
from plir_twin.library.build import build, entries_of, parse_spec, read_spec, skipped_of
from plir_twin.library.classes import get
from plir_twin.library.store import FORMAT, Library
from plir_twin.params import Params
from plir_twin.resources import data_path

TINY = data_path("library", "tiny.toml")
IDS = ["suspension_clamp-front-000", "suspension_clamp-front-001"]


def _strip(m: dict) -> dict:
    """An entry's metrics without its wall times (the only numbers that differ between two runs)."""
    m = json.loads(json.dumps(m))
    m.pop("build_s")
    m["optimiser"].pop("wall_s")
    if m["robust"]["used"]:
        m["robust"]["nominal_optimiser"].pop("wall_s")
    return m


def _entries(folder) -> dict:
    lib = Library.open(folder, Params())
    out = {}
    for e in lib.entries:
        with np.load(e.npz_path) as z:
            arrays = {k: z[k] for k in z.files}
        out[e.id] = (e.index_json(), _strip(e.metrics), arrays)
    return out


def _same(a: dict, b: dict) -> None:
    assert sorted(a) == sorted(b) == IDS
    for k in a:
        assert a[k][0] == b[k][0] and a[k][1] == b[k][1], k
        assert sorted(a[k][2]) == sorted(b[k][2])
        for name in a[k][2]:
            assert np.array_equal(a[k][2][name], b[k][2][name]), (k, name)


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    out = tmp_path_factory.mktemp("lib") / "tiny"
    return out, build(read_spec(TINY), out, workers=1)


def test_the_tiny_build_writes_the_contracts_library_and_counts_what_it_computed(built):
    out, result = built
    assert (result["entries"], result["computed"], result["reused"]) == (2, 2, 0)
    assert result["ok"] + result["marked"] == 2 and result["failed"] == [] and result["skipped"] == []
    index = json.loads((out / "index.json").read_text())
    assert index["format"] == FORMAT and index["spec"]["classes"] == {"suspension_clamp": {"length": [0.18, 0.26], "drop": [0.09], "width": [0.1]}}
    assert [e["id"] for e in index["entries"]] == IDS
    assert [e["dimensions"]["length"] for e in index["entries"]] == [0.18, 0.26]
    for e in index["entries"]:
        m = json.loads((out / e["metrics"]).read_text())
        assert set(m) >= {"charge_C", "charge_penalised_C", "charge_id_C", "limit_ratio", "clearance", "baseline_charge_C", "optimiser",
                          "robust", "ensemble", "build_s"}
        assert set(m["ensemble"]) >= {"samples", "seed", "p_limit", "p_collision", "p_clearance_below", "charge_p95_C", "unstable"}
        assert m["ensemble"]["samples"] == 4 and m["charge_C"] > 0 and set(m["clearance"]) == {"commanded", "simulated"}
        # issue 28 item 5: the stored command's settled charge (at least its J: the window and the time to settle) and lag
        assert set(m["settle"]) == {"charge_C", "time_s", "settled", "lag_m", "lag_rad", "holding_current_A"}
        assert m["settle"]["charge_C"] >= m["charge_C"] and 0.0 <= m["settle"]["lag_m"] < 0.05
        # the check is the ensemble's: marked exactly where a figure of the stored command's ensemble exceeds 0.05
        e_ = m["ensemble"]
        limits = [v for v in e_["p_limit"].values() if v > 0.05] or [v for v in [e_["p_limit_any"]] if v > 0.05]
        over = limits + [v for v in (e_["p_collision"], e_["p_clearance_below"]) if v > 0.05]
        assert (e["status"] == "marked") == bool(over) and len(e["marks"]) == len(over)
        if m["robust"]["used"]:  # the robust result is judged on held-out twins: another seed
            assert m["ensemble"]["seed"] == 1 and m["robust"]["nominal_ensemble"]["seed"] == 0
    assert (out / "figures" / "suspension_clamp_front.png").stat().st_size > 10_000
    lib = Library.open(out, Params())
    (first,) = [e for e in lib.entries if e.id == IDS[0]]
    assert first.sim_qpos().shape == (len(first.time_s()), first.sim_qpos().shape[1])
    assert first.command().gripper == "front"


def test_resume_recomputes_nothing_and_exits_3_for_the_marked_entries(built, tmp_path, plir):
    out, result = built
    copy = tmp_path / "tiny"
    shutil.copytree(out, copy)
    before = _entries(copy)
    rc, stdout, stderr = plir("library", "build", TINY, "--out", copy, "--resume", "--json")
    doc = json.loads(stdout)
    assert (doc["computed"], doc["reused"]) == (0, 2)
    assert rc == (3 if result["marked"] else 0)
    if rc == 3:
        assert stderr.count("\n") == 1 and "entries marked" in stderr
    _same(before, _entries(copy))


def test_a_killed_build_resumes_computing_only_the_rest_and_gives_the_same_entries(built, tmp_path):
    out, _ = built
    killed = tmp_path / "killed"
    killed.mkdir()
    lines = (out / "checkpoint.jsonl").read_text().splitlines()
    first = next(line for line in lines[1:] if json.loads(line)["id"] == IDS[0])
    # a kill after the first entry was sealed and while the second one's line was being written
    (killed / "checkpoint.jsonl").write_text(lines[0] + "\n" + first + "\n" + lines[-1][: len(lines[-1]) // 2])
    (killed / "entries").mkdir()
    for suffix in (".npz", ".json"):
        shutil.copy(out / "entries" / f"{IDS[0]}{suffix}", killed / "entries")
    with pytest.raises(Exception, match="add --resume"):
        build(read_spec(TINY), killed, workers=1)
    result = build(read_spec(TINY), killed, workers=1, resume=True)
    assert (result["computed"], result["reused"]) == (1, 1)
    _same(_entries(out), _entries(killed))


def test_two_workers_give_the_same_entries_as_one(built, tmp_path):
    out, _ = built
    result = build(read_spec(TINY), tmp_path / "two", workers=2)
    assert result["computed"] == 2
    _same(_entries(out), _entries(tmp_path / "two"))


def test_the_library_refuses_another_parameter_set_naming_the_parameter(built, tmp_path, plir):
    out, _ = built
    with pytest.raises(LibraryError, match=r"core.backlash: library default, asked 0.01\b"):
        Library.open(out, Params().replace({"core.backlash": 0.01}))


@pytest.mark.parametrize("text, words", [
    ('[classes.suspension_clamp]\nlength = 30\n', "classes.suspension_clamp.length: expected a whole number from 1 to 20, got 30"),
    ('[classes.suspension_clamp]\nheight = 2\n', "classes.suspension_clamp.height: not a dimension of suspension_clamp"),
    ('[classes.suspension_clamp]\nlength = [0.18, 0.40]\n', "classes.suspension_clamp.length[1]: expected a number from 0.18 to 0.26"),
    ('[classes.insulator]\nlength = 2\n', "classes.insulator: unknown obstacle class 'insulator'"),
    ('grippers = ["middle"]\n[classes.spacer]\n', "grippers: expected a list"),
    ('[classes.spacer]\n[robust]\nsamples = 1\n', "robust.samples: expected a whole number from 2"),
    ('[classes.spacer]\n[robust]\nholdout_seed = 0\n', "robust.holdout_seed: must differ from robust.seed"),
    ('[classes.spacer]\n[robust]\nstart = "warm"\n', 'robust.start: must be "default" or "slowed"'),
    ('[classes.spacer]\n[optimiser]\npopulation = 2\n', "optimiser.population: expected a whole number from 4"),
    ('[classes.spacer]\n[optimiser]\nsigma = 2\n', "optimiser.sigma: unknown key"),
    ('distribution = "nowhere.toml"\n[classes.spacer]\n', "distribution: 'nowhere.toml': no such file"),
    ('colour = 1\n[classes.spacer]\n', "colour: unknown key"),
])
def test_a_bad_spec_exits_2_naming_the_key(tmp_path, plir, text, words):
    spec = tmp_path / "spec.toml"
    spec.write_text(text)
    with pytest.raises(LibraryError) as err:
        read_spec(spec)
    assert words in str(err.value) and str(err.value).startswith(f"{spec}: ")
    if "length = 30" in text:  # and on the command line: exit 2, one line, nothing written
        rc, out, stderr = plir("library", "build", spec, "--out", tmp_path / "lib")
        assert rc == 2 and stderr.count("\n") == 1 and words in stderr and "Traceback" not in stderr
        assert not (tmp_path / "lib").exists()


def test_the_dead_end_is_skipped_with_its_reason_and_the_shipped_spec_has_36_entries():
    spec = parse_spec({"classes": {"dead_end": {"length": 2}, "suspension_clamp": {}}})
    assert [e["id"] for e in entries_of(spec)] == ["suspension_clamp-front-000", "suspension_clamp-rear-000"]
    assert skipped_of(spec) == [{"class": "dead_end", "reason": get("dead_end").reason}] and "jumper" in get("dead_end").reason
    ship = read_spec(data_path("library", "clamp_spacer.toml"))
    entries = entries_of(ship)
    assert len(entries) == 36 and {e["class"] for e in entries} == {"suspension_clamp", "spacer"}
    assert sorted({e["dimensions"]["drop"] for e in entries if e["class"] == "suspension_clamp"}) == [0.07, 0.09, 0.11]


def test_an_instance_the_planner_cannot_pass_is_a_failed_entry_with_its_reason_and_exit_3(tmp_path, plir):
    # measured: the vibration damper at its longest, deepest and widest corner: the front arm comes within 8.9 mm of
    # it after 4 re-plans (plir avoid on this box says the same), so the library stores no manoeuvre for it and says
    # why. (This was the spacer at reach 0.15 m, whose rear pass struck the line until the planner took hold of the
    # line from beside its box: issue 29.)
    spec = tmp_path / "spec.toml"
    spec.write_text('grippers = ["front"]\n[classes.vibration_damper]\nlength = [0.3]\ndrop = [0.12]\nwidth = [0.1]\n')
    rc, out, err = plir("library", "build", spec, "--out", tmp_path / "lib", "--json")
    doc = json.loads(out)
    assert rc == 3 and "1 failed" in err and err.count("\n") == 1
    assert (doc["computed"], doc["ok"], doc["marked"]) == (1, 0, 0)
    (failed,) = doc["failed"]
    assert failed["id"] == "vibration_damper-front-000" and "front manoeuvre: clearance not reached" in failed["error"]
    index = json.loads((tmp_path / "lib" / "index.json").read_text())
    assert index["entries"] == [] and index["failed"][0]["id"] == "vibration_damper-front-000"


def test_marks_one_line_per_figure_above_the_threshold_and_any_limit_where_no_single_one_is():
    from plir_twin.library.compute import marks_of

    e = {"samples": 32, "unstable": 0, "seed": 1, "p_limit": {"torque": 0.0, "speed": 1.0, "current": 0.5}, "p_limit_any": 1.0,
         "p_collision": 0.0, "p_clearance_below": 0.0625}
    assert marks_of(e, 0.05) == ["P(speed limit broken) = 1.000 > 0.05 over 32 perturbed twins (seed 1)",
                                 "P(current limit broken) = 0.500 > 0.05 over 32 perturbed twins (seed 1)",
                                 "P(clearance below) = 0.062 > 0.05 over 32 perturbed twins (seed 1)"]
    e.update(p_limit={"torque": 0.03125, "speed": 0.03125, "current": 0.0}, p_limit_any=0.0625, p_clearance_below=0.0)
    assert marks_of(e, 0.05) == ["P(any limit broken) = 0.062 > 0.05 over 32 perturbed twins (seed 1)"]
    e.update(p_limit_any=0.03125)
    assert marks_of(e, 0.05) == []
    assert marks_of({**e, "unstable": 32}, 0.05) == ["all 32 perturbed twins went unstable: no figure exists"]


def test_the_entries_of_a_build_are_a_work_limit_raised_by_max_entries(tmp_path, plir):
    """Issue 31, item 4: library entries bounded before the work, raised by an option (budget.entries, --max-entries)."""
    from plir_twin import budget
    from plir_twin.exceptions import WorkLimitError

    spec = data_path("library", "clamp_spacer.toml")  # 36 entries
    with budget.raised(entries=35), pytest.raises(WorkLimitError, match="36 entries, more than the limit of 35 .*--max-entries"):
        read_spec(spec)
    with budget.raised(entries=36):
        assert len(entries_of(read_spec(spec))) == 36
    rc, out, err = plir("library", "build", str(spec), "--out", str(tmp_path / "lib"), "--max-entries", "10")
    assert rc == 2 and "more than the limit of 10" in err and len(err.strip().splitlines()) == 1 and not (tmp_path / "lib").exists()


def test_a_build_through_a_dask_scheduler_gives_the_local_builds_entries(built, tmp_path):
    """Issue 29's acceptance: the same entries through a LocalCluster scheduler address as the local build (index,
    metrics less wall times, every NPZ array). One in-process worker thread (processes=False) keeps it cheap: the
    tasks still travel through the scheduler (about 25 s of one core, the two entries computed again)."""
    import distributed  # the [test] extra installs the [dask] one

    out, _ = built
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=False, protocol="tcp", dashboard_address=None) as cluster:
        result = build(read_spec(TINY), tmp_path / "dask", scheduler=cluster.scheduler_address)
    assert (result["computed"], result["reused"]) == (2, 0) and result["where"].startswith("the Dask scheduler tcp://")
    _same(_entries(out), _entries(tmp_path / "dask"))


def _sealed(ckpt) -> list[str]:
    """The entry ids of the whole JSON lines of a checkpoint (a line being written is not yet one)."""
    ids = []
    for line in ckpt.read_text().splitlines()[1:] if ckpt.is_file() else []:
        try:
            ids.append(json.loads(line)["id"])
        except (ValueError, KeyError):
            pass
    return ids


def test_a_sigkilled_build_resumes_with_nothing_lost_and_nothing_computed_twice(built, tmp_path, plir):
    """A real SIGKILL of a ``plir library build`` process (and its process group) once its first entry is sealed, then
    ``--resume``: the sealed entry is reused, only the other computed (counted in the output), and the entries are the
    local build's (about 25 s of one core: the first entry, part of the second, then the second)."""
    import os
    import signal
    import subprocess
    import sys
    import time
    from pathlib import Path

    out, _ = built
    lib = tmp_path / "killed"
    proc = subprocess.Popen([sys.executable, "-m", "plir_twin", "library", "build", str(TINY), "--out", str(lib), "--workers", "1"],
                            cwd=Path(__file__).resolve().parent.parent, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    ckpt, t0 = lib / "checkpoint.jsonl", time.monotonic()
    try:
        while IDS[0] not in _sealed(ckpt):
            assert proc.poll() is None and time.monotonic() - t0 < 600, "the build ended (or hung) before its first entry was sealed"
            time.sleep(0.1)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
    assert proc.returncode == -signal.SIGKILL
    assert _sealed(ckpt) == [IDS[0]]  # killed while the second entry was being computed
    rc, stdout, _ = plir("library", "build", TINY, "--out", lib, "--resume", "--json")
    doc = json.loads(stdout)
    assert (doc["entries"], doc["computed"], doc["reused"]) == (2, 1, 1) and rc in (0, 3)
    _same(_entries(out), _entries(lib))


def test_the_robust_warm_start_finds_the_least_passing_time_scale_within_its_budget():
    """compute.least_scale: from s = 1, a first step of the largest ratio there (+1%), doubled while failing, then
    bisection to 1% relative width; None where nothing up to the bound passes; never more calls than the budget."""
    from plir_twin.library.compute import SCALE_TOL, least_scale

    calls = []

    def ok(threshold, ratio):
        return lambda s: (calls.append(s) or s >= threshold, ratio)

    s = least_scale(ok(1.137, 1.05), 3.0, 30)
    assert calls[:3] == [1.0, pytest.approx(1.0605), pytest.approx(1.1815)]  # 1.05 x 1.01: short of 1.137; then twice the step
    assert 1.137 <= s <= 1.137 * (1 + SCALE_TOL) and len(calls) == 7
    calls.clear()
    assert least_scale(ok(1.0, 1.3), 3.0, 30) == 1.0 and calls == [1.0]  # passes as it is: no slowing
    calls.clear()
    assert least_scale(ok(9.0, 1.5), 3.0, 30) is None and calls[-1] == 3.0  # nothing inside the bounds passes
    calls.clear()
    assert least_scale(ok(1.137, 1.05), 3.0, 4) is not None and len(calls) == 4  # the budget holds


def test_a_robust_record_passes_only_where_the_nominal_and_every_twin_keep_everything():
    from types import SimpleNamespace

    from plir_twin.library.compute import passes_twins

    ok = {"violating_samples": 0, "unstable_samples": 0, "max_limit_ratio": {"torque": 0.6, "speed": 0.99, "current": 1.0}}
    rec = lambda ratio=0.9, **robust: SimpleNamespace(limit_ratio={"torque": 0.5, "speed": ratio, "current": 0.5},  # noqa: E731
                                                      extra={"robust": {**ok, **robust}})
    assert passes_twins(rec())
    assert not passes_twins(rec(1.01))  # the nominal twin breaks the speed limit
    assert not passes_twins(rec(max_limit_ratio={**ok["max_limit_ratio"], "current": 1.002}))  # one twin breaks the current limit
    assert not passes_twins(rec(violating_samples=1)) and not passes_twins(rec(unstable_samples=1))
    assert not passes_twins(rec(max_limit_ratio=None))  # every twin unstable


def test_an_entry_that_breaks_a_limit_or_the_clearance_on_the_nominal_twin_is_marked():
    """The robust step's result can pass every perturbed twin and still break a limit or the clearance on the nominal
    twin (held-out clamp 0.25/0.08/0.09 front: speed ratio 1.098; 0.24 m rear: 19.90 of 20 mm): compute.nominal_marks
    marks what the query's recall would refuse, and nothing on an entry that keeps everything."""
    from types import SimpleNamespace

    from plir_twin.library.compute import nominal_marks

    ok = {"commanded": {"distance_m": 0.0203, "line": {"distance_m": 0.017}}, "simulated": {"distance_m": 0.0224, "line": {"distance_m": 0.016}}}
    fine = SimpleNamespace(limit_ratio={"torque": 0.71, "speed": 0.999, "current": 0.75})
    assert nominal_marks(fine, ok, 0.02) == []
    short = {"commanded": {"distance_m": 0.0199, "line": {"distance_m": 0.017}}, "simulated": {"distance_m": 0.0224, "line": {"distance_m": -0.001}}}
    fast = SimpleNamespace(limit_ratio={"torque": 0.71, "speed": 1.098, "current": 0.75})
    assert nominal_marks(fast, short, 0.02) == ["the speed limit broken on the nominal twin (ratio 1.098)",
                                                "the commanded path keeps 19.9 mm of the 20 mm clearance",
                                                "the simulated path touches the line (-1.0 mm)"]
    for name in sorted((data_path("library", "clamp_demo") / "entries").glob("*.json")):  # the shipped entries keep everything
        m = json.loads(name.read_text())
        assert nominal_marks(SimpleNamespace(limit_ratio=m["limit_ratio"]), m["clearance"], 0.02) == [], name.name


def test_starts_keeps_the_least_j_of_the_seeds_and_records_every_start():
    """[optimiser] starts = 3: spacetime from ITO's result at seeds 0, 1, 2, the successful one of least closed-loop J
    kept, each start's figures recorded; a spec without the key parses as before (its fingerprint unchanged)."""
    from plir_twin.library.compute import _optimiser_json, nominal, plan_entry

    raw = {"name": "x", "classes": {"suspension_clamp": {"length": [0.18]}},
           "optimiser": {"population": 4, "max_generations": 1, "stall_generations": 1, "restarts": 0, "ito_max_evaluations": 6}}
    assert "starts" not in parse_spec(raw)["optimiser"]
    opt = parse_spec({**raw, "optimiser": {**raw["optimiser"], "starts": 3}})["optimiser"]
    assert opt["starts"] == 3
    sc, _ = plan_entry("suspension_clamp", {"length": 0.18, "drop": 0.09, "width": 0.10}, "front", Params())
    best = nominal(sc, Params(), opt)
    singles = [nominal(sc, Params(), {**opt, "starts": 1, "seed": s}) for s in (0, 1, 2)]
    assert [x["seed"] for x in best.starts] == [0, 1, 2]
    assert [x["charge_C"] for x in best.starts] == [s.record.charge_C for s in singles]
    ok = [s for s in singles if s.success] or singles
    assert best.record.charge_C == min(s.record.charge_C for s in ok)
    assert len({s.record.charge_C for s in singles}) > 1  # the seeds' searches end apart: the choice is a real one
    assert _optimiser_json(best)["starts"] == best.starts and "starts" not in _optimiser_json(singles[0])
    with pytest.raises(LibraryError, match="optimiser.starts"):
        parse_spec({**raw, "optimiser": {**raw["optimiser"], "starts": 11}})
