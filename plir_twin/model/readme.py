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
        "  grippers on the line `geometry.home_spacing` apart.",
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
        "  capped at 1.5 J / (dt (1 + r)), r = max(coulomb, static) / min(coulomb, static), and 0 where either is 0",
        "  (`plir_twin.model.mjcf.bristle_damping`): MuJoCo applies -sigma1 dz/dt explicitly, and on a reversal",
        "  while sliding dz/dt = v (1 + r), a damper of sigma1 (1 + r) on the rotor, which an explicit step damps only",
        "  below 2 J / dt. Uncapped, the defaults sat exactly on that limit (2 sigma1 dt / J = 2): MuJoCo Menagerie's",
        "  control noise diverged after 3.5 s, and a friction level of 0 (r infinite) diverged on any manoeuvre.",
        "  With the defaults the cap gives sigma1 = 0.449 J/dt on the arm joints, 0.6 J/dt on the core.",
        "- ctrlrange: +-2 k_phi V_max / R on every dcmotor (twice the stall torque; ctrl is k_phi I_cmd). The driver",
        "  delivers at most (V_max + k_phi |omega|) / R, twice the stall current while braking from no-load speed;",
        "  beyond the range its voltage is clamped at V_max anyway while the motor is below no-load speed, so the",
        "  clip changes no rollout there. The PID path does reach it: over the bundled scenarios (ideal sensors, and",
        "  lab sensors with 5% dropped packets) its current command peaks at 3.6 x the stall current (clamp_avoid,",
        "  front arm), while the link speed stays below 0.97 x no-load speed (k_phi gear |omega| / V_max).",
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


def bounds_cell(s) -> str:
    """A parameter's physical bounds and why: ``0 .. 0.5: reason`` (``, whole`` for a count)."""
    return f"{s.minimum:g} .. {s.maximum:g}{', whole' if s.integer else ''}: {s.bounds}"


