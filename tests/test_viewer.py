"""``pumactl view``: the live loop and its keys, and the real GLFW window under Xvfb.

The window tests start their own Xvfb (``xvfb`` package), run ``pumactl view`` in it, grab the
screen with ``xwd`` (``x11-apps``) and keep the screenshot in ``test-artifacts/viewer.png``.
With ``CI=true`` a missing Xvfb fails them; elsewhere they skip, saying what to install.
"""

from __future__ import annotations

import os
import shutil
import signal
import struct
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import missing_tool

from pumactl import viewer
from pumactl.cli import main

ROOT = Path(__file__).resolve().parents[1]
ARTIFACTS = Path(os.environ.get("PUMACTL_TEST_ARTIFACTS", ROOT / "test-artifacts"))
INSTALL = "apt-get install -y xvfb x11-apps"


def _missing(what: str) -> None:
    missing_tool(what, INSTALL)


# ------------------------------------------------------------------ the loop without a window


def test_live_loop_tracks_like_simulate_with_the_same_settings() -> None:
    from pumactl.simulate import simulate

    loop = viewer.LiveLoop("pid", "disturbance+payload", duration_s=0.3, hold_s=0.1)
    loop.step(400)
    ref = simulate("pid", "disturbance+payload", duration_s=0.3, hold_s=0.1)
    # the viewer's plant is the scene model (floor, cameras): the same physics
    np.testing.assert_allclose(loop.data.qpos[loop.qadr], ref.q[-1], atol=1e-9)
    assert loop.t == pytest.approx(0.4)


def test_keys_pause_restart_switch_controller_and_toggle_disturbance_and_payload() -> None:
    loop = viewer.LiveLoop("pd", "nominal", duration_s=0.2, hold_s=0.0)
    assert not loop.disturbance_on and not loop.payload_on
    assert loop.handle_key(viewer.KEY_SPACE) == "paused" and loop.paused
    assert loop.handle_key(viewer.KEY_SPACE) == "running" and not loop.paused
    assert loop.handle_key(ord("C")) == "controller PID-CTC" and loop.controller == "pid"
    assert loop.handle_key(ord("C")) == "controller FLC"
    assert loop.handle_key(ord("C")) == "controller Fuzzy PID"
    assert loop.handle_key(ord("C")) == "controller PD+g"
    for label in ("SMC", "Adaptive", "Passivity-based", "CTC + DOB", "OSC", "Cartesian PD+g",
                  "SMC (CTC + switching)", "Passivity-based (PD-CTC + C·s)",
                  "Adaptive (PD-CTC + Slotine-Li)"):
        assert loop.handle_key(ord("C")) == f"controller {label}"
    assert loop.handle_key(ord("C")) == "controller PD-CTC"  # round again
    assert loop.handle_key(ord("F")) == "disturbance on"
    assert loop.handle_key(ord("P")) == "payload on"
    assert loop.model.body_mass[loop.model.body("payload").id] == pytest.approx(6.0)
    loop.step(100)
    loaded = np.abs(loop.error_deg()).max()
    assert loop.handle_key(viewer.KEY_BACKSPACE) == "restarted" and loop.t == 0.0
    loop.handle_key(ord("P"))
    loop.handle_key(ord("F"))
    assert loop.model.body_mass[loop.model.body("payload").id] == 0.0
    loop.step(100)
    assert np.abs(loop.error_deg()).max() < 0.1 * loaded  # the load and force are gone
    assert loop.handle_key(ord("Z")) is None


def test_bad_rate_and_replay_file_are_one_line_usage_errors(tmp_path, capsys) -> None:
    for argv in (["view", "--rate", "0"], ["view", "--rate", "nan"], ["view", "--rate", "x"],
                 ["view", "--rate", "1000"], ["view", "--replay", str(tmp_path / "no.npz")]):
        assert main(argv) == 2, argv
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("pumactl view:"), err
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"not a zip")
    assert main(["view", "--replay", str(bad)]) == 2
    assert "not a run saved by pumactl simulate" in capsys.readouterr().err


