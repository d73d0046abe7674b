"""``pumactl ik`` and ``pumactl fk`` in fresh processes, held to the Robotics Toolbox's
``ikine_a`` / ``fkine`` (``tests/data/ik_branches_reference.json``,
``tests/data/kinematics_reference.json``)."""

from __future__ import annotations

import functools
import json
import math
from pathlib import Path

import numpy as np
import pytest
from conftest import fresh_cli

from pumactl import kinematics as kin
from pumactl.model import pose

ROOT = Path(__file__).resolve().parents[1]
DATA = Path(__file__).parent / "data"
IK_REF = json.loads((DATA / "ik_branches_reference.json").read_text())["cases"]
FK_REF = json.loads((DATA / "kinematics_reference.json").read_text())
cli = functools.partial(fresh_cli, timeout=120)


def _deg(q) -> str:
    return ",".join(repr(math.degrees(float(v))) for v in q)


def _wrapped(a, b) -> float:
    d = np.asarray(a) - np.asarray(b)
    return float(np.abs(np.remainder(d + np.pi, 2 * np.pi) - np.pi).max())


@pytest.mark.parametrize("name", ["q0", "qf", "qr"])
def test_fk_prints_the_toolbox_fkine_pose(name):
    ref = FK_REF[name]
    p = cli("fk", _deg(ref["q"]), "--json")
    assert p.returncode == 0, p.stderr
    rep = json.loads(p.stdout)
    np.testing.assert_allclose(rep["matrix_m"], ref["fkine_ee"], rtol=0, atol=1e-12)
    np.testing.assert_allclose(rep["q_rad"], ref["q"], rtol=0, atol=1e-15)
    xyz, rpy = kin.xyz_rpy(np.array(ref["fkine_ee"]))
    np.testing.assert_allclose(rep["xyz_mm"], xyz * 1e3, rtol=0, atol=1e-9)
    np.testing.assert_allclose(rep["rpy_deg"], np.degrees(rpy), rtol=0, atol=1e-9)


def test_fk_of_a_named_pose_with_a_tool_point_and_its_table():
    p = cli("fk", "qn", "--tool", "0,0,100", "--json")
    assert p.returncode == 0, p.stderr
    rep = json.loads(p.stdout)
    np.testing.assert_allclose(rep["matrix_m"], kin.fkine(pose("qn"), (0, 0, 0.1)),
                               rtol=0, atol=1e-15)
    assert rep["branch"] == kin.branch_of(pose("qn"))
    text = cli("fk", "qn").stdout
    assert f"(branch {rep['branch']})" in text and len(text.splitlines()) == 6


@pytest.mark.parametrize("case", [0, 5, 11])
def test_ik_prints_every_branch_of_the_toolbox_ikine_a(case):
    c = IK_REF[case]
    xyz, rpy = kin.xyz_rpy(np.array(c["pose"]))
    arg = ",".join(repr(float(v)) for v in [*(xyz * 1e3), *np.degrees(rpy)])
    p = cli("ik", arg, "--json")
    assert p.returncode == 0, p.stderr
    rep = json.loads(p.stdout)
    assert list(rep["branches"]) == list(kin.BRANCHES)
    for name, q in c["branches"].items():
        got = rep["branches"][name]
        assert _wrapped(got["q_rad"], q) < 1e-9, name
        np.testing.assert_allclose(got["q_deg"], np.degrees(got["q_rad"]), rtol=1e-15)
        inside = bool(kin.within_limits(got["q_rad"]).all())
        assert got["within_limits"] is inside
        np.testing.assert_allclose(kin.fkine(got["q_rad"]), c["pose"], rtol=0, atol=1e-9)


def test_ik_one_branch_with_a_tool_point_and_its_table():
    q = pose("qn")
    target = kin.fkine(q, (0, 0, 0.1))
    xyz, rpy = kin.xyz_rpy(target)
    arg = ",".join(repr(float(v)) for v in [*(xyz * 1e3), *np.degrees(rpy)])
    branch = kin.branch_of(q)
    p = cli("ik", arg, "--tool", "0,0,100", "--branch", branch, "--json")
    assert p.returncode == 0, p.stderr
    rep = json.loads(p.stdout)
    assert list(rep["branches"]) == [branch]
    assert _wrapped(rep["branches"][branch]["q_rad"], q) < 1e-9
    table = cli("ik", "q=" + _deg(q)).stdout.splitlines()
    assert table[0].startswith("pose: x, y, z = ") and len(table) == 2 + 8
    assert [row.split()[0] for row in table[2:]] == list(kin.BRANCHES)


@pytest.mark.parametrize(("argv", "match"), [
    (["ik", "2500,0,0,0,0,0"], "is out of reach"),
    (["ik", "500,0,0", "--branch", "xyz"], "branch must name the arm"),
    (["ik", "1,2"], "expected X,Y,Z [mm]"),
    (["fk", "1,2,3"], "expected 6 finite comma-separated angles"),
])
def test_bad_ik_and_fk_input_is_one_line_and_exit_2(argv, match):
    p = cli(*argv)
    assert p.returncode == 2 and match in p.stderr, p.stderr
    assert "Traceback" not in p.stderr and len(p.stderr.strip().splitlines()) == 1
