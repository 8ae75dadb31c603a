"""Ensembles of perturbed twins: how likely a planned manoeuvre is to touch an obstacle, break a limit or overrun its charge.

:func:`run` plays one command to ``N`` closed-loop twins drawn from a
:class:`~plir_twin.optimise.distribution.Distribution` (batched rollouts, optionally in worker processes), measures
each stable sample's clearance (m) and checks collisions; :func:`summarise` gives the charge J percentiles (C), the
probability of breaking each limit (eqs. 2.19-2.31), of a collision and of the clearance falling short, and a
Spearman sensitivity ranking with 95% bootstrap intervals; :func:`conclusion`, :func:`text_lines` and
:func:`markdown` give every risk figure as text. :class:`~plir_twin.optimise.robust.RobustEvaluator` (``--robust N``, in
optimise/robust.py; importable from here too) is the mean or a quantile of J^P (eq. 4.3) over N fixed samples. Detail and
measured costs: docs/ensembles.md.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass, field

import numpy as np

from plir_twin.exceptions import ScenarioError
from plir_twin.optimise.distribution import MAX_SAMPLES, Distribution, noise_seed
from plir_twin.params import Params
from plir_twin.plan.collision import CollisionChecker
from plir_twin.progress import Progress, task
from plir_twin.sim.closed_loop import Options, simulate_batch
from plir_twin.sim.dynamics import LIMITS, PENALTY_TORQUE_C
from plir_twin.sim.record import TrajectoryRecord
from plir_twin.trajectory.command import Command, as_command

#: Samples per ``simulate_batch`` call: three compiled models each stay within the model cache (32).
CHUNK = 8
#: The penalty of the robust cost for a sample whose path collides or comes closer than the required clearance
#: (eq. 4.3's torque constant k_tau), plus this much per centimetre short of the clearance.
CLEARANCE_PENALTY_C = PENALTY_TORQUE_C
#: A simulated path whose exact minimum distance from every box and from the line is above this (m) is not walked
#: with FCL for collisions (:func:`_checks`): 1 mm, above the 0.3 mm the two distance engines differ by within 5 cm
#: (plan/clearance.py; where they differ more, on cylinders, FCL's distance is the larger), so FCL finds no contact there.
COLLISION_FILTER_M = 1e-3
#: The sensitivity ranking's bootstrap: resamples per interval, and the random stream (beside the ensemble's seed) they
#: are drawn from, apart from the samples' own streams ([seed, index] of the distribution).
BOOTSTRAP_RESAMPLES = 1000
BOOTSTRAP_STREAM = 0xB0075


@dataclass
class Outcome:
    """What one perturbed rollout gave (compact: what the statistics and figures need)."""

    index: int
    seed: int  # its sensor-noise and packet-drop seed
    values: dict  # the sampled parameter values
    unstable: bool = False
    charge_C: float | None = None
    charge_penalised_C: float | None = None
    limit_ratio: dict = field(default_factory=dict)
    collision: dict | None = None
    clearance_m: float | None = None
    tracking_rmse_rad: dict = field(default_factory=dict)
    final_error_m: float | None = None
    time_s: np.ndarray | None = None
    current: np.ndarray | None = None  # (K, 4) armature current magnitudes
    ee_path: np.ndarray | None = None  # (K, 3) detached gripper centre
    joints: tuple = ()

    @property
    def touches(self) -> bool:
        return self.collision is not None



def _min_clearance(checker, record: TrajectoryRecord) -> float | None:
    """The smallest signed distance (m) between the robot's collision geometry and the obstacle boxes (not the line)
    along ``record``: the planner's clearance (:class:`plir_twin.plan.clearance.ClearanceChecker`, exact, negative by
    the depth a part reaches into a box); None without boxes."""
    return checker.clearance.path(record).obstacles.distance_m


def _checks(checker, record: TrajectoryRecord) -> tuple[dict | None, float | None]:
    """``(first collision as a dict or None, clearance from the boxes)`` of one rollout, as
    ``checker.first_collision`` and :func:`_min_clearance` give them, with the clearance as the collision check's
    filter: the path's exact minimum distances from the boxes and from the line (the grip zone excepted, as the
    collision check excepts it) are measured first, and only a path that comes within :data:`COLLISION_FILTER_M` of
    either is walked frame by frame with FCL (the same first frame, part and obstacle as before: checked against the
    unfiltered checks by ``benchmarks/ensemble_bench.py`` and the tests)."""
    path = checker.clearance.path(record)
    near = [c.distance_m for c in (path.obstacles, path.line) if c.distance_m is not None and c.distance_m <= COLLISION_FILTER_M]
    hit = checker.first_collision(record) if near else None
    return (hit.as_dict() if hit else None), path.obstacles.distance_m


class _Checkers:
    """Collision checkers per geometry: a sample that changes the geometry gets its own, the others share one (kept
    by this object: a robust evaluator keeps one for every generation; a chunk of an ensemble makes its own)."""

    def __init__(self, boxes, gripper: str):
        self.boxes, self.gripper = tuple(boxes), gripper
        self._held: dict = {}

    def __call__(self, params: Params) -> CollisionChecker:
        """The collision checker of ``params``' geometry, with its clearance checker as ``.clearance``."""
        from plir_twin.model.twin import Twin
        from plir_twin.plan.clearance import ClearanceChecker

        geometry = tuple(sorted((k, v) for k, v in params.items() if k.startswith(("geometry.", "line.", "scene."))))
        if geometry not in self._held:
            twin = Twin(params, self.gripper)
            checker = CollisionChecker(self.boxes, twin)
            checker.clearance = ClearanceChecker(self.boxes, twin)
            self._held[geometry] = checker
        return self._held[geometry]


