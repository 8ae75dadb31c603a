"""The time-scaling peer (issue 28 item 4): TOPP-RA against eq. 2.20's uniform time scaling, on the ID model and the closed loop.

TOPP-RA (``toppra`` 0.6.10, Pham & Pham 2018: time-optimal path parametrisation by reachability analysis) is what a
robotics user would pick for limit-driven time scaling. It is given the project's own time-scaled path (the solver's
quintic B-spline through the scenario's waypoints, parametrised by the uniform scaling's time s in (0, T_uniform)) and
the ID model's limits, each written as TOPP-RA's second-order constraint a(s) u + b(s) x + c(s) = v, F(s) v <= g(s) in
the path acceleration u = s'' and the squared path speed x = s'^2:

- **torque** (eq. 2.19, |tau_static + tau_dynamic| <= tau_limit): tau = a u + b x + c exactly, with a, b, c from the ID
  model itself (:meth:`plir_twin.sim.dynamics.IDModel.inverse`: theta0 at its static equilibrium, eq. 2.1, and not
  moving, as the ID model has it): c = ID(q, 0, 0), a = ID(q, 0, q') - c, b = ID(q, q', q'') - c;
- **battery current** (eq. 2.31, sum_j |tau_j| / (k_phi r)_j + I_C <= 15 A): exactly, as the 2^4 = 16 rows
  sum_j sigma_j tau_j / (k_phi r)_j <= I_peak - I_C of every sign pattern sigma;
- **eq. 2.21's current-dependent speed limit** (r k_phi |q'_j| s' + R |tau_j| / (k_phi r) <= V_max): s' = sqrt(x) is
  not linear in x, so it is bounded by its tangent line at x0, sqrt(x) <= (x + x0) / (2 sqrt(x0)) (an upper bound
  for every x0: each pass's constraint is inside the true one), x0 = 1 (the uniform scaling's own speed) in the first
  pass and the previous pass's x in each of :data:`PASSES` refinements (two rows per joint, both signs of tau_j).

TOPP-RA's parametrisation (its gridpoints' x; constant path acceleration between them) becomes the command TOPP-RA
itself outputs (``ParametrizeSpline``: the cubic spline through the gridpoints at their times, zero velocity at both
ends; :func:`command_of`), and the command is evaluated as the project evaluates its own: the ID model (J of eq. 2.33, limit ratios) and the closed
loop with the lab's 1 s / 2 s holds (J, the settled charge of :mod:`plir_twin.sim.settle`, the lag at the window's
end, the peak battery current against the 15 A limit, the whole run's charge). Beside them: the uniform scaling (what
the solver does today) and guarded ITO on the ID model.

The second part tries TOPP-RA as a candidate for the online optimiser's time step (:mod:`plir_twin.optimise.online`):
the same constraints plus joint acceleration limits of :data:`ACCEL_FACTORS` x the uniform scaling's peak joint
accelerations, and the jerk bounded through the spline (the fit with :data:`SMOOTH_KNOTS_PER_S` knots per second),
beside the online pipeline's own ITO (its candidate and its result) on the same cases, with the CPU time of each.

Install and run::

    .venv/bin/pip install -e '.[toppra]'
    .venv/bin/python benchmarks/toppra_compare.py [--case trajectory_1|clamp_lab|all] [--out renders/toppra]

Writes ``toppra.md`` (the tables) and ``toppra.json`` into ``--out`` (default renders/toppra/), atomically. Without
toppra it exits 2 with one line saying to install the extra. There is no robot here: every number is the simulated twin's.
"""

from __future__ import annotations

import argparse
import itertools
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
for _p in (ROOT, ROOT / "benchmarks"):  # run as a script from a checkout
    if str(_p) not in sys.path:
        sys.path.insert(0, str(_p))

from plir_twin.exceptions import PlirError, UsageError  # noqa: E402
from plir_twin.io import write_json_atomic, write_text_atomic  # noqa: E402
from plir_twin.params import Params  # noqa: E402
from plir_twin.tables import markdown_table  # noqa: E402

NOTE = "simulated: the twin (MuJoCo), not hardware"
INSTALL = "toppra is not installed: install the extra with pip install -e '.[toppra]'"
CASES = {"trajectory_1": "tro_trajectory_1.toml", "clamp_lab": "clamp_lab.toml"}
GRIDPOINTS = 201  # TOPP-RA's gridpoints along the path (collocation)
PASSES = 4  # the speed limit's tangent-line refinements after the first solve
SMOOTH_KNOTS_PER_S = 10.0  # the online candidate's fit: a knot every 100 ms bounds its jerk
SAMPLE_S = 0.002  # the retiming sampled for the fit (s)
ACCEL_FACTORS = (0.5, 0.75, 1.0, 1.5)  # the online candidate's joint acceleration limits, x the uniform scaling's peaks
X0_FLOOR = 1e-4
U_BOUND = 1e4  # |s''| and s'^2 at most these (1/s^2): far outside any limit, they keep TOPP-RA's stage LPs bounded
X_BOUND = 1e4  # the tangent point's floor (x = s'^2; the uniform scaling is x = 1)


