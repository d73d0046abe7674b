"""pumactl.sweep: run specs, grids and samples, backends, resume, heat-map tables."""

from __future__ import annotations

import csv
import math
import sys
from pathlib import Path

import mujoco
import numpy as np
import pytest

from pumactl import sweep
from pumactl.controllers import make_law
from pumactl.model import LINK_BODIES, load_model, payload_of
from pumactl.simulate import SimulationDiverged
from pumactl.sweep import (
    COLUMNS,
    RunSpec,
    grid,
    heatmap,
    random_sample,
    read_results,
    run_one,
    run_sweep,
    simulation_inputs,
)

TINY = {"duration_s": 0.3, "hold_s": 0.1}


def tiny_grid() -> list[RunSpec]:
    return grid(["pd", "pid"], payload_kg=[0.0, 6.0], disturbance_scale=[0.0, 0.1], **TINY)


def without_wall(rows: list[dict]) -> list[dict]:
    return [{k: v for k, v in r.items() if k != "wall_s"} for r in rows]


def csv_keys(path) -> list[str]:
    with open(path, newline="") as fh:
        return [r["key"] for r in csv.DictReader(fh)]


@pytest.fixture(scope="module")
def serial_rows(tmp_path_factory) -> list[dict]:
    path = tmp_path_factory.mktemp("serial") / "runs.csv"
    return run_sweep(tiny_grid(), path, backend="serial", progress=False)


@pytest.fixture(scope="module")
def local_ray(tmp_path_factory):
    """A local Ray whose session files and auth token stay in this test's temporary folder.

    Ray writes its sessions under ``/tmp/ray`` and a token to ``~/.ray`` unless told
    otherwise: ``_temp_dir`` and ``RAY_TMPDIR`` move the first, ``HOME`` the second (its
    workers inherit the environment). Both are removed afterwards.
    """
    import shutil
    import tempfile

    ray = pytest.importorskip("ray")
    # A short path: Ray puts unix sockets in it (108-byte limit), so not tmp_path's.
    root = Path(tempfile.mkdtemp(prefix="pumactl-ray-"))
    home = tmp_path_factory.mktemp("ray_home")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("HOME", str(home))
        mp.setenv("RAY_TMPDIR", str(root))
        ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False,
                 _temp_dir=str(root))
        try:
            yield ray
        finally:
            ray.shutdown()
            shutil.rmtree(root, ignore_errors=True)


class CountingRunOne:
    """Stands in for sweep.run_one in the serial backend and counts the runs it does."""

    def __init__(self, fail_on: int | None = None) -> None:
        self.calls: list[str] = []
        self.fail_on = fail_on
        self.real = sweep.run_one

    def __call__(self, spec: RunSpec) -> dict:
        if self.fail_on is not None and len(self.calls) == self.fail_on:
            raise KeyboardInterrupt  # an interrupted sweep
        self.calls.append(spec.key())
        return self.real(spec)


# --------------------------------------------------------------------------------------------
# backends


def test_process_pool_rows_equal_serial_rows_to_the_bit(tmp_path, serial_rows):
    rows = run_sweep(tiny_grid(), tmp_path / "p.csv", backend="process", workers=2,
                     progress=False)
    assert len(rows) == 8
    assert without_wall(rows) == without_wall(serial_rows)
    assert all(r["status"] == "ok" for r in rows)


@pytest.mark.xdist_group("ray")  # one Ray at a time on the machine (tests/conftest.py)
def test_ray_rows_equal_local_batch_rows_to_the_bit(tmp_path, serial_rows, local_ray):
    """Ray ships chunks of specs, each run as a batch: its rows are the batch backend's
    (which equal the serial ones to round-off, see tests/test_batch.py)."""
    rows = run_sweep(tiny_grid(), tmp_path / "r.csv", backend="ray", progress=False)
    local = run_sweep(tiny_grid(), tmp_path / "b.csv", backend="batch", progress=False)
    assert without_wall(rows) == without_wall(local)
    for row, ref in zip(rows, serial_rows, strict=True):
        assert row["rms_error_rad"] == pytest.approx(ref["rms_error_rad"], rel=1e-9)
    assert local_ray.is_initialized()  # a Ray the caller started is left running


