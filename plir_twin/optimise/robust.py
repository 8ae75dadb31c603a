"""The robust evaluator: J^P (eq. 4.3) over N fixed perturbed twins, for ITO and spacetime (``plir optimise --robust N``,
the library's robust step), with an evaluation that stops early once the samples so far already reject a point.

:class:`RobustEvaluator` rolls a command out on the nominal twin and on samples 0..N-1 of a distribution (common random
numbers), through :mod:`plir_twin.optimise.ensemble`'s per-sample checks; :meth:`RobustEvaluator.evaluate_bounded`
rolls them out a chunk at a time for :mod:`plir_twin.optimise.neldermead`'s thresholds (docs/manoeuvre-library.md,
"The cost of one entry").
"""

from __future__ import annotations

import os
from dataclasses import dataclass, fields, replace

import numpy as np

from plir_twin.exceptions import ScenarioError, SimulationError
from plir_twin.optimise.distribution import Distribution, noise_seed
from plir_twin.optimise.ensemble import CLEARANCE_PENALTY_C, Outcome, _Checkers, _outcome, check_samples
from plir_twin.params import Params
from plir_twin.sim.closed_loop import Options, simulate_batch
from plir_twin.sim.dynamics import LIMITS
from plir_twin.sim.evaluator import WINDOW, check_objective, cost
from plir_twin.sim.record import TrajectoryRecord
from plir_twin.trajectory.command import Command, as_command

#: RobustEvaluator.evaluate_bounded's chunks: the first ones' sizes (the nominal twin rolls out with the first), then
#: the rest of the samples in one batch; the stop is asked between chunks. Each ``simulate_batch`` call costs frame-loop
#: overhead (measured, 32 samples of the clamp entry: one batch 1.6 s of CPU, chunks of 4 2.3 s, of 2 2.8 s), and with
#: the samples in order of their last J^P the largest is mostly among the first two.
BOUND_CHUNKS = (2, 6)


@dataclass
class Sample(Outcome):
    """One perturbed twin's :class:`~plir_twin.optimise.ensemble.Outcome` and its cost under the evaluator's objective
    (C): J^P (eq. 4.3), or the settled charge plus J^P's limit penalties (:func:`plir_twin.sim.evaluator.cost`)."""

    cost_C: float | None = None


@dataclass
class Partial:
    """A robust evaluation (:meth:`RobustEvaluator.evaluate_bounded`) so far: its command, the nominal rollout (None
    before the first chunk) and the samples' Outcomes by index."""

    command: Command
    nominal: TrajectoryRecord | None
    outcomes: dict

    def complete(self, samples: int) -> bool:
        return len(self.outcomes) == samples


