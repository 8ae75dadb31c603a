"""A peer, side by side (issue 16 item 5): Drake's KinematicTrajectoryOptimization against planner + ITO and spacetime.

The same robot and the same manoeuvre: clamp.toml (Section 6.1's suspension clamp, 1 cm clearance) and, with
``--case demo_front``/``demo_rear``, the demo's automatic clamp pass (the planner's manoeuvres, 2 cm). Drake gets the
rigid MJCF the package builds (:func:`peer_mjcf`; Drake's MJCF parser reads it as it is), plans a kinematic trajectory,
and the twin evaluates it as it evaluates its own: the ID model (J, J^P, limit ratios, the commanded path's clearance)
and the closed-loop twin with the lab holds (J, J^P, limits, the simulated path's clearance). Beside it: guarded ITO on
the closed loop and spacetime from ITO's result (``plir optimise --method spacetime --model full`` with its default
settings, seed 0). There is no robot here: every number is the simulated twin's.

Drake's problem, as its tutorials set one up (``KinematicTrajectoryOptimization``, Drake >= 1.58, SNOPT from the
wheel): a B-spline of order 4 with :data:`CONTROL_POINTS` control points over the robot's positions; costs: duration
and path length (weight 1 each); duration in :data:`DURATION_BOUNDS`; position bounds (the MJCF's joint ranges),
velocity bounds (each joint's no-load speed, V_max / (r k_phi), eq. 2.21 at zero current); zero velocity at both
ends; start and end poses from the scenario's IK (the solver's waypoint angles); ``MinimumDistanceLowerBoundConstraint``
at the scenario's ``[avoidance] clearance`` at :data:`SAMPLES` evenly spaced path samples. The robot is the twin's,
so two of its facts are constraints at the same samples rather than welds: the passive line rotation theta0 stays at
its static equilibrium (eq. 2.1: the centre of mass below the line, world y = 0), and the detached gripper is kept
upright by its own joint (``upright`` in :func:`peer_mjcf`: the gripper's z axis horizontal), as the twin's collision
geometry is (:func:`plir_twin.model.mjcf.upright_detached_gripper`). Welding the line rotation at 0, as a first try
would, plans in the wrong geometry: theta0 reaches about 10 degrees on the clamp (the robot's arms swing 8 cm aside).
Collision pairs: robot against the clamp and the line; the robot's own pairs and the grippers against the line are
filtered out (the twin checks neither; the grippers hold the line at both ends). The initial guess is the twin's
time-scaled baseline through the scenario's waypoints (the start ITO and spacetime get), fitted to Drake's basis.

Drake's trajectory is handed to the twin exactly: its B-spline (knots, control points, order) becomes the command's
spline (:func:`command_from_bspline`); :func:`command_from_samples` fits a quintic through dense samples of any joint
trajectory instead. Both are drake-free and tested in the main suite (tests/test_drake_compare.py).

Install and run (drake 1.58's wheels need Python >= 3.12; the machine's python3 is 3.11, where pip would pick 1.51)::

    make compare                      # builds .venv-compare with python3.12 (or pyenv's), installs '.[compare]', runs this
    python3.12 -m venv .venv-compare && .venv-compare/bin/pip install -e '.[compare]'
    .venv-compare/bin/python benchmarks/drake_compare.py [--case clamp|demo_front|demo_rear|all] [--out renders/compare]

Writes ``compare.md`` (the table) and ``compare.json`` into ``--out`` (default renders/compare/), atomically. Without
drake it exits 2 with one line saying to install the extra.

Measured once (``benchmarks/drake_compare.md``, ``--case all``): on clamp.toml SNOPT stops at info 31 (iteration limit)
after 1.4 s with a 0.78 s trajectory, the commanded path 9.2 mm from the clamp between its samples; the closed loop cannot
follow it (speed and current limits broken, J 12.07 C, J^P 88.4 C, 16 mm into the clamp and into the line). With the
iteration limits raised SNOPT reports info 3 (Drake's success) and the same picture. Spacetime from ITO: J = J^P = 11.31 C,
clearance 14.2/17.1 mm, no limit broken; ITO from the same start found no feasible point. Drake's speed bounds are the
no-load speeds, which a loaded motor cannot reach: a kinematic plan that ignores the motors.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:  # run as a script from a checkout
    sys.path.insert(0, str(ROOT))

from plir_twin.exceptions import PlirError, UsageError  # noqa: E402
from plir_twin.io import write_json_atomic, write_text_atomic  # noqa: E402
from plir_twin.params import Params  # noqa: E402
from plir_twin.tables import markdown_table  # noqa: E402

NOTE = "simulated: the twin (MuJoCo), not hardware; Drake plans on the same rigid MJCF"
CONTROL_POINTS = 14
SAMPLES = 60
ORDER = 4  # KinematicTrajectoryOptimization's default spline order (cubic)
DURATION_BOUNDS = (0.5, 5.0)  # s, as Drake's tutorials bound it
INFLUENCE_M = 0.01  # MinimumDistanceLowerBoundConstraint's influence distance offset (its default)
# theta0's equilibrium and the upright gripper, at the 60 samples: within a tolerance, since a spline of 14 control
# points cannot meet 2 x 60 equalities (0.5 mm of the centre of mass's offset is about 0.1 degrees of theta0)
COM_TOL_M = 5e-4
UPRIGHT_TOL_RAD = math.radians(0.5)
LINE_BOUND_M = 0.001  # the detached gripper from the line: the twin asks it not to strike it (its rollers hold it 2 mm clear)
UPRIGHT = "upright"  # the detached gripper's own joint in the peer model
CASES = ("clamp", "demo_front", "demo_rear")
#: Drake's runs: SNOPT as Drake sets it up, and with its iteration limits raised (the defaults stop it at info 31,
#: "iteration limit reached", on the clamp)
SNOPT_RUNS = (("Drake KTO, SNOPT defaults", {}), ("Drake KTO, SNOPT limits raised", {"Iterations limit": 1_000_000, "Major iterations limit": 10_000}))
INSTALL = "drake is not installed: install the extra with pip install -e '.[compare]' on Python >= 3.12 (make compare)"


# --------------------------------------------------------------------------- drake-free: the model Drake reads
def peer_mjcf(scenario, params: Params | None = None) -> str:
    """The rigid MJCF of the scenario's configuration for Drake: the package's rigid model (single hinges, the line
    rotation free) with only its collision geoms, the detached gripper's geoms on a massless child body turned by a
    hinge ``upright`` about the gripper's y axis (the twin's upright gripper), the scenario's boxes and the line."""
    import mujoco

    from plir_twin.model.mjcf import configuration, robot_spec

    p = params if params is not None else Params()
    cfg = configuration(scenario.gripper)
    spec = robot_spec(p, scenario.gripper, rigid=True)
    compiled = spec.compile()
    for g in list(spec.geoms):
        if g.group != 3:
            spec.delete(g)
    det = spec.body(f"{cfg.detached}_gripper")
    moved = []
    for g in list(det.geoms):
        gm = compiled.geom(g.name)
        moved.append((g.name, g.type, gm.size.tolist(), gm.pos.tolist(), gm.quat.tolist()))
        spec.delete(g)
    up = det.add_body(name=f"{cfg.detached}_gripper_upright")
    # carries geometry only (theta0's equilibrium and the ID model ignore it); its inertial's pos 1 nm off the hinge, since
    # MjSpec.to_xml leaves a zero pos out and the MJCF parser then refuses the element
    up.mass, up.inertia, up.ipos, up.explicitinertial = 1e-9, [1e-12] * 3, [0.0, 0.0, 1e-9], True
    up.add_joint(name=UPRIGHT, type=mujoco.mjtJoint.mjJNT_HINGE, axis=[0, 1, 0])
    for name, kind, size, pos, quat in moved:
        up.add_geom(name=name, type=kind, size=size, pos=pos, quat=quat, group=3, density=0.0)
    for k, box in enumerate(scenario.obstacles):
        lo, hi = np.asarray(box.lo, float), np.asarray(box.hi, float)
        spec.worldbody.add_geom(name=f"obstacle_{k}", type=mujoco.mjtGeom.mjGEOM_BOX, pos=((lo + hi) / 2).tolist(),
                                size=((hi - lo) / 2).tolist(), group=3)
    from plir_twin.plan.clearance import LINE_CENTRE_Z_M, LINE_HALF_LENGTH_M

    spec.worldbody.add_geom(name="line", type=mujoco.mjtGeom.mjGEOM_CYLINDER, size=[p["geometry.line_radius"], LINE_HALF_LENGTH_M, 0],
                            pos=[0, 0, LINE_CENTRE_Z_M], group=3)
    return spec.to_xml()


