"""Off-screen videos of PUMA 560 runs: the arm, a translucent "ghost" at the reference, text.

Everything here renders headless. The OpenGL backend is chosen by :mod:`pumactl._gl` when
this module (or any ``pumactl`` module, once ``pumactl/__init__.py`` imports ``_gl``) is
imported: the user's ``MUJOCO_GL`` if set, else GLFW with a display, else EGL, else OSMesa.
Importing this module raises :class:`RenderError` (a ``RuntimeError``, one line saying what to
install) when nothing can render, so import it only where videos are wanted.
**If you import** ``mujoco`` **before any** ``pumactl`` **module, set** ``MUJOCO_GL``
**yourself** (e.g. ``MUJOCO_GL=egl``): MuJoCo binds ``mujoco.Renderer`` to the backend it
sees at import. This module creates its OpenGL contexts from the chosen backend directly, so
its own rendering works either way.

Rendering cost (software OpenGL, llvmpipe, 2 cores): shadows roughly halve the frame rate;
``shadows=False`` is the switch for quick previews. :func:`render_frames` keeps every frame
in memory (640 × 480 × 181 frames ≈ 170 MB); the ``*_video`` functions stream.

Time sampling (the frame-count rule): a log with times ``time_s[0] … time_s[-1]`` gives

    ``n_frames = floor((time_s[-1] − time_s[0]) · fps + 1e-6) + 1``

frames, frame ``k`` showing ``t_k = time_s[0] + k / fps`` with ``q`` (and ``q_ref``) linearly
interpolated in the log. A 6 s log at 30 fps gives 181 frames (t = 0, 1/30, …, 6 s); the
``1e-6`` absorbs round-off in a log built as ``k · dt``. See :func:`frame_times` (in
:mod:`pumactl.frames`, with the colours, for code that draws without OpenGL).

Files are written by ffmpeg (the one on ``PATH``, else ``imageio-ffmpeg``'s) as H.264,
``yuv420p``, into a hidden temporary file beside the target that is moved into place only when
complete; an existing file is never replaced unless ``overwrite=True``.

Angles are radians in every argument; labels show degrees. Errors are ``e = q_ref − q``.
"""

from __future__ import annotations

# ruff: noqa: E402 - the OpenGL backend must be chosen (and checked) before `import mujoco`.
# isort: off
from pumactl import _gl

_gl.ensure_gl_backend()  # raises RenderError (one line) when nothing can render here
# isort: on

import dataclasses
import math
import os
import shutil
import subprocess
import sys
import time
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from importlib import util as importlib_util
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
from numpy.typing import ArrayLike, NDArray

from pumactl import params
from pumactl._gl import RenderError
from pumactl._validate import one_line, short_repr
from pumactl.frames import (
    DEFAULT_FPS,
    GHOST_RGBA,
    GHOST_SCALE,
    PAYLOAD_RGBA,
    VideoOptions,
    check_fps,
    frame_times,
    payload_geoms,
    resample,
)
from pumactl.io import (  # the interval: re-exported, as render defined it before io did
    PROGRESS_LOG_EVERY_S,  # noqa: F401
    ProgressLines,
    clean_stale_partials,
    partial_name,
)
from pumactl.kinematics import tool_errors
from pumactl.model import PAYLOAD_BODY, Payload, load_model
from pumactl.provenance import usable_cores

__all__ = [
    "DEFAULT_FPS",
    "GHOST_RGBA",
    "INSETS",
    "PAYLOAD_RGBA",
    "Framing",
    "Overlay",
    "RenderError",
    "VideoOptions",
    "clean_stale_partials",
    "default_workers",
    "ensure_gl_backend",
    "ffmpeg_exe",
    "frame_run",
    "frame_times",
    "VideoJob",
    "render_comparison_video",
    "render_frames",
    "render_result_video",
    "render_run_video",
    "start_comparison_video",
    "write_video",
]

VIDEO_SUFFIXES = (".mp4", ".mov", ".mkv")
FREE_CAMERA = "free"

ProgressArg = bool | Callable[[int, int], None] | None


def ensure_gl_backend() -> str:
    """Choose the OpenGL backend (see :mod:`pumactl._gl`); called when this module is imported.

    Returns:
        The backend's name: ``"egl"``, ``"osmesa"``, ``"glfw"`` or the user's ``MUJOCO_GL``.

    Raises:
        RenderError: headless and neither EGL nor OSMesa is usable (says what to install).
    """
    return _gl.ensure_gl_backend()


# --------------------------------------------------------------------------- validation


def _size(name: str, value: Any, limit: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise ValueError(f"{name} must be a positive even integer [px], got {short_repr(value)}")
    value = int(value)
    if value <= 0 or value % 2:
        raise ValueError(
            f"{name} must be a positive even integer [px] (H.264 yuv420p), got {value}"
        )
    if value > limit:
        raise ValueError(
            f"{name} = {value} px exceeds the model's offscreen buffer ({limit} px; "
            f"visual/global off{name} in scene.xml)"
        )
    return value


def _angles(name: str, value: ArrayLike, n: int) -> NDArray[np.float64]:
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be an (n, 6) array of joint angles [rad], "
                         f"got {short_repr(value)}") from None
    if arr.shape != (n, 6):
        raise ValueError(f"{name} must have shape ({n}, 6) (one row of 6 joint angles [rad] "
                         f"per time sample), got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        row = int(np.argwhere(~np.isfinite(arr))[0, 0])
        raise ValueError(f"{name} must be finite, got a non-finite value in row {row}")
    return arr


def _log(time_s: ArrayLike, q: ArrayLike, q_ref: ArrayLike | None
         ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64] | None]:
    try:
        t = np.asarray(time_s, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"time_s must be a 1-D array of times [s], got {short_repr(time_s)}") \
            from None
    if t.ndim != 1 or t.size == 0:
        raise ValueError(f"time_s must be a non-empty 1-D array of times [s], got shape {t.shape}")
    if not np.all(np.isfinite(t)):
        raise ValueError("time_s must be finite")
    steps = np.diff(t)
    if np.any(steps <= 0.0):
        k = int(np.argmax(steps <= 0.0))
        raise ValueError(f"time_s must be strictly increasing, but time_s[{k + 1}] = "
                         f"{t[k + 1]:g} s <= time_s[{k}] = {t[k]:g} s")
    qa = _angles("q", q, t.size)
    qr = None if q_ref is None else _angles("q_ref", q_ref, t.size)
    return t, qa, qr


def _camera_id(model: mujoco.MjModel, camera: Any) -> int:
    names = [model.camera(i).name for i in range(model.ncam)]
    if isinstance(camera, str):
        if camera == FREE_CAMERA:
            return -1
        if camera in names:
            return names.index(camera)
    raise ValueError(f"camera must be one of {names + [FREE_CAMERA]}, got {short_repr(camera)}")


# --------------------------------------------------------------------------- ffmpeg & files

_FFMPEG: dict[str, str] = {}
PRESET = "veryfast"
"""x264 preset: at CRF 20 it gives files the size of ``fast`` here for 60 % of the CPU."""
def ffmpeg_exe() -> str:
    """The ffmpeg used for writing (``ffmpeg`` on ``PATH``, else imageio-ffmpeg's binary).

    The path is absolute; it is also passed to ``mediapy.set_ffmpeg`` and cached for the
    process.

    Raises:
        RenderError: neither is available.
    """
    if "exe" not in _FFMPEG:
        import mediapy

        exe = shutil.which("ffmpeg")
        if exe is None:
            try:
                import imageio_ffmpeg

                exe = imageio_ffmpeg.get_ffmpeg_exe()
            except (ImportError, RuntimeError) as exc:
                raise RenderError(
                    f"no ffmpeg: install it (apt-get install ffmpeg) or imageio-ffmpeg ({exc})"
                ) from None
        exe = os.path.abspath(exe)
        mediapy.set_ffmpeg(exe)
        _FFMPEG["exe"] = exe
    return _FFMPEG["exe"]


def _target(path: str | os.PathLike[str], overwrite: bool) -> Path:
    if not isinstance(overwrite, (bool, np.bool_)):
        raise ValueError(f"overwrite must be True or False, got {overwrite!r}")
    try:
        target = Path(path)
    except TypeError:
        raise ValueError(f"path must be a file path, got {short_repr(path)}") from None
    if target.suffix.lower() not in VIDEO_SUFFIXES:
        raise ValueError(f"path must end in one of {list(VIDEO_SUFFIXES)}, got {str(target)!r}")
    if not target.parent.is_dir():
        raise FileNotFoundError(f"directory {str(target.parent)!r} of path does not exist")
    if target.is_dir():
        raise IsADirectoryError(f"path {str(target)!r} is a directory")
    if target.exists() and not overwrite:
        raise FileExistsError(
            f"{str(target)!r} already exists; pass overwrite=True to replace it"
        )
    # absolute: a folder named "-y" must never reach ffmpeg as an option
    return Path(os.path.abspath(target))


def _commit(tmp: Path, target: Path, overwrite: bool) -> None:
    """Move a finished temporary file onto ``target`` (never clobbering unless asked)."""
    if overwrite:
        os.replace(tmp, target)
        return
    try:
        os.link(tmp, target)  # atomic "create, never clobber"
    except FileExistsError:
        raise FileExistsError(
            f"{str(target)!r} appeared while rendering; pass overwrite=True to replace it"
        ) from None
    except OSError:  # no hard links on this file system
        if target.exists():
            raise FileExistsError(
                f"{str(target)!r} appeared while rendering; pass overwrite=True to replace it"
            ) from None
        os.replace(tmp, target)


