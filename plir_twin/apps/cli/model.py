"""``plir model info`` (joints, actuators, masses, limits) and ``plir model export`` (self-contained MJCF)."""

from __future__ import annotations

import argparse

from plir_twin.apps.cli.common import dumps, params_of, round_list
from plir_twin.apps.cli.options import Parser
from plir_twin.choices import Gripper, values


def cmd_model_export(args) -> int:
    from plir_twin.exceptions import RenderError
    from plir_twin.viz.render import select_backend

    try:
        select_backend()  # the export's picture renders off-screen; without a backend its README says why there is none
    except RenderError:
        pass
    from plir_twin.model.export import export

    paths = export(args.out, params_of(args), args.gripper)
    if args.json:
        print(dumps({"gripper": args.gripper, "files": [str(p) for p in paths]}, indent=2))
        return 0
    for path in paths:
        print(f"wrote {path}")
    return 0


def _joints(p, cfg, m) -> list[dict]:
    """Each actuated joint: its motor hinge's axis, range and backlash (rad)."""
    joints = []
    for name in cfg.joints:
        ap = p.actuator(name)
        joints.append(
            {
                "name": name,
                "axis": [round(float(v), 6) for v in m.joint(f"{name}_motor").axis],
                "range_rad": [ap["range_min"], ap["range_max"]],
                "backlash_rad": ap["backlash"],
            }
        )
    return joints


def _actuators(p, cfg) -> list[dict]:
    """Each dcmotor's constants (Table A.1 units: N m/A, ohm, H, kg m^2) and what follows from them."""
    actuators = []
    for name in cfg.joints:
        ap = p.actuator(name)
        k, r = ap["motor_constant"], ap["gear"]
        actuators.append(
            {
                "name": name,
                "type": "dcmotor",
                "gear": r,
                "motor_constant_NmA": k,
                "resistance_ohm": ap["resistance"],
                "inductance_H": ap["inductance"],
                "armature_kgm2": ap["armature"],
                "reflected_armature_kgm2": ap["armature"] * r * r,
                "viscous_friction_Nms": ap["viscous_friction"],
                "coulomb_friction_Nm": ap["coulomb_friction"],
                "static_friction_Nm": ap["static_friction"],
                "breakaway_torque_joint_Nm": ap["static_friction"] * r,
                "supply_voltage_V": ap["supply_voltage"],
                "torque_limit_Nm": ap["torque_limit"],
                "no_load_speed_rad_s": ap["supply_voltage"] / (k * r),
                "stall_current_A": ap["supply_voltage"] / ap["resistance"],
            }
        )
    return actuators


def model_info(p, gripper: str) -> dict:
    """What ``plir model info --json`` prints for parameters ``p`` and the detached ``gripper``."""
    import mujoco

    from plir_twin.model.mjcf import build_model, configuration, home_angles

    cfg = configuration(gripper)
    m = build_model(p, gripper)
    masses = {m.body(i).name: round(float(m.body_mass[i]), 6) for i in range(1, m.nbody) if m.body_mass[i] > 0}
    return {
        "model": "plir",
        "gripper": cfg.detached,
        "attached_gripper": cfg.attached,
        "frame": "line frame of the attached gripper: x up (gravity -x), z along the line, y lateral; metres",
        "passive_joint": {"name": "line_rotation", "axis": [0.0, 0.0, 1.0], "damping_Nms": p["line.damping"]},
        "joints": _joints(p, cfg, m),
        "actuators": _actuators(p, cfg),
        "masses_kg": masses,
        "total_mass_kg": round(sum(masses.values()), 6),
        "supply_voltage_V": p["rear_arm.supply_voltage"],
        "torque_limits_Nm": {n: p[f"{n}.torque_limit"] for n in cfg.joints},
        "home_theta": round_list([0.0, *home_angles(p)]),
        "timestep_s": m.opt.timestep,
        "mujoco_version": mujoco.__version__,
    }


def info_lines(info: dict) -> list[str]:
    """The text of ``plir model info``: the same numbers as its JSON."""
    masses = info["masses_kg"]
    lines = [
        f"PLIR twin, {info['gripper']} gripper detached ({info['attached_gripper']} attached); MuJoCo {info['mujoco_version']}",
        f"frame: {info['frame']}",
        f"total mass {info['total_mass_kg']:.3f} kg: " + ", ".join(f"{k} {v:.3f}" for k, v in masses.items()),
        f"{'joint':<10} {'range [rad]':<16} {'gear':>5} {'k_phi [N m/A]':>13} {'R [ohm]':>7} {'V_max [V]':>9} {'w_max [rad/s]':>13} "
        f"{'tau_lim [N m]':>13} {'break-away [N m]':>16}",
    ]
    for j, a in zip(info["joints"], info["actuators"]):
        lines.append(
            f"{j['name']:<10} [{j['range_rad'][0]:+.2f}, {j['range_rad'][1]:+.2f}]   {a['gear']:>5.0f} {a['motor_constant_NmA']:>13.3f} "
            f"{a['resistance_ohm']:>7.2f} {a['supply_voltage_V']:>9.1f} {a['no_load_speed_rad_s']:>13.3f} {a['torque_limit_Nm']:>13.1f} "
            f"{a['breakaway_torque_joint_Nm']:>16.2f}"
        )
    lines.append("gear: ratio r; k_phi: motor constant (Table A.1); R: armature resistance; V_max: supply voltage; w_max: no-load speed "
                 "V_max/(k_phi r), joint side; tau_lim: gearbox torque limit (Section 2.3.4.1); break-away: gear x static friction, joint side")
    return lines


def cmd_model_info(args) -> int:
    info = model_info(params_of(args), args.gripper)
    if args.json:
        print(dumps(info, indent=2))
        return 0
    for line in info_lines(info):
        print(line)
    return 0


def add_model_parser(sub, common: argparse.ArgumentParser) -> None:
    """``plir model`` and its ``info`` subcommand."""
    model = sub.add_parser("model", help="model information", parents=[common])
    msub = model.add_subparsers(dest="model_command", metavar="SUBCOMMAND", parser_class=Parser)
    info = msub.add_parser("info", help="joints, actuators, masses, limits, supply voltage", parents=[common])
    info.add_argument("--gripper", choices=values(Gripper), default=Gripper.FRONT.value, help="detached gripper (default front)")
    info.add_argument("--json", action="store_true", help="machine-readable output")
    info.set_defaults(func=cmd_model_info)
    exp = msub.add_parser("export", help="self-contained robot and scene MJCF for any parameters (defaults, --params overlay, identified.toml)",
                          parents=[common])
    exp.add_argument("--gripper", choices=values(Gripper), default=Gripper.FRONT.value, help="detached gripper (default front)")
    exp.add_argument("--out", required=True, metavar="DIR", help="output folder (robot and scene XML, overlay.toml, README.md)")
    exp.add_argument("--json", action="store_true", help="machine-readable output")
    exp.set_defaults(func=cmd_model_export)
