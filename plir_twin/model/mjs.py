"""MjSpec building blocks shared by the robot (:mod:`.mjcf`), its actuators (:mod:`.actuator`) and the scene (:mod:`.scene`).

Every number the model takes from the parameters is rounded to :data:`DIGITS` significant digits (:func:`rnd`), the
precision of the MJCF text the model used to be generated as, so the compiled model stays bit for bit the same and
the saved XML carries each number exactly.
"""

from __future__ import annotations

import mujoco

#: Significant digits of every number the model takes from the parameters. The model used to be written as
#: MJCF text with ``f"{x:.10g}"``; rounding the same way keeps the compiled model bit for bit the model those
#: files compiled to (and keeps the saved XML short).
DIGITS = 10

X_AXIS, Y_AXIS, Z_AXIS = (1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0)
BOX, CYLINDER, CAPSULE, PLANE = (mujoco.mjtGeom.mjGEOM_BOX, mujoco.mjtGeom.mjGEOM_CYLINDER, mujoco.mjtGeom.mjGEOM_CAPSULE,
                                 mujoco.mjtGeom.mjGEOM_PLANE)


def rnd(x: float) -> float:
    """``x`` rounded to :data:`DIGITS` significant digits, as the model's MJCF text carried it."""
    return float(f"{x:.{DIGITS}g}")


def rnds(*xs: float) -> list[float]:
    """:func:`rnd` of each of ``xs``, as a list."""
    return [rnd(x) for x in xs]


def add_geom(body: mujoco.MjsBody, cls: mujoco.MjsDefault, kind, size, pos=None, zaxis=None, fromto=None, **attrs) -> None:
    """One geom of class ``cls`` on ``body``; ``size`` gives its leading sizes (m; the rest stay the class's), ``pos``
    and ``fromto`` in the body's frame (m), ``zaxis`` its orientation; numbers at :data:`DIGITS` digits."""
    geom = body.add_geom(default=cls, type=kind, **attrs)
    geom.size[: len(size)] = rnds(*size)
    if pos is not None:
        geom.pos = rnds(*pos)
    if fromto is not None:
        geom.fromto = rnds(*fromto)
    if zaxis is not None:
        geom.alt.type = mujoco.mjtOrientation.mjORIENTATION_ZAXIS
        geom.alt.zaxis = zaxis
