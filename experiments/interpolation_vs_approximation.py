"""Waypoint interpolation vs approximation: top view of the end-effector path (Section 2.3.2, Figures 2.7/2.8)."""

from __future__ import annotations

import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from _common import output_dir, table, write_metrics  # noqa: E402

from plir_twin.io import write_text_atomic  # noqa: E402
from plir_twin.scenario import from_waypoints  # noqa: E402
from plir_twin.sim.solver import solve  # noqa: E402
from plir_twin.viz.plots import save_figure  # noqa: E402

WAYPOINTS = [(0, 0, 0.2), (0, 0.1, 0.4), (0, 0.1, 0.6), (0, 0, 0.8)]


def _distance_to_waypoints(path, waypoints):
    return [float(np.min(np.linalg.norm(path - np.asarray(w), axis=1))) for w in waypoints]


def main(argv=None) -> int:
    out = output_dir("interpolation_vs_approximation", argv)
    recs = {f: solve(from_waypoints(WAYPOINTS, fit=f, name=f)) for f in ("interpolate", "approximate")}
    fig, ax = plt.subplots(figsize=(7, 4))
    wp = np.array(WAYPOINTS)
    for f, rec in recs.items():
        ax.plot(rec.ee_path[:, 2], rec.ee_path[:, 1], label=f"{f} (end-effector path)")
    ax.plot(wp[:, 2], wp[:, 1], "k+", ms=12, mew=2, label="waypoints")
    ax.set_xlabel("z along the line [m]")
    ax.set_ylabel("y lateral [m]")
    ax.set_title("Top view of the end-effector path (Figures 2.7/2.8)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_aspect("equal")
    save_figure(fig, out / "top_view.png")
    metrics, rows = {}, []
    for f, rec in recs.items():
        dist = _distance_to_waypoints(rec.ee_path, WAYPOINTS)
        metrics[f] = {"closest_approach_m": dist, "duration_s": rec.duration_s, "charge_C": rec.charge_C, "max_y_m": float(rec.ee_path[:, 1].max())}
        rows.append([f, max(dist[1:-1]), float(rec.ee_path[:, 1].max()), rec.duration_s, rec.charge_C])
    write_metrics(out, metrics)
    report = f"""# Interpolation vs approximation (Section 2.3.2, Figures 2.7/2.8)

Interpolation passes through every waypoint; approximation uses the waypoints as control points, passes the
first and last and cuts the corners at the intermediate ones, which is why the dissertation interpolates
around obstacles. Distances are from the sampled path (15 ms) to the intermediate waypoints.

{table(["fit", "max miss of an intermediate waypoint [m]", "max lateral reach y [m]", "duration [s]", "J [C]"], rows)}
"""
    write_text_atomic(out / "report.md", report)
    print(report)
    return 0


if __name__ == "__main__":
    sys.exit(main())
