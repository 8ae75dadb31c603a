"""plir model export: self-contained MJCF for any parameter set, which loads in plain MuJoCo and in
dm_control and simulates exactly like the model the package builds."""

import json

import mujoco
import numpy as np
from conftest import ROOT

from plir_twin.model.mjcf import build_model
from plir_twin.params import Params


def _rollout(model, steps=300):
    """Steps from the home keyframe with a fixed, joint-specific motor command."""
    d = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, d, 0)
    d.ctrl[:] = 0.02 * np.arange(1, model.nu + 1)
    mujoco.mj_step(model, d, nstep=steps)
    return d.qpos.copy(), d.act.copy()


def test_exported_rear_model_with_an_overlay_loads_everywhere_and_simulates_identically(plir, tmp_path):
    overlay = ROOT / "models" / "calibrated_thesis.toml"
    rc, out, err = plir("--params", overlay, "model", "export", "--gripper", "rear", "--out", tmp_path, "--json")
    assert rc == 0, err
    files = {p.split("/")[-1] for p in json.loads(out)["files"]}
    assert files == {"plir_rear.xml", "scene_rear.xml", "overlay.toml", "README.md"}
    p = Params().with_overlay(overlay)
    # the exported overlay is the parameter set itself
    assert Params().with_overlay(tmp_path / "overlay.toml").changed() == p.changed()
    robot = mujoco.MjModel.from_xml_path(str(tmp_path / "plir_rear.xml"))
    scene = mujoco.MjModel.from_xml_path(str(tmp_path / "scene_rear.xml"))
    ref_robot, ref_scene = build_model(p, "rear", scene=False), build_model(p, "rear")
    for a, b in ((robot, ref_robot), (scene, ref_scene)):
        np.testing.assert_array_equal(a.body_mass, b.body_mass)
        np.testing.assert_array_equal(a.jnt_range, b.jnt_range)
        np.testing.assert_array_equal(a.actuator_gear, b.actuator_gear)
        for x, y in zip(_rollout(a), _rollout(b)):
            np.testing.assert_array_equal(x, y)
    # the calibrated overlay's masses are in the file (its light robot, models/README.md), not the defaults'
    assert robot.body_mass.sum() < 0.5 * build_model(Params(), "rear", scene=False).body_mass.sum()

    from dm_control import mujoco as dm_mujoco

    physics = dm_mujoco.Physics.from_xml_path(str(tmp_path / "scene_rear.xml"))
    with physics.reset_context():
        mujoco.mj_resetDataKeyframe(physics.model.ptr, physics.data.ptr, 0)
    physics.set_control(0.02 * np.arange(1, physics.model.nu + 1))
    for _ in range(300):
        physics.step()
    np.testing.assert_array_equal(physics.data.qpos, _rollout(ref_scene)[0])


def test_the_rear_configuration_ships_as_a_file():
    m = mujoco.MjModel.from_xml_path(str(ROOT / "models" / "scene_rear.xml"))
    ref = build_model(Params(), "rear")
    assert m.njnt == ref.njnt and m.nu == ref.nu
    np.testing.assert_array_equal(m.body_mass, ref.body_mass)
    assert mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "rear_gripper_centre") >= 0
