"""The 3D replay page: what it records (the model's geoms, the body poses of the arm and of its
reference, the errors) and what Chromium draws from it.

The browser test opens a replay page in Debian's headless Chromium (WebGL in software): the
canvas is not blank, moving the time slider changes the drawn pixels, the body poses the page
drew at that time equal the recorded ``xpos``/``xquat`` (recomputed here with
``mj_kinematics`` from the run's joint angles), dragging with the mouse turns the view, and
the console has no errors. Its screenshot is kept in ``test-artifacts/replay.png``.
"""

from __future__ import annotations

import base64
import io
import json
import os
from pathlib import Path

import mujoco
import numpy as np
import pytest
from conftest import wait_for

from pumactl import params, replay, report_html
from pumactl.frames import PAYLOAD_RGBA
from pumactl.model import Payload, load_model
from pumactl.sim.serial import simulate

ROOT = Path(__file__).resolve().parents[1]
ARTIFACTS = Path(os.environ.get("PUMACTL_TEST_ARTIFACTS", ROOT / "test-artifacts"))
FPS = 50.0  # 20 ms: every frame time is a log sample (1 ms steps), so no interpolation


@pytest.fixture(scope="module")
def runs():
    return [simulate(c, "payload", duration_s=0.6, hold_s=0.2) for c in ("pd", "flc")]


@pytest.fixture(scope="module")
def data(runs):
    return replay.record(runs, fps=FPS)


def _kinematics(model, q_row, body):
    d = mujoco.MjData(model)
    for name, qk in zip(params.JOINT_NAMES, q_row, strict=True):
        d.qpos[model.jnt_qposadr[model.joint(name).id]] = qk
    mujoco.mj_kinematics(model, d)
    return d.xpos[model.body(body).id].copy(), d.xquat[model.body(body).id].copy()


def test_poses_are_the_bodies_xpos_and_xquat_at_the_frame_times(runs, data) -> None:
    model = load_model(scene=True, payload=Payload.paper())  # the payload scenario's plant
    scene = data["scenes"][data["runs"][0]["scene"]]
    assert scene["bodies"][:7] == ["base", "link1", "link2", "link3", "link4", "link5", "link6"]
    assert "payload" in scene["bodies"]  # the 6 kg block rides on link 6
    times = np.asarray(data["time_s"])
    assert times.size == 41 and np.allclose(np.diff(times), 1 / FPS)
    for r, run in enumerate(runs):
        rec = data["runs"][r]
        for k in (0, 17, 40):
            i = int(round(times[k] / 0.001))  # the log sample at this frame time
            assert run.time_s[i] == pytest.approx(times[k], abs=1e-9)
            for b, body in enumerate(scene["bodies"]):
                pos, quat = _kinematics(model, run.q[i], body)
                np.testing.assert_allclose(rec["pos"][k][3 * b:3 * b + 3], pos, atol=6e-6)
                np.testing.assert_allclose(rec["quat"][k][4 * b:4 * b + 4], quat, atol=6e-7)
                gpos, _ = _kinematics(model, run.q_d[i], body)
                ghost = data["ghosts"][rec["ghost"]]
                np.testing.assert_allclose(ghost["pos"][k][3 * b:3 * b + 3], gpos, atol=6e-6)
            # the readout: e = q_d − q [deg]
            np.testing.assert_allclose(rec["error_deg"][k], np.degrees(run.q_d[i] - run.q[i]),
                                       atol=6e-4)
    # both controllers follow one reference: one ghost is recorded, shared
    assert len(data["ghosts"]) == 1 and data["runs"][1]["ghost"] == 0


def test_the_scene_is_the_models_own_geoms(runs, data) -> None:
    model = load_model(scene=True)
    scene = data["scenes"][0]
    kinds = {g["type"] for g in scene["geoms"]}
    assert kinds == {"cylinder", "box", "capsule", "sphere"}  # the PUMA model: no meshes
    base = [g for g in scene["geoms"] if scene["bodies"][g["body"]] == "base"]
    plinth = model.geom_size[[i for i in range(model.ngeom)
                              if model.geom_bodyid[i] == model.body("base").id][0]]
    assert base[0]["type"] == "cylinder" and base[0]["size"][:2] == pytest.approx(plinth[:2])
    dark = model.mat_rgba[model.material("dark").id]
    assert base[0]["rgba"] == pytest.approx(dark, abs=1e-4)  # the material's colour
    gold = [g for g in scene["geoms"] if scene["bodies"][g["body"]] == "payload"]
    assert len(gold) == 1 and gold[0]["rgba"] == pytest.approx(PAYLOAD_RGBA)
    assert scene["static"][scene["bodies"].index("base")] is True  # the ghost skips it
    assert not any(scene["static"][scene["bodies"].index(f"link{j}")] for j in range(1, 7))
    # everything the page needs is JSON (no NaN)
    json.dumps(data, allow_nan=False)


