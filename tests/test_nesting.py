"""Laws that contain PD-CTC (issue 28): at the nesting point each *is* PD-CTC on a whole run;
the registry's declared nestings, their maps and their ranges; the laws' own equations."""

from __future__ import annotations

import numpy as np
import pytest

from pumactl.controllers.passivity import (
    AdaptiveCTCLaw,
    PassivityCTCLaw,
    project_consistent,
    pseudo_inertia,
)
from pumactl.controllers.registry import (
    BUILTIN,
    get_controller,
    make_law,
    nesting_map,
    nesting_pairs,
)
from pumactl.controllers.switching import SwitchingCTCLaw
from pumactl.controllers.torque import NominalModel, Reference
from pumactl.model import load_model
from pumactl.sim.serial import simulate

TUNED_PD = {"kp": [3000.0] * 3 + [20000.0] * 3, "kv": [40.0] * 3 + [100.0] * 3}
"""Groups gains of the size the study's PD-CTC tunes to, underdamped (ζ = 0.37 arm, 0.35
wrist): the nesting must hold for ζ < 1, which the old smc/pbc/adaptive could not express."""

NESTING_LAWS = ("smc_ctc", "pbc_ctc", "adaptive_ctc", "dob")


@pytest.fixture(scope="module")
def pd_runs():
    return {hw: simulate("pd", "payload", hardware=hw, gains=TUNED_PD) for hw in ("ideal", "puma")}


@pytest.mark.parametrize("hardware", ["ideal", "puma"])
@pytest.mark.parametrize("law", NESTING_LAWS)
def test_at_its_nesting_point_the_law_is_pd_ctc(law, hardware, pd_runs) -> None:
    params = nesting_map(law, "pd", TUNED_PD)
    got = simulate(law, "payload", hardware=hardware, gains=params)
    ref = pd_runs[hardware]
    assert np.max(np.abs(got.q - ref.q)) <= 1e-9
    assert np.max(np.abs(got.commanded_torque - ref.commanded_torque)) <= 1e-6


def test_away_from_the_nesting_point_the_laws_differ_from_pd_ctc(pd_runs) -> None:
    ref = pd_runs["ideal"]
    for law, move in (("smc_ctc", {"k": 5.0, "phi": 0.01}), ("pbc_ctc", {"mu": 1.0}),
                      ("adaptive_ctc", {"gamma_m": 50.0}), ("dob", {"k_o": 20.0})):
        params = {**nesting_map(law, "pd", TUNED_PD), **move}
        got = simulate(law, "payload", hardware="ideal", gains=params, duration_s=1.0,
                       hold_s=0.0)
        n = len(got.q)
        assert np.max(np.abs(got.q - ref.q[:n])) > 1e-6, law


def test_declared_nestings_map_into_the_declared_ranges() -> None:
    declared = [(name, n) for name, e in BUILTIN.items() for n in e.nests]
    assert {(name, n.nested) for name, n in declared} >= {
        ("smc_ctc", "pd"), ("pbc_ctc", "pd"), ("adaptive_ctc", "pbc_ctc"), ("dob", "pd")}
    for name, n in declared:
        entry = get_controller(name)
        point = nesting_map(name, n.nested, get_controller(n.nested).default_params())
        for t in entry.tunable:
            assert t.contains(point[t.name]), (name, t.name, point[t.name])
        for key, value in n.fixed.items():
            assert point[key] == value
        make_law(name, **point)  # a valid parameter set


def test_nesting_composes_and_pairs_follow_the_chain() -> None:
    point = nesting_map("adaptive_ctc", "pd", TUNED_PD)
    assert point["mu"] == 0.0 and point["gamma_m"] == 0.0 and point["kp"] == TUNED_PD["kp"]
    assert nesting_map("pd", "adaptive_ctc", {}) is None
    pairs = nesting_pairs(["pd", "pbc_ctc", "adaptive_ctc", "flc"])
    assert set(pairs) == {("pbc_ctc", "pd"), ("adaptive_ctc", "pd"),
                          ("adaptive_ctc", "pbc_ctc")}
    assert nesting_pairs(["pd", "adaptive_ctc"]) == [("adaptive_ctc", "pd")]


def _view():
    return NominalModel(load_model(scene=False))


def _state(seed: int):
    rng = np.random.default_rng(seed)
    q, qd, q_d, qd_d, qdd_d = rng.uniform(-1, 1, size=(5, 6))
    return q, qd, Reference(q_d, qd_d, qdd_d)


