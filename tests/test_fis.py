"""MATLAB .fis import: the paper's controller written as a .fis file runs as the built-in FLC;
other systems run on scikit-fuzzy with MATLAB's semantics; malformed files name their line."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from pumactl.cli import main
from pumactl.controllers.fuzzy import PAPER_RULE_TABLE, FuzzyEngine, membership_functions
from pumactl.controllers.registry import make_law
from pumactl.fuzzy import FisError, load_fis
from pumactl.simulate import simulate

pytestmark = pytest.mark.filterwarnings(
    # scikit-fuzzy 0.5 calls np.maximum(a, b, out) positionally, deprecated in NumPy 2.4
    "ignore:Passing more than 2 positional arguments:DeprecationWarning"
)

PAPER_FIS = Path(__file__).parent / "data" / "paper_flc.fis"


def _inputs(n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    e = rng.uniform(-1.3, 1.3, n)  # in and out of range (out of range is clipped)
    de = rng.uniform(-1.3, 1.3, n)
    e[:6] = [0.0, 1 / 3, -2 / 3, 1.0, 0.5, -1 / 6]   # vertices and midpoints too
    de[:6] = [0.0, -1 / 3, 1 / 6, -1.0, 0.25, 2 / 3]
    return e, de


def test_the_paper_fis_reads_as_table_1_with_7_uniform_triangles_on_unit_ranges():
    fis = load_fis(PAPER_FIS)
    assert fis.rule_table() == PAPER_RULE_TABLE
    assert fis.fast_engine_error() is None
    assert fis.scales == (1.0, 1.0, 1.0)
    _, built_in = membership_functions()
    for var in (*fis.inputs, fis.output):
        arrays = fis.membership_arrays(var)
        assert list(arrays) == list(built_in)  # NB..PB in file order
        for label, arr in arrays.items():  # 15-digit vertices land exactly on grid points
            assert np.array_equal(arr, built_in[label]), (var.name, label)


def test_the_paper_fis_on_scikit_fuzzy_matches_the_built_in_flc_to_1e_12():
    # The file's rules go through the general route (scikit-fuzzy rules from the parsed
    # sets and rule lines), the built-in through the closed-form engine of Table 1.
    fis = load_fis(PAPER_FIS)
    e, de = _inputs(80)
    built_in = FuzzyEngine(PAPER_RULE_TABLE, n_joints=80).evaluate(e, de)
    from_file = fis.engine("skfuzzy", n_joints=80).evaluate(e, de)
    assert np.max(np.abs(from_file - built_in)) <= 1e-12
    assert np.max(np.abs(fis.engine("fast", n_joints=80).evaluate(e, de) - built_in)) <= 1e-12


def test_flc_from_the_paper_fis_runs_the_built_in_flc_closed_loop():
    kw = {"scenario": "disturbance+payload", "duration_s": 0.6, "hold_s": 0.1}
    built_in = simulate("flc", **kw)
    law = make_law("flc", fis=str(PAPER_FIS), kp=100.0, kv=20.0)
    from_file = simulate(law, **kw)
    assert np.max(np.abs(from_file.q - built_in.q)) <= 1e-12
    assert np.max(np.abs(from_file.tau - built_in.tau)) <= 1e-9
    assert law.params()["fis"] == str(PAPER_FIS.resolve())


def test_fis_law_params_rebuild_it_and_the_file_ranges_are_the_default_scalings(tmp_path):
    text = PAPER_FIS.read_text()
    for name, half in (("e", 0.5), ("de", 4.0), ("u", 60.0)):
        text = text.replace(f"Name='{name}'\nRange=[-1 1]",
                            f"Name='{name}'\nRange=[-{half} {half}]")
    path = tmp_path / "scaled.fis"
    # the sets scale with the range: rewrite every vertex in physical units
    lines = []
    half = 1.0
    for line in text.splitlines():
        if line.startswith("Range="):
            half = float(line.split()[1].rstrip("]"))
        if line.startswith("MF"):
            head, _, params = line.partition(",[")
            values = [float(v) * half for v in params.rstrip("]").split()]
            line = head + ",[" + " ".join(f"{v:.15g}" for v in values) + "]"
        lines.append(line)
    path.write_text("\n".join(lines) + "\n")
    law = make_law("flc", fis=str(path))
    assert law.e_scale.tolist() == [0.5] * 6
    assert law.de_scale.tolist() == [4.0] * 6
    assert law.u_scale.tolist() == [60.0] * 6
    assert law.rule_table == PAPER_RULE_TABLE
    again = make_law("flc", **law.params())
    e, de = _inputs(6, seed=3)
    out1, out2 = np.empty(6), np.empty(6)
    law.compute(e * 0.5, de * 4.0, 0.001, out1)
    again.compute(e * 0.5, de * 4.0, 0.001, out2)
    assert np.array_equal(out1, out2)
    # the law on physical units equals the unit-range system scaled: u = S_u·f(e/S_e, ė/S_de)
    ref = FuzzyEngine(PAPER_RULE_TABLE).evaluate(e, de) * 60.0
    assert np.max(np.abs(out1 - ref)) <= 1e-12


# ------------------------------------------------------------------ a non-paper system

GENERAL_FIS = """\
[System]
Name='general'
Type='mamdani'
NumInputs=2
NumOutputs=1
NumRules=4
AndMethod='prod'
OrMethod='probor'
ImpMethod='min'
AggMethod='max'
DefuzzMethod='{defuzz}'

