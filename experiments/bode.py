"""Sine-sweep identification of the actuator plants (Section 5.3.2, Figure 5.10).

    python experiments/bode.py [--out DIR]

For each actuator type, an arm joint (Table A.1 actuator, Table A.3 controller: the rear arm joint
at the home pose) and the core joint (Table A.2, Table A.4), a stepped sine of 2.2 to 22 rad/s is
played to the closed loop's position reference (as in the dissertation) and the plant's frequency
response, current command in, joint angle out, is estimated at each frequency
(:mod:`plir_twin.identify.frequency`) from

- the twin (ideal sensors, the controller's current command as input), and
- the lab stand-in (the twin with hidden perturbations, noisy quantised sensors and dropped packets):
  its lab log is written to ``standin_JOINT.csv``, read back and analysed from the measured current
  and measured angle, as a log of a real sine test would be,

and drawn against the linearised actuator model (:mod:`plir_twin.identify.design`) and the same model with
friction (and, for the core, backlash) as describing functions at the test amplitude.
"""

from __future__ import annotations

import math
import sys
import time
from dataclasses import replace

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from _common import output_dir, table, write_metrics  # noqa: E402
from scipy.optimize import minimize_scalar  # noqa: E402

from plir_twin.identify import frequency as fr  # noqa: E402
from plir_twin.identify.design import actuator_model  # noqa: E402
from plir_twin.io import write_text_atomic  # noqa: E402
from plir_twin.params import Params  # noqa: E402
from plir_twin.sim.labstandin import ACTUAL_LABEL, hidden_params  # noqa: E402
from plir_twin.sim.logs import read as read_log  # noqa: E402
from plir_twin.viz.plots import save_figure  # noqa: E402

JOINTS = {"rear_arm": "arm joint (Table A.1 actuator, Table A.3 PID)", "core": "core joint (Table A.2 actuator, Table A.4 PID)"}
SEED = 2012
MODES = {
    "closed": "gravity holds the backlash gap closed through the sweep",
    "play": "the backlash gap opens at every reversal and the link bearing's friction holds the link while the motor "
            "crosses it: a play operator, in the describing-function model",
    "dragged": "the backlash gap opens at every reversal, but the gap's damper drags the light link along with the motor, "
               "so to first order the gap stays closed",
}


def _phase_deg(g) -> np.ndarray:
    """Unwrapped phase in degrees, placed so that it starts in (-270, 90]."""
    ph = np.unwrap(np.angle(np.asarray(g)))
    ph -= 2 * math.pi * math.ceil((ph[0] - math.pi / 2) / (2 * math.pi) - 1e-12)
    return np.degrees(ph)


def _near(ref_deg, g) -> np.ndarray:
    """Phase of ``g`` (deg), each point within 180 degrees of ``ref_deg`` (to tabulate beside it)."""
    ph = np.degrees(np.angle(np.asarray(g)))
    return ph + 360.0 * np.round((np.asarray(ref_deg) - ph) / 360.0)


def _db(g) -> np.ndarray:
    return 20 * np.log10(np.abs(g))


def _diff(a, b) -> tuple[np.ndarray, np.ndarray]:
    """(dB, deg) of a/b, the phase wrapped into (-180, 180]."""
    r = np.asarray(a) / np.asarray(b)
    return _db(r), np.degrees(np.angle(r))


def _fit_coulomb(model, sweep, response) -> float:
    """The link-side Coulomb friction F_c (N m) whose describing-function model best fits ``response``
    (least squares on log G over the sweep's frequencies; only meaningful where gravity holds the gap closed)."""
    w, a = sweep.frequencies_rad_s, sweep.amplitudes_rad

    def cost(fc):
        m = replace(model, coulomb_Nm=fc, motor_coulomb_Nm=model.motor_coulomb_Nm + fc - model.coulomb_Nm)
        return float(np.sum(np.abs(np.log(response / m.equivalent(a, w))) ** 2))

    return float(minimize_scalar(cost, bounds=(0.0, 4 * model.coulomb_Nm), method="bounded", options={"xatol": 1e-4}).x)