@pytest.mark.xdist_group("ray")  # one Ray at a time on the machine (tests/conftest.py)
def test_local_ray_keeps_its_files_in_the_tests_temporary_folders(local_ray, tmp_path):
    import os
    import tempfile

    session = Path(local_ray._private.worker._global_node.get_session_dir_path())
    assert session.parent.name.startswith("pumactl-ray-")  # root/session_.../
    assert Path(os.environ["HOME"]).name.startswith("ray_home")
    assert not str(session).startswith(os.path.join(tempfile.gettempdir(), "ray") + os.sep)


def test_batch_backend_is_the_default_and_agrees_with_serial(tmp_path, serial_rows):
    rows = run_sweep(tiny_grid(), tmp_path / "d.csv", progress=False)
    assert [r["key"] for r in rows] == [r["key"] for r in serial_rows]
    for row, ref in zip(rows, serial_rows, strict=True):
        assert row["status"] == "ok" and row["message"] == ""
        for c in COLUMNS:
            if isinstance(ref[c], float) and c != "wall_s":
                assert row[c] == pytest.approx(ref[c], rel=1e-9, abs=1e-14), c


def test_rows_read_back_from_csv_equal_the_rows_returned(serial_rows, tmp_path):
    path = tmp_path / "s.csv"
    returned = run_sweep(tiny_grid()[:2], path, backend="serial", progress=False)
    assert read_results(path) == returned
    assert without_wall(returned) == without_wall(serial_rows[:2])


def test_unknown_backend_lists_the_valid_ones(tmp_path):
    with pytest.raises(ValueError, match="unknown backend 'dask'.*batch, process, serial, ray"):
        run_sweep(tiny_grid(), tmp_path / "x.csv", backend="dask")


def test_ray_backend_without_ray_says_how_to_install_it(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)
    with pytest.raises(ImportError, match="pip install"):
        run_sweep(tiny_grid(), tmp_path / "x.csv", backend="ray")
    assert not (tmp_path / "x.csv").exists()


@pytest.mark.parametrize("workers", [0, -1, 1.5, True])
def test_bad_workers_are_rejected(tmp_path, workers):
    with pytest.raises(ValueError, match="workers"):
        run_sweep(tiny_grid(), tmp_path / "x.csv", backend="serial", workers=workers)


# --------------------------------------------------------------------------------------------
# resume


def test_resume_runs_only_the_missing_keys_and_keeps_the_first_half(tmp_path, monkeypatch):
    specs = tiny_grid()
    path = tmp_path / "runs.csv"
    first = run_sweep(specs[:4], path, backend="serial", progress=False)
    counter = CountingRunOne()
    monkeypatch.setattr(sweep.backends, "run_one", counter)
    rows = run_sweep(specs, path, backend="serial", progress=False)
    assert sorted(counter.calls) == sorted(s.key() for s in specs[4:])
    keys = csv_keys(path)
    assert len(keys) == len(set(keys)) == 8
    assert [r["key"] for r in rows] == [s.key() for s in specs]
    assert rows[:4] == first  # wall time unchanged: not recomputed
    counter.calls.clear()
    assert run_sweep(specs, path, backend="serial", progress=False) == rows
    assert counter.calls == []


def test_interrupted_sweep_keeps_finished_rows_and_resumes(tmp_path, monkeypatch):
    specs = tiny_grid()
    path = tmp_path / "runs.csv"
    counter = CountingRunOne(fail_on=3)
    monkeypatch.setattr(sweep.backends, "run_one", counter)
    with pytest.raises(KeyboardInterrupt):
        run_sweep(specs, path, backend="serial", progress=False)
    assert csv_keys(path) == [s.key() for s in specs[:3]]
    counter.fail_on = None
    run_sweep(specs, path, backend="serial", progress=False)
    assert len(counter.calls) == 8  # 3 before the interrupt, 5 after
    assert sorted(csv_keys(path)) == sorted(s.key() for s in specs)


def test_truncated_trailing_line_is_dropped_and_that_run_redone(tmp_path, monkeypatch):
    specs = tiny_grid()[:3]
    path = tmp_path / "runs.csv"
    run_sweep(specs, path, backend="serial", progress=False)
    data = path.read_bytes()
    path.write_bytes(data[:-40])  # the last row cut short, no final newline
    assert len(read_results(path)) == 2  # reading ignores the partial line
    counter = CountingRunOne()
    monkeypatch.setattr(sweep.backends, "run_one", counter)
    with pytest.warns(RuntimeWarning, match="incomplete last line"):
        rows = run_sweep(specs, path, backend="serial", progress=False)
    assert counter.calls == [specs[2].key()]
    assert csv_keys(path) == [s.key() for s in specs]
    assert path.read_bytes().count(b"\n") == 4  # header + 3 rows, no debris
    assert [r["key"] for r in rows] == [s.key() for s in specs]


