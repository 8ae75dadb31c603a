"""The on-board controller, sensors and faults, vectorised over a batch of simulations.

Controller (Section 5.3.1, eq. 5.1, Tables A.3/A.4): per joint a series PID

    G(s) = k_p (s T_i + 1)/(s T_i) * (s T_d + 1)/(s T_d alpha + 1)

from position error (rad) to current command (A), run every T = 15 ms with zero-order hold.
Discretisation: the lead factor by Tustin's rule (it keeps the lead's DC gain of 1 and is
stable for any alpha T_d), the integral factor by backward Euler on the lead's output
(``I_k = I_{k-1} + T/T_i x_k``), so ``u_k = k_p (x_k + I_k)``.

Anti-windup: the integral state is clamped so that its contribution ``k_p I`` never exceeds
the actuator's ``integrator_limit`` (the stall current V_max/R by default). That bound is
well above the static-friction break-away current (2.1 A on the arms), so the wind-up
against static friction that Section 6.1.1 observed while holding a set-point (and the
limit cycle it causes) is reproduced. ``integrator_off_at_setpoint`` is the improvement
Section 6.1.1 proposes: once the reference is held constant and the error is within
``controller.setpoint_tolerance``, that joint's integrator stops integrating.

Prefilter (Figure 5.14): F_pre(s) = 40/(s + 40) on the reference, discretised exactly for a
zero-order-held input: ``r_f[k+1] = a r_f[k] + (1 - a) r[k]`` with ``a = exp(-40 T)``.

Delay (Section 5.2.2): ``controller.delay_frames`` = 1 models a command computed from frame
k's measurement acting only from frame k + 1 (the PC sends a command and receives the
measurement in one exchange). With that full-frame delay the Table A.3 arm loop is linearly
unstable on this plant (largest closed-loop pole 1.19 for the arm's reflected inertia of about
5 kg m^2; 0.974 without it). Without the delay the 15 ms loops are stable, the arm's with
little margin (9.9 degrees, 2.1 dB at the home pose: :mod:`plir_twin.identify.design`); the lead
networks peak at 24 and 11.5 rad/s, below the loops' crossovers of 66 and 35 rad/s. The
default is therefore 0: the PC computes and sends within a small part of the frame.

Sensors (Sections 5.3.1, 6.1.1): potentiometer angle with Gaussian noise, then an ADC of
``sensors.angle_bits`` (12 effective bits: the 10-bit ADC averaged over a frame) over
``sensors.angle_range`` centred on the joint zero; current with Gaussian noise and a
10-bit ADC over +-``sensors.current_range``/2. Faults: with probability ``faults`` per frame
a command packet is dropped and one joint (chosen at random) receives an erroneous set-point,
uniform in +-``faults.spike_current``, for that frame (Section 6.1.1's current spikes).

All random draws for a simulation come from its own ``numpy.random.Generator(seed)`` in a
fixed order, so a batch reproduces sequential rollouts bit for bit.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.signal import lfilter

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


def prefilter(reference: np.ndarray, bandwidth: np.ndarray | float, period_s: float) -> np.ndarray:
    """F_pre(s) = w/(s + w) of a zero-order-held reference (frames, ...), starting at rest on ``reference[0]``.

    ``r_f[k] = a r_f[k-1] + (1 - a) r[k-1]`` with ``a = exp(-w T)`` (exact for a held input).
    """
    r = np.asarray(reference, float)
    a_all = np.broadcast_to(np.exp(-np.asarray(bandwidth, float) * period_s), r.shape[1:])
    out = np.empty_like(r)
    for a in np.unique(a_all):
        mask = a_all == a
        x = r[:, mask]
        y, _ = lfilter([0.0, 1.0 - a], [1.0, -a], x, axis=0, zi=x[:1])
        y[0] = x[0]
        out[:, mask] = y
    return out


def quantise(value: np.ndarray, lo: np.ndarray | float, span: np.ndarray | float, bits: np.ndarray | float) -> np.ndarray:
    """An ADC of ``bits`` bits over [lo, lo + span]: nearest level, clipped to the range."""
    levels = 2.0 ** np.asarray(bits, float)
    lsb = np.asarray(span, float) / levels
    counts = np.clip(np.round((value - lo) / lsb), 0, levels - 1)
    return lo + counts * lsb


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
