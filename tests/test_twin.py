"""model/twin.py: one Twin per parameter set and configuration owns the compiled models and what is derived from them;
no module of the package keeps a cache of models at module level; two threads never share an MjData."""

import ast
import contextlib
import io
import threading

import mujoco
import numpy as np
import pytest
from conftest import ROOT

from plir_twin.exceptions import ParameterError
from plir_twin.model.twin import FULL, GRAVCOMP, RIGID, Twin, Twins, as_twin
from plir_twin.params import Params
from plir_twin.scenario import load
from plir_twin.sim.closed_loop import Options, simulate, simulate_batch
from plir_twin.sim.dynamics import id_model
from plir_twin.sim.solver import solve

CLAMP = ROOT / "experiments" / "scenarios" / "clamp.toml"


@contextlib.contextmanager
def counted_compiles():
    """Every MjSpec.compile in the block, as a list of a signature of each compiled model."""
    seen = []
    original = mujoco.MjSpec.compile

    def compile(self, *a, **k):
        m = original(self, *a, **k)
        seen.append((m.nq, m.nu, m.ngeom, float(m.body_gravcomp.sum()), round(float(m.geom_size.sum()), 9)))
        return m

    mujoco.MjSpec.compile = compile
    try:
        yield seen
    finally:
        mujoco.MjSpec.compile = original


def test_each_variant_is_compiled_once_and_kept():
    twin = Twin(Params(), "front")
    with counted_compiles() as seen:
        a, b, c = twin.full, twin.rigid, twin.gravcomp
        assert twin.full is a and twin.model(RIGID) is b and twin.model(GRAVCOMP) is c
    assert len(seen) == 3 and twin.compiles == 3
    assert a.nq > b.nq  # the full twin has the motor and backlash hinges; the rigid models one hinge per joint
    assert b.nq == c.nq == 5 and a.nu == 4 and b.nu == 0


def test_plir_simulate_compiles_each_variant_it_uses_once():
    """plir simulate clamp.toml --model full: the full scene, the rigid kinematic model, the gravity-compensated model
    (ID model and torque check) and the clearance model (the robot with the clamp's box), each once."""
    from plir_twin.apps import cli

    with counted_compiles() as seen, contextlib.redirect_stdout(io.StringIO()) as out:
        assert cli.main(["simulate", str(CLAMP), "--json"]) == 0
    assert '"charge_C"' in out.getvalue()
    assert len(seen) == 4, seen
    assert len(set(seen)) == 4  # four different models: none compiled twice


def test_a_twin_reused_across_rollouts_compiles_nothing_more_and_gives_the_same_record():
    sc = load(CLAMP)
    twin = Twin(Params(), sc.gripper)
    rec = solve(sc, twin)
    first = simulate(rec, twin)
    n = twin.compiles
    with counted_compiles() as seen:
        again = simulate(rec, twin)
    assert seen == [] and twin.compiles == n
    assert again.charge_C == first.charge_C and np.array_equal(again.theta, first.theta)
    # the same as a rollout on a new Twin of equal parameters (nothing carried between Twins)
    fresh = simulate(rec, Params())
    assert fresh.charge_C == first.charge_C and np.array_equal(fresh.current, first.current)


def test_twins_of_one_parameter_set_share_nothing_and_as_twin_checks_the_configuration():
    pair = Twins(Params())
    assert pair["front"] is pair["front"] and pair["rear"].gripper == "rear"
    assert as_twin(pair, "rear") is pair["rear"]
    with pytest.raises(ParameterError, match="a Twin of the front gripper was given for a rear gripper manoeuvre"):
        as_twin(pair["front"], "rear")
    with pytest.raises(ParameterError, match="params must be a plir_twin.params.Params"):
        Twin({"arm_length": 0.3}, "front")
    assert Twin(Params(), "front").full is not Twin(Params(), "front").full


