"""pumactl.batch: lockstep runs on mujoco.batch agree with the serial loop, run for run.

Short runs (0.3 s move + 0.1 s hold) keep the grid fast; what is compared is every sample of
every run, and every metric of its row.
"""

from __future__ import annotations

import dataclasses
import math

import mujoco
import numpy as np
import pytest

from pumactl import sweep
from pumactl.batch import (
    LAW_BATCHED,
    LAW_PER_RUN,
    PER_RUN_LAW_NOTE,
    SERIAL_FRICTION_NOTE,
    BatchRun,
    batch_inputs,
    run_batch,
    simulate_batch,
)
from pumactl.controllers import make_law
from pumactl.controllers.base import OuterLoopLaw
from pumactl.dynamics import Payload
from pumactl.model import load_model
from pumactl.sim import lockstep
from pumactl.simulate import simulate
from pumactl.sweep import COLUMNS, RunSpec, batched, run_one

TINY = {"duration_s": 0.3, "hold_s": 0.1}
RAD_TOL = 1e-9
METRIC_RTOL = 1e-9
ERROR_ATOL = 1e-14
"""[rad] for errors near zero: e = q_d − q with q ≈ 1.6 rad, so one ulp of q (2.2e-16 rad)
is already 4.6e-10 of a 4.9e-7 rad final error (measured on the default sweep grid)."""


def agreement_grid() -> list[RunSpec]:
    """Payload (with an offset position), mass error, every disturbance kind (constant, step,
    sine, band-limited noise), every built-in controller, the ideal and the puma profile."""
    specs = []
    cases = [
        {"payload_kg": 0.0},
        {"payload_kg": 6.0, "disturbance_scale": 0.1},
        {"payload_kg": 3.0, "payload_x_m": 0.05, "payload_y_m": -0.03, "payload_z_m": 0.15,
         "mass_error": 0.15, "disturbance_scale": 0.2, "disturbance_kind": "step"},
        {"payload_kg": 2.0, "mass_error": -0.2, "disturbance_scale": 0.3,
         "disturbance_kind": "sine"},
        {"noise_scale": 0.2, "seed": 7, "mass_error": 0.05},
    ]
    for controller in ("pd", "pid", "flc", "fpid"):
        for case in cases:
            specs.append(RunSpec(controller, **case, **TINY))
    for controller in ("pd", "flc", "fpid"):
        specs.append(RunSpec(controller, payload_kg=4.0, disturbance_scale=0.1,
                             noise_scale=0.1, hardware="puma", **TINY))
    return specs


def without_wall(row: dict) -> dict:
    return {k: v for k, v in row.items() if k != "wall_s"}


def same_rows(a: list[dict], b: list[dict]) -> bool:
    """Equal rows (NaN equals NaN), wall times aside."""
    if len(a) != len(b):
        return False
    for ra, rb in zip(a, b, strict=True):
        for c in COLUMNS:
            if c == "wall_s":
                continue
            x, y = ra[c], rb[c]
            if isinstance(x, float) and isinstance(y, float) and math.isnan(x) \
                    and math.isnan(y):
                continue
            if x != y:
                return False
    return True


@pytest.fixture(scope="module")
def grid_rows() -> tuple[list[RunSpec], list[dict], list[dict]]:
    specs = agreement_grid()
    return specs, run_batch(specs), [run_one(s) for s in specs]


# --------------------------------------------------------------------------------------------
# agreement with the serial loop


def test_every_metric_of_every_row_agrees_with_run_one(grid_rows):
    specs, rows, serial = grid_rows
    assert [r["key"] for r in rows] == [s.key() for s in specs]
    for row, ref in zip(rows, serial, strict=True):
        assert row["status"] == ref["status"] == "ok", (row["message"], ref["message"])
        assert row["message"] == ""
        for c in COLUMNS:
            if c == "wall_s":
                continue
            if isinstance(ref[c], str) or c in sweep.SPEC_FIELDS:
                assert row[c] == ref[c], c
            else:
                assert row[c] == pytest.approx(ref[c], rel=METRIC_RTOL, abs=ERROR_ATOL), \
                    (c, row["controller"], row["hardware"])


def test_the_grid_is_not_trivial(grid_rows):
    """The runs differ from each other: payload, noise and saturation all show."""
    _, rows, _ = grid_rows
    rms = [r["rms_error_rad"] for r in rows]
    assert len(set(rms)) == len(rms)
    puma = [r for r in rows if r["hardware"] == "puma"]
    assert all(r["torque_chatter_nm"] > 0.0 for r in puma)


