"""The on-board controller, sensors and faults, vectorised over a batch of simulations.

Per joint the series PID of Section 5.3.1 (eq. 5.1, Tables A.3/A.4) from position error (rad) to current command
(A), run every T = 15 ms (lead by Tustin, integral by backward Euler, anti-windup at the integrator limit); the
prefilter 40/(s + 40) of Figure 5.14; the delay of Section 5.2.2; the sensors' noise and ADCs and the dropped packets
of Sections 5.3.1 and 6.1.1. Every random draw comes from the simulation's own seeded generator in a fixed order.
The discretisation, the delay's default and the sensor model: docs/closed-loop.md#controller-sensors-and-faults-simcontrolpy.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from plir_twin.exceptions import SimulationError
from plir_twin.params import Params


def _stack(params_list, joints, key) -> np.ndarray:
    return np.array([[p[f"{j}.{key}"] for j in joints] for p in params_list], float)


@dataclass
class PID:
    """Series PID for ``(n_sim, n_joint)`` errors; see the module docstring for the discretisation."""

    kp: np.ndarray
    ti: np.ndarray
    td: np.ndarray
    alpha: np.ndarray
    integrator_limit: np.ndarray
    period_s: float
    integrator_off_at_setpoint: bool = False
    setpoint_tolerance: np.ndarray | float = 0.01

    def __post_init__(self):
        T = self.period_s
        a0 = 1.0 + 2.0 * self.alpha * self.td / T
        self.c0 = (1.0 + 2.0 * self.td / T) / a0
        self.c1 = (1.0 - 2.0 * self.td / T) / a0
        self.d1 = (1.0 - 2.0 * self.alpha * self.td / T) / a0
        self.gi = T / self.ti
        self.ilim = self.integrator_limit / self.kp
        self._neg_ilim = -self.ilim
        self.reset(np.zeros_like(self.kp))

    @classmethod
    def from_params(cls, params_list: list[Params], joints, integrator_off_at_setpoint: bool = False) -> "PID":
        p0 = params_list[0]
        return cls(
            kp=_stack(params_list, joints, "kp"),
            ti=_stack(params_list, joints, "integral_time"),
            td=_stack(params_list, joints, "derivative_time"),
            alpha=_stack(params_list, joints, "derivative_alpha"),
            integrator_limit=_stack(params_list, joints, "integrator_limit"),
            period_s=p0["simulation.control_period"],
            integrator_off_at_setpoint=integrator_off_at_setpoint,
            setpoint_tolerance=np.array([[p["controller.setpoint_tolerance"]] for p in params_list]),
        )

    def reset(self, error: np.ndarray) -> None:
        """Steady state at a constant error (lead output equals its input), integrator empty."""
        self.e_prev = np.array(error, float)
        self.x_prev = np.array(error, float)
        self.integral = np.zeros_like(self.e_prev)  # updated in place
        self.switched_off = np.zeros(self.e_prev.shape, bool)

    def __call__(self, error: np.ndarray, holding: np.ndarray | bool = False) -> np.ndarray:
        """Current command (A) for this frame's error (rad). ``holding``: the reference is the final hold."""
        x = self.c0 * error
        x += self.c1 * self.e_prev
        x -= self.d1 * self.x_prev
        self.e_prev = error
        self.x_prev = x
        step = self.gi * x
        if self.integrator_off_at_setpoint:
            self.switched_off |= np.asarray(holding) & (np.abs(error) < self.setpoint_tolerance)
            step = np.where(self.switched_off, 0.0, step)
        integral = self.integral
        integral += step
        np.maximum(integral, self._neg_ilim, out=integral)
        np.minimum(integral, self.ilim, out=integral)
        u = x + integral
        u *= self.kp
        return u