def upright_angle(R) -> np.ndarray:
    """The detached gripper's own joint angle that turns it upright (:func:`plir_twin.model.mjcf.upright_detached_gripper`),
    from its body's rotation matrices ``R`` (..., 3, 3)."""
    R = np.asarray(R, float)
    return np.arctan2(-R[..., 0, 2], R[..., 0, 0])


def peer_positions(record, params: Params | None = None) -> np.ndarray:
    """(N, 6) peer-model positions of a twin record's frames: theta0, theta1..theta4, the upright angle."""
    import mujoco

    from plir_twin.model.mjcf import build_model, configuration

    m = build_model(params if params is not None else Params(), record.gripper, rigid=True, scene=False)
    d = mujoco.MjData(m)
    b = m.body(f"{configuration(record.gripper).detached}_gripper").id
    out = np.zeros((len(record.time_s), 6))
    for k in range(len(record.time_s)):
        d.qpos[0] = record.theta0[k]
        d.qpos[1:5] = record.theta[k]
        mujoco.mj_kinematics(m, d)
        out[k, :5] = d.qpos[:5]
        out[k, 5] = upright_angle(d.xmat[b].reshape(3, 3))
    return out


def no_load_speeds(params: Params, joints) -> np.ndarray:
    """Each joint's speed limit at zero current, V_max / (r k_phi) (eq. 2.21), rad/s."""
    return np.array([params[f"{j}.supply_voltage"] / (params[f"{j}.gear"] * params[f"{j}.motor_constant"]) for j in joints])


