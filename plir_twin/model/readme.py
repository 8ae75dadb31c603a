"""Markdown reports; for now the model's parameter table (``models/README.md``)."""

from __future__ import annotations

from plir_twin.params import ACTUATORS, SCHEMA, Params
from plir_twin.tables import markdown_table


def _fmt(v: float) -> str:
    return f"{v:.6g}"


def _intro() -> list[str]:
    """The title and what is generated from what."""
    return [
        "# models/",
        "",
        "`plir.xml` (the robot, front configuration: rear gripper attached) and `scene.xml` (the same robot",
        "with the line, floor, lights and cameras; self-contained, it does not include `plir.xml`) are",
        "**generated** from `plir_twin/params.py` by `python -m plir_twin.model --write`, which builds them",
        "with `mujoco.MjSpec` (`plir_twin.model.mjcf.build_spec`) and saves them with `MjSpec.to_xml`;",
        "a test fails when they are out of date. Edit the parameters, not the XML. `plir_rear.xml` and",
        "`scene_rear.xml` are the rear configuration (front gripper attached), from the same parameters. Any",
        "value can be changed for one run with an overlay file (`--params FILE`, names as below);",
        "`plir model export --params FILE --out DIR` writes these files for any overlay or identified set.",
        "Open a scene in MuJoCo's viewer with `python -m mujoco.viewer --mjcf models/scene.xml`.",
        "",
    ]


