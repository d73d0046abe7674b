"""pumactl.render: frame sampling, ghost and overlay, MP4 output, argument checks, file safety.

Small frames (160×120) and half-second logs keep the module to a few seconds of rendering.
"""

from __future__ import annotations

import os
import time
from pathlib import Path
from types import SimpleNamespace

import imageio_ffmpeg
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


def test_overlay_is_a_band_across_the_top_and_touches_nothing_below_it(model, log) -> None:
    args = (model, log["time_s"], log["q"])
    kw = {"q_ref": log["q_ref"], "fps": 10, "width": W, "height": H, "framing": False}
    plain = render.render_frames(*args, **kw)
    text = render.render_frames(*args, overlay=render.Overlay("PD-CTC", "nominal"), **kw)
    band = render._band_px(render.Overlay("PD-CTC", "nominal"), W, H, ghost=True,
                           payload=False, has_ref=True)
    assert 0 < band < H // 3 + 1
    corner = np.abs(text[:, :band, :60].astype(int) - plain[:, :band, :60].astype(int))
    below = np.abs(text[:, band:].astype(int) - plain[:, band:].astype(int))
    assert corner.mean() > 10
    assert below.max() == 0


def _projected(model, q, framing: render.Framing, width: int, height: int, k=None):
    """Pixel coordinates of every geom-box corner of the arm in pose q [rad]."""
    import mujoco

    data = mujoco.MjData(model)
    data.qpos[:6] = q
    mujoco.mj_kinematics(model, data)
    geoms = np.flatnonzero(model.geom_bodyid > 0)
    pts = render._geom_points(model, data, geoms)
    basis = render._basis(framing.azimuth_deg, framing.elevation_deg)
    focal = (height / 2) / np.tan(np.radians(model.vis.global_.fovy) / 2)
    lookat = framing.lookat(k or 0)
    u, v, z = render._project(pts, lookat, framing.distance_m, basis, focal, width, height)
    return u, v, z


@pytest.mark.parametrize("camera", ["wide", "side", "free"])
def test_framing_keeps_arm_and_ghost_inside_the_free_rectangle_all_run_long(
        model, log, camera) -> None:
    times = render.frame_times(log["time_s"], 10)
    q = render.resample(log["time_s"], log["q"], times)
    qr = render.resample(log["time_s"], log["q_ref"], times)
    rect = (10, 60, 600, 470)
    f = render.frame_run(model, q, qr, camera=camera, width=640, height=480, rect=rect)
    heights = []
    for k in range(times.size):  # every frame, not only the sampled ones
        for pose_k in (q[k], qr[k]):
            u, v, z = _projected(model, pose_k, f, 640, 480)
            assert z.min() > 0
            assert u.min() >= rect[0] - 1e-6 and u.max() <= rect[2] + 1e-6
            assert v.min() >= rect[1] - 1e-6 and v.max() <= rect[3] + 1e-6
            heights.append((v.min(), v.max(), u.min(), u.max()))
    h = np.array(heights)
    # the motion fills the rectangle along its tighter direction (fill 0.94)
    fill_v = (h[:, 1].max() - h[:, 0].min()) / (rect[3] - rect[1])
    fill_u = (h[:, 3].max() - h[:, 2].min()) / (rect[2] - rect[0])
    assert max(fill_u, fill_v) > 0.85


def test_wrist_close_up_follows_the_wrist_and_keeps_the_payload_in_view(log) -> None:
    import mujoco

    from pumactl.model import Payload

    m = load_model(scene=True, payload=Payload.paper())
    times = render.frame_times(log["time_s"], 10)
    q = render.resample(log["time_s"], log["q"], times)
    f = render.frame_run(m, q, None, camera="wrist", width=200, height=200)
    assert f.anchors_m is not None and f.anchors_m.shape == (times.size, 3)
    data = mujoco.MjData(m)
    payload_geoms = np.flatnonzero(m.geom_bodyid == m.body("payload").id)
    basis = render._basis(f.azimuth_deg, f.elevation_deg)
    focal = 100 / np.tan(np.radians(m.vis.global_.fovy) / 2)
    for k in range(times.size):
        data.qpos[:6] = q[k]
        mujoco.mj_kinematics(m, data)
        pts = render._geom_points(m, data, payload_geoms)
        u, v, z = render._project(pts, f.lookat(k), f.distance_m, basis, focal, 200, 200)
        assert u.min() >= 0 and u.max() <= 200 and v.min() >= 0 and v.max() <= 200


