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
