"""Figures (plir_twin.viz.plots): the cost-landscape contour plot of Figures 4.6-4.10 and its inputs."""

import json

import numpy as np
import pytest
from matplotlib.contour import ContourSet

from plir_twin.exceptions import UsageError
from plir_twin.viz.plots import landscape_figure, landscape_grid, read_trace, write_landscape_figure

AXIS = [0.5, 1.0, 1.5, 2.0]


def _doc(method="ito", violated=lambda a, b: a + b < 2.2, missing=(), axes=2):
    """A landscape document as plir landscape writes it: cost 10 r_0 + r_1, a limit violated where ``violated``."""
    pts = [[a, b] for a in AXIS for b in AXIS] if axes == 2 else [[a] for a in AXIS]
    values = [None if tuple(p) in missing else 10 * p[0] + (p[1] if axes == 2 else 0) for p in pts]
    return {
        "method": method, "model": "id", "scenario": "test", "points": pts, "values": values,
        "violated": [None if v is None else (["torque"] if violated(*(p + [0])[:2]) else []) for p, v in zip(pts, values)],
        "grid": {"start": 0.5, "stop": 2.0, "step": 0.5, "axes": [AXIS] * axes},
        "global_min": {"x": [0.5, 0.5][:axes], "cost_C": 5.5},
    }


def test_the_grid_holds_each_point_where_it_belongs():
    ax0, ax1, cost, within = landscape_grid(_doc(missing={(1.0, 1.5)}))
    assert ax0.tolist() == ax1.tolist() == AXIS
    assert cost[2, 1] == 10 * 1.5 + 1.0 and cost[0, 3] == 10 * 0.5 + 2.0 and np.isnan(cost[1, 2]) and np.isnan(within[1, 2])
    assert within[0, 0] == 0.0 and within[3, 3] == 1.0 and within[1, 1] == 0.0 and within[1, 3] == 1.0  # 1 + 1 < 2.2 <= 1 + 2


def test_the_figure_has_contours_the_limit_boundary_the_minimum_and_the_trace():
    trace = [{"x": [0.5, 0.5], "cost_C": 9.0}, {"x": [1.5, 1.0], "cost_C": 6.0}, {"x": [1.0, 1.5], "cost_C": 7.0}]
    fig = landscape_figure(_doc(), trace)
    ax = fig.axes[0]
    boundary = [c for c in ax.collections if isinstance(c, ContourSet) and list(c.levels) == [0.5]]
    assert len(boundary) == 1 and list(boundary[0].get_linestyles()) != ["solid"]
    filled = [c for c in ax.collections if isinstance(c, ContourSet) and c.filled]
    assert filled and filled[0].levels[0] == pytest.approx(5.5) and filled[0].levels[-1] == pytest.approx(22.0)
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert "Nelder-Mead evaluations (3)" in labels and "optimiser result 6.00 C" in labels
    assert "grid minimum 5.50 C at 0.5, 0.5 s" in labels and any(lb.startswith("limit boundary") for lb in labels)
    assert (ax.get_xlabel(), ax.get_ylabel()) == ("r_0 [s]", "r_1 [s]") and "Figures 4.6/4.9" in ax.get_title()
    # nowhere a limit violated: no boundary, and the title says so; TRO's axes are the unscaled ratios
    fig = landscape_figure(_doc("tro", violated=lambda a, b: False))
    ax = fig.axes[0]
    assert not [c for c in ax.collections if isinstance(c, ContourSet) and list(c.levels) == [0.5]]
    assert "every point is within the limits" in ax.get_title() and ax.get_xlabel() == "r'_0 [s]"


def test_a_figure_only_for_two_variables(tmp_path):
    path, why = write_landscape_figure(_doc(axes=1), tmp_path / "one.png")
    assert path is None and why == "no figure: a contour plot needs 2 variables, this landscape has 1" and not list(tmp_path.iterdir())
    path, why = write_landscape_figure(_doc(), tmp_path / "two.png")
    from PIL import Image

    assert why == "" and path == tmp_path / "two.png" and path.stat().st_size > 20_000 and min(Image.open(path).size) > 400


