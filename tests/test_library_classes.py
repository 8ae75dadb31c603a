"""Obstacle classes as data (plir_twin.library.classes): the shipped files, their boxes over the ranges, the checks."""

import numpy as np
import pytest

from plir_twin.exceptions import ClassError
from plir_twin.library.classes import get, load_class, load_classes, parse_class
from plir_twin.scenario import LIBRARY, MIN_EXTENT_M

KNOWN = {"spacer", "vibration_damper", "dead_end", "splice", "suspension_clamp", "jumper_pistol_grip"}


def _minimal(**over):
    data = {"name": "Test", "description": "a test class", "grippers": ["front"], "side": "+y", "clearance": 0.02,
            "inflation": [0.0, 0.03, 0.05],
            "dimension": [{"name": "length", "lo": 0.1, "hi": 0.2, "default": 0.15, "unit": "m", "why": "chosen: a test"}],
            "box": [{"name": "b", "min": [-0.05, -0.04, 0.28], "max": [0.03, 0.04, "0.28 + length"]}]}
    data.update(over)
    return data


def test_the_six_known_classes_load_and_every_box_is_valid_at_every_corner_of_the_ranges():
    classes = load_classes()
    assert set(classes) == KNOWN
    for key, c in classes.items():
        assert c.key == key and 2 <= len(c.dimensions) <= 4
        for d in c.dimensions:
            assert d.lo < d.hi and d.lo <= d.default <= d.hi and d.why.startswith("chosen:")
        for dims in c.corners():
            sc = c.scenario(dims)
            assert sc.avoidance.mode == "automatic" and len(sc.waypoints) == 0
            for b in sc.obstacles:
                assert all(h - lo >= MIN_EXTENT_M for lo, h in zip(b.lo, b.hi))
                assert b.lo[2] > 0.15 + c.inflation[2] + c.clearance  # the front gripper's start (0, 0, 0.15) is clear of it
    assert classes["dead_end"].passable is False and classes["dead_end"].grippers == ()
    assert "jumper" in classes["dead_end"].reason
    assert all(c.passable and c.grippers == ("front", "rear") for k, c in classes.items() if k != "dead_end")


def test_the_defaults_reproduce_the_predefined_boxes_of_sections_3_1_6_1_and_6_2():
    for key, name in (("suspension_clamp", "suspension clamp"), ("vibration_damper", "vibration damper"),
                      ("jumper_pistol_grip", "jumper pistol grip")):
        c = get(key)
        (box,) = c.boxes(c.defaults())
        ((lo, hi),) = LIBRARY[name]
        assert box.lo == lo and box.hi == hi


def test_boxes_follow_the_dimensions():
    c = get("suspension_clamp")
    (b,) = c.boxes({"length": 0.26, "drop": 0.07, "width": 0.12})
    assert b.lo == (-0.07, -0.06, 0.28) and b.hi == (0.04, 0.06, 0.54)
    assert np.allclose(c.normalised({"length": 0.26, "drop": 0.07, "width": 0.10}), [1.0, 0.0, 0.5])


@pytest.mark.parametrize("dims, words", [
    ({"length": 0.22, "drop": 0.09}, "dimension 'width' missing"),
    ({"length": 0.22, "drop": 0.09, "width": 0.10, "height": 1.0}, "unknown dimension 'height'"),
    ({"length": 0.30, "drop": 0.09, "width": 0.10}, "dimension 'length' = 0.3 m is outside its range 0.18 to 0.26 m"),
])
def test_check_names_the_class_and_the_dimension(dims, words):
    with pytest.raises(ClassError, match="class suspension_clamp") as err:
        get("suspension_clamp").check(dims)
    assert words in str(err.value)


def test_get_an_unknown_class_lists_the_known_keys():
    with pytest.raises(ClassError, match="unknown obstacle class 'insulator'.*suspension_clamp"):
        get("insulator")


@pytest.mark.parametrize("over, words", [
    ({"box": [{"name": "b", "min": ["__import__('os')", 0.0, 0.3], "max": [0.03, 0.04, 0.4]}]}, "box[0].min[0]"),
    ({"box": [{"name": "b", "min": ["length ** 2", 0.0, 0.3], "max": [0.03, 0.04, 0.4]}]}, "only numbers, dimension names"),
    ({"box": [{"name": "b", "min": ["-depth", 0.0, 0.3], "max": [0.03, 0.04, 0.4]}]}, "uses 'depth', not a dimension"),
    ({"box": [{"name": "b", "min": [-0.05, -0.04, "0.28 + length"], "max": [0.03, 0.04, 0.30]}]}, "box: not valid at"),
    ({"side": "-y"}, "side: must be one of +y"),
    ({"grippers": ["middle"]}, "grippers: expected a list"),
    ({"passable": False}, "reason: a class with passable = false"),
    ({"dimension": [{"name": "length", "lo": 0.2, "hi": 0.1, "default": 0.15, "unit": "m", "why": "chosen: x"}]}, "lo must be < hi"),
    ({"dimension": [{"name": "length", "lo": 0.1, "hi": 0.2, "default": 0.15, "unit": "m", "why": "because"}]}, "dimension[0].why"),
    ({"colour": "red"}, "unknown key 'colour'"),
])
def test_a_bad_class_is_refused_naming_the_key(over, words):
    with pytest.raises(ClassError) as err:
        parse_class(_minimal(**over), "test", "test.toml")
    assert str(err.value).startswith("test.toml: ") and words in str(err.value)


def test_a_bad_class_file_is_refused_naming_the_file_and_key(tmp_path):
    (tmp_path / "bad.toml").write_text('name = "Bad"\ndescription = "x"\ngrippers = ["front"]\nside = "+y"\nclearance = 0.02\n'
                                       'inflation = [0.0, 0.03, 0.05]\n[[dimension]]\nname = "length"\nlo = 0.1\nhi = 0.2\n'
                                       'default = 0.15\nunit = "m"\nwhy = "chosen: x"\n[[box]]\nname = "b"\n'
                                       'min = ["open(length)", 0.0, 0.3]\nmax = [0.03, 0.04, 0.4]\n')
    with pytest.raises(ClassError, match=r"bad.toml: box\[0\].min\[0\]: 'open\(length\)'"):
        load_class(tmp_path / "bad.toml")


@pytest.mark.process
def test_plir_library_classes_lists_them_text_matching_json(plir):
    import json

    rc, out, err = plir("library", "classes", "--json")
    assert rc == 0, err
    doc = json.loads(out)
    assert [c["key"] for c in doc["classes"]] == sorted(KNOWN)
    rc, text, err = plir("library", "classes")
    assert rc == 0, err
    for c in doc["classes"]:
        assert c["name"] in text
        for d in c["dimensions"]:
            assert f"{d['name']} {d['lo']:g}-{d['hi']:g} {d['unit']}" in text
    assert "not passable" in text
