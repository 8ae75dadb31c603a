"""Cubic vs quintic B-splines: start/end torque (Section 2.3.3, Figures 2.9 and 2.10)."""

from __future__ import annotations

import sys

import numpy as np
from _common import output_dir, table, write_metrics

from plir_twin.io import write_text_atomic
from plir_twin.params import Params
from plir_twin.scenario import from_waypoints
from plir_twin.sim.solver import solve
from plir_twin.viz.plots import joint_panels, save_figure

WAYPOINTS = [(0, 0, 0.2), (0, 0.1, 0.4), (0, 0.1, 0.6), (0, 0, 0.8)]  # Section 2.3.3


def main(argv=None) -> int:
    out = output_dir("cubic_vs_quintic", argv)
    p = Params()
    recs = {d: solve(from_waypoints(WAYPOINTS, degree=d, name=f"degree {d}"), p) for d in (3, 5)}
    limits = {j: p[f"{j}.torque_limit"] for j in recs[5].joints}
    for d, rec in recs.items():
        save_figure(joint_panels([(f"degree {d}", rec)], "torque", f"Section 2.3.3 waypoints, degree {d} B-spline (time-scaled, ID model)", limits), out / f"torque_degree{d}.png")
    save_figure(joint_panels([("cubic", recs[3]), ("quintic", recs[5])], "acceleration", "Joint accelerations: the cubic starts and stops with a jump"), out / "acceleration.png")
    metrics, rows = {}, []
    for d, rec in recs.items():
        start = np.abs(rec.tau_dynamic[0]).max()
        end = np.abs(rec.tau_dynamic[-1]).max()
        acc0 = np.abs(rec.theta_ddot[0]).max()
        metrics[f"degree_{d}"] = {
            "dynamic_torque_at_start_Nm": float(start),
            "dynamic_torque_at_end_Nm": float(end),
            "acceleration_at_start_rad_s2": float(acc0),
            "duration_s": rec.duration_s,
            "charge_C": rec.charge_C,
            "binding_limit": rec.binding_limit,
        }
        rows.append([f"degree {d}", float(start), float(end), float(acc0), rec.duration_s, rec.charge_C])
    write_metrics(out, metrics)
    report = f"""# Cubic vs quintic B-spline (Section 2.3.3, Figures 2.9/2.10)

Waypoints (0, 0, 0.2), (0, 0.1, 0.4), (0, 0.1, 0.6), (0, 0, 0.8), interpolated, equal intervals, time-scaled
on the twin's ID model. A cubic spline with zero end velocity cannot also have zero end acceleration, so its
dynamic torque jumps at t = 0 and at the end (the shock of Figure 2.9); the quintic starts and ends at zero
(Figure 2.10). The dissertation shows this qualitatively (no numbers are given for these figures).

{table(["spline", "max dynamic torque at start [N m]", "at end [N m]", "max acceleration at start [rad/s^2]", "duration [s]", "J [C]"], rows)}
"""
    write_text_atomic(out / "report.md", report)
    print(report)
    return 0


if __name__ == "__main__":
    sys.exit(main())
