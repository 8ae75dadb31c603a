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

#: How each kind of curve is drawn, by its label's first word: the commanded (or ID-model) curve wide and pale at the
#: bottom, the simulated one narrower above it, the "actual" one thin on top, so that each stays visible where they
#: overlap (the simulated one shows as a band round the actual one).
STYLES = {
    "commanded": {"color": "C0", "lw": 3.2, "alpha": 0.45, "zorder": 2},
    "simulated": {"color": "C1", "lw": 1.7, "alpha": 1.0, "zorder": 3},
    "actual": {"color": "C2", "lw": 0.8, "alpha": 0.9, "zorder": 4},
}
_OTHER_STYLES = ({"color": "C3", "lw": 1.0, "ls": "--", "zorder": 3.5}, {"color": "C4", "lw": 1.0, "ls": ":", "zorder": 3.5})
LIMIT_STYLE = {"color": "k", "ls": "--", "lw": 0.9, "zorder": 5}


def save_figure(fig, path: str | Path, dpi: int = 110) -> Path:
    """Write a figure to PNG atomically and close it."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi, bbox_inches="tight")
    plt.close(fig)
    return write_bytes_atomic(path, buf.getvalue())


def _style(label: str, k: int) -> dict:
    """The line style of curve number ``k`` labelled ``label`` (:data:`STYLES`)."""
    word = label.split()[0].lower() if label else ""
    word = "commanded" if word in ("commanded", "id") else word
    return dict(STYLES.get(word) or _OTHER_STYLES[k % len(_OTHER_STYLES)])


def _limit_curve(lim, t_lo: float, t_hi: float) -> tuple[np.ndarray, np.ndarray]:
    """A limit as a curve over [t_lo, t_hi]: a number (constant), or (time_s (K,), value (K,)) held at its first and
    last values beyond its own time grid."""
    if np.ndim(lim) == 0:
        return np.array([t_lo, t_hi]), np.full(2, float(lim))
    t, v = (np.asarray(a, float) for a in lim)
    return np.concatenate([[min(t_lo, t[0])], t, [max(t_hi, t[-1])]]), np.concatenate([[v[0]], v, [v[-1]]])


def _panel(ax, curves, lim, lim_label: str, t_lo: float, t_hi: float, ylabel: str) -> None:
    """One panel: ``curves`` [(label, time, value)], the limit +-``lim`` over the whole time axis, axis labels."""
    for k, (label, t, y) in enumerate(curves):
        ax.plot(t, y, label=label, **_style(label, k))
    if lim is not None:
        t, v = _limit_curve(lim, t_lo, t_hi)
        ax.plot(t, v, label=lim_label, **LIMIT_STYLE)
        ax.plot(t, -v, **LIMIT_STYLE)
    ax.set_xlim(t_lo, t_hi)
    ax.set_ylabel(ylabel, fontsize=8)
    ax.grid(alpha=0.3)


def joint_panels(series, quantity: str, title: str = "", limits: dict | None = None, note: str = "", limit_label: str = "limit",
                 battery_limit_A: float | None = None, time_range: tuple[float, float] | None = None):
    """A figure with one panel per joint of ``quantity`` for each (label, record) in ``series``.

    ``limits`` maps a joint name to a limit drawn as +-value over the whole time axis: a number (the torque limit,
    N m), a (time_s, values) pair (the speed limit of eq. 2.21 on its record's clock, held at its ends beyond it), or an
    array on the first record's time grid. ``battery_limit_A``: with ``quantity`` "current", a last panel of each
    record's battery current (actuators + I_C, A) against this limit (eq. 2.31's peak current). ``note`` is printed
    under the title (for instance that "actual" curves come from the lab stand-in). The legend sits right of the
    first panel, outside the data. ``time_range`` (s): the time axis, by default the span of every record.
    """
    attr, ylabel = QUANTITIES[quantity]
    joints = list(series[0][1].joints)
    t_lo, t_hi = time_range or _span(rec for _, rec in series)
    battery = battery_limit_A is not None and quantity == "current"
    n = len(joints) + battery
    fig, axes = plt.subplots(n, 1, figsize=(7.5, 2.1 * n), sharex=True)
    axes = np.atleast_1d(axes)
    t0 = series[0][1].time_s
    for k, (ax, joint) in enumerate(zip(axes, joints)):
        lim = (limits or {}).get(joint)
        if lim is not None and not isinstance(lim, tuple) and np.ndim(lim) == 1:
            lim = (t0, lim)
        _panel(ax, [(label, rec.time_s, getattr(rec, attr)[:, k]) for label, rec in series], lim, limit_label, t_lo, t_hi, f"{joint}\n{ylabel}")
    if battery:
        curves = [(label, rec.time_s, rec.battery_current) for label, rec in series if rec.battery_current is not None]
        _panel(axes[-1], curves, battery_limit_A, "battery peak current limit (eq. 2.31)", t_lo, t_hi, "battery\ncurrent [A]")
        axes[-1].set_ylim(bottom=0.0)
    axes[-1].set_xlabel("time [s]")
    fig.suptitle(title + (f"\n{note}" if note else ""), fontsize=10)
    fig.tight_layout()
    handles, labels = {}, []
    for ax in axes:  # every curve and limit once, whichever panel has it
        for h, lb in zip(*ax.get_legend_handles_labels()):
            if lb not in handles:
                handles[lb] = h
                labels.append(lb)
    axes[0].legend([handles[lb] for lb in labels], labels, fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)
    return fig


def comparison_figures(out, prefix: str, commanded, simulated, actual, title: str, note: str, torque_limits: dict,
                       battery_limit_A: float | None = None) -> list:
    """The figures of a lab-test reproduction (Figures 6.1, 6.2, 6.8-6.12), PNGs named ``{prefix}{quantity}.png`` in
    ``out``, each panel showing the quantity its limit applies to:

    - angle: commanded, simulated and actual;
    - velocity: the same, against eq. 2.21's speed limit at the simulated current (``simulated.speed_limit``);
    - torque: the ID model's and the simulated gear-mesh torque (``tau_static + tau_dynamic``, the torque the limit ratio
      is computed on, Section 2.3.4.1) against ``torque_limits`` (N m per joint);
    - motor_torque: k_phi r i, the simulated one (``signals["tau_motor"]``) and the actual one (a log of currents shows
      only this), with no limit: it also pays for the motor's inertia and friction before the gears;
    - current: the actuator currents, and a battery panel against ``battery_limit_A`` (eq. 2.31).
    """
    jobs = [("angle", [("commanded", commanded), ("simulated", simulated), ("actual", actual)], {}),
            ("velocity", [("commanded", commanded), ("simulated", simulated), ("actual (from measured angles)", actual)],
             {"limits": _speed_limits(simulated), "limit_label": "speed limit (eq. 2.21, at the simulated current)"}),
            ("torque", [("ID model", commanded), ("simulated (gear mesh)", simulated)],
             {"limits": torque_limits, "limit_label": "gearbox torque limit (Section 2.3.4.1)"})]
    if "tau_motor" in simulated.signals:
        motor = replace(simulated, tau_static=np.zeros_like(simulated.tau), tau_dynamic=simulated.signals["tau_motor"])
        jobs.append(("motor_torque", [("simulated (k_phi r i)", motor), ("actual (k_phi r i)", actual)], {}))
    jobs.append(("current", [("ID model", commanded), ("simulated", simulated), ("actual", actual)], {"battery_limit_A": battery_limit_A}))
    paths, span = [], _span((commanded, simulated, actual))  # one time axis for every figure
    for name, series, kw in jobs:
        quantity = "torque" if name == "motor_torque" else name
        what = "motor torque k_phi r i (no limit: the gearbox limit applies to the gear-mesh torque)" if name == "motor_torque" else name
        fig = joint_panels(series, quantity, f"{title}: joint {what}", note=note, time_range=span, **kw)
        paths.append(save_figure(fig, Path(out) / f"{prefix}{name}.png"))
    return paths


def _span(records) -> tuple[float, float]:
    """The first and last time (s) of any of ``records``."""
    records = list(records)
    return min(float(r.time_s[0]) for r in records), max(float(r.time_s[-1]) for r in records)


def _speed_limits(rec) -> dict | None:
    """Eq. 2.21's speed limit per joint as (time_s, values) on ``rec``'s clock, None where the record has none."""
    if rec.speed_limit is None:
        return None
    return {j: (rec.time_s, rec.speed_limit[:, k]) for k, j in enumerate(rec.joints)}


# --------------------------------------------------------------------------- cost landscapes (Figures 4.6-4.10)

def landscape_grid(doc: dict) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """A 2-D landscape document (``landscape.json``) on its grid: the two axes, the cost (n0, n1) and whether a
    point is within every limit (1.0) or has one violated (0.0); NaN where no point was evaluated (a failed point,
    or outside TRO's triangle r'_0 + r'_1 < kappa)."""
    ax0, ax1 = (np.asarray(a, float) for a in doc["grid"]["axes"])
    cost = np.full((len(ax0), len(ax1)), np.nan)
    within = np.full_like(cost, np.nan)
    step = float(doc["grid"]["step"])
    for x, value, violated in zip(doc["points"], doc["values"], doc["violated"]):
        if value is None:
            continue
        i, j = (int(round((float(v) - a[0]) / step)) for v, a in zip(x, (ax0, ax1)))
        cost[i, j] = value
        within[i, j] = 0.0 if violated else 1.0
    return ax0, ax1, cost, within


def _landscape_levels(cost: np.ndarray, within: np.ndarray) -> np.ndarray:
    """Contour levels: twelve bands by quantile over the points within the limits (where J^P = J, the landscape's
    shape), then four geometric ones up to the largest penalised cost (the wall of Figures 4.6/4.7); every value
    lies in a band."""
    finite = np.isfinite(cost)
    ok, all_ = cost[finite & (within == 1.0)], cost[finite]
    base = ok if ok.size else all_
    levels = np.quantile(base, np.linspace(0.0, 1.0, 13))
    if all_.min() < levels[0]:  # a penalised point below every point within the limits: still coloured
        levels = np.concatenate([[all_.min()], levels])
    if all_.max() > levels[-1] * (1 + 1e-9):
        levels = np.concatenate([levels, np.geomspace(levels[-1], all_.max(), 5)[1:]])
    levels = np.unique(levels)
    if len(levels) < 2:  # a flat landscape: one band round its value
        levels = np.array([levels[0] - 0.5, levels[0] + 0.5])
    levels[-1] = np.nextafter(levels[-1], np.inf)  # the largest value is inside the top band
    return levels


def landscape_figure(doc: dict, trace: list[dict] | None = None, note: str = ""):
    """The contour plot of a 2-D landscape as Figures 4.6/4.7 (ITO: J^P over r_0, r_1; TRO: J over r'_0, r'_1), with
    the boundary where the limit penalty becomes non-zero (dash-dotted, where the grid has points on both sides),
    the grid's minimum and, given a Nelder-Mead ``trace`` (``plir optimise --json``'s ``optimiser.trace``), its
    evaluations and result as Figures 4.9/4.10. Colours are clipped at the 90th percentile (the penalties dwarf the rest)."""
    ax0, ax1, cost, within = landscape_grid(doc)
    ito = doc["method"] == "ito"
    names = ("r_0", "r_1") if ito else ("r'_0", "r'_1")
    from matplotlib.colors import BoundaryNorm

    fig, ax = plt.subplots(figsize=(6.5, 6.0))
    levels = _landscape_levels(cost, within)
    cs = ax.contourf(ax0, ax1, np.ma.masked_invalid(cost).T, levels=levels, cmap="viridis", norm=BoundaryNorm(levels, 256))
    fig.colorbar(cs, ax=ax, label=f"{'J^P' if ito else 'J'} [C]", format="%.3g")
    inside = within[np.isfinite(within)]
    both = bool(inside.size) and 0.0 < inside.mean() < 1.0
    limits = ""
    if both:
        ax.contour(ax0, ax1, np.ma.masked_invalid(within).T, levels=[0.5], colors="m", linestyles="-.", linewidths=1.4)
        ax.plot([], [], "m-.", label="limit boundary (a torque/speed/current limit violated beyond it)")
    else:
        limits = "no limit boundary in the grid: " + ("every point is within the limits" if inside.min() == 1.0 else "every point violates a limit")
    if trace:
        tr = np.array([e["x"] for e in trace], float)
        ax.plot(tr[:, 0], tr[:, 1], "-", color="w", lw=0.5, alpha=0.6)
        ax.plot(tr[:, 0], tr[:, 1], "w+", ms=7, label=f"Nelder-Mead evaluations ({len(tr)})")
        ax.annotate("start", tr[0], textcoords="offset points", xytext=(4, 4), fontsize=7, color="w")
        best = min(trace, key=lambda e: e["cost_C"])
        ax.plot(*best["x"], "o", mfc="none", mec="r", ms=11, label=f"optimiser result {best['cost_C']:.2f} C")
    g = doc["global_min"]
    ax.plot(*g["x"], "r*", ms=13, label=f"grid minimum {g['cost_C']:.2f} C at {', '.join(f'{v:.3g}' for v in g['x'])} s")
    ax.set_xlabel(f"{names[0]} [s]")
    ax.set_ylabel(f"{names[1]} [s]")
    model = "ID model" if doc["model"] == "id" else "closed-loop twin"
    like = ("as Figures 4.6/4.9" if doc["model"] == "id" else "as Figures 4.7/4.10") if ito else "r'_2 = kappa - r'_0 - r'_1, time-scaled"
    ax.set_title(f"{doc['scenario']}: {doc['method'].upper()} landscape on the {model} ({like})\n"
                 + "; ".join(v for v in (limits, note) if v), fontsize=8)
    ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.1), ncol=2, facecolor="0.6")
    fig.tight_layout()
    return fig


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
    fig.suptitle(f"{title} ({len(series)} samples)" + (f"\n{note}" if note else ""), fontsize=10)
    fig.tight_layout()
    axes[0].legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)  # outside the data
    return fig


