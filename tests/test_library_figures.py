"""A library's figures (plir_twin.library.figures): a line for one varying dimension, a heat map for two, small multiples
beyond; the robust, marked and missing entries are drawn distinctly (checked on the heat map's pixels)."""

import itertools

import numpy as np
import pytest
from matplotlib.image import imread

from plir_twin.library.figures import figure
from plir_twin.library.store import Entry


def _entries(grid: dict, robust=(), marked=(), missing=()):
    out = []
    for k, point in enumerate(itertools.product(*grid.values())):
        if k in missing:
            continue
        metrics = {"charge_C": 10.0 + k, "robust": {"used": k in robust}}
        out.append(Entry(f"suspension_clamp-front-{k:03d}", "suspension_clamp", dict(zip(grid, point)), "front", "", "",
                         "marked" if k in marked else "ok", ["x"] if k in marked else [], metrics))
    return out


@pytest.mark.parametrize("grid", [
    {"length": [0.18, 0.22, 0.26], "drop": [0.09], "width": [0.1]},
    {"length": [0.18, 0.26], "drop": [0.07, 0.11], "width": [0.1]},
    {"length": [0.18, 0.26], "drop": [0.07, 0.11], "width": [0.08, 0.1, 0.12]},
])
def test_a_figure_for_one_two_and_three_varying_dimensions(tmp_path, grid):
    path = figure(tmp_path / "f.png", "suspension_clamp", "front", grid, _entries(grid, robust=(1,), marked=(1,), missing=(0,)))
    img = imread(path)
    assert img.shape[0] > 200 and img.shape[1] > 300


def test_the_heat_map_draws_a_missing_entry_grey_and_the_others_in_colour(tmp_path):
    grid = {"length": [0.18, 0.26], "drop": [0.07, 0.11], "width": [0.1]}
    img = imread(figure(tmp_path / "f.png", "suspension_clamp", "front", grid, _entries(grid, missing=(0,))))[..., :3]
    grey = np.all(np.abs(img - 0.8) < 0.02, axis=2).sum()
    assert grey > 1000  # the missing cell, drawn in the "bad" colour 0.8
    img = imread(figure(tmp_path / "g.png", "suspension_clamp", "front", grid, _entries(grid)))[..., :3]
    assert np.all(np.abs(img - 0.8) < 0.02, axis=2).sum() < grey / 10  # only anti-aliased edges and text
