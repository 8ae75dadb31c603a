"""Two reference agents for :mod:`plir_twin.env` and a loop that runs one through an episode.

An agent is any callable ``agent(timestep) -> action``.
"""

from __future__ import annotations

import numpy as np


def pid_agent(timestep) -> np.ndarray:
    """The dissertation's controller: send the scenario's commanded angles as the set-points
    (``action="setpoint"``); the on-board prefilter and PID of the environment do the rest, as
    :func:`plir_twin.sim.closed_loop.simulate`."""
    return np.array(timestep.observation["commanded_angles"], np.float64)


def random_agent(action_spec, seed: int = 0):
    """Uniformly random actions within ``action_spec``'s bounds, from its own generator."""
    rng = np.random.default_rng(seed)
    lo, hi = np.asarray(action_spec.minimum, float), np.asarray(action_spec.maximum, float)
    shape = action_spec.shape

    def agent(timestep) -> np.ndarray:
        return rng.uniform(lo, hi, shape)

    return agent


def run_episode(env, agent) -> dict:
    """One episode from ``reset`` to its last step: ``return`` (sum of rewards), ``steps``, ``charge_C``
    (J over the trajectory window), ``charge_run_C`` (the whole protocol's) and the ``record``
    (:meth:`plir_twin.env.Manoeuvre.episode_record`)."""
    ts = env.reset()
    total, steps = 0.0, 0
    while not ts.last():
        ts = env.step(agent(ts))
        total += float(ts.reward)
        steps += 1
    record = env.task.episode_record(env.physics)
    return {"return": total, "steps": steps, "charge_C": record.charge_C, "charge_run_C": record.closed_loop.charge_run_C, "record": record}