# --------------------------------------------------------------------------- drake-free: trajectories -> commands
def _command(scenario, spline, q_end, params: Params, name: str, degree: int, fit: str):
    from plir_twin.model.kinematics import Kinematics
    from plir_twin.trajectory.command import from_waypoints

    q_end = np.asarray(q_end, float)
    kin = Kinematics(params, scenario.gripper)
    wp = np.asarray(scenario.waypoints, float)[[0, -1]]
    duration = float(spline.t[-1] - spline.t[0])
    from plir_twin.model.mjcf import configuration

    return from_waypoints(scenario.gripper, configuration(scenario.gripper).joints, wp, q_end, [kin.line_rotation(q) for q in q_end],
                          [0.0, duration], degree=degree, fit=fit, name=name, spline=spline)


def command_from_bspline(knots, control_points, order: int, scenario, params: Params | None = None, name: str = "Drake KTO"):
    """The twin's command playing a B-spline exactly: ``knots`` (m + order,) in seconds from 0, ``control_points``
    (m, 4) theta1..theta4 in the scenario configuration's chain order, ``order`` = degree + 1 (Drake's convention).
    The command's waypoints are the scenario's first and last, at the spline's ends."""
    from scipy.interpolate import BSpline

    t = np.asarray(knots, float)
    c = np.asarray(control_points, float)
    k = int(order) - 1
    if c.ndim != 2 or c.shape[1] != 4 or len(t) != len(c) + k + 1 or t[0] != 0.0:
        raise ValueError(f"need knots (m + order,) from 0 and control points (m, 4), got {t.shape}, {c.shape}, order {order}")
    spline = BSpline(t, c, k, extrapolate=False)
    return _command(scenario, spline, spline(t[[0, -1]]), params or Params(), name, k, "drake")


