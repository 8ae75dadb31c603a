"""Benchmarks (``plir bench``): ratios measured in one run on the Section 6.1 clamp trajectory.

(a) ``rollout_overhead`` (one closed-loop rollout / a bare ``mj_step`` replay of the same physics), (b)
``batch_speedup`` (64 rollouts in sequence / in one ``mujoco.batch.Batch``), (c) ``id_speedup`` (closed loop / ID
model), (d) ``id_overhead`` (ID model / bare ``mj_inverse``, with the vectorised ID model beside it), the planners'
median plan times, (e) ``spacetime`` with Section 4.3.3's online-vs-offline test (eq. 4.5) and the ``online``
budget, and (g) ``online``: the online pipeline (plir_twin.optimise.online) on clamp_auto.toml, one run. Times in s;
each figure is the best of a few repeats. Not a test. Every row and what was measured:
docs/experiments.md#benchmarks-plir-bench-plir_twinappsbenchpy.
"""

from __future__ import annotations

import os
import time

import mujoco
import numpy as np

from plir_twin.model.twin import Twin
from plir_twin.params import Params
from plir_twin.scenario import from_waypoints
from plir_twin.sim.closed_loop import Options, initial_state, simulate, simulate_batch
from plir_twin.sim.dynamics import id_model, sample_times
from plir_twin.sim.solver import solve
from plir_twin.trajectory.spline import evaluate as eval_spline

CLAMP_WAYPOINTS = [(0.0, 0.0, 0.15), (0.0, 0.08, 0.23), (0.0, 0.08, 0.55), (0.0, 0.0, 0.6)]  # Section 6.1
CLAMP_INTERVALS = [0.7, 0.6, 0.5]  # Section 6.1.1's optimised interval times


VECTOR_CANDIDATES = 40  # a generation of the clamp's spacetime after two IPOP restarts (population 10 x 4)


def _best(fn, repeats: int, clock=time.perf_counter) -> float:
    best = float("inf")
    for _ in range(repeats):
        t = clock()
        fn()
        best = min(best, clock() - t)
    return best


#: The online budget of row (e) (module docstring): spacetime's SLSQP search (finite differences in one batch per
#: iteration, deterministic) instead of CMA-ES's 25 generations (J 4.754 C, above the baseline). The library's and
#: the demo's default search (CMA-ES) are not changed by it. docs/optimisation.md#slsqp-searchslsqp
ONLINE_BUDGET = {"search": "slsqp"}


def _spacetime_case(ev, p: Params, **budget) -> dict:
    """Guarded ITO then spacetime on the clamp (``budget``: :func:`plir_twin.optimise.spacetime.optimise` settings),
    one run, and Section 4.3.3's online test of it."""
    from plir_twin.optimise.spacetime import after_ito, default_workers
    from plir_twin.resources import scenario_label, scenario_path
    from plir_twin.scenario import load

    workers = 1 if budget.get("search") == "slsqp" else default_workers(ev)  # slsqp: its batches in this process
    load_avg = os.getloadavg()[0] if hasattr(os, "getloadavg") else None
    ito, st = after_ito(load(scenario_path("clamp.toml")), ev, **budget)
    i_c = p["battery.component_current"]
    wall = ito.wall_s + st.wall_s
    saved_start = st.start.cost_C - st.cost_C
    saved_baseline = st.baseline_charge_C - st.record.charge_C
    computing = i_c * wall  # eq. 4.5
    return {
        "scenario": scenario_label("clamp.toml"), "workers": workers, "load_average": load_avg,
        "ito_wall_s": ito.wall_s, "spacetime_wall_s": st.wall_s, "spacetime_cpu_s": st.cpu_s, "wall_s": wall, "evaluations": st.evaluations,
        "generations": st.generations, "start_cost_C": st.start.cost_C, "cost_C": st.cost_C, "charge_C": st.record.charge_C,
        "baseline_charge_C": st.baseline_charge_C, "success": st.success, "reason": st.reason, "component_current_A": i_c,
        "computing_charge_C": computing, "saved_from_start_C": saved_start, "saved_from_baseline_C": saved_baseline,
        "computing_share_of_saving_from_start": computing / saved_start if saved_start > 0 else None,
        "computing_share_of_saving_from_baseline": computing / saved_baseline if saved_baseline > 0 else None,
    }