def _conventions() -> list[str]:
    """Frames, joints, actuators, friction, integrator, contacts."""
    return [
        "## Frames and conventions",
        "",
        "- World = line frame of the attached gripper (Sections 2.1, 3.2.1, 5.1.1.1): origin at the attached",
        "  gripper's centre on the line, z along the line towards the detached gripper, x up (gravity -x), y lateral.",
        "- Joint zero: rear arm hanging straight down, core horizontal, front arm straight up. Gripper and arm",
        "  joints rotate about +y, the core joint about +x (right-hand rule). The `home` keyframe has both",
        "  grippers on the line `geometry.home_spacing` apart and is a rest pose (`plir_twin.model.mjcf.home_rest_state`): each",
        "  gap closed on the flank gravity closes it to (the core's, which gravity does not load, centred), the holding",
        "  control in `ctrl` (the gravity torque / gear, N m motor side) and the currents it holds with in `act`; from it the",
        "  links drift less than 0.1 mrad in 1 s (tested on every file; 1.0 urad measured). `plir model export` writes a",
        "  Menagerie-style folder: these files with a `scene.xml` that `<include>`s the robot, LICENSE, CHANGELOG.md, a README.md",
        "  of its own and a picture.",
        "- Every actuated joint is two coincident hinges (MuJoCo's backlash pattern): `NAME_motor`, driven by",
        "  the `dcmotor` actuator `NAME`, and `NAME_backlash`, limited to +-backlash/2. The fixed tendon `NAME`",
        "  is their sum, the link angle the potentiometer reads (sensors `NAME_angle`, `NAME_velocity`).",
        "- Actuator input: motor-side torque `k_phi * I_cmd` (the on-board controller's current command,",
        "  Section 5.3.1). `controller=\"0 0 0 0 0 V_max\"`: the driver compensates back-EMF and clamps the",
        "  terminal voltage at the supply voltage, so the speed limit emerges (about V_max/(k_phi r) unloaded).",
        "  Armature currents are the dcmotor's current activation (`plir_twin.model.mjcf.actuator_current`):",
        "  MuJoCo has no current sensor.",
        "- Friction is motor side, in Table A.1/A.2 units: viscous via the actuator's `damping`, Coulomb and",
        "  static via dcmotor's LuGre model (`lugre=\"sigma0 sigma1 coulomb static stribeck\"`). The actuator's",
        "  `armature` and `damping` are reflected by gear^2, so the joint-side break-away torque is",
        "  gear x static friction (tested). The bristle damping sigma1 is critically damped, 2 sqrt(sigma0 J),",
        "  capped at 1.5 J / (dt (1 + max(r, 4))), r = max(coulomb, static) / min(coulomb, static), and 0 where either is 0",
        "  (`plir_twin.model.mjcf.bristle_damping`): MuJoCo applies -sigma1 dz/dt explicitly, and on a reversal",
        "  while sliding dz/dt = v (1 + r), a damper of sigma1 (1 + r) on the rotor, which an explicit step damps only",
        "  below 2 J / dt. Uncapped, the defaults sat exactly on that limit (2 sigma1 dt / J = 2): MuJoCo Menagerie's",
        "  control noise diverged after 3.5 s, and a friction level of 0 (r infinite) diverged on any manoeuvre.",
        "  The cap is taken at r = 4 for every ratio up to 4 (Table A.1's is 2.34), so sigma1 does not move with the",
        "  friction levels a fit varies; with the defaults it gives sigma1 = 0.3 J/dt on every joint.",
        "- ctrlrange: +-2 k_phi V_max / R on every dcmotor (twice the stall torque; ctrl is k_phi I_cmd). The driver",
        "  delivers at most (V_max + k_phi |omega|) / R, twice the stall current while braking from no-load speed;",
        "  beyond the range its voltage is clamped at V_max anyway while the motor is below no-load speed, so the",
        "  clip changes no rollout there. The PID path does reach it. Over the nine bundled scenarios `plir simulate` runs",
        "  (`experiments/scenarios/`; the six `*_instance*` files are planning instances without waypoints), its time-scaled",
        "  command played with ideal sensors and with the lab's sensors and 5% dropped packets",
        "  (`--sensors lab --faults 0.05 --seed 0`), the PID's current command peaks at 3.87 x the stall current V_max / R",
        "  (`clamp_auto`, joint `gripper`, lab sensors; 3.54 x there with ideal sensors), and the link speed at 0.97 x",
        "  no-load speed (k_phi gear |omega| / V_max; `clamp`, joint `front_arm`, lab sensors), below it everywhere.",
        "  Seeds 1-5 give 3.70-3.79 x on `clamp_auto`'s gripper joint. `tests/test_model_readme.py` reruns both named",
        "  cases against these numbers.",
        "- Integrator: Euler at 1 ms. With `implicitfast` MuJoCo 4.0.1 treats the LuGre bristle damping as",
        "  a permanent viscous term, which slowed steady sliding by about 9% in our tests; Euler reproduces",
        "  the analytic steady speed.",
        "- Contacts are disabled in the scene (the dissertation's models have none); collision geoms (group 3)",
        "  exist for geometric collision checking.",
        "- The detached gripper's own joint (the robot's fifth actuator) is held and not modelled: its axis",
        "  passes through the gripper centre, so it does not move the end effector.",
        "- Numbers taken from the parameters carry 10 significant digits (`plir_twin.model.mjcf.DIGITS`).",
        "  `to_xml` writes each dcmotor's inductance as its electrical time constant, `inductance=\"0 L/R\"`.",
        "  That time constant follows an overlay's `inductance` but not its `resistance`: with the default",
        "  inductance it stays the default L/R (as the model always had it; to be fixed on its own).",
        "",
    ]


