"""Parameter distributions (TOML) for ensembles of perturbed twins (``plir ensemble``, ``plir optimise --robust``).

A distribution file names parameters as an overlay does (same tables, keys and physical bounds) and gives each a
value or a distribution (normal, truncated normal, uniform; in the parameter's own unit), plus an optional
``[sensors]`` table; ``identified.toml`` from ``plir identify`` is read directly (its 95% intervals become normals).
Sample ``i`` of seed ``S`` comes from ``numpy.random.default_rng([S, i])`` through the inverse CDF (common random
numbers). The format, what is refused and the sampling: docs/ensembles.md#distribution-files-optimisedistributionpy.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.special import ndtr, ndtri

from plir_twin.exceptions import ParameterError
from plir_twin.io import finite_number, read_text, read_toml
from plir_twin.params import ACTUATORS, NAMES, SCHEMA, SECTIONS, Params, check_value, spec, toml_key

SENSOR_MODES = ("ideal", "lab")
#: Parameters that cannot vary within one batch (one timestep, one frame) or are counts.
FIXED_ONLY = ("simulation.timestep", "simulation.control_period")
#: Samples of one seed: noise seeds ``S * SEED_STRIDE + i`` never repeat between seeds.
SEED_STRIDE = 100_000
MAX_SAMPLES = SEED_STRIDE - 1
_Z95 = 1.959963984540054  # the 97.5% point of the standard normal
_INTERVAL = re.compile(r"^#\s*([A-Za-z_][\w.]*):\s*95% interval\s*\[([^,\]]+),\s*([^\]]+)\](.*)$")


def noise_seed(seed: int, index: int) -> int:
    """The sensor-noise and packet-drop seed (``plir simulate --seed``) of sample ``index`` of ``seed``."""
    return int(seed) * SEED_STRIDE + int(index)


@dataclass(frozen=True)
class Marginal:
    """One parameter's distribution: ``kind`` "normal" (truncated to ``lo``..``hi``) or "uniform" on ``lo``..``hi``."""

    name: str
    kind: str
    lo: float
    hi: float
    mean: float = 0.0
    sd: float = 0.0

    def draw(self, u: float) -> float:
        """The value at quantile ``u`` in (0, 1) (inverse CDF)."""
        if self.kind == "uniform":
            return float(self.lo + u * (self.hi - self.lo))
        if self.sd == 0.0:
            return float(self.mean)
        a, b = self._cdf_range()
        x = self.mean + self.sd * float(ndtri(a + u * (b - a)))
        return float(min(max(x, self.lo), self.hi))

    def _cdf_range(self) -> tuple[float, float]:
        return float(ndtr((self.lo - self.mean) / self.sd)), float(ndtr((self.hi - self.mean) / self.sd))

    @property
    def spread(self) -> bool:
        return self.kind == "uniform" or self.sd > 0.0

    def describe(self) -> str:
        if self.kind == "uniform":
            return f"uniform [{self.lo:.6g}, {self.hi:.6g}]"
        cut = f", truncated to [{self.lo:.6g}, {self.hi:.6g}]" if self.sd > 0 else ""
        return f"normal mean {self.mean:.6g}, sd {self.sd:.6g}{cut}"


@dataclass(frozen=True)
class Distribution:
    """Fixed values, marginals (independent), and the sensors an ensemble plays; ``source`` is the file."""

    fixed: dict[str, float] = field(default_factory=dict)
    marginals: tuple[Marginal, ...] = ()
    sensors: str = "ideal"
    faults: float = 0.0
    source: str = "<distribution>"

    @property
    def varied(self) -> list[str]:
        """Names of the parameters that vary between samples (those with spread)."""
        return [m.name for m in self.marginals if m.spread]

    def values(self, seed: int, index: int) -> dict[str, float]:
        """Sample ``index`` of ``seed``: ``{name: value}`` of every fixed and distributed parameter."""
        out = dict(self.fixed)
        if self.marginals:
            u = np.random.default_rng([int(seed), int(index)]).random(len(self.marginals))
            out.update({m.name: m.draw(float(x)) for m, x in zip(self.marginals, u)})
        return out

    def sample(self, base: Params, seed: int, index: int) -> Params:
        """``base`` with sample ``index`` of ``seed`` applied (the rules between parameters checked)."""
        try:
            return base.replace(self.values(seed, index), source=self.source)
        except ParameterError as exc:
            raise ParameterError(f"{self.source}: sample {index} of seed {seed} is not a valid parameter set: {exc}") from None

    def describe(self) -> list[str]:
        """One line per parameter, for reports."""
        lines = [f"{n} = {v:.6g} (fixed)" for n, v in self.fixed.items()]
        lines += [f"{m.name}: {m.describe()}" for m in self.marginals]
        return lines + [f"sensors {self.sensors}, faults {self.faults:g} per frame"]


