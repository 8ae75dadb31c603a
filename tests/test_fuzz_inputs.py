"""Fuzz tests (Hypothesis, derandomized): checkpoint lines and lab logs an attacker, a crash or a careless edit could leave.

Whatever is appended to a checkpoint, ``plir landscape --resume`` recomputes what it cannot trust or refuses with exit 2
and one line; its landscape.json then holds only finite costs of grid points, the same as a clean run's. Whatever is done
to a lab log, reading it gives a log of finite, evenly spaced numbers or one LogFormatError line naming the file.
"""

import json
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from plir_twin.apps.cli import main
from plir_twin.exceptions import LogFormatError
from plir_twin.optimise.sweep import run, spec_from
from plir_twin.scenario import from_waypoints, load
from plir_twin.sim.logs import MAX_ABS, LabLog, read

FUZZ = settings(derandomize=True, max_examples=100, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture,
                                                                                          HealthCheck.too_slow])

SCENARIO = "experiments/scenarios/tro_trajectory_1.toml"
GRID = "0.03:0.08:0.01"
ARGS = ["landscape", SCENARIO, "--method", "tro", "--model", "id", "--grid", GRID, "--workers", "1", "--json"]


@pytest.fixture(scope="module")
def clean(tmp_path_factory):
    """A finished sweep: its checkpoint's text and its values."""
    out = tmp_path_factory.mktemp("clean")
    result = run(spec_from(load(SCENARIO), "tro", "id", GRID), out, workers=1, chunk=2)
    return (out / "checkpoint.jsonl").read_text(), result


json_values = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=12),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=8), inner, max_size=4),
    max_leaves=8,
)
numbers = st.floats() | st.integers(min_value=-10**30, max_value=10**30) | st.sampled_from([0.05, -5.0, 1e300])
point_like = st.fixed_dictionaries(
    {"x": st.sampled_from([[0.03], [0.05], [0.08], [0.035], [], [0.05, 0.05], "abc"]) | st.lists(numbers, max_size=2)},
    optional={"cost_C": numbers, "charge_C": numbers, "duration_s": numbers, "interval_times_s": st.lists(numbers, max_size=3),
              "limit_ratio": st.dictionaries(st.text(max_size=6), numbers, max_size=3), "violated": st.lists(st.text(max_size=6), max_size=2),
              "error": st.text(max_size=10) | numbers, "fp": st.sampled_from(["d671c6084fcd2143", "x"]) | st.text(max_size=16),
              "sum": st.text(alphabet="0123456789abcdef", min_size=16, max_size=16)},
)
lines = st.one_of(json_values.map(json.dumps), point_like.map(json.dumps), st.text(max_size=60))


def _check_landscape(rc, out, err, tmp_path, reference):
    if rc == 2:
        assert len(err.strip().splitlines()) == 1 and err.startswith("plir: error: "), err
        event("refused: " + err.split(": ", 3)[-1][:40])
        return
    assert rc == 0, err
    assert "Traceback" not in err and all(line.startswith("plir: warning: ") for line in err.splitlines()), err
    doc = json.loads((tmp_path / "landscape.json").read_text(), parse_constant=lambda c: pytest.fail(f"{c} in landscape.json"))
    assert json.loads(out)["values"] == doc["values"]
    assert doc["points"] == reference["points"]  # grid points only, each once
    assert all(v is None or (isinstance(v, float) and math.isfinite(v)) for v in doc["values"])
    assert doc["values"] == reference["values"]  # nothing untrusted got in: every value is what a clean run computes
    assert doc["global_min"]["cost_C"] == min(v for v in doc["values"] if v is not None)
    event(f"resumed: {doc['checkpoint']['rejected']} rejected, {doc['computed']} recomputed")


@FUZZ
@given(extra=st.lists(lines, min_size=1, max_size=4), newline_at_end=st.booleans())
def test_resume_recomputes_or_refuses_whatever_is_appended(clean, tmp_path_factory, capsys, extra, newline_at_end):
    text, reference = clean
    folder = tmp_path_factory.mktemp("fuzz")
    (folder / "checkpoint.jsonl").write_text(text + "\n".join(extra) + ("\n" if newline_at_end else ""), encoding="utf-8")
    rc = main([*ARGS, "--resume", "--out", str(folder)])
    out, err = capsys.readouterr()
    _check_landscape(rc, out, err, folder, reference)


