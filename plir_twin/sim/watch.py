"""The closed loop's instability checks: MuJoCo's divergence warnings and states that no robot reaches.

A rollout that goes unstable is stopped (or, in an ensemble, flagged) with a message naming the time window, the
joint and what went wrong, instead of returning a record of garbage.
"""

from __future__ import annotations

import contextlib

import mujoco
import numpy as np

from plir_twin.exceptions import SimulationError
from plir_twin.params import Params
from plir_twin.sim.layout import Layout

_W = mujoco.mjtWarning
#: MuJoCo's warnings that mean the simulation is no longer trustworthy, in the order a diagnosis prefers them
#: (MuJoCo resets the state after a bad position, velocity or acceleration, so the record is garbage from
#: there), with what each says of its ``lastinfo``: every warning MuJoCo 4.0.1 has.
BAD_WARNINGS = {
    int(_W.mjWARN_BADQACC): ("Nan, Inf or huge acceleration", "dof"),
    int(_W.mjWARN_BADQVEL): ("Nan, Inf or huge velocity", "dof"),
    int(_W.mjWARN_BADQPOS): ("Nan, Inf or huge position", "qpos"),
    int(_W.mjWARN_BADCTRL): ("Nan, Inf or huge control", "actuator"),
    int(_W.mjWARN_CNSTRFULL): ("constraint buffer full", None),
    int(_W.mjWARN_CONTACTFULL): ("contact buffer full", None),
    int(_W.mjWARN_INERTIA): ("invalid inertia", None),
}
BAD_IDS = np.array(list(BAD_WARNINGS))
#: A link farther than this outside the range its command spans has diverged: no joint of the robot turns that far.
ANGLE_MARGIN_RAD = 3.0
#: An armature current beyond this many times the stall current V_max/R has diverged (the driver clamps the voltage
#: at V_max, so a back-driven motor draws at most about twice it).
CURRENT_FACTOR = 5.0


#: recorded states are checked in blocks of this many frames (and always before a MuJoCo warning is acted on, so the
#: first bad frame and its message do not depend on it): the per-call cost of the vectorised check, not its per-frame
#: work, dominates in the rollout loop (1.5 s of simulated time per block)
STATE_CHECK_FRAMES = 100
#: ... and in blocks of this many in a single rollout's loop (plir_twin.sim.closed_loop._single_loop; 15 s of simulated
#: time): there the block's check (about 0.1 ms a call, whatever its length) is a tenth of the loop's Python time at 100
#: frames a block. Only how soon a rollout that diverges without a MuJoCo warning stops depends on it, not its message.
SINGLE_STATE_CHECK_FRAMES = 1000