def command_from_samples(times_s, theta, scenario, params: Params | None = None, name: str = "sampled", degree: int = 5,
                         knots_per_s: float = 20.0):
    """A quintic least-squares B-spline through dense samples ``theta`` (N, 4) at ``times_s`` (N,) from 0: the command of
    any sampled joint trajectory (clamped ends, ``knots_per_s`` interior knots per second)."""
    from scipy.interpolate import BSpline, make_lsq_spline

    t = np.asarray(times_s, float)
    y = np.asarray(theta, float)
    if t.ndim != 1 or y.shape != (len(t), 4) or t[0] != 0.0 or np.any(np.diff(t) <= 0):
        raise ValueError(f"need increasing times (N,) from 0 and angles (N, 4), got {t.shape}, {y.shape}")
    n_inner = max(0, min(int(round(t[-1] * knots_per_s)), len(t) - degree - 2))
    inner = np.linspace(t[0], t[-1], n_inner + 2)[1:-1]
    knots = np.concatenate((np.full(degree + 1, t[0]), inner, np.full(degree + 1, t[-1])))
    s = make_lsq_spline(t, y, knots, k=degree)
    spline = BSpline(s.t, s.c, s.k, extrapolate=False)
    return _command(scenario, spline, spline(t[[0, -1]]), params or Params(), name, degree, "approximate")


# --------------------------------------------------------------------------- drake: the peer's problem
def _pydrake():
    """pydrake.all, or :class:`UsageError` saying how to install it."""
    try:
        import pydrake.all as dk
    except ImportError:
        raise UsageError(INSTALL) from None
    import logging

    # the parser's warnings name what Drake leaves out of the MJCF: option timestep and flag, sites, the keyframe (none
    # of which its kinematic problem uses); one line each per parse, three parses per run
    logging.getLogger("drake").setLevel(logging.ERROR)
    return dk


def _plants(dk, xml: str, detached: str, pairs: str):
    """(diagram, plant) of the peer model with the collision pairs ``pairs`` measures: "obstacles" (the robot against
    the boxes and the line, its own pairs and its grippers against the line filtered out) or "line" (the detached
    gripper against the line only)."""
    builder = dk.DiagramBuilder()
    plant, sg = dk.AddMultibodyPlantSceneGraph(builder, 0.0)
    robot = dk.Parser(plant).AddModelsFromString(xml, "xml")[0]
    plant.Finalize()
    diagram = builder.Build()
    insp = sg.model_inspector()
    robot_ids = [g for b in plant.GetBodyIndices(robot) for g in plant.GetCollisionGeometriesForBody(plant.get_body(b))]
    line = [g for g in insp.GetAllGeometryIds() if insp.GetName(g).endswith("line")]
    world = [g for g in insp.GetAllGeometryIds() if g not in robot_ids]
    name = lambda g: insp.GetName(g).split("::")[-1]  # noqa: E731
    grippers = [g for g in robot_ids if "gripper" in name(g)]
    manager = sg.collision_filter_manager()
    exclude = [(robot_ids, robot_ids)]
    if pairs == "obstacles":
        exclude.append((grippers, line))
    else:
        exclude += [([g for g in robot_ids if not name(g).startswith(f"{detached}_gripper")], line), (robot_ids, [g for g in world if g not in line])]
    for a, b in exclude:
        manager.Apply(dk.CollisionFilterDeclaration().ExcludeBetween(dk.GeometrySet(a), dk.GeometrySet(b)))
    return diagram, plant


def _com_plant(dk, xml: str):
    com = dk.MultibodyPlant(0.0)
    dk.Parser(com).AddModelsFromString(xml, "xml")
    com.Finalize()
    return com


def _equilibrium_constraint(dk, com_plant):
    """theta0 at its static equilibrium (eq. 2.1): the centre of mass's world y is 0 (a constraint on the positions)."""
    ad = com_plant.ToAutoDiffXd()
    ctx_f, ctx_ad = com_plant.CreateDefaultContext(), ad.CreateDefaultContext()

    def com_y(q):
        if q.dtype == float:
            com_plant.SetPositions(ctx_f, q)
            return [com_plant.CalcCenterOfMassPositionInWorld(ctx_f)[1]]
        ad.SetPositions(ctx_ad, q)
        return [ad.CalcCenterOfMassPositionInWorld(ctx_ad)[1]]

    prog = dk.MathematicalProgram()
    q = prog.NewContinuousVariables(com_plant.num_positions())
    return prog.AddConstraint(com_y, [-COM_TOL_M], [COM_TOL_M], q).evaluator()


