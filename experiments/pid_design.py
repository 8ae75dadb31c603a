"""PID controller analysis of Section 5.3.3 (Figures 5.11-5.13) on the twin's linearised actuator models.

    python experiments/pid_design.py [--out DIR]

Per controller, Table A.3 on the rear arm joint's plant and Table A.4 on the core joint's (home pose,
:func:`plir_twin.identify.design.actuator_model`): the open-loop Nichols chart (Figure 5.11), the closed-loop Bode
plot with and without the prefilter F_pre = 40/(s+40) (Figure 5.12), the closed-loop step response
(Figure 5.13) of the linear model beside the twin's closed loop, and the gain and phase margins of the
continuous loop (eq. 5.1 with P(s)) and of the 15 ms loop the twin runs (ZOH plant, control.PID's
discretisation). The dissertation gives no numbers for these figures; the report says what it does say.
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
from scipy.optimize import brentq  # noqa: E402

from plir_twin.identify.design import Loop, StepMetrics, freq_s, nichols_grid  # noqa: E402
from plir_twin.io import write_text_atomic  # noqa: E402
from plir_twin.model.kinematics import Kinematics  # noqa: E402
from plir_twin.model.mjcf import configuration  # noqa: E402
from plir_twin.params import Params  # noqa: E402
from plir_twin.sim.closed_loop import Options, simulate  # noqa: E402
from plir_twin.trajectory.command import joint_reference  # noqa: E402
from plir_twin.viz.plots import save_figure  # noqa: E402

CASES = {"arm": ("rear_arm", "Table A.3", "arm joint"), "core": ("core", "Table A.4", "core joint")}
LABELS_RAD_S = (1.0, 3.0, 10.0, 30.0, 100.0)
STEP_S = 1.5
NOTE = "linearised twin actuator model (Table A.1/A.2, reflected armature + link inertia at home); no hardware data"


def _phase_for_nichols(L) -> np.ndarray:
    ph = np.degrees(np.unwrap(np.angle(L)))
    k = math.floor((ph[-1] + 360.0) / 360.0)  # bring the high-frequency end into (-360, 0]
    return ph - 360.0 * k


def _pole_summary(loop: Loop) -> dict:
    p = loop.closed_loop_poles()
    if loop.discrete:
        p = p[np.abs(p) > 1e-9]
        s = np.log(p.astype(complex)) / loop.period_s
        mag = np.abs(p)
    else:
        s = p
        mag = None
    osc = [x for x in s if x.imag > 1e-9]
    dom = min(osc, key=lambda x: -x.real / abs(x)) if osc else None
    out = {
        "stable": loop.stable,
        "poles": [[float(x.real), float(x.imag)] for x in p],
        "least_damped_pair": None if dom is None else {"natural_frequency_rad_s": float(abs(dom)), "damping_ratio": float(-dom.real / abs(dom))},
    }
    if mag is not None:
        out["largest_pole_magnitude"] = float(mag.max())
    else:
        out["largest_pole_real_part"] = float(p.real.max())
    return out


def _centring_inertia(loop: Loop) -> float:
    """The inertia J for which |C P| = 1 at the lead's largest-phase frequency 1/(T_d sqrt(alpha)) (continuous)."""
    wm = loop.controller.lead_max_phase[0]
    C = abs(freq_s(*loop.controller.continuous(), wm))

    def f(J):
        return abs(C * replace(loop.plant, link_inertia=J - loop.plant.reflected_armature).response(wm)) - 1.0

    return float(brentq(f, 0.1 * loop.plant.inertia, 1000 * loop.plant.inertia))


def _twin_step(joint: str, size: float, p: Params):
    """The twin's closed-loop response to a reference step of ``size`` on ``joint`` at the home pose:
    (t from the frame the step reaches the controller, angle change, current command)."""
    home = Kinematics(p).home
    j = configuration("front").joints.index(joint)
    q1 = home.copy()
    q1[j] += size
    rec = simulate(joint_reference([0.0, 1e-6, STEP_S], [home, q1, q1], name=f"step {joint}"), p, Options(pre_hold_s=0.3, post_hold_s=0.0))
    cmd = rec.signals["theta_cmd"][:, j]
    k0 = int(np.flatnonzero(np.abs(cmd - cmd[0]) > 0.5 * abs(size))[0])
    t = rec.time_s[k0:] - rec.time_s[k0]
    return t, rec.theta[k0:, j] - rec.theta[0, j], rec.signals["current_cmd"][k0:, j]