def joint_case(joint: str, out, p: Params) -> dict:
    t0 = time.perf_counter()
    sweep = fr.sine_sweep(joint)
    model = actuator_model(p, joint)
    w, amp = sweep.frequencies_rad_s, sweep.amplitudes_rad
    rec = fr.simulate_sweep(sweep, p)
    twin = fr.estimate_from_record(rec, sweep)
    log = fr.standin_sweep(sweep, seed=SEED)
    log_path = log.write(out / f"standin_{joint}.csv")
    actual = fr.estimate_from_log(read_log(log_path), sweep)
    wall = time.perf_counter() - t0

    lin = model.discrete_response(w)
    lin_c = model.response(w)
    df = model.equivalent(amp, w)
    twin_ph = twin.phase_deg
    rows = []
    for k in range(len(w)):
        rows.append([
            f"{w[k]:.2f}", f"{amp[k] * 1000:.1f}", f"{_db(lin[k]):.2f} / {_near(twin_ph[k], lin[k]):.1f}",
            f"{_db(df[k]):.2f} / {_near(twin_ph[k], df[k]):.1f}", f"{twin.magnitude_db[k]:.2f} / {twin_ph[k]:.1f}",
            f"{actual.magnitude_db[k]:.2f} / {_near(twin_ph[k], actual.response[k]):.1f}",
        ])
    d_lin = _diff(twin.response, lin)
    d_df = _diff(twin.response, df)
    d_act = _diff(actual.response, twin.response)
    d_act_df = _diff(actual.response, df)
    preloaded = bool(np.all(model.backlash_preloaded(amp, w)))
    modes = sorted({model.backlash_mode(float(x), float(y)) for x, y in zip(amp, w)})
    friction_ratio = (model.damping + 4 * model.coulomb_Nm / (math.pi * amp * w)) / (model.inertia * w)

    # figure: Bode magnitude and phase
    wd = np.geomspace(1.0, 40.0, 400)
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(7.5, 6.5), sharex=True)
    ref_lin = _phase_deg(model.discrete_response(wd))
    ax1.semilogx(wd, _db(model.response(wd)), ":", color="0.4", label="linearised model, continuous P(jw)")
    ax2.semilogx(wd, _phase_deg(model.response(wd)), ":", color="0.4")
    ax1.semilogx(wd, _db(model.discrete_response(wd)), "-", color="0.2", label="linearised model, 15 ms ZOH")
    ax2.semilogx(wd, ref_lin, "-", color="0.2")
    ax1.semilogx(w, _db(df), "--", color="tab:green", label="model + friction/backlash describing functions")
    ax2.semilogx(w, _near(twin_ph, df), "--", color="tab:green")
    ax1.semilogx(w, twin.magnitude_db, "o-", color="tab:blue", label="twin sweep (simulated)")
    ax2.semilogx(w, twin_ph, "o-", color="tab:blue")
    ax1.semilogx(w, actual.magnitude_db, "s", mfc="none", color="tab:red", ms=7, label='"physical": lab stand-in sweep')
    ax2.semilogx(w, _near(twin_ph, actual.response), "s", mfc="none", color="tab:red", ms=7)
    for ax in (ax1, ax2):
        ax.axvspan(2.2, 22.0, color="0.9", zorder=0)
        ax.grid(alpha=0.3, which="both")
    ax1.set_ylabel("magnitude [dB re 1 rad/A]")
    ax2.set_ylabel("phase [deg]")
    ax2.set_xlabel("frequency [rad/s]")
    ax1.legend(fontsize=7, loc="lower left")
    fig.suptitle(f"Plant current command -> joint angle, {JOINTS[joint]} (Figure 5.10)\n"
                 f'"physical" = {ACTUAL_LABEL}', fontsize=8.5)
    fig.tight_layout()
    save_figure(fig, out / f"bode_{joint}.png")

    fc_twin = _fit_coulomb(model, sweep, twin.response) if preloaded else None
    fc_act = _fit_coulomb(model, sweep, actual.response) if preloaded else None
    hidden = hidden_params(p)
    fc_hidden = hidden[f"{joint}.coulomb_friction"] * hidden[f"{joint}.gear"] + hidden[f"{joint}.link_friction"]
    return {
        "label": JOINTS[joint],
        "model": model.summary(),
        "sweep": {"frequency_rad_s": w.tolist(), "amplitude_rad": amp.tolist(), "duration_s": sweep.duration_s,
                  "velocity_amplitude_rad_s": float(amp[-1] * w[-1]), "backlash_preloaded_by_gravity": preloaded,
                  "backlash_modes": modes},
        "linear_model_discrete": {"magnitude_dB": _db(lin).tolist(), "phase_deg": _near(twin_ph, lin).tolist()},
        "linear_model_continuous": {"magnitude_dB": _db(lin_c).tolist(), "phase_deg": _near(twin_ph, lin_c).tolist()},
        "describing_function_model": {"magnitude_dB": _db(df).tolist(), "phase_deg": _near(twin_ph, df).tolist()},
        "twin": twin.to_dict(),
        "standin": {**actual.to_dict(), "phase_deg": _near(twin_ph, actual.response).tolist(), "log": log_path.name, "seed": SEED},
        "friction_to_inertia_ratio": friction_ratio.tolist(),
        "twin_minus_linear": {"dB": d_lin[0].tolist(), "deg": d_lin[1].tolist()},
        "twin_minus_describing_function": {"dB": d_df[0].tolist(), "deg": d_df[1].tolist(),
                                           "max_abs_dB": float(np.abs(d_df[0]).max()), "max_abs_deg": float(np.abs(d_df[1]).max())},
        "standin_minus_twin": {"dB": d_act[0].tolist(), "deg": d_act[1].tolist(),
                               "max_abs_dB": float(np.abs(d_act[0]).max()), "max_abs_deg": float(np.abs(d_act[1]).max()),
                               "mean_deg": float(np.mean(d_act[1]))},
        "standin_minus_describing_function": {"max_abs_dB": float(np.abs(d_act_df[0]).max()), "max_abs_deg": float(np.abs(d_act_df[1]).max())},
        "coulomb_link_side_Nm": {"model": model.coulomb_Nm, "fitted_to_twin": fc_twin, "fitted_to_standin": fc_act,
                                 "standin_hidden_truth": fc_hidden},
        "wall_s": wall,
        "_rows": rows,
    }