class ScalarPID:
    """Row ``row`` of a :class:`PID` as plain Python floats: one rollout's PID without numpy's per-call cost.

    The same state and coefficients (taken from the vectorised PID, not recomputed) and the same float operations in the
    same order as :meth:`PID.__call__` (eq. 5.1 as the module docstring discretises it), so the two give the same numbers
    bit for bit: ``max``/``min`` as ``np.maximum``/``np.minimum`` (a NaN kept, the first of two equal values kept).
    Errors and outputs are lists of the joints' values (rad in, A out).
    """

    def __init__(self, pid: PID, row: int = 0):
        take = lambda a: np.broadcast_to(np.asarray(a, float), pid.kp.shape)[row].tolist()  # noqa: E731
        #: per joint (c0, c1, d1, gi, -ilim, ilim, kp) and the state [e_prev, x_prev, integral, switched_off]
        self.rows = list(zip(*(take(a) for a in (pid.c0, pid.c1, pid.d1, pid.gi, pid._neg_ilim, pid.ilim, pid.kp))))
        off = np.broadcast_to(pid.switched_off, pid.kp.shape)[row].tolist()
        self.state = [list(s) for s in zip(take(pid.e_prev), take(pid.x_prev), take(pid.integral), off)]
        self.integrator_off_at_setpoint = pid.integrator_off_at_setpoint
        self.tolerance = take(pid.setpoint_tolerance)

    def reset(self) -> None:
        """Steady state at zero error, integrator empty and on (:meth:`PID.reset` at zero)."""
        self.state = [[0.0, 0.0, 0.0, False] for _ in self.rows]

    def __call__(self, error: list, holding: bool = False) -> list:
        """Current commands (A) for this frame's errors (rad); ``holding``: the reference is the final hold."""
        if self.integrator_off_at_setpoint:
            return self._switched(error, bool(holding))
        u = []
        for e, (c0, c1, d1, gi, lo, hi, kp), s in zip(error, self.rows, self.state):
            x = c0 * e + c1 * s[0] - d1 * s[1]
            i = s[2] + gi * x
            if i < lo:  # np.maximum(i, lo): i kept unless lo is larger (a NaN kept)
                i = lo
            if i > hi:  # np.minimum(i, hi)
                i = hi
            s[0], s[1], s[2] = e, x, i
            u.append((x + i) * kp)
        return u

    def follow(self, reference: list, q: list, pairs: list, kphi: list) -> tuple[list, list]:
        """:meth:`__call__` on the errors ``reference[j] - ((0.0 + q[m]) + q[b])`` of the link angles read from a qpos list
        ``q`` (``pairs``: per joint the motor and backlash hinges' addresses), and the dcmotors' inputs ``u k_phi``: the
        single rollout's whole frame in one pass over the joints (the same operations, bit for bit). Returns (u, k_phi u).
        Without the integrator switch only (it needs the hold: :meth:`__call__`)."""
        if self.integrator_off_at_setpoint:
            raise SimulationError("ScalarPID.follow runs the PID without the integrator switch; call it with the hold instead")
        u, ctrl = [], []
        for r, (m, b), (c0, c1, d1, gi, lo, hi, kp), s, k in zip(reference, pairs, self.rows, self.state, kphi):
            e = r - ((0.0 + q[m]) + q[b])
            x = c0 * e + c1 * s[0] - d1 * s[1]
            i = s[2] + gi * x
            if i < lo:
                i = lo
            if i > hi:
                i = hi
            s[0], s[1], s[2] = e, x, i
            a = (x + i) * kp
            u.append(a)
            ctrl.append(a * k)
        return u, ctrl

    def frame(self, read, write, pairs: list, kphi: list, make=None):
        """The single rollout's frame as one function ``frame(reference) -> u``: the qpos list ``read()`` gives, the errors
        of its link angles (``pairs``: per joint the motor and backlash hinges' qpos addresses, None where the joint has no
        backlash hinge), :meth:`follow`'s PID, and ``write(*k_phi u)`` (the dcmotors' inputs); returns the commands (A).

        The same float operations as :meth:`follow` in the same order (bit for bit), from a function generated for the
        joint count and hinges (:func:`_frame_source`) that keeps the PID's state in its own variables instead of lists:
        0.6 us a frame less than :meth:`follow` (1.2 against 1.8 us for 4 joints, thread CPU time). ``state()`` of the
        returned pair gives the state back as :attr:`state` holds it; :meth:`store` puts it there. ``make``: the
        compiled :func:`frame_maker` of these pairs' :func:`frame_hinges` (a Twin keeps one: compiling takes 0.3-0.8 ms),
        else compiled here."""
        if self.integrator_off_at_setpoint:
            raise SimulationError("ScalarPID.frame runs the PID without the integrator switch; call it with the hold instead")
        if not len(pairs) == len(kphi) == len(self.rows) or not pairs:
            raise SimulationError(f"ScalarPID.frame: {len(self.rows)} joints, got {len(pairs)} hinge pairs and {len(kphi)} motor constants")
        hinges = frame_hinges(pairs)
        make = frame_maker(hinges) if make is None else make
        if make.hinges != hinges:
            raise SimulationError(f"ScalarPID.frame: a frame function compiled for hinges {make.hinges}, given pairs with {hinges}")
        consts = [(m, -1 if b is None else b, *row, k) for (m, b), row, k in zip(pairs, self.rows, kphi)]
        return make(read, write, consts, [s[:3] for s in self.state])

    def store(self, state: list) -> None:
        """Put the [e_prev, x_prev, integral] of each joint (a :meth:`frame` pair's ``state()``) into :attr:`state`."""
        for s, (e, x, i) in zip(self.state, state):
            s[0], s[1], s[2] = e, x, i

    def _switched(self, error: list, holding: bool) -> list:
        """:meth:`__call__` with Section 6.1.1's integrator switch: off for good once the hold's error is within tolerance."""
        u = []
        for e, (c0, c1, d1, gi, lo, hi, kp), s, tol in zip(error, self.rows, self.state, self.tolerance):
            x = c0 * e + c1 * s[0] - d1 * s[1]
            s[3] = s[3] or (holding and abs(e) < tol)
            i = s[2] + (0.0 if s[3] else gi * x)
            if i < lo:
                i = lo
            if i > hi:
                i = hi
            s[0], s[1], s[2] = e, x, i
            u.append((x + i) * kp)
        return u


