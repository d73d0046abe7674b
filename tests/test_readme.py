"""README.md and the docs/ pages it links, held to the code: the CLI synopsis, the exit
statuses and the numbers they quote.

Numbers the README and the docs pages quote from a run are either recomputed here (the results
table, the verdict's figures, the model card; in docs/controllers.md the FLC sensitivity table,
gains and poles; in docs/speed.md the perf targets) or named with the command that produces
them next to them (timings, sweep throughput: those depend on the machine and are never
checked in a test). Every docs page the README links exists and links back.
"""

from __future__ import annotations

import importlib.util
import math
import re
from pathlib import Path

import numpy as np
import pytest

from pumactl import perf
from pumactl.controllers import fuzzy
from pumactl.matrix import rows_to_markdown
from pumactl.scenarios import PAPER_SCENARIOS
from pumactl.simulate import simulate

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text(encoding="utf-8")
CONTROLLERS_DOC = (ROOT / "docs" / "controllers.md").read_text(encoding="utf-8")
SPEED_DOC = (ROOT / "docs" / "speed.md").read_text(encoding="utf-8")
CLI_DOC = (ROOT / "docs" / "cli.md").read_text(encoding="utf-8")
"""The README's "The `pumactl` command" in full: the synopsis, exit statuses, --json keys."""
MODEL_DOC = (ROOT / "docs" / "model.md").read_text(encoding="utf-8")
"""The README's model card in full."""
DEG = 180.0 / math.pi


