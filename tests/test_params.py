import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from plir_twin.exceptions import ParameterError
from plir_twin.params import NAMES, Params, overlay_text, read_overlay, spec


def test_defaults_are_the_dissertation_tables():
    p = Params()
    # Table A.1 (gripper and arms)
    for name in ("gripper", "rear_arm", "front_arm"):
        a = p.actuator(name)
        assert (a["motor_constant"], a["resistance"], a["inductance"]) == (0.019, 1.0, 6.84e-4)
        assert (a["armature"], a["viscous_friction"]) == (2.0e-5, 5.71e-5)
        assert (a["coulomb_friction"], a["static_friction"], a["gear"], a["backlash"]) == (0.0171, 0.04, 488.0, 0.033)
        assert (a["kp"], a["integral_time"], a["derivative_time"], a["derivative_alpha"]) == (364.28, 0.56, 0.13, 0.1)
        assert a["torque_limit"] == 33.0
    # Table A.2 (core)
    c = p.actuator("core")
    assert (c["motor_constant"], c["resistance"], c["inductance"]) == (0.007, 0.77, 7.7e-4)
    assert (c["armature"], c["viscous_friction"]) == (4.4e-6, 2.2e-6)
    assert (c["coulomb_friction"], c["static_friction"], c["gear"], c["backlash"]) == (0.002, 0.003, 516.0, 0.033)
    assert (c["kp"], c["integral_time"], c["derivative_time"], c["derivative_alpha"]) == (28.41, 0.19, 0.47, 0.034)
    assert c["torque_limit"] == 10.5
    assert p["battery.component_current"] == 0.75
    assert p["simulation.control_period"] == 0.015


def test_every_parameter_has_unit_and_source():
    for name in NAMES:
        s = spec(name)
        assert s.unit and s.source, name


def test_overlay_applies(tmp_path):
    f = tmp_path / "o.toml"
    f.write_text("[actuator.rear_arm]\nstatic_friction = 0.045\nbacklash = 0.04\nsupply_voltage = 12\n\n[geometry]\narm_length = 0.37\n")
    p = Params().with_overlay(f)
    assert p["rear_arm.static_friction"] == 0.045
    assert p["rear_arm.backlash"] == 0.04
    assert p["rear_arm.supply_voltage"] == 12.0
    assert p["geometry.arm_length"] == 0.37
    assert p["front_arm.static_friction"] == 0.04  # untouched
    assert p.changed() == {"rear_arm.static_friction": 0.045, "rear_arm.backlash": 0.04, "geometry.arm_length": 0.37}


@pytest.mark.parametrize(
    "text, fragment",
    [
        ("[actuator.rear_arm]\nstatic_fricton = 0.04\n", "unknown key 'static_fricton' in [actuator.rear_arm]"),
        ("[actuator.elbow]\nbacklash = 0.04\n", "unknown actuator [actuator.elbow]"),
        ("[actuator.core]\nbacklash = 'wide'\n", "core.backlash: expected a number, got str"),
        ("[actuator.core]\nbacklash = true\n", "core.backlash: expected a number, got bool"),
        ("[actuator.core]\nbacklash = -0.01\n", "core.backlash: must be >= 0.0"),
        ("[actuator.core]\ngear = 0\n", "core.gear: must be > 0"),
        ("[actuator.core]\ngear = nan\n", "core.gear: must be finite"),
        ("[geometry]\nlength = 1.0\n", "unknown key 'length' in [geometry]"),
        ("[weather]\nwind = 3\n", "unknown table or key 'weather'"),
        ("speed = 3\n", "unknown table or key 'speed'"),
        ("[actuator]\ncore = 3\n", "[actuator.core] must be a table"),
        ("this is not toml = = =\n", "not valid TOML"),
    ],
)
def test_overlay_errors_name_the_key(tmp_path, text, fragment):
    f = tmp_path / "bad.toml"
    f.write_text(text)
    with pytest.raises(ParameterError) as err:
        read_overlay(f)
    msg = str(err.value)
    assert fragment in msg
    assert str(f) in msg
    assert "\n" not in msg


def test_missing_overlay(tmp_path):
    with pytest.raises(ParameterError, match="overlay file not found"):
        read_overlay(tmp_path / "nope.toml")


def test_range_consistency():
    with pytest.raises(ParameterError, match="range_min must be < core.range_max"):
        Params({"core.range_min": 1.0, "core.range_max": 0.5})


def test_unknown_name():
    with pytest.raises(ParameterError, match="unknown parameter 'rear_arm.colour'"):
        Params()["rear_arm.colour"]


@st.composite
def _values_within_bounds(draw):
    """Up to eight parameters, each a value within its own bounds (a whole number for a count), that together
    form a valid set (the rules between parameters, e.g. the control period a whole number of timesteps, hold)."""
    names = draw(st.lists(st.sampled_from([n for n in NAMES if not n.endswith(("range_min", "range_max"))]), max_size=8, unique=True))
    values = {}
    for n in names:
        s = spec(n)
        if s.integer:
            values[n] = draw(st.integers(int(s.minimum), int(s.maximum)))
        else:
            lo = s.minimum if not s.positive or s.minimum > 0 else 1e-9
            values[n] = draw(st.floats(lo, s.maximum, allow_nan=False, allow_infinity=False))
    try:
        Params(values)
    except ParameterError:
        assume(False)
    return values


# the values used to range over 1e-6..1e3 for every parameter; with physical bounds they are drawn within each one's
@settings(max_examples=60, deadline=None)
@given(_values_within_bounds())
def test_overlay_text_round_trips(tmp_path_factory, values):
    f = tmp_path_factory.mktemp("ov") / "o.toml"
    f.write_text(overlay_text(values, header="round trip"))
    back = read_overlay(f)
    assert back == {k: float(v) for k, v in values.items()}
    assert Params().replace(values) == Params().with_overlay(f)
