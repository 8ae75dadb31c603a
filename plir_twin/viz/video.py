"""MP4 files: the H.264 stream a video is written to frame by frame, and a decoder for checks and tests."""

from __future__ import annotations

import os
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:  # numpy (like mujoco) is imported only once the rendering backend is chosen
    import numpy as np


class _Mp4Stream:
    """An H.264 (yuv420p) MP4 written frame by frame through mediapy's :class:`~mediapy.VideoWriter`, which streams
    each frame to the ffmpeg binary imageio-ffmpeg ships (nothing to install by hand), into a temporary file in the
    output's folder that :meth:`finish` renames over ``path``; :meth:`abort` removes it. Errors (of the folder, the
    disk, or ffmpeg) are :class:`~plir_twin.exceptions.OutputError` naming ``path``.

    yuv420p needs an even width and height: a frame of odd size gets its last row or column repeated (a video of
    641x481 frames is 642x482). Only mediapy's reader passes ``-vsync``, which the ffmpeg of imageio-ffmpeg 0.8
    refuses, so :func:`read_video` stays with imageio-ffmpeg.
    """

    #: x264's constant rate factor: what imageio-ffmpeg's quality 7 (of 10) gave, int(0.3 * 51)
    CRF = 15

    def __init__(self, path, fps: int):
        import tempfile

        from plir_twin.io import check_replaceable, output_error

        self.path, self.fps, self._writer = Path(path), fps, None
        check_replaceable(self.path)  # a device, FIFO or socket at the output is never replaced
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            fd, self.tmp = tempfile.mkstemp(prefix=f".{self.path.stem}.", suffix=".mp4", dir=self.path.parent)
        except OSError as exc:
            raise output_error(self.path, exc) from exc
        os.close(fd)

    def _error(self, exc: Exception):
        from plir_twin.exceptions import OutputError

        text = exc.strerror if isinstance(exc, OSError) and exc.strerror else str(exc)
        proc = getattr(self._writer, "_proc", None)
        if isinstance(exc, BrokenPipeError) and proc is not None and proc.stderr is not None:  # ffmpeg quit: its own reason
            proc.wait()
            text = proc.stderr.read().decode("utf-8", "replace") or text
        lines = [ln.strip() for ln in text.strip().splitlines() if ln.strip()]
        return OutputError(f"cannot write {self.path}: {lines[-1] if lines else exc.__class__.__name__}")

    @staticmethod
    def even(frame):
        """The frame with its last row and/or column repeated to an even height and width (yuv420p's 2x2 chroma)."""
        import numpy as np

        h, w = frame.shape[:2]
        if h % 2 or w % 2:
            frame = np.pad(frame, ((0, h % 2), (0, w % 2), (0, 0)), mode="edge")
        return frame

    def send(self, frame) -> None:
        import imageio_ffmpeg
        import mediapy

        frame = self.even(frame)
        try:
            if self._writer is None:
                mediapy.set_ffmpeg(imageio_ffmpeg.get_ffmpeg_exe())
                writer = mediapy.VideoWriter(self.tmp, frame.shape[:2], codec="libx264", fps=self.fps, crf=self.CRF,
                                             encoded_format="yuv420p")
                writer.__enter__()
                self._writer = writer
            self._writer.add_image(frame)
        except (OSError, RuntimeError, ValueError) as exc:  # a BrokenPipeError must not pass for a closed standard output
            raise self._error(exc) from None

    def finish(self) -> Path:
        from plir_twin.exceptions import OutputError
        from plir_twin.io import OUTPUT_MODE, check_replaceable

        try:
            if self._writer is not None:
                writer, self._writer = self._writer, None
                writer.close()  # ffmpeg finishes the file
            os.chmod(self.tmp, OUTPUT_MODE)  # mkstemp makes 0600; a video gets the mode of every other output
            check_replaceable(self.path)  # again: what is there now is what the rename replaces
            os.replace(self.tmp, self.path)
        except OutputError:
            self.abort()
            raise
        except (OSError, RuntimeError) as exc:
            self.abort()
            raise self._error(exc) from None
        return self.path

    def abort(self) -> None:
        writer, self._writer = self._writer, None
        try:
            if writer is not None:
                writer.close()
        except Exception:  # noqa: BLE001 - already on an error path: the first error is the one reported
            proc = getattr(writer, "_proc", None)  # an ffmpeg the failed close left behind: end it, leave no zombie
            if proc is not None and proc.poll() is None:
                proc.kill()
                proc.wait()
        if os.path.exists(self.tmp):
            os.unlink(self.tmp)


def read_video(path) -> "np.ndarray":
    """Decode an MP4 into (frames, height, width, 3) uint8 (for checks and tests)."""
    import imageio_ffmpeg
    import numpy as np

    gen = imageio_ffmpeg.read_frames(str(path))
    meta = next(gen)
    w, h = meta["size"]
    return np.stack([np.frombuffer(f, np.uint8).reshape(h, w, 3) for f in gen])
