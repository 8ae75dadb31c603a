"""The identification core: parameters with their bounds and edit, the residual interface, the Jacobian.

As MuJoCo's ``sysid`` separates parameter, model modifier, residual and optimiser, so does this package:
a :class:`Parameter` carries its bounds and its edit (overlay keys of :class:`~plir_twin.params.Params`,
each within its physical bounds from :mod:`plir_twin.params`), a residual definition is anything with
:meth:`Residuals.residuals_many` (batched where the closed loop batches), :func:`forward_difference` is
the one finite-difference Jacobian, and :mod:`plir_twin.identify.solvers` holds the optimiser entry and
its backends. :mod:`plir_twin.identify.fit` (lab logs, closed loop) and :mod:`plir_twin.identify.calibrate`
(the dissertation's ID-model numbers) are residual definitions over it. docs/identification.md has the detail.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Protocol, Sequence

import numpy as np

from plir_twin.exceptions import ParameterError
from plir_twin.params import Params, spec


@dataclass(frozen=True)
class Parameter:
    """A fitted quantity: one value driving one or more overlay keys of :class:`~plir_twin.params.Params`, with bounds.

    ``names``: the overlay keys it edits (``rear_arm.static_friction``; several for a shared V_max). ``lower``,
    ``upper``: its admissible range in ``unit``. ``scale=False``: every name gets the value; ``scale=True``:
    the value is a factor and every name gets its base value times it (their proportions are kept).
    """

    key: str
    names: tuple[str, ...]
    lower: float
    upper: float
    unit: str
    note: str = ""
    scale: bool = False

    @classmethod
    def of(cls, name: str, lower: float | None = None, upper: float | None = None, note: str = "") -> "Parameter":
        """One overlay key, bounded by ``lower``/``upper`` (default: its physical bounds, :func:`plir_twin.params.spec`);
        a range that leaves the physical bounds is a :class:`~plir_twin.exceptions.ParameterError` naming the key."""
        s = spec(name)
        lo = s.minimum if lower is None else float(lower)
        hi = s.maximum if upper is None else float(upper)
        if lo is None or hi is None or (s.minimum is not None and lo < s.minimum) or (s.maximum is not None and hi > s.maximum) or not lo < hi:
            raise ParameterError(f"bounds of '{name}' [{lo}, {hi}] must be an interval within its physical range [{s.minimum}, {s.maximum}] {s.unit}")
        return cls(name, (name,), lo, hi, s.unit, note)

    def edits(self, base: Params, value: float) -> dict[str, float]:
        """The overlay edits of this parameter at ``value``: {overlay key: value} (a scale: base value x factor)."""
        return {n: float(value) * base[n] if self.scale else float(value) for n in self.names}

    def value_in(self, params: Params, base: Params) -> float:
        """This parameter's value in ``params`` (a scale: relative to ``base``)."""
        first = self.names[0]
        return params[first] / base[first] if self.scale else params[first]


def apply(base: Params, parameters: Sequence[Parameter], values, source: str) -> Params:
    """``base`` with every parameter's edit at its value (the model modifier: one :meth:`Params.replace`)."""
    new: dict[str, float] = {}
    for p, v in zip(parameters, values):
        new.update(p.edits(base, v))
    return base.replace(new, source=source)


class Residuals(Protocol):
    """A residual definition: the residual vectors (m,) of parameter vectors (n,) in the fit's coordinates.

    Residual definitions batch what they can: :mod:`plir_twin.identify.fit` steps every vector's rollouts in
    one ``mujoco.batch`` call; :mod:`plir_twin.identify.calibrate` evaluates them one after another. A vector the
    model cannot evaluate gives a non-finite residual (fit) or a fixed penalty (calibrate)."""

    def residuals_many(self, xs: Sequence[np.ndarray]) -> list[np.ndarray]: ...


class GroupedResiduals(Residuals, Protocol):
    """Residuals whose cost splits by group (fit: one group per joint), for the pattern search."""

    @property
    def groups(self) -> list[int | None]:
        """Per parameter: the group whose cost judges it (None: the total cost)."""

    def costs(self, r: np.ndarray) -> tuple[float, np.ndarray]:
        """The robust cost of a residual vector in total and per group."""


@dataclass(frozen=True)
class Sequential:
    """A residual function of one vector as a :class:`Residuals` (evaluated in order, one after another)."""

    fun: Callable[[np.ndarray], np.ndarray]

    def residuals_many(self, xs: Sequence[np.ndarray]) -> list[np.ndarray]:
        return [self.fun(x) for x in xs]


def forward_difference(residuals: Residuals, x: np.ndarray, steps: np.ndarray, upper: np.ndarray, taken_step: bool = False) -> np.ndarray:
    """Forward-difference Jacobian (m, n) of ``residuals`` at ``x`` (n,): column i from x + steps[i] e_i, a backward
    step where the forward one would pass ``upper``; a column that is not finite on that side is differenced towards
    the other (zero where both are not). All n + 1 vectors go to ``residuals_many`` at once (one batch for the fit).

    ``taken_step``: divide by the step actually taken, (x_i + h_i) - x_i in floating point (calibrate's convention),
    instead of the nominal h_i (fit's); the two differ by rounding only, each kept so that no output moves."""
    x = np.asarray(x, float)
    n = len(x)
    h = np.array(steps, float)
    back = x + h > upper
    h[back] = -h[back]
    pts = [x.copy() for _ in range(n)]
    for i in range(n):
        pts[i][i] += h[i]
    f0, *fs = residuals.residuals_many([x] + pts)
    den = [(p[i] - x[i]) if taken_step else h[i] for i, p in enumerate(pts)]
    cols = [(fi - f0) / d for fi, d in zip(fs, den)]
    bad = [i for i, c in enumerate(cols) if not np.all(np.isfinite(c))]
    if bad:  # not finite on that side: difference towards the other
        other = [x.copy() for _ in bad]
        for y, i in zip(other, bad):
            y[i] -= h[i]
        for i, y, fi in zip(bad, other, residuals.residuals_many(other)):
            d = (x[i] - y[i]) if taken_step else h[i]
            cols[i] = (f0 - fi) / d if np.all(np.isfinite(fi)) else np.zeros_like(f0)
    return np.column_stack(cols)
