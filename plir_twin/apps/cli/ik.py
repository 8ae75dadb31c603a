"""``plir ik``: damped least squares IK of the detached gripper's centre."""

from __future__ import annotations

import argparse
import math

from plir_twin.apps.cli.common import dumps, params_of, round_list
from plir_twin.apps.cli.options import finite
from plir_twin.choices import Gripper, values


def _ik_record(k, result) -> dict:
    return {
        "gripper": k.config.detached,
        "target": round_list(result.target),
        "theta": round_list(result.theta, 9),
        "joints": ["line_rotation", *k.joints],
        "position": round_list(result.position, 9),
        "residual_m": float(result.residual_m),
        "iterations": result.iterations,
        "static_torque_Nm": round_list(k.static_torque(result.q), 6),
    }


def cmd_ik(args) -> int:
    from plir_twin.model.kinematics import Kinematics

    k = Kinematics(params_of(args), args.gripper)
    rec = _ik_record(k, k.ik([args.x, args.y, args.z]))
    if args.json:
        print(dumps(rec, indent=2))
        return 0
    print(f"target ({args.x:g}, {args.y:g}, {args.z:g}) m, {rec['gripper']} gripper: residual {rec['residual_m'] * 1000:.3f} mm "
          f"after {rec['iterations']} iterations")
    for name, value, tau in zip(rec["joints"], rec["theta"], [None, *rec["static_torque_Nm"]]):
        extra = "" if tau is None else f"   static torque {tau:+7.3f} N m"
        print(f"  {name:<14} {value:+.6f} rad ({math.degrees(value):+8.3f} deg){extra}")
    return 0


def add_ik_parser(sub, common: argparse.ArgumentParser) -> None:
    """The ``plir ik`` subcommand."""
    ik = sub.add_parser("ik", help="inverse kinematics of one target", parents=[common])
    ik.add_argument("x", type=finite, help="target x (m, up)")
    ik.add_argument("y", type=finite, help="target y (m, lateral)")
    ik.add_argument("z", type=finite, help="target z (m, along the line)")
    ik.add_argument("--gripper", choices=values(Gripper), default=Gripper.FRONT.value, help="detached gripper (default front)")
    ik.add_argument("--json", action="store_true", help="machine-readable output")
    ik.set_defaults(func=cmd_ik)
