"""The sweep's results table as a store: every finished run is on disk before the next one
starts, the file is synced when the sweep ends, and unreadable rows are skipped loudly."""

from __future__ import annotations

import math
import os

import pytest

from pumactl import sweep
from pumactl.sim.guards import SimulationDiverged
from pumactl.sweep import COLUMNS, grid, read_results, run_sweep

TINY = {"duration_s": 0.3, "hold_s": 0.1}


def test_each_finished_row_is_on_disk_before_the_next_run_starts(tmp_path, monkeypatch):
    path = tmp_path / "runs.csv"
    seen: list[int] = []
    real = sweep.run_one

    def run_one(spec):
        # what another process (or a crash right now) would find in the file
        seen.append(len(read_results(path)) if path.exists() else 0)
        return real(spec)

    monkeypatch.setattr(sweep.backends, "run_one", run_one)
    specs = grid(["pd"], payload_kg=[0.0, 1.0, 2.0], **TINY)
    run_sweep(specs, path, backend="serial", progress=False)
    assert seen == [0, 1, 2]
    assert len(read_results(path)) == 3


def test_the_table_is_synced_with_all_its_rows_when_the_sweep_ends(tmp_path, monkeypatch):
    path = tmp_path / "runs.csv"
    real_fsync = os.fsync
    synced: list[int] = []

    def fsync(fd):
        synced.append(os.fstat(fd).st_size)
        real_fsync(fd)

    monkeypatch.setattr(os, "fsync", fsync)
    run_sweep(grid(["pd"], payload_kg=[0.0, 1.0], **TINY), path, backend="serial",
              progress=False)
    assert synced and synced[-1] == path.stat().st_size


def _table_with(tmp_path, *lines: str):
    good = tmp_path / "good.csv"
    run_sweep(grid(["pd"], payload_kg=[0.0, 1.0], **TINY), good, backend="serial",
              progress=False)
    header, *rows = good.read_text().splitlines(keepends=True)
    path = tmp_path / "edited.csv"
    path.write_text(header + "".join(rows) + "".join(lines))
    return path, rows


def test_a_row_with_an_unreadable_value_is_skipped_with_a_warning(tmp_path):
    path, rows = _table_with(tmp_path)
    fields = rows[0].rstrip("\n").split(",")
    fields[COLUMNS.index("payload_kg")] = "heavy"
    fields[COLUMNS.index("key")] = "0" * len(fields[COLUMNS.index("key")])
    path.write_text(path.read_text() + ",".join(fields) + "\n")
    with pytest.warns(RuntimeWarning, match=r"edited\.csv: skipping 1 unreadable line\(s\) "
                                            r"\(line 4: payload_kg = 'heavy' is not a number\)"):
        got = read_results(path)
    assert len(got) == 2


def test_a_row_with_the_wrong_number_of_fields_is_skipped_with_a_warning(tmp_path):
    path, _ = _table_with(tmp_path, "1,2,3\n")
    with pytest.warns(RuntimeWarning, match=r"edited\.csv: skipping 1 unreadable line\(s\) "
                                            rf"\(line 4: 3 fields, expected {len(COLUMNS)}\)"):
        assert len(read_results(path)) == 2


def test_a_repeated_key_keeps_the_first_row_and_says_so(tmp_path):
    path, rows = _table_with(tmp_path)
    fields = rows[0].rstrip("\n").split(",")
    first_wall = float(fields[COLUMNS.index("wall_s")])
    fields[COLUMNS.index("wall_s")] = repr(first_wall + 1000.0)  # a valid, different row
    path.write_text(path.read_text() + ",".join(fields) + "\n")
    key = fields[COLUMNS.index("key")]
    with pytest.warns(RuntimeWarning, match=rf"line 4: a second row for key {key} "
                                            r"\(first on line 2\)"):
        got = read_results(path)
    assert len(got) == 2 and got[0]["wall_s"] == first_wall


def test_reading_a_missing_table_names_it(tmp_path):
    with pytest.raises(FileNotFoundError, match="no sweep results at .*nothing.csv"):
        read_results(tmp_path / "nothing.csv")


def test_a_resumed_sweep_with_progress_says_how_many_runs_are_done_and_to_go(tmp_path, capsys):
    path = tmp_path / "runs.csv"
    specs = grid(["pd"], payload_kg=[0.0, 1.0, 2.0], **TINY)
    run_sweep(specs[:2], path, backend="serial", progress=False)
    capsys.readouterr()
    run_sweep(specs + specs[:1], path, backend="serial", progress=True)  # a duplicate too
    err = capsys.readouterr().err
    assert f"{path}: 2 run(s) already done, 1 to go" in err



def _same(a, b):
    """Rows equal field by field, NaN equal to NaN (a diverged row's metrics)."""
    return a.keys() == b.keys() and all(
        a[k] == b[k] or (isinstance(a[k], float) and math.isnan(a[k]) and math.isnan(b[k]))
        for k in a)


def test_a_sweep_table_reads_its_file_once_and_returns_what_a_reader_of_it_gets(
        tmp_path, monkeypatch):
    path = tmp_path / "runs.csv"
    run_sweep(grid(["pd"], payload_kg=[0.0, 1.0], **TINY), path, backend="serial",
              progress=False)  # two rows already there
    real = sweep.runs.simulate

    def simulate(controller, scen, **kwargs):  # the 3 kg run diverges: NaN metrics
        if scen.payload is not None and scen.payload.mass_kg == 3.0:
            raise SimulationDiverged("simulation diverged at t = 0.1 s:\njoint j2 non-finite")
        return real(controller, scen, **kwargs)

    monkeypatch.setattr(sweep.runs, "simulate", simulate)
    scans = []
    real_scan = sweep.store._scan
    monkeypatch.setattr(sweep.store, "_scan", lambda *a: scans.append(1) or real_scan(*a))
    second = grid(["pd"], payload_kg=[1.0, 2.0], **TINY)
    third = grid(["pd"], payload_kg=[0.0, 2.0, 3.0], **TINY)
    with sweep.SweepTable(path, backend="serial", progress=False) as table:
        got_second, got_third = table.run(second), table.run(third)
        got_second[0]["rms_error_rad"] = -1.0  # a caller's edit stays its own
        again = table.run(second)
    assert len(scans) == 1  # read once; run_sweep reads the file twice per call
    monkeypatch.setattr(sweep.store, "_scan", real_scan)
    on_disk = {r["key"]: r for r in read_results(path)}
    assert len(on_disk) == 4 and on_disk[third[2].key()]["status"] == "diverged"
    for specs, rows in ((second, again), (third, got_third)):
        assert [r["key"] for r in rows] == [s.key() for s in specs]
        assert all(_same(r, on_disk[r["key"]]) for r in rows)
    assert got_third[2]["message"] == "simulation diverged at t = 0.1 s: joint j2 non-finite"