@pytest.mark.parametrize("index", range(len(agreement_grid())))
def test_every_sample_agrees_with_simulate(index):
    spec = agreement_grid()[index]
    cfg, runs = batch_inputs([spec])
    out = simulate_batch(runs, cfg, keep=[0])[0]
    assert out.status == "ok" and out.law_kernel == LAW_BATCHED
    scen, nominal, gains = sweep.simulation_inputs(spec)
    ref = simulate(spec.controller, scen, cfg, gains=gains, nominal=nominal)
    got = out.result
    assert got.q.shape == ref.q.shape
    assert np.max(np.abs(got.q - ref.q)) <= RAD_TOL
    assert np.max(np.abs(got.qd - ref.qd)) <= 1e3 * RAD_TOL  # rad/s: 1e-9 rad over 1 ms
    assert np.allclose(got.tau, ref.tau, rtol=1e-9, atol=1e-9)
    assert np.array_equal(got.disturbance, ref.disturbance)
    assert np.array_equal(got.q_d, ref.q_d)
    if spec.hardware == "puma":
        assert np.max(np.abs(got.q_meas - ref.q_meas)) <= RAD_TOL
        assert np.allclose(got.tau_cmd, ref.tau_cmd, rtol=1e-9, atol=1e-9)
    # the kept run's metrics, recomputed from its logs, equal the streamed ones
    full = got.metrics()["overall"]
    for k, v in out.metrics["overall"].items():
        assert v == pytest.approx(full[k], rel=1e-12, abs=1e-300), k


# --------------------------------------------------------------------------------------------
# determinism


def test_rows_are_identical_across_thread_counts(grid_rows):
    specs, rows, _ = grid_rows
    one = run_batch(specs[:8], nthread=1)
    two = run_batch(specs[:8], nthread=2)
    assert same_rows(one, two)
    assert same_rows(one, rows[:8])  # and equal to the rows of a larger batch


def test_rows_do_not_depend_on_the_batch_size_or_order(grid_rows):
    specs, rows, _ = grid_rows
    picked = [11, 3, 0, 7]
    assert same_rows(run_batch([specs[i] for i in picked]), [rows[i] for i in picked])
    assert same_rows(run_batch(specs, max_batch=5), rows)