def _toppra():
    try:
        import toppra
        import toppra.algorithm
        import toppra.constraint
    except ImportError:
        raise UsageError(INSTALL) from None
    toppra.setup_logging("WARNING")
    return toppra


# --------------------------------------------------------------------------- toppra-free: the constraint's numbers
def path_dynamics(idm, spline, s) -> dict:
    """The path's q, q', q'' (N, 4) at path positions ``s`` (N,) of ``spline`` (the uniform scaling's time, s) and the
    ID model's torque (N m) as tau = a u + b x + c: ``a``, ``b``, ``c`` (N, 4) (module docstring)."""
    from plir_twin.trajectory.spline import evaluate as eval_spline

    q, qs, qss = eval_spline(spline, s, 2)
    z = np.zeros_like(q)
    tau = lambda qd, qdd: (lambda r: r["tau_static"] + r["tau_dynamic"])(idm.inverse(q, qd, qdd))  # noqa: E731
    c = tau(z, z)
    return {"q": q, "qs": qs, "qss": qss, "a": tau(z, qs) - c, "b": tau(qs, qss) - c, "c": c}


def constraint_rows(dyn: dict, limits, x0) -> tuple[np.ndarray, ...]:
    """TOPP-RA's canonical linear constraint (a, b, c (N, 8), F (N, 32, 8), g (N, 32)) of the torque, battery-current and
    tangent-line speed limits at tangent points ``x0`` (N,) (module docstring). v = [tau (4), |q'| x (4)]."""
    n = len(dyn["a"])
    zeros = np.zeros((n, 4))
    a = np.hstack([dyn["a"], zeros])
    b = np.hstack([dyn["b"], np.abs(dyn["qs"])])
    c = np.hstack([dyn["c"], zeros])
    kr = limits.motor_constant * limits.gear
    eye = np.eye(4)
    torque_F = np.vstack([np.hstack([eye, 0 * eye]), np.hstack([-eye, 0 * eye])])
    torque_g = np.concatenate([limits.torque_Nm, limits.torque_Nm])
    signs = np.array(list(itertools.product((1.0, -1.0), repeat=4)))
    battery_F = np.hstack([signs / kr, np.zeros((16, 4))])
    battery_g = np.full(16, limits.peak_current_A - limits.component_current_A)
    r0 = np.sqrt(np.maximum(np.asarray(x0, float), X0_FLOOR))[:, None]  # (N, 1)
    F = np.zeros((n, 32, 8))
    g = np.zeros((n, 32))
    F[:, :8], g[:, :8] = torque_F, torque_g
    F[:, 8:24], g[:, 8:24] = battery_F, battery_g
    for k, sigma in enumerate((1.0, -1.0)):  # rk |q'| x / (2 r0) + sigma R tau / (k r) <= V - rk |q'| r0 / 2
        rows = slice(24 + 4 * k, 28 + 4 * k)
        F[:, rows, 4:] = eye[None] * (kr / (2.0 * r0))[:, :, None]
        F[:, rows, :4] = eye[None] * (sigma * limits.resistance / kr)[None, :, None]
        g[:, rows] = limits.supply_voltage - kr * np.abs(dyn["qs"]) * r0 / 2.0
    return a, b, c, F, g


def retimed(ss, xs, dt: float = SAMPLE_S) -> tuple[np.ndarray, np.ndarray]:
    """Sample times t (M,) from 0 and path positions s(t) (M,) of a parametrisation: gridpoints ``ss`` (N,) and their
    squared path speeds ``xs`` (N,), the path acceleration constant between gridpoints (TOPP-RA's own model)."""
    ss, xs = np.asarray(ss, float), np.maximum(np.asarray(xs, float), 0.0)
    sd = np.sqrt(xs)
    ds = np.diff(ss)
    tk = gridpoint_times(ss, xs)
    u = (xs[1:] - xs[:-1]) / (2.0 * ds)
    t = np.arange(0.0, tk[-1], dt)
    t = np.append(t, tk[-1]) if tk[-1] - t[-1] > 1e-9 else t
    i = np.clip(np.searchsorted(tk, t, side="right") - 1, 0, len(ds) - 1)
    tau = t - tk[i]
    s = np.minimum(ss[i] + sd[i] * tau + 0.5 * u[i] * tau**2, ss[-1])
    s[-1] = ss[-1]
    return t, np.maximum.accumulate(s)


