"""The sensor path's share of the closed loop's currents and charge (issue 15 items 3 and 4; Sections 5.3.1, 5.3.2, 6.1.1).

    python experiments/sensor_path.py [--out DIR]

The dissertation's Simulink model, which predicted the lab currents (Sections 6.1, 7.1), included "sensor noise and
quantisation" (Section 5.3.2); the lab's position noise propagated "through the controller and out to the actuators"
(Section 6.1.1). This experiment measures how much of the twin's current and charge that path makes, by playing the
same command on the closed loop (default parameters, one noise draw, seed 0, no dropped packets) with

- ideal sensors;
- the lab's sensor model (``sensors.*``: the potentiometer at 12 effective bits over 300 degrees with 0.3 mrad of
  Gaussian noise, the current ADC at 10 bits with 0.05 A);
- each part of it alone: the angle's quantisation, the angle's noise, the current sensor only;
- the raw 10-bit angle ADC without the averaging (Section 5.3.1's converter);
- the lab's sensor model with the Table A.3/A.4 lead network removed (``derivative_time`` 0, a counterfactual: the
  controller is then a PI, not the dissertation's), which shows where the ADC steps are amplified;

and the lab stand-in (the twin with hidden perturbations, the lab's sensors and dropped packets; not hardware) beside
them. Cases: the suspension clamp at Section 6.1.1's interval times [0.7, 0.6, 0.5] s, the jumper at its time-scaled
baseline, and trajectory 1 at [1.2, 0.7] s, where Table 4.2 gives the Simulink model's charge (6.71 C against the ID
model's 2.10-2.14 C: a ratio of about 3.2).
"""

from __future__ import annotations

import sys
import time

from _common import SCENARIOS, output_dir, table, write_metrics

from plir_twin.io import write_text_atomic
from plir_twin.params import Params
from plir_twin.scenario import load
from plir_twin.sim import labstandin
from plir_twin.sim.closed_loop import Options, simulate
from plir_twin.sim.solver import command_at, solve

JOINTS = ("gripper", "rear_arm", "core", "front_arm")
SEED = 0
NOTE = "simulated: the twin (MuJoCo) and its lab stand-in, not hardware"
#: (key, label, overlay, ideal sensors)
VARIANTS = (
    ("ideal", "ideal sensors", {}, True),
    ("lab", "the lab's sensor model (sensors.*)", {}, False),
    ("angle_quantisation", "angle quantisation only (no angle noise)", {"sensors.angle_noise": 0.0}, False),
    ("angle_noise", "angle noise only (24-bit angle ADC)", {"sensors.angle_bits": 24}, False),
    ("current_sensor", "current sensor only (ideal angle)", {"sensors.angle_noise": 0.0, "sensors.angle_bits": 24}, False),
    ("raw_10_bit", "raw 10-bit angle ADC, no averaging", {"sensors.angle_bits": 10}, False),
    ("no_lead", "the lab's sensor model, lead removed (PI; counterfactual)", {f"{j}.derivative_time": 0.0 for j in JOINTS}, False),
)
#: Table 4.2: the Simulink model's and the ID model's ITO minima (global 2.10 C, optimiser 2.14 C) of trajectory 1.
TABLE_4_2 = {"simulink_C": 6.71, "id_C": (2.10, 2.14)}


def cases(p: Params) -> list[tuple[str, str, object]]:
    clamp = load(SCENARIOS / "clamp.toml")
    jumper = load(SCENARIOS / "jumper.toml")
    traj1 = load(SCENARIOS / "ito_trajectory_1.toml")
    return [("clamp", "suspension clamp at [0.7, 0.6, 0.5] s (Section 6.1.1)", command_at(clamp, [0.7, 0.6, 0.5], p)),
            ("jumper", "jumper at its time-scaled baseline (Section 6.2)", solve(jumper, p).command),
            ("trajectory_1", "trajectory 1 at [1.2, 0.7] s (Table 4.2's Simulink optimum)", command_at(traj1, [1.2, 0.7], p))]


def _summary(rec, window=None) -> dict:
    s = labstandin.current_summary(rec, window or rec.trajectory_window_s)
    return {"J_C": rec.charge_C, "median_A": s["median_A"], "p95_A": s["p95_A"], "under_5A": s["under_5A"],
            "isolated_spikes": s["isolated_spikes"]}