def drake_solve(scenario, baseline, params: Params | None = None, clearance_m: float | None = None, snopt: dict | None = None) -> dict:
    """Drake's KinematicTrajectoryOptimization of the scenario (module docstring): the trajectory's knots (s), control
    points (m, 4, chain order) and order, its duration, ``success`` and SNOPT's info as Drake reports them, the
    solve's wall time. ``baseline``: the twin's time-scaled record through the scenario's waypoints (the initial guess
    and the IK of the end poses); ``snopt``: SNOPT options (none: Drake's defaults)."""
    from scipy.interpolate import make_lsq_spline

    from plir_twin.model.mjcf import configuration

    dk = _pydrake()
    p = params if params is not None else Params()
    cfg = configuration(scenario.gripper)
    bound = float(scenario.avoidance.clearance if clearance_m is None else clearance_m)
    xml = peer_mjcf(scenario, p)
    diagram, plant = _plants(dk, xml, cfg.detached, "obstacles")
    pctx = plant.GetMyContextFromRoot(diagram.CreateDefaultContext())
    line_diagram, line_plant = _plants(dk, xml, cfg.detached, "line")
    line_ctx = line_plant.GetMyContextFromRoot(line_diagram.CreateDefaultContext())
    idx = [plant.GetJointByName(j).position_start() for j in ("line_rotation", *cfg.joints, UPRIGHT)]
    n = plant.num_positions()
    trajopt = dk.KinematicTrajectoryOptimization(n, CONTROL_POINTS, ORDER)
    prog = trajopt.get_mutable_prog()
    trajopt.AddDurationCost(1.0)
    trajopt.AddPathLengthCost(1.0)
    lo, hi = plant.GetPositionLowerLimits(), plant.GetPositionUpperLimits()
    lo[idx[0]], hi[idx[0]], lo[idx[5]], hi[idx[5]] = -math.pi / 2, math.pi / 2, -math.pi / 2, math.pi / 2
    trajopt.AddPositionBounds(lo, hi)
    vmax = np.full(n, 100.0)  # theta0 and the upright joint follow the others: no speed of their own
    vmax[idx[1:5]] = no_load_speeds(p, cfg.joints)
    trajopt.AddVelocityBounds(-vmax, vmax)
    trajopt.AddDurationConstraint(*DURATION_BOUNDS)
    q_wp = baseline.command.waypoint_q
    for s, q in ((0.0, q_wp[0]), (1.0, q_wp[-1])):
        qlo, qhi = np.full(n, -np.inf), np.full(n, np.inf)
        qlo[idx[1:5]] = qhi[idx[1:5]] = q
        trajopt.AddPathPositionConstraint(qlo, qhi, s)
        trajopt.AddPathVelocityConstraint(np.zeros(n), np.zeros(n), s)
    distance = dk.MinimumDistanceLowerBoundConstraint(plant, bound, pctx, None, INFLUENCE_M)
    line = dk.MinimumDistanceLowerBoundConstraint(line_plant, LINE_BOUND_M, line_ctx, None, INFLUENCE_M)
    equilibrium = _equilibrium_constraint(dk, _com_plant(dk, xml))
    gripper = plant.GetBodyByName(f"{cfg.detached}_gripper_upright").body_frame()
    upright = dk.AngleBetweenVectorsConstraint(plant, plant.world_frame(), [1.0, 0.0, 0.0], gripper, [0.0, 0.0, 1.0],
                                               math.pi / 2 - UPRIGHT_TOL_RAD, math.pi / 2 + UPRIGHT_TOL_RAD, pctx)
    for s in np.linspace(0.0, 1.0, SAMPLES):
        for c in (distance, line, equilibrium, upright):
            trajopt.AddPathPositionConstraint(c, float(s))
    # initial guess: the baseline fitted to Drake's basis (normalised time)
    guess = np.zeros((len(baseline.time_s), n))
    guess[:, idx] = peer_positions(baseline, p)
    knots = np.asarray(trajopt.basis().knots())
    sn = np.asarray(baseline.time_s) / baseline.duration_s
    cp = make_lsq_spline(sn, guess, knots, k=ORDER - 1).c
    trajopt.SetInitialGuess(dk.BsplineTrajectory(dk.BsplineBasis(ORDER, knots.tolist()), [c.reshape(-1, 1) for c in cp * 1.0]))
    prog.SetInitialGuess(trajopt.duration(), baseline.duration_s)
    t0 = time.perf_counter()
    options = dk.SolverOptions()
    for key, value in (snopt or {}).items():
        options.SetOption(dk.SnoptSolver.id(), key, value)
    result = dk.SnoptSolver().Solve(prog, None, options)
    solve_s = time.perf_counter() - t0
    traj = trajopt.ReconstructTrajectory(result)
    cps = np.array([np.asarray(c).ravel() for c in traj.control_points()])
    return {"knots_s": np.asarray(traj.basis().knots(), float).tolist(), "control_points": cps[:, idx[1:5]].tolist(),
            "theta0_control_points": cps[:, idx[0]].tolist(), "order": ORDER, "duration_s": float(traj.end_time() - traj.start_time()),
            "success": bool(result.is_success()), "solver": result.get_solver_id().name(),
            "snopt_info": int(result.get_solver_details().info), "solve_s": solve_s, "cost": float(result.get_optimal_cost()),
            "clearance_bound_m": bound, "control_points_n": CONTROL_POINTS, "samples": SAMPLES, "snopt_options": dict(snopt or {})}


