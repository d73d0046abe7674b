"""Runs of different moves, durations and holds in one lockstep batch (issue 29 item 8, issue 27
item 6): each run follows its own reference for its own number of steps, and gives the numbers
it gives alone, bit for bit (status, divergence message, every metric, the full logs).

The runs are the study's drawn scenarios (joint moves and tool-space lines of
:mod:`pumactl.moves`) kept short (0.1–0.4 s moves) so that the file stays cheap.
"""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest

from pumactl import moves
from pumactl.config import RunConfig
from pumactl.draws import held_out_set, random_training_set, scenario_spec
from pumactl.sim import lockstep
from pumactl.sim.lockstep import BatchRun, batch_bytes, simulate_batch
from pumactl.sweep import COLUMNS
from pumactl.sweep import batched as sweep_batched
from pumactl.sweep.batched import batch_inputs, run_batch

SHORT_S = 0.25
"""The drawn moves' scale: moves of 0.1–0.4 s."""
LAWS = ("pd", "flc", "smc", "adaptive_ctc", "osc", "pid", "dob", "cpd", "pdg", "fpid")
"""A batched outer-loop law (pd, pid), the FLC and the fuzzy PID (stacked fuzzy engine),
joint-space torque laws on their batched forms (smc, dob, pdg, adaptive_ctc: per-run
references in one call) and the task-space ones (osc, cpd: one call per reference)."""
DIVERGING = '{"kp": 1e9, "kv": 1e5}'


def _specs(hardware: str, n: int = 14, seed: int = 3) -> list:
    """``n`` held-out scenarios (drawn moves, durations, disturbances, payloads), each law of
    :data:`LAWS` in turn, holds 0 / 0.05 / 0.1 s; on ideal hardware (no torque limit) run 5
    is a PD-CTC that diverges."""
    specs = []
    for i, sc in enumerate(held_out_set(n, seed, duration_s=SHORT_S)):
        law, params = LAWS[i % len(LAWS)], {}
        specs.append(scenario_spec(law, sc, params, hardware=hardware, duration_s=SHORT_S,
                                   hold_s=(0.0, 0.05, 0.1)[i % 3]))
    if n > 5 and hardware == "ideal":
        specs[5] = dataclasses.replace(specs[5], controller="pd", params=DIVERGING)
    return specs


