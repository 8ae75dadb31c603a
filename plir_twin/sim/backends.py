"""Where the closed loop's physics runs: one ``MjData`` (a Twin's, of this thread) or a ``mujoco.batch.Batch``.

Both give the rollout the same views (``qpos``, ``qvel``, ``act`` as (n, ...) arrays), the same control writes and the
same divergence checks, and each runs the frame loop (``run_frames``): the batch on (n, ...) arrays with the
:class:`~plir_twin.sim.controller.FrameController`, the single rollout on plain Python floats with its
:class:`~plir_twin.sim.controller.SingleController` (numpy's per-call cost on (1, 4) arrays was most of a frame's Python
time), with the same numbers bit for bit, so :func:`plir_twin.sim.closed_loop.simulate` and ``simulate_batch`` agree.
"""

from __future__ import annotations

import functools
import struct

import mujoco
import numpy as np
from mujoco import batch as mjbatch

from plir_twin.exceptions import SimulationError
from plir_twin.model.twin import FULL, Twin
from plir_twin.sim.control import ScalarPID, frame_hinges, frame_maker
from plir_twin.sim.controller import FrameController, SingleController
from plir_twin.sim.layout import Layout
from plir_twin.sim.watch import BAD_IDS as _BAD_IDS
from plir_twin.sim.watch import SINGLE_STATE_CHECK_FRAMES, STATE_CHECK_FRAMES, Watch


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
        numbers = self.data.warning.number  # a live view of every warning's counter
        self._numbers = numbers if len(numbers) == len(_BAD_IDS) and set(_BAD_IDS.tolist()) == set(range(len(numbers))) else None
        #: (live counters, zeros) as memoryviews where every warning is a divergence warning, else None: ``a != b`` is
        #: whether any counter is set, one C comparison (0.04 against 0.18 us for any(numbers.tolist()), thread CPU time)
        self._warn_views = None if self._numbers is None else (memoryview(numbers), memoryview(np.zeros(len(numbers), numbers.dtype)))

    @functools.cached_property
    def _warn(self) -> list:
        """The divergence warnings' statistics (made on first use: a diagnosis, or a MuJoCo with other warnings)."""
        return [self.data.warning[int(k)] for k in _BAD_IDS]

    def bad(self) -> bool:
        """Per-frame check: any of MuJoCo's warnings that mean divergence (it resets the state after some)."""
        if self._warn_views is not None:  # every warning MuJoCo has is one of them: one look at the counters
            live, zeros = self._warn_views
            return live != zeros
        return any(w.number for w in self._warn)

    def bad_rows(self) -> np.ndarray:
        return np.array([self.bad()])

    def warnings(self, i: int) -> list[tuple[int, int]]:
        """(warning, lastinfo) of the divergence warnings simulation ``i`` (0) raised, in _BAD_WARNINGS' order."""
        return [(int(k), int(w.lastinfo)) for k, w in zip(_BAD_IDS, self._warn) if w.number]

    def run_frames(self, layout: Layout, sc: SingleController, watch: Watch, rf, holding, nstep: int, select, rec) -> None:
        """The frames of its rollout (:func:`_single_frames`; ``select`` is the batch's link product, not needed here)."""
        _single_frames(self, layout, sc, watch, rf, holding, nstep, rec)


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

    def run_frames(self, layout: Layout, ctl: FrameController, watch: Watch, rf, holding, nstep: int, select, rec) -> None:
        """The frames of the batch (:func:`_batch_frames`)."""
        _batch_frames(self, layout, ctl, watch, rf, holding, nstep, select, rec)


def _batch_frames(backend: BatchBackend, layout: Layout, ctl: FrameController, watch: Watch, rf, holding, nstep: int, select, rec) -> None:
    """The frames of a batch on (n, ...) arrays (:func:`plir_twin.sim.closed_loop._frames`): fills ``rec`` (rec_q, rec_v, rec_act, rec_meas, rec_u)."""
    rec_q, rec_v, rec_act, rec_meas, rec_u = rec
    qpos, qvel, act, noisy, kphi = backend.qpos, backend.qvel, backend.act, ctl.noisy, ctl.kphi
    pid = ctl.pid if ctl.plain else None  # the frame's command is the PID's output alone: called directly, the same numbers
    bad, set_ctrl, step, last = backend.bad, backend.set_ctrl_product, backend.step, len(rf) - 1
    for k in range(len(rf)):
        rec_q[k], rec_v[k], rec_act[k] = qpos, qvel, act
        link = qpos @ select
        if k % STATE_CHECK_FRAMES == 0 or k == last:
            watch.check_states(k)
        if noisy:
            link = rec_meas[k] = ctl.measure(k, link)
        if k == last:
            break
        u = rec_u[k] = pid(rf[k] - link) if pid is not None else ctl.command(k, rf[k] - link, holding[k])
        set_ctrl(u, kphi)
        step(nstep)
        if bad():  # MuJoCo's divergence warnings (Watch.after_step looks again and acts)
            watch.after_step(k)


def _state_copies(data: mujoco.MjData, rec) -> list[tuple[memoryview, memoryview, int]]:
    """Per recorded field (qpos, qvel, act) a flat memoryview of its (K, 1, n) record, a memoryview of the ``MjData``'s
    field and n: ``dst[k * n:k * n + n] = src`` is ``rec[k] = field`` (the same doubles, a memcpy) at a third of numpy's
    per-call cost (0.31 against 0.75 us a frame for the three, thread CPU time, measured in the frame loop)."""
    out = []
    for dst, src in zip(rec[:3], (data.qpos, data.qvel, data.act)):
        if not (dst.flags.c_contiguous and dst.dtype == np.float64 and dst.shape[1:] == (1, src.size)):
            raise SimulationError(f"the single rollout records into (K, 1, {src.size}) float64 arrays, got {dst.dtype} {dst.shape}")
        out.append((memoryview(dst.reshape(-1)), memoryview(src), src.size))
    return out