# --------------------------------------------------------------------------- toppra: the peer's problem
def _constraint(tp, dyn: dict, limits, x0):
    class Rows(tp.constraint.LinearConstraint):
        def __init__(self):
            super().__init__()
            self.dof = 4
            self._format_string = "    torque, battery current, eq. 2.21 speed (tangent lines)\n"

        def compute_constraint_params(self, path, gridpoints, *args, **kwargs):
            n = len(gridpoints)  # bounds that keep every stage's LP bounded (the path starts and ends at rest: q' = 0)
            return (*constraint_rows(dyn, limits, x0), np.tile([-U_BOUND, U_BOUND], (n, 1)), np.tile([0.0, X_BOUND], (n, 1)))

    return Rows()


def _path(tp, spline):
    from plir_twin.trajectory.spline import evaluate as eval_spline

    class SplinePath(tp.interpolator.AbstractGeometricPath):
        def __call__(self, s, order=0):
            scalar = np.ndim(s) == 0
            out = eval_spline(spline, np.atleast_1d(np.asarray(s, float)), 2)[order]
            return out[0] if scalar else out

        @property
        def dof(self):
            return 4

        @property
        def path_interval(self):
            return np.array([float(spline.t[0]), float(spline.t[-1])])

    return SplinePath()


def solve_toppra(tp, idm, spline, accel_limit=None, passes: int = PASSES) -> dict:
    """TOPP-RA on ``spline`` with the ID model's limits (module docstring), ``accel_limit`` (4,) rad/s^2 where given:
    the gridpoints, x of the last pass, each pass's duration and the CPU time of it all (s)."""
    c0 = time.process_time()
    ss = np.linspace(float(spline.t[0]), float(spline.t[-1]), GRIDPOINTS)
    dyn = path_dynamics(idm, spline, ss)
    path, x0, durations = _path(tp, spline), np.ones(len(ss)), []
    extra = [tp.constraint.JointAccelerationConstraint(np.asarray(accel_limit, float), tp.constraint.DiscretizationType.Collocation)] \
        if accel_limit is not None else []
    for _ in range(passes + 1):
        inst = tp.algorithm.TOPPRA([_constraint(tp, dyn, idm.limits, x0)] + extra, path, gridpoints=ss, solver_wrapper="seidel")
        _, sd, _ = inst.compute_parameterization(0.0, 0.0)
        if sd is None or np.isnan(sd).any():
            raise UsageError(f"TOPP-RA found no parametrisation ({inst.problem_data.return_code})")
        x0 = np.asarray(sd, float) ** 2
        durations.append(float(retimed(ss, x0)[0][-1]))
    return {"ss": ss, "xs": x0, "dyn": dyn, "pass_durations_s": durations, "cpu_s": time.process_time() - c0}


def gridpoint_times(ss, xs) -> np.ndarray:
    """The time (s, from 0) at each gridpoint of a parametrisation (``ss``, ``xs`` (N,)): constant path acceleration
    between gridpoints, dt = 2 ds / (s'_i + s'_i+1)."""
    sd = np.sqrt(np.maximum(np.asarray(xs, float), 0.0))
    return np.concatenate(([0.0], np.cumsum(2.0 * np.diff(ss) / np.maximum(sd[:-1] + sd[1:], 1e-12))))


def command_of(sol: dict, spline, scenario, params: Params, name: str, smooth_knots_per_s: float | None = None):
    """The twin's command of a TOPP-RA solution. By default TOPP-RA's own output (its ``ParametrizeSpline``): the cubic
    spline through the path's gridpoints at their times, clamped (zero velocity) at both ends. With
    ``smooth_knots_per_s``: the retiming sampled at :data:`SAMPLE_S` and fitted by the project's quintic least-squares
    B-spline with that many interior knots per second (the jerk bounded through the spline)."""
    from drake_compare import command_from_bspline, command_from_samples
    from scipy.interpolate import make_interp_spline

    from plir_twin.trajectory.spline import evaluate as eval_spline

    if smooth_knots_per_s is not None:
        t, s = retimed(sol["ss"], sol["xs"])
        return command_from_samples(t, eval_spline(spline, s, 0)[0], scenario, params, name, degree=5, knots_per_s=smooth_knots_per_s)
    t = gridpoint_times(sol["ss"], sol["xs"])
    zero = [(1, np.zeros(4))]
    cubic = make_interp_spline(t, eval_spline(spline, sol["ss"], 0)[0], k=3, bc_type=(zero, zero))
    return command_from_bspline(cubic.t, cubic.c, 4, scenario, params, name)