def test_a_trace_from_plir_optimise_or_a_list_and_its_errors(tmp_path):
    good = [{"x": [0.4, 0.4], "r": [0.4, 0.4], "cost_C": 12.5}, {"x": [0.6, 0.5], "cost_C": 4.25}]
    f = tmp_path / "opt.json"
    f.write_text(json.dumps({"name": "x", "optimiser": {"method": "ito", "trace": good}}))
    assert read_trace(f, "ito", 2) == good
    f.write_text(json.dumps(good))
    assert read_trace(f, "ito", 2) == good
    for text, method, fragment in (
        ('{"optimiser": {"method": "tro", "trace": [{"x": [0.04], "cost_C": 2}]}}', "ito", "of a TRO optimisation, the landscape is ITO"),
        ("{\n  oops", "ito", "opt.json:2: not JSON"),
        ('{"name": "no trace"}', "ito", "no trace"),
        ('[{"x": [0.4], "cost_C": 1.0}]', "ito", "trace entry 0 needs 'x' (2 finite numbers"),
        ('[{"x": [0.4, 0.5], "cost_C": 1.0}, {"x": [0.4, NaN], "cost_C": 1.0}]', "ito", "trace entry 1 needs"),
    ):
        f.write_text(text)
        with pytest.raises(UsageError, match=fragment.replace("(", r"\(")):
            read_trace(f, method, 2)
    with pytest.raises(UsageError, match="missing.json: trace file not found"):
        read_trace(tmp_path / "missing.json", "ito", 2)


@pytest.mark.process
def test_plir_landscape_writes_its_figure_next_to_its_json(plir, tmp_path):
    trace = tmp_path / "trace.json"
    trace.write_text(json.dumps({"optimiser": {"method": "ito", "trace": [{"x": [0.5, 1.0], "cost_C": 9.0}, {"x": [1.0, 0.5], "cost_C": 8.0}]}}))
    args = ("landscape", "experiments/scenarios/tro_trajectory_1.toml", "--method", "ito", "--model", "id", "--workers", "1")
    rc, out, err = plir(*args, "--grid", "0.5:1.5:0.5", "--out", tmp_path / "l", "--trace", trace, "--json")
    assert rc == 0, err
    doc = json.loads(out)
    assert doc["files"][-1] == str(tmp_path / "l" / "landscape.png") and doc["figure_note"] == ""
    assert (tmp_path / "l" / "landscape.png").stat().st_size > 20_000
    # one variable (TRO with three waypoints): said, and no figure
    rc, out, err = plir("landscape", "experiments/scenarios/tro_trajectory_1.toml", "--method", "tro", "--grid", "0.03:0.07:0.02",
                        "--workers", "1", "--out", tmp_path / "t")
    assert rc == 0, err
    assert "  no figure: a contour plot needs 2 variables, this landscape has 1" in out.splitlines()
    assert not (tmp_path / "t" / "landscape.png").exists()
    # a bad trace is refused with one line before anything runs
    trace.write_text('[{"x": [0.5], "cost_C": 1}]')
    rc, out, err = plir(*args, "--grid", "0.5:1.5:0.5", "--out", tmp_path / "b", "--trace", trace)
    assert rc == 2 and len(err.strip().splitlines()) == 1 and f"{trace}: trace entry 0 needs" in err and not (tmp_path / "b").exists()


# ------------------------------------------------------------------ the comparison figures: each panel against its limit
@pytest.fixture(scope="module")
def figures():
    """The comparison figures of a short manoeuvre (ID model, closed loop, lab stand-in), kept open to read their artists."""
    from plir_twin.params import Params
    from plir_twin.scenario import load
    from plir_twin.sim.closed_loop import Options, simulate
    from plir_twin.sim.evaluator import IDModelEvaluator
    from plir_twin.sim.labstandin import record_from_log
    from plir_twin.sim.labstandin import run as stand_in
    from plir_twin.sim.record import align
    from plir_twin.sim.solver import solve
    from plir_twin.viz import plots

    p = Params()
    cmd = solve(load("experiments/scenarios/ito_trajectory_1.toml"), p).command
    sim = simulate(cmd, p, Options(pre_hold_s=0.3, post_hold_s=0.5))
    actual = record_from_log(stand_in(cmd, base=p), p, "front")
    kept = {}
    real = plots.save_figure
    plots.save_figure = lambda fig, path: kept.setdefault(path.stem, fig) and path
    try:
        plots.comparison_figures("unused", "", align(IDModelEvaluator(p).evaluate(cmd), sim), sim, actual, "t", "n",
                                 {j: p[f"{j}.torque_limit"] for j in sim.joints}, p["battery.peak_current"])
    finally:
        plots.save_figure = real
    return kept, sim, actual, p


