"""Torque laws in every loop: a PD-CTC written as a torque-law plugin gives the built-in pd's
metrics through simulate, the lockstep loop, bench, sweep (both backends) and view; pdg's
steady state under a constant disturbance; returned outputs; logged signals. The CLI paths
run in a fresh process each (a plugin must load there on its own)."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from pumactl import params
from pumactl.batch import BatchRun, simulate_batch
from pumactl.config import RunConfig
from pumactl.controllers.pdg import PDGravityLaw
from pumactl.controllers.torque import LawOutputError, NominalModel, TorqueLaw
from pumactl.model import load_model
from pumactl.scenarios import ConstantDisturbance, Scenario
from pumactl.simulate import simulate

ROOT = Path(__file__).resolve().parents[1]
PLUGIN = "examples.my_ctc:MyCTC"
SHORT = ("--duration", "0.5", "--hold", "0.2")
TOL = 1e-9


@pytest.fixture()
def at_root(monkeypatch):
    monkeypatch.chdir(ROOT)
    monkeypatch.syspath_prepend(str(ROOT))


def _overall(result) -> dict[str, float]:
    return result.metrics()["overall"]


def _close(a: dict, b: dict, keys=None) -> None:
    keys = keys or [k for k in a if isinstance(a[k], float)]
    for k in keys:
        assert a[k] == pytest.approx(b[k], rel=TOL, abs=TOL), k


def _cli(*args: str, env: dict | None = None, timeout: float = 240) -> subprocess.CompletedProcess:
    """``pumactl ARGS`` in a fresh process, run from the repository root."""
    return subprocess.run([sys.executable, "-m", "pumactl", *args], capture_output=True,
                          text=True, cwd=ROOT, timeout=timeout,
                          env=env or {**os.environ, "PYTHONPATH": str(ROOT)})


# ------------------------------------------------------------------------- simulate

@pytest.mark.parametrize("scenario,hardware,every", [
    ("nominal", "ideal", 1), ("disturbance+payload", "ideal", 2),
    ("disturbance+payload", "puma", 1)])
def test_a_pd_ctc_torque_law_plugin_matches_the_builtin_pd(at_root, scenario, hardware,
                                                           every) -> None:
    kw = dict(duration_s=0.6, hold_s=0.2, hardware=hardware, control_every=every)
    mine, pd = simulate(PLUGIN, scenario, **kw), simulate("pd", scenario, **kw)
    np.testing.assert_allclose(mine.q, pd.q, rtol=0, atol=TOL)
    np.testing.assert_allclose(mine.tau, pd.tau, rtol=0, atol=1e-6)
    _close(_overall(mine), _overall(pd))
    assert mine.controller == PLUGIN and mine.params == {"kp": 100.0, "kv": 20.0}


def test_the_readme_torque_law_example_is_short_and_in_the_readme() -> None:
    code = (ROOT / "examples" / "my_ctc.py").read_text(encoding="utf-8")
    body = code.split('"""', 2)[2].strip()
    assert len(body.splitlines()) <= 25
    assert body in (ROOT / "README.md").read_text(encoding="utf-8")


# ------------------------------------------------------------------------- pdg

def _goal_hold(tau_d, payload=None, hold_s=4.0) -> Scenario:
    from pumactl.dynamics import Payload

    return Scenario("pdg-hold", "constant disturbance, optional payload",
                    payload=None if payload is None else Payload(*payload),
                    disturbance=ConstantDisturbance(tau_d))