def test_smc_ctc_adds_the_torque_level_switching_term() -> None:
    view = _view()
    q, qd, ref = _state(1)
    kp, kv, lam, k, phi = 50.0, 8.0, 3.0, np.arange(1.0, 7.0), 0.2
    law = SwitchingCTCLaw(kp, kv, lam, k, phi)
    law.reset(view)
    tau = law.torque(0.0, q, qd, ref, view, np.zeros(6))
    e, de = ref.q - q, ref.qd - qd
    s = de + lam * e
    want = view.M(q) @ (ref.qdd + kp * e + kv * de) + view.bias(q, qd) \
        + k * np.clip(s / phi, -1, 1)
    np.testing.assert_allclose(tau, want, rtol=1e-12, atol=1e-10)
    assert np.any(np.abs(s) > phi)  # this state is outside the layer: the full K acts
    np.testing.assert_allclose(law.switching[np.abs(s) > phi],
                               (k * np.sign(s))[np.abs(s) > phi], rtol=1e-15)


def test_pbc_ctc_at_mu_one_is_slotine_li_with_inertia_scaled_damping() -> None:
    """μ = 1, Kv = Λ + k_d, Kp = Λ·k_d: M(q̈_r + k_d·s) + C(q, q̇)q̇_r + g, Slotine–Li's law
    with K_D = M(q)·k_d (C by finite differences of M: Christoffel symbols)."""
    view = _view()
    q, qd, ref = _state(2)
    lam, kd = 4.0, 7.0
    law = PassivityCTCLaw(kp=lam * kd, kv=lam + kd, lam=lam, mu=1.0)
    law.reset(view)
    tau = law.torque(0.0, q, qd, ref, view, np.zeros(6))
    e, de = ref.q - q, ref.qd - qd
    s, qr_d, qr_dd = de + lam * e, ref.qd + lam * e, ref.qdd + lam * de
    h = 1e-6
    dm = [(view.M(q + h * np.eye(6)[i]) - view.M(q - h * np.eye(6)[i])) / (2 * h)
          for i in range(6)]
    c = np.zeros((6, 6))
    for i in range(6):
        for j in range(6):
            c[i, j] = sum(0.5 * (dm[kk][i, j] + dm[j][i, kk] - dm[i][kk, j]) * qd[kk]
                          for kk in range(6))
    m = view.M(q)
    want = m @ (qr_dd + kd * s) + c @ qr_d + view.gravity(q)
    np.testing.assert_allclose(tau, want, rtol=1e-6, atol=1e-6)


def test_pbc_ctc_rejects_mu_outside_0_1() -> None:
    with pytest.raises(ValueError, match="mu"):
        PassivityCTCLaw(mu=1.5)


def test_projection_keeps_a_consistent_link_and_repairs_a_negative_mass() -> None:
    view = _view()
    law = AdaptiveCTCLaw()
    law.reset(view)
    theta6 = law.theta_hat[50:60].copy()
    assert np.all(np.linalg.eigvalsh(pseudo_inertia(theta6)) >= 0)
    np.testing.assert_array_equal(project_consistent(theta6), theta6)
    bad = theta6.copy()
    bad[0] = -2.0
    fixed = project_consistent(bad)
    assert fixed[0] >= -1e-12
    assert np.min(np.linalg.eigvalsh(pseudo_inertia(fixed))) >= -1e-12
    # the nearest consistent J: no other consistent J is closer to the bad one
    j_bad, j_fixed = pseudo_inertia(bad), pseudo_inertia(fixed)
    w = np.linalg.eigvalsh(j_bad)
    assert np.linalg.norm(j_bad - j_fixed) == pytest.approx(np.linalg.norm(w[w < 0]), rel=1e-9)


def test_adaptive_ctc_at_zero_gains_never_moves_its_estimate() -> None:
    r = simulate("adaptive_ctc", "payload", hardware="ideal", duration_s=0.5, hold_s=0.0,
                 gains={"gamma_m": 0.0, "gamma_c": 0.0, "gamma_i": 0.0})
    assert np.all(r.signals["payload_kg"] == 0.0)


