"""``plir view RECORD.npz|SCENARIO``: a record replayed in real time in MuJoCo's interactive viewer.

A record (``record.npz`` from ``plir solve/simulate/optimise --out``) is played as it is; a scenario is solved
and simulated on the closed-loop twin first (its lab holds included), as ``plir simulate`` does. The viewer opens
on the scene's ``side`` camera (the line horizontal, the robot hanging below it; see :mod:`plir_twin.viz.replay`
for why not the free camera) and plays the record's 15 ms frames in real time, from the start again until the
window is closed (``--once``: one pass). Without a display (neither ``DISPLAY`` nor ``WAYLAND_DISPLAY``, or one
GLFW cannot open) it is a :class:`~plir_twin.exceptions.RenderError`: exit 2 and one line.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

from plir_twin.exceptions import RenderError, UsageError

_GLFW_PROBE = "import glfw, sys; ok = glfw.init(); glfw.terminate(); sys.exit(0 if ok else 1)"
_NO_DISPLAY = "plir view needs a display ({why}); 'plir render RECORD.npz' makes an off-screen video instead"


def check_display() -> None:
    """Refuse to start without a display: the viewer's window would never open (and its thread would hang)."""
    if not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        raise RenderError(_NO_DISPLAY.format(why="neither DISPLAY nor WAYLAND_DISPLAY is set"))
    proc = subprocess.run([sys.executable, "-c", _GLFW_PROBE], capture_output=True, text=True, timeout=60)
    if proc.returncode != 0:
        where = os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")
        raise RenderError(_NO_DISPLAY.format(why=f"GLFW cannot open the display {where!r}"))


def load_replay(source: str, params, seed: int = 0):
    """The record to play and its obstacles: a saved record as it is, or a scenario solved and simulated (closed loop).
    Raises :class:`~plir_twin.exceptions.RecordError` for a ``.npz`` that is not a record (TrajectoryRecord.load)."""
    from plir_twin.scenario import load as load_scenario

    path = Path(source)
    if path.suffix.lower() == ".npz":
        from plir_twin.sim.record import TrajectoryRecord

        return TrajectoryRecord.load(path), ()  # a file that is not a record is its RecordError, naming the file
    from plir_twin.sim.closed_loop import Options, simulate
    from plir_twin.sim.solver import solve

    scenario = load_scenario(path)
    if scenario.avoidance.mode != "off":
        raise UsageError(f"{source}: a scenario with [avoidance] mode = {scenario.avoidance.mode!r}: plan it with plir avoid, "
                         "or view a record saved with plir simulate --out")
    command = solve(scenario, params)
    return simulate(command.command, params, Options(seed=seed)), tuple(scenario.obstacles)


def run(source: str, params, camera: str = "side", loop: bool = True, speed: float = 1.0, scenario: str | None = None) -> int:
    """Open the viewer and play; returns the number of frames shown once the window is closed (or the pass is over)."""
    check_display()
    record, obstacles = load_replay(source, params)
    if scenario:
        from plir_twin.scenario import load as load_scenario

        obstacles = tuple(load_scenario(scenario).obstacles)
    import mujoco

    from plir_twin.viz.replay import Playback, aim, record_qpos, replay, scene_model

    model = scene_model(record, params, obstacles)
    playback = Playback(record.time_s, record_qpos(record, model), loop=loop, speed=speed)
    data = mujoco.MjData(model)
    try:
        import mujoco.viewer

        handle = mujoco.viewer.launch_passive(model, data, show_left_ui=False, show_right_ui=False)  # Tab, Shift+Tab show them
    except Exception as exc:  # noqa: BLE001 - GLFW or the viewer refusing, in whatever form: one line
        first = (str(exc).strip().splitlines() or [""])[0]
        raise RenderError(f"plir view: the viewer did not open ({exc.__class__.__name__}{': ' + first if first else ''})") from None
    try:
        lookat = record.ee_path.mean(axis=0) if record.parts is not None else (0.0, 0.0, 0.3)
        with handle.lock():
            aim(handle, model, camera, lookat)
        return replay(handle, model, data, playback, record.gripper)
    finally:
        handle.close()