def _with_grasp(runs: list[BatchRun], i: int, loaded: int) -> None:
    """Run ``i`` grasps run ``loaded``'s plant (a payload) at a third of its steps and
    releases it at two thirds: a plant that changes mid-run."""
    r = runs[i]
    n = r.config.n_steps
    runs[i] = dataclasses.replace(r, plant_events=((n // 3, runs[loaded].plant),
                                                   (2 * n // 3, r.plant)))


def _same_outcome(a: lockstep.BatchOutcome, b: lockstep.BatchOutcome) -> None:
    assert (a.status, a.message, a.law_kernel) == (b.status, b.message, b.law_kernel)
    if a.metrics is None:
        assert b.metrics is None
        return
    assert a.metrics["joints"] == b.metrics["joints"]
    assert a.metrics["overall"] == b.metrics["overall"]  # exact: floats compared with ==
    for k, per in a.metrics["metrics"].items():
        assert np.array_equal(np.asarray(per), np.asarray(b.metrics["metrics"][k])), k


def _same_result(a, b) -> None:
    fields = [f.name for f in dataclasses.fields(a)]
    for name in fields:
        x, y = getattr(a, name), getattr(b, name)
        if isinstance(x, np.ndarray) or isinstance(y, np.ndarray):
            assert x is not None and y is not None, name
            assert np.array_equal(x, y, equal_nan=True), name
        elif name == "signals":
            assert x.keys() == y.keys()
            for k in x:
                assert np.array_equal(x[k], y[k], equal_nan=True), (name, k)
        else:
            assert x == y, name


@pytest.mark.slow
@pytest.mark.parametrize("hardware", ["puma", "ideal"])
def test_a_mixed_batch_gives_every_run_its_numbers_alone_bit_for_bit(hardware, tmp_path,
                                                                     monkeypatch):
    monkeypatch.chdir(tmp_path)  # a diverging plant's MuJoCo warning stays collected
    specs = _specs(hardware)
    cfg, runs = batch_inputs(specs)
    loaded = next(i for i, s in enumerate(specs) if s.payload_kg > 0 and i != 0)
    _with_grasp(runs, 0, loaded)
    # the batch is as mixed as claimed: both move families, distinct durations and holds
    families = {json.loads(s.move)["kind"] for s in specs}
    assert len(families) == 2, families
    assert len({r.config.n_steps for r in runs}) == len(runs)
    assert len({r.config.hold_s for r in runs}) == 3
    keep = [0, 1, 3, 5, 6, 9]  # grasping pd, flc, adaptive_ctc, diverging pd, dob, fpid
    mixed = simulate_batch(runs, cfg, nthread=1, keep=keep)
    for i, run in enumerate(runs):
        alone = simulate_batch([run], run.config, nthread=1, keep=[0] if i in keep else [])
        _same_outcome(mixed[i], alone[0])
        if i in keep:
            _same_result(mixed[i].result, alone[0].result)
            assert len(mixed[i].result.time_s) == run.config.n_steps + 1
    diverged = [i for i, o in enumerate(mixed) if o.status != "ok"]
    assert diverged == ([5] if hardware == "ideal" else [])
    if diverged:
        assert mixed[5].status == "diverged" and "joint j" in mixed[5].message
        assert mixed[5].metrics is None
    # every law ran batched (the task-space ones one call per reference)
    assert {o.law_kernel for o in mixed} == {lockstep.LAW_BATCHED}
    # smc and adaptive_ctc twice: one call of their batched form on two references
    assert [specs[i].controller for i in (2, 12, 3, 13)] == ["smc", "smc"] + ["adaptive_ctc"] * 2


def test_a_batched_torque_laws_runs_share_one_call_across_references():
    """smc's joint-space form takes per-run references (one group for every move); osc's
    evaluates the reference's pose, so its runs are grouped per reference."""
    specs = [dataclasses.replace(s, controller=law, params="{}")
             for s in _specs("ideal", 4) for law in ("smc", "osc")]
    cfg, runs = batch_inputs(specs)
    step = lockstep._Lockstep(runs, cfg, 1, [], True, lockstep.run_configs(runs, cfg))
    sizes = sorted(sl.stop - sl.start for sl, _ in step.torque_groups)
    assert sizes == [1, 1, 1, 1, 4]


def test_run_batch_puts_a_generation_over_drawn_scenarios_into_one_batch(monkeypatch):
    """A tuner's generation: trials × training scenarios, each scenario its own move and
    duration: one batch (at most max_batch runs), the rows those of the specs alone."""
    train = random_training_set(4, 0, duration_s=0.1)
    specs = [scenario_spec("pd", sc, {"kp": kp}, hardware="puma", duration_s=0.1, hold_s=0.05)
             for kp in (30.0, 60.0, 120.0) for sc in train]
    assert len({(s.move, s.duration_s) for s in specs}) == 4
    sizes: list[int] = []
    real = sweep_batched.simulate_batch

    def counted(runs, *args, **kwargs):
        sizes.append(len(runs))
        return real(runs, *args, **kwargs)

    monkeypatch.setattr(sweep_batched, "simulate_batch", counted)
    rows = run_batch(specs, nthread=1)
    assert sizes == [12]
    sizes.clear()
    assert _same_rows(run_batch(specs, nthread=1, max_batch=5), rows)
    assert sizes == [5, 5, 2]
    sizes.clear()
    alone = [run_batch([s], nthread=1)[0] for s in specs[::5]]
    assert _same_rows(alone, rows[::5])
    # another physics step still splits: it changes the plant and the control period
    other = dataclasses.replace(specs[0], dt_s=0.0005)
    sizes.clear()
    run_batch([specs[1], other, specs[2]], nthread=1)
    assert sorted(sizes) == [1, 2]


def _same_rows(a: list[dict], b: list[dict]) -> bool:
    for ra, rb in zip(a, b, strict=True):
        for c in COLUMNS:
            x, y = ra[c], rb[c]
            if c == "wall_s" or (isinstance(x, float) and isinstance(y, float)
                                 and math.isnan(x) and math.isnan(y)):
                continue
            if x != y:
                return False
    return len(a) == len(b)


@pytest.mark.slow
def test_a_mixed_batch_split_into_parts_gives_the_numbers_of_one_part(monkeypatch):
    """64 batched runs on 2 threads are split into :data:`~pumactl.sim.lockstep.PARTS`
    concurrent parts; each part's runs end at their own steps, and progress reaches the
    longest run's end."""
    train = held_out_set(64, 5, duration_s=0.1)
    specs = [scenario_spec("pd", sc, {}, hardware="puma", duration_s=0.1, hold_s=0.0)
             for sc in train]
    cfg, runs = batch_inputs(specs)
    assert len(lockstep._parts(len(runs), 2)) == lockstep.PARTS
    one = simulate_batch(runs, cfg, nthread=1)
    seen: list[tuple[int, int]] = []
    two = simulate_batch(runs, cfg, nthread=2, progress=lambda k, n: seen.append((k, n)))
    for a, b in zip(one, two, strict=True):
        _same_outcome(a, b)
    longest = max(r.config.n_steps for r in runs)
    assert seen[-1] == (longest, longest)
    assert all(k <= n == longest for k, n in seen)


def test_a_run_of_another_step_period_or_hardware_is_refused_by_name():
    cfg = RunConfig(duration_s=0.1, hold_s=0.0)
    _, runs = batch_inputs([scenario_spec("pd", sc, {}, hardware="ideal", duration_s=0.1,
                                          hold_s=0.0) for sc in held_out_set(2, 0, 0.1)])
    bad = dataclasses.replace(runs[1], config=cfg.replace(dt_s=0.0005))
    with pytest.raises(ValueError, match=r"runs\[1\]\.config has dt_s = 0\.0005"):
        simulate_batch([runs[0], bad], cfg)
    bad = dataclasses.replace(runs[1], config=cfg.replace(control_every=2))
    with pytest.raises(ValueError, match=r"runs\[1\]\.config has control_every = 2"):
        simulate_batch([runs[0], bad], cfg)
    bad = dataclasses.replace(runs[1], config=cfg.replace(hardware="puma"))
    with pytest.raises(ValueError, match=r"runs\[1\]\.config has another hardware profile"):
        simulate_batch([runs[0], bad], cfg)
    with pytest.raises(ValueError, match=r"runs\[0\]\.config must be a RunConfig or None"):
        simulate_batch([dataclasses.replace(runs[0], config="5 s")], cfg)
    # a disturbance is checked against the run's own samples
    short = dataclasses.replace(runs[0], disturbance=np.zeros((cfg.n_steps + 2, 6)))
    with pytest.raises(ValueError, match=r"runs\[0\]: disturbance must be finite with shape "
                                         rf"\({runs[0].config.n_steps + 1}, 6\)"):
        simulate_batch([short], cfg)


def test_the_memory_check_counts_each_runs_own_samples_and_its_references(monkeypatch):
    ref = moves.move_reference(moves.draw_move(np.random.default_rng(0), "joint",
                                               (0.2, 0.2))["move"])
    long, short = RunConfig(duration_s=0.5, hold_s=0.1), RunConfig(reference=ref, hold_s=0.0)
    assert (long.n_steps, short.n_steps) == (600, 200)
    # the torque log spans the longest run for all runs; each distinct reference is kept
    assert batch_bytes([long, short, short]) == 601 * (8 * 6 * 3 + 8 * 18 * 2)
    assert batch_bytes([long], [0]) == 601 * (8 * 6 + 8 * 18 + lockstep.BYTES_PER_STEP)
    _, runs = batch_inputs([scenario_spec("pd", sc, {}, hardware="ideal", duration_s=0.1,
                                          hold_s=0.0) for sc in held_out_set(2, 0, 0.1)])
    monkeypatch.setattr(lockstep, "available_memory_bytes", lambda: 1000)
    longest = max(r.config.n_steps for r in runs)
    with pytest.raises(ValueError, match=rf"a batch of 2 runs of up to {longest} steps needs"):
        simulate_batch(runs, runs[0].config)