def _nichols(ax, loops: dict, title: str):
    P, D, M = nichols_grid((-50.0, 50.0), (-360.0, 0.0))
    levels = [-20, -12, -6, -3, -1, 0.5, 1, 3, 6]
    cs = ax.contour(P, D, M, levels=levels, colors="0.75", linewidths=0.6)
    ax.clabel(cs, fmt="%g dB", fontsize=6)
    for (label, loop), color in zip(loops.items(), ("tab:blue", "tab:red")):
        top = loop.nyquist_rad_s * 0.999 if loop.discrete else 2000.0
        w = np.geomspace(0.3, top, 3000)
        L = loop.open_loop(w)
        ph, db = _phase_for_nichols(L), 20 * np.log10(np.abs(L))
        ax.plot(ph, db, color=color, label=label)
        for wl in LABELS_RAD_S:
            if wl < top:
                k = int(np.argmin(np.abs(w - wl)))
                if -360 <= ph[k] <= 0 and -50 <= db[k] <= 50:
                    ax.plot(ph[k], db[k], ".", color=color)
                    ax.annotate(f"{wl:g}", (ph[k], db[k]), textcoords="offset points", xytext=(4, 2), fontsize=7, color=color)
        m = loop.margins()
        if math.isfinite(m.gain_crossover_rad_s):
            ax.plot(-180 + m.phase_margin_deg, 0.0, "o", mfc="none", color=color, ms=7)
        if math.isfinite(m.gain_margin_db):
            ax.plot(-180.0, -m.gain_margin_db, "s", mfc="none", color=color, ms=7)
    ax.plot(-180, 0, "k+", ms=12, mew=1.5)
    ax.set_xlim(-360, 0)
    ax.set_ylim(-50, 50)
    ax.set_xticks(range(-360, 1, 45))
    ax.set_xlabel("open-loop phase [deg]")
    ax.set_ylabel("open-loop gain [dB]")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="upper left")
    ax.set_title(title, fontsize=8.5)


