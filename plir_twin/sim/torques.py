"""The torques a closed-loop record reports: the gear mesh's, averaged over each frame and at the frame instants.

Section 2.3.4.1's torque limits are the gearboxes' ratings, so the limit is checked on the torque through the gear mesh
(:func:`frame_mean_torques`), not on the motor's electromagnetic torque k_phi r i (which also pays for the motor's own
friction and rotor inertia). Both are computed on the state the rollout recorded, in a Twin's batches (one forward
pass per frame, no stepping).
"""

from __future__ import annotations

import copy
import os

import mujoco
import numpy as np
from mujoco import batch as mjbatch

from plir_twin.exceptions import SimulationError
from plir_twin.model.actuator import link_friction_torque
from plir_twin.model.twin import FULL, GRAVCOMP, Twin
from plir_twin.sim.layout import Layout

#: threads of the record's batched forward passes (:func:`frame_mean_torques`, :func:`mesh_torques`): each state is
#: computed on its own, so the thread count changes the wall time only; two where the machine has two cores free
POST_THREADS = min(2, len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1))
#: ... and only for records of at least this many frames (15 s at 15 ms frames). Measured on the 2-core machine under
#: load (the gravity-compensated model at mjSTAGE_VEL, 40 repeats): 320 states 0.88 / 0.95 ms (min, one / two threads),
#: medians 0.92 / 1.22 ms; 4000 states 42 / 22 ms. A short record's forward pass is less than a millisecond, and a second
#: thread's dispatch and its wait for a busy core cost more than it saves.
POST_THREAD_MIN_STATES = 1000


def frame_gradient(f: np.ndarray, h: float) -> np.ndarray:
    """``np.gradient(f, h, axis=0)`` of samples ``f`` (K >= 2, ...) at a uniform step ``h`` (s): central differences
    inside, one-sided at the ends, the same float operations as numpy's (bit for bit) without its argument handling."""
    f = np.asarray(f, float)
    if len(f) < 2:
        raise ValueError("frame_gradient needs at least 2 samples")
    out = np.empty_like(f)
    out[1:-1] = (f[2:] - f[:-2]) / (2.0 * h)
    out[0] = (f[1] - f[0]) / h
    out[-1] = (f[-1] - f[-2]) / h
    return out


def _twin_batch(twin: Twin, variant, K: int, fields: tuple[str, ...], model=None):
    """The Twin's ``mujoco.batch.Batch`` of K copies of ``variant`` (or of ``model``, a form of it: :func:`_unconstrained`)
    (:data:`POST_THREADS` threads from :data:`POST_THREAD_MIN_STATES` states, else one) and its bound ``fields``, kept by
    the Twin per thread and record length."""
    def make():
        m = twin.model(variant) if model is None else model
        b = mjbatch.Batch(m, nsim=K, nthread=POST_THREADS if K >= POST_THREAD_MIN_STATES else 1)
        return (b, *(b.bind(f) for f in fields))
    return twin.local_lru((("batch", variant, fields), K), make)


def _build_dense_index(model) -> np.ndarray:
    d = mujoco.MjData(model)
    d.M[:] = np.arange(1, model.nM + 1, dtype=float)  # each sparse entry marked by its index + 1
    dense = np.zeros((model.nv, model.nv))
    mujoco.mj_fullM(model, d, dense)
    if (dense == 0).any():
        raise SimulationError("the rigid model's mass matrix is not dense (expected a serial chain)")
    return dense.astype(int) - 1


def _dense_index(twin: Twin) -> np.ndarray:
    """(nv, nv) indices into ``M`` (MuJoCo's sparse inertia, ``nM`` entries) of the rigid gravity-compensated
    model's dense mass matrix's entries (kept by the Twin)."""
    return twin.part("dense_index", lambda: _build_dense_index(twin.gravcomp))


def _unconstrained(twin: Twin) -> mujoco.MjModel:
    """A copy of the rigid gravity-compensated model with its constraints disabled (``mjDSBL_CONSTRAINT``), kept by the
    Twin: its position and velocity stages give the same mass matrix, bias and gravity-compensation forces and positions
    bit for bit (the constraints only add rows of ``efc_*``, which the torque check does not read; tests/test_frame_loop.py),
    without MuJoCo's constraint stage at each of its states: 0.81 against 0.85 ms for the clamp's 321 (thread CPU time)."""
    def make():
        m = copy.copy(twin.gravcomp)
        m.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONSTRAINT)
        return m
    return twin.part("gravcomp_unconstrained", make)


def _static_batch(twin: Twin, K: int):
    """The rigid gravity-compensated model's batch for :func:`frame_mean_torques` (its unconstrained copy)."""
    return _twin_batch(twin, GRAVCOMP, K, ("qpos", "qvel", "M", "qfrc_bias", "qfrc_gravcomp", "xanchor", "site_xpos"), _unconstrained(twin))