def _link_pairs(layout: Layout, nq: int) -> list[tuple[int, int]]:
    """Per joint the qpos addresses (motor hinge, backlash hinge) whose sum is its link angle; ``nq`` (a 0.0 appended to
    the qpos list) for a joint without a backlash hinge."""
    back = dict(zip(layout.gap_joints.tolist(), layout.back_q.tolist()))
    return [(int(m), back.get(j, nq)) for j, m in enumerate(layout.motor_q.tolist())]


def _single_frames(backend: SingleBackend, layout: Layout, sc: SingleController, watch: Watch, rf, holding, nstep: int, rec) -> None:
    """The frames of one rollout on plain Python floats (:class:`~plir_twin.sim.controller.SingleController`): the
    numbers of :func:`_batch_frames` bit for bit. The link angle ``(0.0 + motor) + backlash`` is ``qpos @ select``'s sum
    (its zero terms change nothing, and its accumulator starts at +0.0), the error, PID and ``k_phi u`` the same float
    operations per joint; the controls are written as the doubles they are. A plain controller on ideal sensors (the
    PID alone on the true angles) runs :func:`_plain_frames`."""
    rec_meas, rec_u = rec[3:]
    model, data = backend.model, backend.data
    q_flat, pairs, kphi = data.qpos, _link_pairs(layout, data.qpos.size), sc.kphi
    write = functools.partial(struct.Struct(f"{data.ctrl.size}d").pack_into, memoryview(data.ctrl).cast("B"), 0)
    ref, last, us, meas = rf[:, 0].tolist(), len(rf) - 1, [], []
    bad = backend.bad
    if sc.plain and not sc.noisy:
        us = _plain_frames(backend, sc.pid, watch, ref, pairs, kphi, write, nstep, rec)
    else:
        hold, step = holding[:, 0].tolist(), mujoco.mj_step
        (dq, sq, nq), (dv, sv, nv), (da, sa, na) = _state_copies(data, rec)
        for k in range(len(rf)):
            dq[k * nq:k * nq + nq], dv[k * nv:k * nv + nv], da[k * na:k * na + na] = sq, sv, sa  # rec_q[k] = qpos ...
            if k % SINGLE_STATE_CHECK_FRAMES == 0 or k == last:
                watch.check_states(k)
            q = q_flat.tolist()
            q.append(0.0)  # the backlash of a joint without a hinge
            link = sc.measure(k, [(0.0 + q[m]) + q[b] for m, b in pairs])
            if sc.noisy:
                meas += link
            if k == last:
                break
            u = sc.command(k, [r - y for r, y in zip(ref[k], link)], hold[k])
            us += u
            write(*[a * b for a, b in zip(u, kphi)])
            step(model, data, nstep)
            if bad():  # MuJoCo's divergence warnings
                watch.after_step(k)
    _store_flat(rec_u, us)
    _store_flat(rec_meas, meas)


def _store_flat(dst: np.ndarray, values: list) -> None:
    """``dst[:n, 0] = values`` of a (K, 1, nj) float64 record from the frames' values one after another (n * nj floats):
    packed as doubles (the same numbers; a fifth of numpy's conversion of a list of per-frame lists: 14 against 72 us
    for the clamp's 320 frames of 4, thread CPU time under load)."""
    if values:
        if not dst.flags.c_contiguous:
            raise SimulationError(f"the single rollout records into C-contiguous arrays, got strides {dst.strides}")
        flat = dst.reshape(-1)  # a view of the C-contiguous record
        flat[: len(values)] = np.frombuffer(struct.pack(f"{len(values)}d", *values))


def _plain_frames(backend: SingleBackend, pid: ScalarPID, watch: Watch, ref: list, pairs, kphi, write, nstep: int, rec) -> list:
    """:func:`_single_frames`' frames for the PID alone on the true link angles: each frame's reading, PID and control
    write is one call of :meth:`~plir_twin.sim.control.ScalarPID.frame` (the operations of
    :meth:`~plir_twin.sim.control.ScalarPID.follow`, bit for bit); returns the commands, frame after frame in one list."""
    model, data, q_flat = backend.model, backend.data, backend.data.qpos
    views, step, last, us = backend._warn_views, mujoco.mj_step, len(ref) - 1, []
    live, zeros = views if views is not None else (None, None)
    hinged = [(m, None if b == q_flat.size else b) for m, b in pairs]
    hinges = frame_hinges(hinged)
    make = backend.twin.part(("pid_frame", hinges), lambda: frame_maker(hinges))  # compiled once per Twin
    frame, state = pid.frame(q_flat.tolist, write, hinged, kphi, make)
    (dq, sq, nq), (dv, sv, nv), (da, sa, na) = _state_copies(data, rec)
    every = SINGLE_STATE_CHECK_FRAMES
    for k in range(last):
        dq[k * nq:k * nq + nq], dv[k * nv:k * nv + nv], da[k * na:k * na + na] = sq, sv, sa  # rec_q[k] = qpos ...
        if k % every == 0:
            watch.check_states(k)
        us += frame(ref[k])
        step(model, data, nstep)
        if (live != zeros) if views is not None else backend.bad():  # MuJoCo's divergence warnings (SingleBackend.bad)
            watch.after_step(k)
    k = last
    dq[k * nq:k * nq + nq], dv[k * nv:k * nv + nv], da[k * na:k * na + na] = sq, sv, sa
    watch.check_states(last)
    pid.store(state())
    return us
