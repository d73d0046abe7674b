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
``1e-6`` absorbs round-off in a log built as ``k · dt``. See :func:`frame_times`.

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

import math
import os
import shutil
import uuid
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
from pumactl._validate import _short, finite_float
from pumactl.model import Payload, load_model

__all__ = [
    "DEFAULT_FPS",
    "GHOST_RGBA",
    "Overlay",
    "RenderError",
    "ensure_gl_backend",
    "ffmpeg_exe",
    "frame_times",
    "render_comparison_video",
    "render_frames",
    "render_run_video",
    "write_video",
]

DEFAULT_FPS = 30
MAX_FPS = 240.0
GHOST_RGBA: tuple[float, float, float, float] = (0.3, 0.8, 1.0, 0.35)
"""Colour of the reference ("ghost") arm: translucent cyan."""
GHOST_SCALE = 0.97
"""The ghost's geoms are drawn this much smaller than the arm's, so where the two coincide
the ghost hides inside the arm (no z-fighting, the arm keeps its colours) and it shows only
where the reference pose leaves the real one."""
VIDEO_SUFFIXES = (".mp4", ".mov", ".mkv")
FREE_CAMERA = "free"
_TIME_TOL = 1e-6  # in frame periods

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
        raise ValueError(f"{name} must be a positive even integer [px], got {_short(value)}")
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


def _fps(value: Any) -> float:
    if isinstance(value, (bool, np.bool_)):
        raise ValueError(f"fps must be a number of frames/s, got {value!r}")
    fps = finite_float("fps", value, positive=True)
    if fps > MAX_FPS:
        raise ValueError(f"fps must be at most {MAX_FPS:g} frames/s, got {fps:g}")
    return fps


def _angles(name: str, value: ArrayLike, n: int) -> NDArray[np.float64]:
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be an (n, 6) array of joint angles [rad], "
                         f"got {_short(value)}") from None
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
        raise ValueError(f"time_s must be a 1-D array of times [s], got {_short(time_s)}") \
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


def frame_times(time_s: ArrayLike, fps: float = DEFAULT_FPS) -> NDArray[np.float64]:
    """Times [s] of the video frames for a log: ``time_s[0] + k / fps``.

    ``k = 0 … floor((time_s[-1] − time_s[0]) · fps + 1e-6)``, so a 6 s log at 30 fps gives
    181 frames and the last frame never lies after the log's end (it is clipped to it).

    Args:
        time_s: (n,) strictly increasing log times [s].
        fps: frame rate [frames/s], 0 < fps ≤ 240.

    Returns:
        (n_frames,) frame times [s].
    """
    t = np.asarray(time_s, dtype=np.float64)
    if t.ndim != 1 or t.size == 0:
        raise ValueError(f"time_s must be a non-empty 1-D array of times [s], got shape {t.shape}")
    fps = _fps(fps)
    count = math.floor((t[-1] - t[0]) * fps + _TIME_TOL) + 1
    return np.minimum(t[0] + np.arange(count) / fps, t[-1])


def _resample(t: NDArray[np.float64], values: NDArray[np.float64],
              at: NDArray[np.float64]) -> NDArray[np.float64]:
    return np.stack([np.interp(at, t, values[:, j]) for j in range(values.shape[1])], axis=1)


def _camera_id(model: mujoco.MjModel, camera: Any) -> int:
    names = [model.camera(i).name for i in range(model.ncam)]
    if isinstance(camera, str):
        if camera == FREE_CAMERA:
            return -1
        if camera in names:
            return names.index(camera)
    raise ValueError(f"camera must be one of {names + [FREE_CAMERA]}, got {_short(camera)}")


# --------------------------------------------------------------------------- ffmpeg & files

_FFMPEG: dict[str, str] = {}


