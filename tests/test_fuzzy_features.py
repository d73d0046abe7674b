"""The compiled feature kernel (``_features.c``) against the NumPy path of ``FuzzyEngine``.

The two backends must give the same features and the same outputs bit for bit (the sign of a
zero included), for every lane count, with and without ``exact_lanes``, on random inputs and
on the inputs where the formulas change branch (set vertices, midpoints, grid points and
clip-crossings, just off them, out of range, ±0, ±inf, NaN). The closed loops built on the
engine must not depend on the backend.
"""

from __future__ import annotations

import numpy as np
import pytest

from pumactl.controllers.fuzzy import (
    DIAGONAL_RULE_TABLE,
    LABELS,
    PAPER_RULE_TABLE,
    FuzzyEngine,
)
from pumactl.controllers.fuzzy.engine import compiled_kernel_error

_rng = np.random.default_rng(7)
CUSTOM = tuple(tuple(LABELS[k] for k in row) for row in _rng.integers(0, 7, (7, 7)))
TABLES = {"paper": PAPER_RULE_TABLE, "diagonal": DIAGONAL_RULE_TABLE, "custom": CUSTOM}


@pytest.fixture(autouse=True)
def _compiled(monkeypatch):
    monkeypatch.delenv("PUMACTL_FUZZY_BACKEND", raising=False)
    error = compiled_kernel_error()
    if error:
        pytest.skip(error)


def _inputs(n: int, rng: np.random.Generator, kind: int) -> tuple[np.ndarray, np.ndarray]:
    if kind == 0:    # in and out of range
        return rng.uniform(-1.4, 1.4, n), rng.uniform(-1.4, 1.4, n)
    if kind == 1:    # set vertices and midpoints (k/6), some just off them
        e, de = rng.integers(-7, 8, n) / 6.0, rng.integers(-7, 8, n) / 6.0
        nudge = rng.choice([0.0, 0.0, 1e-16, -1e-16, 1e-12, -1e-12], n)
        return e + nudge, de - nudge
    if kind == 2:    # grid points of the 601-point universe and halfway between
        return rng.integers(-1300, 1301, n) / 1200.0, rng.integers(-1300, 1301, n) / 1200.0
    # clip levels that meet half a set (h = M/2) and equal neighbouring levels
    e = rng.choice([0.5, -0.5, 1 / 6, -1 / 6, 0.0, -0.0], n) / 3.0 + rng.choice([0, 1 / 3], n)
    return e, rng.choice([0.5 / 3, -0.5 / 3, 0.0, -0.0, 1 / 3, np.inf, -np.inf], n)


def _both(n: int, table, exact: bool, n_points: int = 601):
    return (FuzzyEngine(table, n_points, n_joints=n, exact_lanes=exact, backend="numpy"),
            FuzzyEngine(table, n_points, n_joints=n, exact_lanes=exact, backend="c"))


@pytest.mark.parametrize("name", sorted(TABLES))
@pytest.mark.parametrize(("n", "exact"), [(1, False), (6, False), (6, True), (7, False),
                                          (64, True), (64, False), (600, False)])
def test_c_backend_equals_numpy_bit_for_bit(name, n, exact):
    rng = np.random.default_rng(hash((name, n, exact)) % 2**32)
    ref, fast = _both(n, TABLES[name], exact)
    for trial in range(300 if n < 64 else 40):
        e, de = _inputs(n, rng, trial % 4)
        want = ref.evaluate(e, de).copy()
        f_want = ref._f.copy()
        got = fast.evaluate(e, de)
        assert np.array_equal(got.view(np.int64), want.view(np.int64)), (trial, e, de)
        # every feature bit for bit, the sign of a zero included
        assert np.array_equal(fast._f.view(np.int64), f_want.view(np.int64)), (trial, e, de)


@pytest.mark.parametrize("n_points", [13, 121, 1201])
def test_c_backend_equals_numpy_on_other_grids(n_points):
    rng = np.random.default_rng(n_points)
    ref, fast = _both(6, CUSTOM, False, n_points)
    for trial in range(200):
        e, de = _inputs(6, rng, trial % 4)
        assert np.array_equal(fast.evaluate(e, de), ref.evaluate(e, de), equal_nan=True)


def test_nan_lanes_are_nan_and_leave_the_other_lanes_alone():
    ref, fast = _both(6, PAPER_RULE_TABLE, False)
    e = np.array([np.nan, 0.2, 0.0, -0.7, 0.4, 1.0])
    de = np.array([0.1, 0.0, np.nan, 0.3, -0.9, np.nan])
    # the reference (NumPy) path casts a NaN lane's grid cell to an integer, which NumPy warns
    # about ("invalid value encountered in cast"); the lane is NaN all the same (asserted)
    with np.errstate(invalid="ignore"):
        got, want = fast.evaluate(e, de), ref.evaluate(e, de)
    assert np.isnan(got[[0, 2, 5]]).all() and np.isnan(want[[0, 2, 5]]).all()
    assert np.array_equal(got[[1, 3, 4]], want[[1, 3, 4]])
    assert np.isfinite(got[[1, 3, 4]]).all()


