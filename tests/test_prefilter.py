"""The prefilter's first-order recursion (sim/control._first_order) against scipy.signal.lfilter, bit for bit, and
the import it saves: `plir simulate`'s modules do not import scipy.signal."""

import subprocess
import sys

import numpy as np
import pytest
from scipy.signal import lfilter

from plir_twin.sim.control import _first_order, prefilter


def _lfilter(r: np.ndarray, a: float) -> np.ndarray:
    y, _ = lfilter([0.0, 1.0 - a], [1.0, -a], r, axis=0, zi=r[:1])
    y[0] = r[0]
    return y


@pytest.mark.parametrize("shape", [(4,), (1, 4), (40, 4), (9, 3), (1,)])
def test_first_order_is_lfilter_bit_for_bit(shape):
    rng = np.random.default_rng(len(shape) * 100 + shape[0])
    for trial in range(40):
        r = rng.normal(size=(int(rng.integers(1, 500)), *shape)) * 10 ** rng.uniform(-3, 2)
        if trial % 3 == 0:
            r = np.cumsum(r, axis=0)  # a ramp, as a trajectory's reference
        if trial % 5 == 0:
            r[:] = r[:1]  # held: the filter stays on it (to round-off)
        a = float(np.exp(-rng.uniform(1.0, 100.0) * 0.015))
        got = _first_order(r, a)
        assert got.shape == r.shape
        assert got.tobytes() == _lfilter(r, a).tobytes()
        if trial % 5 == 0:
            assert np.allclose(got, r, rtol=1e-12, atol=1e-15)


def test_prefilter_per_column_bandwidths_match_lfilter():
    rng = np.random.default_rng(7)
    r = np.cumsum(rng.normal(size=(200, 3, 4)), axis=0)
    bw = np.array([[40.0], [25.0], [40.0]])  # two of three rollouts share a bandwidth
    got = prefilter(r, bw, 0.015)
    for i, w in enumerate(bw[:, 0]):
        assert got[:, i].tobytes() == _lfilter(r[:, i], float(np.exp(-w * 0.015))).tobytes()
    assert not np.array_equal(got[:, 0], got[:, 1] - r[:, 1] + r[:, 0])  # the 25 rad/s column filtered differently


def test_empty_reference():
    assert _first_order(np.empty((0, 4)), 0.5).shape == (0, 4)


def test_simulate_modules_do_not_import_scipy_signal():
    code = ("import sys; import plir_twin.sim.closed_loop, plir_twin.apps.cli.simulate, plir_twin.plan.clearance; "
            "print(sorted(m for m in sys.modules if m.startswith(('scipy.signal', 'scipy.stats'))))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=120).stdout
    assert out.strip() == "[]"
