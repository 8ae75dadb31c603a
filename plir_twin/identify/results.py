"""The result of a fit to lab logs: estimates with intervals, its overlay file, JSON, figure and Markdown report."""

from __future__ import annotations

from dataclasses import dataclass, field

from plir_twin.identify.uncertainty import DEFAULT_SOLVER, LS_RESOLUTION
from plir_twin.params import Params, overlay_text
from plir_twin.sim.logs import LabLog
from plir_twin.tables import markdown_table


@dataclass
class IdentificationResult:
    """Estimates with 95% intervals, residuals per signal, and what it took."""

    names: tuple[str, ...]
    start: dict[str, float]
    estimates: dict[str, float]
    ci95: dict[str, list[float]]
    std: dict[str, float]
    bounds: dict[str, list[float]]
    identifiable: dict[str, bool]
    notes: dict[str, str]
    residual_rms: dict[str, float]  # after the fit: "angle.JOINT" (rad), "current.JOINT" (A)
    residual_rms_start: dict[str, float]
    cost_start: float
    cost: float
    rollouts: int
    batches: int  # batched rollout calls (search iterations and the final Jacobian)
    wall_s: float
    message: str
    sensors: str
    logs: list[str]
    singular_values: list[float] = field(default_factory=list)
    at_bound: list[str] = field(default_factory=list)
    base_changed: dict[str, float] = field(default_factory=dict)  # the parameters the fit started from, where not the defaults
    solver: str = DEFAULT_SOLVER
    resolution: dict[str, float] = field(default_factory=dict)  # the solver's resolution: no interval's half-width is narrower
    warnings: list[str] = field(default_factory=list)  # one line each (e.g. ideal sensors fitted to quantised logs)
    base_sources: dict[str, str] = field(default_factory=dict)  # where each of base_changed came from (an overlay file)

    def params(self, base: Params | None = None) -> Params:
        return (base if base is not None else Params(self.base_changed)).replace(self.estimates, "identified")

    def overlay(self, header: str = "", carry=None) -> str:
        """An overlay file ready for ``--params``: the estimates (intervals in comments) and, of the values the
        fit started from that are not the defaults and were not fitted, those in ``carry`` (default: all of
        them), so that it gives the identified model whole; the others are named in a comment."""
        lines = [header] if header else []
        lines.append("Identified by plir identify from: " + ", ".join(self.logs))
        for n in self.names:
            lo, hi = self.ci95[n]
            tag = "" if self.identifiable[n] else "  NOT IDENTIFIABLE from these logs: " + self.notes[n]
            lines.append(f"{n}: 95% interval [{lo:.6g}, {hi:.6g}]{tag}")
        started = {n: v for n, v in self.base_changed.items() if n not in self.estimates}
        kept = {n: v for n, v in started.items() if carry is None or n in carry}
        for what, group in (("not fitted, kept from", kept), ("applied for the fit only, not kept here:", {n: v for n, v in started.items() if n not in kept})):
            for src in sorted({self.base_sources.get(n) or "the caller's base" for n in group}):
                lines.append(f"{what} {src}: " + ", ".join(n for n in group if (self.base_sources.get(n) or "the caller's base") == src))
        return overlay_text(kept | self.estimates, "\n".join(lines))

    def to_json(self) -> dict:
        return {
            "estimates": self.estimates, "ci95": self.ci95, "std": self.std, "start": self.start, "bounds": self.bounds,
            "identifiable": self.identifiable, "notes": self.notes, "residual_rms": self.residual_rms,
            "residual_rms_start": self.residual_rms_start, "cost_start": self.cost_start, "cost": self.cost,
            "rollouts": self.rollouts, "batches": self.batches, "wall_s": self.wall_s, "message": self.message,
            "sensors": self.sensors, "logs": self.logs, "singular_values": self.singular_values, "at_bound": self.at_bound,
            "solver": self.solver, "resolution": self.resolution, "warnings": self.warnings,
            "overlay": {n: {"value": v, "source": self.base_sources.get(n, "")} for n, v in self.base_changed.items()},
        }