def spacetime_online(params: Params | None = None) -> dict:
    """(e): spacetime on the ID model round the clamp with the defaults, one run, and Section 4.3.3's online test; its
    ``online`` entry: the same with :data:`ONLINE_BUDGET`, and its J against the defaults' (module docstring)."""
    from plir_twin.sim.evaluator import evaluator

    p = params if params is not None else Params()
    ev = evaluator("id", p)
    out = _spacetime_case(ev, p)
    online = _spacetime_case(ev, p, **ONLINE_BUDGET)
    online["budget"] = dict(ONLINE_BUDGET)
    online["cost_above_default"] = online["cost_C"] / out["cost_C"] - 1.0 if out["cost_C"] > 0 else None
    out["online"] = online
    return out


def online_row(params: Params | None = None) -> dict:
    """(g) ``online``: clamp_auto.toml through :func:`plir_twin.optimise.online.online` (plan, the on-board ITO and its
    decision, the closed-loop measurement), one run: each pass's on-board CPU time, evaluations, CPU time per evaluation
    (the whole on-board span over its evaluations: IK, spline, ID model, clearance, objective), computing share and
    ``pays``, and the scenario's totals (module docstring)."""
    from plir_twin.optimise.online import PAYS_SHARE, online
    from plir_twin.resources import scenario_label, scenario_path
    from plir_twin.scenario import load

    load_avg = os.getloadavg()[0] if hasattr(os, "getloadavg") else None
    s = online(load(scenario_path("clamp_auto.toml")), params).summary()
    keys = ("gripper", "plan_s", "optimise_cpu_s", "evaluations", "computing_charge_C", "baseline_settled_charge_C", "settled_charge_C",
            "saved_C", "computing_share", "pays", "optimised", "success", "note")
    passes = [{k: b[k] for k in keys} | {"cpu_per_evaluation_s": b["optimise_cpu_s"] / b["evaluations"] if b["evaluations"] else None}
              for b in s.get("passes", [s])]
    evaluations = sum(b["evaluations"] for b in passes)
    cpu = sum(b["optimise_cpu_s"] for b in passes)
    return {"scenario": scenario_label("clamp_auto.toml"), "load_average": load_avg, "pays_share": PAYS_SHARE, "passes": passes,
            "optimise_cpu_s": cpu, "evaluations": evaluations, "cpu_per_evaluation_s": cpu / evaluations if evaluations else None,
            "computing_charge_C": s["computing_charge_C"], "saved_C": s["saved_C"], "computing_share": s["computing_share"],
            "pays": s["pays"], "success": s["success"], "reason": s["reason"]}


def _rollout_rows(twin: Twin, command, repeats: int, batch_size: int, nthread: int) -> dict:
    """(a) a rollout against a bare replay of its controls, (b) a batch against sequential rollouts."""
    params = twin.params
    options = Options()
    record = simulate(command, twin, options)  # warm-up, and the controls to replay
    model, layout, state = initial_state(command, twin)
    ctrl = record.signals["current_cmd"] * np.array([params[f"{j}.motor_constant"] for j in layout.joints])
    nstep = int(round(params["simulation.control_period"] / params["simulation.timestep"]))
    frames = len(record.time_s)

    def bare_replay():
        d = mujoco.MjData(model)
        mujoco.mj_setState(model, d, state, mujoco.mjtState.mjSTATE_INTEGRATION)
        c = d.ctrl
        for k in range(frames - 1):
            c[layout.ctrl] = ctrl[k]
            mujoco.mj_step(model, d, nstep=nstep)

    t_roll = _best(lambda: simulate(command, twin, options), 3 * repeats)
    t_bare = _best(bare_replay, 3 * repeats)
    # the same on this thread's CPU time (both single-threaded here: the record's forward passes take one thread below
    # plir_twin.sim.torques.POST_THREAD_MIN_STATES frames), which a shared machine's queue for a core does not inflate
    c_roll = _best(lambda: simulate(command, twin, options), 3 * repeats, time.thread_time)
    c_bare = _best(bare_replay, 3 * repeats, time.thread_time)
    cmds = [command] * batch_size
    opts = [Options(seed=s) for s in range(batch_size)]
    t_seq = _best(lambda: [simulate(c, twin, o) for c, o in zip(cmds, opts)], max(1, repeats - 2))
    t_batch = _best(lambda: simulate_batch(cmds, twin, opts, nthread=nthread), max(1, repeats - 2))
    return {"frames": frames, "physics_steps": (frames - 1) * nstep, "rollout_s": t_roll, "bare_replay_s": t_bare,
            "rollout_overhead": t_roll / t_bare, "rollout_cpu_s": c_roll, "bare_replay_cpu_s": c_bare, "rollout_overhead_cpu": c_roll / c_bare,
            "sequential_64_s": t_seq, "batch_64_s": t_batch, "batch_speedup": t_seq / t_batch,
            "rollouts_per_s_batch": batch_size / t_batch}