# --------------------------------------------------------------------------- drake-free: the twin's verdict and the table
def _path(record, clearance) -> dict:
    return {"J_C": float(record.charge_C), "JP_C": float(record.charge_penalised_C),
            "limit_ratio": {k: float(v) for k, v in record.limit_ratio.items()}, "clearance": clearance.as_dict()}


def twin_verdict(command, scenario, params: Params | None = None) -> dict:
    """What the twin makes of a command: the ID model's record (J, J^P, limit ratios, the commanded path's clearance),
    the closed loop's with the lab holds (the same, on the simulated path) and every problem in words
    (:class:`plir_twin.optimise.guard.Constraint`, the optimisers' own test)."""
    from plir_twin.optimise.guard import Constraint
    from plir_twin.sim.evaluator import ClosedLoopEvaluator, IDModelEvaluator

    p = params if params is not None else Params()
    cl = ClosedLoopEvaluator(p)
    sim = cl.evaluate(command)
    constraint = Constraint(scenario, cl)
    measured = constraint.measure(sim)
    cmd = constraint.commanded(sim)
    problems = constraint.problems(sim, measured) + [f"commanded: {k} limit broken (ratio {v:.3f})" for k, v in cmd.limit_ratio.items() if v > 1.0 + 1e-9]
    return {"duration_s": float(command.duration_s), "id": _path(IDModelEvaluator(p).evaluate(command), measured["commanded"]),
            "full": _path(sim, measured["simulated"]), "problems": problems, "feasible": not problems,
            "clearance_required_m": constraint.required_m}


def point_verdict(point, duration_s: float) -> dict:
    """The same keys for an optimiser's best point (its closed-loop record and its measured clearances)."""
    rec, cmd = point.record, point.record.command
    from plir_twin.sim.evaluator import IDModelEvaluator

    idr = IDModelEvaluator().evaluate(cmd) if rec.model != "id" else rec
    return {"duration_s": float(duration_s), "id": _path(idr, point.clearance["commanded"]), "full": _path(rec, point.clearance["simulated"]),
            "problems": list(point.problems), "feasible": point.feasible}


def _mm(c: dict) -> str:
    v = c["clearance"]["distance_m"]
    line = c["clearance"]["line"]["distance_m"]
    box = "n/a" if v is None else f"{v * 1000:.1f}"
    return box + ("" if line is None else f" (line {line * 1000:.1f})")


def _ratios(c: dict) -> str:
    r = c["limit_ratio"]
    return "/".join(_ratio(r.get(k, 0.0)) for k in ("torque", "speed", "current"))


def _ratio(x: float) -> str:
    return f"{x:.2f}" if x < 1000 else f"{x:.1e}"  # the closed loop's speed ratio where its limit, (V - I R) / (r k_phi), nears 0