def fit_figure(log: LabLog, before: dict, after: dict, title: str, note: str):
    """Measured (log) vs simulated before and after the fit: angle and current of every joint."""
    from plir_twin.viz.plots import plt

    fig, axes = plt.subplots(len(log.joints), 2, figsize=(11, 2.0 * len(log.joints)), sharex=True)
    t = log.time_s - log.time_s[0]
    for k, j in enumerate(log.joints):
        for col, (key, logv, unit) in enumerate((("theta_meas", log.meas_rad, "rad"), ("current_meas", log.current_A, "A"))):
            ax = axes[k, col]
            ax.plot(t, logv[:, k], color="0.6", lw=0.8, label="log (measured)")
            for lab, sim, style in (("twin, start values", before, "--"), ("twin, identified", after, "-")):
                K = min(len(t), len(sim["time_s"]))
                ax.plot(t[:K], sim[key][:K, k], style, lw=1.0, label=lab)
            ax.set_ylabel(f"{j}\n[{unit}]")
            ax.grid(alpha=0.3)
    axes[0, 0].set_title("link angle")
    axes[0, 1].set_title("armature current")
    axes[-1, 0].set_xlabel("time [s]")
    axes[-1, 1].set_xlabel("time [s]")
    axes[0, 0].legend(fontsize=7, loc="best")
    fig.suptitle(title + ("\n" + note if note else ""), fontsize=9)
    fig.tight_layout()
    return fig


def report_markdown(result: IdentificationResult, truth: Params | None = None, title: str = "Parameter identification") -> str:
    """The result as Markdown: one row per parameter (with the truth where it is known)."""
    head = ["parameter", "start", "estimate", "95% interval", "interval floor", "identifiable"]
    if truth is not None:
        head += ["hidden truth", "error"]
    rows = []
    for n in result.names:
        lo, hi = result.ci95[n]
        floor = result.resolution.get(n)
        row = [f"`{n}`", f"{result.start[n]:.5g}", f"{result.estimates[n]:.5g}", f"[{lo:.5g}, {hi:.5g}]",
               f"+-{floor:.3g}" if floor is not None else "-", "yes" if result.identifiable[n] else "no: " + result.notes[n]]
        if truth is not None:
            row += [f"{truth[n]:.5g}", f"{result.estimates[n] / truth[n] - 1:+.1%}" if truth[n] else "-"]
        rows.append(row)
    res = []
    for k, v in result.residual_rms.items():
        unit = "rad" if k.startswith("angle") else "A"
        res.append([k, f"{result.residual_rms_start[k]:.4g} {unit}", f"{v:.4g} {unit}"])
    warnings = "".join(f"**Warning:** {w}\n\n" for w in result.warnings)
    kept = [n for n in result.base_changed if n not in result.estimates]
    started = (f"Not fitted, kept at the values the fit started from (not the defaults): {', '.join(f'`{n}`' for n in kept)}"
               + (f" ({', '.join(sorted({result.base_sources[n] for n in kept if result.base_sources.get(n)}))})" if kept else "") + ".\n\n"
               if kept else "")
    return (
        f"# {title}\n\nLogs: {', '.join(result.logs)}\n\n{warnings}"
        f"Least squares on closed-loop rollouts of the logged commands (sensors in the simulated loop: {result.sensors}); "
        f"{result.rollouts} rollouts in {result.batches} batches, {result.wall_s:.1f} s; solver {result.solver}: {result.message}\n\n"
        f"{started}No interval is narrower than the solver's resolution (the floor column: "
        + ("1% of the start value, the pattern search's finest step" if result.solver == "pattern"
           else f"{LS_RESOLUTION:.1%} of the start value, ten times least_squares' step tolerance") + ").\n\n"
        + markdown_table(head, rows) + "\n\nResiduals (measured minus simulated, all frames of all logs):\n\n"
        + markdown_table(["signal", "RMS at start", "RMS identified"], res) + "\n"
    )
