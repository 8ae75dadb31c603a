"""models/README.md's parameter table (plir_twin.model.readme.parameter_table)."""

import re

import pytest

from plir_twin.model.readme import bounds_cell, parameter_table
from plir_twin.params import ACTUATORS, NAMES, SCHEMA, Params

ROW = re.compile(r"^\| `([a-z_]+\.[a-z_0-9]+)` \|")


def _rows(text):
    """{name: (value, unit, bounds, source)} from the table rows; every row must have exactly five cells (the
    bounds column came with the parameters' physical bounds)."""
    rows = {}
    for line in text.splitlines():
        if not ROW.match(line):
            continue
        assert line.endswith(" |"), line
        cells = line[2:-2].split(" | ")
        assert len(cells) == 5, f"a cell holds a '|' and breaks the table: {line}"
        name = cells[0].strip("`")
        assert name not in rows, f"{name} listed twice"
        rows[name] = tuple(cells[1:])
    return rows


@pytest.fixture(scope="module")
def table():
    return parameter_table()


def test_every_schema_entry_has_one_row_with_its_unit_and_source(table):
    rows = _rows(table)
    expected = [f"{s}.{k}" for s, keys in SCHEMA.items() for k in keys]
    assert list(rows) == expected  # all of them, in schema order, nothing else
    assert len(rows) == len(NAMES) == sum(len(k) for k in SCHEMA.values())
    for section, keys in SCHEMA.items():
        for key, spec in keys.items():
            _, unit, bounds, source = rows[f"{section}.{key}"]
            assert unit == spec.unit and source == spec.source and bounds == bounds_cell(spec)


def test_values_are_the_defaults_to_six_significant_digits(table):
    rows = _rows(table)
    p = Params()
    for name, (value, _, _, _) in rows.items():
        assert float(value) == pytest.approx(p[name], rel=5e-6, abs=0.0), name


def test_dissertation_values_in_the_table(table):
    """Spot checks typed from the dissertation: Tables A.1-A.4, Sections 2.3.4.1, 2.4 and 2.6.2."""
    rows = _rows(table)
    expect = {
        "rear_arm.kp": ("364.28", "A/rad"), "rear_arm.integral_time": ("0.56", "s"), "front_arm.derivative_time": ("0.13", "s"),
        "gripper.derivative_alpha": ("0.1", "-"), "core.kp": ("28.41", "A/rad"), "core.integral_time": ("0.19", "s"),
        "core.derivative_time": ("0.47", "s"), "core.derivative_alpha": ("0.034", "-"), "gripper.gear": ("488", "-"),
        "core.gear": ("516", "-"), "core.motor_constant": ("0.007", "N m/A"), "rear_arm.motor_constant": ("0.019", "N m/A"),
        "rear_arm.torque_limit": ("33", "N m"), "core.torque_limit": ("10.5", "N m"), "simulation.control_period": ("0.015", "s"),
        "battery.component_current": ("0.75", "A"), "rear_arm.inductance": ("0.000684", "H"),
    }
    for name, (value, unit) in expect.items():
        assert rows[name][:2] == (value, unit), name


def test_sections_have_headings_in_schema_order(table):
    headings = [line[4:] for line in table.splitlines() if line.startswith("### ")]
    assert headings == [f"actuator `{s}`" if s in ACTUATORS else f"`{s}`" for s in SCHEMA]
    assert table.startswith("# models/\n")
    assert table.count("| name | value | unit | bounds | source |") == len(SCHEMA)


def test_changed_values_show_and_nothing_else_changes(table):
    changed = parameter_table(Params({"mass.core": 2.9, "core.backlash": 0.038, "geometry.arm_length": 0.2234567}))
    a, b = _rows(table), _rows(changed)
    diff = {n for n in a if a[n] != b[n]}
    assert diff == {"mass.core", "core.backlash", "geometry.arm_length"}
    assert b["mass.core"][0] == "2.9" and b["core.backlash"][0] == "0.038"
    assert b["geometry.arm_length"][0] == "0.223457"  # six significant digits
    assert [line for line in table.splitlines() if not ROW.match(line)] == [
        line for line in changed.splitlines() if not ROW.match(line)
    ]