def comparison_table(rows: list[dict]) -> str:
    """The Markdown table of a case: one row per method (``method``, ``verdict`` as :func:`twin_verdict` gives it,
    ``solve_s``, ``success``, ``reason``)."""
    head = ["method", "success", "solve [s]", "duration [s]", "J closed loop [C]", "J^P closed loop [C]", "J ID [C]", "J^P ID [C]",
            "limits cmd (torque/speed/current)", "limits sim", "clearance cmd [mm]", "clearance sim [mm]", "twin's verdict"]
    body = []
    for r in rows:
        v = r["verdict"]
        ok = "-" if r["success"] is None else ("yes" if r["success"] else "no") + (f" ({r['reason']})" if r.get("drake") else "")
        body.append([r["method"], ok, f"{r['solve_s']:.2f}", f"{v['duration_s']:.3f}", f"{v['full']['J_C']:.2f}",
                     f"{v['full']['JP_C']:.2f}", f"{v['id']['J_C']:.2f}", f"{v['id']['JP_C']:.2f}", _ratios(v["id"]), _ratios(v["full"]),
                     _mm(v["id"]), _mm(v["full"]), "feasible" if v["feasible"] else "; ".join(v["problems"])])
    return markdown_table(head, body)


def report(doc: dict) -> str:
    """compare.md: one table per case, the setup and what the columns mean."""
    parts = [f"# Drake's KinematicTrajectoryOptimization beside planner + ITO and spacetime (issue 16 item 5)\n\n{NOTE}.\n"]
    for case in doc["cases"]:
        d = case["drake"]
        parts.append(f"## {case['case']}: {case['name']} (clearance {case['clearance_m'] * 100:.0f} cm)\n\n{comparison_table(case['rows'])}\n\n"
                     f"Drake: {d['control_points_n']} control points, order {d['order']}, {d['samples']} distance samples, bound "
                     f"{d['clearance_bound_m'] * 100:.0f} cm, duration and path-length costs; spacetime's waypoints "
                     f"{np.round(case['spacetime_waypoints'], 3).tolist()}.\n")
    parts.append("""Columns: success as each method reports it (Drake: `is_success()` with SNOPT's info: 1 optimal, 3 "requested accuracy could
not be achieved", which Drake counts as solved, 31 "iteration limit reached"; ITO and spacetime: their guardrails; "-": not an optimiser);
solve: Drake's SNOPT call, ITO's and spacetime's whole runs on the closed loop (rollouts included, on this shared 2-core machine);
J and J^P (eq. 4.3) of the command on the closed-loop twin (lab holds, the charge over the trajectory's window) and on the ID model;
limits: the largest ratio to the torque, speed and current limits on the commanded path (ID model) and the simulated one;
clearance: the smallest distance of the robot's collision geometry from the clamp (and, in brackets, from the line outside the
grip zone), negative for penetration, on the commanded and the simulated path (`plir_twin.plan.clearance`).
""")
    return "\n".join(parts)


def write_outputs(out: Path, doc: dict) -> list[Path]:
    """compare.json and compare.md in ``out``, each atomically (the JSON refuses NaN and infinity)."""
    out = Path(out)
    return [write_json_atomic(out / "compare.json", doc), write_text_atomic(out / "compare.md", report(doc))]


# --------------------------------------------------------------------------- the benchmark
def cases(names, params: Params) -> list[tuple[str, object]]:
    """(key, scenario) of the cases asked for: clamp.toml, and the demo's planned front and rear manoeuvres."""
    from plir_twin.scenario import load

    out = []
    if "clamp" in names:
        out.append(("clamp", load(ROOT / "experiments" / "scenarios" / "clamp.toml")))
    if {"demo_front", "demo_rear"} & set(names):
        from plir_twin.apps.demo import SCENARIO, _plan

        plan, _ = _plan(load(SCENARIO), params, lambda s: None)
        out += [(f"demo_{m.gripper}", sc) for m, sc, _ in plan if f"demo_{m.gripper}" in names]
    return out


