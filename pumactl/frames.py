"""How a run is shown, without OpenGL: the frame-time rule and the colours of the drawing.

Shared by the videos (:mod:`pumactl.render`), the live viewer (:mod:`pumactl.viewer`) and the
replay page (:mod:`pumactl.replay`), which must not need an OpenGL context (importing
:mod:`pumactl.render` checks for one).

Time sampling (the frame-count rule): a log with times ``time_s[0] … time_s[-1]`` gives

    ``n_frames = floor((time_s[-1] − time_s[0]) · fps + 1e-6) + 1``

frames, frame ``k`` showing ``t_k = time_s[0] + k / fps`` with ``q`` (and ``q_ref``) linearly
interpolated in the log (:func:`resample`). A 6 s log at 30 fps gives 181 frames.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np
from numpy.typing import ArrayLike, NDArray

from pumactl._validate import finite_float
from pumactl.model import PAYLOAD_BODY

DEFAULT_FPS = 30
MAX_FPS = 240.0
GHOST_RGBA: tuple[float, float, float, float] = (0.3, 0.8, 1.0, 0.35)
"""Colour of the reference ("ghost") arm: translucent cyan."""
PAYLOAD_RGBA: tuple[float, float, float, float] = (0.98, 0.72, 0.08, 1.0)
"""Colour the payload is drawn in: gold, unlike the cyan ghost and the arm's cream and grey."""
GHOST_SCALE = 0.97
"""The ghost's geoms are drawn this much smaller than the arm's, so where the two coincide
the ghost hides inside the arm (no z-fighting, the arm keeps its colours) and it shows only
where the reference pose leaves the real one."""
TIME_TOL = 1e-6
"""Round-off allowed in the frame-count rule [frame periods]."""


def check_fps(value: Any) -> float:
    """``value`` as a frame rate [frames/s] in (0, :data:`MAX_FPS`], else ValueError naming
    ``fps``."""
    if isinstance(value, (bool, np.bool_)):
        raise ValueError(f"fps must be a number of frames/s, got {value!r}")
    fps = finite_float("fps", value, positive=True)
    if fps > MAX_FPS:
        raise ValueError(f"fps must be at most {MAX_FPS:g} frames/s, got {fps:g}")
    return fps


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
    fps = check_fps(fps)
    count = math.floor((t[-1] - t[0]) * fps + TIME_TOL) + 1
    return np.minimum(t[0] + np.arange(count) / fps, t[-1])


def resample(t: NDArray[np.float64], values: NDArray[np.float64],
             at: NDArray[np.float64]) -> NDArray[np.float64]:
    """(n, m) samples ``values`` at times ``t`` [s], linearly interpolated at ``at``."""
    return np.stack([np.interp(at, t, values[:, j]) for j in range(values.shape[1])], axis=1)


def payload_geoms(model: mujoco.MjModel) -> frozenset[int]:
    """Ids of the payload's geoms (drawn in :data:`PAYLOAD_RGBA`); empty without a payload."""
    bid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, PAYLOAD_BODY)
    if bid < 0:
        return frozenset()
    return frozenset(int(i) for i in np.flatnonzero(model.geom_bodyid == bid))


@dataclass(frozen=True)
class VideoOptions:
    """How :func:`pumactl.render.render_run_video`,
    :func:`~pumactl.render.render_comparison_video` and
    :func:`~pumactl.render.start_comparison_video` draw and encode, and the defaults of
    ``pumactl video`` (one definition of their options; each function also takes the fields
    as keyword arguments, which replace the ones of ``options``). Here, not in
    :mod:`pumactl.render`, so that it can be read without an OpenGL context.

    Attributes:
        fps: frame rate [frames/s], 0 < fps ≤ 240.
        width, height: size of ONE panel [px] (even; a comparison video is
            ``columns·width`` × ``rows·height``, so it is even too).
        columns: panels per row; default all in one row.
        camera, ghost, shadows, framing, inset, antialias: as in
            :func:`pumactl.render.render_frames`.
            With ``framing``, every panel gets the same camera, fitted to all runs together,
            so the panels compare like for like.
        overlay: burn each panel's label, time [s] and errors [deg] into it.
        workers: processes that render (and encode) consecutive stretches of the video in
            parallel, joined without re-encoding; ``None``:
            :func:`pumactl.render.default_workers`. 1 renders in this process.
    """

    fps: float = DEFAULT_FPS
    width: int = 640
    height: int = 480
    columns: int | None = None
    camera: str = "wide"
    overlay: bool = True
    ghost: bool = True
    shadows: bool = True
    framing: bool = True
    inset: str | None = None
    antialias: bool = True
    workers: int | None = None