def case(key: str, out, p: Params) -> dict:
    joint, table_name, what = CASES[key]
    t0 = time.perf_counter()
    cont = Loop.from_params(p, joint, discrete=False)
    disc = cont.with_discrete(True)
    mc, md = cont.margins(), disc.margins()
    lead_w, lead_ph = cont.controller.lead_max_phase
    delayed = Loop.from_params(p.replace({"controller.delay_frames": 1}), joint, discrete=True)

    # Figure 5.11: Nichols
    fig, ax = plt.subplots(figsize=(7.5, 6))
    _nichols(ax, {"continuous: eq. 5.1 x P(s)": cont, "discrete: 15 ms, ZOH plant, control.PID": disc},
             f"Open-loop Nichols chart, {table_name} PID on the {what} model (Figure 5.11); labels in rad/s;\n"
             f"circle: gain crossover, square: phase crossover. {NOTE}")
    save_figure(fig, out / f"nichols_{key}.png")

    # Figure 5.12: closed-loop Bode with the prefilter
    w = np.geomspace(0.3, disc.nyquist_rad_s * 0.999, 1500)
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(7.5, 6.5), sharex=True)
    for loop, style, name in ((cont, "-", "continuous"), (disc, "--", "15 ms")):
        for pre, color in ((False, "tab:gray"), (True, "tab:blue")):
            T = loop.closed_loop(w, pre)
            a1.semilogx(w, 20 * np.log10(np.abs(T)), style, color=color, label=f"{name}, {'with' if pre else 'without'} prefilter")
            a2.semilogx(w, np.degrees(np.unwrap(np.angle(T))), style, color=color)
    bw = p["controller.prefilter_bandwidth"]
    a1.semilogx(w, 20 * np.log10(np.abs(bw / (1j * w + bw))), ":", color="tab:green", label=f"prefilter {bw:g}/(s+{bw:g})")
    a1.axhline(-3, color="0.6", lw=0.6)
    a1.set_ylim(-40, 15)
    a1.set_ylabel("closed-loop gain [dB]")
    a2.set_ylabel("phase [deg]")
    a2.set_xlabel("frequency [rad/s]")
    for a in (a1, a2):
        a.grid(alpha=0.3, which="both")
    a1.legend(fontsize=7, loc="lower left")
    fig.suptitle(f"Closed loop, {table_name} PID on the {what} model, with and without the prefilter (Figure 5.12)\n{NOTE}", fontsize=8.5)
    fig.tight_layout()
    save_figure(fig, out / f"closed_loop_{key}.png")

    # Figure 5.13: step response, linear vs twin
    tc, yc = cont.step(STEP_S)
    td, yd = disc.step(STEP_S)
    _, ud = disc.current_step(STEP_S)
    stall = p[f"{joint}.supply_voltage"] / p[f"{joint}.resistance"]
    small = math.floor(0.9 * stall / np.abs(ud).max() * 1000.0) / 1000.0  # largest step whose linear current peak stays within 0.9 V/R
    steps = {}
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(7.5, 6.5), sharex=True, gridspec_kw={"height_ratios": [2, 1]})
    a1.plot(tc, yc, "-", color="0.3", label="linear, continuous")
    a1.plot(td, yd, "o-", ms=2.5, color="0.6", label="linear, 15 ms")
    for size, color in ((small, "tab:blue"), (0.1, "tab:red")):
        t, y, u = _twin_step(joint, size, p)
        n = min(len(t), len(yd))
        steps[f"{size:g}"] = {
            "size_rad": size,
            "twin": StepMetrics.of(t, y, size).to_dict(),
            "twin_peak_current_A": float(np.abs(u).max()),
            "linear_peak_current_A": float(np.abs(ud).max() * size),
            "rms_difference_to_linear_15ms_pct": float(np.sqrt(np.mean((y[:n] / size - yd[:n]) ** 2)) * 100.0),
        }
        a1.plot(t, y / size, "-", color=color, label=f"twin, {size * 1000:g} mrad step")
        a2.plot(t, u, "-", color=color)
    a2.plot(td, ud * small, ":", color="tab:blue", label=f"linear, {small * 1000:g} mrad")
    a2.axhline(stall, color="0.5", lw=0.7, ls="--", label="V/R stall current")
    a2.axhline(-stall, color="0.5", lw=0.7, ls="--")
    a1.set_ylabel("angle / step size")
    a2.set_ylabel("current command [A]")
    a2.set_xlabel("time from the step [s]")
    a1.set_xlim(0, 0.8)
    for a in (a1, a2):
        a.grid(alpha=0.3)
    a1.legend(fontsize=7)
    a2.legend(fontsize=7)
    fig.suptitle(f"Closed-loop step response with the prefilter, {table_name} PID, {what} (Figure 5.13)\n"
                 "linear model vs the twin (friction, backlash, 12 V supply clamp)", fontsize=8.5)
    fig.tight_layout()
    save_figure(fig, out / f"step_{key}.png")

    return {
        "joint": joint,
        "controller": {"table": table_name, "kp_A_per_rad": cont.controller.kp, "Ti_s": cont.controller.ti, "Td_s": cont.controller.td,
                       "alpha": cont.controller.alpha, "lead_max_phase_rad_s": lead_w, "lead_max_phase_deg": lead_ph},
        "plant": cont.plant.summary(),
        "margins_continuous": mc.to_dict(),
        "margins_discrete_15ms": md.to_dict(),
        "poles_continuous": _pole_summary(cont),
        "poles_discrete_15ms": _pole_summary(disc),
        "bandwidth_rad_s": {"continuous_with_prefilter": cont.bandwidth_rad_s(True), "continuous_without": cont.bandwidth_rad_s(False),
                            "discrete_with_prefilter": disc.bandwidth_rad_s(True), "discrete_without": disc.bandwidth_rad_s(False)},
        "step_linear": {"continuous": StepMetrics.of(tc, yc, 1.0).to_dict(), "discrete_15ms": StepMetrics.of(td, yd, 1.0).to_dict(),
                        "peak_current_per_rad_A": float(np.abs(ud).max())},
        "step_twin": steps,
        "one_frame_delay": {"largest_pole_magnitude": float(np.abs(delayed.closed_loop_poles()).max()), "stable": delayed.stable},
        "inertia_centring_crossover_on_lead_kgm2": _centring_inertia(cont),
        "wall_s": time.perf_counter() - t0,
    }


def _f(x, fmt=".1f"):
    return "none" if x is None else format(x, fmt)