def _outcome(i: int, seed: int, values: dict, rec: TrajectoryRecord | None, checker, target: np.ndarray,
             clearance: bool = True) -> Outcome:
    if rec is None:
        return Outcome(i, seed, values, unstable=True)
    hit, clear = _checks(checker, rec)
    return Outcome(
        i, seed, values, charge_C=float(rec.charge_C), charge_penalised_C=float(rec.charge_penalised_C),
        limit_ratio={k: float(v) for k, v in rec.limit_ratio.items()}, collision=hit,
        clearance_m=clear if clearance else None, tracking_rmse_rad=dict(rec.closed_loop.tracking_rmse_rad),
        final_error_m=float(np.linalg.norm(rec.ee_path[-1] - target)), time_s=np.asarray(rec.time_s),
        current=np.asarray(rec.current), ee_path=np.asarray(rec.ee_path), joints=tuple(rec.joints),
    )


def evaluate_chunk(command: Command, base_values: dict, indices: list[int], seeds: list[int], values: list[dict],
                   options: dict, boxes, nthread: int, limits: dict | None = None, clearance: bool = True) -> list[Outcome]:
    """One chunk of an ensemble: its rollouts in one ``simulate_batch``, then each one's checks (module level:
    it runs in worker processes too; parameters travel as plain values, and so do the work ``limits`` of
    :mod:`plir_twin.budget` the caller runs under)."""
    from plir_twin import budget
    from plir_twin.model.kinematics import Kinematics

    base = Params(base_values)
    params = [base.replace(v, source="ensemble") for v in values]
    opts = [Options(seed=s, **options) for s in seeds]
    with budget.raised(**(limits or {})):
        recs = simulate_batch([command] * len(params), params, opts, nthread=nthread, unstable="flag")
    checkers = _Checkers(boxes, command.gripper)
    target = Kinematics(base, command.gripper).end_effector(command.waypoint_q[-1])
    return [_outcome(i, s, v, r, checkers(p), target, clearance) for i, s, v, r, p in zip(indices, seeds, values, recs, params)]


