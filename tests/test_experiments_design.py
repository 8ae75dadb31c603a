"""experiments/bode.py and experiments/pid_design.py run end to end; their metrics hold the agreement they
report and their reports carry those numbers."""

import json
import math
import subprocess
import sys

import numpy as np
import pytest
from conftest import ROOT

from plir_twin.sim.labstandin import ACTUAL_LABEL
from plir_twin.sim.logs import read as read_log


def _run(script, out):
    proc = subprocess.run([sys.executable, f"experiments/{script}.py", "--out", str(out)], cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    return json.loads((out / "metrics.json").read_text()), (out / "report.md").read_text()


def _strip_wall(x):
    if isinstance(x, dict):
        return {k: _strip_wall(v) for k, v in x.items() if k != "wall_s"}
    if isinstance(x, list):
        return [_strip_wall(v) for v in x]
    return x


def test_bode(tmp_path):
    metrics, report = _run("bode", tmp_path)
    assert metrics["actual_source"] == ACTUAL_LABEL and ACTUAL_LABEL in report
    # the core's bounds were 1.5 dB / 12 deg with its earlier 1.5 N m s/rad gap damper and 1 N m bearing; the 2.5 / 2.5
    # that keep the Table A.4 loop out of its limit cycle in the gap pass a little torque inside it (2.4 dB measured)
    for joint, (df_db, df_deg) in (("rear_arm", (1.0, 5.0)), ("core", (2.5, 18.0))):
        m = metrics["joints"][joint]
        w = m["sweep"]["frequency_rad_s"]
        assert w[0] == pytest.approx(2.2) and w[-1] == pytest.approx(22.0)
        # the twin follows the describing-function model; the stand-in the twin
        assert m["twin_minus_describing_function"]["max_abs_dB"] < df_db
        assert m["twin_minus_describing_function"]["max_abs_deg"] < df_deg
        assert m["standin_minus_twin"]["max_abs_dB"] < 1.5 and m["standin_minus_twin"]["max_abs_deg"] < 8.0
        # the stand-in is not the twin: its hidden perturbation and noise show
        assert m["standin_minus_twin"]["max_abs_dB"] > 0.05
        # the plant falls with frequency by roughly the inertia's 40 dB/decade over the decade swept
        mag = m["twin"]["magnitude_dB"]
        assert np.all(np.diff(mag) < 0) and 20.0 < mag[0] - mag[-1] < 40.0
        # the report tabulates the measured numbers
        assert f"{m['twin']['magnitude_dB'][0]:.2f} / {m['twin']['phase_deg'][0]:.1f}" in report
        assert f"{m['standin']['magnitude_dB'][-1]:.2f}" in report
        assert (tmp_path / f"bode_{joint}.png").stat().st_size > 30_000
        log = read_log(tmp_path / m["standin"]["log"])
        assert "stand-in" in log.source and len(log.time_s) > 2000
    fc = metrics["joints"]["rear_arm"]["coulomb_link_side_Nm"]
    assert fc["fitted_to_twin"] == pytest.approx(fc["model"], rel=0.03)  # the sweep recovers the twin's own friction
    assert fc["fitted_to_standin"] == pytest.approx(fc["standin_hidden_truth"], rel=0.1)  # and the stand-in's hidden one


def test_pid_design(tmp_path):
    metrics, report = _run("pid_design", tmp_path)
    for key in ("arm", "core"):
        c = metrics["controllers"][key]
        mc, md = c["margins_continuous"], c["margins_discrete_15ms"]
        assert c["poles_continuous"]["stable"] and c["poles_discrete_15ms"]["stable"]
        assert 0 < md["phase_margin_deg"] < mc["phase_margin_deg"] and 0 < md["gain_margin_dB"] < mc["gain_margin_dB"]
        assert md["phase_crossover_rad_s"] < math.pi / 0.015 + 1e-9
        # the prefilter lowers the closed-loop bandwidth, towards its own 40 rad/s
        bw = c["bandwidth_rad_s"]
        assert bw["discrete_with_prefilter"] < bw["discrete_without"] and bw["continuous_with_prefilter"] < bw["continuous_without"]
        assert abs(c["step_linear"]["discrete_15ms"]["final_error_pct"]) < 1.0
        assert f"{mc['phase_margin_deg']:.1f}" in report and f"{md['gain_margin_dB']:.2f}" in report
        for fig in ("nichols", "closed_loop", "step"):
            assert (tmp_path / f"{fig}_{key}.png").stat().st_size > 30_000
        # the small twin step stays within the supply's stall current in the linear model's prediction
        small = min(c["step_twin"].values(), key=lambda s: s["size_rad"])
        assert small["linear_peak_current_A"] < 12.0 / {"arm": 1.0, "core": 0.77}[key]
    arm = metrics["controllers"]["arm"]
    assert not arm["one_frame_delay"]["stable"]  # control.py's reason for delay_frames = 0
    assert arm["controller"]["kp_A_per_rad"] == 364.28 and metrics["controllers"]["core"]["controller"]["kp_A_per_rad"] == 28.41
    # same inputs, same outputs
    again, _ = _run("pid_design", tmp_path / "again")
    assert _strip_wall(again) == _strip_wall(metrics)
