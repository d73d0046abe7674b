"""The controller registry: built-ins, parameters that round-trip, the fuzzy PID, user laws by
import path through simulate, bench and sweep, and parameter files."""

from __future__ import annotations

import csv
import json
import textwrap
from pathlib import Path

import numpy as np
import pytest
from conftest import run_cli

from pumactl.controllers.registry import BUILTIN, PAPER_CONTROLLERS, get_controller, make_law
from pumactl.simulate import simulate
from pumactl.sweep import RunSpec, run_one

SHORT = ("--duration", "0.4", "--hold", "0.1")

EXAMPLE = Path(__file__).resolve().parent.parent / "examples" / "my_pd.py"
"""The README's user-controller example, run here as a user would: from its own module."""

PLUGIN = EXAMPLE.read_text(encoding="utf-8") + textwrap.dedent('''

    class NotALaw:
        pass

    class Picky(MyPD):
        def __init__(self, kp=100.0, kv=20.0):
            if kp > 1e3:
                raise ValueError(f"kp must be <= 1000, got {kp}")
            super().__init__(kp, kv)
''')


@pytest.fixture()
def plugin(tmp_path, monkeypatch):
    name = f"userlaws_{tmp_path.name.replace('-', '_')}"
    (tmp_path / f"{name}.py").write_text(PLUGIN)
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.chdir(tmp_path)
    return name


# ------------------------------------------------------------------------- built-ins

def test_builtins_have_labels_colours_defaults_and_tunables():
    assert list(BUILTIN) == ["pd", "pid", "flc", "fpid", "pdg", "smc", "adaptive", "pbc", "dob",
                             "osc", "cpd", "smc_ctc", "pbc_ctc", "adaptive_ctc"]
    assert PAPER_CONTROLLERS == ("pd", "pid", "flc")
    assert len({e.colour for e in BUILTIN.values()}) == 14
    assert [e.label for e in BUILTIN.values()] == ["PD-CTC", "PID-CTC", "FLC", "Fuzzy PID",
                                                    "PD+g", "SMC", "Adaptive",
                                                    "Passivity-based", "CTC + DOB", "OSC",
                                                    "Cartesian PD+g", "SMC (CTC + switching)",
                                                    "Passivity-based (PD-CTC + C·s)",
                                                    "Adaptive (PD-CTC + Slotine-Li)"]
    assert [e.kind for e in BUILTIN.values()] == ["outer"] * 4 + ["torque"] * 10
    assert all(e.source for e in BUILTIN.values())  # the leaderboard names each law's source
    assert [t.name for t in BUILTIN["flc"].tunable] == ["e_scale", "de_scale", "u_scale"]
    assert [t.name for t in BUILTIN["fpid"].tunable] == ["e_scale", "de_scale", "u_scale", "ki",
                                                         "integral_limit"]
    for entry in BUILTIN.values():
        for t in entry.tunable:
            if t.name == "integral_limit" and entry.name == "pid":
                assert "integral_limit" not in entry.default_params()  # no clamp by default
                continue
            assert t.contains(entry.default_params()[t.name]), (entry.name, t.name)


@pytest.mark.parametrize("name", list(BUILTIN))
def test_params_round_trip_one_spelling_in_and_out(name):
    law = make_law(name)
    again = make_law(name, **law.params())
    assert again.params() == law.params()
    a = simulate(name, "disturbance+payload", duration_s=0.5, hold_s=0.1)
    b = simulate(name, "disturbance+payload", duration_s=0.5, hold_s=0.1, gains=a.params)
    np.testing.assert_array_equal(a.q, b.q)


@pytest.mark.parametrize("name", list(BUILTIN))
def test_default_params_rebuild_the_default_law_exactly(name):
    a = simulate(name, "payload", duration_s=0.5, hold_s=0.1)
    b = simulate(name, "payload", duration_s=0.5, hold_s=0.1,
                 gains=get_controller(name).default_params())
    np.testing.assert_array_equal(a.q, b.q)


