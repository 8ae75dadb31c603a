"""Fuzzing parameter overlays: whatever TOML a user writes, the overlay is refused with a ParameterError
(one line naming the file and key) or gives a parameter set whose every value is finite and in bounds."""

import math

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from plir_twin.exceptions import ParameterError
from plir_twin.params import ACTUATORS, SCHEMA, Params, spec

TABLES = [f"actuator.{a}" for a in ACTUATORS] + [s for s in SCHEMA if s not in ACTUATORS] + ["bogus", "actuator.elbow"]
KEYS = sorted({k for keys in SCHEMA.values() for k in keys}) + ["nonsense"]
VALUES = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True), st.integers(min_value=-10**30, max_value=10**30), st.booleans(),
    st.text(max_size=5), st.lists(st.floats(allow_nan=False), max_size=2),
)


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return "nan" if math.isnan(v) else ("inf" if v == math.inf else "-inf" if v == -math.inf else repr(v))
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"').replace("\n", " ") + '"'
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    return str(v)


@settings(max_examples=150, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.lists(st.tuples(st.sampled_from(TABLES), st.sampled_from(KEYS), VALUES), min_size=1, max_size=4))
def test_a_random_overlay_is_refused_with_one_line_or_gives_valid_values(tmp_path, entries):
    tables: dict[str, dict] = {}
    for table, key, value in entries:
        tables.setdefault(table, {})[key] = value
    text = "\n".join(f"[{t}]\n" + "\n".join(f"{k} = {_toml_value(v)}" for k, v in kv.items()) for t, kv in tables.items()) + "\n"
    f = tmp_path / "overlay.toml"
    f.write_text(text)
    try:
        p = Params().with_overlay(f)
    except ParameterError as exc:
        msg = str(exc)
        assert "\n" not in msg and msg
        return
    for name, value in p.changed().items():
        s = spec(name)
        assert math.isfinite(value)
        assert s.minimum is None or value >= s.minimum
        assert s.maximum is None or value <= s.maximum