def _frame_source(hinges: tuple[bool, ...]) -> str:
    """Python source of :meth:`ScalarPID.frame`'s function for joints with (True) or without a backlash hinge: per joint j
    the lines of :meth:`ScalarPID.follow` with its state in the closure's variables ``e_j, x_j, i_j`` and its constants
    in ``m_j, b_j, c0_j, c1_j, d1_j, gi_j, lo_j, hi_j, kp_j, k_j`` (a joint without a hinge adds the 0.0 that
    :meth:`~ScalarPID.follow` reads from the end of its qpos list)."""
    n = len(hinges)
    names = lambda fmt: ", ".join(fmt.format(j=j) for j in range(n))  # noqa: E731
    lines = ["def make(read, write, consts, state):",
             f"    {names('(m_{j}, b_{j}, c0_{j}, c1_{j}, d1_{j}, gi_{j}, lo_{j}, hi_{j}, kp_{j}, k_{j})')}, = consts",
             f"    {names('(e_{j}, x_{j}, i_{j})')}, = state",
             "    def frame(reference):",
             f"        nonlocal {names('e_{j}, x_{j}, i_{j}')}",
             "        q = read()",
             f"        {names('r_{j}')}, = reference"]
    for j, hinge in enumerate(hinges):
        lines += [f"        e = r_{j} - ((0.0 + q[m_{j}]) + {f'q[b_{j}]' if hinge else '0.0'})",
                  f"        x = c0_{j} * e + c1_{j} * e_{j} - d1_{j} * x_{j}",
                  f"        i = i_{j} + gi_{j} * x",
                  f"        if i < lo_{j}:", f"            i = lo_{j}",
                  f"        if i > hi_{j}:", f"            i = hi_{j}",
                  f"        e_{j}, x_{j}, i_{j} = e, x, i",
                  f"        a_{j} = (x + i) * kp_{j}"]
    lines += [f"        write({names('a_{j} * k_{j}')})",
              f"        return [{names('a_{j}')}]",
              "    def state():",
              f"        return [{names('[e_{j}, x_{j}, i_{j}]')}]",
              "    return frame, state"]
    return "\n".join(lines) + "\n"


def frame_hinges(pairs: list) -> tuple[bool, ...]:
    """Which joints of :meth:`ScalarPID.frame`'s ``pairs`` have a backlash hinge (the generated function's shape)."""
    return tuple(b is not None for _, b in pairs)


def frame_maker(hinges: tuple[bool, ...]):
    """The ``make(read, write, consts, state) -> (frame, state)`` of :func:`_frame_source`, compiled (0.3-0.8 ms: the
    caller keeps it, as the single rollout's Twin does)."""
    namespace: dict = {}
    exec(compile(_frame_source(hinges), f"<ScalarPID.frame {hinges}>", "exec"), namespace)  # noqa: S102 - our own template
    namespace["make"].hinges = hinges
    return namespace["make"]


def _first_order(x: np.ndarray, a: float) -> np.ndarray:
    """``scipy.signal.lfilter([0, 1 - a], [1, -a], x, axis=0, zi=x[:1])`` with ``y[0] = x[0]``, by the same float
    operations (Direct Form II transposed: ``y[k] = z + 0 x[k]``, ``z = x[k] (1 - a) - y[k] (-a)``), so bit for bit
    (tests/test_prefilter.py), without importing scipy.signal (about 0.7 s of CPU per process). ``x``: (frames, ...)."""
    b1, a1 = 1.0 - a, -a
    y = np.empty_like(x)
    if not len(x):
        return y
    cols = x.reshape(len(x), -1)
    out = y.reshape(len(x), -1)
    if cols.shape[1] > 32:  # wide (a batch): one numpy pass per frame
        z = cols[0] * b1 - cols[0] * a1
        out[0] = cols[0]
        for k in range(1, len(cols)):
            yk = z + 0.0 * cols[k]
            out[k] = yk
            z = cols[k] * b1 - yk * a1
        return y
    for j, col in enumerate(cols.T.tolist()):  # narrow (one rollout's joints): plain floats
        z = col[0] * b1 - col[0] * a1
        ys = [col[0]]
        for xk in col[1:]:
            yk = z + 0.0 * xk
            ys.append(yk)
            z = xk * b1 - yk * a1
        out[:, j] = ys
    return y


