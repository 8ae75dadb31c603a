"""benchmarks/library_compare.py: two builds of one spec are the same library only if every entry's index fields,
metrics less wall times and NPZ arrays are equal (issue 29's acceptance between --workers 2 and a LocalCluster build)."""

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np

from plir_twin.resources import data_path

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "benchmarks" / "library_compare.py"
SHIPPED = data_path("library", "clamp_demo")


def _run(*args):
    return subprocess.run([sys.executable, str(SCRIPT), *map(str, args)], capture_output=True, text=True, cwd=ROOT)


def test_a_copy_is_identical_even_with_other_wall_times_and_one_changed_bit_is_not(tmp_path):
    copy = tmp_path / "copy"
    shutil.copytree(SHIPPED, copy)
    f = copy / "entries" / "suspension_clamp-rear-002.json"
    m = json.loads(f.read_text())
    m["build_s"] += 100.0  # a wall time: not compared
    f.write_text(json.dumps(m))
    same = _run(SHIPPED, copy, "--json")
    assert same.returncode == 0, same.stderr
    res = json.loads(same.stdout)
    assert res["identical"] and len(res["same"]) == 6 and res["different"] == {}

    m["charge_C"] = np.nextafter(m["charge_C"], np.inf)  # one ulp
    f.write_text(json.dumps(m))
    with np.load(copy / "entries" / "suspension_clamp-front-000.npz") as z:
        arrays = {k: z[k] for k in z.files}
    arrays["sim_qpos"][-1, 0] += 1e-15
    np.savez(copy / "entries" / "suspension_clamp-front-000.npz", **arrays)
    differ = _run(SHIPPED, copy)
    assert differ.returncode == 3
    assert "suspension_clamp-rear-002: differs at metrics.charge_C" in differ.stdout
    assert "suspension_clamp-front-000: differs at npz sim_qpos" in differ.stdout
    assert "4 entries the same, 2 different, 0 in one only (not identical)" in differ.stdout


def test_a_folder_that_is_not_a_library_exits_2_in_one_line(tmp_path):
    res = _run(SHIPPED, tmp_path)
    assert res.returncode == 2 and res.stdout == ""
    assert len(res.stderr.strip().splitlines()) == 1 and "not a manoeuvre library (no index.json)" in res.stderr
