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
