"""pumactl.render: frame sampling, ghost and overlay, MP4 output, argument checks, file safety.

Small frames (160×120) and half-second logs keep the module to a few seconds of rendering.
"""

from __future__ import annotations

import os
import time
from pathlib import Path
from types import SimpleNamespace

import imageio_ffmpeg
import mediapy
import numpy as np
import pytest
from numpy.typing import NDArray

from pumactl import _gl
from pumactl.model import load_model, pose

try:
    from pumactl import render
except _gl.RenderError as exc:  # a machine without EGL or OSMesa
    pytest.skip(f"no OpenGL backend: {exc}", allow_module_level=True)

W, H = 160, 120
DT = 1e-3


@pytest.fixture(scope="module")
def model():
    return load_model(scene=True)


@pytest.fixture(scope="module")
def log() -> dict[str, NDArray[np.float64]]:
    """0.5 s at 1 kHz: the reference moves qz → qf; the arm lags 0.4 rad behind on j1–j3."""
    t = np.arange(501) * DT
    s = t / t[-1]
    q_ref = pose("qz") + np.outer(10 * s**3 - 15 * s**4 + 6 * s**5, pose("qf") - pose("qz"))
    q = q_ref - np.array([0.4, 0.4, 0.4, 0.0, 0.0, 0.0])
    return {"time_s": t, "q": q, "q_ref": q_ref}


def read_video(path: Path) -> tuple[dict, NDArray[np.uint8]]:
    """Metadata and (n, H, W, 3) frames, decoded with imageio-ffmpeg."""
    gen = imageio_ffmpeg.read_frames(str(path))
    meta = next(gen)
    w, h = meta["size"]
    frames = [np.frombuffer(f, dtype=np.uint8).reshape(h, w, 3) for f in gen]
    return meta, np.stack(frames)


def synthetic_frames(n: int = 8) -> NDArray[np.uint8]:
    rng = np.random.default_rng(0)
    return rng.integers(0, 255, size=(n, 32, 48, 3), dtype=np.uint8)


# ------------------------------------------------------------------ frame-count rule


def test_frame_count_is_floor_duration_times_fps_plus_one() -> None:
    t6 = np.arange(6001) * DT
    times = render.frame_times(t6, 30)
    assert times.size == 181
    assert times[0] == 0.0 and times[-1] == pytest.approx(6.0)
    np.testing.assert_allclose(np.diff(times), 1 / 30)
    # a log accumulated step by step (round-off just below 6 s) still gives 181 frames
    assert render.frame_times(np.cumsum(np.r_[0.0, np.full(6000, DT)]), 30).size == 181
    assert render.frame_times(np.arange(511) * DT, 30).size == 16  # 0.51 s → floor(15.3)+1
    assert render.frame_times(np.array([2.0]), 30).tolist() == [2.0]


def test_frame_times_start_at_the_first_log_sample_and_never_pass_the_last() -> None:
    t = 1.25 + np.arange(1001) * DT
    times = render.frame_times(t, 24)
    assert times[0] == 1.25
    assert times[-1] <= t[-1]
    assert times.size == 25


# ------------------------------------------------------------------ rendering


def test_render_frames_returns_one_uint8_frame_per_video_tick_and_not_one_colour(
        model, log) -> None:
    frames = render.render_frames(model, log["time_s"], log["q"], q_ref=log["q_ref"],
                                  fps=10, width=W, height=H)
    assert frames.shape == (6, H, W, 3) and frames.dtype == np.uint8
    assert frames.std() > 20
    assert np.abs(frames[0].astype(int) - frames[-1].astype(int)).mean() > 1  # the arm moved


