"""A clearance checker for new boxes without a compile (ClearanceChecker.with_boxes, checker_for) and the robot's poses
passed in (ClearanceChecker.path's ``poses``): the same model and the same distances as a checker compiled for them."""

from dataclasses import replace

import mujoco
import numpy as np
import pytest

from plir_twin.model.twin import Twin
from plir_twin.params import Params
from plir_twin.plan.clearance import ClearanceChecker, checker_for, record_qpos
from plir_twin.scenario import Box, load
from plir_twin.sim.closed_loop import simulate
from plir_twin.sim.solver import solve
from tests.conftest import ROOT

CLAMP = load(ROOT / "experiments/scenarios/clamp.toml")


def _boxes(rng, n: int) -> tuple[Box, ...]:
    out = []
    for k in range(n):
        lo = rng.uniform([-0.1, -0.2, -0.1], [0.4, 0.0, 0.6])
        out.append(Box(f"b{k}", tuple(lo.tolist()), tuple((lo + rng.uniform(0.01, 0.3, 3)).tolist())))
    return tuple(out)


def _arrays(m: mujoco.MjModel) -> dict:
    out = {}
    for name in dir(m):
        if not name.startswith("_"):
            try:
                v = getattr(m, name)
            except Exception:  # noqa: BLE001 (a property MuJoCo refuses on this model)
                continue
            if isinstance(v, np.ndarray):
                out[name] = v
    return out


@pytest.mark.parametrize("gripper", ["front", "rear"])
def test_a_reboxed_checker_is_the_compiled_checkers_model_array_for_array(gripper):
    twin = Twin(Params(), gripper)
    rng = np.random.default_rng(3)
    template = ClearanceChecker(_boxes(rng, 3), twin)
    for _ in range(5):
        boxes = _boxes(rng, 3)
        made, compiled = template.with_boxes(boxes), ClearanceChecker(boxes, twin)
        a, b = _arrays(made.model), _arrays(compiled.model)
        assert a.keys() == b.keys() and len(a) > 100
        assert [k for k in a if a[k].shape != b[k].shape or not np.array_equal(a[k], b[k])] == []
        assert made.obstacle_names == compiled.obstacle_names == ["line", "b0", "b1", "b2"]
        assert np.array_equal(made._box_centre, compiled._box_centre) and np.array_equal(made._box_half, compiled._box_half)
        assert made.data is not template.data and made.model is not template.model
    # the template itself is left as it was
    assert [name for name, _, _ in template.boxes] == ["b0", "b1", "b2"]
    with pytest.raises(ValueError, match="2 boxes for a checker of 3"):
        template.with_boxes(_boxes(rng, 2))


def test_checker_for_compiles_once_per_number_of_boxes_and_measures_what_a_compiled_checker_measures(monkeypatch):
    twin = Twin(Params(), "front")
    rec = solve(CLAMP, twin)  # the ID-model record of the scenario's command
    compiles = []
    original = mujoco.MjSpec.compile
    monkeypatch.setattr(mujoco.MjSpec, "compile", lambda self, *a, **k: compiles.append(1) or original(self, *a, **k))
    rng = np.random.default_rng(5)
    seen = set()
    for k in range(6):
        sc = replace(CLAMP, obstacles=CLAMP.obstacles if k == 0 else _boxes(rng, len(CLAMP.obstacles)))
        ck = checker_for(sc, twin)
        assert checker_for(sc, twin) is ck  # kept for the same boxes
        seen.add(id(ck))
        got, want = ck.path(rec).as_dict(), ClearanceChecker(sc.obstacles, twin).path(rec).as_dict()
        assert got == want
    assert len(seen) == 6
    assert len(compiles) == 1 + 6  # the first checker of that many boxes, then the six compiled to compare with


def test_a_paths_poses_passed_in_give_the_same_clearance():
    twin = Twin(Params(), "front")
    ck = checker_for(CLAMP, twin)
    for rec in (solve(CLAMP, twin), simulate(solve(CLAMP, twin), twin)):  # the commanded and the simulated path
        poses = ClearanceChecker((), twin).poses(record_qpos(ck.model, rec))  # the robot alone: the same poses
        got, want = ck.path(rec, poses), ck.path(rec)
        assert got.as_dict() == want.as_dict() and want.obstacles.distance_m is not None
        assert np.array_equal(poses[0], ClearanceChecker((), twin).poses(record_qpos(ck.model, rec))[0])  # not written to


def test_a_search_told_where_to_stop_refuses_as_the_full_search_would_and_is_exact_on_a_path_it_accepts(monkeypatch):
    twin = Twin(Params(), "front")
    ck = checker_for(CLAMP, twin)
    rec = simulate(solve(CLAMP, twin), twin)
    full = ck.path(rec)
    least = full.obstacles.distance_m
    calls = []
    original = mujoco.mj_geomDistance
    monkeypatch.setattr(mujoco, "mj_geomDistance", lambda *a: calls.append(1) or original(*a))
    assert ck.path(rec, stop_below=least - 1e-3).as_dict() == full.as_dict()  # nothing below it: the whole search
    n_full = len(calls)
    calls.clear()
    early = ck.path(rec, stop_below=least + 0.05)  # a clearance 5 cm above the least: the path is refused
    assert least <= early.obstacles.distance_m < least + 0.05 and len(calls) < n_full
    assert early.problems(least + 0.05, "simulated") and not full.problems(least - 1e-3, "simulated")