def test_a_cut_short_header_is_rewritten(tmp_path):
    path = tmp_path / "runs.csv"
    path.write_text("controller,payload_kg,distur")
    with pytest.warns(RuntimeWarning, match="incomplete last line"):
        rows = run_sweep(tiny_grid()[:1], path, backend="serial", progress=False)
    assert path.read_text().splitlines()[0].split(",") == list(COLUMNS)
    assert read_results(path) == rows and len(rows) == 1


def test_duplicate_specs_run_once(tmp_path, monkeypatch):
    spec = RunSpec("pd", **TINY)
    counter = CountingRunOne()
    monkeypatch.setattr(sweep.backends, "run_one", counter)
    rows = run_sweep([spec, RunSpec("pd", **TINY), spec], tmp_path / "d.csv",
                     backend="serial", progress=False)
    assert len(counter.calls) == 1 and len(rows) == 1


def test_a_second_sweep_on_the_same_csv_is_refused(tmp_path):
    path = tmp_path / "runs.csv"
    holder = sweep.ResultsWriter(path)
    try:
        with pytest.raises(RuntimeError, match="another sweep is writing"):
            run_sweep(tiny_grid()[:1], path, backend="serial", progress=False)
    finally:
        holder.close()


@pytest.mark.parametrize("content", ["a,b\n1,2\n", "a,b\n1,2", "a,b", ""])
def test_a_csv_with_other_columns_is_refused_and_left_untouched(tmp_path, content):
    path = tmp_path / "other.csv"
    path.write_text(content)
    if not content:  # an empty file is a new table
        run_sweep(tiny_grid()[:1], path, backend="serial", progress=False)
        assert len(read_results(path)) == 1
        return
    with pytest.raises(ValueError, match="not a pumactl sweep table"):
        run_sweep(tiny_grid()[:1], path, backend="serial", progress=False)
    assert path.read_text() == content


def test_header_is_written_once_and_columns_are_the_schema(tmp_path):
    path = tmp_path / "runs.csv"
    run_sweep(tiny_grid()[:2], path, backend="serial", progress=False)
    run_sweep(tiny_grid()[:4], path, backend="serial", progress=False)
    lines = path.read_text().splitlines()
    assert lines[0].split(",") == list(COLUMNS)
    assert sum(line.startswith("controller,") for line in lines) == 1
    assert "rms_error_rad_j5" in COLUMNS and "peak_torque_nm" in COLUMNS


# --------------------------------------------------------------------------------------------
# what the fields do


def test_more_payload_gives_more_joint5_error_for_pd():
    err = [run_one(RunSpec("pd", payload_kg=m, **TINY))["rms_error_rad_j5"]
           for m in (0.0, 3.0, 6.0)]
    assert err[0] < err[1] < err[2]


def test_more_disturbance_gives_more_error_for_pd():
    err = [run_one(RunSpec("pd", disturbance_scale=d, **TINY))["rms_error_rad"]
           for d in (0.0, 0.1, 0.3)]
    assert err[0] < err[1] < err[2]


def test_disturbance_scale_01_is_the_papers_tau_d():
    scen, _, _ = simulation_inputs(RunSpec("pd", disturbance_scale=0.1, **TINY))
    tau = scen.disturbance.torques(np.zeros(3))
    np.testing.assert_allclose(tau, np.tile(sweep.params.PAPER_DISTURBANCE_NM, (3, 1)))


