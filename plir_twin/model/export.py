"""Menagerie-style export: a model folder for any parameter set (``plir model export --out DIR``).

For the chosen configuration and parameters (the defaults, an overlay, or ``plir identify``'s ``identified.toml``) it
writes, as a MuJoCo Menagerie model folder holds them:

- ``plir.xml`` (front) or ``plir_rear.xml`` (rear): the robot alone, the closed-loop twin's model (dcmotors, LuGre
  friction, backlash hinges, the passive line rotation), with its ``home`` keyframe at rest (holding control included);
- ``scene.xml`` / ``scene_rear.xml``: the line, floor, lights and cameras, ``<include>``-ing the robot file, so it loads
  from its folder (``python -m mujoco.viewer --mjcf DIR/scene.xml``) and compiles to the model the package builds;
- ``overlay.toml`` (the parameters that differ from the defaults), ``README.md`` (the folder's own: the files, the home
  keyframe, the parameter table, a picture), ``plir.png`` (that picture, rendered off-screen where a backend is
  available; otherwise the README says why there is none), ``CHANGELOG.md`` (``models/CHANGELOG.md``) and ``LICENSE``.

The XML is written by ``MjSpec.to_xml``; only the scene's ``<include>`` is put in by :mod:`plir_twin.model.scene`.
"""

from __future__ import annotations

import io
import os
from importlib import metadata
from pathlib import Path

from plir_twin.exceptions import OutputError
from plir_twin.io import write_bytes_atomic, write_text_atomic
from plir_twin.model.mjcf import build_model, configuration, robot_xml, scene_xml, upright_detached_gripper
from plir_twin.model.scene import including_scene_xml
from plir_twin.params import Params, overlay_text
from plir_twin.resources import models_dir

PICTURE = "plir.png"
PICTURE_SIZE = (640, 480)  # px, width x height
#: The off-screen backends a picture is rendered with (plir_twin.viz.render.select_backend chooses one for the CLI).
OFFSCREEN = ("egl", "osmesa")
_SCENE_NOTE = (" The scene of an export (plir model export): line, floor, lights and cameras round the robot, which it includes "
               "as MuJoCo Menagerie's scene.xml files do. Load this file from its folder. ")


def file_names(gripper: str) -> tuple[str, str]:
    """The robot's and the scene's file names of a configuration."""
    suffix = "" if configuration(gripper).gripper == "front" else "_rear"
    return f"plir{suffix}.xml", f"scene{suffix}.xml"


def project_license() -> str:
    """plir-twin's LICENSE: the repository's (a source checkout) or the installed distribution's."""
    checkout = Path(__file__).resolve().parents[2] / "LICENSE"
    if checkout.is_file():
        return checkout.read_text()
    for name in ("licenses/LICENSE", "LICENSE"):
        try:
            text = metadata.distribution("plir-twin").read_text(name)
        except metadata.PackageNotFoundError:
            break
        if text:
            return text
    raise OutputError("plir-twin's LICENSE is missing from this installation: the export needs it")


def picture_png(params: Params, gripper: str) -> tuple[bytes | None, str]:
    """The exported scene at its home keyframe from the ``side`` camera as PNG bytes, or ``(None, why not)``: rendered
    off-screen only where ``MUJOCO_GL`` names an off-screen backend (:data:`OFFSCREEN`)."""
    backend = os.environ.get("MUJOCO_GL", "")
    if backend not in OFFSCREEN:
        return None, (f"no off-screen OpenGL backend was chosen (MUJOCO_GL={backend!r}; `plir model export` picks EGL or OSMesa "
                      "where one works, or set MUJOCO_GL=egl)")
    try:
        import mujoco
        from PIL import Image

        model = build_model(params, gripper)
        data = mujoco.MjData(model)
        mujoco.mj_resetDataKeyframe(model, data, model.key("home").id)
        mujoco.mj_forward(model, data)
        upright_detached_gripper(model, data, gripper)
        option = mujoco.MjvOption()
        option.geomgroup[:] = [1, 1, 1, 0, 0, 0]  # the line and the visual geoms; not the collision geoms or sites
        with mujoco.Renderer(model, PICTURE_SIZE[1], PICTURE_SIZE[0]) as renderer:
            renderer.update_scene(data, camera="side", scene_option=option)
            pixels = renderer.render()
        buf = io.BytesIO()
        Image.fromarray(pixels).save(buf, format="PNG")
        return buf.getvalue(), ""
    except Exception as exc:  # any failure of the GL stack: the export goes on and its README says so
        return None, f"off-screen rendering with MUJOCO_GL={backend} failed here ({type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''})"


def export_files(params: Params | None = None, gripper: str = "front", picture: bool = True) -> dict[str, str | bytes]:
    """The exported files' contents (text, or bytes for the picture), keyed by file name; ``picture=False`` leaves the
    picture out (the README then says so)."""
    from plir_twin.model.readme import export_readme

    p = params if params is not None else Params()
    robot, scene = file_names(gripper)
    changed = p.changed()
    header = "Parameters that differ from plir-twin's defaults" + (" (none)" if not changed else "")
    robot_text = robot_xml(p, gripper)
    png, why = picture_png(p, gripper) if picture else (None, "the export was asked for without one")
    files: dict[str, str | bytes] = {
        robot: robot_text,
        scene: including_scene_xml(scene_xml(p, gripper), robot_text, robot, _SCENE_NOTE),
        "overlay.toml": overlay_text(changed, header) if changed else f"# {header}\n",
        "README.md": export_readme(p, configuration(gripper).detached, robot, scene, PICTURE if png else None, why),
        "CHANGELOG.md": (models_dir() / "CHANGELOG.md").read_text(),
        "LICENSE": project_license(),
    }
    if png:
        files[PICTURE] = png
    return files


def export(directory: str | Path, params: Params | None = None, gripper: str = "front", picture: bool = True) -> list[Path]:
    """Write the exported files into ``directory`` (each atomically); returns their paths."""
    d = Path(directory)
    return [write_bytes_atomic(d / name, data) if isinstance(data, bytes) else write_text_atomic(d / name, data)
            for name, data in export_files(params, gripper, picture).items()]