def test_ghost_changes_the_image_when_reference_differs(model, log) -> None:
    args = (model, log["time_s"], log["q"])
    kw = {"fps": 10, "width": W, "height": H}
    with_ghost = render.render_frames(*args, q_ref=log["q_ref"], **kw)
    no_ghost = render.render_frames(*args, q_ref=log["q_ref"], ghost=False, **kw)
    no_ref = render.render_frames(*args, **kw)
    diff = np.abs(with_ghost.astype(int) - no_ghost.astype(int))
    assert (diff.max(axis=-1) > 30).mean() > 0.01  # > 1 % of the pixels change clearly
    assert np.abs(no_ghost.astype(int) - no_ref.astype(int)).mean() < 0.5


def test_ghost_hides_inside_the_arm_when_tracking_is_perfect(model, log) -> None:
    args = (model, log["time_s"], log["q_ref"])
    kw = {"fps": 10, "width": W, "height": H}
    exact = render.render_frames(*args, q_ref=log["q_ref"], **kw)
    plain = render.render_frames(*args, **kw)
    assert np.abs(exact.astype(int) - plain.astype(int)).mean() < 0.5


def test_overlay_burns_a_text_box_into_the_top_left_corner(model, log) -> None:
    args = (model, log["time_s"], log["q"])
    kw = {"q_ref": log["q_ref"], "fps": 10, "width": W, "height": H}
    plain = render.render_frames(*args, **kw)
    text = render.render_frames(*args, overlay=render.Overlay("PD-CTC", "nominal"), **kw)
    corner = np.abs(text[:, :30, :60].astype(int) - plain[:, :30, :60].astype(int))
    bottom = np.abs(text[:, -30:, -60:].astype(int) - plain[:, -30:, -60:].astype(int))
    assert corner.mean() > 10
    assert bottom.mean() < 0.5


def test_rendered_mp4_decodes_with_expected_frames_size_and_codec(log, tmp_path) -> None:
    path = tmp_path / "run.mp4"
    calls: list[tuple[int, int]] = []
    out = render.render_run_video(path, log["time_s"], log["q"], log["q_ref"],
                                  controller="PD-CTC", scenario="nominal", width=W, height=H,
                                  progress=lambda done, total: calls.append((done, total)))
    assert out == path
    meta, frames = read_video(path)
    assert meta["size"] == (W, H)
    assert meta["codec"] == "h264" and meta["pix_fmt"].startswith("yuv420p")
    assert meta["fps"] == pytest.approx(30)
    assert frames.shape[0] == 16  # floor(0.5 s · 30) + 1
    assert frames.std() > 20
    assert calls[-1] == (16, 16) and len(calls) == 16
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.mp4"]  # no temporary left


def test_side_by_side_video_has_the_tiled_width(log, tmp_path) -> None:
    sim_like = SimpleNamespace(controller="FLC", scenario_name="nominal", time_s=log["time_s"],
                               q=log["q_ref"], q_d=log["q_ref"])  # SimResult's field names
    runs = [{"label": "PD-CTC", **log}, sim_like]
    path = render.render_comparison_video(tmp_path / "cmp.mp4", runs, fps=10, width=W,
                                          height=H)
    meta, frames = read_video(path)
    assert meta["size"] == (2 * W, H)
    assert frames.shape == (6, H, 2 * W, 3)
    left, right = frames[..., :W, :].astype(int), frames[..., W:, :].astype(int)
    assert np.abs(left - right).mean() > 1  # a lagging arm with ghost vs a perfect one


def test_comparison_grid_of_three_in_two_columns_is_two_rows_high(log, tmp_path) -> None:
    runs = [{"label": name, **log} for name in ("a", "b", "c")]
    path = render.render_comparison_video(tmp_path / "grid.mp4", runs, fps=4, width=W,
                                          height=H, columns=2, shadows=False)
    meta, frames = read_video(path)
    assert meta["size"] == (2 * W, 2 * H)
    assert frames[:, H + 4:, W + 4:].max() < 30  # the empty fourth cell stays black


# ------------------------------------------------------------------ argument checks