def test_mass_error_scales_the_nominal_model_only():
    spec = RunSpec("pd", payload_kg=2.0, mass_error=0.2, **TINY)
    scen, nominal, _ = simulation_inputs(spec)
    plant = scen.plant_model(scene=False)
    ref = load_model(scene=False)
    ids = [ref.body(b).id for b in LINK_BODIES]
    np.testing.assert_array_equal(plant.body_mass[ids], ref.body_mass[ids])
    np.testing.assert_array_equal(plant.body_inertia[ids], ref.body_inertia[ids])
    np.testing.assert_allclose(nominal.body_mass[ids], 1.2 * ref.body_mass[ids], rtol=1e-15)
    np.testing.assert_allclose(nominal.body_inertia[ids], 1.2 * ref.body_inertia[ids],
                               rtol=1e-15)
    assert payload_of(nominal) is None and payload_of(plant).mass_kg == 2.0
    # mj_inverse sees the edit: gravity and Coriolis torques are linear in the link masses
    # and inertias (the unscaled rotor inertia needs qacc, kept 0 here).
    torques = []
    for model in (ref, nominal):
        data = mujoco.MjData(model)
        data.qpos[:] = [0.3, -0.5, 0.9, 0.2, 0.4, 0.1]
        data.qvel[:] = [0.5, -0.3, 0.2, 1.0, 0.5, -0.7]
        data.qacc[:] = 0.0
        mujoco.mj_inverse(model, data)
        torques.append(data.qfrc_inverse.copy())
    np.testing.assert_allclose(torques[1], 1.2 * torques[0], rtol=1e-12,
                               atol=1e-12 * np.abs(torques[0]).max())


def test_mass_error_changes_the_tracking_of_an_otherwise_exact_model():
    exact = run_one(RunSpec("pd", **TINY))
    wrong = run_one(RunSpec("pd", mass_error=0.2, **TINY))
    assert wrong["rms_error_rad"] != exact["rms_error_rad"]
    assert wrong["rms_torque_nm"] > exact["rms_torque_nm"]  # it believes the arm is heavier


@pytest.mark.parametrize("controller, names", [("pd", ("kp", "kv")), ("pid", ("kp", "kv", "ki"))])
def test_gain_scale_multiplies_every_default_gain(controller, names):
    _, _, gains = simulation_inputs(RunSpec(controller, gain_scale=2.0, **TINY))
    scaled = make_law(controller, **gains).params()
    default = make_law(controller).params()
    for n in names:
        np.testing.assert_allclose(scaled[n], 2.0 * np.asarray(default[n]), rtol=1e-15)
    _, _, unit = simulation_inputs(RunSpec(controller, gain_scale=1.0, **TINY))
    assert unit == {}  # exactly the defaults


def test_flc_gains_are_scaled_through_make_law_and_it_runs():
    _, _, gains = simulation_inputs(RunSpec("flc", gain_scale=2.0, **TINY))
    assert gains == {"kp": 200.0, "kv": 40.0}  # the slopes the surface is matched to, x2
    law = make_law("flc", **gains)
    kp_eq, kv_eq = law.small_signal_gains()
    np.testing.assert_allclose(kp_eq, 200.0, rtol=1e-6)
    np.testing.assert_allclose(kv_eq, 40.0, rtol=1e-6)
    row = run_one(RunSpec("flc", gain_scale=2.0, payload_kg=2.0, **TINY))
    assert row["status"] in ("ok", "diverged") and row["controller"] == "flc"


def test_noise_disturbance_follows_the_seed():
    a = run_one(RunSpec("pd", noise_scale=0.2, seed=1, **TINY))
    b = run_one(RunSpec("pd", noise_scale=0.2, seed=1, **TINY))
    c = run_one(RunSpec("pd", noise_scale=0.2, seed=2, **TINY))
    assert without_wall([a]) == without_wall([b])
    assert a["rms_error_rad"] != c["rms_error_rad"]


def test_a_diverged_run_is_a_row_not_a_crash(tmp_path, monkeypatch):
    def diverge(*args, **kwargs):
        raise SimulationDiverged("simulation diverged at t = 0.1 s:\njoint j2 non-finite")

    monkeypatch.setattr("pumactl.sweep.runs.simulate", diverge)
    spec = RunSpec("pd", **TINY)
    rows = run_sweep([spec], tmp_path / "d.csv", backend="serial", progress=False)
    row = rows[0]
    assert row["status"] == "diverged"
    assert row["message"] == "simulation diverged at t = 0.1 s: joint j2 non-finite"
    assert math.isnan(row["rms_error_rad"]) and math.isnan(row["rms_error_rad_j5"])
    assert row["wall_s"] >= 0.0 and row["key"] == spec.key()
    _, _, z = heatmap(rows, "pd")
    assert np.isnan(z).all()