def _backlash_notes() -> list[str]:
    """How the backlash gaps are modelled, and what each choice costs."""
    return [
        "- Backlash, core: the gap is lightly damped (`core.backlash_damping` 2.5 N m s/rad) and the output",
        "  bearing has Coulomb friction (`core.link_friction` 2.5 N m). Gravity does not load the core (its axis",
        "  is vertical), so every direction reversal opens its gap, and the bearing friction holds the link",
        "  while the motor crosses it at up to 2.5/2.5 = 1 rad/s: measured on a 0.1 rad core reversal, the",
        "  link moves 0.2% of the gap while the motor crosses it (a play operator, as the Simulink model's",
        "  Jukic-Peric backlash; tested), and the core's sine sweep follows the play operator's describing",
        "  function within 1.7 dB / 17 deg up to 22 rad/s. Until this round the values were 1.5 N m s/rad and 1 N m",
        "  (the link moved 0.1% of the gap; 1.2 dB / 12 deg); with them the Table A.4 loop limit-cycled in the gap on the",
        "  demo's rear manoeuvre (core current -8 to +13.6 A at about 5.5 Hz, the link at +0.5 / -1.3 rad/s against a",
        "  commanded -0.43 rad/s, the battery current 1.2-1.5 times I_peak at interval times of 0.6-3 s), which Sections",
        "  2.3.4.3 ('unlikely to be reached') and 2.6.2 ('usually under 5 A') rule out. Measured on that manoeuvre at",
        "  r = 0.6, 1, 2, 3 s per interval, the core's peak current: 10.9 / 15.7 / 13.6 / 11.4 A (1.5, 1 N m),",
        "  8.9 / 4.0 / 4.2 / 3.3 A (2.5, 2 N m, but the link is then dragged across 14% of the gap), 6.6 / 6.3 / 3.9 / 3.1 A",
        "  (2.5, 2.5 N m, the defaults). With the earlier values, holds hunted at up to 3.3 A peak to peak with the",
        "  robot's integrator on (Section 6.1.1's limit cycle) and within 0.01 A with `integrator_off_at_setpoint`.",
        "- Backlash, gripper and arms: the gap is damped (`backlash_damping`, 20 N m s/rad). Gravity keeps",
        "  these gaps closed except where a joint's gravity torque changes sign, and there a freer gap lets the",
        "  Table A.3 gains limit-cycle. Measured with an output-bearing friction `link_friction` of",
        "  0.75-2 N m: gap damping 1-2 N m s/rad keeps the link still on a reversal but limit-cycles at up to",
        "  15 A after a gripper-joint swing or with the front arm near vertical; 3-4 and 10 limit-cycle too;",
        "  5 does not, but drags the link a third of the gap or more. The price of the default: where the load",
        "  reverses, the link is dragged across the gap with the motor instead of standing still. The default is",
        "  not free of limit cycles either: after a -0.45 rad swing of the attached gripper (through the pose",
        "  where its gravity torque changes sign) the Table A.3 loop hunts at about 22 A / 17 mrad peak to peak",
        "  for about 5 s, and holds elsewhere hunt at 2-4 A against the 2.1 A break-away (stick-slip; an almost",
        "  rigid gear, gap 1e-4 rad, still shows 2.2 A). A free gap (damping 5, `link_friction` 3 N m) keeps",
        "  the link within 5% of the gap while the motor crosses it and holds within 0.1 A with the integrator",
        "  switched off at the set-point (Section 6.1.1), but hunts at 13-22 A with it on (the robot's",
        "  controller): a crossing with the link held is a stick-slip release that reaches the far flank at",
        "  about 0.3 rad/s, and the derivative gain answers the impact with a 10-20 A kick.",
        "",
    ]


