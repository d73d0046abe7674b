"""Videos and figures as a robotics user reads them (issue 31, items 1-4): the legend never
printed over the error text, the arm framed larger in reproduce's panels, a held payload drawn
(lying where it was picked up, riding on the flange, lying where it was put down) with a
legend entry, grasp and release marked in the figures, progress lines when stderr is a log.

Frames are checked by their pixels: the legend's square in the ghost's colour with no white
text inside its box, the payload's gold below the text band.
"""

from __future__ import annotations

import io
import subprocess
import sys
from pathlib import Path

import imageio_ffmpeg
import numpy as np
import pytest
from numpy.typing import NDArray

from pumactl import _gl, plots
from pumactl.frames import GHOST_RGBA
from pumactl.model import Payload, load_model, pose

try:
    from pumactl import render
except _gl.RenderError as exc:  # a machine without EGL or OSMesa
    pytest.skip(f"no OpenGL backend: {exc}", allow_module_level=True)

DT = 1e-3
ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def log() -> dict[str, NDArray[np.float64]]:
    """0.6 s at 1 kHz: qz → qf, the arm 0.2 rad behind on j1-j3 (a visible tool error)."""
    t = np.arange(601) * DT
    s = t / t[-1]
    q_ref = pose("qz") + np.outer(10 * s**3 - 15 * s**4 + 6 * s**5, pose("qf") - pose("qz"))
    return {"time_s": t, "q": q_ref - np.array([0.2, 0.2, 0.2, 0, 0, 0]), "q_ref": q_ref}


def _rgb(c) -> NDArray[np.int_]:
    return np.round(255 * np.asarray(c[:3])).astype(int)


def _mask(img: NDArray[np.uint8], rgb, tol: int) -> NDArray[np.bool_]:
    return np.all(np.abs(img.astype(int) - np.asarray(rgb)[None, None]) <= tol, axis=2)


def _gold(img: NDArray[np.uint8]) -> NDArray[np.bool_]:
    rgb = img.astype(int)
    return (rgb[..., 0] > 150) & (rgb[..., 1] > 90) & (rgb[..., 2] < 60)  # the payload's hue


# ------------------------------------------------------------------ 1: legend and text