def frame_mean_torques(twin: Twin, layout: Layout, theta0, link, T: float, link_friction) -> tuple:
    """The torque through each gear mesh averaged over the frames, its gravity part and the part positions.

    ``tau`` (K, 4) N m is the link side's rigid-body load along the simulated motion (``mj_inverse`` of the rigid
    model on the simulated line rotation and link angles, velocities and accelerations, the latter the mean over
    the two frames either side, np.gradient of the recorded velocities) plus the output bearing's Coulomb
    friction (``link_friction``) against the link's motion. By the link side's equation of motion this is the
    mesh torque of :func:`mesh_torques` averaged over the frames: a flank impact of a few milliseconds counts as
    its impulse over the frame instead of as the instantaneous contact force a 15 ms sample happens to catch
    (which made neighbouring interval times 0.1 s apart differ by a torque ratio of 0.55 against 4.3 on
    trajectory 1). It is what the ID model's torque is on the commanded path (Section 2.2.1), so the two
    models' torque limits are checked on the same quantity. Returns ``(tau, tau_static, parts)``;
    ``tau_static`` is the gravity torque at the simulated pose, ``parts`` (K, 6, 3) the joint anchors and the
    detached gripper's centre.
    """
    m = twin.gravcomp
    K = len(link)
    qpos = np.empty((K, 1 + link.shape[1]))  # np.column_stack([theta0, link])
    qpos[:, 0], qpos[:, 1:] = theta0, link
    qvel = frame_gradient(qpos, T) if K > 1 else np.zeros_like(qpos)
    qacc = frame_gradient(qvel, T) if K > 1 else np.zeros_like(qpos)
    b, bq, bv, bM, bias, grav, bx, bs = _static_batch(twin, K)
    bq[:], bv[:] = qpos, qvel
    b.forward(stage=mujoco.mjtStage.mjSTAGE_VEL)  # the mass matrix and C(q, v) q' + gravity, per frame at once
    M = bM[:, _dense_index(twin)]  # (K, nv, nv)
    full = np.einsum("kij,kj->ki", M, qacc) + bias  # M q'' + c + g: the inverse dynamics without the gravity compensation
    tau = np.array(full[:, 1:])
    tau_static = np.array(grav[:, 1:])
    joints, site_id = twin.part(("part_ids", tuple(layout.joints)), lambda: _part_ids(m, layout.joints, twin.config.ee_site))
    parts = np.zeros((K, 6, 3))
    parts[:, 1:5] = bx[:, joints]
    parts[:, 5] = bs[:, site_id]
    tau += link_friction_torque(link_friction, qvel[:, 1:])  # the output bearing (plir_twin.model.actuator)
    return tau, tau_static, parts


def _part_ids(model, joints, site: str) -> tuple:
    """The joints' ids in ``model`` (a slice where they are consecutive: the chain's, a basic index instead of a gather)
    and the detached gripper's site id."""
    ids = [model.joint(n).id for n in joints]
    consecutive = ids == list(range(ids[0], ids[0] + len(ids)))
    return (slice(ids[0], ids[0] + len(ids)) if consecutive else np.array(ids)), model.site(site).id


def _mesh_batch(twin: Twin, K: int):
    """The full model's batch with the fields :func:`mesh_torques` reads and writes."""
    return _twin_batch(twin, FULL, K, ("qpos", "qvel", "act", "ctrl", "sensordata", "qfrc_passive", "qfrc_actuator", "qacc"))


def mesh_torques(twin: Twin, layout: Layout, qpos, qvel, act, ctrl) -> np.ndarray:
    """The torque transmitted at each joint's gear mesh, (K, 4) N m, at K states of the full model.

    (A rigid gear, ``backlash = 0``, has no backlash hinge: there the mesh passes the motor hinge's actuator and
    passive forces less what the rotor's inertia takes.) In the two-hinge backlash pattern the backlash hinge is the gear mesh: what it passes from the motor
    side (rotor, motor friction, gear train) to the link is the contact force of the flank the teeth
    touch (the limit constraint of ``NAME_backlash``, sensor ``NAME_flank``) plus the gap's damping
    (``backlash_damping``, ``qfrc_passive`` of that hinge). Its equation of motion says the same: the
    link's rigid-body load torque equals this mesh torque plus the output bearing's friction
    (``link_friction``, the tendon's frictionloss). It leaves out what the motor's electromagnetic torque
    k_phi r i spends before the gears: the rotor's inertia and the motor-side viscous, Coulomb and static
    friction (Table A.1: 0.04 N m static, 0.0171 N m Coulomb at the motor, about 19.5 and 8.3 N m through
    488:1). Sign: the torque on the link, as the ID model's joint torque.

    One forward pass per state in a batch (no stepping): each state is loaded with the controls the rollout
    applied from it, because the dcmotor's force at a state depends on its input.
    """
    b, bq, bv, ba, bc, bs, bp, bu, bacc = _mesh_batch(twin, len(qpos))
    bq[:], bv[:], ba[:], bc[:] = qpos, qvel, act, ctrl
    b.forward()
    out = np.empty((len(qpos), len(layout.joints)))
    gap = qpos[:, layout.back_q]
    side = np.where(gap < 0.0, 1.0, -1.0)  # the lower flank pushes the link forward, the upper one back
    out[:, layout.gap_joints] = side * bs[:, layout.flank] + bp[:, layout.back_v]
    rigid = np.flatnonzero(~layout.gap)  # backlash = 0, a rigid gear: the motor side less the rotor's inertia
    if rigid.size:
        v = layout.motor_v[rigid]
        out[:, rigid] = bu[:, v] + bp[:, v] - layout.armature[rigid] * bacc[:, v]
    return out