def _calibrated_overlay() -> list[str]:
    """What ``calibrated_thesis.toml`` is and why it is not the default."""
    return [
        "## Calibrated overlay (not the defaults)",
        "",
        "`calibrated_thesis.toml` is the output of `experiments/calibrate_thesis.py` (`plir_twin.identify.calibrate`):",
        "geometry.arm_length, geometry.core_length, mass.gripper, mass.arm, mass.core and one supply_voltage",
        "shared by all four actuators fitted by bounded least squares so that the twin's ID model reproduces",
        "the dissertation's published ID-model numbers (Section 4.1.3: trajectory 1 2.52 C / 1.98 s with",
        "equal intervals and 2.08 C / 1.85 s at r'_0 = 0.065 s; Table 4.2: J^P = 2.10 C at r = [1.3, 0.6] s)",
        "and where its optima lie (J at r'_0 = 0.065 s and 0.035 s not above J 5 ms either side; J^P at",
        "[1.3, 0.6] s not above its eight 0.1 s grid neighbours). Trajectory 1's numbers come within 7%",
        "(J^P at [1.3, 0.6] s +6%), both TRO optimisers land within 3 ms of 0.065 s / 0.035 s and trajectory 1's",
        "optimum charge within 1% of 2.08 C, but the 0.1 s grid minimum is at [1.1, 0.7] s (2.17 C) and",
        "trajectory 2 (1.74 C / 1.42 s, 1.43 C / 1.07 s) is not fitted: the twin's two trajectories take the",
        "same time within 7% at their optima over the lengths and mass splits measured, the dissertation's 1.85 s",
        "and 1.07 s, so its optimum costs +50%. It takes a 1.13 kg robot on an 8.4 V bus: the dissertation's",
        "charges leave about 0.4 A for all actuators, which a robot carrying a battery and a fitPC-2i cannot",
        "hold against gravity. Those masses are effective values, not weighed ones, so the defaults below stay",
        "the chosen physical ones; use the overlay (`--params models/calibrated_thesis.toml`, or",
        "`experiments/chapter4.py --params`) to compare with Chapter 4's numbers. integrator_limit follows",
        "V_max / R in it; core_drop, gripper_com_drop and battery.peak_current are not determined by the targets.",
        "Its closed loop (Appendix A's friction, Table A.3/A.4 gains, never fitted) is not the Simulink model's:",
        "11.8 C at [1.2, 0.7] s against 6.71 C; experiments/calibrate_thesis.py's report has every check.",
        "",
    ]


def _parameter_sets() -> list[str]:
    """Which parameter set to use for what (issue 27, Decisions 1-2)."""
    return [
        "## Which parameter set for what",
        "",
        "- **The defaults** (no `--params`): the robot as Appendix A prints it (Table A.1/A.2 friction, Table A.3/A.4",
        "  gains) on chosen physical geometry and masses. Use them for anything about the robot itself: its limits,",
        "  currents, battery, obstacle passes, identification from logs.",
        "- **`calibrated_thesis.toml`**: effective geometry, masses and V_max fitted to the dissertation's ID-model",
        "  numbers (below). Use it to compare with Chapter 4's ID-model results.",
        "- **`simulink_effective.toml`**: the calibrated robot with every actuator's static, Coulomb and viscous",
        "  friction times 0.2606, one factor fitted to one number, Table 4.2's 6.71 C (the Simulink model's",
        "  closed-loop J of trajectory 1 at r = [1.2, 0.7] s). It contradicts Table A.1/A.2 as printed (their friction",
        "  alone, tracked perfectly, costs at least 10.3 C there: 5.63 C Coulomb, 3.10 C viscous and I_C's 1.42 C;",
        "  `experiments/perfect_tracking.py`). Use it to reproduce Chapters 4 and 6's closed-loop (Simulink) results:",
        "  with it the closed-loop ITO of trajectory 1 ends at [1.12, 0.83] s, 6.30 C, no limit broken (Table 4.2:",
        "  [1.2, 0.7] s, 6.71 C). The variant that keeps Appendix A's static friction (for Chapter 6's break-away) has",
        "  no scale that reaches 6.71 C (its J stays at 6.78 C or more: the joints stick and slip) and met fewer held-out",
        "  checks; both are reported by `experiments/perfect_tracking.py`.",
        "",
    ]


