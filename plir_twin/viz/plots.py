"""Matplotlib figures (PNG, off-screen): one figure per quantity, one panel per joint.

Every figure takes a list of (label, record) pairs, so commanded, simulated and "actual"
curves share one set of axes, and draws the limits where the quantity has one.
"""

from __future__ import annotations

import io
from dataclasses import replace
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from plir_twin.io import write_bytes_atomic  # noqa: E402

QUANTITIES = {
    "angle": ("theta", "joint angle [rad]"),
    "velocity": ("theta_dot", "joint velocity [rad/s]"),
    "acceleration": ("theta_ddot", "joint acceleration [rad/s$^2$]"),
    "torque": ("tau", "joint torque [N m]"),
    "current": ("current", "actuator current [A]"),
}


def save_figure(fig, path: str | Path, dpi: int = 110) -> Path:
    """Write a figure to PNG atomically and close it."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi, bbox_inches="tight")
    plt.close(fig)
    return write_bytes_atomic(path, buf.getvalue())


def joint_panels(series, quantity: str, title: str = "", limits: dict | None = None, note: str = ""):
    """A figure with one panel per joint of ``quantity`` for each (label, record) in ``series``.

    ``limits`` maps a joint name to a limit drawn as +-value (torque) or to an array over
    the first record's time grid (speed limit). ``note`` is printed under the title (for
    instance that "actual" curves come from the lab stand-in).
    """
    attr, ylabel = QUANTITIES[quantity]
    joints = series[0][1].joints
    fig, axes = plt.subplots(len(joints), 1, figsize=(7.5, 2.1 * len(joints)), sharex=True)
    for k, (ax, joint) in enumerate(zip(np.atleast_1d(axes), joints)):
        for label, rec in series:
            ax.plot(rec.time_s, getattr(rec, attr)[:, k], label=label)
        lim = (limits or {}).get(joint)
        if lim is not None:
            t0 = series[0][1].time_s
            lim_arr = np.broadcast_to(np.asarray(lim, float), t0.shape)
            ax.plot(t0, lim_arr, "k--", lw=0.8, label="limit")
            ax.plot(t0, -lim_arr, "k--", lw=0.8)
        ax.set_ylabel(f"{joint}\n{ylabel}", fontsize=8)
        ax.grid(alpha=0.3)
    axes = np.atleast_1d(axes)
    axes[-1].set_xlabel("time [s]")
    axes[0].legend(fontsize=7, loc="best")
    fig.suptitle(title + (f"\n{note}" if note else ""), fontsize=10)
    fig.tight_layout()
    return fig


def comparison_figures(out, prefix: str, commanded, simulated, actual, title: str, note: str, torque_limits: dict) -> list:
    """The four figures of a lab-test reproduction (Figures 6.1, 6.2, 6.8-6.12): joint angle, velocity,
    torque and current, each with commanded (or ID-model), simulated and actual curves; PNGs named
    ``{prefix}{quantity}.png`` in ``out``."""
    from pathlib import Path

    paths = []
    for quantity, first, third, lim in (
        ("angle", "commanded", "actual", None),
        ("velocity", "commanded", "actual (from measured angles)", None),
        ("torque", "ID model", "actual (k_phi r i)", torque_limits),
        ("current", "ID model", "actual", None),
    ):
        series = [(first, commanded), ("simulated", simulated), (third, actual)]
        if quantity == "torque" and "tau_motor" in simulated.signals:
            # the simulated torque is the gear mesh torque (what the limit applies to); a log of currents can
            # only show k_phi r i, so the simulation's k_phi r i is drawn beside it, like for like
            motor = replace(simulated, tau_static=np.zeros_like(simulated.tau), tau_dynamic=simulated.signals["tau_motor"])
            series = [(first, commanded), ("simulated (gear mesh)", simulated), ("simulated (k_phi r i)", motor), (third, actual)]
        fig = joint_panels(series, quantity, f"{title}: joint {quantity}", lim, note=note)
        paths.append(save_figure(fig, Path(out) / f"{prefix}{quantity}.png"))
    return paths


def fan_chart(time_s, series, joints, title: str, ylabel: str, note: str = ""):
    """Percentile bands over time of an ensemble: ``series`` (n, K, len(joints)) on ``time_s`` (K,); one panel per
    joint with the median, the 25-75% and the 5-95% bands."""
    series = np.asarray(series, float)
    fig, axes = plt.subplots(len(joints), 1, figsize=(7.5, 2.1 * len(joints)), sharex=True)
    axes = np.atleast_1d(axes)
    p5, p25, p50, p75, p95 = np.percentile(series, [5, 25, 50, 75, 95], axis=0)
    for k, (ax, joint) in enumerate(zip(axes, joints)):
        ax.fill_between(time_s, p5[:, k], p95[:, k], color="C0", alpha=0.2, lw=0, label="5-95%")
        ax.fill_between(time_s, p25[:, k], p75[:, k], color="C0", alpha=0.4, lw=0, label="25-75%")
        ax.plot(time_s, p50[:, k], color="C0", lw=1.0, label="median")
        ax.set_ylabel(f"{joint}\n{ylabel}", fontsize=8)
        ax.grid(alpha=0.3)
    axes[-1].set_xlabel("time [s]")
    axes[0].legend(fontsize=7, loc="best")
    fig.suptitle(f"{title} ({len(series)} samples)" + (f"\n{note}" if note else ""), fontsize=10)
    fig.tight_layout()
    return fig


def path_fan(paths, boxes, title: str, note: str = "", highlight=None):
    """The gripper paths of an ensemble, ``paths`` (n, K, 3) in the line frame, over the obstacle ``boxes`` ((lo, hi)
    pairs): a side view (z, x) and a top view (z, y). ``highlight``: indices of paths drawn in red (collisions)."""
    fig, axes = plt.subplots(2, 1, figsize=(7.5, 6.0), sharex=True)
    red = set(highlight or ())
    for ax, axis, label in ((axes[0], 0, "x (up) [m]"), (axes[1], 1, "y (lateral) [m]")):
        for lo, hi in boxes:
            ax.add_patch(plt.Rectangle((lo[2], lo[axis]), hi[2] - lo[2], hi[axis] - lo[axis], color="0.5", alpha=0.5, lw=0))
        for i, p in enumerate(paths):
            ax.plot(p[:, 2], p[:, axis], color="C3" if i in red else "C0", lw=0.6, alpha=0.9 if i in red else 0.3)
        ax.axhline(0.0, color="k", lw=0.8)  # the line
        ax.set_ylabel(label)
        ax.set_aspect("equal", adjustable="datalim")
        ax.grid(alpha=0.3)
    axes[-1].set_xlabel("z (along the line) [m]")
    extra = f", {len(red)} colliding in red" if red else ""
    fig.suptitle(f"{title} ({len(paths)} samples{extra}; grey: obstacle boxes)" + (f"\n{note}" if note else ""), fontsize=10)
    fig.tight_layout()
    return fig


def histogram(values, title: str, xlabel: str, note: str = "", marks: dict | None = None):
    """A histogram of ``values`` with vertical lines at ``marks`` ({label: value})."""
    fig, ax = plt.subplots(figsize=(6.5, 3.8))
    values = np.asarray(values, float)
    ax.hist(values, bins=max(5, min(40, int(np.sqrt(len(values))) * 2)), color="C0", alpha=0.8)
    for k, (label, v) in enumerate((marks or {}).items()):
        ax.axvline(v, color=f"C{k + 1}", lw=1.2, label=f"{label} {v:.3g}")
    if marks:
        ax.legend(fontsize=8)
    ax.set_xlabel(xlabel)
    ax.set_ylabel("samples")
    ax.grid(alpha=0.3)
    ax.set_title(title + (f"\n{note}" if note else ""), fontsize=10)
    fig.tight_layout()
    return fig