def _script(name: str):
    spec = importlib.util.spec_from_file_location(name, ROOT / "scripts" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_cli_synopsis_is_the_one_generated_from_the_parser():
    update = _script("update_readme")
    assert update.current(CLI_DOC) == update.block(update.synopsis()), (
        "docs/cli.md's CLI synopsis is out of date: run "
        "`.venv/bin/python scripts/update_readme.py`")


def test_synopsis_names_every_option_of_every_command():
    from pumactl.cli import build_parser

    update = _script("update_readme")
    text = update.current(CLI_DOC)
    for name, sub in update._subcommands(build_parser()).items():
        assert f"pumactl {name}" in text
        entry = text.split(f"pumactl {name}", 1)[1].split("\npumactl ", 1)[0]
        for action in sub._actions:
            for flag in action.option_strings:
                if flag.startswith("--") and flag != "--help":
                    assert re.search(rf"\[?{re.escape(flag)}\b", entry), (name, flag)


def test_exit_statuses_are_listed_including_130():
    section = CLI_DOC
    sentence = section.split("Exit status:", 1)[1].split("Output files", 1)[0]
    for code, what in (("0", "success"), ("2", "bad usage"), ("1", "a failed run"),
                       ("130", "interrupted")):
        assert f"{code} {what}" in sentence, code
    from pumactl import cli

    assert (cli.EXIT_OK, cli.EXIT_USAGE, cli.EXIT_FAILED) == (0, 2, 1)


@pytest.fixture(scope="module")
def paper_rows() -> list[dict]:
    """The README's results: 3 controllers × 4 scenarios, 5 s move + 1 s hold at 1 kHz."""
    return [simulate(c, s, duration_s=5.0, hold_s=1.0).report()
            for s in PAPER_SCENARIOS for c in ("pd", "pid", "flc")]


def test_results_table_is_what_reproduce_computes(paper_rows):
    table = rows_to_markdown(paper_rows)
    assert table in README, "README's results table differs from `pumactl reproduce`'s"


def _rms(rows, c, s):
    r = next(r for r in rows if r["controller"] == c and r["scenario"] == s)
    return r["overall"]["rms_error_rad"] * DEG


def test_verdict_paragraph_quotes_the_computed_numbers(paper_rows):
    text = " ".join(README.split("**Verdict:", 1)[1].split("![", 1)[0].split())
    f, pd, pid = (_rms(paper_rows, c, "disturbance") for c in ("flc", "pd", "pid"))
    assert (f"FLC's RMS error ({f:.2f}°) is slightly worse than PD-CTC's ({pd:.2f}°) and "
            f"{f / pid:.0f}× PID-CTC's ({pid:.2f}°)") in text
    f, pd, pid = (_rms(paper_rows, c, "payload") for c in ("flc", "pd", "pid"))
    assert f"under the load it is {f:.2g}° against {pd:.2g}° and {pid:.2g}°" in text
    from pumactl.reproduce import _large_error_gain_ratio

    assert f"is {_large_error_gain_ratio():.2f}·Kp" in text
    nominal = max(_rms(paper_rows, c, "nominal") for c in ("pd", "pid", "flc"))
    assert f"all three track within {nominal:.2g}° RMS" in text
    assert "the paper's claim does not hold" in README.split("**Verdict:", 1)[1][:80]


def test_flc_error_universe_sensitivity_table():
    section = CONTROLLERS_DOC.split("**FLC error-universe sensitivity**", 1)[1] \
        .split("\n\n", 2)[1]
    lines = section.strip().splitlines()
    scales = [float(x.split()[0]) for x in lines[0].split("|")[2:-1]]
    assert scales == [0.1, 0.25, 0.5, 1.0, 2.0]
    for line in lines[2:]:
        cells = [c.strip() for c in line.strip("|").split("|")]
        scenario, quoted = cells[0], [float(c.split()[0]) for c in cells[1:]]
        runs = [simulate("flc", scenario, gains={"e_scale": s}) for s in scales]
        got = [r.metrics()["overall"]["rms_error_rad"] * DEG for r in runs]
        assert [float(f"{g:.2g}") for g in got] == quoted, (scenario, got)
        if scenario == "payload":
            fall = np.max(np.abs(runs[0].e[:, 4])) * DEG
            assert f"joint 5's error reaches {fall:.0f}°" in cells[1]


def test_flc_scalings_and_slopes_quoted_in_the_controller_table():
    law = fuzzy.FuzzyLaw.matching_pd()
    p = law.params()
    row = next(line for line in CONTROLLERS_DOC.splitlines()
               if line.startswith("| `flc` | FLC:"))
    assert f"S_e = {p['e_scale'][0]:g} rad" in row
    assert f"S_Δe = {p['de_scale'][0]:g} rad/s" in row
    assert f"S_u = {p['u_scale'][0]:.2f} rad/s²" in row
    fx, fy = fuzzy.surface_slopes(fuzzy.FuzzyEngine())
    assert f"f_x = f_y = {fx:.5f}" in row and f"{fy:.5f}" == f"{fx:.5f}"
    kp, kv = law.small_signal_gains()
    assert f"∂u/∂e = {float(np.mean(kp)):.3f} s⁻²" in row
    assert f"∂u/∂ė = {float(np.mean(kv)):.3f} s⁻¹" in row


def test_pid_poles_quoted_in_the_controller_table():
    from pumactl.controllers.linear import DEFAULT_KI, DEFAULT_KP, DEFAULT_KV

    poles = np.roots([1.0, DEFAULT_KV, DEFAULT_KP, DEFAULT_KI])
    real = min(poles, key=lambda z: abs(z.imag))
    pair = max(poles, key=lambda z: z.imag)
    zeta = -pair.real / abs(pair)
    row = next(line for line in CONTROLLERS_DOC.splitlines()
               if line.startswith("| `pid` | PID-CTC:"))
    assert (f"closed-loop poles −{-real.real:.1f} and −{-pair.real:.2f} ± {pair.imag:.2f}j "
            f"rad/s (ζ = {zeta:.2f})") in row


def test_disturbance_vector_quoted_in_the_model_card():
    from pumactl import dynamics

    ours = dynamics.paper_disturbance()
    quoted = "[" + ", ".join(f"{x:.4f}".replace("-", "−") for x in ours) + "]"
    assert quoted in " ".join(MODEL_DOC.split())


def test_perf_targets_quoted_in_the_readme_are_the_code_s():
    # the targets block of the perf table quoted in the README (its heading line starts with
    # "targets" and ends with ":"; format_table writes it so)
    head = next(line for line in SPEED_DOC.splitlines()
                if line.startswith("targets") and line.endswith(":"))
    block = SPEED_DOC.split(f"\n{head}\n", 1)[1].split("\n\n", 1)[0]
    quoted = {}
    for line in block.splitlines():
        name, _, op, limit, *_ = line.split()
        quoted[name] = (op, float(limit))
    assert quoted == {name: (op, limit) for name, _, op, limit in perf.TARGETS}


def _model_card_row(name: str) -> str:
    return next(line for line in MODEL_DOC.splitlines() if line.startswith(f"| {name} |"))


def _num(x: float) -> str:
    return f"{x:g}".replace("-", "−")


def test_model_card_quotes_the_parameter_table():
    from pumactl import params

    kin = _model_card_row("kinematics")
    assert "`a_{i−1}` = " + ", ".join(_num(x) for x in params.A_PREV_M) + " m" in kin
    assert "`d_i` = " + ", ".join(_num(x) for x in params.D_M) + " m" in kin
    masses = _model_card_row("masses, COMs, inertias")
    assert "link masses " + ", ".join(_num(x) for x in params.MASS_KG) + " kg" in masses
    arm = _model_card_row("armature")
    assert "Jm = " + ", ".join(f"{x * 1e6:.0f}" for x in params.JM_KGM2) in arm
    assert "G = " + ", ".join(_num(float(f"{g:.4g}")) for g in params.GEAR_RATIO) in arm


def test_combined_payload_numbers_in_the_model_card():
    from pumactl import params

    m6, z6 = params.MASS_KG[5], params.COM_M[5][2]
    mass = m6 + params.PAYLOAD_MASS_KG
    z = (m6 * z6 + params.PAYLOAD_MASS_KG * params.PAYLOAD_POS_M[2]) / mass
    text = " ".join(MODEL_DOC.split())
    assert f"(`combine`: {mass:.2f} kg with the COM at z = {z:.6f} m)" in text
    assert f"The difference is {m6:.2f} kg at the flange." in text


def test_friction_constant_b_in_the_model_card():
    from pumactl.model import load_model

    m = load_model(scene=False, friction=True)
    dmax, timeconst = m.dof_solimp[0][1], m.dof_solref[0][0]
    b = 2.0 / (dmax * timeconst)
    assert f"`b = 2/(dmax·timeconst) = {b:.1f} s⁻¹`" in MODEL_DOC


def test_the_readme_is_short_and_says_how_long_reproduce_takes():
    """The README stays within 450 lines (maintainers' material lives in docs/), and its quick
    start gives reproduce's time with where it was measured."""
    assert len(README.splitlines()) <= 450
    quick = README.split("## Quick start", 1)[1].split("\n## ", 1)[0]
    said = " ".join(quick.split())
    assert re.search(r"`reproduce` takes \*\*[\d.]+ s of CPU time\*\*: \*\*\d+ min \d+ s\*\* "
                     r"wall", said), said
    assert "[docs/speed.md](docs/speed.md)" in quick and "5 min 52 s" in SPEED_DOC


def test_every_docs_page_the_readme_links_exists_and_links_back():
    pages = sorted(set(re.findall(r"\]\((docs/[\w.-]+\.md)\)", README)))
    assert len(pages) >= 7, pages
    for page in pages:
        text = (ROOT / page).read_text(encoding="utf-8")
        assert text.startswith("# "), page
        if page != "docs/mutation-report.md":  # written by scripts/mutation.py
            assert "](../README.md)" in text, page
        for target in re.findall(r"\]\(([^)#\s]+)(?:#[^)]*)?\)", text):  # relative links
            if "://" not in target:
                assert (ROOT / "docs" / target).exists(), (page, target)
