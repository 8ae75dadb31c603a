"""Addresses in a Twin's full model: which qpos, dofs, actuators, activations and sensors belong to which joint."""

from __future__ import annotations

import mujoco
import numpy as np

from plir_twin.model.mjcf import configuration
from plir_twin.model.twin import Twin


class Layout:
    """Addresses in the full model of one configuration (chain order). A joint without backlash (``backlash = 0``)
    has no backlash hinge: ``gap`` says which joints have one, ``back_q``/``back_v`` address those only."""

    def __init__(self, model: mujoco.MjModel, gripper: str):
        cfg = configuration(gripper)
        self.model = model
        self.joints = cfg.joints
        j = lambda n: model.joint(n)  # noqa: E731
        self.motor_q = np.array([j(f"{n}_motor").qposadr[0] for n in self.joints])
        self.motor_v = np.array([j(f"{n}_motor").dofadr[0] for n in self.joints])
        gaps = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, f"{n}_backlash") for n in self.joints]
        self.gap = np.array([g >= 0 for g in gaps])
        self.gap_joints = np.flatnonzero(self.gap)
        present = [g for g in gaps if g >= 0]
        self.back_q = np.array(model.jnt_qposadr[present], int)
        self.back_v = np.array(model.jnt_dofadr[present], int)
        self.half_gap = np.array(model.jnt_range[present, 1], float)
        self.line_q = j("line_rotation").qposadr[0]
        self.line_v = j("line_rotation").dofadr[0]
        acts = [model.actuator(n) for n in self.joints]
        self.ctrl = np.array([a.id for a in acts])
        self.current = np.array([a.actadr[0] + a.actnum[0] - 1 for a in acts])
        self.bristle = np.array([a.actadr[0] for a in acts])
        self.flank = np.array([model.sensor(f"{n}_flank").adr[0] for n, g in zip(self.joints, self.gap) if g], int)
        self.armature = np.array(model.dof_armature[self.motor_v], float)

    def link(self, q: np.ndarray) -> np.ndarray:
        """Link angles (..., 4) from qpos (..., nq): motor hinge plus backlash hinge where there is one."""
        out = q[..., self.motor_q]
        out[..., self.gap_joints] += q[..., self.back_q]
        return out

    def link_matrix(self, nq: int) -> np.ndarray:
        """(nq, 4): ``qpos @ link_matrix`` is :meth:`link`, as one product (the rollout's per-frame reading)."""
        select = np.zeros((nq, len(self.joints)))
        select[self.motor_q, np.arange(len(self.joints))] = 1.0
        select[self.back_q, self.gap_joints] = 1.0
        return select

    def link_velocity(self, v: np.ndarray) -> np.ndarray:
        out = v[..., self.motor_v]
        out[..., self.gap_joints] += v[..., self.back_v]
        return out

    def backlash(self, q: np.ndarray) -> np.ndarray:
        """Angles inside the gaps (..., 4); 0 where a joint has none."""
        out = np.zeros(q.shape[:-1] + (len(self.joints),))
        out[..., self.gap_joints] = q[..., self.back_q]
        return out

    def element(self, kind: str, index: int) -> tuple[str, str]:
        """The physical joint (or ``line_rotation``) a MuJoCo dof, qpos address or actuator (``kind``) belongs to,
        and which part of it: ("gripper", "motor hinge"), ("core", "backlash hinge"), ("rear_arm", "motor")."""
        m = self.model
        if kind == "actuator":
            return m.actuator(int(index)).name, "motor"
        jid = int(np.flatnonzero(m.jnt_qposadr <= index)[-1]) if kind == "qpos" else int(m.dof_jntid[int(index)])
        name = m.joint(jid).name
        for suffix, part in (("_motor", "motor hinge"), ("_backlash", "backlash hinge")):
            if name.endswith(suffix):
                return name.removesuffix(suffix), part
        return name, ""


def layout_of(twin: Twin) -> Layout:
    """The :class:`Layout` of a Twin's full model (its addresses, read once per Twin)."""
    return twin.part("layout", lambda: Layout(twin.full, twin.gripper))
