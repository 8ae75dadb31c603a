"""Off-screen rendering: backend selection (EGL, then OSMesa) and still images.

MuJoCo chooses its OpenGL backend from ``MUJOCO_GL`` when it is first imported, so
:func:`select_backend` must run before anything imports ``mujoco``; the command line
does that. Each candidate is probed in a subprocess, so a backend that crashes cannot
take the caller down.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

from .exceptions import RenderError

BACKENDS = ("egl", "osmesa")
_PROBE = "import mujoco; c = mujoco.GLContext(64, 64); c.make_current(); c.free()"
_HELP = (
    "install Mesa's EGL (Debian/Ubuntu: apt-get install libegl1 libgles2) or OSMesa "
    "(apt-get install libosmesa6), or run on a machine with a GPU driver"
)


def select_backend() -> str:
    """Set ``MUJOCO_GL`` to the first backend that works here and return it.

    An explicit ``MUJOCO_GL`` is respected. Raises :class:`RenderError` naming every
    backend tried and how to get one.
    """
    if "mujoco" in sys.modules and os.environ.get("MUJOCO_GL"):
        return os.environ["MUJOCO_GL"]
    wanted = os.environ.get("MUJOCO_GL")
    candidates = (wanted,) if wanted else BACKENDS
    errors = []
    for backend in candidates:
        env = dict(os.environ, MUJOCO_GL=backend, PYOPENGL_PLATFORM=backend)
        proc = subprocess.run([sys.executable, "-c", _PROBE], env=env, capture_output=True, text=True, timeout=60)
        if proc.returncode == 0:
            os.environ["MUJOCO_GL"] = backend
            os.environ.setdefault("PYOPENGL_PLATFORM", backend)
            return backend
        last = (proc.stderr.strip().splitlines() or ["exit status %d" % proc.returncode])[-1]
        errors.append(f"{backend}: {last}")
    raise RenderError(f"no off-screen OpenGL backend works (tried {'; '.join(errors)}); {_HELP}")


def render_still(model, data, path: str | Path, camera: str = "side", width: int = 640, height: int = 480) -> Path:
    """Render one frame of ``data`` from ``camera`` to a PNG at ``path`` (written atomically)."""
    import io

    import mujoco
    from PIL import Image

    from .io import write_bytes_atomic

    try:
        renderer = mujoco.Renderer(model, height, width)
    except Exception as exc:  # the GL context could not be created
        raise RenderError(f"cannot create an off-screen renderer with MUJOCO_GL={os.environ.get('MUJOCO_GL', '')!r} ({exc}); {_HELP}") from None
    try:
        opt = mujoco.MjvOption()
        opt.sitegroup[4] = 1
        renderer.update_scene(data, camera=camera, scene_option=opt)
        image = renderer.render()
    finally:
        renderer.close()
    buf = io.BytesIO()
    Image.fromarray(image).save(buf, format="PNG")
    return write_bytes_atomic(path, buf.getvalue())