def joint_bounds(params: Params, joints: tuple[str, ...]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per joint of ``joints`` (read-only (joints,) arrays of one parameter set; a single rollout's Twin keeps them): the
    range ``range_min``, ``range_max`` (rad) and the stall current ``supply_voltage / resistance`` V_max/R (A)."""
    out = tuple(np.array([params[f"{j}.{key}"] for j in joints]) for key in ("range_min", "range_max"))
    out += (np.array([params[f"{j}.supply_voltage"] / params[f"{j}.resistance"] for j in joints]),)
    for a in out:
        a.flags.writeable = False
    return out


class Watch:
    """The instability checks of a batch: MuJoCo's divergence warnings after every frame's steps, and in the
    state each step reaches (checked on the recorded frames, a few at a time, and always before a warning is
    acted on, so the first bad frame is found) a value that is not finite, a link more than ANGLE_MARGIN_RAD
    outside the range its command spans, or an armature current beyond CURRENT_FACTOR x the stall current."""

    def __init__(self, backend, layout: Layout, r: np.ndarray, params_list: list[Params], t: np.ndarray, records, unstable: str,
                 bounds: list | None = None):
        """``r``: the commanded angles (K, n, 4); ``t`` the frame times; ``records``: the (rec_q, rec_v, rec_act) arrays
        the rollout fills; ``unstable``: "raise" (the first bad rollout stops all) or "flag" (it is marked in
        ``flagged``); ``bounds``: each parameter set's :func:`joint_bounds` where the caller has them."""
        self.backend, self.layout = backend, layout
        self.t, self.records, self.unstable = t, records, unstable
        self.flagged = np.zeros(r.shape[1], bool)
        self.checked = 0  # the recorded states of frames 1..checked have been checked
        self.lo = r.min(axis=0) - ANGLE_MARGIN_RAD  # (n, 4)
        self.hi = r.max(axis=0) + ANGLE_MARGIN_RAD
        bounds = [joint_bounds(p, tuple(layout.joints)) for p in params_list] if bounds is None else bounds
        stall = np.array([b[2] for b in bounds])  # (n, 4) V_max/R
        self.stall = stall
        self.imax = CURRENT_FACTOR * stall

    def bad_step(self, k: int, bad: np.ndarray, warned: bool) -> None:
        """The step from frame k to k + 1 went bad in the simulations ``bad``: raise, or flag them."""
        new = bad & ~self.flagged
        if self.unstable != "flag" and new.any():
            raise self.error(int(np.flatnonzero(new)[0]), k, self.t, *self.records, warned)
        self.flagged[new] = True

    def check_states(self, upto: int) -> None:
        """Check the recorded states of frames checked + 1 .. upto; the first bad one of each simulation counts."""
        if upto <= self.checked:
            return
        sl = slice(self.checked + 1, upto + 1)
        rec_q, rec_v, rec_act = self.records
        bad = self.state_bad(rec_q[sl], rec_v[sl], rec_act[sl])  # (frames, n)
        for f in np.flatnonzero(bad.any(axis=1)):
            self.bad_step(self.checked + int(f), bad[f], warned=False)  # frame checked + 1 + f came from step checked + f
        self.checked = upto

    def after_step(self, k: int) -> None:
        """After frame k's steps: MuJoCo's divergence warnings (the recorded states before them checked first)."""
        if self.backend.bad():
            warned = self.backend.bad_rows() & ~self.flagged
            if warned.any():
                self.check_states(k)
                self.bad_step(k, warned, warned=True)

    def state_bad(self, q, v, act) -> np.ndarray:
        """(frames, n) states (frames, n, ...) that are absurd."""
        link = self.layout.link(q)
        total = q.sum(axis=-1) + v.sum(axis=-1) + act.sum(axis=-1)  # not finite if any value is (or is huge)
        bad = ~np.isfinite(total)
        bad |= ((link < self.lo) | (link > self.hi)).any(axis=-1)
        bad |= (np.abs(act[..., self.layout.current]) > self.imax).any(axis=-1)
        return bad

    def error(self, i: int, k: int, t, rec_q, rec_v, rec_act, warned: bool) -> SimulationError:
        """The message for simulation ``i`` whose step from frame k to k + 1 went bad."""
        L = self.layout
        if warned:  # MuJoCo names the element; the state after the step has been reset and says nothing
            vel = L.link_velocity(rec_v[k, i])
            fastest = int(np.argmax(np.where(np.isfinite(vel), np.abs(vel), np.inf)))
            warnings = self.backend.warnings(i)
            w, info = warnings[0] if warnings else (None, 0)
            text, kind = BAD_WARNINGS[w] if w is not None else ("a divergence warning", None)
            if kind is None:  # a warning that names no element: the fastest link at the last good frame
                what = f"joint '{L.joints[fastest]}' (MuJoCo: {text}; the fastest link)"
                speed = abs(vel[fastest])
            else:
                joint, part = L.element(kind, info)
                name = "the line rotation" if joint == "line_rotation" else f"joint '{joint}'"
                what = f"{name} (MuJoCo: {text}{f' of its {part}' if part else ''})"
                speed = abs(rec_v[k, i, L.line_v] if joint == "line_rotation" else vel[L.joints.index(joint)])
            speed = f"; it was at {speed:.3g} rad/s at t = {t[k]:.3f} s"
        else:  # the state after the step is the diverged one
            q, v, a = rec_q[k + 1, i], rec_v[k + 1, i], rec_act[k + 1, i]
            link, vel, cur = L.link(q), L.link_velocity(v), a[L.current]
            lo, hi = self.lo[i] + ANGLE_MARGIN_RAD, self.hi[i] - ANGLE_MARGIN_RAD
            finite = np.isfinite(link) & np.isfinite(vel) & np.isfinite(cur)
            if not finite.all():
                jj = int(np.flatnonzero(~finite)[0])
                what = f"joint '{L.joints[jj]}' (its angle, velocity or current is not finite)"
            else:
                excess = np.maximum(link - hi, lo - link)
                over = np.abs(cur) / self.stall[i]
                if (excess > ANGLE_MARGIN_RAD).any():
                    jj = int(np.argmax(excess))
                    what = (f"joint '{L.joints[jj]}' (at {link[jj]:.4g} rad, {excess[jj]:.3g} rad outside the range "
                            f"[{lo[jj]:.3g}, {hi[jj]:.3g}] rad its command spans)")
                elif (over > CURRENT_FACTOR).any():
                    jj = int(np.argmax(over))
                    what = f"joint '{L.joints[jj]}' (its armature current {cur[jj]:.4g} A is {over[jj]:.3g} x its stall current V_max/R)"
                else:
                    jj = 0
                    what = "the line rotation (its state is not finite)"
            speed = f"; it was at {abs(vel[jj]):.3g} rad/s" if np.isfinite(vel[jj]) else ""
        return SimulationError(
            f"simulation {i} went unstable between t = {t[k]:.3f} s and {t[k + 1]:.3f} s: {what}{speed}; no charge is reported"
        )


@contextlib.contextmanager
def quiet_warnings():
    """MuJoCo's own warning lines off the console for a rollout (its warnings are counted and reported here)."""
    previous = mujoco.get_mju_user_warning()
    mujoco.set_mju_user_warning(lambda message: None)
    try:
        yield
    finally:
        mujoco.set_mju_user_warning(previous)
