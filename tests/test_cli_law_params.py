"""Issue 31's command-line items in fresh processes: ``--set NAME=VALUE`` for every declared
law parameter, the scenario a command takes by default, the viewer's final metrics in
degrees, file names safe on every OS, and a ``.fis`` file on normalised ranges."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest
from conftest import fresh_cli as cli
from conftest import fresh_report as report

from pumactl.controllers.registry import BUILTIN, file_stem

ROOT = Path(__file__).resolve().parents[1]
DATA = Path(__file__).parent / "data"
SHORT = ("--duration", "0.4", "--hold", "0.1")
PLUGIN = "examples.my_ctc:MyCTC"


# ------------------------------------------------------------------------------ --set

def test_set_reaches_a_parameter_no_flag_has(tmp_path):
    """pdg's damping is ``kd``: no --kd flag, --kv refused; --set kd= sets it, exactly as a
    --params file does."""
    f = tmp_path / "p.json"
    f.write_text(json.dumps({"kd": [5, 5, 5, 1, 1, 1]}))
    by_set = report("--controller", "pdg", "--set", "kd=5,5,5,1,1,1", *SHORT)
    by_file = report("--controller", "pdg", "--params", str(f), *SHORT)
    assert by_set["params"]["kd"] == [5, 5, 5, 1, 1, 1]
    assert by_set["metrics"] == by_file["metrics"]
    assert by_set["metrics"] != report("--controller", "pdg", *SHORT)["metrics"]
    one = report("--controller", "pid", "--set", "integral_limit=0.01", "--set", "ki=50",
                 *SHORT)
    assert one["params"]["integral_limit"] == [0.01] * 6 and one["params"]["ki"] == [50.0] * 6


@pytest.mark.parametrize(("argv", "match"), [
    (["--controller", "pdg", "--set", "kv=5"],
     "--set kv=: no chosen controller has a parameter 'kv' (theirs: pdg: kp, kd)"),
    (["--controller", "pd", "--kp", "50", "--set", "kp=60"], "--set kp= and --kp both set"),
    (["--set", "kp"], "expected NAME=VALUE"),
    (["--set", "kp=nan"], "kp: expected finite numbers"),
])
def test_bad_set_is_one_line_and_exit_2(argv, match):
    p = cli("simulate", *argv, *SHORT)
    assert p.returncode == 2 and match in p.stderr, p.stderr
    assert "Traceback" not in p.stderr


def test_help_lists_each_laws_parameters():
    text = cli("simulate", "--help").stdout
    flat = " ".join(text.split())
    for name, entry in BUILTIN.items():
        assert f"{name}: {', '.join(entry.accepted_params())}" in flat, name


# ------------------------------------------------------------------------ scenarios

def test_simulate_and_video_say_which_default_scenario_they_took(tmp_path):
    p = cli("simulate", *SHORT)
    assert p.returncode == 0, p.stderr
    assert "in scenario 'nominal'" in p.stdout
    assert ("\nscenario nominal (the default of simulate; video and view default to "
            "disturbance+payload; --scenario NAME to choose)\n") in p.stdout
    named = cli("simulate", "--scenario", "payload", *SHORT)
    assert named.returncode == 0 and "the default of" not in named.stdout + named.stderr
    v = cli("video", "--duration", "0.1", "--hold", "0", "--width", "64", "--height", "48",
            "--no-shadows", "--out", str(tmp_path / "v.mp4"))
    assert v.returncode == 0, v.stderr
    assert v.stderr.splitlines()[0] == (
        "pumactl video: simulating PD-CTC in disturbance+payload (the default of video; "
        "simulate defaults to nominal; --scenario NAME to choose)")


def test_the_viewers_final_metrics_are_in_degrees():
    from pumactl import viewer

    loop = viewer.LiveLoop("pd", "disturbance", duration_s=0.3, hold_s=0.1)
    loop.step(loop.n_steps + 1)
    res = loop.result()
    got = viewer.overall_in_degrees(res)
    rad = res.metrics()["overall"]
    assert not [k for k in got if "_rad" in k]
    assert got["rms_error_deg"] == math.degrees(rad["rms_error_rad"])
    assert got["iae_deg_s"] == math.degrees(rad["iae_rad_s"])
    assert got["peak_torque_nm"] == rad["peak_torque_nm"]
    assert len(got) == len(rad)


# ------------------------------------------------------------------------ file names

def test_a_plugins_heat_maps_have_no_colon_in_their_names(tmp_path):
    out = tmp_path / "sweep"
    p = cli("sweep", "--controllers", f"pd,{PLUGIN}", "--payload-kg", "0,6",
            "--disturbance-scale", "0,0.1", "--duration", "0.2", "--hold", "0",
            "--backend", "serial", "--out", str(out), "--json")
    assert p.returncode == 0, p.stderr
    names = sorted(f.name for f in out.iterdir() if f.suffix == ".png")
    assert names == ["heatmap_rms_error_rad_payload_kg_disturbance_scale_examples.my_ctc-MyCTC"
                     ".png", "heatmap_rms_error_rad_payload_kg_disturbance_scale_pd.png"]
    page = (out / "index.html").read_text()
    assert f'href="{names[0]}"' in page and f'href="{names[1]}"' in page
    assert file_stem("a:b_C") != file_stem("a_b:C")


# ---------------------------------------------------------------------------- --fis

def test_a_normalised_fis_file_warns_and_the_builtins_gains_reproduce_the_flc():
    fis = str(DATA / "paper_flc.fis")
    run = ("--scenario", "disturbance+payload", "--duration", "2", "--hold", "0.5")
    bare = cli("simulate", "--controller", "flc", "--fis", fis, *run, "--json")
    assert bare.returncode == 0, bare.stderr
    warning = [ln for ln in bare.stderr.splitlines() if ln.startswith("pumactl: warning:")]
    assert len(warning) == 1 and "normalised to [-1, 1]" in warning[0]
    assert "--kp 100 --kv 20" in warning[0]
    gains = cli("simulate", "--controller", "flc", "--fis", fis, "--kp", "100", "--kv", "20",
                *run, "--json")
    assert gains.returncode == 0 and "warning" not in gains.stderr, gains.stderr
    builtin = report("--controller", "flc", *run)
    assert json.loads(gains.stdout)["metrics"] == builtin["metrics"]
    # S_u = 1 rad/s^2 barely tracks: 1.50 against 0.180 rad RMS on this 2 s move
    assert json.loads(bare.stdout)["overall"]["rms_error_rad"] > 5 * builtin["overall"][
        "rms_error_rad"]
