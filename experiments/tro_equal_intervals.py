"""Equal-interval solutions of TRO trajectories 1 and 2 (Section 4.1) beside the dissertation's numbers."""

from __future__ import annotations

import sys

from _common import SCENARIOS, output_dir, table, write_metrics

from plir_twin.io import write_text_atomic
from plir_twin.params import Params
from plir_twin.scenario import load
from plir_twin.sim.solver import solve
from plir_twin.viz.plots import joint_panels, save_figure

DISSERTATION = {  # Section 4.1.3: non-optimised cost and trajectory time
    "tro_trajectory_1": {"charge_C": 2.52, "duration_s": 1.98},
    "tro_trajectory_2": {"charge_C": 1.74, "duration_s": 1.42},
}


def main(argv=None) -> int:
    out = output_dir("tro_equal_intervals", argv)
    metrics, rows = {}, []
    for key, ref in DISSERTATION.items():
        rec = solve(load(SCENARIOS / f"{key}.toml"))
        rec.write_outputs(out / key)
        limits = {j: Params()[f"{j}.torque_limit"] for j in rec.joints}
        save_figure(joint_panels([("commanded (ID model)", rec)], "torque", f"{rec.name}: equal intervals, time-scaled", limits), out / f"{key}_torque.png")
        save_figure(joint_panels([("commanded", rec)], "velocity", f"{rec.name}: joint velocities"), out / f"{key}_velocity.png")
        m = {
            "twin": {"charge_C": rec.charge_C, "duration_s": rec.duration_s, "binding_limit": rec.binding_limit, "limit_ratio": rec.limit_ratio},
            "dissertation": ref,
        }
        m["relative_difference"] = {k: m["twin"][k] / ref[k] - 1.0 for k in ("charge_C", "duration_s")}
        metrics[key] = m
        rows.append([rec.name, ref["duration_s"], rec.duration_s, ref["charge_C"], rec.charge_C, rec.binding_limit])
    write_metrics(out, metrics)
    report = f"""# TRO trajectories 1 and 2 with equal intervals (Section 4.1)

Equal unscaled intervals (kappa = 0.1 s), time-scaled on the twin's ID model until the binding limit is
reached. Dissertation values from Section 4.1.3 (its own ID model of the physical robot).

{table(["trajectory", "dissertation time [s]", "twin time [s]", "dissertation J [C]", "twin J [C]", "twin binding limit"], rows)}

Why they differ: the twin's link lengths and masses are not in the dissertation and were chosen
(models/README.md); with them the static torques, and so the actuator currents, are larger than the
dissertation's ID model implies (its 2.52 C over 1.98 s leaves about 0.5 A for all four actuators after
I_C = 0.75 A), and the speed limit from the chosen 12 V supply binds earlier. Fitting geometry, masses and
supply voltage to these numbers is the calibration experiment (`calibrate_thesis`).
"""
    write_text_atomic(out / "report.md", report)
    print(report)
    return 0


if __name__ == "__main__":
    sys.exit(main())