[Input1]
Name='err'
Range=[-2 2]
NumMFs=3
MF1='N':'gaussmf',[0.6 -1.2]
MF2='Z':'gbellmf',[0.7 2 0.1]
MF3='P':'trapmf',[0.2 0.9 1.5 2]

[Input2]
Name='rate'
Range=[-5 5]
NumMFs=2
MF1='N':'trimf',[-5 -2 1]
MF2='P':'gaussmf',[2 1.5]

[Output1]
Name='out'
Range=[-10 10]
NumMFs=3
MF1='lo':'trimf',[-10 -6 1]
MF2='mid':'gaussmf',[1.5 0.5]
MF3='hi':'trapmf',[0 4 7 10]

[Rules]
1 1, 1 (1) : 1
2 -2, 2 (0.6) : 1
3 2, 3 (1) : 2
0 -1, 2 (0.8) : 1
"""


def _mf(kind: str, p: list[float], x: np.ndarray) -> np.ndarray:
    """MATLAB's definitions, written out independently of the module under test."""
    if kind == "trimf":
        a, b, c = p
        return np.maximum(np.minimum((x - a) / (b - a), (c - x) / (c - b)), 0.0)
    if kind == "trapmf":
        a, b, c, d = p
        return np.clip(np.minimum((x - a) / (b - a), (d - x) / (d - c)), 0.0, 1.0)
    if kind == "gaussmf":
        s, c = p
        return np.exp(-((x - c) ** 2) / (2 * s * s))
    a, b, c = p
    return 1.0 / (1.0 + np.abs((x - c) / a) ** (2 * b))


def _dense_mamdani(e: float, de: float, defuzz: str) -> float:
    """The general system evaluated directly (analytic sets at the crisp inputs, prod AND,
    probor OR, NOT = 1 − μ, weights, min implication, max aggregation) on a dense output grid."""
    mu_e = {"N": _mf("gaussmf", [0.6, -1.2], e), "Z": _mf("gbellmf", [0.7, 2, 0.1], e),
            "P": _mf("trapmf", [0.2, 0.9, 1.5, 2], e)}
    mu_d = {"N": _mf("trimf", [-5, -2, 1], de), "P": _mf("gaussmf", [2, 1.5], de)}
    w = {"lo": mu_e["N"] * mu_d["N"],
         "mid": max(0.6 * mu_e["Z"] * (1 - mu_d["P"]), 0.8 * (1 - mu_d["N"])),
         "hi": mu_e["P"] + mu_d["P"] - mu_e["P"] * mu_d["P"]}
    x = np.linspace(-10, 10, 400_001)
    agg = np.maximum.reduce([
        np.minimum(w["lo"], _mf("trimf", [-10, -6, 1], x)),
        np.minimum(w["mid"], _mf("gaussmf", [1.5, 0.5], x)),
        np.minimum(w["hi"], _mf("trapmf", [0, 4, 7, 10], x))])
    if defuzz == "centroid":
        return float(np.trapezoid(agg * x, x) / np.trapezoid(agg, x))
    if defuzz == "bisector":
        cum = np.concatenate([[0.0], np.cumsum((agg[1:] + agg[:-1]) / 2 * np.diff(x))])
        return float(np.interp(cum[-1] / 2, cum, x))
    top = x[agg >= agg.max() - 1e-12]
    return float(top.mean())