@contextmanager
def _atomic_output(target: Path, overwrite: bool) -> Iterator[Path]:
    """Yield a temporary path beside ``target``; move it to ``target`` only on success.

    Stale temporaries of killed runs in the same folder are removed first.
    """
    clean_stale_partials(target.parent)
    tmp = partial_name(target)
    try:
        yield tmp
        _commit(tmp, target, overwrite)
    finally:
        tmp.unlink(missing_ok=True)




def _progress(progress: ProgressArg, total: int | None, desc: str
              ) -> tuple[Callable[[int], None], Callable[[], None]]:
    """(step(done), close()) for a progress spec: None/False, True (a tqdm bar on a
    terminal, else :class:`~pumactl.io.ProgressLines`, a line every
    :data:`~pumactl.io.PROGRESS_LOG_EVERY_S`) or a callback.

    A callback gets ``(done, total)``, with ``total = 0`` when the frame count is unknown.
    """
    if progress is None or progress is False:
        return (lambda done: None), (lambda: None)
    if progress is True:
        if not (hasattr(sys.stderr, "isatty") and sys.stderr.isatty()):
            return ProgressLines(desc, total, "frames").update, (lambda: None)
        from tqdm import tqdm
        bar = tqdm(total=total, unit="frame", desc=desc, leave=False)
        return (lambda done: bar.update(done - bar.n)), bar.close
    if callable(progress):
        return (lambda done: progress(done, total or 0)), (lambda: None)
    raise ValueError(f"progress must be None, a bool or a callable(done, total), "
                     f"got {short_repr(progress)}")


class _FfmpegWriter:
    """Pipe RGB frames into ffmpeg (H.264, yuv420p) writing ``path``.

    ffmpeg runs in its own session, so a Ctrl-C at the terminal reaches only Python (which
    then stops ffmpeg and removes the partial file) and never turns into a broken pipe. Its
    executable and the output are absolute paths.
    """

    def __init__(self, path: Path, shape: tuple[int, int], fps: float, crf: float,
                 faststart: bool = True) -> None:
        h, w = shape
        cmd = [ffmpeg_exe(), "-nostdin", "-y", "-hide_banner", "-loglevel", "error",
               "-f", "rawvideo", "-pix_fmt", "rgb24", "-s", f"{w}x{h}", "-r", f"{fps:g}",
               "-i", "pipe:0", "-an", "-c:v", "libx264", "-preset", PRESET,
               "-crf", f"{crf:g}", "-pix_fmt", "yuv420p"]
        if faststart:
            cmd += ["-movflags", "+faststart"]
        cmd.append(os.path.abspath(path))
        self.path = path
        self.proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.DEVNULL,
                                     stderr=subprocess.PIPE, start_new_session=True)

    def add_image(self, frame: NDArray[np.uint8]) -> None:
        try:
            self.proc.stdin.write(memoryview(np.ascontiguousarray(frame)).cast("B"))
        except BrokenPipeError:
            self.proc.wait()
            raise RuntimeError(f"ffmpeg stopped while writing {str(self.path)!r}: "
                               f"{self._stderr()}") from None

    def _stderr(self) -> str:
        text = self.proc.stderr.read().decode(errors="replace") if self.proc.stderr else ""
        return " ".join(text.split())[-300:] or f"exit status {self.proc.returncode}"

    def close(self) -> None:
        self.proc.stdin.close()
        if self.proc.wait() != 0:
            raise RuntimeError(f"ffmpeg failed writing {str(self.path)!r}: {self._stderr()}")
        self.proc.stderr.close()

    def kill(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
        self.proc.wait()
        for pipe in (self.proc.stdin, self.proc.stderr):
            try:
                pipe.close()
            except (OSError, ValueError):
                pass

    def __enter__(self) -> _FfmpegWriter:
        return self

    def __exit__(self, exc_type: Any, exc: Any, tb: Any) -> None:
        if exc_type is None:
            self.close()
        else:
            self.kill()


def write_video(path: str | os.PathLike[str], frames: NDArray[np.uint8] | Iterable[NDArray],
                fps: float = DEFAULT_FPS, *, overwrite: bool = False, crf: float = 20.0,
                progress: ProgressArg = None, total: int | None = None) -> Path:
    """Encode RGB frames as an H.264 (``yuv420p``) video, atomically.

    Args:
        path: output file (``.mp4``, ``.mov`` or ``.mkv``); its directory must exist.
        frames: (n, H, W, 3) ``uint8`` array, or an iterable of (H, W, 3) ``uint8`` frames
            (streamed: nothing is held in memory). H and W must be even.
        fps: frame rate [frames/s], 0 < fps ≤ 240.
        overwrite: replace an existing file. Default ``False``: raise ``FileExistsError``.
        crf: x264 constant-rate factor (lower is better quality; 20 ≈ visually lossless here).
        progress: ``True`` for a tqdm bar, or ``callback(done, total)``; off by default.
        total: frame count for the progress bar when ``frames`` is an iterator.

    Returns:
        The path written.

    Raises:
        ValueError: bad frames, fps, path suffix or overwrite flag.
        FileExistsError: ``path`` exists and ``overwrite`` is ``False`` (the file is left
            untouched).
        KeyboardInterrupt: passed on after ffmpeg is stopped and the partial file removed.
    """
    fps = check_fps(fps)
    target = _target(path, overwrite)
    if isinstance(frames, np.ndarray):
        if frames.ndim != 4 or frames.shape[-1] != 3 or frames.shape[0] == 0:
            raise ValueError(f"frames must have shape (n >= 1, H, W, 3), got {frames.shape}")
        total = frames.shape[0]
    iterator = iter(frames)
    try:
        first = next(iterator)
    except StopIteration:
        raise ValueError("frames is empty: a video needs at least one frame") from None
    first = _check_frame(first, None)
    shape = first.shape[:2]
    ffmpeg_exe()
    step, close = _progress(progress, total, Path(target).name)
    try:
        with _atomic_output(target, bool(overwrite)) as tmp, \
                _FfmpegWriter(tmp, shape, fps, crf) as writer:
            writer.add_image(first)
            done = 1
            step(done)
            for frame in iterator:
                writer.add_image(_check_frame(frame, shape))
                done += 1
                step(done)
    finally:
        close()
    return target


def _check_frame(frame: Any, shape: tuple[int, int] | None) -> NDArray[np.uint8]:
    arr = np.asarray(frame)
    if arr.dtype != np.uint8 or arr.ndim != 3 or arr.shape[2] != 3:
        raise ValueError(f"frames must be (H, W, 3) uint8 RGB images, got dtype {arr.dtype} "
                         f"and shape {arr.shape}")
    if shape is None:
        h, w = arr.shape[:2]
        if h % 2 or w % 2:
            raise ValueError(f"frames must have even height and width (yuv420p), got {h}x{w}")
    elif arr.shape[:2] != shape:
        raise ValueError(f"all frames must be {shape[0]}x{shape[1]}, got {arr.shape[:2]}")
    return np.ascontiguousarray(arr)


# --------------------------------------------------------------------------- GL rendering


def _context_class() -> type:
    name = _gl.ensure_gl_backend()
    if name in ("disable", "disabled", "off", "false", "0"):
        raise RenderError(f"rendering is disabled by MUJOCO_GL={name}; use MUJOCO_GL=egl")
    try:
        if name == "egl":
            from mujoco.egl import GLContext
        elif name == "osmesa":
            from mujoco.osmesa import GLContext
        else:
            from mujoco.glfw import GLContext
    except Exception as exc:  # PyOpenGL raises ImportError, AttributeError, OSError, ...
        raise RenderError(f"cannot load the {name!r} OpenGL backend ({type(exc).__name__}: "
                          f"{one_line(exc, 200)}); {_gl.install_hint(name)}") from None
    return GLContext


class _Offscreen:
    """One OpenGL context, MuJoCo render context and scene of a fixed size."""

    def __init__(self, model: mujoco.MjModel, width: int, height: int, camera_id: int,
                 shadows: bool, antialias: bool = True) -> None:
        self._gl = None
        self._ctx = None
        cls = _context_class()
        samples = int(model.vis.quality.offsamples)
        try:
            self._gl = cls(width, height)
            self._gl.make_current()
            if not antialias:  # the context reads the multisample count once, when made
                model.vis.quality.offsamples = 0
            self._ctx = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_100)
        except Exception as exc:  # the GL stack raises anything
            self.close()
            raise RenderError(
                f"cannot create an OpenGL context with MUJOCO_GL={_gl.backend()} "
                f"({type(exc).__name__}: {one_line(exc, 200)}); {_gl.install_hint(_gl.backend())}"
            ) from None
        finally:
            model.vis.quality.offsamples = samples
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, self._ctx)
        self.model = model
        self.rect = mujoco.MjrRect(0, 0, width, height)
        self.scene = mujoco.MjvScene(model, maxgeom=max(1000, 4 * model.ngeom + 100))
        self.option = mujoco.MjvOption()
        self.perturb = mujoco.MjvPerturb()
        self.camera = mujoco.MjvCamera()
        if camera_id < 0:
            mujoco.mjv_defaultFreeCamera(model, self.camera)
        else:
            self.camera.type = mujoco.mjtCamera.mjCAMERA_FIXED
            self.camera.fixedcamid = camera_id
        self.shadows = bool(shadows)
        self.payload_geoms = payload_geoms(model)
        self._rgb = np.empty((height, width, 3), dtype=np.uint8)

    def aim(self, lookat: NDArray[np.float64], distance: float, azimuth: float,
            elevation: float) -> None:
        """Point a free camera: at ``lookat`` [m] from ``distance`` [m], angles in degrees."""
        cam = self.camera
        cam.type = mujoco.mjtCamera.mjCAMERA_FREE
        cam.lookat[:] = lookat
        cam.distance = distance
        cam.azimuth = azimuth
        cam.elevation = elevation

    def render(self, data: mujoco.MjData, ghost: mujoco.MjData | None,
               ghost_rgba: Sequence[float],
               payload_at: Mapping[int, tuple[NDArray[np.float64], NDArray[np.float64]]]
               | None = None) -> NDArray[np.uint8]:
        """The picture of ``data`` (and the translucent ``ghost``). ``payload_at``: the
        payload is not held now: each payload geom id → its (pos [m], 3×3 mat) in the
        world, where it lies (the ghost then draws none)."""
        scene = self.scene
        mujoco.mjv_updateScene(self.model, data, self.option, self.perturb, self.camera,
                               mujoco.mjtCatBit.mjCAT_ALL, scene)
        if self.payload_geoms:
            for i in range(scene.ngeom):
                geom = scene.geoms[i]
                if geom.objtype == mujoco.mjtObj.mjOBJ_GEOM and geom.objid in \
                        self.payload_geoms:
                    geom.rgba[:] = PAYLOAD_RGBA
                    if payload_at is not None:
                        pos, mat = payload_at[int(geom.objid)]
                        geom.pos[:] = pos
                        geom.mat[:] = mat.reshape(3, 3)
        if ghost is not None:
            first = scene.ngeom
            mujoco.mjv_addGeoms(self.model, ghost, self.option, self.perturb,
                                mujoco.mjtCatBit.mjCAT_DYNAMIC, scene)
            for i in range(first, scene.ngeom):
                geom = scene.geoms[i]
                if payload_at is not None and geom.objtype == mujoco.mjtObj.mjOBJ_GEOM \
                        and geom.objid in self.payload_geoms:
                    geom.rgba[:] = (0.0, 0.0, 0.0, 0.0)  # the ghost holds no payload now
                    geom.transparent = 1
                    continue
                geom.rgba[:] = ghost_rgba
                geom.size[:] = np.asarray(geom.size) * GHOST_SCALE
                geom.matid = -1
                geom.texid = -1
                geom.specular = 0.2
                geom.shininess = 0.3
                geom.emission = 0.25
                geom.reflectance = 0.0
                geom.castshadow = 0
                geom.transparent = 1
        scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = self.shadows
        scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = False
        self._gl.make_current()
        mujoco.mjr_render(self.rect, scene, self._ctx)
        mujoco.mjr_readPixels(self._rgb, None, self.rect, self._ctx)
        return np.flipud(self._rgb).copy()

    def close(self) -> None:
        if self._gl is not None:
            try:
                self._gl.make_current()
            except Exception:  # best effort while tearing down
                pass
        if self._ctx is not None:
            self._ctx.free()
            self._ctx = None
        if self._gl is not None:
            self._gl.free()
            self._gl = None


