"""smc, adaptive, pbc and dob through pumactl's own loops and commands: the registry, the
serial loop (ideal and puma hardware), the lockstep sweep, the CLI; their signals logged."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest

from pumactl.cli import main
from pumactl.controllers.registry import BUILTIN, get_controller, make_law
from pumactl.params import PAPER_DISTURBANCE_NM
from pumactl.simulate import simulate

LAWS = ("smc", "adaptive", "pbc", "dob")


@pytest.mark.parametrize("name", LAWS)
def test_each_law_is_a_registered_torque_law_whose_params_rebuild_it(name):
    entry = get_controller(name)
    assert name in BUILTIN and entry.kind == "torque"
    law = entry.make(**entry.default_params())
    assert law.params() == make_law(name).params()
    assert make_law(name, **law.params()).params() == law.params()
    names = {t.name for t in entry.tunable}
    assert names and names <= set(entry.accepted_params())
    for t in entry.tunable:  # every default lies inside its search range
        assert t.contains(entry.default_params()[t.name]), t


def test_dob_on_pumactl_s_loop_removes_the_papers_constant_disturbance():
    r = simulate("dob", "disturbance", hold_s=2.0)
    d_hat = r.signals["d_hat"][-1]
    assert np.all(np.abs(d_hat - PAPER_DISTURBANCE_NM) <= 0.01 * np.abs(PAPER_DISTURBANCE_NM))
    assert np.max(np.abs(r.q[-1] - r.q_d[-1])) < 1e-6


def test_adaptive_logs_its_payload_estimate_on_the_papers_payload_run():
    r = simulate("adaptive", "payload")
    est = r.signals["payload_kg"][:, 0]
    assert est[0] == pytest.approx(0.0, abs=1e-3)
    assert abs(est[-1] - 6.0) <= 0.05 * 6.0  # measured 5.95 kg at the end of the 6 s run
    assert r.signals["theta_link6"].shape == (len(r.time_s), 10)
    pbc = simulate("pbc", "payload")
    assert r.metrics()["overall"]["rms_error_rad"] < 0.05 * pbc.metrics()["overall"][
        "rms_error_rad"]


@pytest.mark.parametrize("name", LAWS)
def test_cli_simulate_runs_each_law_on_the_puma_hardware(name, capsys):
    code = main(["simulate", "--controller", name, "--scenario", "disturbance+payload",
                 "--hardware", "puma", "--duration", "0.4", "--hold", "0.1", "--json"])
    out = capsys.readouterr().out
    assert code == 0
    data = json.loads(out)
    assert data["controller"] == name
    assert np.all(np.isfinite(data["metrics"]["rms_error_rad"]))


def test_sweep_serial_and_batch_backends_agree_for_the_torque_laws(tmp_path, capsys):
    rows = {}
    for backend in ("serial", "batch"):
        out = tmp_path / backend
        code = main(["sweep", "--controllers", "adaptive,dob", "--backend", backend,
                     "--payload-kg", "0,6", "--disturbance-scale", "0.1", "--duration", "0.4",
                     "--hold", "0.1", "--out", str(out)])
        capsys.readouterr()
        assert code == 0
        with open(out / "sweep.csv", newline="") as fh:
            rows[backend] = {(r["controller"], r["payload_kg"]): float(r["rms_error_rad"])
                             for r in csv.DictReader(fh)}
    assert rows["serial"].keys() == rows["batch"].keys() and len(rows["serial"]) == 4
    for key, value in rows["serial"].items():
        assert rows["batch"][key] == pytest.approx(value, rel=1e-12, abs=1e-15), key


def test_simulate_out_plots_the_adaptive_payload_estimate(tmp_path, capsys):
    out = tmp_path / "run"
    code = main(["simulate", "--controller", "adaptive", "--scenario", "payload",
                 "--duration", "1", "--hold", "0", "--out", str(out)])
    capsys.readouterr()
    assert code == 0
    assert (out / "signals.png").stat().st_size > 10_000
    with open(out / "run.csv", newline="") as fh:
        header = next(csv.reader(fh))
    assert "sig_payload_kg" in header and "sig_theta_link6_9" in header


@pytest.mark.slow
def test_the_controllers_doc_table_holds_the_new_laws_numbers():
    import math
    import re
    from pathlib import Path

    doc = (Path(__file__).resolve().parent.parent / "docs" / "controllers.md").read_text(
        encoding="utf-8")
    scenarios = ("nominal", "disturbance", "payload", "disturbance+payload")
    for name in LAWS:
        number = r"[0-9.e+-]+"
        row = re.search(rf"^\| `{name}` \| ({number}(?: \| {number}){{3}}) \|$", doc, re.M)
        assert row, name
        printed = [float(x) for x in row.group(1).split(" | ")]
        for scenario, value in zip(scenarios, printed, strict=True):
            rms = simulate(name, scenario).metrics()["overall"]["rms_error_rad"] * 180 / math.pi
            assert float(f"{rms:.4g}") == value, (name, scenario, rms, value)


def test_adaptive_learns_the_6_kg_on_pumactl_s_loop_along_an_exciting_multi_segment_path():
    # 14 seeded via points within ±0.6 rad of a mid-workspace pose, every axis at 1 rad/s
    # (12.8 s): measured 5.96–6.04 kg over 2.6–5.1 s, 5.98–6.02 kg from 5.1 s on.
    from pumactl.references import MultiSegment

    rng = np.random.default_rng(3)
    centre = np.deg2rad([0.0, -45.0, 90.0, 0.0, 45.0, 0.0])
    via = centre + rng.uniform(-0.6, 0.6, (14, 6))
    path = MultiSegment(q0=tuple(centre), waypoints=tuple(map(tuple, via)),
                        qd_max=(1.0,) * 6, blend_s=0.8)
    r = simulate("adaptive", "payload", reference=path, hold_s=0.5)
    est = r.signals["payload_kg"][:, 0]
    late = est[len(est) // 2:]
    assert np.all(np.abs(late - 6.0) <= 0.05 * 6.0), (late.min(), late.max())
