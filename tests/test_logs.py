import numpy as np
import pytest

from plir_twin.exceptions import LogFormatError
from plir_twin.scenario import from_waypoints
from plir_twin.sim.closed_loop import Options, simulate
from plir_twin.sim.logs import STAND_IN, LabLog, read
from plir_twin.sim.solver import solve


@pytest.fixture(scope="module")
def log():
    cmd = solve(from_waypoints([(0, 0, 0.15), (0, 0.1, 0.4)], interval_times=[1.0]))
    rec = simulate(cmd, options=Options(seed=3, ideal_sensors=False, faults=0.02))
    return LabLog.from_record(rec, meta={"seed": 3})


def test_round_trip(log, tmp_path):
    path = log.write(tmp_path / "lab.csv")
    back = read(path)
    assert back.joints == log.joints and back.gripper == "front" and back.source == STAND_IN
    assert back.meta == {"seed": "3"}
    for name in ("time_s", "cmd_rad", "meas_rad", "current_A", "battery_current_A"):
        np.testing.assert_allclose(getattr(back, name), getattr(log, name), rtol=1e-8, atol=1e-12)
    assert back.period_s == pytest.approx(0.015)
    text = path.read_text()
    assert "not hardware" in text.splitlines()[1]


def _rewrite(log, tmp_path, edit):
    lines = log.to_csv().splitlines()
    edit(lines)
    f = tmp_path / "bad.csv"
    f.write_text("\n".join(lines) + "\n")
    return f


def _header_index(lines):
    return next(i for i, line in enumerate(lines) if line.startswith("time_s"))


@pytest.mark.parametrize(
    "edit, fragment",
    [
        (lambda L: L.__setitem__(_header_index(L), L[_header_index(L)].replace("core_meas_rad", "core_meas")), "missing column 'core_meas_rad'"),
        (lambda L: L.__setitem__(_header_index(L) + 3, L[_header_index(L) + 3].replace(L[_header_index(L) + 3].split(",")[2], "abc", 1)),
         "column 'gripper_meas_rad': not a number: 'abc'"),
        (lambda L: L.__setitem__(_header_index(L) + 2, L[_header_index(L) + 2].replace(L[_header_index(L) + 2].split(",")[4], "nan", 1)), "must be finite"),
        (lambda L: L.__setitem__(_header_index(L) + 5, L[_header_index(L) + 2]), "time must increase strictly"),
        (lambda L: L.__setitem__(_header_index(L) + 4, ",".join(L[_header_index(L) + 4].split(",")[:-1])), "expected 14 cells, got 13"),
    ],
)
def test_malformed_logs_name_line_and_column(log, tmp_path, edit, fragment):
    f = _rewrite(log, tmp_path, edit)
    with pytest.raises(LogFormatError) as err:
        read(f)
    msg = str(err.value)
    assert fragment in msg and f"{f}:" in msg
    line_no = int(msg.split(f"{f}:")[1].split(":")[0])
    assert line_no >= 4  # a real line number of the file


def test_a_real_log_without_metadata_loads(tmp_path):
    f = tmp_path / "real.csv"
    f.write_text(
        "time_s,gripper_cmd_rad,gripper_meas_rad,gripper_current_A,battery_current_A\n"
        "0.000,0.1,0.1,0.5,1.25\n0.015,0.11,0.1,0.7,1.45\n0.030,0.12,0.105,0.9,1.65\n"
    )
    log = read(f)
    assert log.joints == ("gripper",) and log.source == "unknown"
    np.testing.assert_allclose(log.meas_rad[:, 0], [0.1, 0.1, 0.105])


def test_a_byte_order_mark_is_accepted_in_logs_overlays_and_scenarios(log, tmp_path):
    from plir_twin.params import load as load_params
    from plir_twin.scenario import load as load_scenario

    f = tmp_path / "bom.csv"
    f.write_bytes(b"\xef\xbb\xbf" + log.to_csv().encode())
    assert read(f).joints == log.joints and read(f).source == STAND_IN
    s = tmp_path / "s.toml"
    s.write_bytes(b"\xef\xbb\xbfwaypoints = [[0, 0, 0.15], [0, 0, 0.6]]\n")
    assert len(load_scenario(s).waypoints) == 2
    o = tmp_path / "o.toml"
    o.write_bytes(b"\xef\xbb\xbf[actuator.core]\nbacklash = 0.01\n")
    assert load_params(o)["core.backlash"] == 0.01


def test_a_gap_names_the_file_the_line_and_both_times(log, tmp_path):
    lines = log.to_csv().splitlines()
    h = _header_index(lines)
    del lines[h + 10: h + 13]  # three frames missing: 60 ms instead of 15
    f = tmp_path / "gap.csv"
    f.write_text("\n".join(lines) + "\n")
    with pytest.raises(LogFormatError) as err:
        read(f)
    t0, t1 = log.time_s[8], log.time_s[12]
    assert str(err.value) == (f"{f}:{h + 11}: column 'time_s': frames are 15 ms apart, but {t0:.6f} s (line {h + 10}) to {t1:.6f} s "
                              "is 60 ms: a gap (missing frames)")


def test_absurd_values_are_refused_before_they_overflow(log, tmp_path):
    f = _rewrite(log, tmp_path, lambda L: L.__setitem__(_header_index(L) + 4, L[_header_index(L) + 4].replace(
        L[_header_index(L) + 4].split(",")[3], "1e300", 1)))
    with pytest.raises(LogFormatError, match=r"column 'gripper_current_A': '1e300' is beyond \+-1e\+06"):
        read(f)


def test_a_log_read_from_a_file_is_named_by_its_path(log, tmp_path):
    path = log.write(tmp_path / "lab.csv")
    back = read(path)
    assert back.path == str(path) and back.name == str(path)
    assert log.path is None and log.name == log.source
