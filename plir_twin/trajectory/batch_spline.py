"""Many B-splines sampled in one compiled call (issue 28, item 2: a generation's candidates for the vectorised ID model).

:func:`sample_many` gives what :func:`plir_twin.trajectory.spline.evaluate` gives for each spline of a list (the angle
and its time derivatives, rad, rad/s, rad/s^2, rad/s^3), on each spline's own grid of the ID model (0, T, 2T, ... and
the final time: :func:`plir_twin.sim.dynamics.sample_times`), stacked over the candidates. Each sample's derivatives
come from the B-spline basis derivatives of its knot span (Section 2.3.1, eqs. 2.12-2.14; the algorithm of Piegl and
Tiller's "The NURBS Book", A2.3), compiled with numba; they agree with scipy's de Boor evaluation to round-off (the
sums run in another order: tests/test_batch_dynamics.py holds them to 1e-9 relative). Splines of different knot
vectors, numbers of control points and degrees (3 or 5) may be mixed in one call.
"""

from __future__ import annotations

import math

import numba
import numpy as np

#: numba's on-disk cache of the compiled kernels (in __pycache__ beside this module, or numba's user cache where
#: that is read-only): a fresh process loads them instead of compiling again.
CACHE = True


@numba.njit(cache=CACHE, error_model="numpy")
def _basis_derivatives(x, knots, span, p, nder, ndu, a, lr, ders):
    """ders[k, j] (k = 0..nder, j = 0..p): the k-th derivative at ``x`` of the basis function N_{span-p+j, p} of the
    knot vector ``knots`` (The NURBS Book, A2.3); ``ndu`` (p+1, p+1), ``a`` and ``lr`` (2, p+1) are work arrays."""
    left, right = lr[0], lr[1]
    ndu[0, 0] = 1.0
    for j in range(1, p + 1):
        left[j] = x - knots[span + 1 - j]
        right[j] = knots[span + j] - x
        saved = 0.0
        for r in range(j):
            ndu[j, r] = right[r + 1] + left[j - r]
            temp = ndu[r, j - 1] / ndu[j, r]
            ndu[r, j] = saved + right[r + 1] * temp
            saved = left[j - r] * temp
        ndu[j, j] = saved
    for j in range(p + 1):
        ders[0, j] = ndu[j, p]
    for r in range(p + 1):
        s1, s2 = 0, 1
        a[0, 0] = 1.0
        for k in range(1, min(nder, p) + 1):
            d = 0.0
            rk, pk = r - k, p - k
            if r >= k:
                a[s2, 0] = a[s1, 0] / ndu[pk + 1, rk]
                d = a[s2, 0] * ndu[rk, pk]
            j1 = 1 if rk >= -1 else -rk
            j2 = k - 1 if r - 1 <= pk else p - r
            for j in range(j1, j2 + 1):
                a[s2, j] = (a[s1, j] - a[s1, j - 1]) / ndu[pk + 1, rk + j]
                d += a[s2, j] * ndu[rk + j, pk]
            if r <= pk:
                a[s2, k] = -a[s1, k - 1] / ndu[pk + 1, r]
                d += a[s2, k] * ndu[r, pk]
            ders[k, r] = d
            s1, s2 = s2, s1
    factor = float(p)
    for k in range(1, nder + 1):
        for j in range(p + 1):
            ders[k, j] = ders[k, j] * factor if k <= p else 0.0
        factor *= p - k


@numba.njit(cache=CACHE, error_model="numpy")
def _span_derivatives(t, cc, p, work):
    """Every derivative 0..p of the spline (knots ``t``, control points ``cc`` (n, J), degree ``p``) at the left knot
    of each of its spans: (n, p + 1, J), row l for the span t[l] <= x < t[l + 1] (rows of empty spans unused)."""
    n, nj = cc.shape
    ndu, a, lr, ders = work
    out = np.zeros((n, p + 1, nj))
    for span in range(p, n):
        if t[span + 1] <= t[span]:
            continue
        _basis_derivatives(t[span], t, span, p, p, ndu, a, lr, ders)
        for k in range(p + 1):
            for jj in range(nj):
                s = 0.0
                for j in range(p + 1):
                    s += ders[k, j] * cc[span - p + j, jj]
                out[span, k, jj] = s
    return out


@numba.njit(cache=CACHE, error_model="numpy")
def _taylor(D, p, nder, P):
    """P[l, m, nu J + j] = D[l, nu + m, j] / m! (zero past the degree): the Taylor coefficients about span l's left
    knot of derivative nu (0..nder) of joint j, from the span derivatives ``D`` (n, p + 1, J) of :func:`_span_derivatives`."""
    nj = D.shape[2]
    P[:, :, :] = 0.0
    for span in range(D.shape[0]):
        for nu in range(min(nder, p) + 1):
            f = 1.0
            for mm in range(p + 1 - nu):
                if mm > 0:
                    f *= mm
                for jj in range(nj):
                    P[span, mm, nu * nj + jj] = D[span, nu + mm, jj] / f