def ffmpeg_exe() -> str:
    """The ffmpeg used for writing (``ffmpeg`` on ``PATH``, else imageio-ffmpeg's binary).

    The choice is passed to ``mediapy.set_ffmpeg`` and cached for the process.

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
        mediapy.set_ffmpeg(exe)
        _FFMPEG["exe"] = exe
    return _FFMPEG["exe"]


def _target(path: str | os.PathLike[str], overwrite: bool) -> Path:
    if not isinstance(overwrite, (bool, np.bool_)):
        raise ValueError(f"overwrite must be True or False, got {overwrite!r}")
    try:
        target = Path(path)
    except TypeError:
        raise ValueError(f"path must be a file path, got {_short(path)}") from None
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
    return target


@contextmanager
def _atomic_output(target: Path, overwrite: bool) -> Iterator[Path]:
    """Yield a temporary path beside ``target``; move it to ``target`` only on success."""
    tmp = target.with_name(f".{target.stem}.{uuid.uuid4().hex[:10]}.partial{target.suffix}")
    try:
        yield tmp
        if overwrite:
            os.replace(tmp, target)
        else:
            try:
                os.link(tmp, target)  # atomic "create, never clobber"
            except FileExistsError:
                raise FileExistsError(
                    f"{str(target)!r} appeared while rendering; pass overwrite=True to "
                    "replace it"
                ) from None
            except OSError:  # no hard links on this file system
                if target.exists():
                    raise FileExistsError(
                        f"{str(target)!r} appeared while rendering; pass overwrite=True to "
                        "replace it"
                    ) from None
                os.replace(tmp, target)
    finally:
        tmp.unlink(missing_ok=True)


def _progress(progress: ProgressArg, total: int | None, desc: str
              ) -> tuple[Callable[[int], None], Callable[[], None]]:
    """(step(done), close()) for a progress spec: None/False, True (tqdm) or a callback.

    A callback gets ``(done, total)``, with ``total = 0`` when the frame count is unknown.
    """
    if progress is None or progress is False:
        return (lambda done: None), (lambda: None)
    if progress is True:
        from tqdm import tqdm
        # disable=None: no bar when stderr is not a terminal (logs, CI)
        bar = tqdm(total=total, unit="frame", desc=desc, leave=False, disable=None)
        return (lambda done: bar.update(done - bar.n)), bar.close
    if callable(progress):
        return (lambda done: progress(done, total or 0)), (lambda: None)
    raise ValueError(f"progress must be None, a bool or a callable(done, total), "
                     f"got {_short(progress)}")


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
    """
    import mediapy

    fps = _fps(fps)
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
        with _atomic_output(target, bool(overwrite)) as tmp, mediapy.VideoWriter(
            tmp, shape, codec="h264", fps=fps, crf=crf, encoded_format="yuv420p",
            ffmpeg_args=["-movflags", "+faststart"],
        ) as writer:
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
        raise RenderError(f"cannot load the {name!r} OpenGL backend ({_one_line(exc)}); "
                          f"{_gl.install_hint(name)}") from None
    return GLContext


def _one_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return f"{type(exc).__name__}: {text[0][:200]}" if text else type(exc).__name__


class _Offscreen:
    """One OpenGL context, MuJoCo render context and scene of a fixed size."""

    def __init__(self, model: mujoco.MjModel, width: int, height: int, camera_id: int,
                 shadows: bool) -> None:
        self._gl = None
        self._ctx = None
        cls = _context_class()
        try:
            self._gl = cls(width, height)
            self._gl.make_current()
            self._ctx = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_100)
        except Exception as exc:  # the GL stack raises anything
            self.close()
            raise RenderError(
                f"cannot create an OpenGL context with MUJOCO_GL={_gl.backend()} "
                f"({_one_line(exc)}); {_gl.install_hint(_gl.backend())}"
            ) from None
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
        self._rgb = np.empty((height, width, 3), dtype=np.uint8)

    def render(self, data: mujoco.MjData, ghost: mujoco.MjData | None,
               ghost_rgba: Sequence[float]) -> NDArray[np.uint8]:
        scene = self.scene
        mujoco.mjv_updateScene(self.model, data, self.option, self.perturb, self.camera,
                               mujoco.mjtCatBit.mjCAT_ALL, scene)
        if ghost is not None:
            first = scene.ngeom
            mujoco.mjv_addGeoms(self.model, ghost, self.option, self.perturb,
                                mujoco.mjtCatBit.mjCAT_DYNAMIC, scene)
            for i in range(first, scene.ngeom):
                geom = scene.geoms[i]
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


# --------------------------------------------------------------------------- text overlay


@dataclass(frozen=True)
class Overlay:
    """What the text box in a frame says (time and errors are filled in per frame).

    Attributes:
        controller: controller label, e.g. ``"PD-CTC"`` or ``"FLC"``.
        scenario: scenario label, e.g. ``"payload"``.
        show_error: show ``max |e|`` over the joints and joint 5's error [deg] (needs q_ref).
        legend: show what the ghost is (only when a ghost is drawn).
    """

    controller: str = ""
    scenario: str = ""
    show_error: bool = True
    legend: bool = True