def test_payload_is_drawn_gold_unlike_the_cyan_ghost(log) -> None:
    from pumactl.model import Payload

    m = load_model(scene=True, payload=Payload.paper())
    frames = render.render_frames(m, log["time_s"][:2], log["q"][:2], q_ref=log["q_ref"][:2],
                                  fps=10, width=320, height=240, camera="wrist")
    rgb = frames[0].reshape(-1, 3).astype(int)
    gold = (rgb[:, 0] > 150) & (rgb[:, 1] > 90) & (rgb[:, 2] < 60)  # the payload's hue
    assert gold.mean() > 0.01
    ghost, payload = np.array(render.GHOST_RGBA[:3]), np.array(render.PAYLOAD_RGBA[:3])
    assert np.abs(ghost - payload).max() > 0.5


def test_wrist_inset_puts_a_framed_close_up_in_the_top_right_corner(model, log) -> None:
    kw = {"q_ref": log["q_ref"], "fps": 10, "width": 320, "height": 240,
          "overlay": render.Overlay("PD-CTC", "nominal")}
    plain = render.render_frames(model, log["time_s"], log["q"], **kw)
    inset = render.render_frames(model, log["time_s"], log["q"], inset="wrist", **kw)
    box = render._layout(320, 240, True, "wrist").inset
    x0, y0, x1, y1 = box
    assert x1 - x0 >= 0.3 * 320 and y0 >= render._Painter(320, 240).band_px
    assert (inset[:, y0, x0:x1] == 235).all()  # its light border
    assert np.abs(inset[:, y0:y1, x0:x1].astype(int) - plain[:, y0:y1, x0:x1]).mean() > 5
    # its label: a dark box with light text at the close-up's bottom left
    painter = render._Painter(320, 240)
    h = painter.line + painter.pad
    tag = inset[:, y1 - 2 - h:y1 - 2, x0 + 2:x0 + 2 + 3 * painter.px].astype(int)
    assert (tag.mean(axis=3) < 80).mean() > 0.5 and (tag.min(axis=3) > 200).any()
    with pytest.raises(ValueError, match="inset"):
        render.render_frames(model, log["time_s"], log["q"], inset="elbow", **kw)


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


def test_video_options_object_and_keywords_give_the_same_video(log, tmp_path) -> None:
    runs = [{"label": name, **log} for name in ("a", "b", "c")]
    opts = render.VideoOptions(fps=4, width=W, height=H, columns=2, shadows=False)
    by_object = render.render_comparison_video(tmp_path / "o.mp4", runs, opts)
    # keywords replace the fields of the options given
    mixed = render.render_comparison_video(tmp_path / "m.mp4", runs,
                                           render.VideoOptions(fps=30, width=W, height=H),
                                           fps=4, columns=2, shadows=False)
    assert np.array_equal(read_video(by_object)[1], read_video(mixed)[1])
    with pytest.raises(TypeError, match=r"unexpected keyword argument 'fsp' \(video options: "
                                        r"fps, width, height"):
        render.render_comparison_video(tmp_path / "x.mp4", runs, opts, fsp=5)
    with pytest.raises(ValueError, match="options must be a VideoOptions, got {'fps': 4}"):
        render.render_run_video(tmp_path / "x.mp4", log["time_s"], log["q"], options={"fps": 4})
    assert not (tmp_path / "x.mp4").exists()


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
    real_add = render._FfmpegWriter.add_image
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

    monkeypatch.setattr(render._FfmpegWriter, "add_image", failing_add)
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


# ------------------------------------------------------------------ parallel, signals, partials


def test_parallel_workers_give_the_same_video_as_one_process(log, tmp_path) -> None:
    runs = [{"label": "A", "time_s": log["time_s"], "q": log["q"], "q_ref": log["q_ref"]},
            {"label": "B", "time_s": log["time_s"], "q": log["q_ref"], "q_ref": log["q_ref"]}]
    kw = {"fps": 20, "width": W, "height": H}
    one = render.render_comparison_video(tmp_path / "one.mp4", runs, workers=1, **kw)
    seen = []
    two = render.render_comparison_video(tmp_path / "two.mp4", runs, workers=2,
                                         progress=lambda done, total: seen.append(done), **kw)
    m1, f1 = read_video(one)
    m2, f2 = read_video(two)
    assert f1.shape == f2.shape == (11, H, 2 * W, 3)
    assert np.abs(f1.astype(int) - f2.astype(int)).mean() < 2.0  # only the encoder differs
    assert seen and seen[-1] == 11
    assert sorted(p.name for p in tmp_path.iterdir()) == ["one.mp4", "two.mp4"]


