"""The known obstacle classes (plir_twin/data/classes/*.toml) as the automatic planner meets them (issues 28 and 29):
every passable class at its default dimensions is planned, front then rear pass, keeping the class's clearance from
its boxes and clear of the line. Before the line was an obstacle of the planner's graph the spacer, the splice and
the jumper's pistol grip needed operator assistance (the front gripper went straight down under the box and its
upper roller struck the line); the spacer's rear pass, below its arm, needs Chapter 3's 11 cm along x."""

import numpy as np
import pytest

from plir_twin.library.classes import load_classes
from plir_twin.plan.avoid import OK, avoid

CLASSES = load_classes()


@pytest.mark.parametrize("key", sorted(k for k, c in CLASSES.items() if c.passable))
def test_every_passable_class_at_its_defaults_is_planned_clear_of_its_boxes_and_the_line(key):
    cls = CLASSES[key]
    mans = avoid(cls.scenario(cls.defaults()))
    assert [(m.gripper, m.status) for m in mans] == [("front", OK), ("rear", OK)], [m.message for m in mans]
    for m in mans:
        c = m.clearance["commanded"]
        assert c.obstacles.distance_m >= cls.clearance and c.line.distance_m > 0.0, (m.gripper, c)
        inner = m.waypoints[1:-1]
        assert np.all(inner[:, 1] > 0.0)  # on the planner's side (+y of each pass's own frame, Figure 3.9)


def test_the_spacers_rear_pass_goes_below_its_arm_by_the_grippers_half_height():
    """The rear gripper's quadrant is the arm's side (the rear frame is turned 180 degrees about x): it passes below the
    arm, its centre at least the arm's depth, the gripper's 11 cm half-height and the clearance under the line."""
    cls = CLASSES["spacer"]
    dims = cls.defaults()
    front, rear = avoid(cls.scenario(dims))
    assert front.waypoints[1:-1, 0].max() == 0.0  # the front pass: beside the line, away from the arm
    assert rear.replans == 0 and rear.waypoints[:, 0].min() <= -(dims["drop"] + 0.11 + cls.clearance) + 1e-9