def test_pdg_steady_state_under_a_constant_disturbance_is_minus_kp_inverse_tau_d() -> None:
    """At rest: Kp·e = g_p(q) − ĝ(q) − tau_d; an exact gravity model leaves e = −Kp⁻¹·tau_d."""
    tau_d = np.asarray(params.PAPER_DISTURBANCE_NM, dtype=float)
    # start at the goal (q0 = qf): a pure regulation problem
    r = simulate("pdg", _goal_hold(tau_d), duration_s=0.5, hold_s=4.0,
                 q0=params.Q_GOAL_RAD, qf=params.Q_GOAL_RAD)
    kp = np.asarray(r.params["kp"])
    np.testing.assert_allclose(r.e[-1], -tau_d / kp, rtol=1e-6, atol=1e-9)
    assert np.max(np.abs(r.qd[-1])) < 1e-7
    # the same law with doubled stiffness gives way half as far
    r2 = simulate("pdg", _goal_hold(tau_d), duration_s=0.5, hold_s=4.0,
                  q0=params.Q_GOAL_RAD, qf=params.Q_GOAL_RAD,
                  gains={"kp": (2 * kp).tolist(), "kd": r.params["kd"]})
    np.testing.assert_allclose(r2.e[-1], -tau_d / (2 * kp), rtol=1e-6, atol=1e-9)


def test_pdg_steady_state_with_a_payload_adds_the_gravity_error() -> None:
    tau_d = 0.5 * np.asarray(params.PAPER_DISTURBANCE_NM, dtype=float)
    scen = _goal_hold(tau_d, payload=(2.0, [0.0, 0.0, 0.1]))
    r = simulate("pdg", scen, duration_s=5.0, hold_s=4.0)
    kp = np.asarray(r.params["kp"])
    q = r.q[-1]
    g_plant = NominalModel(scen.plant_model(scene=False)).gravity(q)
    g_nom = NominalModel(load_model(scene=False)).gravity(q)
    np.testing.assert_allclose(kp * r.e[-1], g_plant - g_nom - tau_d, rtol=1e-5, atol=1e-7)
    assert np.max(np.abs(r.e[-1] + tau_d / kp)) > 1e-3  # the payload's share is not nil


def test_pdg_runs_in_the_lockstep_engine_with_the_serial_numbers() -> None:
    scen = _goal_hold(params.PAPER_DISTURBANCE_NM, payload=(1.0, [0.0, 0.0, 0.1]))
    cfg = RunConfig(duration_s=0.5, hold_s=0.2)
    from pumactl.sim.setup import disturbance_torques, plant_model

    runs = [BatchRun(plant_model(scen, cfg, payload_body=True), load_model(scene=False),
                     PDGravityLaw(kp=kp), disturbance_torques(scen, cfg.time_s), "pdg",
                     scen.describe())
            for kp in (300.0, 600.0)]
    out = simulate_batch(runs, cfg, keep=[0, 1])
    for kp, o in zip((300.0, 600.0), out, strict=True):
        serial = simulate("pdg", scen, cfg, gains={"kp": kp})
        # pdg runs on its batched form: the serial numbers up to round-off (gravity in
        # closed form on the chain against mj_inverse's)
        assert o.status == "ok" and o.law_kernel == "batched"
        np.testing.assert_allclose(o.result.q, serial.q, rtol=0, atol=1e-10)
        _close(o.metrics["overall"], _overall(serial))


# ------------------------------------------------------------------------- returned output

class ReturnsTau(TorqueLaw):
    name = "returns-tau"

    def torque(self, t, q, qd, ref, model, out):
        return PDGravityLaw().torque(t, q, qd, ref, model, np.zeros(6)).copy()

    def params(self):
        return {}


class WrongShape(ReturnsTau):
    def torque(self, t, q, qd, ref, model, out):
        return np.zeros(5)


class WritesIntoQ(ReturnsTau):
    def torque(self, t, q, qd, ref, model, out):
        q[0] = 0.0


def test_a_returned_torque_is_used_and_a_bad_one_fails_the_run() -> None:
    a = simulate(ReturnsTau(), "disturbance", duration_s=0.3, hold_s=0.1)
    b = simulate("pdg", "disturbance", duration_s=0.3, hold_s=0.1)
    np.testing.assert_array_equal(a.tau, b.tau)
    with pytest.raises(LawOutputError, match=r"returned shape \(5,\) for tau"):
        simulate(WrongShape(), duration_s=0.1, hold_s=0.0)
    with pytest.raises(ValueError, match="read-only"):
        simulate(WritesIntoQ(), duration_s=0.1, hold_s=0.0)


