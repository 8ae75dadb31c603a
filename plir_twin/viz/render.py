"""Off-screen rendering: backend selection (EGL, then OSMesa), videos and still images.

A video is streamed: each frame goes to the H.264 encoder (mediapy's writer on imageio-ffmpeg's ffmpeg) as it is drawn,
into a temporary file renamed over the output at the end, and the gripper's trail grows by the
points of the last frame only. The time per frame and the memory therefore do not grow with the
record's length.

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
from typing import TYPE_CHECKING

from plir_twin.exceptions import RenderError
from plir_twin.progress import Progress, task
from plir_twin.viz.overlay import draw_overlay, font, wrap
from plir_twin.viz.video import _Mp4Stream, read_video  # noqa: F401  (read_video: this module's name before the split)

if TYPE_CHECKING:  # numpy (like mujoco) is imported only once the backend is chosen
    pass

BACKENDS = ("egl", "osmesa")
#: The trail: a point every TRAIL_SPACING_M of the gripper's path, TRAIL_MAX points at most (beyond, every other one is
#: dropped), drawn as a capsule from each point to the next. 20 mm: off-screen on the CPU (llvmpipe) each capsule costs
#: about 1 ms of a 640x480 frame (a draw call in the shadow and the main pass: 51 ms a frame with none, 81 ms with 30,
#: 107 ms with 60), and a 20 mm chord departs from a 0.1 m bend by 0.5 mm, under a pixel of these views (5 mm before).
TRAIL_SPACING_M = 0.02
TRAIL_MAX = 150
#: The follow camera: the side camera's orientation (the line horizontal, the floor below), this far (m) from the point
#: it follows (half-way between the line and the detached gripper, so both stay in view).
FOLLOW_DISTANCE_M = 0.9
#: Coincident faces of two visual boxes of one body (the gripper's block and its plate) are drawn this far (m) apart.
FACE_INSET_M = 4e-4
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
    if "mujoco" in sys.modules:
        if os.environ.get("MUJOCO_GL"):
            return os.environ["MUJOCO_GL"]
        raise RenderError(
            "MuJoCo was imported before an off-screen backend was chosen: set MUJOCO_GL=egl (or osmesa) in the "
            "environment, or call plir_twin.viz.render.select_backend() before importing mujoco"
        )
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


# --------------------------------------------------------------------------- videos and contact sheets

def _inset_coincident_faces(model) -> None:
    """Draw apart the coincident faces of visual boxes of one body (z-fighting: the gripper's block and its plate share
    faces): where two boxes with the same orientation have a face in the same plane and direction, the smaller box's
    face moves :data:`FACE_INSET_M` inwards. Only the drawing model changes (it is never stepped)."""
    import mujoco
    import numpy as np

    boxes = [g for g in range(model.ngeom) if model.geom_type[g] == mujoco.mjtGeom.mjGEOM_BOX and model.geom_group[g] == 2]
    for i, a in enumerate(boxes):
        for b in boxes[i + 1:]:
            if model.geom_bodyid[a] != model.geom_bodyid[b] or not np.allclose(model.geom_quat[a], model.geom_quat[b]):
                continue
            small = a if np.prod(model.geom_size[a]) <= np.prod(model.geom_size[b]) else b
            other = b if small == a else a
            for axis in range(3):
                for sign in (-1.0, 1.0):
                    face = lambda g: model.geom_pos[g][axis] + sign * model.geom_size[g][axis]  # noqa: E731
                    if abs(face(small) - face(other)) < 1e-7:
                        model.geom_size[small][axis] -= FACE_INSET_M / 2
                        model.geom_pos[small][axis] -= sign * FACE_INSET_M / 2


def _shadow_settings(model) -> None:
    """The shadow-casting lights of the drawing model made directional, their shadow map fitted to the robot: a spot
    light's shadow map spreads its 1024 texels over its whole cone (jagged floor shadows, self-shadowing acne on the
    robot), a directional light's over +-``shadowclip`` x extent round the scene's centre (here 0.6 m: about 1.2 mm a
    texel), a quarter dimmer. The model's scene file keeps its lights; only the images change."""
    import mujoco

    for k in range(model.nlight):
        if model.light_castshadow[k]:
            model.light_type[k] = mujoco.mjtLightType.mjLIGHT_DIRECTIONAL
            model.light_diffuse[k] *= 0.75  # no cone's fall-off: as bright on the floor below as the spot's centre was
    model.vis.map.shadowclip = 0.6


