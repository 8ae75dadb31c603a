"""Real-time replay of a record in MuJoCo's interactive viewer (``plir view``), its logic testable without a display.

The record's frames (15 ms apart for every model's record) pose the full twin's scene: the record's own ``qpos``
for a closed-loop record, else motor hinges = the angles (:func:`record_qpos`). :class:`Playback` says which frame
belongs to a moment of wall-clock time (looping or once), and :func:`replay` sets that frame's ``qpos`` in a
viewer's data, syncs it and sleeps until the next frame is due, until the viewer's window is closed.

The camera: the line frame has x up (gravity -x) and z along the line, and MuJoCo's free camera keeps world z up on
screen whatever its azimuth and elevation (its up vector is in the plane of z and the view direction), so no free
camera shows the line horizontal with the robot hanging below it. The viewer is put on the scene's fixed cameras
(``side``: image right along the line, image up = x), as the off-screen videos are; the free camera's
lookat/distance are set on the robot too, for a user who switches to it (Esc).
"""

from __future__ import annotations

import time
from contextlib import nullcontext
from dataclasses import dataclass
from typing import Callable

import numpy as np

#: The scene's fixed cameras (plir_twin.model.mjcf), as plir render names them.
CAMERAS = ("side", "oblique", "follow", "top")


def scene_model(record, params=None, obstacles=(), jumper=None):
    """The full twin's scene (line, floor, lights, cameras) in the record's configuration, with the obstacle boxes
    and, when given, a scenario's jumper (the pistol grip and the cable, drawn only)."""
    from plir_twin.model.mjcf import add_jumper, add_obstacle
    from plir_twin.model.twin import as_twin

    spec = as_twin(params, record.gripper).spec()  # a scene spec to add the obstacles to (``params``: a Twin or Params)
    for k, box in enumerate(obstacles):
        add_obstacle(spec, f"obstacle_{k}_{box.name}".replace(" ", "_"), box.lo, box.hi)
    if jumper is not None:
        add_jumper(spec, jumper.grip, jumper.cable, jumper.radius)
    return spec.compile()


def record_qpos(record, model) -> np.ndarray:
    """(frames, nq): the record's own ``qpos`` (a closed-loop record), else line rotation and motor hinges = its angles."""
    if "qpos" in record.signals and record.signals["qpos"].shape[1] == model.nq:
        return np.asarray(record.signals["qpos"], float)
    q = np.zeros((len(record.time_s), model.nq))
    if record.theta0 is not None:
        q[:, model.joint("line_rotation").qposadr[0]] = record.theta0
    for j, name in enumerate(record.joints):
        q[:, model.joint(f"{name}_motor").qposadr[0]] = record.theta[:, j]
    return q


@dataclass
class Playback:
    """Which of a record's frames to show at a moment of playback: frame k from ``time_s[k]`` to the next frame's
    time (the last for one frame period), at ``speed`` times real time, from the start again if ``loop``."""

    time_s: np.ndarray
    qpos: np.ndarray
    loop: bool = True
    speed: float = 1.0

    def __post_init__(self):
        self.time_s = np.asarray(self.time_s, float) - float(self.time_s[0])
        if len(self.time_s) != len(self.qpos) or not len(self.time_s):
            raise ValueError("a playback needs one qpos per frame time, and at least one frame")
        self.frame_s = float(np.median(np.diff(self.time_s))) if len(self.time_s) > 1 else 0.015

    @property
    def period_s(self) -> float:
        """Wall-clock seconds of one pass through the record."""
        return (float(self.time_s[-1]) + self.frame_s) / self.speed

    def index_at(self, elapsed_s: float) -> int | None:
        """The frame to show ``elapsed_s`` wall-clock seconds after the playback started; None once a single pass is over."""
        t = max(elapsed_s, 0.0) * self.speed
        if self.loop:
            t = t % (float(self.time_s[-1]) + self.frame_s)
        elif t >= float(self.time_s[-1]) + self.frame_s:
            return None
        return int(np.searchsorted(self.time_s, t + 1e-12, side="right")) - 1

    def next_change_s(self, elapsed_s: float) -> float:
        """Wall-clock seconds from ``elapsed_s`` until the next frame is due (at least 1 ms)."""
        t = max(elapsed_s, 0.0) * self.speed
        period = float(self.time_s[-1]) + self.frame_s
        base = (t // period) * period if self.loop else 0.0
        t_in = t - base
        i = int(np.searchsorted(self.time_s, t_in + 1e-12, side="right"))
        due = base + (self.time_s[i] if i < len(self.time_s) else period)
        return max((due - t) / self.speed, 1e-3)


def pose(model, data, qpos, gripper: str) -> None:
    """Set one frame's ``qpos`` and the poses drawn from it (kinematics, cameras and lights, the upright detached gripper)."""
    import mujoco

    from plir_twin.model.mjcf import upright_detached_gripper

    data.qpos[:] = qpos
    data.qvel[:] = 0.0
    mujoco.mj_kinematics(model, data)
    mujoco.mj_comPos(model, data)
    mujoco.mj_camlight(model, data)
    upright_detached_gripper(model, data, gripper)


def aim(viewer, model, camera: str, lookat) -> None:
    """Put the viewer on the scene's fixed camera ``camera`` (the line horizontal, x up); the free camera looks at ``lookat``."""
    import mujoco

    cam = viewer.cam
    cam.lookat[:] = lookat
    cam.distance, cam.azimuth, cam.elevation = 1.6, 90.0, -20.0
    cam.type = mujoco.mjtCamera.mjCAMERA_FIXED
    cam.fixedcamid = model.camera(camera).id


def replay(viewer, model, data, playback: Playback, gripper: str, clock: Callable[[], float] = time.monotonic,
           sleep: Callable[[float], None] = time.sleep) -> int:
    """Show ``playback`` in ``viewer`` (a :func:`mujoco.viewer.launch_passive` handle, or anything with
    ``is_running()``, ``sync()`` and optionally ``lock()``) in real time until its window is closed (or the pass is
    over, without ``loop``); returns the number of frames synced. Frames the clock has passed are skipped, not queued."""
    start = clock()
    shown, last = 0, None
    while viewer.is_running():
        elapsed = clock() - start
        i = playback.index_at(elapsed)
        if i is None:
            break
        if i != last:
            with viewer.lock() if hasattr(viewer, "lock") else nullcontext():
                pose(model, data, playback.qpos[i], gripper)
            viewer.sync()
            shown, last = shown + 1, i
        sleep(playback.next_change_s(clock() - start))
    return shown