def prefilter(reference: np.ndarray, bandwidth: np.ndarray | float, period_s: float) -> np.ndarray:
    """F_pre(s) = w/(s + w) of a zero-order-held reference (frames, ...), starting at rest on ``reference[0]``.

    ``r_f[k] = a r_f[k-1] + (1 - a) r[k-1]`` with ``a = exp(-w T)`` (exact for a held input).
    """
    r = np.asarray(reference, float)
    a_one = np.exp(-np.asarray(bandwidth, float) * period_s)
    if a_one.size == 1 and a_one.ndim < r.ndim and r[:1].size:  # one bandwidth (one rollout's): no broadcast or compare
        a_all = a_one
    else:
        a_all = np.broadcast_to(a_one, r.shape[1:])
    if a_all is a_one or (a_all.size and (a_all == a_all.flat[0]).all()):  # one bandwidth for all: one filter, each column on its own
        return _first_order(r, float(a_all.flat[0]))
    out = np.empty_like(r)
    for a in np.unique(a_all):
        mask = a_all == a
        out[:, mask] = _first_order(r[:, mask], float(a))
    return out


def quantise(value: np.ndarray, lo: np.ndarray | float, span: np.ndarray | float, bits: np.ndarray | float) -> np.ndarray:
    """An ADC of ``bits`` bits over [lo, lo + span]: nearest level, clipped to the range."""
    levels = 2.0 ** np.asarray(bits, float)
    lsb = np.asarray(span, float) / levels
    counts = np.clip(np.round((value - lo) / lsb), 0, levels - 1)
    return lo + counts * lsb


class ScalarADC:
    """:func:`quantise` of one rollout's values as plain floats, with its levels and step computed once by numpy (the
    same numbers): ``np.round`` is round half to even as Python's ``round``, the clip as ``np.clip``'s."""

    def __init__(self, lo, span, bits):
        levels = 2.0 ** np.asarray(bits, float)
        self.lsb = float(np.asarray(span, float) / levels)
        self.lo, self.top = float(lo), float(levels - 1)

    def __call__(self, value: float) -> float:
        c = (value - self.lo) / self.lsb
        if c - c == 0.0:  # finite: round half to even (np.round); a NaN or an infinity is left to the clip
            c = float(round(c))
        if c == c:  # np.clip(c, 0, top); a NaN passes through
            c = c if c > 0.0 else 0.0
            c = c if c < self.top else self.top
        return self.lo + c * self.lsb


@dataclass
class Draws:
    """Pre-drawn randomness of a batch: noise and faults per frame (frames, n_sim, ...)."""

    angle_noise: np.ndarray
    current_noise: np.ndarray
    drop: np.ndarray
    drop_joint: np.ndarray
    spike: np.ndarray


def draw(seeds: list[int], frames, n_joint: int, angle_std: np.ndarray, current_std: np.ndarray, fault_p: np.ndarray, spike_A: np.ndarray) -> Draws:
    """All random draws of each simulation, from its own Generator in a fixed order.

    ``frames`` is each simulation's own frame count (an int for all): a simulation's draws do not
    depend on the others in its batch, so a batch reproduces sequential rollouts bit for bit. A simulation
    without noise and faults (ideal sensors, ``fault_p`` 0) draws nothing: its noise is zero, it drops no packet,
    and its spikes and dropped joints are never read, whatever was drawn.
    """
    n = len(seeds)
    per = np.broadcast_to(np.asarray(frames, int), (n,))
    K = int(per.max())
    out = Draws(np.zeros((K, n, n_joint)), np.zeros((K, n, n_joint)), np.zeros((K, n), bool), np.zeros((K, n), int), np.zeros((K, n)))
    for i, (seed, f) in enumerate(zip(seeds, per)):
        if angle_std[i] == 0.0 and current_std[i] == 0.0 and fault_p[i] == 0.0:
            continue
        rng = np.random.default_rng(seed)
        out.angle_noise[:f, i] = rng.standard_normal((f, n_joint)) * angle_std[i]
        out.current_noise[:f, i] = rng.standard_normal((f, n_joint)) * current_std[i]
        out.drop[:f, i] = rng.random(f) < fault_p[i]
        out.drop_joint[:f, i] = rng.integers(0, n_joint, f)
        out.spike[:f, i] = rng.uniform(-1.0, 1.0, f) * spike_A[i]
    return out