def test_no_module_level_cache_of_models_in_the_package():
    """A module-level dict/list/set that starts empty, a functools cache or a key built from id(): the signs of a
    cache that belongs in a Twin."""
    found = []
    for f in sorted((ROOT / "plir_twin").rglob("*.py")):
        tree = ast.parse(f.read_text())
        where = f.relative_to(ROOT)
        for node in tree.body:
            value = getattr(node, "value", None) if isinstance(node, (ast.Assign, ast.AnnAssign)) else None
            if value is None:
                continue
            empty = (isinstance(value, ast.Dict) and not value.keys) or (isinstance(value, (ast.List, ast.Set)) and not value.elts)
            call = isinstance(value, ast.Call) and getattr(value.func, "id", getattr(value.func, "attr", None))
            if empty or call in ("dict", "list", "set", "OrderedDict", "defaultdict", "WeakValueDictionary"):
                found.append(f"{where}:{node.lineno} {ast.unparse(node)[:60]}")
        for node in ast.walk(tree):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                for d in node.decorator_list:
                    text = ast.unparse(d)
                    if text.split("(")[0].endswith(("lru_cache", "functools.cache")) or text == "cache":
                        found.append(f"{where}:{node.lineno} @{text} {node.name}")
            if isinstance(node, ast.Call) and getattr(node.func, "id", None) == "id":
                found.append(f"{where}:{node.lineno} {ast.unparse(node)}")
    assert found == []


def test_two_threads_get_their_own_data_and_the_same_rollouts():
    sc = load(CLAMP)
    twin = Twin(Params(), sc.gripper)
    rec = solve(sc, twin)
    expected = [simulate(rec, twin, Options(seed=s, ideal_sensors=False)).charge_C for s in (1, 2)]
    main_data = twin.data(FULL)
    got, datas, kins, errors = {}, {}, {}, []

    def run(seed):
        try:
            got[seed] = simulate(rec, twin, Options(seed=seed, ideal_sensors=False)).charge_C
            datas[seed] = twin.data(FULL)
            kins[seed] = id_model(twin)
        except Exception as exc:  # pragma: no cover - reported below
            errors.append(exc)

    threads = [threading.Thread(target=run, args=(s,)) for s in (1, 2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert errors == []
    assert [got[1], got[2]] == expected
    assert datas[1] is not datas[2] and main_data not in (datas[1], datas[2])
    assert kins[1] is not kins[2] and kins[1].data is not kins[2].data
    assert twin.compiles == 3  # the compiled models themselves are shared


def test_batch_of_twins_equals_single_rollouts():
    sc = load(CLAMP)
    twin = Twin(Params(), sc.gripper)
    other = Twin(Params().replace({"core.coulomb_friction": 0.02}), sc.gripper)
    cmd = solve(sc, twin).command
    recs = simulate_batch([cmd, cmd], [twin, other])
    assert recs[0].charge_C == simulate(cmd, twin).charge_C
    assert recs[1].charge_C == simulate(cmd, other).charge_C != recs[0].charge_C


def test_the_environment_runs_with_a_rigid_gear_and_reproduces_simulate():
    """A joint with backlash = 0 has no backlash hinge; the environment reads link angles through the layout, and its
    set-point mode runs the closed loop's frame controller, so the PID agent's episode is simulate's."""
    from plir_twin import env as twin_env

    p = Params().replace({"core.backlash": 0.0, "gripper.backlash": 0.0})
    sc = load(CLAMP)
    twin = Twin(p, sc.gripper)
    cmd = solve(sc, twin).command
    record = simulate(cmd, twin, Options(seed=2, ideal_sensors=False, faults=0.02))
    e = twin_env.load(cmd, params=p, sensors="lab", seed=2, faults=0.02)
    out = twin_env.run_episode(e, twin_env.pid_agent)
    assert out["charge_C"] == record.charge_C
    assert out["record"].theta.shape == record.theta.shape
    assert np.array_equal(out["record"].theta, record.theta)
    assert out["record"].closed_loop.dropped_packets == record.closed_loop.dropped_packets > 0
