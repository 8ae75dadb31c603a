"""identify_lab's small version: one actuator (the front arm) from one stand-in log of the clamp manoeuvre
(the dynamic stage only)."""

import json
import subprocess
import sys

from conftest import ROOT


def test_identify_lab_quick(tmp_path):
    proc = subprocess.run([sys.executable, "experiments/identify_lab.py", "--quick", "--out", str(tmp_path)],
                          cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    m = json.loads((tmp_path / "metrics.json").read_text())
    p = m["parameters"]
    assert set(p) == {"front_arm.static_friction", "front_arm.coulomb_friction", "front_arm.backlash"}
    # Coulomb friction within 10% of the hidden truth, backlash within 20% (the tolerances)
    assert abs(p["front_arm.coulomb_friction"]["relative_error"]) <= 0.10 and p["front_arm.coulomb_friction"]["identifiable"]
    assert abs(p["front_arm.backlash"]["relative_error"]) <= 0.20 and p["front_arm.backlash"]["identifiable"]
    # the clamp log shows no break-away of the front arm (Table A.3 loop, quantised and noisy): not identifiable, with why
    assert not p["front_arm.static_friction"]["identifiable"] and "no break-away segment of front_arm" in p["front_arm.static_friction"]["note"]
    assert m["stages"][0]["solver"] == "least_squares" and m["noise_free"] is False
    for v in p.values():
        # every estimate is either within its tolerance or reported as not identifiable: never a confident wrong value
        assert v["within_tolerance"] or not v["identifiable"]
        lo, hi = v["ci95"]
        assert lo <= v["estimate"] <= hi
    assert m["rollouts"] > 0 and m["wall_s"] > 0
    report = (tmp_path / "report.md").read_text()
    assert "lab stand-in" in report and "not hardware" in report
    assert f"{p['front_arm.coulomb_friction']['estimate']:.5g}" in report
    assert (tmp_path / "fit_clamp.png").stat().st_size > 10_000 and (tmp_path / "errors.png").exists()
    assert (tmp_path / "logs" / "clamp.csv").exists() and "kp" in (tmp_path / "breakaway_controller.toml").read_text()
    assert "coulomb_friction" in (tmp_path / "identified.toml").read_text()
