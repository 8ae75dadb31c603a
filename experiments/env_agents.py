"""Agents in the dm_control environment of the twin (plir_twin.env): random actions and the PID agent.

Runs, on one scenario (default the suspension clamp of Section 6.1): a random agent sending uniformly
random motor voltages, a random agent sending uniformly random set-points to the on-board PID, and the
PID agent (the dissertation's controller: the scenario's commanded angles as set-points, which is
``plir simulate`` bit for bit). Prints each one's return and charge, writes ``metrics.json`` and
``report.md``, and renders the PID agent's episode to ``pid_agent.mp4`` (off-screen) in ``--out``
(default renders/env_agents). ``--quick``: short lab holds and a small, slow-frame-rate video (a test).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from plir_twin.viz.render import select_backend

ROOT = Path(__file__).resolve().parent.parent


def _args(argv):
    ap = argparse.ArgumentParser(description="experiment env_agents: a random agent and the PID agent in plir_twin.env")
    ap.add_argument("--scenario", default=str(ROOT / "experiments" / "scenarios" / "clamp.toml"), help="scenario TOML (default the clamp)")
    ap.add_argument("--out", default=str(ROOT / "renders" / "env_agents"), help="output folder (default renders/env_agents)")
    ap.add_argument("--seed", type=int, default=0, help="seed of the environments and of the random agents (default 0)")
    ap.add_argument("--sensors", choices=("ideal", "lab"), default="ideal", help="sensor model (default ideal)")
    ap.add_argument("--quick", action="store_true", help="short holds (0.2 s, 0.3 s) and a 320x240 video at 10 frames/s")
    return ap.parse_args(argv)


def main(argv=None) -> int:
    args = _args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    select_backend()  # before MuJoCo is imported

    from plir_twin import env as twin_env
    from plir_twin.io import write_json_atomic, write_text_atomic
    from plir_twin.tables import markdown_table
    from plir_twin.viz.render import render_video

    holds = {"pre_hold_s": 0.2, "post_hold_s": 0.3} if args.quick else {}
    common = dict(seed=args.seed, sensors=args.sensors, **holds)
    # one solve: the first environment's command serves the others
    setpoint_env = twin_env.load(args.scenario, **common)
    command = setpoint_env.task.command
    voltage_env = twin_env.load(command, action="voltage", **common)
    runs = {
        "random voltages": (voltage_env, twin_env.random_agent(voltage_env.action_spec(), args.seed)),
        "random set-points": (setpoint_env, twin_env.random_agent(setpoint_env.action_spec(), args.seed)),
        "PID (commanded set-points)": (setpoint_env, twin_env.pid_agent),
    }
    metrics, rows, results = {}, [], {}
    for name, (env, agent) in runs.items():
        r = twin_env.run_episode(env, agent)
        results[name] = r
        rec = r["record"]
        rms = float(((rec.theta - rec.signals["theta_cmd"]) ** 2).mean() ** 0.5)
        metrics[name] = {"return": r["return"], "steps": r["steps"], "charge_C": r["charge_C"], "charge_run_C": r["charge_run_C"],
                         "tracking_rms_rad": rms, "action": env.task.action}
        rows.append([name, r["return"], r["charge_C"], r["charge_run_C"], rms])
        print(f"{name:28s} return {r['return']:10.3f}   J = {r['charge_C']:7.3f} C over the trajectory, "
              f"{r['charge_run_C']:7.3f} C over the episode   tracking RMS {rms:.4f} rad")
    pid = results["PID (commanded set-points)"]["record"]
    size = (320, 240, 10) if args.quick else (640, 480, 30)
    video = render_video(pid, out / "pid_agent.mp4", setpoint_env.task.params, setpoint_env.task.obstacles, width=size[0], height=size[1],
                         fps=size[2], title=f"{command.name or 'scenario'}: PID agent in plir_twin.env",
                         note=f"J = {pid.charge_C:.2f} C ({args.sensors} sensors)")
    metrics["video"] = str(video)
    write_json_atomic(out / "metrics.json", metrics)
    report = f"""# Agents in the dm_control environment (plir_twin.env)

Scenario: {command.name or args.scenario} ({command.gripper} gripper), {args.sensors} sensors, seed {args.seed},
{setpoint_env.task.frames - 1} steps of 15 ms (the trajectory of {command.duration_s:.3f} s and the lab holds).
Reward per step: minus the charge of the step minus {setpoint_env.task.tracking_weight:g} C/(rad^2 s) times the
squared tracking error. J: the charge over the trajectory window (eq. 2.33), as `plir simulate` reports it.

{markdown_table(["agent", "return", "J [C]", "charge of the episode [C]", "tracking RMS [rad]"], rows)}

The PID agent's episode: `{video.name}`.
"""
    write_text_atomic(out / "report.md", report)
    return 0


if __name__ == "__main__":
    sys.exit(main())