class RobustEvaluator:
    """ITO's and spacetime's closed-loop evaluator over ``N`` fixed perturbed twins (``plir optimise --method
    ito|spacetime --robust N``).

    Each command is rolled out on the nominal twin (``params``, ``plir simulate``'s options) and on samples
    0..N-1 of ``dist`` with ``seed`` (the same samples for every command: common random numbers), in one batch
    (:meth:`evaluate_batch`: a whole spacetime generation's commands with their samples in one batch).
    The record returned is the nominal rollout's with ``charge_penalised_C`` replaced by the robust cost:

        cost = statistic over the samples of J^P  +  CLEARANCE_PENALTY_C x sum over violating samples of (1 + shortfall / 1 cm)

    (with ``objective`` "settled", each sample's J^P with its settled charge in J's place, :func:`plir_twin.sim.evaluator.cost`)

    (the shortfall is the required clearance less the sample's signed clearance, so it grows with the depth a
    part reaches into a box: the penalty slopes towards clear paths instead of being flat)

    ``statistic``: the mean (``quantile=None``) or the ``quantile`` (0..1) of J^P. A sample violates when its
    simulated path collides (``first_collision``: a box or the line) or comes closer to a box than
    ``clearance_m``; an unstable sample violates with a 1 cm shortfall and counts with the worst stable J^P. The
    clearance is thus required on every sample (no chance constraint). ``charge_C`` stays the nominal J;
    ``penalties_C["clearance"]`` and ``extra["robust"]`` say what the samples gave.

    :meth:`evaluate_bounded` (ITO's Nelder-Mead, with the largest J^P): the same record, or one stopped early once the
    samples so far already reject the point (``extra["robust"]["evaluated_samples"]`` then says how many).
    """

    name = "full"
    closed_loop = True

    def __init__(self, dist: Distribution, samples: int, seed: int = 0, params: Params | None = None, boxes=(),
                 clearance_m: float = 0.0, quantile: float | None = None, nthread: int | None = None, objective: str = WINDOW):
        self.objective = check_objective(objective)
        self.dist, self.samples, self.seed = dist, check_samples(samples, "--robust"), int(seed)
        self.params = params if params is not None else Params()
        if quantile is not None and not 0.0 <= quantile <= 1.0:
            raise ScenarioError(f"--robust-quantile must be in [0, 1], got {quantile}")
        self.boxes, self.clearance_m, self.quantile, self.nthread = tuple(boxes), float(clearance_m), quantile, nthread
        self._values = [dist.values(self.seed, i) for i in range(self.samples)]
        for i in range(self.samples):
            dist.sample(self.params, self.seed, i)
        self._twins: dict = {}  # per gripper: the nominal twin's and every sample's Twin, built on first use
        self._checkers: dict = {}  # per gripper: the samples' collision checkers
        self._order = list(range(self.samples))  # evaluate_bounded's order of the samples: the costliest at the last complete one first

    def _twins_of(self, gripper: str) -> list:
        """The nominal Twin then the N samples' (built once: every generation reuses their compiled models)."""
        if gripper not in self._twins:
            from plir_twin.model.twin import Twin

            params = [self.params] + [self.params.replace(v, source="ensemble") for v in self._values]
            self._twins[gripper] = [Twin(p, gripper) for p in params]
        return self._twins[gripper]

    def evaluate(self, command: Command) -> TrajectoryRecord:
        return self.evaluate_batch([command])[0]

    def evaluate_batch(self, commands) -> list[TrajectoryRecord]:
        """The robust records of ``commands``: every command's nominal twin and N samples in one ``simulate_batch``
        (a spacetime generation of P commands is P x (N + 1) rollouts stepped together). A command whose nominal
        twin goes unstable raises its SimulationError, as the closed-loop evaluator does (spacetime then
        evaluates the generation one command at a time)."""
        cs = [as_command(c) for c in commands]
        n = self.samples + 1
        recs = self._rollouts([(c, k) for c in cs for k in range(n)])
        out = []
        for j, c in enumerate(cs):
            block = recs[j * n:(j + 1) * n]
            self._nominal_ok(c, block[0])
            outs = self._outcomes(c, block[0], list(range(self.samples)), block[1:])
            self._reorder(dict(enumerate(outs)))
            out.append(self._robust_record(block[0], outs))
        return out

    def _rollouts(self, jobs: list[tuple]) -> list:
        """One ``simulate_batch`` of ``jobs`` ((command, k): k = 0 the nominal twin with ``plir simulate``'s options,
        k = i + 1 sample i with its noise seed); None for an unstable rollout."""
        if not jobs:
            return []
        twins = self._twins_of(jobs[0][0].gripper)
        sensors = {"ideal_sensors": self.dist.sensors == "ideal", "faults": self.dist.faults}
        opts = [Options() if k == 0 else Options(seed=noise_seed(self.seed, k - 1), **sensors) for _, k in jobs]
        return simulate_batch([c for c, _ in jobs], [twins[k] for _, k in jobs], opts, nthread=self.nthread or os.cpu_count() or 1,
                              unstable="flag")

    def _nominal_ok(self, c: Command, rec) -> None:
        if rec is None:
            simulate_batch([c], [self._twins_of(c.gripper)[0]], [Options()])  # raises the nominal twin's instability
            raise SimulationError("the nominal twin's rollout went unstable in the robust batch")

    def _outcomes(self, c: Command, nominal: TrajectoryRecord, idx: list[int], recs: list) -> list[Sample]:
        """The Samples of ``idx`` from their rollouts ``recs``, the target the nominal rollout's final gripper position."""
        checkers = self._checkers.setdefault(c.gripper, _Checkers(self.boxes, c.gripper))
        params = self._twins_of(c.gripper)
        outs = [_outcome(i, noise_seed(self.seed, i), self._values[i], r, checkers(params[i + 1].params), nominal.ee_path[-1])
                for i, r in zip(idx, recs)]
        return [Sample(**{f.name: getattr(o, f.name) for f in fields(o)}, cost_C=None if r is None else cost(r, "ito", self.objective))
                for o, r in zip(outs, recs)]

    def cost_of(self, record: TrajectoryRecord, method: str) -> float:
        """What an optimiser on this evaluator minimises (:func:`plir_twin.sim.evaluator.cost_on`): for ITO and spacetime
        the robust record's cost (``charge_penalised_C``: the statistic over the samples under :attr:`objective`, the
        clearance penalty on top); for TRO the nominal record's :func:`~plir_twin.sim.evaluator.cost`."""
        return record.charge_penalised_C if method == "ito" else cost(record, method, self.objective)

    @property
    def bounds_cost(self) -> bool:
        """Whether a part of the samples bounds the robust cost from below (:meth:`evaluate_bounded`): with the largest
        J^P (``quantile`` 1) only, since the max and the clearance penalty's sum only grow with more samples."""
        return self.quantile == 1.0

    def evaluate_bounded(self, command: Command, stop, partial: Partial | None = None) -> tuple[TrajectoryRecord, Partial]:
        """The robust record of ``command``, rolled out in chunks (:data:`BOUND_CHUNKS`, the nominal twin with the
        first), the samples in the order of their robust share at the last complete evaluation, the largest first; after
        each chunk, ``stop(record)`` on the record of the samples so far (its ``charge_penalised_C`` a lower bound of
        the complete one where at least one sample is stable and :attr:`bounds_cost`; ``stop`` is asked only then)
        ends it early. Returns (record, the :class:`Partial` evaluation: pass it back to go on where it stopped).
        A complete record is :meth:`evaluate`'s to the bit: each rollout is the same whichever batch it is in."""
        c = as_command(command) if partial is None else partial.command
        part = partial or Partial(c, None, {})
        todo = [i for i in self._order if i not in part.outcomes]
        while todo:
            size = next((int(k) for k in np.cumsum(BOUND_CHUNKS) if k > len(part.outcomes)), self.samples) - len(part.outcomes)
            size = size if stop is not None and self.bounds_cost else len(todo)  # nothing to stop: one batch
            chunk, todo = todo[:size], todo[size:]
            recs = self._rollouts([(c, 0)] * (part.nominal is None) + [(c, i + 1) for i in chunk])
            if part.nominal is None:
                self._nominal_ok(c, recs[0])
                part.nominal, recs = recs[0], recs[1:]
            part.outcomes.update(zip(chunk, self._outcomes(c, part.nominal, chunk, recs)))
            rec = self._robust_record(part.nominal, [part.outcomes[i] for i in sorted(part.outcomes)])
            if todo and stop is not None and self.bounds_cost and any(not o.unstable for o in part.outcomes.values()) and stop(rec):
                rec.extra["robust"]["evaluated_samples"] = len(part.outcomes)
                return rec, part
        self._reorder(part.outcomes)
        return rec, part

    def _reorder(self, outcomes: dict) -> None:
        """:meth:`evaluate_bounded`'s order from a complete evaluation's Outcomes by index: the largest J^P first
        (an unstable sample, which counts with the worst J^P and a clearance penalty, before them), ties by index."""
        share = {i: o.cost_C if not o.unstable else np.inf for i, o in outcomes.items()}
        self._order = sorted(share, key=lambda i: (-share[i], i))

    def _robust_record(self, rec: TrajectoryRecord, outs: list[Sample]) -> TrajectoryRecord:
        stable = [o.cost_C for o in outs if not o.unstable]
        worst = max(stable) if stable else cost(rec, "ito", self.objective)
        jp = np.array([worst if o.unstable else o.cost_C for o in outs], float)
        stat = float(jp.mean()) if self.quantile is None else float(np.quantile(jp, self.quantile))
        short = []
        for o in outs:
            if o.unstable:
                short.append(0.01)
            elif o.touches or (o.clearance_m is not None and o.clearance_m < self.clearance_m):
                short.append(max(self.clearance_m - (o.clearance_m if o.clearance_m is not None else 0.0), 0.0))
        penalty = float(sum(CLEARANCE_PENALTY_C * (1.0 + s / 0.01) for s in short))
        robust = {"samples": self.samples, "seed": self.seed, "objective": self.objective,
                  "statistic": "mean" if self.quantile is None else f"quantile {self.quantile:g}",
                  "charge_penalised_C": stat, "clearance_penalty_C": penalty, "violating_samples": len(short),
                  "unstable_samples": sum(o.unstable for o in outs), "nominal_charge_penalised_C": rec.charge_penalised_C,
                  "mean_charge_C": float(np.mean([o.charge_C for o in outs if not o.unstable])) if stable else None,
                  "max_limit_ratio": {k: max(o.limit_ratio[k] for o in outs if not o.unstable) for k in LIMITS} if stable else None}
        return replace(rec, charge_penalised_C=stat + penalty, penalties_C={**rec.penalties_C, "clearance": penalty},
                       extra={**rec.extra, "robust": robust})

    def __repr__(self) -> str:
        return f"RobustEvaluator({self.samples} samples of {self.dist.source}, seed {self.seed})"