def _id_rows(twin: Twin, command, repeats: int) -> dict:
    """(d) the ID model's evaluation against a bare mj_inverse loop over its samples, and the vectorised pass."""
    from plir_twin.sim.batch_dynamics import BatchID

    idm = id_model(twin)
    spline = command.command.trajectory
    t_id = _best(lambda: idm.evaluate(spline), repeats * 3)
    t = sample_times(command.duration_s, idm.step_s)
    q, qd, qdd = eval_spline(spline, t, 2)
    theta0 = idm.inverse(q, qd, qdd)["theta0"]
    m, d = idm.model, idm.data

    def bare_inverse():
        for i in range(len(t)):
            d.qpos[0] = theta0[i]
            d.qpos[1:] = q[i]
            d.qvel[1:] = qd[i]
            d.qacc[1:] = qdd[i]
            mujoco.mj_inverse(m, d)

    t_inv = _best(bare_inverse, repeats * 3)
    vec = BatchID(idm)
    t_vec = _best(lambda: vec.evaluate([spline] * VECTOR_CANDIDATES), repeats * 3) / VECTOR_CANDIDATES
    # the same two on this thread's CPU time, which a shared machine's queue for a core does not inflate
    c_id = _best(lambda: idm.evaluate(spline), repeats * 3, time.thread_time)
    c_vec = _best(lambda: vec.evaluate([spline] * VECTOR_CANDIDATES), repeats * 3, time.thread_time) / VECTOR_CANDIDATES
    return {"id_evaluation_s": t_id, "bare_inverse_s": t_inv, "id_samples": len(t), "id_overhead": t_id / t_inv,
            "id_vectorised_per_candidate_s": t_vec, "id_vectorised_candidates": VECTOR_CANDIDATES, "id_vectorised_speedup": t_id / t_vec,
            "id_evaluation_cpu_s": c_id, "id_vectorised_per_candidate_cpu_s": c_vec, "id_vectorised_speedup_cpu": c_id / c_vec}


def _planner_rows(repeats: int) -> dict:
    """(f) the 1 cm workspace graph and one Lazy Theta* and A* search on it (Section 6.1's clamp description)."""
    from plir_twin.plan.graph import Workspace, astar, lazy_theta_star

    clamp = ([(-0.09, -0.08, 0.23)], [(0.04, 0.08, 0.55)])  # Section 6.1's description, 1 cm graph
    t_graph = _best(lambda: Workspace(*clamp), repeats)
    ws = Workspace(*clamp)
    lt_runs = [lazy_theta_star(ws, (0, 0, 0.15), (0, 0, 0.6)) for _ in range(11)]
    a_runs = [astar(ws, (0, 0, 0.15), (0, 0, 0.6)) for _ in range(11)]
    return {"plan_graph_s": t_graph, "plan_lazy_theta_star_median_s": float(np.median([r.plan_s for r in lt_runs])),
            "plan_lazy_theta_star_expansions": lt_runs[0].expansions,
            "plan_astar_median_s": float(np.median([r.plan_s for r in a_runs])), "plan_astar_expansions": a_runs[0].expansions}


def run(repeats: int = 3, batch_size: int = 64, nthread: int | None = None) -> dict:
    """Every row of plir bench, measured in one run (the module docstring)."""
    params = Params()
    scenario = from_waypoints(CLAMP_WAYPOINTS, interval_times=CLAMP_INTERVALS)
    twin = Twin(params, scenario.gripper)  # prebuilt: the rollouts below time the loop, not the compilation
    command = solve(scenario, twin)
    nthread = nthread or os.cpu_count() or 1
    out = {"trajectory": "Section 6.1 suspension clamp, r = [0.7, 0.6, 0.5] s, 1 s + 2 s holds", "cores": os.cpu_count(),
           "batch_size": batch_size, "nthread": nthread}
    out |= _rollout_rows(twin, command, repeats, batch_size, nthread)
    out |= _id_rows(twin, command, repeats)
    out["id_speedup"] = out["rollout_s"] / out["id_evaluation_s"]
    out |= _planner_rows(repeats)
    out["spacetime"] = spacetime_online(params)
    out["online"] = online_row(params)
    return out