def _bounds(name: str) -> tuple[float, float]:
    s = spec(name)
    lo = s.minimum if s.minimum is not None else -math.inf
    hi = s.maximum if s.maximum is not None else math.inf
    return float(lo), float(hi)


def _marginal(name: str, entry: dict, where: str) -> Marginal:
    """A ``{mean, sd[, lo, hi]}`` or ``{uniform = [lo, hi]}`` table of parameter ``name``."""
    key = f"{where}{toml_key(name)}"
    s = spec(name)
    if s.integer or name in FIXED_ONLY:
        why = "a count" if s.integer else "one batch steps one timestep and frame"
        raise ParameterError(f"{key}: cannot be distributed ({why}); give a fixed number")
    allowed = {"uniform"} if "uniform" in entry else {"mean", "sd", "lo", "hi"}
    for k in entry:
        if k not in allowed:
            raise ParameterError(f"{key}.{k}: unknown key of a distribution (a normal has mean, sd and optionally lo, hi; "
                                 f"a uniform has only uniform = [lo, hi])")
    phys_lo, phys_hi = _bounds(name)
    if "uniform" in entry:
        pair = entry["uniform"]
        if not isinstance(pair, list) or len(pair) != 2:
            raise ParameterError(f"{key}.uniform: expected [lo, hi], got {pair!r}")
        lo, hi = (check_value(name, v, where, f"{toml_key(name)}.uniform[{k}]") for k, v in enumerate(pair))
        if not lo < hi:
            raise ParameterError(f"{key}.uniform: empty or inverted range [{lo:.6g}, {hi:.6g}] (needs lo < hi)")
        return Marginal(name, "uniform", lo, hi)
    for k in ("mean", "sd"):
        if k not in entry:
            raise ParameterError(f"{key}: a normal needs {k} (or give uniform = [lo, hi])")
    mean = check_value(name, entry["mean"], where, f"{toml_key(name)}.mean")
    sd = finite_number(entry["sd"], f"{key}.sd", ParameterError)
    if sd < 0:
        raise ParameterError(f"{key}.sd: must be >= 0, got {sd:.6g}")
    lo = check_value(name, entry["lo"], where, f"{toml_key(name)}.lo") if "lo" in entry else phys_lo
    hi = check_value(name, entry["hi"], where, f"{toml_key(name)}.hi") if "hi" in entry else phys_hi
    if not lo < hi:
        raise ParameterError(f"{key}: empty or inverted range lo = {lo:.6g}, hi = {hi:.6g} (needs lo < hi)")
    m = Marginal(name, "normal", lo, hi, mean, sd)
    if sd > 0:
        a, b = m._cdf_range()
        if not b - a > 1e-12:
            raise ParameterError(f"{key}: the normal (mean {mean:.6g}, sd {sd:.6g}) has no probability within [{lo:.6g}, {hi:.6g}]")
    elif not lo <= mean <= hi:
        raise ParameterError(f"{key}.mean: {mean:.6g} lies outside [{lo:.6g}, {hi:.6g}]")
    return m


def _intervals(text: str, where: str) -> dict[str, tuple[float, float, bool]]:
    """``{name: (lo, hi, identifiable)}`` from the ``# NAME: 95% interval [LO, HI]`` comments of an identified.toml."""
    out = {}
    for number, line in enumerate(text.splitlines(), start=1):
        m = _INTERVAL.match(line.strip())
        if not m:
            continue
        name = m.group(1)
        at = f"{where}line {number}: "
        if name not in NAMES:
            raise ParameterError(f"{at}unknown parameter '{name}' in a 95% interval comment")
        try:
            lo, hi = float(m.group(2)), float(m.group(3))
        except ValueError:
            raise ParameterError(f"{at}{name}: the 95% interval [{m.group(2)}, {m.group(3)}] is not two numbers") from None
        if not (math.isfinite(lo) and math.isfinite(hi) and lo <= hi):
            raise ParameterError(f"{at}{name}: the 95% interval [{lo:.6g}, {hi:.6g}] is not finite and ordered")
        out[name] = (lo, hi, "NOT IDENTIFIABLE" not in m.group(4))
    return out