def test_a_study_hands_each_contained_laws_tuned_params_to_the_laws_that_contain_it(
        tmp_path) -> None:
    """Quick settings: dob and smc_ctc contain pd; each tune gets pd's tuned parameters
    (mapped) as a start point, so neither reports a worse training objective, and study.json
    and index.md list both pairs with both numbers."""
    import json

    from pumactl.constraints import DAMPING_MIN
    from pumactl.gain_structure import flatten
    from pumactl.study import study
    from pumactl.tune import search_space

    data = study(tmp_path, trials=3, test_size=2, duration_s=0.3, hold_s=0.1,
                 train="random:4", controllers=("smc_ctc", "pd", "dob"), gains=("groups",),
                 backend="batch", workers=1)
    nest = data["nesting"]
    assert {(p["law"], p["nested"]) for p in nest["pairs"]} == {("smc_ctc", "pd"),
                                                                ("dob", "pd")}
    c = data["structures"]["groups"]["controllers"]
    pd_params = c["pd"]["params"]
    for p in nest["pairs"]:
        assert p["holds"] and p["law_objective_rad"] <= p["nested_objective_rad"] * (1 + 1e-9)
        assert p["nested_objective_rad"] == c["pd"]["train_objective"]
        assert p["law_objective_rad"] == c[p["law"]]["train_objective"]
        best = json.loads((tmp_path / f"tune_{p['law']}_groups" / "best_params.json")
                          .read_text())
        entry = get_controller(p["law"])
        mapped = nesting_map(p["law"], "pd", pd_params)
        # the search records a start point in its own coordinates (natural for dob: ωn, ζ)
        space = search_space(entry, "groups", zeta_min=DAMPING_MIN)
        want = space.values(mapped)
        assert space.coords == ("natural" if p["law"] == "dob" else "raw")
        if space.coords == "raw":
            assert want == flatten(mapped, entry.tunable, "groups")
        assert [s["search_params"] for s in best["start_points"]] == [want]
    assert nest["broken"] == []
    md = (tmp_path / "index.md").read_text(encoding="utf-8")
    assert "## Nesting: no law tunes worse than a law it contains" in md
    assert "Every inequality holds." in md
    assert c["dob"]["source"].startswith("momentum observer")


def test_a_broken_nesting_inequality_is_flagged_not_hidden() -> None:
    from types import SimpleNamespace

    from pumactl.study import nesting_table

    tuned = {("pd", "groups"): SimpleNamespace(objective=0.001),
             ("dob", "groups"): SimpleNamespace(objective=0.002)}
    table = nesting_table(tuned, ["pd", "dob"], ["groups"])
    assert table["pairs"] == [{"gains": "groups", "law": "dob", "nested": "pd",
                               "law_objective_rad": 0.002, "nested_objective_rad": 0.001,
                               "holds": False}]
    assert table["broken"] == ["dob > pd (groups)"]


@pytest.mark.parametrize("hardware", ["ideal", "puma"])
def test_adaptive_ctc_stays_stable_on_a_0_2_s_move_within_1_5_times_pd_ctc(hardware) -> None:
    """The saturating 0.2 s move with the payload: the old ``adaptive`` diverges after 46 ms
    (ideal); the normalised, projected update keeps the overall RMS within 1.5× PD-CTC's and
    the estimated link 6 physical."""
    def rms(r):
        return float(np.sqrt(np.mean((r.q_d - r.q) ** 2)))

    pd = simulate("pd", "payload", hardware=hardware, duration_s=0.2, hold_s=0.5)
    r = simulate("adaptive_ctc", "payload", hardware=hardware, duration_s=0.2, hold_s=0.5)
    assert np.all(np.isfinite(r.q)) and rms(r) <= 1.5 * rms(pd)
    theta6 = r.signals["theta_link6"]
    assert np.ptp(theta6[:, 0]) > 0.1  # it adapted
    assert min(np.min(np.linalg.eigvalsh(pseudo_inertia(t))) for t in theta6[::50]) >= -1e-12


@pytest.mark.parametrize("law", ["smc_ctc", "pbc_ctc", "adaptive_ctc"])
def test_the_batch_engine_gives_the_serial_rows_for_the_new_laws(law) -> None:
    """The study's test runs go through the batch backend (per-run kernels for these laws):
    every metric as the serial loop's, on puma hardware with the payload."""
    import json

    from pumactl.batch import run_batch
    from pumactl.sweep import RunSpec, run_one

    specs = [RunSpec(law, payload_kg=6.0, hardware="puma", duration_s=0.3, hold_s=0.1,
                     params=params)
             for params in ("", json.dumps(nesting_map(law, "pd", TUNED_PD), sort_keys=True))]
    for row, ref in zip(run_batch(specs), [run_one(s) for s in specs], strict=True):
        assert row["status"] == ref["status"] == "ok"
        assert row["rms_error_rad"] == pytest.approx(ref["rms_error_rad"], rel=1e-9)
        assert row["torque_chatter_nm_j1"] == pytest.approx(ref["torque_chatter_nm_j1"],
                                                            rel=1e-9)


def test_adaptive_ctc_with_all_links_adapts_every_link_and_keeps_each_consistent() -> None:
    law = make_law("adaptive_ctc", links="all")
    r = simulate(law, "payload", hardware="puma", duration_s=0.5, hold_s=0.0)
    assert np.all(np.isfinite(r.q))
    fresh = make_law("adaptive_ctc", links="all")
    fresh.reset(_view())
    theta0 = fresh.theta_hat
    moved = [not np.array_equal(law.theta_hat[10 * j:10 * j + 10], theta0[10 * j:10 * j + 10])
             for j in range(6)]
    assert sum(moved) >= 5  # link 1 turns about z only: most of its parameters stay unseen
    for j in range(6):
        assert np.min(np.linalg.eigvalsh(pseudo_inertia(law.theta_hat[10 * j:10 * j + 10]))) \
            >= -1e-12