def format_report(r: dict) -> str:
    return "\n".join(
        [
            f"plir bench: {r['trajectory']}; {r['cores']} cores",
            f"  (a) rollout_overhead {r['rollout_overhead']:.3f}  (rollout {r['rollout_s'] * 1e3:.1f} ms / bare replay "
            f"{r['bare_replay_s'] * 1e3:.1f} ms, {r['physics_steps']} steps; on CPU time {r['rollout_overhead_cpu']:.3f})",
            f"  (b) batch_speedup    {r['batch_speedup']:.3f}  ({r['batch_size']} sequential {r['sequential_64_s']:.2f} s / batch "
            f"{r['batch_64_s']:.2f} s on {r['nthread']} threads; {r['rollouts_per_s_batch']:.0f} rollouts/s)",
            f"  (c) id_speedup       {r['id_speedup']:.1f}  (rollout / ID evaluation {r['id_evaluation_s'] * 1e3:.2f} ms)",
            f"  (d) id_overhead      {r['id_overhead']:.3f}  (ID evaluation / bare mj_inverse {r['bare_inverse_s'] * 1e3:.2f} ms "
            f"over {r['id_samples']} samples); vectorised {r['id_vectorised_per_candidate_s'] * 1e3:.3f} ms per candidate "
            f"({r['id_vectorised_candidates']} in one call), {r['id_vectorised_speedup']:.1f}x the candidates per second "
            f"(on CPU time {r['id_vectorised_per_candidate_cpu_s'] * 1e3:.3f} ms, {r['id_vectorised_speedup_cpu']:.1f}x)",
            f"  planning (clamp, 1 cm graph): Lazy Theta* median {r['plan_lazy_theta_star_median_s'] * 1e3:.0f} ms, "
            f"{r['plan_lazy_theta_star_expansions']} expansions; "
            f"A* median {r['plan_astar_median_s'] * 1e3:.0f} ms, {r['plan_astar_expansions']} expansions; graph {r['plan_graph_s'] * 1e3:.0f} ms",
            _spacetime_line(r["spacetime"]),
            _online_line(r["online"]),
        ]
    )


def _online_line(o: dict) -> str:
    share = "n/a (nothing saved)" if o["computing_share"] is None else f"{o['computing_share']:.3f}"
    per = ", ".join(f"{p['gripper']} {p['optimise_cpu_s']:.3f} s / {p['evaluations']} = {p['cpu_per_evaluation_s'] * 1e3:.1f} ms, "
                    + ("share n/a" if p["computing_share"] is None else f"share {p['computing_share']:.3f}")
                    for p in o["passes"] if p["cpu_per_evaluation_s"] is not None)
    return (f"  (g) online, {o['scenario']}: {o['optimise_cpu_s']:.3f} s CPU on board, {o['evaluations']} evaluations ({per}); "
            f"{o['computing_charge_C']:.3f} C of computing for {o['saved_C']:.3f} C saved (settled, closed loop): share of the sums {share}, "
            f"{'pays' if o['pays'] else 'does not pay'} (at most {o['pays_share']:g})")


def _spacetime_line(s: dict) -> str:
    share = lambda v: "n/a" if v is None else f"{v:.0%}"  # noqa: E731

    def test(c: dict) -> str:
        base = c["saved_from_baseline_C"]
        return (f"online test (Section 4.3.3): {c['component_current_A']:g} A x {c['wall_s']:.2f} s = {c['computing_charge_C']:.2f} C, "
                f"{share(c['computing_share_of_saving_from_start'])} of the {c['saved_from_start_C']:.2f} C saved from the start, "
                + (f"{share(c['computing_share_of_saving_from_baseline'])} of the {base:.2f} C saved from the baseline" if base > 0
                   else f"nothing saved from the baseline (J {-base:.2f} C above it)"))

    o = s["online"]
    b = o["budget"]
    above = "" if o["cost_above_default"] is None else f", {o['cost_above_default']:+.0%} against the defaults'"
    verdict = "" if o["success"] else f" (not successful: {o['reason']})"
    return (f"  (e) spacetime, clamp, ID model: {s['spacetime_wall_s']:.2f} s (+ ITO {s['ito_wall_s']:.2f} s) on {s['workers']} "
            f"process(es), {s['evaluations']} evaluations; J^P {s['start_cost_C']:.2f} -> {s['cost_C']:.2f} C (baseline J "
            f"{s['baseline_charge_C']:.2f} C); {test(s)}\n"
            f"      online budget ({', '.join(f'{k} {v}' for k, v in b.items())}): {o['spacetime_wall_s']:.2f} s ({o['spacetime_cpu_s']:.2f} s CPU) "
            f"(+ ITO {o['ito_wall_s']:.2f} s), {o['evaluations']} evaluations; J^P {o['cost_C']:.2f} C{above}{verdict}; {test(o)}")