# --------------------------------------------------------------------------- the twin's verdict
def _id_row(rec) -> dict:
    return {"duration_s": float(rec.duration_s), "J_C": float(rec.charge_C), "JP_C": float(rec.charge_penalised_C),
            "limit_ratio": {k: float(v) for k, v in rec.limit_ratio.items()}, "peak_battery_A": float(np.max(rec.battery_current)),
            "peak_accel_rad_s2": np.abs(rec.theta_ddot).max(axis=0).tolist(), "peak_jerk_rad_s3": float(np.abs(rec.theta_dddot).max())}


def _cl_row(sim) -> dict:
    st = sim.closed_loop.settle
    ta, tb = sim.trajectory_window_s
    win = (sim.time_s >= ta - 1e-12) & (sim.time_s <= tb + 1e-12)
    return {"J_C": float(sim.charge_C), "settled_C": float(st["charge_C"]), "settle_time_s": float(st["time_s"]), "lag_m": float(st["lag_m"]),
            "lag_rad": float(st["lag_rad"]), "peak_battery_A": float(np.max(sim.battery_current)),
            "peak_battery_window_A": float(np.max(sim.battery_current[win])), "run_C": float(sim.closed_loop.charge_run_C),
            "limit_ratio": {k: float(v) for k, v in sim.limit_ratio.items()}}


def verdicts(commands: list, twin, ev) -> list[dict]:
    """Each command's ID-model and closed-loop (lab holds, one batch) figures."""
    from plir_twin.sim.closed_loop import Options, simulate_batch

    sims = simulate_batch(commands, twin, Options())
    return [{"id": _id_row(ev.evaluate(c)), "closed_loop": _cl_row(s)} for c, s in zip(commands, sims)]


def _online(scenario, twins) -> dict:
    """The online pipeline's ITO on the same case (:func:`plir_twin.optimise.online.online`): its candidate and result."""
    from plir_twin.optimise.online import online

    o = online(scenario, twins).summary()
    keys = ("optimise_cpu_s", "evaluations", "optimised", "note", "baseline_charge_C", "baseline_settled_charge_C", "charge_C", "settled_charge_C",
            "candidate_charge_C", "candidate_settled_charge_C", "candidate_interval_times_s", "id_charge_C", "lag_m", "baseline_lag_m")
    return {k: o.get(k) for k in keys}


def run_case(tp, key: str, params: Params, log=print) -> dict:
    """Uniform scaling, ITO (ID model), TOPP-RA and the acceleration-limited candidates on one case (module docstring)."""
    from plir_twin.model.twin import Twins
    from plir_twin.optimise.intervals import optimise
    from plir_twin.resources import scenario_path
    from plir_twin.scenario import load
    from plir_twin.sim.evaluator import IDModelEvaluator
    from plir_twin.sim.solver import id_model, solve

    sc = load(scenario_path(CASES[key]))
    twins = Twins(params)
    twin, ev = twins[sc.gripper], IDModelEvaluator(twins)
    idm = id_model(twin)
    base = solve(sc, twin)
    spline = base.command.trajectory
    c0 = time.process_time()
    ito = optimise(sc, "ito", ev)
    ito_cpu = time.process_time() - c0
    rows = [{"method": "uniform time scaling (eq. 2.20)", "cpu_s": None, "command": base.command},
            {"method": "ITO, ID model (Nelder-Mead)", "cpu_s": ito_cpu, "wall_s": float(ito.wall_s), "command": ito.record.command}]
    sol = solve_toppra(tp, idm, spline)
    log(f"{key}: TOPP-RA passes {', '.join(f'{d:.3f}' for d in sol['pass_durations_s'])} s, {sol['cpu_s']:.2f} s CPU")
    rows.append({"method": f"TOPP-RA (torque, current, speed: {PASSES} tangent passes)", "cpu_s": sol["cpu_s"],
                 "pass_durations_s": sol["pass_durations_s"], "command": command_of(sol, spline, sc, params, "TOPP-RA")})
    peaks = np.abs(base.theta_ddot).max(axis=0)
    for f in ACCEL_FACTORS:
        s2 = solve_toppra(tp, idm, spline, accel_limit=f * peaks)
        rows.append({"method": f"TOPP-RA + accel <= {f:g} x uniform peaks, smooth fit", "cpu_s": s2["cpu_s"], "accel_factor": f,
                     "pass_durations_s": s2["pass_durations_s"],
                     "command": command_of(s2, spline, sc, params, f"TOPP-RA accel {f:g}", SMOOTH_KNOTS_PER_S)})
    for r, v in zip(rows, verdicts([r["command"] for r in rows], twin, ev)):
        r.update(v)
        del r["command"]
    log(f"{key}: rolled out {len(rows)} commands")
    return {"case": key, "scenario": CASES[key], "name": sc.name, "rows": rows, "uniform_peak_accel_rad_s2": peaks.tolist(),
            "online": _online(sc, twins)}


