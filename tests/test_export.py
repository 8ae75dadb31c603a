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
    assert files - {"plir.png"} == {"plir_rear.xml", "scene_rear.xml", "overlay.toml", "README.md", "CHANGELOG.md", "LICENSE"}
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


def test_export_is_a_menagerie_model_folder(tmp_path):
    """Issue 30 item 5: the folder's files (Menagerie's model_dir_test), the scene compiles from its own folder to the
    model the package builds, and Menagerie's model_test (Halton control noise over ctrlrange) runs 10 s of it with no
    warning; the home keyframe of the export is at rest."""
    from test_stability import menagerie_steps

    from plir_twin.model.export import export

    p = Params({"rear_arm.static_friction": 0.05, "core.resistance": 1.0})
    paths = export(tmp_path, p, "front")
    names = {q.name for q in paths}
    assert {"plir.xml", "scene.xml", "overlay.toml", "README.md", "CHANGELOG.md", "LICENSE"} <= names
    assert (tmp_path / "LICENSE").read_text() == (ROOT / "LICENSE").read_text()
    assert (tmp_path / "CHANGELOG.md").read_text() == (ROOT / "models" / "CHANGELOG.md").read_text()
    readme = (tmp_path / "README.md").read_text()
    assert readme.startswith("# PLIR twin: exported model (front gripper detached)") and "2 parameter(s) differ" in readme
    assert "| `rear_arm.static_friction` | 0.05 | N m |" in readme  # the exported set's own table, not the defaults'
    if "plir.png" in names:  # rendered off-screen (MUJOCO_GL=egl or osmesa)
        assert (tmp_path / "plir.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and "](plir.png)" in readme
    else:
        assert "No picture: " in readme
    scene_text = (tmp_path / "scene.xml").read_text()
    assert '<include file="plir.xml" />' in scene_text and "<actuator" not in scene_text and "<keyframe" not in scene_text
    scene = mujoco.MjModel.from_xml_path(str(tmp_path / "scene.xml"))
    ref = build_model(p, "front")
    for field in ("body_mass", "jnt_range", "actuator_gear", "actuator_ctrlrange", "actuator_biasprm", "geom_size", "key_qpos", "key_ctrl",
                  "key_act", "cam_pos", "light_pos", "mat_rgba"):
        np.testing.assert_array_equal(getattr(scene, field), getattr(ref, field), err_msg=field)
    for x, y in zip(_rollout(scene), _rollout(ref)):
        np.testing.assert_array_equal(x, y)
    for model in (scene, mujoco.MjModel.from_xml_path(str(tmp_path / "plir.xml"))):
        t, warnings = menagerie_steps(model, 10.0)
        assert warnings == [] and t >= 10.0
    d = mujoco.MjData(scene)
    mujoco.mj_resetDataKeyframe(scene, d, 0)
    start = d.qpos.copy()
    mujoco.mj_step(scene, d, nstep=1000)
    assert np.abs(d.qpos - start).max() < 1e-4  # at rest at its holding control for 1 s


def test_export_without_a_picture_says_why(tmp_path, monkeypatch):
    from plir_twin.model.export import export_files

    monkeypatch.setenv("MUJOCO_GL", "glfw")
    files = export_files(Params(), "rear")
    assert "plir.png" not in files and "No picture: no off-screen OpenGL backend was chosen (MUJOCO_GL='glfw'" in files["README.md"]
    assert '<include file="plir_rear.xml" />' in files["scene_rear.xml"]