def _font_file(name: str) -> str | None:
    spec = importlib_util.find_spec("matplotlib")  # locate only: matplotlib is not imported
    if spec is None or not spec.submodule_search_locations:
        return None
    path = Path(spec.submodule_search_locations[0]) / "mpl-data" / "fonts" / "ttf" / name
    return str(path) if path.is_file() else None


class _Painter:
    """Burns a semi-transparent text box into the top-left corner of frames (Pillow)."""

    BOX_RGBA = (12, 16, 22, 170)
    TEXT_RGB = (245, 245, 245)
    DIM_RGB = (185, 195, 205)

    def __init__(self, width: int, height: int) -> None:
        from PIL import ImageFont

        self.px = max(8, round(min(height, 0.75 * width) / 28))  # 17 px at 640 × 480
        self.pad = max(3, self.px // 2)
        self.margin = max(2, self.px // 2)
        self.line = round(self.px * 1.3)

        def font(file: str, size: int) -> Any:
            path = _font_file(file)
            if path is not None:
                return ImageFont.truetype(path, size)
            return ImageFont.load_default(size=size)

        self.bold = font("DejaVuSans-Bold.ttf", self.px)
        self.mono = font("DejaVuSansMono.ttf", self.px)
        self.width, self.height = width, height

    def draw(self, frame: NDArray[np.uint8], lines: list[tuple[str, tuple[int, int, int], bool]]
             ) -> None:
        from PIL import Image, ImageDraw

        if not lines:
            return
        widths = [(self.bold if bold else self.mono).getlength(text) for text, _, bold in lines]
        box_w = min(int(max(widths)) + 2 * self.pad, self.width - self.margin)
        box_h = min(len(lines) * self.line + 2 * self.pad - (self.line - self.px) + 2,
                    self.height - self.margin)
        if box_w <= 0 or box_h <= 0:
            return
        layer = Image.new("RGBA", (box_w, box_h), self.BOX_RGBA)
        pen = ImageDraw.Draw(layer)
        y = self.pad
        for text, rgb, bold in lines:
            pen.text((self.pad, y), text, font=self.bold if bold else self.mono,
                     fill=(*rgb, 255))
            y += self.line
        over = np.asarray(layer, dtype=np.float32)
        x0 = y0 = self.margin
        region = frame[y0:y0 + box_h, x0:x0 + box_w].astype(np.float32)
        alpha = over[..., 3:4] / 255.0
        region = region * (1.0 - alpha) + over[..., :3] * alpha
        frame[y0:y0 + box_h, x0:x0 + box_w] = np.clip(region + 0.5, 0, 255).astype(np.uint8)


def _overlay_lines(overlay: Overlay, t: float, q: NDArray[np.float64],
                   q_ref: NDArray[np.float64] | None, ghost: bool
                   ) -> list[tuple[str, tuple[int, int, int], bool]]:
    lines: list[tuple[str, tuple[int, int, int], bool]] = []
    title = "  ·  ".join(s for s in (overlay.controller, overlay.scenario) if s)
    if title:
        lines.append((title, _Painter.TEXT_RGB, True))
    lines.append((f"t = {t:6.3f} s", _Painter.TEXT_RGB, False))
    if overlay.show_error and q_ref is not None:
        e_deg = np.degrees(q_ref - q)
        lines.append((f"max|e| {np.max(np.abs(e_deg)):7.3f}°", _Painter.TEXT_RGB, False))
        lines.append((f"e5     {e_deg[4]:+7.3f}°", _Painter.TEXT_RGB, False))
    if overlay.legend and ghost:
        ghost_rgb = tuple(int(round(255 * c)) for c in GHOST_RGBA[:3])
        lines.append(("■ reference (ghost)", ghost_rgb, False))  # type: ignore[arg-type]
    return lines


# --------------------------------------------------------------------------- panels


class _Panel:
    """One run drawn into one (width × height) picture: arm, ghost and overlay."""

    def __init__(self, model: mujoco.MjModel, time_s: NDArray[np.float64],
                 q: NDArray[np.float64], q_ref: NDArray[np.float64] | None,
                 times: NDArray[np.float64], *, width: int, height: int, camera: str,
                 overlay: Overlay | None, ghost: bool, ghost_rgba: Sequence[float],
                 shadows: bool) -> None:
        self.model = model
        self.qadr = np.array([model.jnt_qposadr[model.joint(n).id] for n in params.JOINT_NAMES])
        self.times = times
        self.q = _resample(time_s, q, times)
        self.q_ref = None if q_ref is None else _resample(time_s, q_ref, times)
        self.data = mujoco.MjData(model)
        self.ghost = mujoco.MjData(model) if (ghost and q_ref is not None) else None
        self.ghost_rgba = tuple(float(c) for c in ghost_rgba)
        self.overlay = overlay
        self.painter = _Painter(width, height) if overlay is not None else None
        self.view = _Offscreen(model, width, height, _camera_id(model, camera), shadows)

    def frame(self, k: int) -> NDArray[np.uint8]:
        self.data.qpos[self.qadr] = self.q[k]
        mujoco.mj_kinematics(self.model, self.data)
        mujoco.mj_comPos(self.model, self.data)
        mujoco.mj_camlight(self.model, self.data)
        if self.ghost is not None:
            self.ghost.qpos[self.qadr] = self.q_ref[k]
            mujoco.mj_kinematics(self.model, self.ghost)
        img = self.view.render(self.data, self.ghost, self.ghost_rgba)
        if self.painter is not None and self.overlay is not None:
            q_ref = None if self.q_ref is None else self.q_ref[k]
            self.painter.draw(img, _overlay_lines(self.overlay, float(self.times[k]),
                                                  self.q[k], q_ref, self.ghost is not None))
        return img

    def close(self) -> None:
        self.view.close()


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
    fps = _fps(fps)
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
        raise ValueError(f"ghost_rgba must be 4 numbers in [0, 1], got {_short(ghost_rgba)}")
    return fps, width, height, rgba


def _iterate(panels: list[_Panel], columns: int, width: int, height: int,
             step: Callable[[int], None]) -> Iterator[NDArray[np.uint8]]:
    n_frames = panels[0].times.size
    rows = math.ceil(len(panels) / columns)
    try:
        for k in range(n_frames):
            if len(panels) == 1:
                img = panels[0].frame(k)
            else:
                img = np.zeros((rows * height, columns * width, 3), dtype=np.uint8)
                for i, panel in enumerate(panels):
                    r, c = divmod(i, columns)
                    tile = panel.frame(k)
                    if c > 0:
                        tile[:, :2] = 20  # a thin dark seam between panels
                    img[r * height:(r + 1) * height, c * width:(c + 1) * width] = tile
            step(k + 1)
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
    progress: ProgressArg = None,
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
        camera: a camera of the model (``"wide"``, ``"side"``, ``"wrist"``) or ``"free"``.
        overlay: an :class:`Overlay` to burn time, labels and errors [deg] into each frame;
            ``None`` for none.
        payload: payload of the model loaded when ``model`` is ``None``.
        ghost: draw the reference arm (needs ``q_ref``).
        ghost_rgba: the ghost's colour, 4 numbers in [0, 1].
        shadows: render shadows (about half the frame rate with software OpenGL).
        progress: ``True`` for a tqdm bar, or ``callback(done, total)``; off by default.

    Returns:
        (n_frames, height, width, 3) ``uint8`` RGB frames.

    Raises:
        ValueError: a bad argument (the message names it).
        RenderError: no usable OpenGL backend.
    """
    model = _model_for(model, payload)
    t, qa, qr = _log(time_s, q, q_ref)
    fps, width, height, rgba = _common(model, fps, width, height, camera, overlay, ghost_rgba)
    times = frame_times(t, fps)
    step, close = _progress(progress, times.size, "render")
    panel = _Panel(model, t, qa, qr, times, width=width, height=height, camera=camera,
                   overlay=overlay, ghost=bool(ghost), ghost_rgba=rgba, shadows=shadows)
    try:
        out = np.empty((times.size, height, width, 3), dtype=np.uint8)
        for k, img in enumerate(_iterate([panel], 1, width, height, step)):
            out[k] = img
    finally:
        close()
    return out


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
    fps: float = DEFAULT_FPS,
    width: int = 640,
    height: int = 480,
    camera: str = "wide",
    overlay: bool = True,
    ghost: bool = True,
    shadows: bool = True,
    overwrite: bool = False,
    progress: ProgressArg = None,
) -> Path:
    """Render one run straight to a video file (frames are streamed, not kept in memory).

    Args:
        path: output ``.mp4`` (or ``.mov``/``.mkv``); never replaced unless ``overwrite``.
        time_s, q, q_ref: the log, as in :func:`render_frames` [s], [rad].
        controller, scenario: labels for the overlay (e.g. ``"PD-CTC"``, ``"payload"``).
        model, payload: the scene model, or ``None`` to load one with ``payload``.
        fps, width, height, camera, ghost, shadows: as in :func:`render_frames`.
        overlay: burn the text box (labels, time [s], errors [deg]) into the frames.
        overwrite: replace an existing file.
        progress: ``True`` for a tqdm bar, or ``callback(done, total)``; off by default.

    Returns:
        The path written.

    Raises:
        ValueError: a bad argument (the message names it).
        FileExistsError: ``path`` exists and ``overwrite`` is ``False``.
        RenderError: no usable OpenGL backend or ffmpeg.
    """
    return render_comparison_video(
        path, [{"label": controller, "scenario": scenario, "time_s": time_s, "q": q,
                "q_ref": q_ref, "model": model, "payload": payload}],
        fps=fps, width=width, height=height, camera=camera, overlay=overlay, ghost=ghost,
        shadows=shadows, overwrite=overwrite, progress=progress,
    )


_RUN_KEYS = ("label", "scenario", "time_s", "q", "q_ref", "model", "payload")


def _run_field(run: Any, key: str) -> Any:
    if isinstance(run, Mapping):
        if key == "q_ref" and "q_ref" not in run:
            return run.get("q_d")
        return run.get(key)
    if key == "q_ref" and not hasattr(run, "q_ref"):
        return getattr(run, "q_d", None)
    if key == "label" and not hasattr(run, "label"):
        from pumactl.controllers import LABELS

        name = getattr(run, "controller", None)
        return LABELS.get(name, name) if isinstance(name, str) else name
    if key == "scenario" and hasattr(run, "scenario_name"):
        return run.scenario_name
    if key == "payload" and not hasattr(run, "payload"):
        scen = getattr(run, "scenario", None)
        desc = scen.get("payload") if isinstance(scen, Mapping) else None
        if isinstance(desc, Mapping) and float(desc.get("mass_kg", 0.0)) > 0.0:
            return Payload(float(desc["mass_kg"]), tuple(desc["pos_m"]))
        return None
    return getattr(run, key, None)


def render_comparison_video(
    path: str | os.PathLike[str],
    runs: Sequence[Any],
    *,
    fps: float = DEFAULT_FPS,
    width: int = 640,
    height: int = 480,
    columns: int | None = None,
    camera: str = "wide",
    overlay: bool = True,
    ghost: bool = True,
    shadows: bool = True,
    overwrite: bool = False,
    progress: ProgressArg = None,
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
        fps: frame rate [frames/s], 0 < fps ≤ 240.
        width, height: size of ONE panel [px] (even; the video is ``columns·width`` ×
            ``rows·height``, so it is even too).
        columns: panels per row; default all in one row.
        camera, ghost, shadows: as in :func:`render_frames`.
        overlay: burn each panel's label, time [s] and errors [deg] into it.
        overwrite: replace an existing file.
        progress: ``True`` for a tqdm bar, or ``callback(done, total)``; off by default.

    Returns:
        The path written.

    Raises:
        ValueError: a bad argument, or runs on different time axes (the message names it).
        FileExistsError: ``path`` exists and ``overwrite`` is ``False``.
        RenderError: no usable OpenGL backend or ffmpeg.
    """
    target = _target(path, overwrite)
    if isinstance(runs, (str, bytes, Mapping)) or not isinstance(runs, Sequence) or not runs:
        raise ValueError(f"runs must be a non-empty list of runs, got {_short(runs)}")
    if columns is None:
        columns = len(runs)
    if isinstance(columns, bool) or not isinstance(columns, (int, np.integer)) or columns < 1:
        raise ValueError(f"columns must be an integer >= 1, got {_short(columns)}")
    columns = min(int(columns), len(runs))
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
    panels: list[_Panel] = []
    try:
        for f in fields:
            ov = Overlay(controller=str(f["label"] or ""), scenario=str(f["scenario"] or "")) \
                if overlay else None
            panels.append(_Panel(f["model"], f["time_s"], f["q"], f["q_ref"], times,
                                 width=width, height=height, camera=camera, overlay=ov,
                                 ghost=bool(ghost), ghost_rgba=rgba, shadows=shadows))
    except BaseException:
        for panel in panels:
            panel.close()
        raise
    step, close = _progress(progress, times.size, target.name)
    try:
        return write_video(target, _iterate(panels, columns, width, height, step), fps,
                           overwrite=overwrite)
    finally:
        close()
        for panel in panels:  # already closed unless writing failed before the first frame
            panel.close()