def test_bad_runs_are_refused_with_a_message_naming_them(runs) -> None:
    with pytest.raises(ValueError, match="non-empty list of runs"):
        replay.record([])
    with pytest.raises(ValueError, match=r"runs\[0\] has no time_s or q"):
        replay.record([{"q": np.zeros((2, 6))}])
    short = simulate("pd", "nominal", duration_s=0.3, hold_s=0.1)
    with pytest.raises(ValueError, match=r"one time axis: runs\[1\]"):
        replay.record([runs[0], short])
    with pytest.raises(ValueError, match=r"runs\[0\]\.q must have shape \(3, 6\)"):
        replay.record([{"time_s": [0.0, 0.1, 0.2], "q": np.zeros((3, 5))}])


def test_a_page_carries_scripts_only_as_files_of_its_folder(tmp_path, runs) -> None:
    replay.write_replay(tmp_path, runs[:1], fps=FPS)
    names = sorted(p.relative_to(tmp_path).as_posix() for p in tmp_path.rglob("*"))
    assert names == sorted(["replay", *replay.OUTPUT_NAMES])
    assert (tmp_path / "replay" / "three-LICENSE.txt").read_text().startswith("The MIT License")
    page = report_html.write_report(tmp_path, "T", [report_html.Section(
        "Replay", replay.replay_html())], info={}).read_text()
    assert page.count("<script src=\"replay/") == 3
    inline = report_html.Section("S", "<script>fetch('https://cdn.example/x.js')</script>")
    with pytest.raises(ValueError, match="not inline"):
        report_html.write_report(tmp_path, "T", [inline], info={}, filename="bad.html")
    cdn = report_html.Section("S", '<script src="https://cdn.example/three.js"></script>')
    with pytest.raises(ValueError, match="not a relative path"):
        report_html.write_report(tmp_path, "T", [cdn], info={}, filename="bad.html")


# ------------------------------------------------------------------ in the browser


@pytest.fixture(scope="module")
def page(tmp_path_factory, runs) -> Path:
    out = tmp_path_factory.mktemp("replay")
    replay.write_replay(out, runs, fps=FPS)
    return report_html.write_report(out, "replay", [report_html.Section(
        "Replay in 3D", replay.replay_html("PD-CTC and FLC with the 6 kg payload"))], info={})


def _canvas(browser) -> np.ndarray:
    from PIL import Image

    url = browser.execute_script("return document.getElementById('replay-canvas')"
                                 ".toDataURL('image/png')")
    img = Image.open(io.BytesIO(base64.b64decode(url.split(",", 1)[1]))).convert("RGB")
    return np.asarray(img).astype(np.int16)


def _slide(browser, k: int) -> None:
    """Move the time slider as a user does: set its value, fire ``input``."""
    browser.execute_script("const s = document.getElementById('replay-slider'); "
                           f"s.value = '{k}'; s.dispatchEvent(new Event('input'));")


