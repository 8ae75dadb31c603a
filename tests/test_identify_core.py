"""plir_twin.identify.core and .solvers: parameters with bounds and edits, the one Jacobian, the optimiser entry."""

import math

import numpy as np
import pytest

from plir_twin.exceptions import ParameterError
from plir_twin.identify.core import Parameter, Sequential, apply, forward_difference
from plir_twin.identify.solvers import LeastSquares, PatternSearch, minimise
from plir_twin.params import Params

A = np.array([[2.0, -1.0], [0.5, 3.0], [1.0, 1.0]])


class Linear:
    """r(x) = A x - b, counting the calls of residuals_many and the vectors evaluated."""

    def __init__(self, b=(1.0, 2.0, 3.0), unstable_above=math.inf):
        self.b = np.array(b)
        self.calls = 0
        self.vectors = 0
        self.unstable_above = unstable_above

    def residuals_many(self, xs):
        self.calls += 1
        self.vectors += len(xs)
        return [A @ x - self.b if x[0] <= self.unstable_above else np.full(3, np.inf) for x in xs]


def test_parameter_of_takes_the_physical_bounds_and_refuses_a_range_outside_them():
    p = Parameter.of("rear_arm.backlash")
    assert (p.lower, p.upper, p.unit, p.names) == (0.0, 0.5, "rad", ("rear_arm.backlash",))  # params.py: 0 .. 0.5 rad
    assert Parameter.of("mass.core", 0.2, 5.0).upper == 5.0
    with pytest.raises(ParameterError, match="mass.core"):
        Parameter.of("mass.core", 0.2, 80.0)  # physical bound 50 kg
    with pytest.raises(ParameterError, match="unknown parameter"):
        Parameter.of("mass.nothing")


def test_apply_edits_every_name_and_a_scale_keeps_the_proportions():
    base = Params()
    shared = Parameter("v", ("gripper.supply_voltage", "core.supply_voltage"), 6.0, 24.0, "V")
    masses = Parameter("m", ("mass.arm", "mass.core"), 0.1, 3.0, "-", scale=True)
    p = apply(base, (shared, masses), (14.0, 1.5), "test")
    assert p["gripper.supply_voltage"] == p["core.supply_voltage"] == 14.0
    assert p["mass.arm"] == pytest.approx(0.7 * 1.5) and p["mass.core"] == pytest.approx(2.8 * 1.5)  # defaults 0.7, 2.8 kg
    assert masses.value_in(p, base) == pytest.approx(1.5) and shared.value_in(p, base) == 14.0
    assert p["mass.gripper"] == base["mass.gripper"]


def test_forward_difference_of_a_linear_residual_is_its_matrix_in_one_batch():
    lin = Linear()
    J = forward_difference(lin, np.array([0.3, -0.2]), np.array([1e-3, 1e-3]), np.array([10.0, 10.0]))
    assert J == pytest.approx(A, rel=1e-9)
    assert (lin.calls, lin.vectors) == (1, 3)  # x and both steps together


def test_forward_difference_steps_back_at_the_upper_bound_and_around_an_unstable_side():
    lin = Linear(unstable_above=0.9995)
    x = np.array([0.9995, 0.0])
    # column 0: x + h passes the bound 1.0 -> a backward step; column 1 forward
    J = forward_difference(lin, x, np.array([1e-3, 1e-3]), np.array([1.0, 1.0]))
    assert J == pytest.approx(A, rel=1e-9)
    # the forward side of column 0 is unstable (inf) without a bound there: it is differenced backwards instead
    lin2 = Linear(unstable_above=0.9995)
    J2 = forward_difference(lin2, x, np.array([1e-3, 1e-3]), np.array([5.0, 5.0]))
    assert J2 == pytest.approx(A, rel=1e-9) and lin2.calls == 2


def test_taken_step_divides_by_the_representable_step():
    f = Sequential(lambda x: x.copy())  # the identity: its derivative is 1
    x = np.array([1e8 + 0.3])
    nominal = forward_difference(f, x, np.array([1e-3]), np.array([1e12]))[0, 0]
    taken = forward_difference(f, x, np.array([1e-3]), np.array([1e12]), taken_step=True)[0, 0]
    assert taken == 1.0  # (x + h) - x is exactly what moved the residual
    assert abs(nominal - 1.0) > 1e-7  # x + 1e-3 rounds to a multiple of 1.5e-8 at 1e8: the nominal step is off by ~1e-5


def test_least_squares_backend_finds_the_linear_least_squares_solution():
    lin = Linear()
    expected = np.linalg.lstsq(A, lin.b, rcond=None)[0]
    sol = minimise(lin, np.zeros(2), np.full(2, -10.0), np.full(2, 10.0), LeastSquares(diff_step=1e-6))
    assert sol.x == pytest.approx(expected, abs=1e-7) and sol.status in (1, 2, 3, 4)
    staged = minimise(Linear(), np.zeros(2), np.full(2, -10.0), np.full(2, 10.0),
                      LeastSquares(fd_steps=(1e-3,), max_jacobians=20, cost=lambda r: float(r @ r)))
    assert staged.x == pytest.approx(expected, abs=1e-6) and staged.message.startswith("least_squares (trf, linear) converged")


class TwoBowls:
    """Two separate quadratics, one per group: x0 judged by group 0, x1 by group 1."""

    groups = [0, 1]

    def residuals_many(self, xs):
        return [np.array([x[0] - 0.4, 2 * (x[1] + 0.3)]) for x in xs]

    def costs(self, r):
        per = r ** 2
        return float(per.sum()), per


def test_pattern_search_converges_to_its_step_and_reports_it():
    sol = minimise(TwoBowls(), np.array([1.0, 1.0]), np.full(2, -2.0), np.full(2, 2.0), PatternSearch(60, step0=0.2, step_min=0.01))
    assert sol.x == pytest.approx([0.4, -0.3], abs=0.01)
    assert sol.message.startswith("converged: no move of 1% of a start value lowers the cost")
    capped = minimise(TwoBowls(), np.array([1.0, 1.0]), np.full(2, -2.0), np.full(2, 2.0), PatternSearch(2))
    assert capped.message.startswith("stopped after 2 iterations") and capped.x == pytest.approx([0.6, 0.6])
