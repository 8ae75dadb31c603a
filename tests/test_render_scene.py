"""A record written with --out holds its scenario's obstacles, and plir render draws them without --scenario; a record
that holds none gets a caption that says so (issue 30: the video never silently leaves the clamp out)."""

import contextlib
import io

from conftest import ROOT

from plir_twin.apps import cli
from plir_twin.scenario import load
from plir_twin.sim.record import TrajectoryRecord
from plir_twin.sim.solver import solve

CLAMP = ROOT / "experiments" / "scenarios" / "clamp.toml"
JUMPER = ROOT / "experiments" / "scenarios" / "jumper.toml"


def _main(*argv) -> int:
    with contextlib.redirect_stdout(io.StringIO()):
        return cli.main([str(a) for a in argv])


def _rendered(monkeypatch, record_path):
    """What plir render hands the renderer (obstacles, jumper, title), without drawing anything."""
    import plir_twin.viz.render as render

    seen = {}

    def fake(record, path, params=None, obstacles=(), camera="side", **kw):
        seen.update(obstacles=tuple(obstacles), jumper=kw.get("jumper"), title=kw.get("title"))
        return path

    monkeypatch.setattr(render, "render_video", fake)
    monkeypatch.setattr(render, "select_backend", lambda: "egl")
    assert _main("render", record_path, "--out", record_path.with_suffix(".mp4")) == 0
    return seen


def test_solve_out_stores_the_obstacles_and_render_draws_them(tmp_path, monkeypatch):
    assert _main("solve", CLAMP, "--out", tmp_path / "s") == 0
    rec = TrajectoryRecord.load(tmp_path / "s" / "record.npz")
    boxes = load(CLAMP).obstacles
    assert rec.scene_obstacles() == tuple(boxes) and len(boxes) == 1 and rec.scene_jumper() is None
    seen = _rendered(monkeypatch, tmp_path / "s" / "record.npz")
    assert seen["obstacles"] == tuple(boxes) and seen["title"] == rec.name


def test_a_jumper_scenario_keeps_its_jumper(tmp_path, monkeypatch):
    assert _main("simulate", JUMPER, "--out", tmp_path / "j") in (0, 3)
    rec = TrajectoryRecord.load(tmp_path / "j" / "record.npz")
    sc = load(JUMPER)
    assert rec.scene_jumper() == sc.jumper and rec.scene_obstacles() == tuple(sc.obstacles)
    assert _rendered(monkeypatch, tmp_path / "j" / "record.npz")["jumper"] == sc.jumper


def test_a_record_without_a_scene_says_its_obstacles_are_not_drawn(tmp_path, monkeypatch):
    rec = solve(load(CLAMP))  # saved by the library, not with a scenario: the record knows no obstacle
    path = rec.save(tmp_path / "bare.npz")
    seen = _rendered(monkeypatch, path)
    assert seen["obstacles"] == () and "obstacles not drawn: the record holds none; give --scenario FILE" in seen["title"]
    assert seen["title"].startswith(rec.name)