def test_view_without_a_display_says_what_to_do(monkeypatch, capsys) -> None:
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    if not sys.platform.startswith("linux"):
        pytest.skip("the display check is for Linux")
    assert main(["view", "--duration", "0.1", "--hold", "0"]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "needs a display" in err[0] and "xvfb-run" in err[0]


# ------------------------------------------------------------------ a real window under Xvfb


def read_xwd(data: bytes) -> np.ndarray:
    """An (H, W, 3) uint8 image from an ``xwd -root`` dump (24/32-bit TrueColor)."""
    fields = struct.unpack(">25I", data[:100])
    header_size, _, _, _, width, height = fields[:6]
    byte_order, bits_per_pixel, bytes_per_line = fields[7], fields[11], fields[12]
    red_mask, green_mask, blue_mask, ncolors = fields[14], fields[15], fields[16], fields[19]
    assert bits_per_pixel in (24, 32), bits_per_pixel
    size = bits_per_pixel // 8
    start = header_size + 12 * ncolors
    raw = np.frombuffer(data[start:start + bytes_per_line * height], dtype=np.uint8)
    pixels = raw.reshape(height, bytes_per_line)[:, :size * width].reshape(height, width, size)
    order = range(size) if byte_order else range(size - 1, -1, -1)  # MSB first or last
    words = np.zeros((height, width), dtype=np.uint32)
    for i in order:
        words = (words << 8) | pixels[..., i]

    def channel(mask: int) -> np.ndarray:
        shift = (mask & -mask).bit_length() - 1
        return ((words & mask) >> shift).astype(np.uint8)

    return np.stack([channel(red_mask), channel(green_mask), channel(blue_mask)], axis=-1)


@pytest.fixture(scope="module")
def display():
    xvfb = shutil.which("Xvfb")
    if xvfb is None or shutil.which("xwd") is None:
        _missing("Xvfb or xwd")
    read_fd, write_fd = os.pipe()
    proc = subprocess.Popen([xvfb, "-displayfd", str(write_fd), "-screen", "0", "1280x800x24",
                             "-nolisten", "tcp"], pass_fds=(write_fd,),
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    os.close(write_fd)
    with os.fdopen(read_fd) as f:
        number = f.readline().strip()
    if not number:
        proc.kill()
        pytest.fail("Xvfb did not report a display number")
    try:
        yield f":{number}"
    finally:
        proc.terminate()
        proc.wait(timeout=10)


def _viewer_env(display: str) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k != "MUJOCO_GL"}  # the window uses GLFW
    env["DISPLAY"] = display
    return env


def _screenshot(display: str) -> np.ndarray:
    dump = subprocess.run(["xwd", "-root", "-silent", "-display", display],
                          capture_output=True, check=True, timeout=30).stdout
    return read_xwd(dump)


def test_live_view_opens_a_window_that_draws_the_arm_and_time_advances(display,
                                                                      tmp_path) -> None:
    from PIL import Image

    proc = subprocess.Popen(
        [sys.executable, "-m", "pumactl", "view", "--duration", "2", "--hold", "1", "--once"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=_viewer_env(display),
        cwd=tmp_path)
    try:
        first = proc.stdout.readline()  # no --scenario: which one it took, said once
        assert first == ("view: scenario disturbance+payload (the default of view; simulate "
                         "defaults to nominal; --scenario NAME to choose)\n"), first
        line = proc.stdout.readline()  # "view: t = 1.000 s ..." once a simulated second passed
        assert line.startswith("view: t = 1.000 s"), (line, proc.stderr.read()
                                                       if proc.poll() is not None else "")
        assert "  PD-CTC  disturbance+payload  max|e| " in line, line  # its name, not its repr
        shot = _screenshot(display)
        out, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGTERM)
            proc.wait(timeout=10)
    assert proc.returncode == 0, err
    times = [float(ln.split("t = ")[1].split()[0]) for ln in [line, *out.splitlines()]
             if "t = " in ln]
    assert times == sorted(times) and times[-1] >= 3.0  # the run reached its end
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    Image.fromarray(shot).save(ARTIFACTS / "viewer.png")
    # not blank: many distinct colours (sky gradient, floor, arm, cyan ghost, gold payload)
    assert shot.std() > 20
    colours = np.unique(shot[::4, ::4].reshape(-1, 3) // 8, axis=0)
    assert len(colours) > 200
    gold = (shot[..., 0] > 150) & (shot[..., 1] > 90) & (shot[..., 2] < 60)
    assert gold.sum() > 20  # the payload


def test_replay_plays_a_saved_run_to_its_end(display, tmp_path) -> None:
    from pumactl.simulate import simulate

    run = tmp_path / "run.npz"
    simulate("flc", "payload", duration_s=1.0, hold_s=0.5).save_npz(run)
    proc = subprocess.run(
        [sys.executable, "-m", "pumactl", "view", "--replay", str(run), "--rate", "2",
         "--once"], capture_output=True, text=True, env=_viewer_env(display), cwd=tmp_path,
        timeout=120)
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.strip().splitlines()
    assert lines[0].startswith("view: t = 1.000 s  replay FLC")
    assert lines[-1] == "view: end of the log at t = 1.500 s"