def test_run_one_row_has_every_spec_field_key_and_flat_joint_metrics():
    spec = RunSpec("pid", payload_kg=1.0, disturbance_scale=0.05, mass_error=-0.1,
                   gain_scale=1.5, seed=7, **TINY)
    row = run_one(spec)
    assert list(row) == list(COLUMNS)
    assert {k: row[k] for k in spec.to_dict()} == spec.to_dict()
    assert row["key"] == spec.key() and row["status"] == "ok" and row["message"] == ""
    assert row["rms_error_rad"] == pytest.approx(
        math.sqrt(np.mean([row[f"rms_error_rad_j{i}"] ** 2 for i in range(1, 7)])), rel=1e-12)


# --------------------------------------------------------------------------------------------
# specs, keys, grids, samples


def test_key_is_stable_and_normalises_equal_numbers():
    spec = RunSpec("pd", **TINY)
    assert spec.key() == "752123a385ba90c8"  # pinned: resumes across versions rely on it
    assert RunSpec("pd", payload_kg=6, **TINY).key() == RunSpec("pd", payload_kg=6.0,
                                                                 **TINY).key()
    assert RunSpec("pd", mass_error=-0.0, **TINY).key() == spec.key()
    assert RunSpec("pid", **TINY).key() != spec.key()
    assert RunSpec("pd", seed=1, **TINY).key() != spec.key()


@pytest.mark.parametrize("field, value, allowed", [
    ("payload_kg", 10.5, "[0, 10]"),
    ("payload_kg", -1.0, "[0, 10]"),
    ("disturbance_scale", 0.6, "[0, 0.5]"),
    ("mass_error", 0.3, "[-0.2, 0.2]"),
    ("mass_error", float("nan"), "[-0.2, 0.2]"),
    ("gain_scale", 0.0, "[0.1, 10]"),
    ("noise_scale", -0.1, "[0, 0.5]"),
    ("duration_s", 0.0, "[0.001, 600]"),
    ("hold_s", -1.0, "[0, 600]"),
    ("payload_kg", "6", "[0, 10]"),
    ("payload_kg", True, "[0, 10]"),
])
def test_out_of_range_field_raises_naming_field_value_and_range(field, value, allowed):
    with pytest.raises(ValueError) as info:
        RunSpec("pd", **{field: value})
    msg = str(info.value)
    assert field in msg and repr(value) in msg and allowed in msg


@pytest.mark.parametrize("value", [-1, 1.5, True, 2**63])
def test_bad_seed_raises_naming_seed(value):
    with pytest.raises(ValueError, match=r"seed must be an integer in \[0, 2\*\*63 - 1\]"):
        RunSpec("pd", seed=value)


def test_duration_off_the_1ms_grid_raises_naming_the_field():
    with pytest.raises(ValueError, match="duration_s must be a whole number of 1 ms steps"):
        RunSpec("pd", duration_s=0.3005)


def test_unknown_controller_lists_the_valid_ones():
    with pytest.raises(ValueError, match="unknown controller 'lqr'; valid: pd, pid, flc, fpid"):
        RunSpec("lqr")
    with pytest.raises(ValueError, match="controller"):
        grid(["pd", "lqr"])


def test_grid_is_the_cartesian_product_in_order():
    specs = grid(["pd", "pid"], payload_kg=[0, 2, 4], gain_scale=[0.5, 1.0], **TINY)
    assert len(specs) == 12
    assert [(s.controller, s.payload_kg, s.gain_scale) for s in specs[:3]] == [
        ("pd", 0.0, 0.5), ("pd", 0.0, 1.0), ("pd", 2.0, 0.5)]
    assert len({s.key() for s in specs}) == 12
    with pytest.raises(ValueError, match="payload_kg must not be empty"):
        grid("pd", payload_kg=[])


def test_random_sample_is_seeded_and_growing_n_keeps_earlier_samples():
    ranges = {"payload_kg": (0.0, 10.0), "mass_error": (-0.2, 0.2)}
    a = random_sample(5, ["pd", "pid"], ranges, seed=3, **TINY)
    assert a == random_sample(5, ["pd", "pid"], ranges, seed=3, **TINY)
    assert random_sample(3, ["pd", "pid"], ranges, seed=3, **TINY) == a[:6]
    assert a != random_sample(5, ["pd", "pid"], ranges, seed=4, **TINY)
    assert len(a) == 10
    pairs = list(zip(a[::2], a[1::2], strict=True))
    assert all(p.controller == "pd" and q.controller == "pid" for p, q in pairs)
    assert all(p.seed == q.seed and p.payload_kg == q.payload_kg for p, q in pairs)
    assert len({p.seed for p, _ in pairs}) == 5  # each sample its own seed
    assert all(0.0 <= s.payload_kg <= 10.0 and -0.2 <= s.mass_error <= 0.2 for s in a)
    assert all(s.disturbance_scale == 0.0 and s.duration_s == 0.3 for s in a)
    # a range added for another field does not move the ones already drawn
    b = random_sample(5, ["pd", "pid"], {**ranges, "gain_scale": (0.5, 2.0)}, seed=3, **TINY)
    assert [s.payload_kg for s in b] == [s.payload_kg for s in a]