def test_fpid_removes_a_constant_disturbance():
    r = simulate("fpid", "disturbance", hold_s=4.0)
    assert r.metrics()["overall"]["steady_state_error_rad"] <= 1e-5
    flc = simulate("flc", "disturbance", hold_s=4.0)
    assert flc.metrics()["overall"]["steady_state_error_rad"] > 1e-3  # the FLC cannot


def test_fpid_integral_is_clamped_to_the_fuzzy_authority():
    law = make_law("fpid")
    np.testing.assert_allclose(law.integral_limit, law.u_scale / 200.0)
    out = np.zeros(6)
    for _ in range(10_000):  # a large error held for 10 s
        law.compute(np.ones(6), np.zeros(6), 0.001, out)
    np.testing.assert_allclose(law.integral, law.u_scale / 200.0)


def test_unknown_parameters_are_refused_naming_them():
    with pytest.raises(ValueError, match="unknown parameter 'ki' for controller 'pd'"):
        make_law("pd", ki=3.0)
    with pytest.raises(ValueError, match="not both"):
        make_law("flc", kp=100.0, u_scale=50.0)


# ------------------------------------------------------------------------- plugins

def test_plugin_reimplementing_pd_gives_exactly_the_builtin_pd_metrics(plugin):
    mine = simulate(f"{plugin}:MyPD", "disturbance+payload", duration_s=0.8, hold_s=0.2)
    builtin = simulate("pd", "disturbance+payload", duration_s=0.8, hold_s=0.2)
    assert mine.controller == f"{plugin}:MyPD"
    assert mine.metrics() == builtin.metrics()
    entry = get_controller(f"{plugin}:MyPD")
    assert entry.label == "my PD" and entry.plugin
    assert [t.name for t in entry.tunable] == ["kp", "kv"]