def test_kernel_reads_the_current_inputs_on_every_call():
    engine = FuzzyEngine(backend="c")
    x = np.zeros((2, 6))
    out = np.empty(6)
    run = engine.kernel(x[0], x[1], out)
    rng = np.random.default_rng(3)
    for _ in range(20):
        x[...] = rng.uniform(-1.2, 1.2, (2, 6))
        run()
        assert np.array_equal(out, FuzzyEngine(backend="numpy").evaluate(x[0], x[1]))


@pytest.mark.parametrize("backend", ["c", "numpy"])
def test_kernel_rejects_bad_buffers_naming_them(backend):
    engine = FuzzyEngine(backend=backend)
    good = np.zeros(6)
    with pytest.raises(ValueError, match=r"x_e must be a C-contiguous float64 array"):
        engine.kernel(np.zeros(12)[::2], good, np.empty(6))
    with pytest.raises(ValueError, match=r"x_de must .* shape \(6,\)"):
        engine.kernel(good, np.zeros(5), np.empty(6))
    with pytest.raises(ValueError, match=r"out must .*float64"):
        engine.kernel(good, good, np.empty(6, dtype=np.float32))
    ro = np.empty(6)
    ro.flags.writeable = False
    with pytest.raises(ValueError, match="out must be writable"):
        engine.kernel(good, good, ro)


def test_features_type_checks_its_arguments():
    from pumactl.controllers.fuzzy._features import Features

    x, f = np.zeros(6), np.zeros((51, 6))
    labels = bytes(196)
    with pytest.raises(ValueError, match="f must be float64 with 306 elements"):
        Features(x, x, np.zeros((50, 6)), labels, 100.0)
    with pytest.raises(ValueError, match="labels must be 196 bytes"):
        Features(x, x, f, bytes(10), 100.0)
    with pytest.raises(ValueError, match=r"labels\[0\] must be 0..6 or 255"):
        Features(x, x, f, bytes([9]) + bytes(195), 100.0)
    with pytest.raises(ValueError, match="m must be a positive"):
        Features(x, x, f, labels, 0.0)
    with pytest.raises(ValueError, match="x_de must be float64 with 6 elements"):
        Features(x, np.zeros(5), f, labels, 100.0)
    with pytest.raises(ValueError, match="f must be a writable"):
        ro = np.zeros((51, 6))
        ro.flags.writeable = False
        Features(x, x, ro, labels, 100.0)
    with pytest.raises(TypeError, match="takes no arguments"):
        Features(x, x, f, labels, 100.0)(1)


def test_backend_choice_and_its_errors(monkeypatch):
    assert FuzzyEngine().backend == "c"
    monkeypatch.setenv("PUMACTL_FUZZY_BACKEND", "numpy")
    assert FuzzyEngine().backend == "numpy"
    assert FuzzyEngine(backend="c").backend == "c"
    monkeypatch.setenv("PUMACTL_FUZZY_BACKEND", "fortran")
    with pytest.raises(ValueError, match="PUMACTL_FUZZY_BACKEND must be 'auto', 'c' or "
                                         "'numpy', got 'fortran'"):
        FuzzyEngine()
    monkeypatch.delenv("PUMACTL_FUZZY_BACKEND")
    with pytest.raises(ValueError, match=r"backend must be one of \['auto', 'c', 'numpy'\], "
                                         "got 'gpu'"):
        FuzzyEngine(backend="gpu")


def test_missing_compiled_kernel_falls_back_or_says_so(monkeypatch):
    import pumactl.controllers.fuzzy.engine as engine_mod

    monkeypatch.setattr(engine_mod, "compiled_kernel_error",
                        lambda: "the compiled fuzzy feature kernel is not built (test)")
    assert FuzzyEngine().backend == "numpy"
    with pytest.raises(ValueError, match="backend='c': the compiled fuzzy feature kernel "
                                         "is not built"):
        FuzzyEngine(backend="c")


@pytest.mark.parametrize("controller", ["flc", "fpid"])
def test_closed_loops_do_not_depend_on_the_backend(controller, monkeypatch):
    from pumactl.batch import run_batch
    from pumactl.simulate import simulate
    from pumactl.sweep import RunSpec

    runs, rows = {}, {}
    for backend in ("numpy", "c"):
        monkeypatch.setenv("PUMACTL_FUZZY_BACKEND", backend)
        runs[backend] = simulate(controller, "disturbance+payload", duration_s=0.5, hold_s=0.1,
                                 hardware="puma")
        specs = [RunSpec(controller, duration_s=0.3, hold_s=0.05, payload_kg=m)
                 for m in (0.0, 2.0, 6.0)]
        rows[backend] = run_batch(specs)
    for field in ("q", "qd", "tau", "tau_cmd"):
        assert np.array_equal(getattr(runs["c"], field), getattr(runs["numpy"], field)), field
    timing = {"wall_s"}
    assert [{k: v for k, v in r.items() if k not in timing} for r in rows["c"]] == \
        [{k: v for k, v in r.items() if k not in timing} for r in rows["numpy"]]
    assert all(r["status"] == "ok" for r in rows["c"])