def _partial(folder: Path, name: str) -> Path:
    path = folder / name
    path.write_bytes(b"left by a killed run")
    return path


def test_stale_partials_of_our_naming_are_cleaned_up_on_the_next_write(tmp_path) -> None:
    import subprocess
    import sys

    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                          capture_output=True, text=True, check=True).stdout.strip()
    stale_pid = _partial(tmp_path, f".clip.{dead}-0123456789.partial.mp4")
    stale_seg = _partial(tmp_path, f".other.{dead}-abcdef0123.partial-1.mp4")
    old = _partial(tmp_path, ".clip.0123456789.partial.mp4")  # an older version's name
    os.utime(old, (time.time() - 3600, time.time() - 3600))
    live = _partial(tmp_path, f".clip.{os.getppid()}-0123456789.partial.mp4")  # alive
    fresh_old = _partial(tmp_path, ".new.9876543210.partial.mp4")  # recent: may be in use
    foreign = [_partial(tmp_path, n) for n in (".clip.partial.mp4", "clip.0123456789.partial.mp4",
                                                ".clip.0123456789.partial.mp4.bak", "x.mp4")]
    render.write_video(tmp_path / "clip.mp4", synthetic_frames())
    assert not stale_pid.exists() and not stale_seg.exists() and not old.exists()
    assert live.exists() and fresh_old.exists()
    assert all(p.exists() for p in foreign)


def test_output_folder_named_like_an_option_reaches_ffmpeg_as_a_path(tmp_path,
                                                                    monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)
    Path("-y").mkdir()
    path = render.write_video(Path("-y/v.mp4"), synthetic_frames())
    assert path.is_absolute() and (tmp_path / "-y" / "v.mp4").is_file()
    assert read_video(tmp_path / "-y" / "v.mp4")[1].shape[0] == 8


@pytest.mark.slow
@pytest.mark.parametrize("extra", [[], ["--compare"]], ids=["one-process", "parallel-workers"])
def test_ctrl_c_during_encoding_says_interrupted_exits_130_and_leaves_nothing(tmp_path,
                                                                             extra) -> None:
    """SIGINT to the whole process group (what a terminal's Ctrl-C does) mid-encoding; with
    --compare the frames are rendered by worker processes (3 panels x 91 frames)."""
    import signal
    import subprocess
    import sys

    out = tmp_path / "v.mp4"
    proc = subprocess.Popen(
        [sys.executable, "-m", "pumactl", "video", "--duration", "3", "--hold", "0",
         "--width", "320", "--height", "240", "--out", str(out), *extra],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True,
        cwd=tmp_path)
    deadline = time.monotonic() + 120
    # wait until ffmpeg is writing our hidden partial file, then Ctrl-C the process group
    while not any(p.name.endswith(".partial.mp4") or ".partial-" in p.name
                  for p in tmp_path.iterdir()):
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < deadline
        time.sleep(0.05)
    time.sleep(0.5)
    os.killpg(proc.pid, signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert err.strip().splitlines()[-1] in ("pumactl video: interrupted",
                                            "pumactl: interrupted"), err
    assert "Traceback" not in err
    time.sleep(0.5)
    assert list(tmp_path.iterdir()) == []


def test_antialias_off_renders_the_same_picture_without_multisampling(model, log) -> None:
    kw = {"q_ref": log["q_ref"], "fps": 10, "width": W, "height": H}
    samples = int(model.vis.quality.offsamples)
    on = render.render_frames(model, log["time_s"], log["q"], **kw)
    off = render.render_frames(model, log["time_s"], log["q"], antialias=False, **kw)
    assert model.vis.quality.offsamples == samples > 0  # the model is left as it was
    diff = np.abs(on.astype(int) - off.astype(int))
    assert 0 < diff.mean() < 4  # only edges differ


def test_video_inset_flag_with_a_bad_value_is_one_line_and_exit_2(tmp_path, capsys) -> None:
    from pumactl.cli import main

    assert main(["video", "--inset", "elbow", "--out", str(tmp_path / "v.mp4")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--inset" in err[0] and "wrist" in err[0]
    assert list(tmp_path.iterdir()) == []