#: One row per physics or evaluation change of the closed loop (issue 15): what changed, why (the seed and a
#: measurement), and what it moved, measured on the default parameters before and after the change.
FIDELITY_CHANGES = (
    (
        "Closed-loop torque limit: the record's torque (the one checked against the 33 / 10.5 N m limits and"
        " penalised in J^P) is the torque transmitted at the gear mesh, the backlash hinge's flank force plus"
        " the gap damping (`signals[\"tau_mesh\"]`), no longer the motor's electromagnetic torque k_phi r i"
        " (kept as `signals[\"tau_motor\"]`; the lab stand-in's log has only currents, so its \"actual\""
        " torque stays k_phi r i). Speed and battery-current checks use the armature currents as before.",
        "Section 2.3.4.1: the limits are the actuator gearboxes' ratings (the old gearboxes failed under load);"
        " a gearbox carries what its gear train transmits, not what the motor's own friction and rotor inertia"
        " take before it (Table A.1: 0.04 N m static, 0.0171 N m Coulomb at the motor, about 19.5 and 8.3 N m"
        " through 488:1). Measured: the mesh torque equals the gravity torque in a hold (within 1e-4), the rigid-body"
        " inverse dynamics at the exact acceleration to 1e-14 N m (0.05 N m against 15 ms differences on a slow"
        " frictionless motion), and k_phi r i less r (tau_C + B r omega) at constant speed within 1%; the"
        " physics is bit for bit unchanged.",
        "ito_trajectory_1 at r = [1.3, 0.6] s: peak torque 35.0 / 31.6 / 25.8 / 44.0 -> 18.7 / 16.1 / 2.8 / 7.6 N m"
        " (rigid-body load 17.3 / 11.2 / 3.9 / 3.4), J^P 109.6 -> 13.2 C (J 13.06 C). ITO landscape (0.3-2.0 s,"
        " 0.1 s grid): penalised at 324 -> 191 of 324 points (torque 324 -> 80, speed 148, current 115), grid"
        " minimum 29.5 C at [1.0, 1.7] s (torque-penalised) -> 11.14 C at [0.9, 0.7] s (no limit); points where it"
        " and the ID model disagree on a violation 68% -> 27%; grid optima 1.2 s -> 0.2 s apart. Closed-loop"
        " ITO: [2.00, 0.40] s 147.4 C -> [0.30, 0.30] s 23.2 C (the lower bounds: there the motors saturate, so the"
        " speed penalty stays small, and the charge of the lagging motion falls after the trajectory window);"
        " clamp [1.26, 0.40, 0.53] s 102.3 C -> [0.32, 0.51, 0.30] s 28.9 C. ID-model results unchanged. Left:"
        " the core's flank impacts after each gap crossing (38-44 N m for about 5 ms between frames, a height set"
        " by the flank's 4 ms solref, not by the seed), which the 15 ms frames catch at random and which speckle"
        " the torque boundary (71 of the 80 torque-penalised points).",
    ),
    (
        "Closed-loop torque and speed checks: (1) the checked torque is the mesh torque averaged over the frames"
        " (the link side's rigid-body load along the simulated motion, mj_inverse with the accelerations over the"
        " two frames either side, plus the output bearing's friction), no longer the instantaneous flank force at"
        " the frame instants (still `signals[\"tau_mesh\"]`); (2) eq. 2.21 checks the commanded joint speed against"
        " the limit at the simulated armature current signed along the commanded motion (V = r k_phi omega + I R),"
        " no longer the simulated speed against the limit at |I|.",
        "(1) A flank impact lasts a few milliseconds; a 15 ms sample catches its peak or not at random, so interval"
        " times 0.2 s apart differed by torque ratios 0.55 against 4.26 (measured on trajectory 1), while the"
        " frame mean is its impulse over the frame, the torque the gearbox carries over a control step, and is the"
        " quantity the ID model checks on the commanded path (Section 2.2.1). (2) Section 2.3.4.2 checks the"
        " trajectory command's speed; with |I| a braking (regenerating) current lowered the limit it raises, and at"
        " saturation near stall the ratio reached 6e9 (trajectory 1, r = [1.2, 0.2] s). Neither moves the physics.",
        "ito_trajectory_1 (0.3-2.0 s, 0.1 s grid): penalised points 191 -> 151 of 324 (torque 80 -> 6, speed 148 -> 144,"
        " current 115 -> 115); points where it and the ID model disagree on a violation 27% -> 15%; neighbouring"
        " points whose J^P differ by more than 20% 310 -> 141; grid minimum unchanged, 11.14 C at [0.9, 0.7] s (ID:"
        " 3.77 C at [0.7, 0.5] s). At [1.3, 0.6] s peak torque 19.3 / 16.1 / 2.8 / 7.6 -> 18.3 / 11.0 / 4.1 / 3.2 N m."
        " Closed-loop ITO from [1.3, 0.6] s: [0.30, 0.30] s 23.2 C (J^P) -> [0.86, 0.61] s 10.85 C, no limit"
        " broken (ID model: [0.67, 0.43] s, 3.42 C; 0.19 s apart per interval: the motor friction's current, Table"
        " A.1, takes 2-3 A of IR drop from the speed limit, which the frictionless ID model does not see). Clamp:"
        " [0.32, 0.51, 0.30] s 28.9 C -> [0.66, 0.60, 0.81] s 13.93 C (dissertation, Section 6.1.1: [0.7, 0.6, 0.5] s)."
        " ID-model results unchanged.",
    ),
    (
        "The core's gap: `core.backlash_damping` 1.5 -> 2.5 N m s/rad and its output bearing's `core.link_friction`"
        " 1 -> 2.5 N m (both chosen; the ratio, the speed up to which the bearing holds the link while the motor"
        " crosses the gap, 0.67 -> 1 rad/s).",
        "Section 2.3.4.3: the battery's peak current is 'unlikely to be reached under normal operation'; Section 2.6.2:"
        " the total actuator current 'is usually under 5 A'. With the old values the Table A.4 loop limit-cycled in the"
        " gap on the demo's rear manoeuvre (core current -8 to +13.6 A at about 5.5 Hz, battery 1.2-1.5 times I_peak at"
        " every interval time tried), so no interval times could pass it. Measured core peaks on that manoeuvre at"
        " r = 0.6 / 1 / 2 / 3 s per interval: 10.9 / 15.7 / 13.6 / 11.4 A (old), 8.9 / 4.0 / 4.2 / 3.3 A at 2.5 N m s/rad"
        " with a 2 N m bearing (but then the link is dragged across 14% of the gap on a reversal), 6.6 / 6.3 / 3.9 / 3.1 A"
        " with 2.5 N m (the link still stands: 0.2% of the gap).",
        "Demo rear manoeuvre at 1 s / 2 s intervals: J^P 32.4 / 40.8 -> 18.8 / 33.3 C, battery-current ratio 1.50 / 1.22"
        " -> 0.71 / 0.66, torque ratio 1.09 / 1.02 -> 0.70 / 0.71; front 20.1 / 34.6 -> 21.4 / 36.8 C. ito_trajectory_1"
        " (0.3-2.0 s, 0.1 s grid): penalised points 151 -> 154 (torque 6 -> 12: the core's checked torque now carries"
        " 2.5 N m of bearing friction against its 10.5 N m limit; current 115 -> 126), grid minimum 11.14 C at [0.9, 0.7] s"
        " -> 11.05 C at [0.9, 0.6] s; its closed-loop ITO [0.86, 0.61] s 10.85 C -> [0.86, 0.65] s 10.92 C (with the"
        " guarded optimiser's new start). The core sweep's fit to the play operator's describing function 1.2 dB / 12 deg"
        " -> 1.7 dB / 17 deg.",
    ),
    (
        "Which limit check gives the closed loop's J^P penalties is selectable: `Options(limits=...)`, `--limits` on"
        " `plir simulate`, `optimise` and `landscape`. `simulated` (the default, unchanged): the rollout's own torque, speed"
        " and currents. `command`: the ID model's check of the command, the charge still the closed loop's, the rollout's"
        " own ratios kept as `simulated_limit_ratio`. No physics changes.",
        "Sections 5.1.2.3-5.1.2.5: the dissertation's application checked the ID solution of every command against the"
        " limits (JointDynamics, CheckLimits) and with ITO turned its scaling factors into the penalties; the Simulink model"
        " was run after it (5.1.2.4) for the currents, and 'does not require speed limiting since it is inherent in the"
        " actuator model' (2.3.4.2). Measured (experiments/chapter4.py's attribution): the congruity gap of Section 4.4 comes"
        " from the motors' friction current in the simulated speed check (with Table A.1/A.2's friction removed the"
        " closed-loop optimum is 0.08 / 0.13 s from the ID model's and the boundaries coincide).",
        "Default: nothing. With `command`, trajectory 1's closed-loop ITO: [0.83, 0.65] s 10.85 C -> [0.76, 0.54] s 10.50 C,"
        " 0.09 / 0.11 s from the ID optimum [0.67, 0.43] s (was 0.16 / 0.23), boundaries identical, strict minima 2 (the"
        " other one a 0.02 C ripple); the rollout at that optimum saturates (simulated speed ratio 1.07, current 1.15), as the"
        " dissertation's lab run did at its Simulink optimum (Section 6.1.1: the rear arm 'reaching its velocity limit')."
        " Clamp (no clearance constraint): [0.55, 0.72, 0.42] s -> [0.58, 0.51, 0.52] s (Simulink, Section 6.1.1:"
        " [0.7, 0.6, 0.5] s). Decided: the default stays `simulated`. A result that says it succeeded must not break a"
        " limit on the rollout it reports (the guardrails, plir_twin.optimise.guard), and at `command`'s trajectory-1"
        " optimum the rollout takes 1.15 times the battery's peak current; `command` is the mode that reproduces the"
        " dissertation's flow and its Section 4.4 congruity.",
    ),
)


