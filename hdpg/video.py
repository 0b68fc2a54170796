"""Watching a policy: deterministic episodes rendered to an MP4 or a GIF.

    hdpg eval runs/Walker2d-v5-d1500-s0 --video walker.mp4

The env is made with ``render_mode="rgb_array"`` and its frames are kept while the
first ``episodes`` episodes of an evaluation play (the same episodes ``hdpg eval``
scores), then written by imageio (the ``hdpg[video]`` extra): an MP4 through its
bundled ffmpeg, a GIF through Pillow, chosen by the file's extension. Frames are
thinned to at most ``fps`` per second of simulated time (Walker2d renders at 125).

Off a desktop there is no display for MuJoCo's default OpenGL (GLFW), so unless the
user has chosen one with ``MUJOCO_GL``, :func:`headless_gl` picks EGL, which needs
libEGL (Debian: ``apt-get install libegl1``); ``MUJOCO_GL=osmesa`` is the software
fallback (libosmesa6). It must be chosen before MuJoCo is imported.
"""
import math
import os
import tempfile

FORMATS = (".mp4", ".gif")


class VideoError(ValueError):
    """The video cannot be made: a missing extra, an unknown format, no OpenGL."""


def headless_gl():
    """MUJOCO_GL for rendering without a display: the user's, else "egl"."""
    os.environ.setdefault("MUJOCO_GL", "egl")
    return os.environ["MUJOCO_GL"]


def check_path(path, force=False):
    """``path`` as a video file: a known extension and the writer it needs installed,
    and no file there (unless ``force``). VideoError otherwise."""
    ext = os.path.splitext(path)[1].lower()
    if ext not in FORMATS:
        raise VideoError(f"{path}: the video's format comes from its extension, one of "
                         f"{', '.join(FORMATS)}")
    if os.path.exists(path) and not force:
        raise VideoError(f"{path} exists; choose another name (or --force)")
    folder = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(folder):
        raise VideoError(f"{path}: no folder {folder}")
    try:  # a file can be made there (not /sys, not a read-only place): found before playing
        fd, probe = tempfile.mkstemp(dir=folder, prefix=".hdpg-video-probe")
        os.close(fd)
        os.remove(probe)
    except OSError as e:
        raise VideoError(f"{path}: cannot write in {folder} ({e.strerror or e})") from None
    try:
        import imageio  # noqa: F401
        if ext == ".mp4":
            import imageio_ffmpeg  # noqa: F401
    except ImportError:
        raise VideoError("writing a video needs imageio (and imageio-ffmpeg for MP4): "
                         "pip install 'hdpg[video]'") from None
    return ext


class FrameRecorder:
    """An env's frames while its first ``episodes`` episodes play: wraps ``env``
    (made with render_mode="rgb_array"), rendering after each reset and step."""

    def __init__(self, env, episodes, fps):
        self.env, self.episodes = env, int(episodes)
        render_fps = env.metadata.get("render_fps") or fps
        self.every = max(1, math.ceil(render_fps / fps))  # keep 1 frame in `every`
        self.fps = render_fps / self.every
        self.frames, self._episode, self._t = [], -1, 0

    def __getattr__(self, name):
        return getattr(self.env, name)

    def _grab(self):
        if self._episode < self.episodes and self._t % self.every == 0:
            try:
                frame = self.env.render()
            except Exception as e:  # no OpenGL context: name the backend and the fix
                raise VideoError(f"cannot render with MUJOCO_GL={os.environ.get('MUJOCO_GL')}"
                                 f" ({type(e).__name__}: {e}); headless, install libEGL "
                                 f"(apt-get install libegl1) or set MUJOCO_GL=osmesa with "
                                 f"libosmesa6") from None
            self.frames.append(frame)
        self._t += 1

    def reset(self, **kw):
        out = self.env.reset(**kw)
        self._episode += 1
        self._t = 0
        self._grab()
        return out

    def step(self, action):
        out = self.env.step(action)
        self._grab()
        return out


def write(path, frames, fps):
    """The frames to ``path`` (format by extension), atomically: a temporary file
    beside it, renamed when complete."""
    import imageio.v2 as imageio
    if not frames:
        raise VideoError("no frames were rendered")
    root, ext = os.path.splitext(path)
    tmp = f"{root}.partial{ext}"
    try:
        if ext.lower() == ".gif":
            imageio.mimsave(tmp, frames, duration=1000.0 / fps, loop=0)
        else:
            imageio.mimsave(tmp, frames, fps=fps, macro_block_size=1)
        os.replace(tmp, path)
    except OSError as e:
        raise VideoError(f"cannot write {path}: {e.strerror or e}") from None
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)