@FUZZ
@given(replace=st.lists(st.tuples(st.integers(0, 6), lines), min_size=1, max_size=3))
def test_resume_recomputes_or_refuses_whatever_line_is_replaced(clean, tmp_path_factory, capsys, replace):
    text, reference = clean
    rows = text.splitlines()
    for i, line in replace:
        rows[i] = line  # the header (0) included: then refused
    folder = tmp_path_factory.mktemp("fuzz")
    (folder / "checkpoint.jsonl").write_text("\n".join(rows) + "\n", encoding="utf-8")
    rc = main([*ARGS, "--resume", "--out", str(folder)])
    out, err = capsys.readouterr()
    _check_landscape(rc, out, err, folder, reference)


# ----------------------------------------------------------------------------- lab logs

@pytest.fixture(scope="module")
def log_lines():
    from plir_twin.sim.closed_loop import Options, simulate
    from plir_twin.sim.solver import solve

    rec = simulate(solve(from_waypoints([(0, 0, 0.15), (0, 0.1, 0.4)], interval_times=[0.3])),
                   options=Options(seed=1, ideal_sensors=False, pre_hold_s=0.05, post_hold_s=0.05))
    return LabLog.from_record(rec).to_csv().splitlines()


cells = st.one_of(st.text(max_size=12), st.floats().map(repr), st.sampled_from(["nan", "inf", "-inf", "1e300", "1e6", "-0.0", "", " ", "0x10",
                                                                                  "1_000", "١٢", "1e-400"]))
edits = st.one_of(
    st.tuples(st.just("cell"), st.integers(0, 10**6), st.integers(0, 20), cells),
    st.tuples(st.just("delete"), st.integers(0, 10**6)),
    st.tuples(st.just("duplicate"), st.integers(0, 10**6)),
    st.tuples(st.just("swap"), st.integers(0, 10**6), st.integers(0, 10**6)),
    st.tuples(st.just("insert"), st.integers(0, 10**6), st.text(max_size=40)),
    st.tuples(st.just("truncate"), st.integers(0, 10**6)),
    st.tuples(st.just("bom")),
    st.tuples(st.just("header"), st.integers(0, 20), st.sampled_from(["time_s", "core_cmd_rad", "gripper_meas_rad", "elbow_cmd_rad",
                                                                       "battery_current_A", "", "x"])),
)


def _apply(lines, edit):
    lines = list(lines)
    kind, *a = edit
    header = next((i for i, line in enumerate(lines) if line.startswith("time_s")), None)
    if kind in ("cell", "header") and header is None:
        return lines
    if kind == "cell" and len(lines) > header + 1:
        i = header + 1 + a[0] % (len(lines) - header - 1)
        row = lines[i].split(",")
        row[a[1] % len(row)] = a[2]
        lines[i] = ",".join(row)
    elif kind == "delete" and lines:
        del lines[a[0] % len(lines)]
    elif kind == "duplicate" and lines:
        i = a[0] % len(lines)
        lines.insert(i, lines[i])
    elif kind == "swap" and lines:
        i, j = a[0] % len(lines), a[1] % len(lines)
        lines[i], lines[j] = lines[j], lines[i]
    elif kind == "insert":
        lines.insert(a[0] % (len(lines) + 1), a[1])
    elif kind == "truncate":
        text = "\n".join(lines)
        return text[: a[0] % (len(text) + 1)].split("\n")
    elif kind == "bom" and lines:
        lines[0] = "\ufeff" + lines[0]
    elif kind == "header":
        row = lines[header].split(",")
        row[a[0] % len(row)] = a[1]
        lines[header] = ",".join(row)
    return lines


@settings(FUZZ, max_examples=300)
@given(changes=st.lists(edits, min_size=1, max_size=3))
def test_a_corrupted_log_is_read_finite_or_refused_naming_the_file(log_lines, tmp_path_factory, changes):
    lines = log_lines
    for edit in changes:
        lines = _apply(lines, edit)
    path = tmp_path_factory.mktemp("log") / "lab.csv"
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    try:
        log = read(path)
    except LogFormatError as exc:
        msg = str(exc)
        assert msg.startswith(str(path)) and "\n" not in msg, msg
        event("refused: " + msg[len(str(path)):].lstrip(":0123456789 ").split(":")[0][:30])
        return
    arrays = [log.time_s, log.cmd_rad, log.meas_rad, log.current_A, log.battery_current_A]
    assert all(np.isfinite(a).all() and np.abs(a).max() <= MAX_ABS for a in arrays)
    dt = np.diff(log.time_s)
    assert (dt > 0).all() and np.abs(dt - np.median(dt)).max() <= 0.05 * np.median(dt) + 2e-6
    assert log.cmd_rad.shape == log.meas_rad.shape == log.current_A.shape == (len(log.time_s), len(log.joints))
    assert log.path == str(path)
    event("read")