def _fidelity_changes() -> list[str]:
    """The table of what changed in the closed loop, why, and what it moved."""
    return [
        "## Closed-loop changes: what, why, what it moved",
        "",
        markdown_table(["what changed", "why (seed, measurement)", "what it moved (default parameters, before -> after)"],
                       FIDELITY_CHANGES),
        "",
        "Measured, not changed: the sensor path (`sensors.*`, `experiments/sensor_path.py`). The closed loop runs with",
        "ideal sensors by default; the lab's sensor model (`--sensors lab`) adds the potentiometer's 12-bit steps and",
        "0.3 mrad of noise, which the Table A.3/A.4 lead turns into current: on the clamp at [0.7, 0.6, 0.5] s it raises",
        "J from 12.54 to 17.05 C and the median total current from 6.6 to 8.7 A (the raw 10-bit converter without the",
        "averaging: 25.8 C, 13.5 A); the current sensor alone changes nothing. The Simulink model that predicted the",
        "lab currents had sensor noise and quantisation (Section 5.3.2): the lab stand-in's charge is within 1% of the",
        "prediction with the sensor model there (35% above the ideal-sensor one; 6% and 35% at the closed-loop ITO",
        "optimum, `plir reproduce clamp_full`), and trajectory 1's closed loop /",
        "ID ratio at [1.2, 0.7] s is 3.09 against Table 4.2's 3.14 (ideal sensors: 2.28). `plir reproduce` reports both",
        "predictions beside the actual run.",
        "",
        "Measured, not changed: what Appendix A's actuators cost when the command is tracked perfectly",
        "(`plir_twin.sim.dynamics.tracking_currents`, `experiments/perfect_tracking.py`: the ID model's load plus each motor's",
        "Coulomb and viscous friction and rotor inertia, Table A.1/A.2, motor side; no controller). Trajectory 1 at",
        "[1.2, 0.7] s on the calibrated overlay: ID model 2.27 C, with the Coulomb friction 7.21 C, with every term 10.82 C,",
        "the closed loop 12.06 C. The Coulomb friction alone is 0.90 A per turning arm motor (0.29 A for the core), 2.99 A",
        "for the four whatever the path, so Table 4.2's Simulink 6.71 C is below what Table A.1/A.2 cost on that",
        "trajectory: the closed-loop target of 6.71 C (issue 15 item 2) cannot be met with Appendix A's friction, and",
        "perfect tracking's median total current on trajectory 1 and the clamp (5.2-5.6 A, either parameter set) is above",
        "Section 2.6.2's 'usually under 5 A'. The closed loop costs 1.07-1.19 times perfect tracking (its controller, lag",
        "and backlash). Appendix A's values stay: the dissertation does not say how its Simulink model came to less.",
        "A diagnostic in the same experiment scales every actuator's friction by one number fitted to the 6.71 C alone",
        "(0.254): the held-out checks then fall into line (the calibrated closed-loop ITO of trajectory 1 at [1.12, 0.79] s,",
        "6.28 C, against [1.2, 0.7] s; the defaults' closed-loop optimum 0.06 / 0.12 s from the ID model's; the clamp's median",
        "current 3.4-4.3 A) except the clamp's closed-loop ITO (one interval 0.17-0.25 s off). The dissertation's closed-loop",
        "numbers are consistent with about a quarter of Table A.1/A.2's friction; which is the robot's would take its logs.",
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
    out = _intro() + _conventions() + _backlash_notes() + _calibrated_overlay() + _fidelity_changes() + _parameter_sections(p)
    return "\n".join(out)