@dataclass
class EnsembleResult:
    """The outcomes of an ensemble and what it was run with."""

    outcomes: list[Outcome]
    distribution: Distribution
    seed: int
    clearance_required_m: float
    has_boxes: bool
    wall_s: float = 0.0
    workers: int = 1
    name: str = ""

    @property
    def stable(self) -> list[Outcome]:
        return [o for o in self.outcomes if not o.unstable]

    def charges(self) -> np.ndarray:
        return np.array([o.charge_C for o in self.stable], float)

    @property
    def success(self) -> bool:
        """False when every twin went unstable: then the ensemble has no statistic at all (a result, not an answer)."""
        return bool(self.stable)

    @property
    def reason(self) -> str:
        """Why the ensemble is not acceptable ("" when it is): every one of its twins went unstable."""
        if self.success:
            return ""
        return (f"ensemble{' ' + self.name if self.name else ''}: all {len(self.outcomes)} perturbed twins went unstable, "
                "so no charge, limit or clearance statistic exists (the distribution reaches parameters the twin cannot run)")

    def summary(self) -> dict:
        """The JSON of ``plir ensemble`` (module docstring); probabilities over the stable samples, None without any;
        ``success`` false, with its ``reason``, when every twin went unstable."""
        return summarise(self)


def _percentiles(x, qs=(5, 50, 95), prefix="p") -> dict:
    x = np.asarray([v for v in x if v is not None], float)
    return {f"{prefix}{q}": (float(np.percentile(x, q)) if x.size else None) for q in qs}


def _fraction(flags) -> float | None:
    flags = list(flags)
    return float(np.mean(flags)) if flags else None


def _spearman(x, y) -> float | None:
    """Spearman's rank correlation (average ranks for ties); None where either side is constant or too short."""
    from scipy.stats import rankdata

    x, y = np.asarray(x, float), np.asarray(y, float)
    if x.size < 3 or np.ptp(x) == 0 or np.ptp(y) == 0:
        return None
    rx, ry = rankdata(x), rankdata(y)
    return float(np.corrcoef(rx, ry)[0, 1])