@numba.njit(cache=CACHE, error_model="numpy")
def _sample_kernel(knots, kstart, coefs, cstart, degree, nsamples, step_s, nder, out, times):
    """Candidate c: knots ``knots[kstart[c]:kstart[c + 1]]``, control points ``coefs[cstart[c]:cstart[c + 1]]``
    (n_c, J), its samples the rows ``sum(nsamples[:c]):...`` of ``out`` (nder + 1, N, J) and ``times`` (N,). Each
    sample is the Taylor polynomial of its span about the span's left knot (exact for a polynomial piece of degree p):
    every derivative of every joint the sum of the span's coefficients (:func:`_taylor`) times the powers of the
    offset from the knot, one power at a time over all of them (a loop the compiler vectorises)."""
    row = 0
    nj = coefs.shape[1]
    nk = (nder + 1) * nj
    acc = np.empty(nk)
    for c in range(kstart.shape[0] - 1):
        t = knots[kstart[c]:kstart[c + 1]]
        cc = coefs[cstart[c]:cstart[c + 1]]
        p = degree[c]
        n = cc.shape[0]
        work = (np.empty((p + 1, p + 1)), np.empty((2, p + 1)), np.empty((2, p + 1)), np.zeros((p + 1, p + 1)))
        P = np.empty((n, p + 1, nk))
        _taylor(_span_derivatives(t, cc, p, work), p, nder, P)
        t0, t1 = t[0], t[-1]
        whole = int(math.floor((t1 - t0) / step_s + 1e-9))  # sample_times: 0, T, ..., whole T, then the final time
        span = p
        for i in range(nsamples[c]):
            ti = i * step_s if i <= whole else t1 - t0
            times[row] = ti
            x = min(max(ti + t0, t0), t1)
            while span < n - 1 and x >= t[span + 1]:
                span += 1
            dx = x - t[span]
            Ps = P[span]
            for k in range(nk):
                acc[k] = Ps[0, k]
            w = 1.0
            for mm in range(1, p + 1):
                w *= dx
                for k in range(nk):
                    acc[k] += Ps[mm, k] * w
            for nu in range(nder + 1):
                for jj in range(nj):
                    out[nu, row, jj] = acc[nu * nj + jj]
            row += 1


def grid_sizes(duration_s, step_s: float) -> np.ndarray:
    """The number of samples of :func:`plir_twin.sim.dynamics.sample_times` for each duration (s) of ``duration_s``
    (the same floating-point operations, so the same counts)."""
    d = np.asarray(duration_s, float)
    n = np.floor(d / step_s + 1e-9)
    return (n + 1 + (d - n * step_s > 1e-9)).astype(np.int64)


def _arrays(spline) -> tuple[np.ndarray, np.ndarray]:
    """A BSpline's knots and control points as numpy arrays. scipy keeps them as numpy arrays in ``_t`` and ``_c``;
    its ``t`` and ``c`` properties convert them through the array API on every access (several microseconds each,
    as long as sampling a candidate), so those are read only where the private ones are missing."""
    t, c = getattr(spline, "_t", None), getattr(spline, "_c", None)
    if isinstance(t, np.ndarray) and isinstance(c, np.ndarray):
        return t, c
    return np.asarray(spline.t), np.asarray(spline.c)


def sample_many(splines, step_s: float, derivatives: int = 3, check=None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Every spline of ``splines`` (scipy BSplines of one number of joints J) on its own grid of step ``step_s`` (s)
    from its first knot, stacked: (segment starts (C + 1,), values (derivatives + 1, N, J), times from each spline's
    start (N,) s), N = sum of each spline's samples; spline c has the rows ``starts[c]:starts[c + 1]``. ``check``:
    called with the splines' durations (C,) s before anything is sampled (a work limit)."""
    ts, cs, ks = [], [], []
    for s in splines:
        t, c = _arrays(s)
        ts.append(t)
        cs.append(c)
        ks.append(s.k)
    kstart = np.zeros(len(ts) + 1, np.int64)
    np.cumsum([len(t) for t in ts], out=kstart[1:])
    cstart = np.zeros(len(cs) + 1, np.int64)
    np.cumsum([len(c) for c in cs], out=cstart[1:])
    knots = np.concatenate(ts).astype(float, copy=False)
    coefs = np.concatenate(cs).astype(float, copy=False)
    coefs = np.ascontiguousarray(coefs.reshape(len(coefs), -1))
    durations = knots[kstart[1:] - 1] - knots[kstart[:-1]]
    if check is not None:
        check(durations)
    counts = grid_sizes(durations, step_s)
    starts = np.zeros(len(ts) + 1, np.int64)
    np.cumsum(counts, out=starts[1:])
    out = np.empty((derivatives + 1, int(starts[-1]), coefs.shape[1]))
    times = np.empty(int(starts[-1]))
    _sample_kernel(knots, kstart, coefs, cstart, np.array(ks, np.int64), counts, float(step_s), int(derivatives), out, times)
    return starts, out, times