class SceneRenderer:
    """Off-screen frames of one configuration's scene with obstacles, the end-effector trail and waypoints.

    The model is the full twin's scene; a record's joint angles (and line rotation) pose it: a
    closed-loop record's own ``qpos`` if it has one, else motor hinges = commanded angles.
    """

    def __init__(self, record, params=None, obstacles=(), width: int = 640, height: int = 480, front_gripper_z: float | None = None,
                 jumper=None):
        """``front_gripper_z``: for a rear-manoeuvre record, where the front gripper sits in the front frame;
        the cameras are then moved into the rear frame so the view is the one of the front manoeuvre.
        ``jumper``: a scenario's :class:`~plir_twin.scenario.Jumper` (``[scene.jumper]``) to draw, or None."""
        import mujoco
        import numpy as np

        from plir_twin.viz.replay import scene_model

        self.record = record
        self.model = scene_model(record, params, obstacles, jumper)
        _inset_coincident_faces(self.model)
        _shadow_settings(self.model)
        if record.gripper == "rear" and front_gripper_z is not None:
            self._map_cameras(front_gripper_z)
        self._follow = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_CAMERA, "follow")
        self._side = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_CAMERA, "side")
        self._detached = self.model.body(f"{'front' if record.gripper == 'front' else 'rear'}_gripper").id
        self.data = mujoco.MjData(self.model)
        fb = (int(self.model.vis.global_.offwidth), int(self.model.vis.global_.offheight))
        if width > fb[0] or height > fb[1]:  # what mujoco.Renderer would refuse; not a missing backend
            raise RenderError(f"{width}x{height} px is larger than the scene's off-screen framebuffer of {fb[0]}x{fb[1]} px")
        try:
            self.renderer = mujoco.Renderer(self.model, height, width)
        except Exception as exc:
            raise RenderError(f"cannot create an off-screen renderer with MUJOCO_GL={os.environ.get('MUJOCO_GL', '')!r} ({exc}); {_HELP}") from None
        self.option = mujoco.MjvOption()
        self.option.geomgroup[:] = [1, 1, 1, 0, 0, 0]  # line/obstacles, visuals; not collision geoms
        self._qpos = self._record_qpos()
        self._time = np.asarray(record.time_s, float)
        self._path = np.asarray(record.ee_path, float) if getattr(record, "parts", None) is not None else None  # None: no trail
        self._trail_reset()

    # The trail: the gripper's path as a polyline of points TRAIL_SPACING_M apart, grown by the samples of the
    # frame just drawn (never recomputed from the start), at most TRAIL_MAX points (then every other one is dropped).
    def _trail_reset(self) -> None:
        import numpy as np

        self._trail = np.empty((TRAIL_MAX, 3))
        self._trail_n = 0
        self._trail_next = 0  # first record sample not yet looked at
        self._trail_last_t = -np.inf

    def _trail_extend(self, t: float) -> None:
        import numpy as np

        if self._path is None:
            return
        if t < self._trail_last_t:  # drawn out of order (a contact sheet, say): start the trail again
            self._trail_reset()
        self._trail_last_t = t
        end = int(np.searchsorted(self._time, t + 1e-9, side="right"))
        pts, n = self._trail, self._trail_n
        for i in range(self._trail_next, end):
            p = self._path[i]
            if n and np.dot(p - pts[n - 1], p - pts[n - 1]) < TRAIL_SPACING_M ** 2:
                continue
            if n == len(pts):  # full: keep every other point (a coarser trail, the same number of capsules)
                pts[: n // 2] = pts[0:n:2][: n // 2]
                n //= 2
            pts[n] = p
            n += 1
        self._trail_n = n
        self._trail_next = max(self._trail_next, end)

    def trail(self, t: float):
        """The trail's points up to time ``t`` (the last one where the gripper is at ``t``)."""
        import numpy as np

        self._trail_extend(t)
        pts = self._trail[: self._trail_n]
        if self._trail_next and self._path is not None:
            pts = np.vstack([pts, self._path[self._trail_next - 1]])
        return pts

    def _map_cameras(self, z_front: float) -> None:
        """Fixed cameras of the front frame, expressed in the rear frame (turned 180 degrees about x)."""
        import mujoco
        import numpy as np

        from plir_twin.frames import front_to_rear

        m = self.model
        flip = np.diag([1.0, -1.0, -1.0])
        for c in range(m.ncam):
            m.cam_pos[c] = front_to_rear(m.cam_pos[c], z_front)
            R = np.empty(9)
            mujoco.mju_quat2Mat(R, m.cam_quat[c])
            q = np.empty(4)
            mujoco.mju_mat2Quat(q, (flip @ R.reshape(3, 3)).ravel())
            m.cam_quat[c] = q

    def _record_qpos(self):
        from plir_twin.viz.replay import record_qpos

        return record_qpos(self.record, self.model)

    def pose(self, t: float) -> None:
        import mujoco
        import numpy as np

        from plir_twin.model.mjcf import upright_detached_gripper

        rec, ts, q = self.record, self._time, self._qpos
        tt = float(np.clip(t, ts[0], ts[-1]))
        # linear interpolation between the two samples around tt: a binary search, not a pass over the record
        i = min(max(int(np.searchsorted(ts, tt, side="right")) - 1, 0), max(len(ts) - 2, 0))
        if len(ts) > 1 and ts[i + 1] > ts[i]:
            w = (tt - ts[i]) / (ts[i + 1] - ts[i])
            self.data.qpos[:] = (1.0 - w) * q[i] + w * q[i + 1]
        else:
            self.data.qpos[:] = q[i]
        mujoco.mj_kinematics(self.model, self.data)
        mujoco.mj_comPos(self.model, self.data)
        mujoco.mj_camlight(self.model, self.data)  # camera and light poses (tracking cameras too)
        upright_detached_gripper(self.model, self.data, rec.gripper)
        self._place_follow_camera()

    def _place_follow_camera(self) -> None:
        """The follow camera looks as the side camera does (the line horizontal, the floor below: MuJoCo's target-body
        mode turns the camera's up towards world z, which is along the line here) from :data:`FOLLOW_DISTANCE_M` in
        front of the point half-way between the line and the detached gripper."""
        if self._follow < 0 or self._side < 0:
            return
        d = self.data
        R = d.cam_xmat[self._side].reshape(3, 3)
        target = d.xpos[self._detached].copy()
        target[0] *= 0.5  # x is up: half-way to the line (x = 0)
        d.cam_xmat[self._follow] = R.ravel()
        d.cam_xpos[self._follow] = target + R[:, 2] * FOLLOW_DISTANCE_M  # the camera looks along -z of its frame

    def frame(self, t: float, camera: str = "side", lines: list[str] | None = None, trail: bool = True, marker=None,
              waypoints: bool = True):
        """The image (H, W, 3) at time ``t``: ``lines`` of text top left, the gripper's trail, the waypoints' dots, and
        ``marker`` (from_xyz, to_xyz, text) or None: a line between two points (the closest approach) with its text.
        The dots and the marker are drawn over the rendered scene (:mod:`plir_twin.viz.overlay`)."""
        import mujoco
        import numpy as np

        self.pose(t)
        r = self.renderer
        r.update_scene(self.data, camera=camera, scene_option=self.option)
        scn = r.scene
        rec = self.record

        def add(kind, size, pos, rgba, frm=None, to=None, width=0.0):
            if scn.ngeom >= scn.maxgeom:
                return
            g = scn.geoms[scn.ngeom]
            mujoco.mjv_initGeom(g, kind, np.array(size, float), np.array(pos, float), np.eye(3).ravel(), np.array(rgba, np.float32))
            if frm is not None:
                mujoco.mjv_connector(g, kind, width, np.array(frm, float), np.array(to, float))
            scn.ngeom += 1

        if trail:
            path = self.trail(t)
            for a, b in zip(path[:-1], path[1:]):
                add(mujoco.mjtGeom.mjGEOM_CAPSULE, [0.004, 0, 0], a, [1.0, 0.85, 0.1, 0.9], a, b, 0.004)
        image = r.render()
        cams, shape = scn.camera, image.shape
        dots = [self._pixel(cams, w, shape) for w in rec.waypoints] if waypoints else []
        if marker is not None:  # drawn in the image, over the scene: never hidden behind the robot or the obstacle
            marker = (self._pixel(cams, marker[0], shape), self._pixel(cams, marker[1], shape), marker[2])
        return draw_overlay(image, dots, marker, lines or [])

    @staticmethod
    def _pixel(cams, point, shape) -> tuple[float, float]:
        """Where a world ``point`` falls in an image of ``shape`` drawn from the scene's OpenGL cameras ``cams`` (its two
        eyes; a mono image is drawn from half-way between them, as mjr_render does)."""
        import numpy as np

        cam = cams[0]
        fwd, up = np.asarray(cam.forward, float), np.asarray(cam.up, float)
        right = np.cross(fwd, up)
        rel = np.asarray(point, float) - (np.asarray(cams[0].pos, float) + np.asarray(cams[1].pos, float)) / 2
        z = max(float(rel @ fwd), 1e-9)
        xn, yn = cam.frustum_near * float(rel @ right) / z, cam.frustum_near * float(rel @ up) / z
        if cam.orthographic:
            xn, yn = float(rel @ right), float(rel @ up)
        h, w = shape[:2]
        half = cam.frustum_width or 0.5 * (cam.frustum_top - cam.frustum_bottom) * w / h  # 0: the renderer's, from the aspect
        left, width = cam.frustum_center - half, 2 * half
        return (xn - left) / width * w, (cam.frustum_top - yn) / (cam.frustum_top - cam.frustum_bottom) * h

    def close(self) -> None:
        self.renderer.close()


def render_video(record, path, params=None, obstacles=(), camera: str = "side", fps: int = 30, width: int = 640,
                 height: int = 480, title: str = "", note: str = "", progress: Progress | None = None, jumper=None) -> Path:
    """An MP4 of a record from ``camera`` ('side', 'oblique', 'follow' or 'top'), written atomically;
    ``progress`` (:mod:`plir_twin.progress`) counts its frames; ``jumper``: a scenario's jumper to draw."""
    return render_pass([(record, obstacles, None, jumper)], path, params, camera, fps, width, height, title, note, progress)


def render_pass(segments, path, params=None, camera: str = "side", fps: int = 30, width: int = 640, height: int = 480,
                title: str = "", note: str = "", progress: Progress | None = None, markers=None) -> Path:
    """One MP4 of several manoeuvres in turn: ``segments`` are (record, obstacles, front_gripper_z[, jumper]),
    front_gripper_z None for a front manoeuvre; a rear one is drawn from the same physical viewpoint. ``markers``: per
    segment None or a function of the record's time (s) giving None or (from_xyz, to_xyz, text), drawn as a line with
    its text (the closest approach of the robot to the obstacles at that instant). ``progress``
    (:mod:`plir_twin.progress`) counts the frames drawn. Frames are streamed to the encoder as they are
    drawn (no frame is kept), into a temporary file renamed to ``path`` once the video is complete."""
    import numpy as np

    from plir_twin import budget

    plan, total = [], 0.0
    for rec, *_ in segments:  # before any frame or file: a record that cannot be drawn, a video too large
        rec.check_finite(f"{rec.name or 'the record'} (to render {Path(path).name})")
        total += (float(rec.time_s[-1]) - float(rec.time_s[0])) * fps + 1
    budget.check_render(total, width, height, f"{Path(path).name} at {fps:g} frames/s")
    for rec, obstacles, z, *jumper in segments:
        plan.append((rec, obstacles, z, np.arange(rec.time_s[0], rec.time_s[-1] + 1e-9, 1.0 / fps), jumper[0] if jumper else None))
    total = sum(len(p[3]) for p in plan)
    stream = _Mp4Stream(path, fps)  # before the first frame: an output that cannot be written fails at once
    try:
        offset = 0.0
        with task(progress, total, f"{Path(path).name} frames") as bar:
            for (rec, obstacles, z, times, jumper), mark in zip(plan, markers or [None] * len(plan)):
                sr = SceneRenderer(rec, params, obstacles, width, height, front_gripper_z=z, jumper=jumper)
                label = f"{rec.gripper} gripper"
                try:
                    for t in times:
                        stream.send(sr.frame(t, camera, [f"t = {offset + t - rec.time_s[0]:5.2f} s ({label})", title, note],
                                             marker=mark(t) if mark else None))
                        bar.update()
                finally:
                    sr.close()
                offset += float(times[-1] - rec.time_s[0]) + 1.0 / fps
        return stream.finish()
    except BaseException:
        stream.abort()
        raise


def manoeuvre_times(record, obstacles=(), clearance=None) -> list[tuple[float, str]]:
    """The four instants of a contact sheet, chosen from the manoeuvre: (seconds from the record's start, label).

    Start (the record's first frame); passing the obstacle: the frame at which the detached gripper's centre is
    nearest the obstacle's centre along the line (z: the line frame's x is vertical); closest approach: the frame of
    the smallest ``clearance`` (an array (frames, boxes) of distances between the robot's collision geometry and
    each box, as :meth:`plir_twin.plan.collision.CollisionChecker.clearances` gives; the first frame of contact
    where it reaches 0); end (the last frame). With several boxes, the one the robot comes closest to (else the
    first). Without obstacles, mid-trajectory replaces passing and the trajectory's end replaces the closest
    approach; so does it without ``clearance``. Sorted by time.
    """
    import numpy as np

    t = np.asarray(record.time_s, float) - record.time_s[0]
    start, stop = record.trajectory_start_s - record.time_s[0], record.trajectory_start_s - record.time_s[0] + record.duration_s
    boxes = list(obstacles)
    d = None if clearance is None or not boxes else np.asarray(clearance, float).reshape(len(t), len(boxes))
    k = int(np.argmin(d.min(axis=0))) if d is not None else 0
    chosen = [(0.0, "start")]
    if boxes:
        lo, hi = np.asarray(boxes[k].lo, float), np.asarray(boxes[k].hi, float)
        i = int(np.argmin(np.abs(record.ee_path[:, 2] - (lo[2] + hi[2]) / 2)))
        chosen.append((float(t[i]), f"passing the {boxes[k].name}"))
    else:
        chosen.append((float((start + stop) / 2), "mid-trajectory"))
    if d is not None:
        i = int(np.argmin(d[:, k]))  # the first of equal minima: the first contact where it touches
        gap = d[i, k]
        chosen.append((float(t[i]), f"touching the {boxes[k].name}" if gap <= 0 else f"closest approach: {gap * 100:.1f} cm to the {boxes[k].name}"))
    else:
        chosen.append((float(stop), "end of the trajectory"))
    chosen.append((float(t[-1]), "end"))
    return sorted(((round(v, 9), label) for v, label in chosen), key=lambda c: c[0])  # no 4.6499999999999995 s


def contact_sheet(record, path, times, params=None, obstacles=(), camera: str = "side", width: int = 480,
                  height: int = 360, title: str = "", note: str = "", jumper=None, markers=None) -> Path:
    """A PNG grid of frames at ``times`` (s from the record's start; or (time, label) pairs, as from
    :func:`manoeuvre_times`), each labelled with its time (and label); ``jumper``: a scenario's jumper to draw;
    ``markers``: per frame None or (from_xyz, to_xyz, text), a line between two points with its text (the closest
    approach: :meth:`SceneRenderer.frame`)."""
    import io

    import numpy as np
    from PIL import Image

    from plir_twin.io import write_bytes_atomic

    marks = [(float(t[0]), t[1]) if isinstance(t, (tuple, list)) else (float(t), "") for t in times]
    sr = SceneRenderer(record, params, obstacles, width, height, jumper=jumper)
    try:
        tiles = [sr.frame(record.time_s[0] + t, camera, [f"t = {t:.2f} s", label], marker=mk)
                 for (t, label), mk in zip(marks, markers or [None] * len(marks))]
    finally:
        sr.close()
    cols = min(len(tiles), 2)
    rows = (len(tiles) + cols - 1) // cols
    heading = [(line, 15, (0, 0, 0)) for line in wrap(title, font(15), cols * width - 12)]
    heading += [(line, 12, (90, 90, 90)) for line in wrap(note, font(12), cols * width - 12)]
    band = 8 + sum(size + 5 for _, size, _ in heading) if heading else 0
    sheet = np.full((rows * height + band, cols * width, 3), 255, np.uint8)
    for k, tile in enumerate(tiles):
        r, c = divmod(k, cols)
        sheet[band + r * height: band + (r + 1) * height, c * width:(c + 1) * width] = tile
    if band:
        from PIL import ImageDraw

        img = Image.fromarray(sheet)
        draw = ImageDraw.Draw(img)
        y = 4
        for line, size, colour in heading:
            draw.text((6, y), line, fill=colour, font=font(size))
            y += size + 5
        sheet = np.asarray(img)
    buf = io.BytesIO()
    Image.fromarray(sheet).save(buf, format="PNG")
    return write_bytes_atomic(path, buf.getvalue())
