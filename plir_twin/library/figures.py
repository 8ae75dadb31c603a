"""A library's figures (issue 29, item 6): per class and gripper, the closed-loop charge J (C, eq. 2.33) of every stored
entry over the class's dimension grid: a line for one varying dimension, a heat map for two, small multiples (one heat
map per value of the others) beyond. Entries that needed the robust step are drawn with a black frame (heat map) or a
square (line); marked entries are hatched with x (heat map) or a red cross (line); a failed entry leaves its cell grey.
Every figure says "simulated: the twin (MuJoCo)". Written by ``plir library build`` into ``DIR/figures/``.
"""

from __future__ import annotations

import itertools
from pathlib import Path

import numpy as np

from plir_twin.library.classes import get
from plir_twin.viz.plots import plt, save_figure

SIM_NOTE = "simulated: the twin (MuJoCo)"
LEGEND = "frame / square: needed the robust step; hatched x / red cross: marked (its ensemble still fails); grey: failed"


def _lookup(entries) -> dict:
    return {tuple(sorted(e.dimensions.items())): e for e in entries}


def _entry(table: dict, dims: dict):
    return table.get(tuple(sorted(dims.items())))


def _line(ax, grid: dict, x: str, table: dict, fixed: dict, unit: dict) -> None:
    xs = grid[x]
    es = [_entry(table, {**fixed, x: v}) for v in xs]
    js = [e.metrics["charge_C"] if e is not None else np.nan for e in es]
    ax.plot(xs, js, "o-", color="C0", label="J, closed loop")
    for v, e, j in zip(xs, es, js):
        if e is None:
            continue
        if e.metrics.get("robust", {}).get("used"):
            ax.plot([v], [j], "s", mfc="none", mec="k", ms=11)
        if e.status == "marked":
            ax.plot([v], [j], "x", color="C3", ms=11, mew=2)
    ax.set_xlabel(f"{x} [{unit[x]}]")
    ax.set_ylabel("J, closed loop [C]")
    ax.grid(alpha=0.3)


def _heat(ax, grid: dict, x: str, y: str, table: dict, fixed: dict, vmin: float, vmax: float, unit: dict):
    xs, ys = grid[x], grid[y]
    J = np.full((len(ys), len(xs)), np.nan)
    cells = []
    for (i, vy), (k, vx) in itertools.product(enumerate(ys), enumerate(xs)):
        e = _entry(table, {**fixed, x: vx, y: vy})
        if e is not None:
            J[i, k] = e.metrics["charge_C"]
            cells.append((i, k, e))
    cmap = plt.get_cmap("viridis").with_extremes(bad="0.8")
    im = ax.imshow(np.ma.masked_invalid(J), origin="lower", cmap=cmap, vmin=vmin, vmax=vmax, aspect="auto")
    for i, k, e in cells:
        ax.text(k, i, f"{J[i, k]:.2f}", ha="center", va="center", fontsize=8, color="w")
        if e.metrics.get("robust", {}).get("used"):
            ax.add_patch(plt.Rectangle((k - 0.48, i - 0.48), 0.96, 0.96, fill=False, ec="k", lw=2.0))
        if e.status == "marked":
            ax.add_patch(plt.Rectangle((k - 0.5, i - 0.5), 1.0, 1.0, fill=False, hatch="x", ec="C3", lw=0.0))
    ax.set_xticks(range(len(xs)), [f"{v:g}" for v in xs])
    ax.set_yticks(range(len(ys)), [f"{v:g}" for v in ys])
    ax.set_xlabel(f"{x} [{unit[x]}]")
    ax.set_ylabel(f"{y} [{unit[y]}]")
    return im


def figure(path: Path, cls_key: str, gripper: str, grid: dict, entries) -> Path:
    """The figure of one class and gripper (module docstring) at ``path``; ``grid``: {dimension: values}."""
    cls = get(cls_key)
    table = _lookup(entries)
    varying = [d for d, v in grid.items() if len(v) > 1] or [next(iter(grid))]
    fixed_base = {d: v[0] for d, v in grid.items() if d not in varying}
    unit = {d.name: d.unit for d in cls.dimensions}
    js = [e.metrics["charge_C"] for e in entries]
    vmin, vmax = (min(js), max(js)) if js else (0.0, 1.0)
    rest = varying[2:]
    combos = list(itertools.product(*[grid[d] for d in rest])) or [()]
    ncol = min(len(combos), 3)
    nrow = -(-len(combos) // ncol)
    fig, axes = plt.subplots(nrow, ncol, figsize=(4.6 * ncol, 3.6 * nrow + 0.6), squeeze=False)
    im = None
    for ax, combo in zip(axes.ravel(), combos):
        fixed = {**fixed_base, **dict(zip(rest, combo))}
        if len(varying) == 1:
            _line(ax, grid, varying[0], table, fixed, unit)
        else:
            im = _heat(ax, grid, varying[0], varying[1], table, fixed, vmin, vmax, unit)
        if combo:
            ax.set_title(", ".join(f"{d} = {v:g} {unit[d]}" for d, v in zip(rest, combo)), fontsize=9)
    for ax in axes.ravel()[len(combos):]:
        ax.axis("off")
    if im is not None:
        fig.colorbar(im, ax=axes.ravel().tolist(), label="J, closed loop [C]")
    held = ", ".join(f"{d} = {v:g} {unit[d]}" for d, v in fixed_base.items())
    fig.suptitle(f"{cls.name}, {gripper} gripper: closed-loop J over the dimension grid{'; ' + held if held else ''}\n"
                 f"{SIM_NOTE}. {LEGEND}", fontsize=9)
    return save_figure(fig, path)


def write_figures(folder, spec: dict, entries) -> list[Path]:
    """One figure per passable class and gripper of ``spec`` with at least one stored entry: ``<class>_<gripper>.png``."""
    folder = Path(folder)
    out = []
    for key, grid in spec["classes"].items():
        for g in spec["grippers"]:
            mine = [e for e in entries if e.cls == key and e.gripper == g]
            if mine:
                out.append(figure(folder / f"{key}_{g}.png", key, g, grid, mine))
    return out