# --------------------------------------------------------------------------- framing


@dataclass(frozen=True)
class Framing:
    """A free camera fitted to a run (see :func:`frame_run`).

    The camera looks along the direction given by ``azimuth_deg`` and ``elevation_deg``
    (MuJoCo's free-camera convention) at ``lookat_m`` from ``distance_m``; when ``anchors_m``
    is set (a tracking close-up), frame ``k`` looks at ``anchors_m[k] + lookat_m``.

    Attributes:
        azimuth_deg, elevation_deg: view direction [deg].
        distance_m: camera distance from the look-at point [m].
        lookat_m: look-at point [m] (relative to the anchor when tracking).
        anchors_m: (n_frames, 3) per-frame anchor [m] (the plant's wrist centre), or ``None``.
        rect_px: (x0, y0, x1, y1), the part of the picture the arm was fitted into [px].
    """

    azimuth_deg: float
    elevation_deg: float
    distance_m: float
    lookat_m: tuple[float, float, float]
    anchors_m: NDArray[np.float64] | None = None
    rect_px: tuple[int, int, int, int] = (0, 0, 0, 0)

    def lookat(self, k: int) -> NDArray[np.float64]:
        base = np.asarray(self.lookat_m, dtype=np.float64)
        return base if self.anchors_m is None else base + self.anchors_m[k]


def _view_angles(model: mujoco.MjModel, camera: str) -> tuple[float, float]:
    """(azimuth, elevation) [deg] of a named camera, or of the model's free camera."""
    if camera == FREE_CAMERA:
        return float(model.vis.global_.azimuth), float(model.vis.global_.elevation)
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    mujoco.mj_camlight(model, data)
    forward = -data.cam_xmat[_camera_id(model, camera)].reshape(3, 3)[:, 2]
    azimuth = math.degrees(math.atan2(forward[1], forward[0]))
    elevation = math.degrees(math.asin(max(-1.0, min(1.0, forward[2]))))
    return azimuth, elevation


def _basis(azimuth: float, elevation: float
           ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """(forward, right, up) of MuJoCo's free camera (``mjv_updateCamera``)."""
    az, el = math.radians(azimuth), math.radians(elevation)
    forward = np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)])
    up = np.array([-math.sin(el) * math.cos(az), -math.sin(el) * math.sin(az), math.cos(el)])
    return forward, np.cross(forward, up), up


def _project(points: NDArray[np.float64], lookat: NDArray[np.float64], distance: float,
             basis: tuple[NDArray[np.float64], ...], focal_px: float, width: int, height: int
             ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    forward, right, up = basis
    rel = points - (lookat - distance * forward)
    z = rel @ forward
    zs = np.maximum(z, 1e-9)
    return width / 2 + focal_px * (rel @ right) / zs, height / 2 - focal_px * (rel @ up) / zs, z


def _fit(points: NDArray[np.float64], azimuth: float, elevation: float, fovy_deg: float,
         width: int, height: int, rect: tuple[int, int, int, int], fill: float,
         avoid: tuple[int, int, int, int] | None = None
         ) -> tuple[NDArray[np.float64], float]:
    """Look-at point and distance that put every point inside ``rect`` [px], the larger of
    its two extents filling ``fill`` of the rectangle, and none inside ``avoid`` [px] (a
    picture-in-picture drawn over ``rect``)."""
    if not np.all(np.isfinite(points)):  # else the search below doubles for ever
        raise ValueError("cannot frame the camera on non-finite positions (NaN angles in "
                         "the run?)")
    basis = _basis(azimuth, elevation)
    focal = (height / 2) / math.tan(math.radians(fovy_deg) / 2)
    x0, y0, x1, y1 = rect
    rw, rh = (x1 - x0) * fill, (y1 - y0) * fill
    cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
    lo_pts, hi_pts = points.min(axis=0), points.max(axis=0)
    lookat = (lo_pts + hi_pts) / 2
    span = float(np.linalg.norm(hi_pts - lo_pts)) + 1e-3
    near = 0.05 + span  # keep every point well in front of the camera

    def clear(u: NDArray[np.float64], v: NDArray[np.float64]) -> bool:
        if avoid is None:
            return True
        ax0, ay0, ax1, ay1 = avoid
        return not np.any((u >= ax0) & (u <= ax1) & (v >= ay0) & (v <= ay1))

    def fits(d: float) -> bool:
        u, v, z = _project(points, lookat, d, basis, focal, width, height)
        return bool(z.min() > 0.05 and u.max() - u.min() <= rw and v.max() - v.min() <= rh
                    and clear(u, v))

    distance = near
    for _ in range(6):
        lo, hi = 0.05, max(near, 1.0)
        while not fits(hi):
            hi *= 2.0
        if fits(lo):
            hi = lo
        for _ in range(40):
            mid = 0.5 * (lo + hi)
            lo, hi = (lo, mid) if fits(mid) else (mid, hi)
        distance = hi
        u, v, _ = _project(points, lookat, distance, basis, focal, width, height)
        du, dv = (u.min() + u.max()) / 2 - cx, (v.min() + v.max()) / 2 - cy
        lookat = lookat + basis[1] * du * distance / focal - basis[2] * dv * distance / focal
    for _ in range(40):  # round-off of the centring: back off until everything is inside
        u, v, z = _project(points, lookat, distance, basis, focal, width, height)
        if z.min() > 0.05 and u.min() >= x0 and u.max() <= x1 and v.min() >= y0 \
                and v.max() <= y1 and clear(u, v):
            break
        distance *= 1.02
    return lookat, float(distance)


WRIST_MAX_ELEVATION_DEG = 75.0


def _along_joint5(model: mujoco.MjModel, qadr: NDArray[np.int_], q_end: NDArray[np.float64],
                  side: tuple[float, float]) -> tuple[float, float]:
    """(azimuth, elevation) [deg] looking along joint 5's axis in the pose ``q_end`` [rad],
    from the side of the view ``side``: joint 5's rotation (and the payload's sag) then lies
    in the picture plane. Elevation is kept within ±75° (MuJoCo's free camera has no roll)."""
    data = mujoco.MjData(model)
    data.qpos[qadr] = q_end
    mujoco.mj_kinematics(model, data)
    axis = np.array(data.xaxis[model.joint(params.JOINT_NAMES[4]).id])
    if axis @ _basis(*side)[0] < 0.0:
        axis = -axis
    elevation = math.degrees(math.asin(max(-1.0, min(1.0, float(axis[2])))))
    elevation = max(-WRIST_MAX_ELEVATION_DEG, min(WRIST_MAX_ELEVATION_DEG, elevation))
    return math.degrees(math.atan2(axis[1], axis[0])), elevation


_BOX_CORNERS = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)],
                        dtype=np.float64)
WRIST_BODIES = ("link4", "link5", "link6", PAYLOAD_BODY)
"""Bodies a wrist close-up keeps in view (the spherical wrist, the flange and the payload)."""


