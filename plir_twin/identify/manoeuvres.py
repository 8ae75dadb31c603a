"""Identification manoeuvres: joint-space test commands to run on the robot (or the stand-in) and log.

:func:`joint_sweep` (every joint out and back at about 0.1 rad/s through the pose where its gravity torque changes
sign, so backlash shows), :func:`breakaway_test` (slow ramps under a soft loop, so static friction shows, as on the
motor test bench) and :func:`backlash_swings` (one log per gravity-loaded joint). All return piecewise-linear
:class:`~plir_twin.trajectory.command.Command` s (rad, s, chain order) for ``simulate`` and the lab stand-in
(Sections 5.3.2, 6.1). Why each test is built as it is: docs/identification.md#test-manoeuvres-plir_twinidentifymanoeuvres.
"""

from __future__ import annotations

from plir_twin.exceptions import IdentificationError
from plir_twin.model.kinematics import Kinematics
from plir_twin.model.mjcf import configuration
from plir_twin.params import ACTUATORS, Params, overlay_text
from plir_twin.trajectory.command import Command, joint_reference

# joint index (chain order), amplitude [rad] from home. The detached arm's gravity torque changes
# sign about 0.15 rad below home, so -0.25 takes it through (in the rear configuration that arm is
# the physical rear arm). The attached gripper's torque changes sign only about 0.3 rad below home,
# and there the Table A.3 loop limit-cycles in the damped gap (22 A peak to peak after a -0.45 rad
# swing, see models/README.md), so the sweep stays short of it: the gripper's backlash is left
# unexcited, and identification reports it as such.
SWEEP = {
    "front": ((0, -0.15), (1, 0.2), (2, 0.25), (3, -0.25)),
    "rear": ((3, -0.25),),
}
# backlash swings: (joint index, amplitude [rad]) per configuration, one log each. The attached
# gripper's gravity torque changes sign about 0.3 rad below home, the distal arm's about 0.15 rad;
# amplitudes chosen by identifying the stand-in's logs over 4 noise draws (the rear arm: -0.3 gave
# +4.5% .. +10%, -0.25 +10% .. +11%; the front arm: -0.25 -3% .. +5%, -0.3 -15% .. -5%)
SWING = {
    "front": ((0, -0.4), (3, -0.25)),
    "rear": ((3, -0.3),),
}
SWING_RAMP_S, SWING_HOLD_S, SWING_REPEATS = 1.0, 1.0, 2
BREAKAWAY_RAMPS = ((0, -0.1), (1, 0.1), (2, 0.15), (3, -0.1))  # joint index, amplitude [rad]
BREAKAWAY_KP_FACTOR = 0.15


def breakaway_controller(base: Params | None = None) -> dict[str, float]:
    """The break-away test's loop: every joint's k_p at 15% of its table value, no lead network
    (T_d = 0), the integrator as in the tables. Stable on the arms' 4.8 kg m^2 reflected inertia
    through the motors' Coulomb friction; about 0.07 A of current per potentiometer step on the arms."""
    p = base if base is not None else Params()
    out = {}
    for a in ACTUATORS:
        out[f"{a}.kp"] = p[f"{a}.kp"] * BREAKAWAY_KP_FACTOR
        out[f"{a}.derivative_time"] = 0.0
    return out


def breakaway_controller_toml(base: Params | None = None) -> str:
    return overlay_text(breakaway_controller(base), "The break-away test's controller (plir_twin.identify.manoeuvres.breakaway_controller): "
                        f"k_p at {BREAKAWAY_KP_FACTOR:.0%} of Tables A.3/A.4, no lead network.\n"
                        "Identify a break-away log with this overlay as --base.")


def _out_and_back(gripper: str, moves, ramp_s: float, hold_s: float, name: str, repeats: int = 1) -> Command:
    home = Kinematics(gripper=gripper).home
    times, poses = [0.0, 0.5], [home, home]
    for joint, amp in moves:
        out = home.copy()
        out[joint] += amp
        for _ in range(repeats):
            for target in (out, home):
                times += [times[-1] + ramp_s, times[-1] + ramp_s + hold_s]
                poses += [target, target]
    return joint_reference(times, poses, gripper=gripper, name=name)


def joint_sweep(gripper: str = "front", ramp_s: float = 2.0, hold_s: float = 0.5) -> Command:
    """Every joint of :data:`SWEEP` in turn out and back from home (ramps of ``ramp_s``, holds of
    ``hold_s``), the others holding."""
    return _out_and_back(gripper, SWEEP[gripper], ramp_s, hold_s, f"joint sweep ({gripper} gripper detached)")


def breakaway_test(gripper: str = "front", ramp_s: float = 2.0, hold_s: float = 0.5, repeats: int = 2,
                   joint: str | None = None) -> Command:
    """Slow ramps out and back, ``repeats`` times (every start of motion is one break-away
    measurement), to be run under :func:`breakaway_controller`: on every joint in turn, or with
    ``joint`` (a joint name) on that joint alone. Log one joint at a time where the others must not
    disturb it: under the soft loop a joint that has ramped hunts at its hold (the integrator
    against static friction, a few amperes), which shakes the next joint's ramps; fitted from one
    log of all four, the front arm's static friction scattered over -45% .. -3% between noise draws,
    from one log per joint within 6%."""
    moves = BREAKAWAY_RAMPS
    label = f"break-away test ({gripper} gripper detached)"
    if joint is not None:
        names = configuration(gripper).joints
        if joint not in names:
            raise IdentificationError(f"break-away test ({gripper} gripper detached): unknown joint {joint!r} (one of {', '.join(names)})")
        moves = tuple(m for m in BREAKAWAY_RAMPS if m[0] == names.index(joint))
        label = f"break-away test of {joint} ({gripper} gripper detached)"
    return _out_and_back(gripper, moves, ramp_s, hold_s, label, repeats)


def backlash_swings(gripper: str = "front") -> list[tuple[str, Command]]:
    """One command per joint of :data:`SWING` for this configuration, as ``(joint name, command)``:
    that joint out to its amplitude and back, :data:`SWING_REPEATS` times, in ramps of
    :data:`SWING_RAMP_S` with holds of :data:`SWING_HOLD_S`, the others holding home. Run them
    under :func:`breakaway_controller`; each joint gets its own log so that one joint's hunting at
    its holds does not shake the next joint's swing."""
    names = configuration(gripper).joints
    return [(names[j], _out_and_back(gripper, ((j, amp),), SWING_RAMP_S, SWING_HOLD_S,
                                     f"backlash swing of {names[j]} ({gripper} gripper detached)", SWING_REPEATS))
            for j, amp in SWING[gripper]]
