"""A dm_control environment of the twin: the robot at its 15 ms frame, for agents and learning.

::

    from plir_twin import env
    e = env.load("experiments/scenarios/clamp.toml")          # set-points through the on-board PID
    ts = e.reset()
    while not ts.last():
        ts = e.step(env.pid_agent(ts))                          # the commanded angles: plir simulate, bit for bit

:func:`load` returns a :class:`dm_control.rl.control.Environment` (a :class:`dm_env.Environment`) made of a
:class:`Physics` (a :class:`dm_control.mujoco.Physics` of the full twin) and a :class:`Manoeuvre` task
(a :class:`dm_control.rl.control.Task`). See :mod:`plir_twin.env.twin` for the actions, observations,
reward and episodes.
"""

from __future__ import annotations

from plir_twin.env.agents import pid_agent, random_agent, run_episode
from plir_twin.env.twin import ACTIONS, SENSORS, Manoeuvre, Physics, env_model, load

__all__ = ["ACTIONS", "SENSORS", "Manoeuvre", "Physics", "env_model", "load", "pid_agent", "random_agent", "run_episode"]