@pytest.mark.parametrize("defuzz", ["centroid", "bisector"])
def test_a_general_fis_on_scikit_fuzzy_follows_matlab_semantics(tmp_path, defuzz):
    path = tmp_path / "general.fis"
    path.write_text(GENERAL_FIS.format(defuzz=defuzz))
    fis = load_fis(path)
    assert fis.scales == (2.0, 5.0, 10.0)
    assert "AndMethod='prod'" in fis.fast_engine_error()
    law = make_law("flc", fis=str(path), engine="skfuzzy")
    points = [(-1.1, -2.3), (0.15, 0.4), (1.2, 2.0), (0.4, -3.9), (-0.3, 4.4), (1.9, -0.7)]
    e = np.array([p[0] for p in points])
    de = np.array([p[1] for p in points])
    out = np.empty(6)
    law.compute(e, de, 0.001, out)
    want = np.array([_dense_mamdani(a, b, defuzz) for a, b in points])
    # scikit-fuzzy samples the sets on a 601-point grid (inputs by interpolation): measured
    # 5e-5. Each semantic rule matters at these points: measured, NOT read as the plain set
    # moves the result by 1.3 (centroid) / 2.4 (bisector), weights ignored by 0.33 / 0.59,
    # AND = min instead of prod by 0.50 / 0.24, OR = max instead of probor by 0.12 / 0.17.
    assert np.max(np.abs(out - want)) < 1e-3, (out, want)


# ------------------------------------------------------------------ malformed files

def _paper_lines() -> list[str]:
    return PAPER_FIS.read_text().splitlines()


def _line_of(lines: list[str], prefix: str, nth: int = 0) -> int:
    hits = [i for i, line in enumerate(lines) if line.startswith(prefix)]
    return hits[nth] + 1


MALFORMED = [
    # (what to change: (line prefix, occurrence, new text or None to delete), message part)
    (("Type=", 0, "Type='sugeno'"), "Type='sugeno' is not supported"),
    (("ImpMethod=", 0, "ImpMethod='prod'"), "ImpMethod='prod' is not supported"),
    (("AggMethod=", 0, "AggMethod='sum'"), "AggMethod='sum' is not supported"),
    (("DefuzzMethod=", 0, "DefuzzMethod='wtaver'"), "DefuzzMethod='wtaver'"),
    (("NumInputs=", 0, "NumInputs=3"), "the FLC takes 2 inputs"),
    (("Range=", 1, "Range=[-1 2]"), "is not symmetric"),
    (("Range=", 0, "Range=[1]"), "Range must be two numbers"),
    (("NumMFs=", 2, "NumMFs=6"), "NumMFs=6 but 7 MF lines follow"),
    (("MF3=", 0, "MF3='NS':'sigmf',[1 0]"), "type 'sigmf' is not supported"),
    (("MF2=", 1, "MF2='NM':'trimf',[-1 -0.5]"), "trimf takes 3 parameters, got 2"),
    (("MF4=", 0, "MF4='ZE':'trimf',[0.3 0 -0.3]"), "must be non-decreasing"),
    (("MF5=", 2, "MF5='PS':'trimf',[0 0.3 x]"), "is not a list of numbers"),
    (("MF6=", 0, "MF6='PS':'trimf',[0.3 0.6 1]"), "the set name 'PS' is used twice"),
    (("MF1=", 0, "MF1 = NB trimf -1 -1 -0.6"), "is not an MF line"),
    (("1 1,", 0, "1 8, 1 (1) : 1"), "has 7 sets, the rule names set 8"),
    (("1 2,", 0, "1 2, 1 (1.5) : 1"), "the weight must be one number in [0, 1]"),
    (("1 3,", 0, "1 3, 1 (1) : 3"), "the connection must be 1 (AND) or 2 (OR)"),
    (("1 4,", 0, "1 4 -> 1"), "is not a rule line"),
    (("1 5,", 0, "1 5, -1 (1) : 1"), "the output set must be 1..7"),
    (("1 6,", 0, None), "NumRules=49 but [Rules]"),
    (("Version=", 0, "Version"), "is not a key=value line"),
    (("[Input2]", 0, "[Input7]"), "section [Input7] does not match"),
    (("[Rules]", 0, "[Rulez]"), "unknown section '[Rulez]'"),
]


@pytest.mark.parametrize(("change", "message"), MALFORMED, ids=[m for _, m in MALFORMED])
def test_a_malformed_fis_raises_naming_its_line(tmp_path, change, message):
    prefix, nth, new = change
    lines = _paper_lines()
    where = _line_of(lines, prefix, nth)
    if new is None:
        del lines[where - 1]
    else:
        lines[where - 1] = new
    if prefix == "1 6,":  # a deleted rule is blamed on NumRules
        where = _line_of(lines, "NumRules=")
    path = tmp_path / "bad.fis"
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(FisError) as info:
        load_fis(path)
    text = str(info.value)
    assert message in text
    assert text.startswith(f"{path}:{where}: "), text


def test_missing_section_and_unreadable_file_are_named(tmp_path):
    lines = [ln for ln in _paper_lines()]
    cut = _line_of(lines, "[Rules]") - 1
    path = tmp_path / "norules.fis"
    path.write_text("\n".join(lines[:cut]) + "\n")
    with pytest.raises(FisError, match=r"norules\.fis: no \[Rules\] section"):
        load_fis(path)
    with pytest.raises(FisError, match="cannot read the .fis file"):
        load_fis(tmp_path / "absent.fis")