def _physical_obstacles() -> list[str]:
    """The physical clamp and pistol grip chosen from the seed (issue 27, Decision 4) and what the manoeuvres do on them."""
    return [
        "## The physical clamp and pistol grip (chosen)",
        "",
        "`experiments/scenarios/clamp_lab.toml`: a suspension clamp 9 cm high (x -0.07 .. 0.02 m), 6 cm wide and 18 cm",
        "long (z 0.30 .. 0.48 m), chosen so that it plus the gripper's half-size (3 / 5 cm, Chapter 3) and 2 cm of",
        "clearance (\"a few centimetres\") is Section 6.1's description exactly; the file says why for each number.",
        "`jumper_lab.toml`: a pistol grip 8 cm high, 6 cm wide and 14 cm long (Section 6.2 gives no dimensions).",
        "`clamp.toml` and `jumper.toml` keep their boxes (the description less 3 / 5 cm; a chosen grip), on which the",
        "tests and the README's examples are built; `plir reproduce` runs on the physical ones (issue 27 Decision 4). On the",
        "defaults `clamp_full` succeeds (r = [0.62, 0.61, 0.49] s against Section 6.1.1's [0.7, 0.6, 0.5] s, 16.8 / 18.0 mm",
        "commanded / simulated), `jumper` succeeds (29.7 / 30.7 mm from the grip, 20 mm required) and `clamp_id` clears",
        "(19.2 / 33.9 mm) but exits 3: its third interval ends on Section 4.2.3's 0.3 s lower bound with the ID model's",
        "cost still falling (no limit binds there on Appendix A's robot; Section 6.1.2 names the gripper torque as its",
        "binding limit). Measured on the new ones",
        "(closed loop with ideal sensors): the dissertation's clamp manoeuvre clears the physical clamp on the defaults",
        "(Section 6.1.1's r = [0.7, 0.6, 0.5] s: commanded 15.6 mm, simulated 16.7 mm; 6.1.2's [0.6, 0.7, 0.4] s: 19.9 /",
        "21.0 mm), and the guarded closed-loop ITO succeeds ([0.61, 0.65, 0.62] s, 12.44 C). On simulink_effective.toml",
        "at [0.7, 0.6, 0.5] s the simulated path strikes the clamp by 2.2 mm (the gripper housing at 2.28 s: the core",
        "finishes first and the gripper returns to the line early, Section 6.1.1's Figure 6.3), while the commanded path",
        "keeps 10.0 mm; its guarded ITOs succeed (closed loop [0.80, 0.91, 0.46] s, 6.85 C, 14.0 mm; ID model [0.59, 0.76,",
        "0.30] s, 2.02 C). The jumper's time-scaled command keeps 10.2 mm from the grip (20 mm required), and its",
        "guarded closed-loop ITO succeeds on both parameter sets (25.9-30.8 mm).",
        "",
    ]


def _battery_peak() -> list[str]:
    """How often the bundled manoeuvres reach ``battery.peak_current`` (issue 27, Decision 5)."""
    rows = [
        ["ito_trajectory_1 (r = [1.3, 0.6] s)", "16.0 A, 2 frames", "12.9 A, 0", "10.0 A, 0"],
        ["tro_trajectory_1 (time-scaled)", "16.5 A, 1 frame", "11.9 A, 0", "7.4 A, 0"],
        ["tro_trajectory_2 (time-scaled)", "16.4 A, 3 frames", "12.2 A, 0", "8.8 A, 0"],
        ["clamp (time-scaled)", "18.1 A, 3 frames", "12.9 A, 0", "8.6 A, 0"],
        ["clamp_avoid (time-scaled)", "9.5 A, 0", "6.8 A, 0", "3.4 A, 0"],
        ["jumper (time-scaled)", "16.6 A, 5 frames", "11.9 A, 0", "9.0 A, 0"],
    ]
    return [
        "## The battery's peak current",
        "",
        "`battery.peak_current` is 15 A, chosen (the seed gives no rating; Section 2.3.4.3 says the peak is 'unlikely",
        "to be reached under normal operation'). On Appendix A's friction the bundled manoeuvres reach it: the battery",
        "current's peak and the 15 ms frames at or above 15 A of each manoeuvre's trajectory (its command as",
        "`plir solve` scales it, on the closed loop with ideal sensors and the lab holds; `clamp_auto` plans its own",
        "waypoints and is not in the table):",
        "",
        markdown_table(["manoeuvre", "defaults", "calibrated_thesis", "simulink_effective"], rows),
        "",
        "So 15 A is a frame or a few of every default manoeuvre but clamp_avoid's, and never on the calibrated or the",
        "effective-friction robot. For your own battery set `battery.peak_current` to its rated continuous discharge",
        "current (for example 1C-2C of a pack's capacity in A h), not its momentary burst rating: J^P penalises every",
        "frame above it (eq. 4.3), and the guarded optimisers refuse a result that breaks it.",
        "",
    ]