# ------------------------------------------------------------------------- signals

class Integrating(TorqueLaw):
    """pdg plus an integral: logs its integral (6 values) and its time (1 value)."""

    name = "integrating"

    def reset(self, model):
        self.z = np.zeros(6)
        self.dt = model.control_period_s
        self.inner = PDGravityLaw()

    def torque(self, t, q, qd, ref, model, out):
        self.z += (ref.q - q) * self.dt
        self.inner.torque(t, q, qd, ref, model, out)
        out += 10.0 * self.z

    def params(self):
        return {}

    def signals(self):
        return {"integral": self.z.copy(), "t": self._t_now()}

    def _t_now(self):
        self.calls = getattr(self, "calls", 0) + 1
        return float(self.calls)


def test_signals_are_logged_per_sample_held_between_control_steps(tmp_path) -> None:
    r = simulate(Integrating(), "disturbance", duration_s=0.2, hold_s=0.0, control_every=2)
    sig = r.signals
    assert set(sig) == {"integral", "t"} and sig["integral"].shape == (201, 6)
    assert sig["t"].shape == (201, 1)
    np.testing.assert_array_equal(sig["t"][:6, 0], [1, 1, 2, 2, 3, 3])  # held
    np.testing.assert_allclose(sig["integral"][-1], np.sum(r.e[0::2], axis=0) * 0.002,
                               rtol=1e-12)
    r.save_csv(tmp_path / "run.csv")
    header = (tmp_path / "run.csv").read_text().splitlines()[0].split(",")
    assert "sig_t" in header and "sig_integral_5" in header
    from pumactl.simulate import SimResult

    back = SimResult.load_npz(r.save_npz(tmp_path / "run.npz"))
    np.testing.assert_array_equal(back.signals["integral"], sig["integral"])


# ------------------------------------------------------------------------- the CLI, fresh

def test_cli_simulate_runs_a_torque_law_plugin_and_pdg_in_a_fresh_process() -> None:
    out = {}
    for c in ("pd", PLUGIN, "pdg"):
        p = _cli("simulate", "--controller", c, "--scenario", "disturbance", *SHORT, "--json")
        assert p.returncode == 0, p.stderr
        out[c] = json.loads(p.stdout)
    _close(out[PLUGIN]["overall"], out["pd"]["overall"])
    assert out["pdg"]["controller"] == "pdg"


def test_cli_an_outer_loop_law_that_returns_u_is_used(tmp_path) -> None:
    (tmp_path / "returns_u.py").write_text(
        "from pumactl.controllers.base import OuterLoopLaw\n"
        "class RU(OuterLoopLaw):\n"
        "    def compute(self, e, de, dt, out):\n"
        "        return 100.0 * e + 20.0 * de\n"
        "    def params(self):\n"
        "        return {}\n"
        "class Bad(RU):\n"
        "    def compute(self, e, de, dt, out):\n"
        "        return [1.0, 2.0]\n")
    env = {**os.environ, "PYTHONPATH": f"{tmp_path}{os.pathsep}{ROOT}"}
    p = _cli("simulate", "--controller", "returns_u:RU", "--scenario", "disturbance", *SHORT,
             "--json", env=env)
    pd = _cli("simulate", "--controller", "pd", "--scenario", "disturbance", *SHORT, "--json")
    assert p.returncode == 0, p.stderr
    _close(json.loads(p.stdout)["overall"], json.loads(pd.stdout)["overall"])
    bad = _cli("simulate", "--controller", "returns_u:Bad", *SHORT, env=env)
    assert bad.returncode == 1 and "returned shape (2,) for u" in bad.stderr