def test_replay_in_headless_chromium_draws_the_recorded_poses(page, browser, runs) -> None:
    from selenium.webdriver.common.action_chains import ActionChains

    browser.get(page.as_uri())
    assert wait_for(browser, "return window.pumactlReplay && window.pumactlReplay.ready"), \
        browser.get_log("browser")
    first = _canvas(browser)
    assert first.shape[1] >= 600 and first.std() > 15  # not blank: arm, floor, background
    assert len(np.unique(first[::3, ::3].reshape(-1, 3) // 8, axis=0)) > 100
    n = browser.execute_script("return window.pumactlReplay.nFrames")
    assert n == 41
    k = 30
    _slide(browser, k)
    assert browser.execute_script("return window.pumactlReplay.frame") == k
    later = _canvas(browser)
    changed = np.any(np.abs(later - first) > 24, axis=2).mean()
    assert changed > 0.005, changed  # the arms moved on the canvas
    # the page's drawn poses at the slider's time are the recorded xpos/xquat
    t = browser.execute_script("return window.pumactlReplay.time_s")
    assert t == pytest.approx(k / FPS, abs=1e-6)
    bodies = browser.execute_script("return window.pumactlReplay.bodies(0)")
    model = load_model(scene=True, payload=Payload.paper())
    i = int(round(t / 0.001))
    for r, run in enumerate(runs):
        for b, body in enumerate(bodies):
            drawn = browser.execute_script(f"return window.pumactlReplay.pose({r}, {b})")
            pos, quat = _kinematics(model, run.q[i], body)
            np.testing.assert_allclose(drawn["pos"], pos, atol=1e-5, err_msg=f"{r} {body}")
            np.testing.assert_allclose(drawn["quat"], quat, atol=1e-5, err_msg=f"{r} {body}")
            if body != "base":  # the ghost is the moving arm
                ghost = browser.execute_script(f"return window.pumactlReplay.ghostPose({r}, {b})")
                np.testing.assert_allclose(ghost["pos"], _kinematics(model, run.q_d[i], body)[0],
                                           atol=1e-5)
    # the readout shows e = q_d − q at that time
    cells = browser.execute_script("return Array.from(document.getElementById('replay-row-1')"
                                   ".cells).map(c => c.textContent)")
    e = np.degrees(runs[1].q_d[i] - runs[1].q[i])
    assert float(cells[1]) == pytest.approx(np.max(np.abs(e)), abs=2e-3)
    assert float(cells[6]) == pytest.approx(e[4], abs=2e-3)
    # the mouse turns the view (OrbitControls)
    canvas = browser.find_element("id", "replay-canvas")
    before = _canvas(browser)
    ActionChains(browser).move_to_element(canvas).click_and_hold().move_by_offset(160, 40) \
        .release().perform()
    turned = np.any(np.abs(_canvas(browser) - before) > 24, axis=2).mean()
    assert turned > 0.02, turned
    assert browser.execute_script("return window.pumactlReplay.frame") == k  # time kept
    errors = [e for e in browser.get_log("browser") if e.get("level") == "SEVERE"]
    assert not errors, errors
    browser.execute_script("window.pumactlReplay.setLayout('side'); "
                           "document.getElementById('replay').scrollIntoView()")
    browser.execute_script("window.pumactlReplay.setFrame(40)")
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    shot = ARTIFACTS / "replay.png"
    assert browser.find_element("id", "replay").screenshot(str(shot))
    assert shot.stat().st_size > 30_000


@pytest.fixture(scope="module")
def anchored_page(tmp_path_factory, runs) -> Path:
    """A report whose replay section comes after a tall figure (as in reproduce's page):
    the browser's first jump to ``#replay-in-3d`` happens before the figure has its size."""
    from PIL import Image

    out = tmp_path_factory.mktemp("anchor")
    Image.new("RGB", (1200, 2400), (250, 250, 250)).save(out / "tall.png")
    replay.write_replay(out, runs, fps=FPS)
    return report_html.write_report(out, "anchor", [
        report_html.Section("Figure", report_html.figure("tall.png", "a tall figure", wide=True)),
        report_html.Section("Replay in 3D", replay.replay_html("the replay"))], info={})


def test_a_link_to_the_replay_section_opens_it_with_the_scene_drawn(anchored_page,
                                                                    browser) -> None:
    from PIL import Image

    browser.get(anchored_page.as_uri() + "#replay-in-3d")
    assert wait_for(browser, "return window.pumactlReplay && window.pumactlReplay.ready && "
                             "window.pumactlReplay.anchored && document.readyState === "
                             "'complete'"), browser.get_log("browser")
    wait_for(browser, "return document.querySelector('img').complete")
    top = browser.execute_script(
        "return document.getElementById('replay-in-3d').getBoundingClientRect().top")
    assert browser.execute_script("return window.scrollY") > 1500  # past the tall figure
    assert abs(top) <= 2, top  # the section starts at the top of the view
    # what the reader sees (the viewport, not the canvas buffer) shows the scene drawn
    shot = np.asarray(Image.open(io.BytesIO(browser.get_screenshot_as_png())).convert("RGB"))
    rect = browser.execute_script("const r = document.getElementById('replay-canvas')"
                                  ".getBoundingClientRect(); return [r.left, r.top, r.right, "
                                  "r.bottom, window.devicePixelRatio]")
    x0, y0, x1, y1, dpr = rect
    view = shot[int(max(y0, 0) * dpr):int(min(y1, shot.shape[0] / dpr) * dpr),
                int(x0 * dpr):int(x1 * dpr)].astype(np.int16)
    assert view.shape[0] > 200 and view.shape[1] > 600
    assert view.std() > 15 and len(np.unique(view[::3, ::3].reshape(-1, 3) // 8, axis=0)) > 50
    # a reader who scrolls away is left where they scrolled
    browser.execute_script("window.dispatchEvent(new WheelEvent('wheel')); window.scrollTo(0, 0);"
                           "document.querySelector('img').dispatchEvent(new Event('load'))")
    assert browser.execute_script("return window.scrollY") == 0
    errors = [e for e in browser.get_log("browser") if e.get("level") == "SEVERE"]
    assert not errors, errors