@pytest.mark.parametrize("name", ["width", "height"])
@pytest.mark.parametrize("value", [161, 0, -2, 12.0, "64", True, 2000])
def test_bad_frame_size_raises_value_error_naming_it(model, log, name, value) -> None:
    size = {"width": W, "height": H, name: value}
    with pytest.raises(ValueError, match=name):
        render.render_frames(model, log["time_s"], log["q"], **size)


def test_size_above_the_offscreen_buffer_says_so(model, log) -> None:
    with pytest.raises(ValueError, match=r"height = 1082 px exceeds .*1080"):
        render.render_frames(model, log["time_s"], log["q"], width=640, height=1082)


@pytest.mark.parametrize("fps", [0, -30, float("nan"), float("inf"), 1000, "fast", None, True])
def test_bad_fps_raises_value_error_naming_fps(model, log, fps) -> None:
    with pytest.raises(ValueError, match="fps"):
        render.render_frames(model, log["time_s"], log["q"], fps=fps, width=W, height=H)


def test_bad_fps_in_write_video_raises_before_touching_the_file(tmp_path) -> None:
    with pytest.raises(ValueError, match="fps"):
        render.write_video(tmp_path / "x.mp4", synthetic_frames(), fps=0)
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"q": np.zeros((501, 5))}, "q"),
        ({"q": np.zeros((500, 6))}, "q"),
        ({"q": np.full((501, 6), np.nan)}, "q"),
        ({"q_ref": np.zeros((501, 5))}, "q_ref"),
        ({"q_ref": np.zeros((400, 6))}, "q_ref"),
        ({"time_s": np.r_[np.arange(500) * DT, 0.2]}, "time_s"),
        ({"time_s": np.zeros(501)}, "time_s"),
        ({"time_s": np.zeros((501, 1))}, "time_s"),
    ],
)
def test_mismatched_log_shapes_raise_value_error_naming_the_argument(model, log, kwargs,
                                                                     name) -> None:
    args = {**log, **kwargs}
    with pytest.raises(ValueError, match=rf"\b{name}\b"):
        render.render_frames(model, args["time_s"], args["q"], q_ref=args["q_ref"], width=W,
                             height=H)


def test_unknown_camera_lists_the_valid_ones(model, log) -> None:
    with pytest.raises(ValueError, match=r"camera .*'wide'.*'side'.*'wrist'.*'free'"):
        render.render_frames(model, log["time_s"], log["q"], camera="top", width=W, height=H)


def test_runs_on_different_time_axes_are_rejected(log, tmp_path) -> None:
    other = {"label": "late", "time_s": log["time_s"] + 0.1, "q": log["q"], "q_ref": None}
    with pytest.raises(ValueError, match="time axis"):
        render.render_comparison_video(tmp_path / "c.mp4", [{"label": "a", **log}, other],
                                       width=W, height=H)
    assert list(tmp_path.iterdir()) == []


def test_frames_with_odd_size_are_rejected_by_write_video(tmp_path) -> None:
    with pytest.raises(ValueError, match="even"):
        render.write_video(tmp_path / "odd.mp4", np.zeros((2, 31, 48, 3), np.uint8))


# ------------------------------------------------------------------ output safety


def test_existing_file_is_not_overwritten_without_overwrite(log, tmp_path) -> None:
    path = tmp_path / "keep.mp4"
    path.write_bytes(b"precious")
    with pytest.raises(FileExistsError, match="keep.mp4.*overwrite=True"):
        render.render_run_video(path, log["time_s"], log["q"], log["q_ref"], width=W,
                                height=H)
    with pytest.raises(FileExistsError, match="keep.mp4"):
        render.write_video(path, synthetic_frames())
    assert path.read_bytes() == b"precious"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["keep.mp4"]


def test_overwrite_true_replaces_the_file_with_a_valid_video(tmp_path) -> None:
    path = tmp_path / "keep.mp4"
    path.write_bytes(b"old")
    render.write_video(path, synthetic_frames(8), fps=12, overwrite=True)
    meta, frames = read_video(path)
    assert meta["size"] == (48, 32) and frames.shape[0] == 8