def test_random_sample_rejects_bad_ranges():
    with pytest.raises(ValueError, match="cannot sample 'seed'"):
        random_sample(2, "pd", {"seed": (0, 5)})
    with pytest.raises(ValueError, match=r"payload_kg must be in \[0, 10\], got 12"):
        random_sample(2, "pd", {"payload_kg": (0.0, 12.0)})
    with pytest.raises(ValueError, match="lo <= hi"):
        random_sample(2, "pd", {"payload_kg": (5.0, 1.0)})
    with pytest.raises(ValueError, match="unknown fixed field"):
        random_sample(2, "pd", {}, payload=3.0)


# --------------------------------------------------------------------------------------------
# heat maps


def synthetic_rows() -> list[dict]:
    rows = []
    for ctrl in ("pd", "pid"):
        for m in (0.0, 5.0, 10.0):
            for d in (0.0, 0.1):
                for e in (-0.1, 0.1):
                    value = m + 100 * d + e + (1000 if ctrl == "pid" else 0)
                    rows.append({"controller": ctrl, "payload_kg": m, "disturbance_scale": d,
                                 "mass_error": e, "status": "ok", "rms_error_rad": value})
    return rows


def test_heatmap_pivots_two_axes_and_averages_the_others():
    xs, ys, z = heatmap(synthetic_rows(), "pd", x="payload_kg", y="disturbance_scale")
    np.testing.assert_array_equal(xs, [0.0, 5.0, 10.0])
    np.testing.assert_array_equal(ys, [0.0, 0.1])
    assert z.shape == (2, 3)
    np.testing.assert_allclose(z, [[0.0, 5.0, 10.0], [10.0, 15.0, 20.0]])  # e averages out


def test_heatmap_of_a_sweep_csv_marks_missing_cells_nan(tmp_path):
    path = tmp_path / "runs.csv"
    specs = grid("pd", payload_kg=[0.0, 6.0], disturbance_scale=[0.0, 0.1], **TINY)
    run_sweep(specs[:3], path, backend="serial", progress=False)
    xs, ys, z = heatmap(path, "pd", metric="rms_error_rad_j5")
    assert z.shape == (2, 2) and np.isnan(z[1, 1]) and np.isfinite(z[:, 0]).all()
    assert z[0, 1] > z[0, 0]  # the payload costs joint 5 accuracy


def test_heatmap_rejects_unknown_axes_and_metrics():
    rows = synthetic_rows()
    with pytest.raises(ValueError, match="x must be a spec field"):
        heatmap(rows, "pd", x="payload")
    with pytest.raises(ValueError, match="unknown metric 'rms'"):
        heatmap(rows, "pd", metric="rms")
    with pytest.raises(ValueError, match="no rows for controller 'flc'"):
        heatmap(rows, "flc")


def test_write_heatmaps_writes_one_image_per_controller(tmp_path):
    path = tmp_path / "runs.csv"
    specs = grid(["pd", "pid"], payload_kg=[0.0, 6.0], disturbance_scale=[0.0, 0.1], **TINY)
    run_sweep(specs, path, backend="serial", progress=False)
    out = sweep.write_heatmaps(path, tmp_path / "maps")
    assert [p.name for p in out] == [
        "heatmap_rms_error_rad_payload_kg_disturbance_scale_pd.png",
        "heatmap_rms_error_rad_payload_kg_disturbance_scale_pid.png"]
    assert all(p.is_file() and p.stat().st_size > 0 for p in out)
    with pytest.raises(FileExistsError):
        sweep.write_heatmaps(path, tmp_path / "maps")
    assert sweep.write_heatmaps(path, tmp_path / "maps", overwrite=True) == out