def bounds_cell(s) -> str:
    """A parameter's physical bounds and why: ``0 .. 0.5: reason`` (``, whole`` for a count)."""
    return f"{s.minimum:g} .. {s.maximum:g}{', whole' if s.integer else ''}: {s.bounds}"


def _changelog() -> list[str]:
    """A pointer to ``models/CHANGELOG.md``: what changed in the closed loop, why, and what it moved (written by hand)."""
    return [
        "## Changelog",
        "",
        "What changed in the twin's physics and evaluation, why (seed, measurement) and what it moved, and what was",
        "measured and not changed (the sensor path, perfect tracking): [CHANGELOG.md](CHANGELOG.md).",
        "",
    ]


def _parameter_sections(p: Params) -> list[str]:
    """The "## Parameters" section: one table per schema section."""
    out = [
        "## Parameters",
        "",
        "`bounds`: the physically plausible range of each value (inclusive; `whole`: a count), and why. An overlay",
        "or a `Params` value outside it is refused with an error that names the key, the bound and the value",
        "(`plir_twin.params`); a few rules between parameters are checked too (the control period a whole number",
        "of timesteps, the gripper enclosing its rollers, the home pose reachable). `backlash = 0` is the rigid",
        "gear: that joint has its motor hinge alone, no `NAME_backlash`, and its link follows the motor exactly.",
        "",
    ]
    for section, keys in SCHEMA.items():
        title = f"actuator `{section}`" if section in ACTUATORS else f"`{section}`"
        rows = [[f"`{section}.{key}`", _fmt(p[f"{section}.{key}"]), s.unit, bounds_cell(s), s.source] for key, s in keys.items()]
        out += [f"### {title}", "", markdown_table(["name", "value", "unit", "bounds", "source"], rows), ""]
    return out


def parameter_table(params: Params | None = None) -> str:
    """``models/README.md``: every parameter with value, unit and source."""
    p = params if params is not None else Params()
    out = _intro() + _conventions() + _backlash_notes() + _parameter_sets() + _calibrated_overlay() + _battery_peak() + _physical_obstacles()
    out += _changelog() + _parameter_sections(p)
    return "\n".join(out)


def export_readme(p: Params, detached: str, robot: str, scene: str, picture: str | None, no_picture: str = "") -> str:
    """The ``README.md`` of a model export (``plir model export``): what the folder holds, how to open it, the home
    keyframe, and the exported parameter set's table. ``picture``: the file name of its rendered picture, or None,
    and then ``no_picture`` says why there is none. The text is ``models/export_template.md``."""
    import mujoco

    from plir_twin.resources import models_dir

    changed = p.changed()
    shown = (f"![The exported model at its home keyframe, side camera, rendered off-screen (simulated)]({picture})" if picture
             else f"No picture: {no_picture}.")
    return (models_dir() / "export_template.md").read_text().format(
        detached=detached, robot=robot, scene=scene, mujoco_version=mujoco.__version__,
        changed=f"{len(changed)} parameter(s) differ from plir-twin's defaults" if changed else "plir-twin's defaults",
        picture=shown, picture_row=f"| `{picture}` | the picture above: `{scene}` at `home`, side camera |\n" if picture else "",
        parameters="\n".join(_parameter_sections(p)),
    )