@pytest.mark.parametrize("error", [RuntimeError, KeyboardInterrupt])
@pytest.mark.parametrize("existing", [False, True])
def test_failure_mid_write_leaves_no_partial_file(monkeypatch, tmp_path, error,
                                                  existing) -> None:
    path = tmp_path / "out.mp4"
    if existing:
        path.write_bytes(b"previous run")
    real_add = mediapy.VideoWriter.add_image
    added = []

    def partial_exists() -> bool:
        return any(p.name.endswith(".partial.mp4") for p in tmp_path.iterdir())

    def failing_add(self, image):
        if len(added) == 5:
            deadline = time.monotonic() + 10.0  # let ffmpeg start writing the temporary
            while not partial_exists() and time.monotonic() < deadline:
                time.sleep(0.01)
            assert partial_exists()
            raise error("injected failure")
        added.append(1)
        real_add(self, image)

    monkeypatch.setattr(mediapy.VideoWriter, "add_image", failing_add)
    with pytest.raises(error, match="injected"):
        render.write_video(path, synthetic_frames(8), overwrite=existing)
    names = sorted(p.name for p in tmp_path.iterdir())
    assert names == (["out.mp4"] if existing else [])
    if existing:
        assert path.read_bytes() == b"previous run"


def test_output_path_needs_a_video_suffix_and_an_existing_directory(tmp_path) -> None:
    with pytest.raises(ValueError, match="path"):
        render.write_video(tmp_path / "clip.gif", synthetic_frames())
    with pytest.raises(FileNotFoundError, match="does not exist"):
        render.write_video(tmp_path / "missing" / "clip.mp4", synthetic_frames())


def test_ffmpeg_is_an_existing_executable() -> None:
    exe = render.ffmpeg_exe()
    assert os.path.isfile(exe) and os.access(exe, os.X_OK)


# ------------------------------------------------------------------ OpenGL backend choice


@pytest.fixture
def fresh_gl(monkeypatch):
    """A clean backend choice on a headless Linux box; the environment is restored after."""
    for var in ("MUJOCO_GL", "DISPLAY", "WAYLAND_DISPLAY", "PYOPENGL_PLATFORM"):
        monkeypatch.setenv(var, "x")
        monkeypatch.delenv(var)
    monkeypatch.setattr(_gl, "_state", {})
    monkeypatch.setattr(_gl.sys, "platform", "linux")
    return monkeypatch


def test_user_mujoco_gl_is_respected_without_probing(fresh_gl) -> None:
    fresh_gl.setenv("MUJOCO_GL", "OSMesa")
    fresh_gl.setattr(_gl, "egl_works", lambda: pytest.fail("probed EGL"))
    assert _gl.select_backend() == "osmesa"


def test_headless_prefers_egl_then_falls_back_to_osmesa(fresh_gl) -> None:
    fresh_gl.setattr(_gl, "egl_works", lambda: False)
    fresh_gl.setattr(_gl, "osmesa_loads", lambda: True)
    assert _gl.select_backend() == "osmesa"
    assert os.environ["MUJOCO_GL"] == "osmesa"


def test_a_display_leaves_mujoco_gl_unset(fresh_gl) -> None:
    fresh_gl.setenv("DISPLAY", ":0")
    assert _gl.select_backend() == "glfw"
    assert "MUJOCO_GL" not in os.environ


def test_no_backend_raises_one_line_render_error_saying_what_to_install(fresh_gl) -> None:
    fresh_gl.setattr(_gl, "_load", lambda names: None)
    with pytest.raises(_gl.RenderError) as info:
        _gl.ensure_gl_backend()
    message = str(info.value)
    assert "\n" not in message
    assert "libegl1" in message and "libgl1-mesa-dri" in message and "libosmesa6" in message
    assert isinstance(info.value, RuntimeError)
    assert render.RenderError is _gl.RenderError
