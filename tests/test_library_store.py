"""The library directory (plir_twin.library.store): entries written atomically and read back exactly; a library
refuses a parameter set or a model it was not built for, naming the difference."""

import json

import numpy as np
import pytest

from plir_twin.exceptions import LibraryError
from plir_twin.library.store import FORMAT, Library, model_hash, params_hash, write_entry, write_index
from plir_twin.params import Params
from plir_twin.resources import scenario_path
from plir_twin.scenario import load
from plir_twin.sim.solver import solve


@pytest.fixture(scope="module")
def solved():
    return solve(load(scenario_path("clamp.toml")))


def _write(folder, rec, params, status="ok", marks=()):
    e = write_entry(folder, "suspension_clamp-front-000", "suspension_clamp", {"length": 0.22, "drop": 0.09, "width": 0.10}, "front",
                    rec.command, rec, {"charge_C": rec.charge_C, "build_s": 1.0}, status, list(marks), params=params)
    write_index(folder, params, {"classes": {"suspension_clamp": {}}}, [e])
    return e


def test_an_entry_round_trips_its_command_and_simulated_path_exactly(tmp_path, solved):
    p = Params()
    _write(tmp_path, solved, p)
    index = json.loads((tmp_path / "index.json").read_text())
    assert index["format"] == FORMAT and index["params_hash"] == params_hash(p) and index["params_changed"] == {}
    assert index["model_hash"] == model_hash(p) and len(index["model_hash"]) == 64
    assert index["code_version"]["version"]
    assert index["entries"] == [{"id": "suspension_clamp-front-000", "class": "suspension_clamp",
                                 "dimensions": {"length": 0.22, "drop": 0.09, "width": 0.10}, "gripper": "front",
                                 "command": "entries/suspension_clamp-front-000.npz", "metrics": "entries/suspension_clamp-front-000.json",
                                 "status": "ok", "marks": []}]
    lib = Library.open(tmp_path, p)
    (e,) = lib.entries_of("suspension_clamp", "front")
    assert lib.entries_of("suspension_clamp", "rear") == [] and lib.spec == {"classes": {"suspension_clamp": {}}}
    c = e.command()
    assert np.array_equal(c.waypoint_times_s, solved.command.waypoint_times_s)
    t = np.linspace(0, c.duration_s, 50)
    assert np.array_equal(c.angles(t), solved.command.angles(t))
    q = e.sim_qpos()
    assert q.shape[0] == len(solved.time_s) and q.shape[1] > 4 and np.array_equal(e.time_s(), solved.time_s)
    assert e.metrics["charge_C"] == solved.charge_C


def test_a_library_refuses_another_parameter_set_naming_the_parameter(tmp_path, solved):
    _write(tmp_path, solved, Params())
    other = Params().replace({"rear_arm.static_friction": 0.045})
    with pytest.raises(LibraryError, match=r"built for another parameter set \(rear_arm.static_friction: library default, asked 0.045\)"):
        Library.open(tmp_path, other)


def test_a_library_refuses_another_model(tmp_path, solved):
    _write(tmp_path, solved, Params())
    index = json.loads((tmp_path / "index.json").read_text())
    index["model_hash"] = "0" * 64
    (tmp_path / "index.json").write_text(json.dumps(index))
    with pytest.raises(LibraryError, match="built for another model .model hash 000000000000"):
        Library.open(tmp_path, Params())


def test_a_missing_or_foreign_directory_is_refused(tmp_path):
    with pytest.raises(LibraryError, match="no such library directory"):
        Library.open(tmp_path / "nothing", Params())
    with pytest.raises(LibraryError, match="not a manoeuvre library .no index.json"):
        Library.open(tmp_path, Params())
    (tmp_path / "index.json").write_text('{"format": "plir-landscape/1"}')
    with pytest.raises(LibraryError, match="format 'plir-landscape/1' is not a manoeuvre library's"):
        Library.open(tmp_path, Params())


def test_a_bad_status_is_refused_before_anything_is_written(tmp_path, solved):
    with pytest.raises(LibraryError, match="status must be one of ok, marked"):
        _write(tmp_path, solved, Params(), status="maybe")
    assert not (tmp_path / "entries").exists()
