"""Where the closed loop's physics runs: one ``MjData`` (a Twin's, of this thread) or a ``mujoco.batch.Batch``.

Both give the rollout the same views (``qpos``, ``qvel``, ``act`` as (n, ...) arrays), the same control writes and the
same divergence checks, so :func:`plir_twin.sim.closed_loop.simulate` and ``simulate_batch`` run one loop.
"""

from __future__ import annotations

import functools

import mujoco
import numpy as np
from mujoco import batch as mjbatch

from plir_twin.exceptions import SimulationError
from plir_twin.model.twin import FULL, Twin
from plir_twin.sim.watch import BAD_IDS as _BAD_IDS


class SingleBackend:
    def __init__(self, twin: Twin, state):
        self.twin = twin
        self.model = model = twin.full
        self.data = twin.data(FULL)  # this thread's: two threads never share it
        mujoco.mj_resetData(model, self.data)  # also clears the warning counters
        mujoco.mj_setState(model, self.data, state, mujoco.mjtState.mjSTATE_INTEGRATION)
        self.qpos = self.data.qpos[None, :]
        self.qvel = self.data.qvel[None, :]
        self.act = self.data.act[None, :]
        self._ctrl = self.data.ctrl
        self._ctrl_row = self.data.ctrl[None, :]
        numbers = self.data.warning.number  # a live view of every warning's counter
        self._numbers = numbers if len(numbers) == len(_BAD_IDS) and set(_BAD_IDS.tolist()) == set(range(len(numbers))) else None

    @functools.cached_property
    def _warn(self) -> list:
        """The divergence warnings' statistics (made on first use: a diagnosis, or a MuJoCo with other warnings)."""
        return [self.data.warning[int(k)] for k in _BAD_IDS]

    def set_ctrl(self, u):
        self._ctrl[:] = u[0]

    def set_ctrl_product(self, u, scale):
        """The controls ``u * scale``, written in place (the same numbers as ``set_ctrl(u * scale)``)."""
        np.multiply(u, scale, out=self._ctrl_row)

    def step(self, nstep):
        mujoco.mj_step(self.model, self.data, nstep=nstep)

    def bad(self) -> bool:
        """Per-frame check: any of MuJoCo's warnings that mean divergence (it resets the state after some)."""
        if self._numbers is not None:  # every warning MuJoCo has is one of them: one look at the counters
            return any(self._numbers.tolist())  # (a third of np.count_nonzero's time on the 7 counters)
        return any(w.number for w in self._warn)

    def bad_rows(self) -> np.ndarray:
        return np.array([self.bad()])

    def warnings(self, i: int) -> list[tuple[int, int]]:
        """(warning, lastinfo) of the divergence warnings simulation ``i`` (0) raised, in _BAD_WARNINGS' order."""
        return [(int(k), int(w.lastinfo)) for k, w in zip(_BAD_IDS, self._warn) if w.number]


class BatchBackend:
    def __init__(self, model, models, states, nthread):
        n = len(models)
        self.batch = mjbatch.Batch(model, nsim=n, nthread=nthread)
        self._expand(model, models)
        self.batch.state[:] = np.stack(states)
        self.qpos = self.batch.bind("qpos")
        self.qvel = self.batch.bind("qvel")
        self.act = self.batch.bind("act")
        self._ctrl = self.batch.bind("ctrl")

    def _expand(self, base, models):
        if all(m is base for m in models):
            return
        for name in mjbatch.MODEL_FIELDS:
            if name.startswith("opt."):
                vals = [np.asarray(getattr(m.opt, name[4:])) for m in models]
                ref = np.asarray(getattr(base.opt, name[4:]))
            else:
                if not hasattr(base, name):
                    continue
                vals = [np.asarray(getattr(m, name)) for m in models]
                ref = np.asarray(getattr(base, name))
            if any(v.shape != ref.shape for v in vals):
                raise SimulationError(f"batch: parameter sets change the size of model field {name}; run them separately")
            if all(np.array_equal(v, ref) for v in vals):
                continue
            arr = self.batch.expand(name)
            for i, v in enumerate(vals):
                arr[i] = v

    def set_ctrl(self, u):
        self._ctrl[:] = u

    def set_ctrl_product(self, u, scale):
        self._ctrl[:] = u * scale

    def step(self, nstep):
        try:
            self.batch.step(nstep=nstep)
        except mjbatch.SimulationError as exc:  # pragma: no cover - depends on MuJoCo internals
            raise SimulationError(f"MuJoCo reported an error in simulations {exc.ids}") from None

    def bad_rows(self) -> np.ndarray:
        return self.batch.warning[:, _BAD_IDS, 1].any(axis=1)

    def bad(self) -> bool:
        return bool(self.batch.warning[:, _BAD_IDS, 1].any())

    def warnings(self, i: int) -> list[tuple[int, int]]:
        w = self.batch.warning[i]
        return [(int(k), int(w[k, 0])) for k in _BAD_IDS if w[k, 1]]