def test_cli_fis_option_runs_and_a_bad_file_is_a_one_line_usage_error(tmp_path, capsys):
    code = main(["simulate", "--controller", "flc", "--fis", str(PAPER_FIS), "--kp", "100",
                 "--kv", "20", "--duration", "0.2", "--hold", "0", "--json"])
    out = capsys.readouterr().out
    assert code == 0
    assert json.loads(out)["params"]["fis"] == str(PAPER_FIS.resolve())
    bad = tmp_path / "bad.fis"
    bad.write_text(PAPER_FIS.read_text().replace("ImpMethod='min'", "ImpMethod='prod'"))
    code = main(["simulate", "--controller", "flc", "--fis", str(bad)])
    err = capsys.readouterr().err
    assert code in (1, 2)
    assert len(err.strip().splitlines()) == 1, err
    assert f"bad.fis:{_line_of(bad.read_text().splitlines(), 'ImpMethod=')}:" in err
    assert "Traceback" not in err
    code = main(["simulate", "--controller", "pd", "--fis", str(PAPER_FIS)])
    assert code == 2
    assert "--fis applies to controllers with a 'fis' parameter" in capsys.readouterr().err


def test_probor_is_a_plus_b_minus_ab():
    from pumactl.controllers.fuzzy.fis import probor

    assert math.isclose(float(probor(0.3, 0.5)), 0.65)


GAP_FIS = """\
[System]
Name='gap'
Type='mamdani'
NumInputs=2
NumOutputs=1
NumRules=3
AndMethod='min'
OrMethod='max'
ImpMethod='min'
AggMethod='max'
DefuzzMethod='{defuzz}'

[Input1]
Name='e'
Range=[-1 1]
NumMFs=2
MF1='N':'trapmf',[-1 -1 -0.2 0.4]
MF2='P':'trimf',[-0.4 1 1]

[Input2]
Name='de'
Range=[-1 1]
NumMFs=2
MF1='N':'gaussmf',[0.5 -1]
MF2='P':'gbellmf',[0.6 1.5 1]

[Output1]
Name='u'
Range=[-1 1]
NumMFs=3
MF1='far_left':'trimf',[-1 -0.8 -0.55]
MF2='far_right':'trapmf',[0.5 0.7 0.8 1]
MF3='unused':'trimf',[-0.1 0 0.1]

[Rules]
1 0, 1 (1) : 1
2 2, 2 (0.7) : 2
-1 1, 2 (0.5) : 1
"""


@pytest.mark.parametrize("defuzz", ["centroid", "bisector", "mom", "som", "lom"])
@pytest.mark.parametrize("system", ["general", "gap"])
def test_the_fast_engine_of_any_fis_matches_scikit_fuzzy_to_1e_12(tmp_path, system, defuzz):
    # "gap": two output sets far apart, so the aggregate has a zero-height stretch between
    # them (scikit-fuzzy's bisector reads its running area there as 0; the engine copies it)
    path = tmp_path / f"{system}.fis"
    path.write_text((GENERAL_FIS if system == "general" else GAP_FIS).format(defuzz=defuzz))
    fis = load_fis(path)
    e, de = _inputs(60, seed=5)
    fast = fis.engine("fast", n_joints=60)
    assert type(fast).__name__ == "FisEngine"
    got = fast.evaluate(e, de)
    want = fis.engine("skfuzzy", n_joints=60).evaluate(e, de)
    assert np.max(np.abs(got - want)) <= 1e-12, np.max(np.abs(got - want))
    assert np.ptp(want) > 0.1


def test_a_general_fis_runs_closed_loop_on_its_fast_engine(tmp_path):
    path = tmp_path / "general.fis"
    path.write_text(GENERAL_FIS.format(defuzz="centroid"))
    law = make_law("flc", fis=str(path))
    assert law.engine.name == "fast" and law.batch_key() is None
    r = simulate(law, "disturbance", duration_s=0.2, hold_s=0.0)
    assert np.all(np.isfinite(r.tau))
    assert make_law("flc", **law.params()).params() == law.params()


def test_a_fis_with_no_rule_at_zero_error_is_refused_when_the_law_is_built(tmp_path):
    text = PAPER_FIS.read_text()
    head, _, _ = text.partition("[Rules]")
    rules = [f"7 {j}, 7 (1) : 1" for j in range(1, 8)]  # only e = PB
    path = tmp_path / "pb_only.fis"
    path.write_text(head.replace("NumRules=49", "NumRules=7") + "[Rules]\n"
                    + "\n".join(rules) + "\n")
    with pytest.raises(ValueError, match="no output at zero error"):
        make_law("flc", fis=str(path))