@pytest.mark.parametrize("width", [426, 480])  # a third of 1280 and reproduce's panel
def test_the_legend_is_never_printed_over_the_error_text(log, width) -> None:
    model = load_model(scene=True, payload=Payload.paper())
    ov = render.Overlay("PD-CTC", "disturbance+payload")
    frames = render.render_frames(model, log["time_s"], log["q"], q_ref=log["q_ref"], fps=5,
                                  width=width, height=360, overlay=ov, antialias=False)
    painter = render._Painter(width, 360)
    rows = render._overlay_rows(ov, 0.0, np.zeros(6), np.zeros(6), True, True)
    assert not painter.fits_side_by_side(*rows[1])  # errors and legend do not share a line
    lines = painter.lines(rows)
    assert len(lines) == 3 and lines[2] == ([], rows[1][1])  # the legend on a line of its own
    band = render._band_px(ov, width, 360, ghost=True, payload=True, has_ref=True)
    img = frames[len(frames) // 2]
    legend = _mask(img[:band], _rgb(GHOST_RGBA), 40)  # "■ reference" in the ghost's colour
    ys, xs = np.nonzero(legend)
    assert xs.size > 30, "no legend drawn"
    # the legend sits on the third line, right-aligned ...
    assert ys.min() >= painter.pad + 2 * painter.line - 2 and xs.max() > width - 140
    # ... its square is a solid block of the ghost's colour ...
    sq = legend[:, xs.min():xs.min() + painter.px // 2]
    assert sq.sum() >= (painter.px // 3) ** 2
    # ... and no white text shares its box (before, "tool 27.62 mm 18.41°" ran through it)
    box = img[ys.min():ys.max() + 1, xs.min():xs.max() + 1]
    assert not _mask(box, render._Painter.TEXT_RGB, 40).any()


def test_a_wide_panel_keeps_the_two_line_band(log) -> None:
    ov = render.Overlay("PD-CTC", "nominal")
    assert render._band_px(ov, 1280, 720, ghost=True, payload=True, has_ref=True) == \
        render._Painter(1280, 720).band_px


def test_reproduce_panels_are_portrait_and_the_arm_fills_more_of_them() -> None:
    """reproduce's panels: 480 × 640 (the same pixels as 640 × 480), so the tall arm is
    framed a third larger; the framing is fitted to the same motion."""
    import inspect

    from pumactl import reproduce

    assert inspect.signature(reproduce.reproduce).parameters["video_size"].default == (480, 640)
    model = load_model(scene=True, payload=Payload.paper())
    t = np.arange(301) * 0.02
    s = t / t[-1]
    q = pose("qz") + np.outer(10 * s**3 - 15 * s**4 + 6 * s**5, pose("qf") - pose("qz"))
    sizes = {}
    for w, h in ((640, 480), (480, 640)):
        lay = render._layout(w, h, True, "wrist", render._Painter(w, h).band_for(3))
        f = render._frame_main(model, q, q, lay, camera="wide", width=w, height=h)
        focal = (h / 2) / np.tan(np.radians(model.vis.global_.fovy) / 2)
        sizes[(w, h)] = focal / f.distance_m  # pixels per metre at the look-at point
    assert sizes[(480, 640)] > 1.25 * sizes[(640, 480)]


def test_an_inset_is_laid_over_a_corner_the_arm_never_enters() -> None:
    """The picture-in-picture framing keeps every sampled point of the arm out of the inset
    box (when it is chosen, it draws the arm larger than framing beside the inset)."""
    model = load_model(scene=True)
    q = np.stack([pose("qz"), pose("qz")])  # the arm upright: the top right corner is free
    lay = render._layout(640, 480, True, "wrist")
    fr = render.frame_run(model, q, None, camera="wide", width=640, height=480,
                          rect=lay.full, avoid=lay.inset)
    import mujoco

    data = mujoco.MjData(model)
    qadr = [model.jnt_qposadr[model.joint(n).id] for n in ("j1", "j2", "j3", "j4", "j5", "j6")]
    data.qpos[qadr] = q[0]
    mujoco.mj_kinematics(model, data)
    pts = render._geom_points(model, data, np.flatnonzero(model.geom_bodyid > 0))
    focal = 240 / np.tan(np.radians(model.vis.global_.fovy) / 2)
    u, v, _ = render._project(pts, np.asarray(fr.lookat_m), fr.distance_m,
                              render._basis(fr.azimuth_deg, fr.elevation_deg), focal, 640, 480)
    x0, y0, x1, y1 = lay.inset
    assert not np.any((u >= x0) & (u <= x1) & (v >= y0) & (v <= y1))
    best = render._frame_main(model, q, None, lay, camera="wide", width=640, height=480)
    beside = render.frame_run(model, q, None, camera="wide", width=640, height=480,
                              rect=lay.main)
    assert best.distance_m == min(fr.distance_m, beside.distance_m)


# ------------------------------------------------------------------ 2: the held payload

def test_a_held_payload_is_drawn_lying_held_and_put_down_with_a_legend_entry(log) -> None:
    model = load_model(scene=True, payload=Payload.paper())
    held = (0.2, 0.4)
    ov = render.Overlay("PD-CTC", "pick-and-place")
    frames = render.render_frames(model, log["time_s"], log["q"], q_ref=log["q_ref"], fps=20,
                                  width=320, height=240, overlay=ov, held_s=held,
                                  antialias=False)
    times = render.frame_times(log["time_s"], 20)
    band = render._band_px(ov, 320, 240, ghost=True, payload=True, has_ref=True, held_s=held)
    centres = []
    for img in frames:
        gold = _gold(img[band:])
        assert gold.sum() > 15, "the payload is not drawn"
        ys, xs = np.nonzero(gold)
        centres.append((xs.mean(), ys.mean()))
    centres = np.array(centres)
    before = centres[times < held[0] - 1e-9]
    during = centres[(times > held[0] + 0.05) & (times < held[1] - 1e-9)]
    after = centres[times >= held[1] + 0.1]  # once the flange has left it
    assert len(before) >= 3 and len(after) >= 3 and len(during) >= 2
    # lying still where it was picked up, and where it was put down, while the arm moves
    assert np.ptp(before, axis=0).max() < 1.0 and np.ptp(after, axis=0).max() < 1.0
    assert np.linalg.norm(after[0] - before[0]) > 5.0  # it was carried
    assert np.ptp(during, axis=0).max() > 2.0  # it moves with the flange
    # the legend names it, in gold, with the times it was held
    rows = render._overlay_rows(ov, 0.0, np.zeros(6), np.zeros(6), True, True, held)
    assert "■ payload, held 0.20–0.40 s" in [t for t, _, _ in rows[1][1]]
    assert _gold(frames[0][:band]).sum() > 10


def test_a_pick_and_place_result_gives_its_video_the_payload_and_its_times() -> None:
    from pumactl.simulate import simulate
    from pumactl.tasks import task_setup

    scen, cfg = task_setup("pick-and-place", hold_s=0.0)
    r = simulate("pd", scen, cfg)
    held = r.extra["payload_held"]
    assert render._run_field(r, "held_s") == (held["from_s"], held["to_s"])
    assert render._run_field(r, "payload").mass_kg == 2.0
    assert render._run_field({"time_s": [0.0]}, "held_s") is None
    with pytest.raises(ValueError, match="held_s must be two finite times"):
        render._held((2.0, 1.0))


@pytest.mark.slow
def test_video_of_a_pick_and_place_draws_the_payload_in_a_fresh_process(tmp_path) -> None:
    out = tmp_path / "pnp.mp4"
    proc = subprocess.run([sys.executable, "-m", "pumactl", "video", "--controller", "pd",
                           "--path", "pick-and-place", "--hardware", "puma", "--fps", "2",
                           "--width", "320", "--height", "240", "--no-shadows", "--out",
                           str(out)], capture_output=True, text=True, timeout=600, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    gen = imageio_ffmpeg.read_frames(str(out))
    meta = next(gen)
    w, h = meta["size"]
    frames = [np.frombuffer(f, dtype=np.uint8).reshape(h, w, 3) for f in gen]
    band = 60
    assert all(_gold(f[band:]).sum() > 5 for f in frames)  # before, while and after held
    assert _gold(frames[len(frames) // 2][:band]).sum() > 5  # the legend's entry
    # the log is not a terminal: progress comes as lines
    assert "pnp.mp4: " in proc.stderr and " frames (100 %)" in proc.stderr


# ------------------------------------------------------------------ 3: grasp and release

def _captured_figures(monkeypatch) -> list:
    from matplotlib.figure import Figure

    seen: list = []
    real = Figure.savefig

    def keep(self, *a, **k):
        seen.append(self)
        return real(self, *a, **k)

    monkeypatch.setattr(Figure, "savefig", keep)
    return seen


def test_grasp_and_release_are_marked_in_the_tool_path_and_tracking_figures(monkeypatch,
                                                                          tmp_path) -> None:
    from pumactl.simulate import simulate
    from pumactl.tasks import task_setup

    scen, cfg = task_setup("pick-and-place", hold_s=0.0)
    r = simulate("pd", scen, cfg)
    t0, t1 = r.extra["payload_held"]["from_s"], r.extra["payload_held"]["to_s"]
    figs = _captured_figures(monkeypatch)
    plots.plot_tool_path(r, tmp_path / "tool.png")
    plots.plot_tracking_and_error_overview(r, tmp_path / "tracking.png")
    assert len(figs) == 2
    for fig in figs:
        labels = {ln.get_label(): ln.get_xdata()[0] for ax in fig.axes for ln in ax.lines
                  if ln.get_label().startswith(("grasp", "release"))}
        assert labels == {f"grasp (t = {t0:.3g} s)": t0, f"release (t = {t1:.3g} s)": t1}
    # the tool path's 3-D plot marks the points of the path where they happen
    ax3 = next(ax for ax in figs[0].axes if ax.name == "3d")
    names = [h.get_label() for h in ax3.get_legend().legend_handles]
    assert f"grasp (t = {t0:.3g} s)" in names and f"release (t = {t1:.3g} s)" in names
    # a run without a grasp has no such lines
    figs.clear()
    plain = simulate("pd", "nominal", duration_s=0.3, hold_s=0.1)
    plots.plot_tracking_and_error_overview(plain, tmp_path / "plain.png")
    assert not [ln for ax in figs[0].axes for ln in ax.lines
                if ln.get_label().startswith(("grasp", "release"))]


# ------------------------------------------------------------------ 4: progress in a log

def test_progress_writes_log_lines_every_few_seconds_when_stderr_is_not_a_terminal(
        monkeypatch) -> None:
    clock = iter(np.arange(0.0, 100.0, 1.0))
    monkeypatch.setattr(render.time, "monotonic", lambda: float(next(clock)))
    err = io.StringIO()
    monkeypatch.setattr(sys, "stderr", err)
    step, close = render._progress(True, 40, "run.mp4")
    for done in range(1, 41):
        step(done)
    close()
    lines = err.getvalue().splitlines()
    # t = 0 at the start, one call per second: a line at 5, 10, ... s and one at the end
    assert lines[0] == "run.mp4: 5/40 frames (12 %), 5 s"
    assert lines[-1] == "run.mp4: 40/40 frames (100 %), 40 s"
    assert len(lines) == 8  # 5, 10, ..., 40 s (the last frame falls on the 40 s mark)
    assert render.PROGRESS_LOG_EVERY_S == 5.0