def _time_scaled(cmd, scenario, params: Params) -> dict:
    """Drake's path (its first run) time-scaled to the twin's limits by the solver's Section 2.3.4 scaling."""
    from plir_twin.sim.solver import id_model, scale_to_limits

    t0 = time.perf_counter()
    spline = scale_to_limits(id_model(params, scenario.gripper), cmd.trajectory)[0]
    scaled = command_from_bspline(spline.t - spline.t[0], spline.c, spline.k + 1, scenario, params, "Drake path, time-scaled")
    return {"method": "Drake's path (SNOPT defaults), time-scaled to the limits (Section 2.3.4)", "success": None, "reason": "",
            "solve_s": time.perf_counter() - t0, "verdict": twin_verdict(scaled, scenario, params)}


def run_case(key: str, scenario, params: Params, seed: int = 0, log=print) -> dict:
    """Drake's runs, the time-scaled baseline, guarded ITO and spacetime (from ITO's result) on one case."""
    from plir_twin.optimise import spacetime
    from plir_twin.sim.evaluator import ClosedLoopEvaluator
    from plir_twin.sim.solver import solve

    baseline = solve(scenario, params)
    rows, drake = [], []
    for label, options in SNOPT_RUNS:
        d = drake_solve(scenario, baseline, params, snopt=options)
        cmd = command_from_bspline(d["knots_s"], d["control_points"], d["order"], scenario, params, label)
        rows.append({"method": label, "success": d["success"], "reason": f"SNOPT info {d['snopt_info']}", "solve_s": d["solve_s"], "drake": True,
                     "verdict": twin_verdict(cmd, scenario, params)})
        drake.append(d)
        log(f"{key}: {label}: SNOPT info {d['snopt_info']}, {d['solve_s']:.2f} s, duration {d['duration_s']:.3f} s")
        if label == SNOPT_RUNS[0][0]:
            rows.append(_time_scaled(cmd, scenario, params))
    rows.insert(0, {"method": "time-scaled baseline (Drake's initial guess)", "success": None, "reason": "", "solve_s": baseline.wall_s,
                    "verdict": twin_verdict(baseline.command, scenario, params)})
    ito, st = spacetime.after_ito(scenario, ClosedLoopEvaluator(params), seed=seed)
    for label, r in (("planner + ITO (closed loop)", ito), (f"spacetime from ITO (closed loop, seed {seed})", st)):
        rows.append({"method": label, "success": bool(r.success), "reason": r.reason, "solve_s": r.wall_s, "evaluations": r.evaluations,
                     "verdict": point_verdict(r.best, r.record.duration_s)})
        log(f"{key}: {label}: J {r.record.charge_C:.2f} C, J^P {r.cost_C:.2f} C, success {r.success}, {r.wall_s:.0f} s")
    return {"case": key, "name": scenario.name, "clearance_m": float(scenario.avoidance.clearance), "rows": rows, "drake": drake[0],
            "drake_runs": drake, "spacetime_waypoints": np.asarray(st.waypoints, float).tolist(),
            "interval_times_s": {"ito": ito.record.interval_times_s.tolist(), "spacetime": st.record.interval_times_s.tolist()}}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--case", choices=(*CASES, "all"), default="clamp", help="clamp.toml (default), the demo's front or rear manoeuvre, or all")
    ap.add_argument("--out", default=str(ROOT / "renders" / "compare"), help="output folder (default renders/compare)")
    ap.add_argument("--seed", type=int, default=0, help="spacetime's seed (default 0)")
    args = ap.parse_args(argv)
    try:
        dk = _pydrake()
        p = Params()
        names = CASES if args.case == "all" else (args.case,)
        doc = {"note": NOTE, "drake_version": _drake_version(dk), "python": sys.version.split()[0],
               "cases": [run_case(k, sc, p, args.seed, log=lambda m: print(m, file=sys.stderr)) for k, sc in cases(names, p)]}
        paths = write_outputs(Path(args.out), doc)
    except PlirError as exc:
        print(f"drake_compare: {exc}", file=sys.stderr)
        return 2
    print("\n".join(str(x) for x in paths))
    return 0


def _drake_version(dk) -> str:
    from importlib.metadata import version

    return version("drake")


if __name__ == "__main__":
    raise SystemExit(main())