def run_case(command, p: Params) -> dict:
    out, records = {}, {}
    for key, _, overlay, ideal in VARIANTS:
        records[key] = simulate(command, p.replace(overlay) if overlay else p, Options(ideal_sensors=ideal, seed=SEED))
        out[key] = _summary(records[key])
    window = records["ideal"].trajectory_window_s
    log = labstandin.run(command, base=p)
    actual = labstandin.record_from_log(log, p, command.gripper)
    out["stand_in"] = {**_summary(actual, window), "J_C": labstandin.window_charge(log, window, p["battery.component_current"])}
    from plir_twin.sim.evaluator import IDModelEvaluator

    out["id_J_C"] = IDModelEvaluator(p).evaluate(command).charge_C
    return out


def _rows(m: dict) -> list[list[str]]:
    ideal = m["ideal"]["J_C"]
    rows = []
    for key, label, _, _ in VARIANTS + (("stand_in", "lab stand-in (hidden perturbation, lab sensors, dropped packets)", None, None),):
        v = m[key]
        rows.append([label, f"{v['J_C']:.2f}", f"{v['J_C'] / ideal:.2f}", f"{v['median_A']:.2f}", f"{v['p95_A']:.2f}",
                     f"{v['under_5A']:.0%}", str(v["isolated_spikes"])])
    return rows


def main(argv=None) -> int:
    t0 = time.perf_counter()
    out = output_dir("sensor_path", argv)
    p = Params()
    metrics = {"note": NOTE, "seed": SEED, "table_4_2": TABLE_4_2, "cases": {}}
    sections = []
    for key, label, command in cases(p):
        m = run_case(command, p)
        metrics["cases"][key] = m
        head = ["closed loop", "J [C]", "J / ideal", "total current median [A]", "95th pct [A]", "frames under 5 A", "isolated spikes"]
        extra = ""
        if key == "trajectory_1":
            extra = (f"\nClosed loop / ID model (ID J = {m['id_J_C']:.2f} C): ideal sensors {m['ideal']['J_C'] / m['id_J_C']:.2f}, "
                     f"the lab's sensor model {m['lab']['J_C'] / m['id_J_C']:.2f}; Table 4.2's minima, both 1.90 s trajectories: Simulink / ID "
                     f"{TABLE_4_2['simulink_C']} / {TABLE_4_2['id_C'][1]} = {TABLE_4_2['simulink_C'] / TABLE_4_2['id_C'][1]:.2f} "
                     f"(its Simulink model had sensor noise and quantisation).\n")
        sections.append(f"## {label}\n\n{table(head, _rows(m))}\n{extra}")
    metrics["wall_s"] = time.perf_counter() - t0
    write_metrics(out, metrics)
    write_text_atomic(out / "report.md", f"""# The sensor path's share of the closed loop's current and charge

{NOTE}. Default parameters; one noise draw (seed {SEED}); no dropped packets except in the stand-in. "Usually under 5 A":
Section 2.6.2; the total actuator current is compared by its median over the trajectory window.

{chr(10).join(sections)}
Reading: the angle path makes the difference. The potentiometer's ADC steps and noise pass through the Table A.3/A.4
lead network, whose high-frequency gain is k_p / alpha (Tustin's first sample about 6.7 k_p on the arms, 20 k_p on the
core): one 12-bit step (1.28 mrad) asks an arm motor for about 3 A, and the raw 10-bit converter's step for four times
that. The current sensor adds nothing measurable (the controller does not read it). Removing the lead (a
counterfactual, not Table A.3/A.4) does not remove that cost: without its phase lead the loop is less damped and
draws more. The sensor model's values are chosen (models/README.md: 12 effective bits from averaging the 10-bit ADC,
0.3 mrad of noise left after it); the dissertation does not quantify its oscillator noise (Section 6.1.1). With the
lab's sensor model the twin's closed loop / ID ratio at Table 4.2's point is close to the Simulink model's, and its
charge is close to the stand-in's (which differs by its hidden perturbation and dropped packets): the prediction to
compare a lab log with is the one with the sensor model, as the Simulink model's was.

Took {metrics['wall_s']:.1f} s.
""")
    print(f"sensor_path: {metrics['wall_s']:.1f} s; report {out / 'report.md'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