def _bootstrap_ranks(v: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """(B, n) average ranks of ``v`` (n,) within each resample ``idx`` (B, n) of it."""
    from scipy.stats import rankdata

    return rankdata(v[idx], axis=1)


def _bootstrap_interval(x, y, idx: np.ndarray) -> list[float] | None:
    """The 95% percentile bootstrap interval [lo, hi] of Spearman's rank correlation of ``x`` and ``y`` over the
    resamples ``idx`` (B, n); resamples where either side is constant are left out; None where the correlation itself
    is undefined (:func:`_spearman`) or fewer than half the resamples define it."""
    if _spearman(x, y) is None:
        return None
    x, y = np.asarray(x, float), np.asarray(y, float)
    rx, ry = _bootstrap_ranks(x, idx), _bootstrap_ranks(y, idx)
    rx, ry = rx - rx.mean(axis=1, keepdims=True), ry - ry.mean(axis=1, keepdims=True)
    den = np.sqrt((rx * rx).sum(axis=1) * (ry * ry).sum(axis=1))
    ok = den > 0
    if ok.sum() < len(idx) / 2:
        return None
    rho = (rx * ry).sum(axis=1)[ok] / den[ok]
    return [float(v) for v in np.percentile(rho, [2.5, 97.5])]


def _resamples(n: int, seed: int) -> np.ndarray:
    """(BOOTSTRAP_RESAMPLES, n) indices of the stable samples, drawn with replacement from the ensemble's seed."""
    rng = np.random.default_rng([int(seed), BOOTSTRAP_STREAM])
    return rng.integers(0, n, size=(BOOTSTRAP_RESAMPLES, n))


def sensitivity(result: EnsembleResult) -> list[dict]:
    """Per varied parameter its rank correlation with J and with the clearance, the strongest first, each with its 95%
    bootstrap interval (``charge_ci95``, ``clearance_ci95``: [lo, hi] or None) and ``settled``: whether the interval of
    the larger one excludes 0 (its sign is the ensemble's, not the draw's)."""
    st = result.stable
    idx = _resamples(len(st), result.seed) if len(st) >= 3 else np.zeros((0, len(st)), int)
    out = []
    for name in result.distribution.varied:
        x = [o.values[name] for o in st]
        ys = {"charge": [o.charge_C for o in st], "clearance": [o.clearance_m for o in st] if result.has_boxes else None}
        entry = {"parameter": name}
        for key, y in ys.items():
            entry[key] = _spearman(x, y) if y is not None else None
            entry[f"{key}_ci95"] = _bootstrap_interval(x, y, idx) if y is not None else None
        lead = max(("charge", "clearance"), key=lambda k: abs(entry[k] or 0.0))
        ci = entry[f"{lead}_ci95"]
        entry["settled"] = bool(ci is not None and (ci[0] > 0.0 or ci[1] < 0.0))
        out.append(entry)
    return sorted(out, key=lambda s: -max(abs(s["charge"] or 0.0), abs(s["clearance"] or 0.0)))


def summarise(result: EnsembleResult) -> dict:
    st = result.stable
    charges = result.charges()
    boxes = result.has_boxes
    req = result.clearance_required_m
    below = [o.clearance_m < req or o.clearance_m <= 0.0 for o in st] if boxes else []
    joints = st[0].joints if st else ()
    d = result.distribution
    return {
        "name": result.name,
        "samples": len(result.outcomes),
        "seed": result.seed,
        "distribution": d.source,
        "sensors": d.sensors,
        "faults": d.faults,
        "varied": d.varied,
        "success": result.success,
        "reason": result.reason,
        "stable": len(st),
        "unstable": len(result.outcomes) - len(st),
        "unstable_samples": [o.index for o in result.outcomes if o.unstable],
        "charge_C": {"mean": float(charges.mean()) if charges.size else None, **_percentiles(charges)},
        "p_limit": {k: _fraction(o.limit_ratio[k] > 1.0 for o in st) for k in LIMITS},
        "p_collision": _fraction(o.touches for o in st),
        "p_clearance_below": _fraction(below) if boxes else None,
        "clearance_required_m": req if boxes else None,
        "clearance_m": _percentiles([o.clearance_m for o in st], (5, 50)) if boxes else {"p5": None, "p50": None},
        "tracking_rmse_rad": {j: _percentiles([o.tracking_rmse_rad[j] for o in st], (50, 95)) for j in joints},
        "final_error_m": _percentiles([o.final_error_m for o in st], (50, 95)),
        "sensitivity": sensitivity(result),
        "sensitivity_bootstrap": {"resamples": BOOTSTRAP_RESAMPLES, "interval": 0.95, "seed": result.seed},
        "workers": result.workers,
        "wall_s": result.wall_s,
        "simulated": "closed-loop twins (MuJoCo), not hardware",
    }


def _share(p: float, one: str, many: str, none: str) -> str:
    """``p`` of the stable twins in words: 'every perturbed twin <one>', 'N% of the perturbed twins <many>' or ``none``."""
    if p >= 1.0:
        return f"every perturbed twin {one}"
    return none if p <= 0.0 else f"{p:.1%} of the perturbed twins {many}"


def conclusion(summary: dict) -> str:
    """One sentence on what a reader should take from an ensemble's :func:`summarise` output: which limits the
    perturbed twins break and how often, collisions and the clearance, and which parameter's rank correlation has a
    sign the samples can tell (its 95% bootstrap interval excludes 0)."""
    n, stable = summary["samples"], summary["stable"]
    if not stable:
        return f"All {n} perturbed twins went unstable: the ensemble gives no charge, limit or clearance figure."
    parts = []
    lim = summary["p_limit"]
    for p, names in sorted(((v, [k for k in lim if lim[k] == v]) for v in set(lim.values())), reverse=True):
        what = f"the {' and '.join(names)} limit{'s' if len(names) > 1 else ''}"
        parts.append(_share(p, f"breaks {what}", f"break {what}", f"none breaks {what}"))
    parts.append(_share(summary["p_collision"], "collides", "collide", "none collides"))
    if summary["p_clearance_below"] is not None:
        req = f"the {summary['clearance_required_m'] * 1000:.0f} mm clearance"
        parts.append(_share(summary["p_clearance_below"], f"comes closer than {req}", f"come closer than {req}", f"every one keeps {req}"))
    text = "; ".join(parts)
    text = text[0].upper() + text[1:]
    if summary["unstable"]:
        text += f" ({summary['unstable']} of {n} unstable, left out)"
    settled = [x for x in summary["sensitivity"] if x["settled"]]
    if settled:
        lead = [f"{x['parameter']} ({_lead(x)})" for x in settled]
        text += f". Rank correlations the {stable} samples can tell from zero: {', '.join(lead)}"
    elif summary["sensitivity"]:
        text += f". No parameter's rank correlation is told from zero by {stable} samples (every 95% interval holds 0): the ranking is the draw's"
    return text + "."


def _lead(x: dict) -> str:
    key = max(("charge", "clearance"), key=lambda k: abs(x[k] or 0.0))
    return f"{'+' if x[key] > 0 else '-'} with {'J' if key == 'charge' else 'the clearance'}"


def _num(v, f: str = "{:.3f}") -> str:
    return "n/a" if v is None else f.format(v)


def rho_text(v, ci) -> str:
    """A rank correlation with its 95% interval: '+0.81 [+0.66, +0.90]'."""
    return "n/a" if v is None else f"{v:+.2f}" + (f" [{ci[0]:+.2f}, {ci[1]:+.2f}]" if ci else "")


def risk_rows(summary: dict) -> list[tuple[str, str]]:
    """(label, value) of every risk figure of a summary, as :func:`text_lines` and :func:`markdown` print them."""
    c, lim = summary["charge_C"], summary["p_limit"]
    rows = [(f"P({k} limit broken)", _num(lim[k])) for k in lim]
    rows += [("P(collision)", _num(summary["p_collision"]))]
    req = summary["clearance_required_m"]
    rows += [(f"P(clearance below {_num(req and req * 1000, '{:.0f}')} mm)", _num(summary["p_clearance_below"]))]
    rows += [("charge J mean [C]", _num(c["mean"], "{:.2f}"))] + [(f"charge J {q}th percentile [C]", _num(c[f"p{q}"], "{:.2f}")) for q in (5, 50, 95)]
    rows += [(f"clearance {q}th percentile [mm]", _num(summary["clearance_m"][f"p{q}"] and summary["clearance_m"][f"p{q}"] * 1000, "{:.1f}"))
             for q in (5, 50)]
    return rows


def text_lines(summary: dict) -> list[str]:
    """``plir ensemble``'s text: every risk figure, the sensitivity ranking with its intervals, the conclusion."""
    rows = risk_rows(summary)  # the probabilities, the charge, the clearance: a line each
    lines = ["  " + "; ".join(f"{k} {v}" for k, v in part) for part in (rows[:5], rows[5:9], rows[9:])]
    b = summary["sensitivity_bootstrap"]
    for x in summary["sensitivity"]:
        lines.append(f"  sensitivity {x['parameter']}: rank correlation with J {rho_text(x['charge'], x['charge_ci95'])}, with clearance "
                     f"{rho_text(x['clearance'], x['clearance_ci95'])} (95% bootstrap interval, {b['resamples']} resamples)")
    return lines + [f"  {conclusion(summary)}"]


def markdown(summary: dict, title: str = "") -> str:
    """``report.md`` of an ensemble: what was run, every risk figure, the sensitivity ranking with its 95% bootstrap
    intervals, and the conclusion."""
    from plir_twin.tables import markdown_table

    b = summary["sensitivity_bootstrap"]
    head = (f"# {title or summary['name'] or 'ensemble'}: {summary['samples']} perturbed twins\n\nParameters from `{summary['distribution']}` "
            f"(seed {summary['seed']}; sensors {summary['sensors']}, {summary['faults']:.0%} dropped packets); {summary['unstable']} unstable "
            f"(left out of every figure). {NOTE[0].upper() + NOTE[1:]}.\n\n")
    risks = markdown_table(["risk figure", "value"], [list(r) for r in risk_rows(summary)])
    sens = markdown_table(["parameter", "rank correlation with J [95% interval]", "with the clearance [95% interval]", "sign told"],
                          [[x["parameter"], rho_text(x["charge"], x["charge_ci95"]), rho_text(x["clearance"], x["clearance_ci95"]),
                            "yes" if x["settled"] else "no"] for x in summary["sensitivity"]]) if summary["sensitivity"] else "No parameter varies."
    return (f"{head}{risks}\n\nSensitivity (Spearman's rank correlation; 95% percentile bootstrap interval of {b['resamples']} resamples, "
            f"seed {b['seed']}):\n\n{sens}\n\n**Conclusion.** {conclusion(summary)}\n")


def check_samples(samples: int, where: str = "--samples") -> int:
    if isinstance(samples, bool) or not isinstance(samples, (int, np.integer)) or not 2 <= samples <= MAX_SAMPLES:
        raise ScenarioError(f"{where}: an ensemble needs a whole number of samples from 2 to {MAX_SAMPLES}, got {samples!r}")
    from plir_twin import budget

    return budget.check_count("samples", int(samples), f"{where} {int(samples)}")


def _tasks(command, dist: Distribution, samples: int, seed: int, base: Params, boxes, nthread: int, clearance: bool) -> list[tuple]:
    from plir_twin import budget

    options = {"ideal_sensors": dist.sensors == "ideal", "faults": dist.faults}
    limits = dict(vars(budget.current()))
    out = []
    for start in range(0, samples, CHUNK):
        idx = list(range(start, min(start + CHUNK, samples)))
        out.append((command, base.changed(), idx, [noise_seed(seed, i) for i in idx], [dist.values(seed, i) for i in idx],
                    options, tuple(boxes), nthread, limits, clearance))
    return out


def run(command, dist: Distribution, samples: int, seed: int = 0, params: Params | None = None, boxes=(),
        clearance_m: float = 0.0, workers: int | None = 1, progress: Progress | None = None, name: str = "",
        measure_clearance: bool = True) -> EnsembleResult:
    """``samples`` perturbed closed-loop rollouts of ``command`` (a Command or a record's), drawn from ``dist`` on
    top of ``params``; ``boxes``: the obstacles (the command's frame), ``clearance_m`` the clearance required of
    them. ``workers``: local worker processes (None: one per core; 1: this process, ``mujoco.batch`` on every
    core). ``measure_clearance=False``: collisions only (the clearance statistics are then None). Same inputs and
    seed, same result (but ``wall_s``)."""
    from plir_twin.optimise.sweep import map_tasks

    t0 = time.perf_counter()
    samples = check_samples(samples)
    if seed < 0:
        raise ScenarioError(f"--seed must be >= 0, got {seed}")
    command = as_command(command)
    base = params if params is not None else Params()
    for i in range(samples):  # every sample is a valid parameter set before anything runs
        dist.sample(base, seed, i)
    cpus = os.cpu_count() or 1
    workers = min(workers or cpus, -(-samples // CHUNK))
    tasks = _tasks(command, dist, samples, seed, base, boxes, 1 if workers > 1 else cpus, measure_clearance)
    outcomes: list[Outcome] = []
    with task(progress, samples, "perturbed rollouts") as bar:
        for _, chunk in map_tasks(evaluate_chunk, tasks, workers=workers, what="the ensemble did not finish"):
            outcomes.extend(chunk)
            bar.update(len(chunk))
    outcomes.sort(key=lambda o: o.index)
    return EnsembleResult(outcomes, dist, seed, float(clearance_m), bool(len(boxes)) and measure_clearance, time.perf_counter() - t0,
                          workers, name)


NOTE = "simulated: perturbed closed-loop twins (MuJoCo), not hardware"


def samples_csv(result: EnsembleResult) -> str:
    """One row per sample: its index, noise seed, varied parameter values and outcomes."""
    varied = result.distribution.varied
    head = ["sample", "noise_seed", *varied, "unstable", "charge_C", "charge_penalised_C", *(f"{k}_ratio" for k in LIMITS),
            "collision", "clearance_m", "final_error_m"]
    fmt = lambda v: "" if v is None else (repr(float(v)) if isinstance(v, (float, np.floating)) else str(v))  # noqa: E731
    rows = [",".join(head)]
    for o in result.outcomes:
        hit = f"{o.collision['part']} with {o.collision['obstacle']} at {o.collision['time_s']:.3f} s" if o.collision else ""
        rows.append(",".join([str(o.index), str(o.seed), *(fmt(o.values[n]) for n in varied), str(int(o.unstable)), fmt(o.charge_C),
                              fmt(o.charge_penalised_C), *(fmt(o.limit_ratio.get(k)) for k in LIMITS), hit.replace(",", ";"),
                              fmt(o.clearance_m), fmt(o.final_error_m)]))
    return "\n".join(rows) + "\n"


def write_outputs(result: EnsembleResult, out, boxes=()) -> list:
    """``ensemble.json``, ``samples.csv``, ``report.md`` (:func:`markdown`) and the figures (fan chart of the joint currents,
    the gripper paths over the obstacles, the charge histogram) into ``out``; returns the paths."""
    from pathlib import Path

    from plir_twin.io import dumps_finite, write_text_atomic
    from plir_twin.viz.plots import fan_chart, histogram, path_fan, save_figure

    out = Path(out)
    st = result.stable
    files = [write_text_atomic(out / "samples.csv", samples_csv(result))]
    title = result.name or "ensemble"
    if st:
        K = min(len(o.time_s) for o in st)
        fig = fan_chart(st[0].time_s[:K], [o.current[:K] for o in st], st[0].joints, f"{title}: actuator currents", "current [A]", NOTE)
        files.append(save_figure(fig, out / "currents_fan.png"))
        boxes_lohi = [(np.asarray(b.lo), np.asarray(b.hi)) for b in boxes]
        hit = [k for k, o in enumerate(st) if o.touches]
        files.append(save_figure(path_fan([o.ee_path for o in st], boxes_lohi, f"{title}: gripper paths", NOTE, hit), out / "gripper_paths.png"))
        s = result.summary()["charge_C"]
        fig = histogram(result.charges(), f"{title}: charge J over the trajectory", "J [C]", NOTE, {"mean": s["mean"], "p95": s["p95"]})
        files.append(save_figure(fig, out / "charge_histogram.png"))
    summary = result.summary()
    files.append(write_text_atomic(out / "report.md", markdown(summary, title)))
    summary["files"] = [str(f) for f in files] + [str(out / "ensemble.json")]
    files.append(write_text_atomic(out / "ensemble.json", dumps_finite(summary, str(out / "ensemble.json"), indent=2) + "\n"))
    return files


def __getattr__(name: str):
    """``RobustEvaluator`` and ``Partial``, which live in :mod:`plir_twin.optimise.robust`, importable from here as before."""
    if name in ("RobustEvaluator", "Partial"):
        from plir_twin.optimise import robust

        return getattr(robust, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