def main(argv=None) -> int:
    t_start = time.perf_counter()
    out = output_dir("bode", argv)
    p = Params()
    cases = {j: joint_case(j, out, p) for j in JOINTS}
    sections = []
    for joint, c in cases.items():
        rows = c.pop("_rows")
        m = c["model"]
        fc = c["coulomb_link_side_Nm"]
        fit = ""
        if fc["fitted_to_twin"] is not None:
            fit = (f"\nFitting the describing-function model's one free number, the link-side Coulomb friction, to each sweep: "
                   f"twin {fc['fitted_to_twin']:.2f} N m (its parameters give {fc['model']:.2f}), lab stand-in "
                   f"{fc['fitted_to_standin']:.2f} N m (its hidden value is {fc['standin_hidden_truth']:.2f}, "
                   f"{100 * (fc['fitted_to_standin'] / fc['standin_hidden_truth'] - 1):+.1f}%). What the fit misses comes from the stand-in's "
                   f"sensor noise, dropped packets and its other hidden changes (static friction, backlash, core mass), which the "
                   f"one-number fit folds into F_c.\n")
        sw = c["sweep"]
        sections.append(f"""## {c['label']}: `{joint}` at the home pose

Linearised plant P(s) = k_t / ((J s^2 + B s + K)(tau_e s + 1)): k_t = {m['torque_constant_Nm_per_A']:.3f} N m/A,
J = {m['link_inertia_kgm2']:.4f} (link, mj_fullM) + {m['reflected_armature_kgm2']:.4f} (armature x gear^2) = {m['inertia_kgm2']:.4f} kg m^2,
B = {m['damping_Nms_per_rad']:.3f} N m s/rad, K = {m['gravity_stiffness_Nm_per_rad']:.3f} N m/rad (gravity), tau_e = {m['current_lag_s'] * 1000:.3f} ms;
link-side Coulomb friction {m['coulomb_link_side_Nm']:.2f} N m, holding torque {m['static_torque_Nm']:.2f} N m
({MODES[sw['backlash_modes'][0]] if len(sw['backlash_modes']) == 1 else 'the backlash gap acts as ' + ' or '.join(sw['backlash_modes']) + ' (design.ActuatorModel.backlash_mode)'}).
Excitation: amplitude min({fr.DEFAULT_MAX_AMPLITUDE[fr.actuator_type(joint)]} rad, {fr.DEFAULT_VELOCITY[fr.actuator_type(joint)]} rad/s / w),
{sw['duration_s']:.1f} s of stepped sine; took {c['wall_s']:.2f} s (twin + stand-in).

Magnitude dB / phase deg of current command -> joint angle ("physical" = {ACTUAL_LABEL}):

{table(["w [rad/s]", "amplitude [mrad]", "linearised model (ZOH)", "model + describing functions", "twin sweep", '"physical" (lab stand-in)'], rows)}

- twin vs describing-function model: within {c['twin_minus_describing_function']['max_abs_dB']:.2f} dB and {c['twin_minus_describing_function']['max_abs_deg']:.1f} deg.
- lab stand-in vs twin: within {c['standin_minus_twin']['max_abs_dB']:.2f} dB and {c['standin_minus_twin']['max_abs_deg']:.1f} deg (mean phase difference {c['standin_minus_twin']['mean_deg']:+.1f} deg).
- linearised model (Table A.1/A.2 viscous friction only) vs twin: the twin's Coulomb friction is {c['friction_to_inertia_ratio'][0]:.1f} to {c['friction_to_inertia_ratio'][-1]:.2f} times
  the inertial impedance J w (equivalent damping 4 F_c/(pi a w) over J w) from 2.2 to 22 rad/s, so the twin lies
  {c['twin_minus_linear']['dB'][0]:+.1f} dB from the linear model at 2.2 rad/s and {c['twin_minus_linear']['dB'][-1]:+.1f} dB, {c['twin_minus_linear']['deg'][-1]:+.1f} deg at 22 rad/s
  (with friction removed, the twin's sweep matches the linear model within 0.1 dB and about 1 deg: tests/test_frequency.py).
{fit}
![Bode]({f'bode_{joint}.png'})
""")
    wall = time.perf_counter() - t_start
    report = f"""# Sine-sweep identification of the actuator plants (Section 5.3.2, Figure 5.10)

The dissertation played sinusoids of 2.2 to 22 rad/s to the closed loop's position reference and measured the plant
from the current command (the PID's output) to the joint position, on the robot and on the linearised Simulink plant
(Figure 5.10). Here the same test runs on the twin and on the lab stand-in; "physical" data are from
**{ACTUAL_LABEL}**. The stand-in's log (`standin_JOINT.csv`, lab-log format) is analysed from the *measured* current,
the only current a lab log holds (the inner current loop makes it follow the command; the current logged with frame
k+1 is the one command k drove), and the measured (quantised) angle.

The estimate at each frequency is a least-squares sinusoid fit (plus offset and drift) of input and output over whole
cycles after a settling period; because both are sampled at the 15 ms frames with the command held over a frame, a
linear plant's estimate is its ZOH equivalent, the solid model curve (the dotted one is P(jw)).

| | dissertation (Section 5.3.2, Figure 5.10) | this reproduction |
|---|---|---|
| joints identified | gripper/arm joint and core joint | rear arm joint (Table A.1) and core joint (Table A.2) at the home pose |
| loop during the test | PID tuned by the Ziegler-Nichols closed-loop rule | the Table A.3/A.4 PIDs (Y/U of a linear plant does not depend on the controller; the test amplitudes do) |
| frequencies | 2.2 to 22 rad/s | {len(fr.FREQUENCIES_RAD_S)} log-spaced, 2.2 to 22 rad/s |
| model vs physical | "close"; "slight difference ... in terms of phase", attributed to a small unmodelled delay in the real system | stand-in within {max(c['standin_minus_twin']['max_abs_dB'] for c in cases.values()):.2f} dB and {max(c['standin_minus_twin']['max_abs_deg'] for c in cases.values()):.1f} deg of the twin; the stand-in has no extra delay, its differences are its hidden friction/backlash/mass perturbation, sensor noise and dropped packets |
| model used | linearised Simulink plant (how friction entered the linearisation is not stated) | linearised plant, and the same with Coulomb friction (and backlash) as describing functions at the test amplitude, which the twin's sweep follows |

The dissertation's figure gives no numbers, so no value-by-value comparison is possible.

{chr(10).join(sections)}
Run time: {wall:.1f} s in all.
"""
    metrics = {"joints": cases, "actual_source": ACTUAL_LABEL, "wall_s": wall}
    write_metrics(out, metrics)
    write_text_atomic(out / "report.md", report)
    print(report)
    return 0


if __name__ == "__main__":
    sys.exit(main())