def test_cli_bench_runs_both_kinds_of_plugin_in_a_fresh_process(tmp_path) -> None:
    p = _cli("bench", "--controllers", f"pd,{PLUGIN},pdg,examples.my_pd:MyPD",
             "--scenarios", "nominal,disturbance+payload", *SHORT, "--out", str(tmp_path),
             "--json")
    assert p.returncode == 0, p.stderr
    rows = json.loads(p.stdout)["rows"]
    by = {(r["controller"], r["scenario"]): r for r in rows}
    for scen in ("nominal", "disturbance+payload"):
        _close(by[(PLUGIN, scen)]["overall"], by[("pd", scen)]["overall"])
        assert by[("pdg", scen)]["overall"]["rms_error_rad"] > 0


def test_sweep_runs_torque_laws_on_both_engines_with_the_serial_numbers(at_root) -> None:
    """A sweep's serial loop (run_one) and lockstep loop (run_batch): the torque-law
    plugin gives pd's metrics (per-run in the lockstep loop); pdg gives the same rows on
    both (its batched form in the lockstep loop)."""
    from pumactl.batch import PER_RUN_LAW_NOTE, run_batch
    from pumactl.sweep import RunSpec, run_one

    specs = [RunSpec(controller=c, payload_kg=kg, disturbance_scale=0.1, mass_error=me,
                     duration_s=0.5, hold_s=0.2)
             for c in ("pd", PLUGIN, "pdg") for kg, me in ((0.0, 0.0), (2.0, 0.1))]
    serial = [run_one(s) for s in specs]
    batch = run_batch(specs)
    metrics = [k for k in serial[0] if k.endswith("_rad") or k.endswith("_nm")]
    for a, b in zip(serial, batch, strict=True):
        assert a["status"] == b["status"] == "ok"
        for k in metrics:
            assert a[k] == pytest.approx(b[k], rel=TOL, abs=TOL), (a["controller"], k)
    for i in range(2):  # the plugin against pd, on each engine
        for rows in (serial, batch):
            for k in metrics:
                assert rows[2 + i][k] == pytest.approx(rows[i][k], rel=TOL, abs=TOL), k
    assert batch[2]["message"] == batch[3]["message"] == PER_RUN_LAW_NOTE
    assert batch[4]["message"] == batch[5]["message"] == ""
    assert batch[0]["message"] == ""


@pytest.mark.parametrize("backend", ["serial", "batch"])
def test_cli_sweep_runs_a_torque_law_plugin_in_a_fresh_process(tmp_path, backend) -> None:
    p = _cli("sweep", "--controllers", f"pd,{PLUGIN},pdg", "--payload-kg", "0,2",
             "--disturbance-scale", "0.1", *SHORT, "--backend", backend, "--out",
             str(tmp_path))
    assert p.returncode == 0, p.stderr
    import csv

    with open(tmp_path / "sweep.csv", encoding="utf-8") as fh:
        rows = list(csv.DictReader(fh))
    by = {(r["controller"], r["payload_kg"]): r for r in rows}
    for kg in ("0.0", "2.0"):
        a, b = by[(PLUGIN, kg)], by[("pd", kg)]
        assert a["status"] == b["status"] == "ok"
        assert float(a["rms_error_rad"]) == pytest.approx(float(b["rms_error_rad"]), rel=TOL)
        assert by[("pdg", kg)]["status"] == "ok"


def test_live_loop_runs_a_torque_law_plugin_like_pd(at_root) -> None:
    from pumactl import viewer

    out = {}
    for c in ("pd", PLUGIN, "pdg"):
        loop = viewer.LiveLoop(c, "disturbance+payload", duration_s=0.4, hold_s=0.1)
        loop.step(loop.n_steps + 1)
        out[c] = loop.result()
    ref = simulate("pd", "disturbance+payload", duration_s=0.4, hold_s=0.1)
    _close(_overall(out["pd"]), _overall(ref))
    _close(_overall(out[PLUGIN]), _overall(ref))
    _close(_overall(out["pdg"]), _overall(simulate("pdg", "disturbance+payload",
                                                   duration_s=0.4, hold_s=0.1)))


