"""Menagerie-style export: a self-contained robot and scene MJCF for any parameter set.

``plir model export --out DIR [--gripper front|rear] [--params FILE]`` writes, for the chosen
configuration and parameters (the defaults, an overlay, or an identified parameter set from
``plir identify``'s ``identified.toml``):

- ``plir.xml`` (front) or ``plir_rear.xml`` (rear): the robot alone, the closed-loop twin's model
  (dcmotors, LuGre friction, backlash hinges, the passive line rotation);
- ``scene.xml`` / ``scene_rear.xml``: the same robot with the line, floor, lights and cameras, one
  file that loads on its own (``python -m mujoco.viewer --mjcf DIR/scene.xml``);
- ``overlay.toml``: the parameters that differ from the defaults (an overlay for ``--params``);
- ``README.md``: every parameter with its value, unit and source.

Both XML files are written by ``MjSpec.to_xml`` and compile to exactly the model the package
builds for those parameters (``build_model(params, gripper, scene=False)`` and ``build_model``).
"""

from __future__ import annotations

from pathlib import Path

from plir_twin.io import write_text_atomic
from plir_twin.model.mjcf import configuration, robot_xml, scene_xml
from plir_twin.params import Params, overlay_text


def file_names(gripper: str) -> tuple[str, str]:
    """The robot's and the scene's file names of a configuration."""
    suffix = "" if configuration(gripper).gripper == "front" else "_rear"
    return f"plir{suffix}.xml", f"scene{suffix}.xml"


def export_files(params: Params | None = None, gripper: str = "front") -> dict[str, str]:
    """The exported files' contents, keyed by file name."""
    from plir_twin.model.readme import parameter_table

    p = params if params is not None else Params()
    robot, scene = file_names(gripper)
    changed = p.changed()
    header = "Parameters that differ from plir-twin's defaults" + (" (none)" if not changed else "")
    return {
        robot: robot_xml(p, gripper),
        scene: scene_xml(p, gripper),
        "overlay.toml": overlay_text(changed, header) if changed else f"# {header}\n",
        "README.md": parameter_table(p),
    }


def export(directory: str | Path, params: Params | None = None, gripper: str = "front") -> list[Path]:
    """Write the exported files into ``directory`` (each atomically); returns their paths."""
    d = Path(directory)
    return [write_text_atomic(d / name, text) for name, text in export_files(params, gripper).items()]