def _line(ax, label):
    return next(ln for ln in ax.get_lines() if ln.get_label() == label)


def _limits(ax):
    return [ln for ln in ax.get_lines() if ln.get_linestyle() == "--" and ln.get_color() == "k"]


def test_the_torque_panels_plot_the_gear_mesh_torque_against_the_gearbox_limit(figures):
    kept, sim, _, p = figures
    assert sorted(kept) == ["angle", "current", "motor_torque", "torque", "velocity"]
    torque = kept["torque"]
    for k, (ax, joint) in enumerate(zip(torque.axes, sim.joints)):
        y = _line(ax, "simulated (gear mesh)").get_ydata()
        assert np.array_equal(y, sim.tau_static[:, k] + sim.tau_dynamic[:, k])  # what the torque ratio is computed on
        assert [lb for lb in (ln.get_label() for ln in ax.get_lines()) if "k_phi" in lb or "actual" in lb] == []
        up, down = _limits(ax)
        assert set(up.get_ydata()) == {p[f"{joint}.torque_limit"]} and set(down.get_ydata()) == {-p[f"{joint}.torque_limit"]}
    peak = max(np.abs(_line(ax, "simulated (gear mesh)").get_ydata()).max() / p[f"{j}.torque_limit"] for ax, j in zip(torque.axes, sim.joints))
    assert peak == pytest.approx(np.max(np.abs(sim.tau) / [p[f"{j}.torque_limit"] for j in sim.joints]))
    assert max(sim.limit_ratio["torque"], peak) < 1.0  # under its limit line, as the ratio says
    motor = kept["motor_torque"]
    for k, ax in enumerate(motor.axes):
        assert np.array_equal(_line(ax, "simulated (k_phi r i)").get_ydata(), sim.signals["tau_motor"][:, k]) and not _limits(ax)


def test_limit_lines_span_the_whole_time_axis(figures):
    kept, sim, actual, p = figures
    t_lo, t_hi = min(sim.time_s[0], actual.time_s[0]), max(sim.time_s[-1], actual.time_s[-1])
    panels = [*kept["torque"].axes, *kept["velocity"].axes, kept["current"].axes[-1]]
    for ax in panels:
        assert ax.get_xlim() == (t_lo, t_hi)
        for ln in _limits(ax):
            x = ln.get_xdata()
            assert x.min() <= t_lo and x.max() >= t_hi
    for k, ax in enumerate(kept["velocity"].axes):  # eq. 2.21's limit at the simulated current, on the record's clock
        up = _limits(ax)[0]
        assert np.array_equal(up.get_xdata()[1:-1], sim.time_s) and np.array_equal(up.get_ydata()[1:-1], sim.speed_limit[:, k])
    battery = kept["current"].axes[-1]  # the battery current against the peak current of eq. 2.31
    assert len(kept["current"].axes) == 5 and np.array_equal(_line(battery, "simulated").get_ydata(), sim.battery_current)
    assert set(_limits(battery)[0].get_ydata()) == {p["battery.peak_current"]}
    assert max(_line(battery, "simulated").get_ydata()) / p["battery.peak_current"] == pytest.approx(
        sim.battery_current.max() / p["battery.peak_current"])


def test_legends_lie_outside_the_data_and_the_simulated_curve_shows_under_the_actual_one(figures):
    kept = figures[0]
    for name, fig in kept.items():
        fig.canvas.draw()
        legends = [ax.get_legend() for ax in fig.axes if ax.get_legend() is not None]
        assert len(legends) == 1, name
        box = legends[0].get_window_extent()
        for ax in fig.axes:
            assert not box.overlaps(ax.get_window_extent()), name
        labels = [t.get_text() for t in legends[0].get_texts()]
        assert len(labels) == len(set(labels)) and any("limit" in lb for lb in labels) == (name in ("torque", "velocity", "current"))
    ax = kept["angle"].axes[1]
    cmd, sim, act = (_line(ax, lb) for lb in ("commanded", "simulated", "actual"))
    # each curve drawn above a wider one: where they coincide, the one below shows on both sides of the one above
    assert cmd.get_zorder() < sim.get_zorder() < act.get_zorder()
    assert cmd.get_linewidth() > sim.get_linewidth() > 1.5 * act.get_linewidth()
    import matplotlib.pyplot as plt

    for fig in kept.values():
        plt.close(fig)