def test_cli_view_once_runs_a_torque_law_plugin_in_a_fresh_process() -> None:
    xvfb = shutil.which("Xvfb")
    if xvfb is None:
        from conftest import missing_tool

        missing_tool("Xvfb", "apt-get install -y xvfb")
    proc = subprocess.Popen([xvfb, "-displayfd", "1", "-screen", "0", "800x600x24",
                             "-nolisten", "tcp"], stdout=subprocess.PIPE,
                            stderr=subprocess.DEVNULL, text=True)
    try:
        display = f":{proc.stdout.readline().strip()}"
        env = {k: v for k, v in os.environ.items() if k != "MUJOCO_GL"}
        env.update(DISPLAY=display, PYTHONPATH=str(ROOT))
        lines = {}
        for c in ("pd", PLUGIN):
            p = _cli("view", "--controller", c, "--scenario", "disturbance", "--duration",
                     "0.4", "--hold", "0.1", "--rate", "4", "--once", env=env)
            assert p.returncode == 0, p.stderr
            done = [ln for ln in p.stdout.splitlines() if "run complete" in ln]
            assert done, p.stdout
            lines[c] = json.loads(done[0].split("run complete:", 1)[1])
        _close(lines[PLUGIN], lines["pd"])
    finally:
        proc.terminate()
        proc.wait(timeout=10)


def test_cli_simulate_out_draws_a_laws_signals(tmp_path) -> None:
    (tmp_path / "siglaw.py").write_text(
        "import numpy as np\n"
        "from pumactl.controllers.pdg import PDGravityLaw\n"
        "class Sig(PDGravityLaw):\n"
        "    def torque(self, t, q, qd, ref, model, out):\n"
        "        self.e = ref.q - q\n"
        "        return super().torque(t, q, qd, ref, model, out)\n"
        "    def signals(self):\n"
        "        return {'e': self.e.copy(), 'e_max': float(np.max(np.abs(self.e)))}\n")
    env = {**os.environ, "PYTHONPATH": f"{tmp_path}{os.pathsep}{ROOT}"}
    out = tmp_path / "run"
    p = _cli("simulate", "--controller", "siglaw:Sig", *SHORT, "--out", str(out), "--json",
             env=env)
    assert p.returncode == 0, p.stderr
    assert json.loads(p.stdout)["files"]["signals"] == str(out / "signals.png")
    assert (out / "signals.png").stat().st_size > 10_000
    header = (out / "run.csv").read_text().splitlines()[0].split(",")
    assert "sig_e_max" in header and "sig_e_0" in header


@pytest.mark.parametrize("controller", ["pdg", PLUGIN])
def test_cli_tune_tunes_a_torque_law_in_a_fresh_process(tmp_path, controller) -> None:
    p = _cli("tune", "--controller", controller, "--trials", "2", "--scenarios", "nominal",
             "--duration", "0.3", "--hold", "0.1", "--out", str(tmp_path), "--json")
    assert p.returncode == 0, p.stderr
    best = json.loads((tmp_path / "best_params.json").read_text())
    assert best["controller"] == controller and set(best["params"]) == {
        t for t in (("kp", "kd") if controller == "pdg" else ("kp", "kv"))}


def test_cli_reproduce_with_a_torque_law_plugin_in_a_fresh_process(tmp_path) -> None:
    """``reproduce --with`` adds the plugin's cells: the same numbers as pd's."""
    import csv

    p = _cli("reproduce", "--out", str(tmp_path), "--duration", "0.3", "--hold", "0.1",
             "--no-video", "--with", PLUGIN)
    assert p.returncode == 0, p.stderr
    with open(tmp_path / "results.csv", encoding="utf-8") as fh:
        rows = {(r["controller"], r["scenario"]): r for r in csv.DictReader(fh)}
    for scen in ("nominal", "disturbance", "payload", "disturbance+payload"):
        a, b = rows[(PLUGIN, scen)], rows[("pd", scen)]
        for k in ("overall_rms_error_rad", "overall_max_abs_error_rad", "overall_iae_rad_s"):
            assert float(a[k]) == pytest.approx(float(b[k]), rel=TOL, abs=TOL), (scen, k)