def main(argv=None) -> int:
    t_start = time.perf_counter()
    out = output_dir("pid_design", argv)
    p = Params()
    cases = {k: case(k, out, p) for k in CASES}
    rows = []
    for k, c in cases.items():
        for name, m in (("continuous", c["margins_continuous"]), ("15 ms discrete", c["margins_discrete_15ms"])):
            pol = c["poles_continuous" if name == "continuous" else "poles_discrete_15ms"]
            dp = pol["least_damped_pair"]
            rows.append([f"{c['controller']['table']} ({c['joint']})", name, _f(m["gain_margin_dB"], ".2f"), _f(m["phase_crossover_rad_s"]),
                         _f(m["phase_margin_deg"]), _f(m["gain_crossover_rad_s"]), _f(m["lower_gain_margin_dB"], ".1f"),
                         _f(m["lower_phase_crossover_rad_s"], ".2f"), "yes" if pol["stable"] else "NO",
                         "-" if dp is None else f"{dp['damping_ratio']:.2f} at {dp['natural_frequency_rad_s']:.0f} rad/s"])
    step_rows = []
    for k, c in cases.items():
        for name, s in (("linear, continuous", c["step_linear"]["continuous"]), ("linear, 15 ms", c["step_linear"]["discrete_15ms"])):
            step_rows.append([c["controller"]["table"], name, "-", _f(s["rise_time_s"] * 1000, ".0f"), _f(s["overshoot_pct"]), _f(s["settling_time_s"], ".3f"), "-"])
        for size, s in c["step_twin"].items():
            m = s["twin"]
            step_rows.append([c["controller"]["table"], f"twin, {float(size) * 1000:g} mrad", f"{s['twin_peak_current_A']:.1f} (linear {s['linear_peak_current_A']:.1f})",
                              _f(None if m["rise_time_s"] is None else m["rise_time_s"] * 1000, ".0f"), _f(m["overshoot_pct"]),
                              "not within %g s" % STEP_S if m["settling_time_s"] is None else f"{m['settling_time_s']:.3f}",
                              f"{s['rms_difference_to_linear_15ms_pct']:.1f}"])
    a, cc = cases["arm"], cases["core"]
    design_rows = []
    for c in (a, cc):
        design_rows.append([c["controller"]["table"], f"{c['controller']['lead_max_phase_rad_s']:.1f} rad/s ({c['controller']['lead_max_phase_deg']:.0f} deg)",
                            f"{c['margins_continuous']['gain_crossover_rad_s']:.1f}", f"{c['plant']['inertia_kgm2']:.2f}",
                            f"{c['inertia_centring_crossover_on_lead_kgm2']:.1f}",
                            f"{c['bandwidth_rad_s']['continuous_without']:.0f} / {c['bandwidth_rad_s']['continuous_with_prefilter']:.0f}",
                            f"{c['bandwidth_rad_s']['discrete_without']:.0f} / {c['bandwidth_rad_s']['discrete_with_prefilter']:.0f}",
                            f"{c['one_frame_delay']['largest_pole_magnitude']:.3f}"])
    wall = time.perf_counter() - t_start
    report = f"""# PID controller design plots (Section 5.3.3, Figures 5.11-5.13)

The Table A.3 (arm and gripper joints) and Table A.4 (core joint) controllers of eq. 5.1,
G(s) = k_p (s T_i + 1)/(s T_i) (s T_d + 1)/(s T_d alpha + 1), on the twin's linearised actuator models
(plant current command -> joint angle, rear arm joint and core joint at the home pose, `plir_twin.identify.design`), continuous
and as the twin runs them (15 ms frames: ZOH plant, control.PID's Tustin lead and backward-Euler integral, no extra
delay, `controller.delay_frames` = 0), with the prefilter F_pre(s) = 40/(s+40) before the summing junction (Figure 5.14).
No hardware data are involved. Analysis with numpy/scipy (`plir_twin.identify.design` says why not python-control).

## What the dissertation says, beside what the twin's models give

| | dissertation (Section 5.3.3) | this reproduction |
|---|---|---|
| margins | "satisfactory gain and phase margins, with sufficient performance"; no numbers | table below: continuous PM {a['margins_continuous']['phase_margin_deg']:.0f} / {cc['margins_continuous']['phase_margin_deg']:.0f} deg (arm / core), 15 ms PM {a['margins_discrete_15ms']['phase_margin_deg']:.0f} / {cc['margins_discrete_15ms']['phase_margin_deg']:.0f} deg, GM {a['margins_discrete_15ms']['gain_margin_dB']:.1f} / {cc['margins_discrete_15ms']['gain_margin_dB']:.1f} dB |
| prefilter | first-order low pass, corner 40 rad/s, removes high-frequency gain (Figure 5.12) | same F_pre; closed-loop -3 dB bandwidth (15 ms) {a['bandwidth_rad_s']['discrete_without']:.0f} -> {a['bandwidth_rad_s']['discrete_with_prefilter']:.0f} rad/s (arm), {cc['bandwidth_rad_s']['discrete_without']:.0f} -> {cc['bandwidth_rad_s']['discrete_with_prefilter']:.0f} rad/s (core) |
| step response | "good system performance and stability" (Figure 5.13); no numbers | linear 15 ms overshoot {a['step_linear']['discrete_15ms']['overshoot_pct']:.0f}% (arm), {cc['step_linear']['discrete_15ms']['overshoot_pct']:.0f}% (core); continuous {a['step_linear']['continuous']['overshoot_pct']:.0f}% / {cc['step_linear']['continuous']['overshoot_pct']:.0f}% |
| design tool | MATLAB SISOTool on the linearised Simulink model | numpy/scipy on the linearised twin plant |

Why the numbers are what they are. The lead networks put their largest phase lead at 1/(T_d sqrt(alpha)); with the
twin's plant (the Table A.1/A.2 armature reflected through the gear dominates the inertia) the Table A.3/A.4 gains put
the gain crossover {a['margins_continuous']['gain_crossover_rad_s'] / a['controller']['lead_max_phase_rad_s']:.1f} (arm) and {cc['margins_continuous']['gain_crossover_rad_s'] / cc['controller']['lead_max_phase_rad_s']:.1f} (core) times higher, where the lead's phase has fallen off:

{table(["controller", "lead's largest phase at", "gain crossover (continuous) [rad/s]", "plant J [kg m^2]", "J that would put the crossover on the lead's peak [kg m^2]", "CL bandwidth cont. without / with F_pre [rad/s]", "CL bandwidth 15 ms without / with F_pre [rad/s]", "largest CL pole with a 1-frame delay"], design_rows)}

So on the twin's arm plant the continuous loop keeps a fair phase margin, but at 15 ms the hold's lag at the
crossover (w_c T/2 = {math.degrees(a['margins_discrete_15ms']['gain_crossover_rad_s'] * p['simulation.control_period'] / 2):.0f} deg for the arm at {a['margins_discrete_15ms']['gain_crossover_rad_s']:.0f} rad/s) takes most of it, and a one-frame delay
(Section 5.2.2's full-frame exchange) makes the arm loop unstable, as control.py's docstring says. The dissertation's
Simulink plant must have had more inertia at the joint or less gain per ampere (it is not given); whether its
figures were of the continuous or the discrete loop is not stated. The twin itself is better damped than its linear
model: Coulomb friction adds the equivalent damping seen in the sine sweep (experiments/bode.py).

## Margins

Upper gain margin at the -180 deg crossing above the gain crossover; lower gain margin: the gain reduction that
destabilises (the open loops have an integrator and, at home, a slightly negative gravity stiffness, so an unstable
real pole; closed-loop stability is decided from the closed-loop poles).

{table(["controller", "loop", "GM [dB]", "at [rad/s]", "PM [deg]", "gain crossover [rad/s]", "lower GM [dB]", "at [rad/s]", "closed loop stable", "least damped CL pair (zeta at w_n)"], rows)}

## Step response (with the prefilter)

Twin: the closed-loop twin (friction, backlash, 12 V supply clamp, ideal sensors) at the home pose, step of the
stated size on the one joint; the smaller step is the largest whose linear current peak stays within 0.9 V/R.
RMS difference: of the normalised twin response from the linear 15 ms one, over the {STEP_S:g} s shown.

{table(["controller", "response", "peak current command [A]", "rise 10-90% [ms]", "overshoot [%]", "settling 2% [s]", "RMS diff. to linear [% of step]"], step_rows)}

The twin's step differs from the linear one because the linear model has no friction (it damps the twin's overshoot
and holds small steps short of the set-point until the integrator winds up, Section 6.1.1), no backlash and no
supply clamp (the 100 mrad step asks for several times the stall current in its first frames).

Figures: `nichols_arm.png`, `nichols_core.png` (Figure 5.11), `closed_loop_arm.png`, `closed_loop_core.png`
(Figure 5.12), `step_arm.png`, `step_core.png` (Figure 5.13).

Run time: {wall:.1f} s.
"""
    write_metrics(out, {"controllers": cases, "wall_s": wall})
    write_text_atomic(out / "report.md", report)
    print(report)
    return 0


if __name__ == "__main__":
    sys.exit(main())