def _geom_points(model: mujoco.MjModel, data: mujoco.MjData, geoms: NDArray[np.int_]
                 ) -> NDArray[np.float64]:
    """World coordinates of the corners of the bounding boxes of ``geoms`` [m]."""
    aabb = model.geom_aabb[geoms]  # centre and half-size in the geom frame
    local = aabb[:, None, :3] + _BOX_CORNERS[None] * aabb[:, None, 3:]
    rot = data.geom_xmat[geoms].reshape(-1, 3, 3)
    return (np.einsum("gij,gkj->gki", rot, local) + data.geom_xpos[geoms][:, None]).reshape(-1, 3)


def frame_run(model: mujoco.MjModel, q: ArrayLike, q_ref: ArrayLike | None = None, *,
              camera: str = "wide", width: int = 640, height: int = 480,
              rect: tuple[int, int, int, int] | None = None, fill: float = 0.94,
              samples: int = 90, avoid: tuple[int, int, int, int] | None = None) -> Framing:
    """Fit a camera to a run's own motion (plant ``q`` and reference ``q_ref``) [rad].

    ``"wide"``, ``"side"`` and ``"free"`` keep the direction of that camera (``free``: the
    model's default view) and choose look-at point and distance so that every geom of the arm
    (and payload) in every sampled pose, of both the arm and the ghost, lies inside ``rect``,
    the larger extent filling ``fill`` of it. ``"wrist"`` is a close-up that follows the
    plant's wrist centre (link 5) and keeps the wrist, the flange and the payload of both arms
    in view.

    Args:
        model: the scene model the run is drawn with.
        q, q_ref: (n, 6) joint angles [rad] (typically at the video's frame times).
        camera: ``"wide"``, ``"side"``, ``"wrist"`` or ``"free"``.
        width, height: picture size [px].
        rect: (x0, y0, x1, y1) [px] region the arm must stay in (default: the picture).
        fill: fraction of ``rect`` the arm fills along its tighter direction, (0, 1].
        samples: poses sampled from ``q`` (and ``q_ref``) for the fit (the ends are always in).
        avoid: (x0, y0, x1, y1) [px] inside ``rect`` that no sampled point may enter (an
            inset drawn over the picture); ``None`` for none.

    Returns:
        The :class:`Framing`.
    """
    qa = np.atleast_2d(np.asarray(q, dtype=np.float64))
    qr = None if q_ref is None else np.atleast_2d(np.asarray(q_ref, dtype=np.float64))
    if not 0.0 < fill <= 1.0:
        raise ValueError(f"fill must be in (0, 1], got {fill!r}")
    rect = (0, 0, width, height) if rect is None else tuple(int(v) for v in rect)
    if camera not in ("wide", "side", "wrist", FREE_CAMERA):
        _camera_id(model, camera)  # raises with the valid names
    tracking = camera == "wrist"
    azimuth, elevation = _view_angles(model, camera)
    qadr = np.array([model.jnt_qposadr[model.joint(n).id] for n in params.JOINT_NAMES])
    if tracking:
        azimuth, elevation = _along_joint5(model, qadr, qa[-1], _view_angles(model, "wide"))
    if tracking:
        bodies = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, b) for b in WRIST_BODIES]
        geoms = np.flatnonzero(np.isin(model.geom_bodyid, [b for b in bodies if b >= 0]))
    else:
        geoms = np.flatnonzero(model.geom_bodyid > 0)  # everything but the floor (world)
    wrist = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "link5")
    data = mujoco.MjData(model)

    def pose(qk: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        data.qpos[qadr] = qk
        mujoco.mj_kinematics(model, data)
        return _geom_points(model, data, geoms), data.xpos[wrist].copy()

    n = qa.shape[0]
    picks = np.unique(np.linspace(0, n - 1, min(n, max(2, samples))).round().astype(int))
    anchors = np.stack([pose(qa[k])[1] for k in range(n)]) if tracking else None
    cloud = []
    for k in picks:
        for log in (qa, qr):
            if log is None:
                continue
            pts, _ = pose(log[k])
            cloud.append(pts - anchors[k] if tracking else pts)
    lookat, distance = _fit(np.concatenate(cloud), azimuth, elevation,
                            float(model.vis.global_.fovy), width, height, rect, fill, avoid)
    return Framing(azimuth, elevation, distance, tuple(float(x) for x in lookat), anchors,
                   rect)  # type: ignore[arg-type]


# --------------------------------------------------------------------------- text overlay


@dataclass(frozen=True)
class Overlay:
    """What the text band at the top of a frame says (time and errors are filled in per frame).

    The band is a margin: the camera is framed so that the arm stays below it.

    Attributes:
        controller: controller label, e.g. ``"PD-CTC"`` or ``"FLC"``.
        scenario: scenario label, e.g. ``"payload"``.
        show_error: show ``max |e|`` over the joints and joint 5's error [deg], and the
            error at the tool: position [mm] and orientation [deg] of the tool point
            ``tool_m`` against the reference arm's (needs q_ref).
        legend: say what the ghost (and the payload) is.
        tool_m: the tool point in the flange frame [m] (default the flange).
    """

    controller: str = ""
    scenario: str = ""
    show_error: bool = True
    legend: bool = True
    tool_m: tuple[float, float, float] = (0.0, 0.0, 0.0)


def _font_file(name: str) -> str | None:
    spec = importlib_util.find_spec("matplotlib")  # locate only: matplotlib is not imported
    if spec is None or not spec.submodule_search_locations:
        return None
    path = Path(spec.submodule_search_locations[0]) / "mpl-data" / "fonts" / "ttf" / name
    return str(path) if path.is_file() else None


_Span = tuple[str, tuple[int, int, int], bool]  # text, colour, bold


class _Painter:
    """Burns a semi-transparent text band across the top of frames (Pillow): rows, each
    with a left and a right part; a row whose two parts do not fit side by side (a narrow
    panel) puts its right part on a line of its own below, so no text is drawn over other
    text (:meth:`lines`)."""

    BOX_RGBA = (12, 16, 22, 185)
    TEXT_RGB = (245, 245, 245)
    DIM_RGB = (185, 195, 205)
    ROWS = 2

    def __init__(self, width: int, height: int) -> None:
        from PIL import ImageFont

        self.px = max(8, round(min(height, 0.75 * width) / 30))  # 16 px at 640 × 480
        self.pad = max(3, self.px // 2)
        self.line = round(self.px * 1.3)

        def font(file: str, size: int) -> Any:
            path = _font_file(file)
            if path is not None:
                return ImageFont.truetype(path, size)
            return ImageFont.load_default(size=size)

        self.bold = font("DejaVuSans-Bold.ttf", self.px)
        self.mono = font("DejaVuSansMono.ttf", self.px)
        self.width, self.height = width, height

    @property
    def band_px(self) -> int:
        """Height of a two-line text band [px] (:meth:`band_for` of 2)."""
        return self.band_for(self.ROWS)

    def band_for(self, n_lines: int) -> int:
        """Height of a band of ``n_lines`` text lines [px] (at most a third of the frame):
        the arm is framed below it."""
        return min(self.height // 3, n_lines * self.line + 2 * self.pad)

    def fits_side_by_side(self, left: Sequence[_Span], right: Sequence[_Span]) -> bool:
        """Do a row's left and right parts fit on one line, two spaces apart?"""
        if not left or not right:
            return True
        room = self.width - 2 * self.pad - self.mono.getlength("  ")
        return self._length(left) + self._length(right) <= room

    def lines(self, rows: Sequence[tuple[Sequence[_Span], Sequence[_Span]]]
              ) -> list[tuple[Sequence[_Span], Sequence[_Span]]]:
        """The text lines of ``rows``: a row as one line, or as two (its right part below)
        where its parts would overlap."""
        out: list[tuple[Sequence[_Span], Sequence[_Span]]] = []
        for left, right in rows:
            if self.fits_side_by_side(left, right):
                out.append((left, right))
            else:
                out += [(left, []), ([], right)]
        return out

    def _length(self, spans: Sequence[_Span]) -> float:
        gap = self.mono.getlength("  ")
        return sum((self.bold if b else self.mono).getlength(t) for t, _, b in spans) \
            + gap * max(0, len(spans) - 1)

    def draw(self, frame: NDArray[np.uint8],
             rows: Sequence[tuple[Sequence[_Span], Sequence[_Span]]],
             band: int | None = None) -> None:
        """Burn ``rows`` (laid out by :meth:`lines`) into a band of ``band`` px (default:
        as many lines as they take) at the top of ``frame``."""
        from PIL import Image, ImageDraw

        lines = self.lines(rows)
        band = self.band_for(len(lines)) if band is None else band
        layer = Image.new("RGBA", (self.width, band), self.BOX_RGBA)
        pen = ImageDraw.Draw(layer)
        gap = self.mono.getlength("  ")
        y = self.pad
        for left, right in lines:
            for spans, x in ((left, float(self.pad)),
                             (right, self.width - self.pad - self._length(right))):
                for text, rgb, bold in spans:
                    f = self.bold if bold else self.mono
                    pen.text((x, y), text, font=f, fill=(*rgb, 255))
                    x += f.getlength(text) + gap
            y += self.line
        over = np.asarray(layer, dtype=np.float32)
        region = frame[:band].astype(np.float32)
        alpha = over[..., 3:4] / 255.0
        frame[:band] = np.clip(region * (1.0 - alpha) + over[..., :3] * alpha + 0.5,
                               0, 255).astype(np.uint8)

    def tag(self, frame: NDArray[np.uint8], x: int, y: int, text: str) -> None:
        """A small label on a dark box with its bottom-left corner at pixel (x, y)."""
        from PIL import Image, ImageDraw

        w = int(self.mono.getlength(text)) + 2 * self.pad
        h = self.line + self.pad
        x0, y0 = max(0, x), max(0, y - h)
        x1, y1 = min(self.width, x0 + w), min(self.height, y0 + h)
        if x1 <= x0 or y1 <= y0:
            return
        layer = Image.new("RGBA", (x1 - x0, y1 - y0), self.BOX_RGBA)
        ImageDraw.Draw(layer).text((self.pad, self.pad // 2), text, font=self.mono,
                                   fill=(*self.TEXT_RGB, 255))
        over = np.asarray(layer, dtype=np.float32)
        region = frame[y0:y1, x0:x1].astype(np.float32)
        alpha = over[..., 3:4] / 255.0
        frame[y0:y1, x0:x1] = np.clip(region * (1.0 - alpha) + over[..., :3] * alpha + 0.5,
                                      0, 255).astype(np.uint8)


def _overlay_rows(overlay: Overlay, t: float, q: NDArray[np.float64],
                  q_ref: NDArray[np.float64] | None, ghost: bool, payload: bool,
                  held_s: tuple[float, float] | None = None
                  ) -> list[tuple[list[_Span], list[_Span]]]:
    text = _Painter.TEXT_RGB
    title = "  ·  ".join(s for s in (overlay.controller, overlay.scenario) if s)
    top_left: list[_Span] = [(title, text, True)] if title else []
    top_right: list[_Span] = [(f"t = {t:6.3f} s", text, False)]
    bottom_left: list[_Span] = []
    if overlay.show_error and q_ref is not None:
        e_deg = np.degrees(q_ref - q)
        pos_mm, ori_deg = tool_errors(q, q_ref, overlay.tool_m)
        bottom_left += [(f"max|e| {np.max(np.abs(e_deg)):7.3f}°", text, False),
                        (f"e5 {e_deg[4]:+7.3f}°", text, False),
                        (f"tool {float(pos_mm):6.2f} mm {float(ori_deg):5.2f}°", text, False)]
    bottom_right: list[_Span] = []
    if overlay.legend:
        if ghost:
            rgb = tuple(int(round(255 * c)) for c in GHOST_RGBA[:3])
            bottom_right.append(("■ reference", rgb, False))  # type: ignore[arg-type]
        if payload:
            rgb = tuple(int(round(255 * c)) for c in PAYLOAD_RGBA[:3])
            name = "■ payload" if held_s is None else \
                f"■ payload, held {held_s[0]:.2f}–{held_s[1]:.2f} s"
            bottom_right.append((name, rgb, False))  # type: ignore[arg-type]
    return [(top_left, top_right), (bottom_left, bottom_right)]


def _band_px(overlay: Overlay | None, width: int, height: int, *, ghost: bool,
             payload: bool, has_ref: bool, held_s: tuple[float, float] | None = None) -> int:
    """Height [px] of the band ``overlay`` needs in a ``width``-px panel: its lines laid out
    with a sample of its rows (their numbers have fixed widths), 0 without an overlay."""
    if overlay is None:
        return 0
    painter = _Painter(width, height)
    sample = _overlay_rows(overlay, 0.0, np.zeros(6), np.zeros(6) if has_ref else None,
                           ghost, payload, held_s)
    return painter.band_for(len(painter.lines(sample)))


def _held(held_s: Any) -> tuple[float, float] | None:
    """``(t_grasp, t_release)`` [s] of a payload held for part of the run, or ``None``."""
    if held_s is None:
        return None
    try:
        t0, t1 = (float(x) for x in held_s)
    except (TypeError, ValueError):
        raise ValueError(f"held_s must be (t_grasp, t_release) [s], got "
                         f"{short_repr(held_s)}") from None
    if not (math.isfinite(t0) and math.isfinite(t1) and t0 <= t1):
        raise ValueError(f"held_s must be two finite times t_grasp <= t_release [s], got "
                         f"{short_repr(held_s)}")
    return t0, t1


def _lying_payload(model: mujoco.MjModel, qadr: NDArray[np.intp], time_s: NDArray[np.float64],
                   q: NDArray[np.float64], held_s: tuple[float, float] | None
                   ) -> tuple[dict, dict] | None:
    """The payload geoms' world poses (pos [m], 3×3 mat as 9 numbers) at the grasp and at
    the release: where the payload lies before and after it is held."""
    geoms = payload_geoms(model)
    if held_s is None or not geoms:
        return None
    data = mujoco.MjData(model)
    out = []
    for t in held_s:
        data.qpos[qadr] = resample(time_s, q, np.array([min(max(t, time_s[0]), time_s[-1])]))[0]
        mujoco.mj_kinematics(model, data)
        out.append({g: (data.geom_xpos[g].copy(), data.geom_xmat[g].copy()) for g in geoms})
    return out[0], out[1]


# --------------------------------------------------------------------------- panels

INSETS = ("wrist",)
"""Close-up insets a panel can carry (``inset=``)."""
INSET_LABELS = {"wrist": "wrist close-up"}
"""What each inset's label says."""


@dataclass(frozen=True)
class _Layout:
    band: int  # text band height [px] (0: no overlay)
    main: tuple[int, int, int, int]  # rect the arm is framed into, beside the inset
    inset: tuple[int, int, int, int] | None  # rect of the close-up picture
    full: tuple[int, int, int, int] | None = None  # the whole picture below the band: the
    # arm framed into it around the inset (a picture-in-picture), when that frames it larger


def _layout(width: int, height: int, overlay: bool, inset: str | None,
            band: int | None = None) -> _Layout:
    """Where the band, the arm and the inset go; ``band`` [px] the text band's height
    (default two lines, :func:`_band_px` for a given overlay)."""
    if band is None or not overlay:
        band = _Painter(width, height).band_px if overlay else 0
    margin = max(2, round(0.02 * height))
    if inset is None:
        return _Layout(band, (margin, band + margin, width - margin, height - margin), None)
    side = 2 * round(min(0.36 * width, 0.5 * (height - band)) / 2)
    ix1, iy0 = width - margin, band + margin
    box = (ix1 - side, iy0, ix1, iy0 + side)
    return _Layout(band, (margin, band + margin, box[0] - margin, height - margin), box,
                   (margin, band + margin, width - margin, height - margin))


def _frame_main(model: mujoco.MjModel, q: NDArray[np.float64], q_ref: NDArray[np.float64] | None,
                layout: _Layout, *, camera: str, width: int, height: int, samples: int = 90
                ) -> Framing:
    """The main camera of a panel: the arm framed into the rect beside the inset, or into the
    whole picture around it (the inset then covers a corner the motion never enters),
    whichever draws the arm larger (the nearer camera: both look the same way)."""
    beside = frame_run(model, q, q_ref, camera=camera, width=width, height=height,
                       rect=layout.main, samples=samples)
    if layout.inset is None or layout.full is None:
        return beside
    m = max(2, round(0.02 * height))
    x0, y0, x1, y1 = layout.inset
    around = frame_run(model, q, q_ref, camera=camera, width=width, height=height,
                       rect=layout.full, samples=samples, avoid=(x0 - m, y0 - m, x1, y1 + m))
    return around if around.distance_m < beside.distance_m else beside


class _Panel:
    """One run drawn into one (width × height) picture: arm, ghost, overlay, inset."""

    def __init__(self, model: mujoco.MjModel, time_s: NDArray[np.float64],
                 q: NDArray[np.float64], q_ref: NDArray[np.float64] | None,
                 times: NDArray[np.float64], *, width: int, height: int, camera: str,
                 overlay: Overlay | None, ghost: bool, ghost_rgba: Sequence[float],
                 shadows: bool, framing: bool = True, inset: str | None = None,
                 fits: tuple[Framing | None, Framing | None] | None = None,
                 antialias: bool = True, band: int | None = None,
                 held_s: tuple[float, float] | None = None) -> None:
        self.model = model
        self.qadr = np.array([model.jnt_qposadr[model.joint(n).id] for n in params.JOINT_NAMES])
        self.times = times
        self.q = resample(time_s, q, times)
        self.q_ref = None if q_ref is None else resample(time_s, q_ref, times)
        self.inset_name = inset
        self.has_payload = bool(payload_geoms(model))
        self.ghost_on = bool(ghost and q_ref is not None)
        self.held_s = _held(held_s) if self.has_payload else None
        self._lying = _lying_payload(model, self.qadr, time_s, q, self.held_s)
        if band is None:
            band = _band_px(overlay, width, height, ghost=self.ghost_on,
                            payload=self.has_payload, has_ref=self.q_ref is not None,
                            held_s=self.held_s)
        self.layout = _layout(width, height, overlay is not None, inset, band)
        if fits is None:
            fits = self.fit(camera, framing, width, height)
        self.framing, self.inset_framing = fits
        self.data = mujoco.MjData(model)
        self.ghost = mujoco.MjData(model) if self.ghost_on else None
        self.ghost_rgba = tuple(float(c) for c in ghost_rgba)
        self.overlay = overlay
        self.painter = _Painter(width, height) if overlay is not None or inset else None
        self.view = _Offscreen(model, width, height, _camera_id(model, camera), shadows,
                               antialias)
        self.inset_view = None
        if self.layout.inset is not None:
            x0, y0, x1, y1 = self.layout.inset
            try:
                self.inset_view = _Offscreen(model, x1 - x0, y1 - y0, -1, shadows, antialias)
            except BaseException:
                self.view.close()
                raise

    def fit(self, camera: str, framing: bool, width: int, height: int
            ) -> tuple[Framing | None, Framing | None]:
        """The cameras (main, inset) fitted to this panel's motion."""
        ref = self.q_ref if self.ghost_on else None
        main = _frame_main(self.model, self.q, ref, self.layout, camera=camera, width=width,
                           height=height) if framing else None
        inset = None
        if self.layout.inset is not None:
            x0, y0, x1, y1 = self.layout.inset
            inset = frame_run(self.model, self.q, ref, camera="wrist", width=x1 - x0,
                              height=y1 - y0, fill=0.9)
        return main, inset

    def _pose(self, k: int) -> None:
        self.data.qpos[self.qadr] = self.q[k]
        mujoco.mj_kinematics(self.model, self.data)
        mujoco.mj_comPos(self.model, self.data)
        mujoco.mj_camlight(self.model, self.data)
        if self.ghost is not None:
            self.ghost.qpos[self.qadr] = self.q_ref[k]
            mujoco.mj_kinematics(self.model, self.ghost)

    def frame(self, k: int) -> NDArray[np.uint8]:
        self._pose(k)
        if self.framing is not None:
            f = self.framing
            self.view.aim(f.lookat(k), f.distance_m, f.azimuth_deg, f.elevation_deg)
        lying = self.payload_at(float(self.times[k]))
        img = self.view.render(self.data, self.ghost, self.ghost_rgba, lying)
        if self.inset_view is not None and self.inset_framing is not None:
            f = self.inset_framing
            self.inset_view.aim(f.lookat(k), f.distance_m, f.azimuth_deg, f.elevation_deg)
            close = self.inset_view.render(self.data, self.ghost, self.ghost_rgba, lying)
            x0, y0, x1, y1 = self.layout.inset  # type: ignore[misc]
            close[:2], close[-2:], close[:, :2], close[:, -2:] = 235, 235, 235, 235
            img[y0:y1, x0:x1] = close
            if self.painter is not None:
                self.painter.tag(img, x0 + 2, y1 - 2, INSET_LABELS[self.inset_name])
        if self.painter is not None and self.overlay is not None:
            q_ref = None if self.q_ref is None else self.q_ref[k]
            self.painter.draw(img, _overlay_rows(self.overlay, float(self.times[k]),
                                                 self.q[k], q_ref, self.ghost is not None,
                                                 self.has_payload, self.held_s),
                              self.layout.band)
        return img

    def payload_at(self, t: float
                   ) -> dict[int, tuple[NDArray[np.float64], NDArray[np.float64]]] | None:
        """Where the payload lies at ``t`` [s] when it is not held (``None``: held, or held
        all run long): before the grasp where it was picked up, from the release on where
        it was put down."""
        if self._lying is None or self.held_s is None:
            return None
        t0, t1 = self.held_s
        if t < t0:
            return self._lying[0]
        return self._lying[1] if t >= t1 else None

    def close(self) -> None:
        self.view.close()
        if self.inset_view is not None:
            self.inset_view.close()


def _model_for(model: mujoco.MjModel | None, payload: Payload | None) -> mujoco.MjModel:
    if model is None:
        return load_model(scene=True, payload=payload)
    if not isinstance(model, mujoco.MjModel):
        raise ValueError(f"model must be a mujoco.MjModel or None, got {type(model).__name__}")
    if payload is not None:
        raise ValueError("pass either model or payload (payload only builds the default "
                         "model), not both")
    return model


def _common(model: mujoco.MjModel, fps: Any, width: Any, height: Any, camera: Any,
            overlay: Any, ghost_rgba: Any) -> tuple[float, int, int, tuple[float, ...]]:
    fps = check_fps(fps)
    width = _size("width", width, int(model.vis.global_.offwidth))
    height = _size("height", height, int(model.vis.global_.offheight))
    _camera_id(model, camera)
    if overlay is not None and not isinstance(overlay, Overlay):
        raise ValueError(f"overlay must be a pumactl.render.Overlay or None, "
                         f"got {type(overlay).__name__}")
    try:
        rgba = tuple(float(c) for c in ghost_rgba)
    except (TypeError, ValueError):
        rgba = ()
    if len(rgba) != 4 or not all(0.0 <= c <= 1.0 for c in rgba):
        raise ValueError(f"ghost_rgba must be 4 numbers in [0, 1], got {short_repr(ghost_rgba)}")
    return fps, width, height, rgba


def _inset(value: Any) -> str | None:
    if value is None or value in INSETS:
        return value
    raise ValueError(f"inset must be None or one of {list(INSETS)}, got {short_repr(value)}")


def _tile(tiles: Sequence[NDArray[np.uint8]], columns: int, width: int, height: int
          ) -> NDArray[np.uint8]:
    if len(tiles) == 1:
        return tiles[0]
    rows = math.ceil(len(tiles) / columns)
    img = np.zeros((rows * height, columns * width, 3), dtype=np.uint8)
    for i, tile in enumerate(tiles):
        r, c = divmod(i, columns)
        if c > 0:
            tile[:, :2] = 20  # a thin dark seam between panels
        img[r * height:(r + 1) * height, c * width:(c + 1) * width] = tile
    return img


def _iterate(panels: list[_Panel], columns: int, width: int, height: int,
             step: Callable[[int], None], frames: range | None = None
             ) -> Iterator[NDArray[np.uint8]]:
    frames = range(panels[0].times.size) if frames is None else frames
    try:
        for done, k in enumerate(frames, start=1):
            img = _tile([panel.frame(k) for panel in panels], columns, width, height)
            step(done)
            yield img
    finally:
        for panel in panels:
            panel.close()


# --------------------------------------------------------------------------- public API


def render_frames(
    model: mujoco.MjModel | None,
    time_s: ArrayLike,
    q: ArrayLike,
    *,
    q_ref: ArrayLike | None = None,
    fps: float = DEFAULT_FPS,
    width: int = 640,
    height: int = 480,
    camera: str = "wide",
    overlay: Overlay | None = None,
    payload: Payload | None = None,
    ghost: bool = True,
    ghost_rgba: Sequence[float] = GHOST_RGBA,
    shadows: bool = True,
    framing: bool = True,
    inset: str | None = None,
    antialias: bool = True,
    progress: ProgressArg = None,
    held_s: tuple[float, float] | None = None,
) -> NDArray[np.uint8]:
    """Render a logged run at the video's frame rate (see the frame-count rule above).

    Args:
        model: a scene model (:func:`pumactl.model.load_model` with ``scene=True``), or
            ``None`` to load one with ``payload``.
        time_s: (n,) strictly increasing log times [s] (e.g. 1 kHz physics steps).
        q: (n, 6) joint angles of the arm [rad].
        q_ref: (n, 6) reference joint angles [rad], drawn as a translucent ghost; or ``None``.
        fps: frame rate [frames/s], 0 < fps ≤ 240.
        width, height: frame size [px]: positive, even, at most the model's offscreen buffer
            (``model.vis.global_.offwidth`` × ``offheight``, 1920 × 1080 in scene.xml).
        camera: ``"wide"``, ``"side"``, ``"wrist"`` (a close-up that follows the wrist) or
            ``"free"`` (the model's default view direction).
        overlay: an :class:`Overlay` to burn time, labels and errors [deg] into a band at the
            top of each frame; ``None`` for none.
        payload: payload of the model loaded when ``model`` is ``None``.
        ghost: draw the reference arm (needs ``q_ref``).
        ghost_rgba: the ghost's colour, 4 numbers in [0, 1].
        shadows: render shadows (about half the frame rate with software OpenGL).
        framing: fit the camera to this run's motion (:func:`frame_run`), so that the whole
            arm, ghost and payload stay in view below the overlay band; ``False`` uses the
            model's camera as it is.
        inset: ``"wrist"`` adds a close-up of the wrist in the top-right corner (the arm is
            framed beside it); ``None`` for none.
        antialias: multisample as the model says (``vis.quality.offsamples``, 4 in
            scene.xml); ``False`` renders without, about twice as fast in software OpenGL.
        progress: ``True`` for a tqdm bar, or ``callback(done, total)``; off by default.
        held_s: ``(t_grasp, t_release)`` [s] of a payload held for part of the run (a
            SimResult's ``extra["payload_held"]``): the payload rides on the flange from the
            grasp to the release, lies where it was picked up before and where it was put
            down after, and the legend says when it was held; ``None``: held all run long.

    Returns:
        (n_frames, height, width, 3) ``uint8`` RGB frames.

    Raises:
        ValueError: a bad argument (the message names it).
        RenderError: no usable OpenGL backend.
    """
    model = _model_for(model, payload)
    t, qa, qr = _log(time_s, q, q_ref)
    fps, width, height, rgba = _common(model, fps, width, height, camera, overlay, ghost_rgba)
    inset = _inset(inset)
    times = frame_times(t, fps)
    step, close = _progress(progress, times.size, "render")
    panel = _Panel(model, t, qa, qr, times, width=width, height=height, camera=camera,
                   overlay=overlay, ghost=bool(ghost), ghost_rgba=rgba, shadows=shadows,
                   framing=bool(framing), inset=inset, antialias=bool(antialias),
                   held_s=_held(held_s))
    try:
        out = np.empty((times.size, height, width, 3), dtype=np.uint8)
        for k, img in enumerate(_iterate([panel], 1, width, height, step)):
            out[k] = img
    finally:
        close()
    return out


def _video_options(options: VideoOptions | None, changes: Mapping[str, Any],
                   caller: str) -> VideoOptions:
    """``options`` (default :class:`VideoOptions`) with the keyword arguments ``changes``."""
    if options is None:
        options = VideoOptions()
    elif not isinstance(options, VideoOptions):
        raise ValueError(f"options must be a VideoOptions, got {short_repr(options)}")
    names = [f.name for f in dataclasses.fields(VideoOptions)]
    unknown = sorted(set(changes) - set(names))
    if unknown:
        raise TypeError(f"{caller}() got an unexpected keyword argument {unknown[0]!r} "
                        f"(video options: {', '.join(names)})")
    return dataclasses.replace(options, **changes) if changes else options


def render_run_video(
    path: str | os.PathLike[str],
    time_s: ArrayLike,
    q: ArrayLike,
    q_ref: ArrayLike | None = None,
    *,
    controller: str = "",
    scenario: str = "",
    model: mujoco.MjModel | None = None,
    payload: Payload | None = None,
    options: VideoOptions | None = None,
    overwrite: bool = False,
    progress: ProgressArg = None,
    tool_m: ArrayLike | None = None,
    held_s: tuple[float, float] | None = None,
    **changes: Any,
) -> Path:
    """Render one run straight to a video file (frames are streamed, not kept in memory).

    Args:
        path: output ``.mp4`` (or ``.mov``/``.mkv``); never replaced unless ``overwrite``.
        time_s, q, q_ref: the log, as in :func:`render_frames` [s], [rad].
        controller, scenario: labels for the overlay (e.g. ``"PD-CTC"``, ``"payload"``).
        model, payload: the scene model, or ``None`` to load one with ``payload``.
        options: the :class:`VideoOptions` (default ones if ``None``).
        overwrite: replace an existing file.
        progress: ``True`` for a tqdm bar, or ``callback(done, total)``; off by default.
        changes: :class:`VideoOptions` fields by name (e.g. ``fps=60``), replacing those of
            ``options``.
        tool_m: the tool point of the overlay's tool error, in the flange frame [m] (default
            the flange).
        held_s: when a payload is held, as in :func:`render_frames`.

    Returns:
        The path written.

    Raises:
        ValueError: a bad argument (the message names it).
        FileExistsError: ``path`` exists and ``overwrite`` is ``False``.
        RenderError: no usable OpenGL backend or ffmpeg.
    """
    return render_comparison_video(
        path, [{"label": controller, "scenario": scenario, "time_s": time_s, "q": q,
                "q_ref": q_ref, "model": model, "payload": payload, "tool_m": tool_m,
                "held_s": held_s}],
        _video_options(options, changes, "render_run_video"), overwrite=overwrite,
        progress=progress)


def render_result_video(path: str | os.PathLike[str], result: Any,
                        options: VideoOptions | None = None, *, overwrite: bool = False,
                        progress: ProgressArg = None, **changes: Any) -> Path:
    """:func:`render_run_video` of a :class:`pumactl.simulate.SimResult`: its labels, its
    reference as the ghost, its tool point, its scenario's payload and, on a path that
    grasps, the times the payload was held (``extra["payload_held"]``)."""
    return render_comparison_video(path, [result], _video_options(
        options, changes, "render_result_video"), overwrite=overwrite, progress=progress)


_RUN_KEYS = ("label", "scenario", "time_s", "q", "q_ref", "model", "payload", "tool_m",
             "held_s")


def _run_field(run: Any, key: str) -> Any:
    if isinstance(run, Mapping):
        if key == "q_ref" and "q_ref" not in run:
            return run.get("q_d")
        return run.get(key)
    if key == "q_ref" and not hasattr(run, "q_ref"):
        return getattr(run, "q_d", None)
    if key == "label" and not hasattr(run, "label"):
        from pumactl.controllers.registry import label

        name = getattr(run, "controller", None)
        return label(name) if isinstance(name, str) else name
    if key == "scenario" and hasattr(run, "scenario_name"):
        return run.scenario_name
    if key == "held_s" and not hasattr(run, "held_s"):  # a SimResult's payload_held
        held = (getattr(run, "extra", None) or {}).get("payload_held")
        return None if not isinstance(held, Mapping) else (held["from_s"], held["to_s"])
    if key == "payload" and not hasattr(run, "payload"):
        scen = getattr(run, "scenario", None)
        desc = scen.get("payload") if isinstance(scen, Mapping) else None
        if isinstance(desc, Mapping) and float(desc.get("mass_kg", 0.0)) > 0.0:
            return Payload(float(desc["mass_kg"]), tuple(desc["pos_m"]))
        return None
    return getattr(run, key, None)


def default_workers(n_frames: int, n_panels: int) -> int:
    """Processes :func:`render_comparison_video` uses by default: every usable core (at most
    4) once there are at least 120 panel-frames to render (below that, starting the processes
    costs more than it saves), else 1."""
    return max(1, min(4, usable_cores())) if n_frames * n_panels >= 120 else 1


def render_comparison_video(
    path: str | os.PathLike[str],
    runs: Sequence[Any],
    options: VideoOptions | None = None,
    *,
    overwrite: bool = False,
    progress: ProgressArg = None,
    **changes: Any,
) -> Path:
    """Render several runs side by side (one panel each, tiled in a grid) into one video.

    Args:
        path: output ``.mp4`` (or ``.mov``/``.mkv``); never replaced unless ``overwrite``.
        runs: mappings or objects with ``label`` (e.g. ``"PD-CTC"``), ``time_s`` (n,) [s],
            ``q`` (n, 6) [rad] and ``q_ref`` (n, 6) [rad] (or ``None``); optionally
            ``scenario`` (a label), ``model`` (a scene model) or ``payload``. A
            :class:`pumactl.simulate.SimResult` works as it is (``controller``, ``q_d``,
            ``scenario_name`` and the scenario's payload are used). All runs must share the
            same time axis.
        options: the :class:`VideoOptions` (default ones if ``None``).
        overwrite: replace an existing file.
        progress: ``True`` for a tqdm bar, or ``callback(done, total)``; off by default.
        changes: :class:`VideoOptions` fields by name (e.g. ``fps=60``), replacing those of
            ``options``.

    Returns:
        The path written.

    Raises:
        ValueError: a bad argument, or runs on different time axes (the message names it).
        FileExistsError: ``path`` exists and ``overwrite`` is ``False``.
        RenderError: no usable OpenGL backend or ffmpeg.
        KeyboardInterrupt: passed on after the workers and ffmpeg are stopped and every
            partial file is removed.
    """
    job = start_comparison_video(
        path, runs, _video_options(options, changes, "render_comparison_video"),
        overwrite=overwrite, progress=progress)
    return job.wait()


def start_comparison_video(
    path: str | os.PathLike[str],
    runs: Sequence[Any],
    options: VideoOptions | None = None,
    *,
    overwrite: bool = False,
    progress: ProgressArg = None,
    **changes: Any,
) -> VideoJob:
    """Start :func:`render_comparison_video` and return at once: the frames are rendered
    by worker processes while the caller does other work; ``job.wait()`` finishes the file
    (``job.cancel()`` stops the workers and removes every partial file). Arguments as for
    :func:`render_comparison_video`; with one worker the rendering happens in ``wait()``.
    """
    opts = _video_options(options, changes, "start_comparison_video")
    fps, width, height, columns, camera = (opts.fps, opts.width, opts.height, opts.columns,
                                           opts.camera)
    overlay, ghost, shadows, framing, inset = (opts.overlay, opts.ghost, opts.shadows,
                                               opts.framing, opts.inset)
    antialias, workers = opts.antialias, opts.workers
    target = _target(path, overwrite)
    if isinstance(runs, (str, bytes, Mapping)) or not isinstance(runs, Sequence) or not runs:
        raise ValueError(f"runs must be a non-empty list of runs, got {short_repr(runs)}")
    if columns is None:
        columns = len(runs)
    if isinstance(columns, bool) or not isinstance(columns, (int, np.integer)) or columns < 1:
        raise ValueError(f"columns must be an integer >= 1, got {short_repr(columns)}")
    columns = min(int(columns), len(runs))
    inset = _inset(inset)
    if workers is not None and (isinstance(workers, bool) or
                                not isinstance(workers, (int, np.integer)) or workers < 1):
        raise ValueError(f"workers must be None or an integer >= 1, got {short_repr(workers)}")
    fields = []
    for i, run in enumerate(runs):
        f = {key: _run_field(run, key) for key in _RUN_KEYS}
        for key in ("time_s", "q"):
            if f[key] is None:
                raise ValueError(f"runs[{i}] has no {key!r}")
        try:
            f["time_s"], f["q"], f["q_ref"] = _log(f["time_s"], f["q"], f["q_ref"])
        except ValueError as exc:
            raise ValueError(f"runs[{i}]: {exc}") from None
        f["model"] = _model_for(f["model"], f["payload"])
        try:
            f["held_s"] = _held(f["held_s"])
        except ValueError as exc:
            raise ValueError(f"runs[{i}]: {exc}") from None
        fields.append(f)
    t0 = fields[0]["time_s"]
    for i, f in enumerate(fields[1:], start=1):
        t = f["time_s"]
        if t.shape != t0.shape or not np.allclose(t, t0, rtol=0.0, atol=1e-9):
            raise ValueError(
                f"runs must share one time axis: runs[{i}].time_s ({t.size} samples, "
                f"{t[0]:g}…{t[-1]:g} s) differs from runs[0].time_s ({t0.size} samples, "
                f"{t0[0]:g}…{t0[-1]:g} s)"
            )
    fps, width, height, rgba = _common(fields[0]["model"], fps, width, height, camera, None,
                                       GHOST_RGBA)
    for f in fields[1:]:
        _common(f["model"], fps, width, height, camera, None, GHOST_RGBA)
    times = frame_times(t0, fps)
    spec = {"fields": fields, "times": times, "width": width, "height": height,
            "camera": camera, "overlay": bool(overlay), "ghost": bool(ghost), "rgba": rgba,
            "shadows": bool(shadows), "inset": inset, "columns": columns,
            "antialias": bool(antialias)}
    spec["fits"] = _shared_fits(spec, bool(framing))
    n_workers = default_workers(times.size, len(fields)) if workers is None else int(workers)
    n_workers = max(1, min(n_workers, times.size // 2 or 1))
    job = VideoJob(target, spec, fps, n_workers, bool(overwrite), progress)
    job.start()
    return job


def _field_overlay(spec: dict[str, Any], f: dict[str, Any]) -> Overlay | None:
    """The overlay of one run's panel (``None`` when the video has none)."""
    if not spec["overlay"]:
        return None
    tool = (0.0, 0.0, 0.0) if f.get("tool_m") is None else tuple(float(x) for x in f["tool_m"])
    return Overlay(controller=str(f["label"] or ""), scenario=str(f["scenario"] or ""),
                   tool_m=tool)  # type: ignore[arg-type]


def _spec_band(spec: dict[str, Any]) -> int:
    """The text band every panel of a video shares [px]: the tallest any panel needs, so
    that one framing fits them all."""
    return max(_band_px(_field_overlay(spec, f), spec["width"], spec["height"],
                        ghost=bool(spec["ghost"] and f["q_ref"] is not None),
                        payload=bool(payload_geoms(f["model"])),
                        has_ref=f["q_ref"] is not None, held_s=_held(f["held_s"]))
               for f in spec["fields"])


def _build_panels(spec: dict[str, Any]) -> list[_Panel]:
    panels: list[_Panel] = []
    band = _spec_band(spec)
    try:
        for f, fits in zip(spec["fields"], spec["fits"], strict=True):
            ov = _field_overlay(spec, f)
            panels.append(_Panel(f["model"], f["time_s"], f["q"], f["q_ref"], spec["times"],
                                 width=spec["width"], height=spec["height"],
                                 camera=spec["camera"], overlay=ov, ghost=spec["ghost"],
                                 ghost_rgba=spec["rgba"], shadows=spec["shadows"],
                                 inset=spec["inset"], fits=fits,
                                 antialias=spec["antialias"], band=band,
                                 held_s=f["held_s"]))
    except BaseException:
        for panel in panels:
            panel.close()
        raise
    return panels


def _shared_fits(spec: dict[str, Any], framing: bool
                 ) -> list[tuple[Framing | None, Framing | None]]:
    """One camera for every panel: fitted to the motion of all runs together (the inset
    follows each run's own wrist, at a distance fitted to all runs)."""
    fields, times = spec["fields"], spec["times"]
    width, height = spec["width"], spec["height"]
    layout = _layout(width, height, spec["overlay"], spec["inset"], _spec_band(spec))
    qs = [resample(f["time_s"], f["q"], times) for f in fields]
    refs = [None if (f["q_ref"] is None or not spec["ghost"])
            else resample(f["time_s"], f["q_ref"], times) for f in fields]
    main: Framing | None = None
    if framing:
        # fit the motion of every run (and reference) at once, on the first run's model
        # (payloads differ only at the flange; each model's payload geom is included by
        # fitting the model that has one, when any does)
        model = next((f["model"] for f in fields if payload_geoms(f["model"])),
                     fields[0]["model"])
        q_all = np.concatenate(qs)
        r_all = np.concatenate([r if r is not None else q for r, q in zip(refs, qs,
                                                                          strict=True)])
        main = _frame_main(model, q_all, r_all, layout, camera=spec["camera"], width=width,
                           height=height, samples=90 * len(fields))
    fits: list[tuple[Framing | None, Framing | None]] = []
    if layout.inset is None:
        return [(main, None) for _ in fields]
    x0, y0, x1, y1 = layout.inset
    per_run = [frame_run(f["model"], q, r, camera="wrist", width=x1 - x0, height=y1 - y0,
                         fill=0.9) for f, q, r in zip(fields, qs, refs, strict=True)]
    distance = max(fr.distance_m for fr in per_run)
    for fr in per_run:
        fits.append((main, Framing(fr.azimuth_deg, fr.elevation_deg, distance, fr.lookat_m,
                                   fr.anchors_m, fr.rect_px)))
    return fits


# --------------------------------------------------------------------------- parallel


def _segment_worker(spec: dict[str, Any], frames: range, path: str, fps: float,
                    counter: Any, slot: int, errors: Any) -> None:
    """Render ``frames`` of the video into the segment ``path`` (runs in a child process)."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent handles Ctrl-C

    def stop(signum: int, frame: Any) -> None:
        raise SystemExit(1)

    signal.signal(signal.SIGTERM, stop)
    parent = os.getppid()
    try:
        panels = _build_panels(spec)

        def step(done: int) -> None:
            if os.getppid() != parent:  # the parent is gone: stop rendering
                raise SystemExit(1)
            counter[slot] = done

        shape = (math.ceil(len(panels) / spec["columns"]) * spec["height"],
                 spec["columns"] * spec["width"])
        with _FfmpegWriter(Path(path), shape, fps, 20.0, faststart=False) as writer:
            for img in _iterate(panels, spec["columns"], spec["width"], spec["height"], step,
                                frames):
                writer.add_image(img)
    except SystemExit:
        raise
    except BaseException as exc:  # reported to the parent as one line
        errors.put((slot, f"{type(exc).__name__}: {one_line(exc, 200)}"))
        raise SystemExit(1) from None


class VideoJob:
    """A comparison video being rendered by worker processes (see
    :func:`start_comparison_video`)."""

    def __init__(self, target: Path, spec: dict[str, Any], fps: float, workers: int,
                 overwrite: bool, progress: ProgressArg) -> None:
        self.target, self.spec, self.fps = target, spec, fps
        self.workers, self.overwrite, self.progress = workers, overwrite, progress
        self.procs: list[Any] = []
        self.segments: list[Path] = []
        self.listing: Path | None = None
        self.tmp: Path | None = None
        self.errors: Any = None
        self.counter: Any = None
        self.done = False

    def start(self) -> None:
        """Start the workers (nothing to start with one worker)."""
        if self.workers == 1:
            return
        import atexit
        import multiprocessing

        atexit.register(self.cancel)  # a caller that dies before wait() leaves nothing behind

        clean_stale_partials(self.target.parent)
        n = self.spec["times"].size
        bounds = np.linspace(0, n, self.workers + 1).round().astype(int)
        chunks = [range(int(a), int(b)) for a, b in zip(bounds[:-1], bounds[1:], strict=True)]
        ctx = multiprocessing.get_context("spawn")  # never fork a process holding GL state
        self.counter = ctx.Array("i", self.workers, lock=False)
        self.errors = ctx.Queue()
        self.segments = [partial_name(self.target, f"-{i}") for i in range(self.workers)]
        self.listing = partial_name(self.target, "-list.txt")
        self.tmp = partial_name(self.target)
        try:
            for i, chunk in enumerate(chunks):
                proc = ctx.Process(target=_segment_worker, daemon=True,
                                   args=(self.spec, chunk, str(self.segments[i]), self.fps,
                                         self.counter, i, self.errors))
                proc.start()
                self.procs.append(proc)
        except BaseException:
            self.cancel()
            raise

    def wait(self) -> Path:
        """Finish the video (render, join the segments, move it into place); returns its
        path. Any failure or interrupt cancels the job first."""
        n = self.spec["times"].size
        step, close = _progress(self.progress, n, self.target.name)
        try:
            if self.workers == 1:
                panels = _build_panels(self.spec)
                try:
                    s = self.spec
                    return write_video(self.target, _iterate(panels, s["columns"], s["width"],
                                                             s["height"], step),
                                       self.fps, overwrite=self.overwrite)
                finally:
                    for panel in panels:  # already closed unless writing failed early
                        panel.close()
            self._join(step)
            step(n)
            self._concat()
            _commit(self.tmp, self.target, self.overwrite)
            self.done = True
            return self.target
        finally:
            close()
            self.cancel()

    def _join(self, step: Callable[[int], None]) -> None:
        procs = self.procs
        while any(p.is_alive() for p in procs):
            step(int(sum(self.counter)))
            if any(p.exitcode not in (None, 0) for p in procs):
                break
            time.sleep(0.1)
        bad = [i for i, p in enumerate(procs) if p.exitcode not in (None, 0)]
        if bad:
            try:
                message = self.errors.get(timeout=1.0)[1]
            except Exception:  # queue.Empty: killed without a word
                message = f"exit status {procs[bad[0]].exitcode}"
            raise RenderError(f"rendering worker {bad[0] + 1} of {self.workers} failed: "
                              f"{message}")
        for p in procs:
            p.join()

    def _concat(self) -> None:
        assert self.listing is not None and self.tmp is not None
        self.listing.write_text("".join(
            "file '" + str(seg).replace("'", "'\\''") + "'\n" for seg in self.segments))
        cmd = [ffmpeg_exe(), "-nostdin", "-y", "-hide_banner", "-loglevel", "error",
               "-f", "concat", "-safe", "0", "-i", str(self.listing), "-c", "copy",
               "-movflags", "+faststart", str(self.tmp)]
        run = subprocess.run(cmd, stdin=subprocess.DEVNULL, capture_output=True,
                             start_new_session=True)
        if run.returncode != 0:
            raise RuntimeError("ffmpeg failed joining the video segments: "
                               + " ".join(run.stderr.decode(errors="replace").split()))

    def cancel(self) -> None:
        """Stop the workers and remove every temporary file (idempotent)."""
        for p in self.procs:
            if p.is_alive():
                p.terminate()
        for p in self.procs:
            p.join(timeout=5.0)
            if p.is_alive():
                p.kill()
                p.join()
        self.procs = []
        if self.errors is not None:
            self.errors.close()
            self.errors = None
        for f in (*self.segments, self.listing, self.tmp):
            if f is not None:
                f.unlink(missing_ok=True)
        import atexit

        atexit.unregister(self.cancel)