def _from_interval(name: str, value: float, interval: tuple[float, float, bool]) -> Marginal:
    """An identified estimate with its 95% interval as a marginal (the module docstring's rule)."""
    lo, hi, identifiable = interval
    phys_lo, phys_hi = _bounds(name)
    if not identifiable and lo < hi:
        return Marginal(name, "uniform", max(lo, phys_lo), min(hi, phys_hi))
    return Marginal(name, "normal", phys_lo, phys_hi, value, (hi - lo) / (2.0 * _Z95))


def _sensors(table: object, where: str, entries: dict) -> tuple[str, float]:
    """The ``[sensors]`` table: ``mode`` and ``faults``; its other keys go to ``entries`` as sensor parameters."""
    if not isinstance(table, dict):
        raise ParameterError(f"{where}[sensors] must be a table")
    mode, faults = "ideal", 0.0
    for key, value in table.items():
        if key == "mode":
            if value not in SENSOR_MODES:
                raise ParameterError(f"{where}sensors.mode: must be one of {', '.join(map(repr, SENSOR_MODES))}, got {value!r}")
            mode = value
        elif key == "faults":
            faults = finite_number(value, f"{where}sensors.faults", ParameterError)
            if not 0.0 <= faults <= 1.0:
                raise ParameterError(f"{where}sensors.faults: must be a probability in [0, 1], got {faults:.6g}")
        elif key in SCHEMA["sensors"]:
            entries[f"sensors.{key}"] = value
        else:
            raise ParameterError(f"{where}unknown key '{key}' in [sensors] (known: mode, faults, {', '.join(SCHEMA['sensors'])})")
    return mode, faults


def _entries(data: dict, where: str) -> tuple[dict[str, object], str, float]:
    """``{flat name: number or table}`` of a parsed file, with its sensors' mode and faults."""
    entries: dict[str, object] = {}
    mode, faults = "ideal", 0.0

    def table(section: str, label: str, values: object) -> None:
        if not isinstance(values, dict):
            raise ParameterError(f"{where}{label} must be a table")
        for key, value in values.items():
            if key not in SCHEMA[section]:
                raise ParameterError(f"{where}unknown key '{key}' in {label} (known: {', '.join(SCHEMA[section])})")
            entries[f"{section}.{key}"] = value

    for top, values in data.items():
        if top == "actuator":
            if not isinstance(values, dict):
                raise ParameterError(f"{where}'actuator' must be a table of [actuator.NAME] tables")
            for act, keys in values.items():
                if act not in ACTUATORS:
                    raise ParameterError(f"{where}unknown actuator [actuator.{act}] (one of {', '.join(ACTUATORS)})")
                table(act, f"[actuator.{act}]", keys)
        elif top == "sensors":
            mode, faults = _sensors(values, where, entries)
        elif top in SECTIONS:
            table(top, f"[{top}]", values)
        else:
            raise ParameterError(f"{where}unknown table or key '{top}' (known: actuator, {', '.join(SECTIONS)})")
    return entries, mode, faults


def read(path: str | Path) -> Distribution:
    """Read a distribution file, or an ``identified.toml`` (see the module docstring); ParameterError naming
    the file and the key for anything it refuses."""
    p = Path(path)
    where = f"{p}: "
    data = read_toml(p, "distribution", ParameterError)
    entries, mode, faults = _entries(data, where)
    intervals = _intervals(read_text(p, "distribution", ParameterError), where)
    fixed: dict[str, float] = {}
    marginals: dict[str, Marginal] = {}
    for name, entry in entries.items():
        if isinstance(entry, dict):
            marginals[name] = _marginal(name, entry, where)
            continue
        value = check_value(name, entry, where, toml_key(name))
        if name in intervals:
            marginals[name] = _from_interval(name, value, intervals[name])
        else:
            fixed[name] = value
    for name in intervals:
        if name not in entries:
            raise ParameterError(f"{where}{name}: a 95% interval comment but no value of it in the file")
    ordered = tuple(marginals[n] for n in NAMES if n in marginals)
    return Distribution(fixed, ordered, mode, faults, str(p))