def test_a_diverging_run_is_failed_and_the_others_are_unchanged(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # MuJoCo logs its instability warning to ./MUJOCO_LOG.TXT
    good = [RunSpec("pd", payload_kg=2.0, **TINY), RunSpec("flc", disturbance_scale=0.2,
                                                           **TINY)]
    bad = RunSpec("pd", params='{"kp": 1e9, "kv": 1e5}', **TINY)
    with_bad = run_batch([good[0], bad, good[1]])
    without = run_batch(good)
    row = with_bad[1]
    assert row["status"] == "diverged"
    assert "t = " in row["message"] and "joint j" in row["message"]
    assert math.isnan(row["rms_error_rad"])
    assert same_rows([with_bad[0], with_bad[2]], without)
    assert not (tmp_path / "MUJOCO_LOG.TXT").exists()  # MuJoCo's warnings were collected
    serial = run_one(bad)  # the serial loop reports the same time and joint
    assert serial["status"] == "diverged"
    assert serial["message"].split(";")[0] == row["message"].split(";")[0]


def test_stacked_kernels_equal_each_laws_own_kernel():
    """PD and PID bit for bit; the fuzzy laws to round-off (the serial engine's BLAS product
    sums in another order) and bit for bit whatever the number of stacked laws."""
    dt = 0.001
    rng = np.random.default_rng(3)
    errs = rng.uniform(-0.8, 0.8, (20, 2, 3, 6))
    for name, variants in (("pd", [{}, {"kp": 50.0}, {"kv": 3.0}]),
                           ("pid", [{}, {"integral_limit": 0.001}, {"ki": 10.0}]),
                           ("flc", [{}, {"e_scale": 0.5}, {"kp": 30.0}]),
                           ("fpid", [{}, {"integral_limit": None}, {"ki": 50.0}])):
        laws = [make_law(name, **v) for v in variants]
        for lw in laws:
            lw.reset()
        stacked = type(laws[0]).stacked_kernel(laws, dt)
        single = [lw.kernel(dt) for lw in laws]
        alone = type(laws[0]).stacked_kernel([make_law(name, **variants[2])], dt)
        u = np.empty((3, 6))
        u1 = np.empty(6)
        u_alone = np.empty((1, 6))
        for err in errs:
            stacked(err, u)
            alone(np.ascontiguousarray(err[:, 2:]), u_alone)
            assert np.array_equal(u_alone[0], u[2]), name
            for i, kern in enumerate(single):
                kern(np.ascontiguousarray(err[:, i]), u1)
                if name in ("pd", "pid"):
                    assert np.array_equal(u[i], u1), name
                else:
                    assert np.allclose(u[i], u1, rtol=1e-12, atol=1e-12), name


# --------------------------------------------------------------------------------------------
# other paths: a law without a batched form, a nominal model with friction


class PlainPD(OuterLoopLaw):
    """A user law with only ``compute``: it runs per run inside the batch."""

    name = "plain_pd"

    def compute(self, e, de, dt, out):
        np.multiply(np.full(6, 100.0), e, out=out)
        out += np.multiply(np.full(6, 20.0), de)
        return out

    def params(self):
        return {}


def test_a_law_without_batched_kernel_runs_per_run_and_says_so():
    spec = RunSpec("pd", payload_kg=3.0, **TINY)
    cfg, runs = batch_inputs([spec, spec])
    runs[1] = BatchRun(runs[1].plant, runs[1].nominal, PlainPD(), runs[1].disturbance)
    out = simulate_batch(runs, cfg)
    assert [o.law_kernel for o in out] == [LAW_BATCHED, LAW_PER_RUN]
    assert out[0].metrics == out[1].metrics  # same PD, same operations


def test_per_run_law_rows_carry_the_note(monkeypatch):
    monkeypatch.setattr(lockstep, "kernel_key", lambda law: None)  # the grouping
    monkeypatch.setattr(batched, "kernel_key", lambda law: None)  # the shared laws
    spec = RunSpec("pid", **TINY)
    row = run_batch([spec])[0]
    assert row["status"] == "ok" and row["message"] == PER_RUN_LAW_NOTE
    ref = run_one(spec)
    assert row["rms_error_rad"] == pytest.approx(ref["rms_error_rad"], rel=METRIC_RTOL)


def test_a_nominal_model_with_friction_runs_on_the_serial_engine(monkeypatch):
    def friction_nominal(spec, visual=True):
        return load_model(scene=False, friction=True, visual=visual)

    monkeypatch.setattr(batched, "spec_nominal", friction_nominal)  # what the batch reads
    monkeypatch.setattr(sweep.runs, "spec_nominal", friction_nominal)  # and run_one
    spec = RunSpec("pd", payload_kg=1.0, **TINY)
    row = run_batch([spec])[0]
    ref = run_one(spec)
    assert row["message"] == SERIAL_FRICTION_NOTE
    assert without_wall({**row, "message": ""}) == without_wall(ref)
    cfg, runs = batch_inputs([RunSpec("pd", **TINY)])
    with pytest.raises(ValueError, match="nominal model has friction"):
        simulate_batch(runs, cfg)


# --------------------------------------------------------------------------------------------
# the lean models the batch steps


@pytest.mark.parametrize("payload", [None, Payload(0.0, [0.0, 0.05, 0.1]),
                                     Payload(6.0, [0.02, 0.0, 0.1])])
@pytest.mark.parametrize("friction", [False, True])
def test_the_batchs_plant_steps_bit_for_bit_like_the_full_one(payload, friction):
    """No geoms, a massless payload body where there is no payload, no constraint stage
    where no constraint can exist: the same physics."""
    full = load_model(scene=False, payload=payload, friction=friction)
    lean = batched._lean(load_model(scene=False, payload=payload, friction=friction,
                                  visual=False, payload_body=True))
    assert lean.ngeom == 0 and full.ngeom > 0
    constraints_off = bool(lean.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_CONSTRAINT)
    assert constraints_off == (not friction)  # friction loss is a constraint: kept
    assert lean.nbody == load_model(scene=False, payload=Payload(1.0, [0.0, 0.0, 0.1])).nbody
    rng = np.random.default_rng(1)
    d_full, d_lean = mujoco.MjData(full), mujoco.MjData(lean)
    for _ in range(300):
        ctrl = rng.uniform(-30, 30, 6)
        d_full.ctrl[:] = ctrl
        d_lean.ctrl[:] = ctrl
        mujoco.mj_step(full, d_full)
        mujoco.mj_step(lean, d_lean)
    assert np.array_equal(d_full.qpos, d_lean.qpos)
    assert np.array_equal(d_full.qvel, d_lean.qvel)


def test_the_lean_nominal_has_the_same_mass_matrix_and_bias_bit_for_bit():
    spec = RunSpec("pd", mass_error=0.1, **TINY)
    full = sweep.spec_nominal(spec)
    lean = batched._lean(sweep.spec_nominal(spec, visual=False))
    rng = np.random.default_rng(2)
    for _ in range(20):
        q, qd = rng.uniform(-3, 3, 6), rng.uniform(-5, 5, 6)
        out = []
        for m in (full, lean):
            d = mujoco.MjData(m)
            d.qpos[:], d.qvel[:] = q, qd
            mujoco.mj_fwdPosition(m, d)
            mujoco.mj_fwdVelocity(m, d)
            out.append((d.M.copy(), d.qfrc_bias.copy()))
        assert np.array_equal(out[0][0], out[1][0])
        assert np.array_equal(out[0][1], out[1][1])


# --------------------------------------------------------------------------------------------
# bad input


def test_no_runs_is_refused():
    with pytest.raises(ValueError, match=r"at least one RunSpec, got 0 \(N must be >= 1\)"):
        run_batch([])
    with pytest.raises(ValueError, match=r"at least one BatchRun, got 0 \(N must be >= 1\)"):
        simulate_batch([])


@pytest.mark.parametrize("kwargs, match", [
    ({"nthread": 0}, "nthread must be an integer >= 1"),
    ({"max_batch": 0}, "max_batch must be an integer >= 1"),
])
def test_bad_arguments_name_themselves(kwargs, match):
    with pytest.raises(ValueError, match=match):
        run_batch([RunSpec("pd", **TINY)], **kwargs)


def test_specs_that_cannot_share_a_batch_are_split_by_run_batch_and_refused_below():
    a = RunSpec("pd", duration_s=0.3, hold_s=0.1)
    b = RunSpec("pd", duration_s=0.4, hold_s=0.0)  # another duration and hold: one batch
    c = RunSpec("pd", duration_s=0.3, hold_s=0.1, hardware="puma")
    rows = run_batch([a, b, c])
    assert same_rows(rows, [run_batch([a])[0], run_batch([b])[0], run_batch([c])[0]])
    cfg, runs = batch_inputs([a, b])
    assert [r.config.n_steps for r in runs] == [400, 400] and runs[1].config.hold_s == 0.0
    with pytest.raises(ValueError, match="cannot share a batch: specs\\[1\\] has hardware"):
        batch_inputs([a, c])
    cfg, runs = batch_inputs([a])
    other = cfg.replace(dt_s=0.002, duration_s=0.3, hold_s=0.1)
    with pytest.raises(ValueError, match=r"runs\[0\]\.config has dt_s = 0\.001, the batch's "
                                         "config 0.002"):
        simulate_batch(runs, other)
    bare = [dataclasses.replace(r, config=None) for r in runs]  # the batch's config
    with pytest.raises(ValueError, match="plant timestep 0.001 s differs from the batch's "
                                         "dt_s = 0.002 s"):
        simulate_batch(bare, other)


def test_a_bad_disturbance_shape_is_named():
    cfg, runs = batch_inputs([RunSpec("pd", **TINY)])
    runs[0].disturbance = np.zeros((3, 6))
    with pytest.raises(ValueError, match=r"runs\[0\]: disturbance must be finite with shape"):
        simulate_batch(runs, cfg)


# --------------------------------------------------------------------------------------------
# the wide fuzzy engine the batch uses


@pytest.mark.parametrize("table", ["paper", "diagonal"])
def test_the_wide_fuzzy_engine_equals_the_narrow_one_bit_for_bit(table):
    from pumactl.controllers.fuzzy import DIAGONAL_RULE_TABLE, PAPER_RULE_TABLE, FuzzyEngine

    rules = PAPER_RULE_TABLE if table == "paper" else DIAGONAL_RULE_TABLE
    rng = np.random.default_rng(5)
    n = 600
    e, de = rng.uniform(-1.3, 1.3, n), rng.uniform(-1.3, 1.3, n)
    e[:60] = np.round(e[:60] * 3) / 3        # on the set vertices
    de[60:120] = np.round(de[60:120] * 6) / 6
    e[120:130], de[130:140] = 1.0, -1.0      # the universe's ends
    wide = FuzzyEngine(rules, n_joints=n, exact_lanes=True)
    narrow = FuzzyEngine(rules, n_joints=n, exact_lanes=True)
    narrow._wide = False
    assert wide._wide
    assert np.array_equal(wide.evaluate(e, de), narrow.evaluate(e, de))
    # exact lanes: a lane's value does not depend on how many lanes share the call
    few = FuzzyEngine(rules, n_joints=12, exact_lanes=True)
    assert np.array_equal(few.evaluate(e[:12], de[:12]), wide.evaluate(e, de)[:12])
    # and the six-joint serial engine agrees to round-off
    six = FuzzyEngine(rules)
    assert np.allclose(six.evaluate(e[:6], de[:6]), wide.evaluate(e, de)[:6], rtol=0,
                       atol=1e-14)


def test_runs_that_differ_only_in_their_noise_seed_share_a_batch_and_agree_with_serial():
    from pumactl.hardware import HARDWARE, HardwareProfile

    base = HARDWARE["puma"].to_dict()
    base.pop("resolution_rad")
    specs = [RunSpec("pid", payload_kg=2.0, disturbance_scale=0.2, **TINY,
                     hardware=HardwareProfile.from_dict({**base, "noise_seed": s}))
             for s in (0, 11, 12345)]
    cfg, runs = batch_inputs(specs)  # one batch: no "cannot share" error
    assert [r.noise_seed for r in runs] == [0, 11, 12345]
    rows = run_batch(specs)
    for spec, row in zip(specs, rows, strict=True):
        ref = run_one(spec)
        for key in ("rms_error_rad", "torque_chatter_nm", "final_error_rad"):
            assert math.isclose(row[key], ref[key], rel_tol=METRIC_RTOL, abs_tol=ERROR_ATOL)
    assert rows[0]["rms_error_rad"] != rows[1]["rms_error_rad"]  # the seeds really differ


# --------------------------------------------------------------------------------------------
# runs whose nominal model is their plant's: M and qfrc_bias from the plant's own step


def test_plant_dynamics_path_changes_no_number_and_covers_part_of_the_grid():
    from pumactl.sim.lockstep import _Lockstep

    cfg, runs = batch_inputs([s for s in agreement_grid() if s.hardware == "ideal"])
    own = _Lockstep(runs, cfg, 2, [], True).own_dynamics
    assert 0 < sum(own) < len(own)  # payload-free, mass-error-free runs only
    keep = range(len(runs))
    fast = simulate_batch(runs, cfg, keep=keep)
    slow = simulate_batch(runs, cfg, keep=keep, plant_dynamics=False)
    for a, b in zip(fast, slow, strict=True):
        assert a.status == b.status == "ok" and a.metrics == b.metrics
        for field in ("q", "qd", "tau"):
            assert np.array_equal(getattr(a.result, field), getattr(b.result, field)), field


def test_same_dynamics_needs_equal_mass_matrix_and_bias_and_no_friction():
    from pumactl.sim.lockstep import _same_dynamics

    plant = load_model(scene=False, visual=False, payload_body=True)
    nominal = load_model(scene=False, visual=False)
    assert _same_dynamics(plant, nominal, {})
    heavy = load_model(scene=False, visual=False, payload=Payload(2.0, [0.0, 0.0, 0.1]))
    assert not _same_dynamics(heavy, nominal, {})
    off = load_model(scene=False, visual=False)
    off.body_mass[3] *= 1.0 + 1e-12  # one link, by a part in 10^12
    assert not _same_dynamics(plant, off, {})
    assert not _same_dynamics(load_model(scene=False, visual=False, friction=True), nominal,
                              {})
    cache: dict = {}
    assert _same_dynamics(plant, nominal, cache) and cache == {(id(plant), id(nominal)): True}


def test_plant_dynamics_must_be_a_bool():
    cfg, runs = batch_inputs([RunSpec("pd", **TINY)])
    with pytest.raises(ValueError, match="plant_dynamics must be True or False, got 'yes'"):
        simulate_batch(runs, cfg, plant_dynamics="yes")


# --------------------------------------------------------------------------------------------
# a batch stepped as concurrent parts


def test_a_batch_split_into_concurrent_parts_gives_the_rows_of_one_part(grid_rows,
                                                                         monkeypatch):

    specs, rows, _ = grid_rows
    monkeypatch.setattr(lockstep, "MIN_PART_RUNS", 8)  # a grid of 23 runs is split
    assert len(lockstep._parts(len(specs), 2)) == lockstep.PARTS >= 2  # the grid is split
    assert len(lockstep._parts(len(specs), 1)) == 1
    assert same_rows(run_batch(specs, nthread=1), rows)  # one part
    assert same_rows(run_batch(specs, nthread=4), rows)  # two parts of two threads
    monkeypatch.setattr(lockstep, "PARTS", 3)
    assert same_rows(run_batch(specs, nthread=3), rows)
    cfg, runs = batch_inputs(specs[:20])
    kept = simulate_batch(runs, cfg, nthread=2, keep=[0, 13, 19])
    single = simulate_batch(runs, cfg, nthread=1, keep=[0, 13, 19])
    for i in (0, 13, 19):
        assert np.array_equal(kept[i].result.q, single[i].result.q)
    assert all(o.result is None for i, o in enumerate(kept) if i not in (0, 13, 19))


def test_only_a_batch_mostly_on_batched_kernels_is_split(monkeypatch):
    # two parts contend for the GIL when the runs' laws step per run in Python (torque laws)
    n = lockstep.PARTS * lockstep.MIN_PART_RUNS
    assert len(lockstep._parts(n, 2)) == lockstep.PARTS
    assert len(lockstep._parts(n - 1, 2)) == 1  # too few runs per part
    assert len(lockstep._parts(n, 1)) == 1  # one thread
    assert len(lockstep._parts(2 * n, 2, n)) == lockstep.PARTS  # half on a batched kernel
    assert len(lockstep._parts(2 * n + 1, 2, n)) == 1  # most on per-run kernels
    calls = []
    real = lockstep._parts
    monkeypatch.setattr(lockstep, "_parts", lambda *a: calls.append(a) or real(*a))
    cfg, runs = batch_inputs([RunSpec("smc", **TINY), RunSpec("pd", **TINY),
                              RunSpec("pd", **TINY)])
    simulate_batch(runs, cfg, nthread=1)
    assert calls == [(3, 1, 3)]  # smc on its batched form, pd in the batched kernel
    from pumactl.controllers.smc import SlidingModeLaw

    class OwnSMC(SlidingModeLaw):  # overrides torque: no batched form, steps per run
        def torque(self, *args):
            return super().torque(*args)

    runs[0] = BatchRun(runs[0].plant, runs[0].nominal, OwnSMC(), runs[0].disturbance)
    simulate_batch(runs, cfg, nthread=1)
    assert calls[1:] == [(3, 1, 2)]


def test_an_interrupt_during_a_split_batch_stops_every_part(monkeypatch):
    import threading

    monkeypatch.setattr(lockstep, "MIN_PART_RUNS", 16)  # 32 runs: two parts
    cfg, runs = batch_inputs([RunSpec("pd", duration_s=2.0, hold_s=0.0)] * 32)
    calls = []

    def progress(done: int, total: int) -> None:
        calls.append((done, threading.current_thread() is threading.main_thread()))
        if done >= 200:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        simulate_batch(runs, cfg, nthread=2, progress=progress)
    assert calls and all(main for _, main in calls)  # reported in the calling thread
    assert not [t for t in threading.enumerate() if t.name.startswith("pumactl-batch-part")]


def test_an_error_in_one_part_is_raised_once_the_other_parts_stopped(monkeypatch):
    import threading


    real = lockstep._Lockstep.run

    def run(self, progress):
        if self.n <= 16 and self.runs[0].law.name == "pid":
            raise RuntimeError("part failed")
        return real(self, progress)

    monkeypatch.setattr(lockstep._Lockstep, "run", run)
    monkeypatch.setattr(lockstep, "MIN_PART_RUNS", 16)  # 32 runs: two parts
    specs = [RunSpec("pd", **TINY)] * 16 + [RunSpec("pid", **TINY)] * 16
    cfg, runs = batch_inputs(specs)
    with pytest.raises(RuntimeError, match="part failed"):
        simulate_batch(runs, cfg, nthread=2)
    assert not [t for t in threading.enumerate() if t.name.startswith("pumactl-batch-part")]