def test_plugin_runs_through_simulate_bench_and_sweep_on_the_command_line(plugin, capsys,
                                                                           tmp_path):
    name = f"{plugin}:MyPD"
    params = tmp_path / "p.json"
    params.write_text(json.dumps({"kp": 50.0}))
    code, out, err = run_cli(capsys, "simulate", "--controller", name, "--params", str(params),
                          "--json", *SHORT)
    assert code == 0, err
    rep = json.loads(out)
    assert rep["controller"] == name and rep["params"] == {"kp": 50.0, "kv": 20.0}

    code, out, err = run_cli(capsys, "bench", "--controllers", f"pd,{name}", "--scenarios",
                          "disturbance", "--out", str(tmp_path / "bench"), "--json", *SHORT)
    assert code == 0, err
    rows = json.loads(out)["rows"]
    assert [r["controller"] for r in rows] == ["pd", name]
    assert rows[0]["overall"] == rows[1]["overall"]

    code, out, err = run_cli(capsys, "sweep", "--controllers", f"pd,{name}", "--payload-kg", "0,2",
                          "--disturbance-scale", "0.1", "--backend", "serial",
                          "--out", str(tmp_path / "sweep"), "--json", *SHORT)
    assert code == 0, err
    with open(tmp_path / "sweep" / "sweep.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    by = {(r["controller"], r["payload_kg"]): r["rms_error_rad"] for r in rows}
    assert by[("pd", "0.0")] == by[(name, "0.0")] and by[("pd", "2.0")] == by[(name, "2.0")]


def test_plugin_runs_through_reproduce_and_video_beside_the_paper_laws(plugin, capsys,
                                                                      tmp_path):
    name = f"{plugin}:MyPD"
    code, _, err = run_cli(capsys, "reproduce", "--with", name, "--with", "fpid", "--no-video",
                        "--out", str(tmp_path / "paper"), *SHORT)
    assert code == 0, err
    rows = json.loads((tmp_path / "paper" / "results.json").read_text())
    by = {(r["controller"], r["scenario"]): r["overall"] for r in rows}
    assert by[(name, "payload")] == by[("pd", "payload")]
    assert ("fpid", "disturbance") in by
    assert "my PD" in (tmp_path / "paper" / "results.md").read_text()
    code, _, err = run_cli(capsys, "reproduce", "--with", "nosuch_mod_q:X", "--no-video",
                        "--out", str(tmp_path / "p2"), *SHORT)
    assert code == 2 and "--with: controller 'nosuch_mod_q:X'" in err


def test_plugin_sweep_rows_equal_builtin_rows(plugin):
    a = run_one(RunSpec(f"{plugin}:MyPD", payload_kg=3.0, duration_s=0.3, hold_s=0.1))
    b = run_one(RunSpec("pd", payload_kg=3.0, duration_s=0.3, hold_s=0.1))
    assert a["rms_error_rad"] == b["rms_error_rad"] and a["controller"] != b["controller"]


@pytest.mark.parametrize("target, params, match", [
    ("nosuchmodule_xyz:Law", None, "cannot import module 'nosuchmodule_xyz'"),
    ("{p}:Missing", None, "has no 'Missing'"),
    ("{p}:NotALaw", None, "is neither an outer-loop law"),
    ("{p}:Picky", {"kp": 5000}, "kp must be <= 1000"),
    ("{p}:MyPD", {"gain": 1}, "unknown parameter 'gain'"),
    ("{p}:MyPD", {"kp": [100.0] * 6}, "takes 'kp' as one number only, and was given one "
     "value per joint (kp=[100.0, 100.0, 100.0, 100.0, 100.0, 100.0]; it raised TypeError"),
    ("not a path", None, "unknown controller 'not a path'"),
])
def test_bad_plugins_are_one_line_and_exit_2(plugin, capsys, tmp_path, target, params, match):
    argv = ["simulate", "--controller", target.format(p=plugin), *SHORT]
    if params is not None:
        path = tmp_path / "bad.json"
        path.write_text(json.dumps(params))
        argv += ["--params", str(path)]
    code, out, err = run_cli(capsys, *argv)
    assert code == 2 and out == ""
    assert len(err.strip().splitlines()) == 1 and match in err, err


# ------------------------------------------------------------------------- params files

def test_params_file_from_a_tuner_applies_to_its_controller(capsys, tmp_path):
    best = tmp_path / "best_params.json"
    best.write_text(json.dumps({"controller": "pid", "params": {"kp": 150.0, "ki": 100.0},
                                "objective": 0.01}))
    code, out, err = run_cli(capsys, "simulate", "--controller", "pid", "--params", str(best),
                          "--json", *SHORT)
    assert code == 0, err
    assert json.loads(out)["params"]["kp"] == [150.0] * 6
    code, out, err = run_cli(capsys, "simulate", "--controller", "pd", "--params", str(best),
                          *SHORT)
    assert code == 2 and "made for controller 'pid'" in err


@pytest.mark.parametrize("content, match", [
    ('{"kp": -5}', "kp must be >= 0 on every joint"),  # the law's rule, as for --kp
    ('{"kq": 1}', "unknown parameter 'kq'"),
    ('[1, 2]', "expected a JSON object"),
    ('{"kp": NaN}', "non-finite number NaN"),
    ('{"kp": ', "is not valid JSON"),
])
def test_bad_params_files_are_one_line_and_exit_2(capsys, tmp_path, content, match):
    path = tmp_path / "p.json"
    path.write_text(content)
    code, out, err = run_cli(capsys, "simulate", "--params", str(path), *SHORT)
    assert code == 2 and len(err.strip().splitlines()) == 1 and match in err, err


def test_gain_flag_for_a_parameter_no_selected_controller_has_is_refused(capsys):
    code, _, err = run_cli(capsys, "simulate", "--controller", "flc", "--ki", "5", *SHORT)
    assert code == 2 and "--ki applies to controllers with a 'ki' parameter" in err
    code, out, err = run_cli(capsys, "simulate", "--controller", "fpid", "--ki", "5", "--json",
                          *SHORT)
    assert code == 0 and json.loads(out)["params"]["ki"] == [5.0] * 6


def test_the_readme_shows_the_example_law_as_shipped():
    readme = (EXAMPLE.parent.parent / "README.md").read_text(encoding="utf-8")
    code = EXAMPLE.read_text(encoding="utf-8")
    body = code[code.index("import numpy"):].strip()
    assert body in readme