def read_trace(path, method: str, n_vars: int) -> list[dict]:
    """The Nelder-Mead evaluations in a JSON file: ``plir optimise --json``'s output (its ``optimiser.trace``), a
    document with a ``trace`` list, or the list itself; each needs ``x`` (``n_vars`` numbers) and ``cost_C``.
    Raises :class:`~plir_twin.exceptions.UsageError` naming the file and what is wrong."""
    import json
    import math

    from plir_twin.exceptions import UsageError
    from plir_twin.io import read_text

    text = read_text(path, "trace", UsageError)
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as exc:
        raise UsageError(f"{path}:{exc.lineno}: not JSON ({exc.msg})") from None
    opt = doc.get("optimiser") if isinstance(doc, dict) else None
    if isinstance(opt, dict) and opt.get("method") not in (None, method):
        raise UsageError(f"{path}: the trace is of a {str(opt.get('method')).upper()} optimisation, the landscape is {method.upper()}")
    trace = (opt or {}).get("trace") if isinstance(opt, dict) else (doc.get("trace") if isinstance(doc, dict) else doc)
    if not isinstance(trace, list) or not trace:
        raise UsageError(f"{path}: no trace (expected plir optimise --json output, with optimiser.trace, or a list of evaluations)")
    for k, e in enumerate(trace):
        x = e.get("x") if isinstance(e, dict) else None
        c = e.get("cost_C") if isinstance(e, dict) else None
        ok = isinstance(x, list) and len(x) == n_vars and all(isinstance(v, (int, float)) and math.isfinite(v) for v in x)
        if not ok or not isinstance(c, (int, float)) or not math.isfinite(c):
            raise UsageError(f"{path}: trace entry {k} needs 'x' ({n_vars} finite numbers, as the landscape's) and a finite 'cost_C'")
    return trace


def write_landscape_figure(doc: dict, path: str | Path, trace: list[dict] | None = None) -> tuple[Path | None, str]:
    """``landscape.png`` of a 2-D landscape (:func:`landscape_figure`); for other dimensions no file and the reason."""
    n = len(doc["grid"]["axes"])
    if n != 2:
        return None, f"no figure: a contour plot needs 2 variables, this landscape has {n}"
    short = [len(a) for a in doc["grid"]["axes"] if len(a) < 2]
    if short:
        return None, f"no figure: a contour plot needs at least 2 points per axis, this grid has {short[0]}"
    note = "simulated on the twin (MuJoCo), no hardware data"
    return save_figure(landscape_figure(doc, trace, note), path), ""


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
        ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)  # outside the bars
    ax.set_xlabel(xlabel)
    ax.set_ylabel("samples")
    ax.grid(alpha=0.3)
    ax.set_title(title + (f"\n{note}" if note else ""), fontsize=10)
    fig.tight_layout()
    return fig