# --------------------------------------------------------------------------- the tables
def _f(v, fmt: str = ".3f") -> str:
    return "-" if v is None else format(v, fmt)


def comparison_table(case: dict) -> str:
    """One case's rows: the ID model's duration, J and limit ratios; the closed loop's J, settled charge, lag, peak current, whole run."""
    head = ["method", "CPU s", "duration s", "ID J C", "ID ratios t/s/c", "CL J C", "CL settled C", "lag mm / rad", "peak A (window)", "run C"]
    body = []
    for r in case["rows"]:
        i, c = r["id"], r["closed_loop"]
        lr = i["limit_ratio"]
        body.append([r["method"], _f(r["cpu_s"], ".2f"), _f(i["duration_s"]), _f(i["J_C"]),
                     f"{lr['torque']:.2f}/{lr['speed']:.2f}/{lr['current']:.2f}", _f(c["J_C"]), _f(c["settled_C"]),
                     f"{c['lag_m'] * 1000:.1f} / {c['lag_rad']:.3f}", f"{c['peak_battery_A']:.1f} ({c['peak_battery_window_A']:.1f})", _f(c["run_C"])])
    return markdown_table(head, body)


def online_line(case: dict) -> str:
    o = case["online"]
    kept = "optimised" if o["optimised"] else f"baseline kept ({o['note']})"
    cand = "no candidate" if o["candidate_charge_C"] is None else \
        (f"its candidate (r = {', '.join(f'{x:.3f}' for x in o['candidate_interval_times_s'])} s): CL J {o['candidate_charge_C']:.3f} C, "
         f"settled {o['candidate_settled_charge_C']:.3f} C")
    return (f"online pipeline's ITO (plir_twin.optimise.online): {o['optimise_cpu_s']:.3f} s CPU, {o['evaluations']} evaluations; "
            f"{kept}; {cand}; result CL J {o['charge_C']:.3f} C, settled {o['settled_charge_C']:.3f} C")


def report(doc: dict) -> str:
    out = [f"# TOPP-RA beside eq. 2.20's uniform time scaling ({doc['note']})", "",
           f"toppra {doc['toppra_version']}; {GRIDPOINTS} gridpoints, {PASSES} tangent-line passes; load {doc['load']}; CPU times of this process.",
           "ID: the ID model (J of eq. 2.33, limit ratios torque/speed/current); CL: the closed loop with the lab's 1 s / 2 s holds "
           "(J over the window, the settled charge, the lag at the window's end, the peak battery current over the run and the window, "
           "against the 15 A limit; the whole run's charge).", ""]
    for case in doc["cases"]:
        out += [f"## {case['case']} ({case['scenario']})", "", comparison_table(case), "", online_line(case), ""]
        for r in case["rows"]:
            if r.get("pass_durations_s"):
                out.append(f"- {r['method']}: duration per pass {', '.join(f'{d:.4f}' for d in r['pass_durations_s'])} s")
        out.append("")
    return "\n".join(out)


def _load() -> str:
    try:
        return " ".join(Path("/proc/loadavg").read_text().split()[:3])
    except OSError:
        return "unknown"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--case", choices=(*CASES, "all"), default="all", help="trajectory 1, the physical clamp, or all (default)")
    ap.add_argument("--out", default=str(ROOT / "renders" / "toppra"), help="output folder (default renders/toppra)")
    args = ap.parse_args(argv)
    try:
        tp = _toppra()
        from importlib.metadata import version

        names = tuple(CASES) if args.case == "all" else (args.case,)
        load_before = _load()
        cases = [run_case(tp, k, Params(), log=lambda m: print(m, file=sys.stderr)) for k in names]
        doc = {"note": NOTE, "toppra_version": version("toppra"), "load": f"{load_before} before, {_load()} after", "cases": cases}
        out = Path(args.out)
        paths = [write_json_atomic(out / "toppra.json", doc), write_text_atomic(out / "toppra.md", report(doc) + "\n")]
    except PlirError as exc:
        print(f"toppra_compare: {exc}", file=sys.stderr)
        return 2
    print("\n".join(str(x) for x in paths))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
