"""The HTML report: building blocks, self-containment, and the page as a real browser shows it.

The browser test opens the ``index.html`` of a short ``reproduce`` in Debian's headless
Chromium (driven by selenium and Debian's chromium-driver; nothing is downloaded): every image
loads, the video reaches ``readyState >= 2``, the console has no errors, and a full-page
screenshot is kept in ``test-artifacts/report.png``. With ``CI=true`` a missing browser fails
the test; elsewhere it skips, saying what to install.
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest
from conftest import run_cli
from conftest import wait_for as _wait

from pumactl import report_html

ROOT = Path(__file__).resolve().parents[1]
ARTIFACTS = Path(os.environ.get("PUMACTL_TEST_ARTIFACTS", ROOT / "test-artifacts"))
# ------------------------------------------------------------------ building blocks


def test_markdown_table_becomes_an_html_table_with_inline_markup() -> None:
    md = "| a | b [deg] |\n|---|---|\n| **x** | `1.5` |\n| y<z | [f](f.csv) |\n"
    out = report_html.markdown_table(md)
    assert out.count("<tr>") == 3 and "<th>b [deg]</th>" in out
    assert "<strong>x</strong>" in out and "<code>1.5</code>" in out
    assert "y&lt;z" in out and '<a href="f.csv">f</a>' in out
    with pytest.raises(ValueError, match="md must be a Markdown table"):
        report_html.markdown_table("no table here")


def test_code_spans_are_not_parsed_for_bold_or_links() -> None:
    out = report_html.paragraph("`**a** [b](c)` and **d**")
    assert "<code>**a** [b](c)</code>" in out and "<strong>d</strong>" in out


@pytest.mark.parametrize("ref", ["https://cdn.example/x.png", "/etc/passwd", "../up.png",
                                 "file:///tmp/x.png", "//host/x.png", "sub/../../x.png"])
def test_a_reference_outside_the_folder_or_to_the_network_is_refused(tmp_path, ref) -> None:
    section = report_html.Section("S", report_html.figure(ref))
    with pytest.raises(ValueError, match="report reference"):
        report_html.write_report(tmp_path, "T", [section], info={})
    assert not (tmp_path / "index.html").exists()


def test_a_reference_to_a_missing_file_is_refused(tmp_path) -> None:
    with pytest.raises(ValueError, match="names no file"):
        report_html.write_report(tmp_path, "T", [report_html.Section(
            "S", report_html.video("clip.mp4"))], info={})


def test_page_has_sections_navigation_and_provenance(tmp_path) -> None:
    (tmp_path / "a.png").write_bytes(b"\x89PNG")
    path = report_html.write_report(tmp_path, "Title <1>", [
        report_html.Section("First part", report_html.figure("a.png", "cap"))],
        lead="**lead**", info={"command": "pumactl x", "git commit": "abc"})
    page = path.read_text()
    assert page.startswith("<!DOCTYPE html>") and "Title &lt;1&gt;" in page
    assert '<a href="#first-part">' in page and 'id="provenance"' in page
    assert "<dd>pumactl x</dd>" in page and "<script" not in page


def test_provenance_names_versions_machine_and_command() -> None:
    info = report_html.provenance(["/x/bin/pumactl", "reproduce", "--out", "a b"])
    assert info["command"] == "pumactl reproduce --out 'a b'"
    other = report_html.provenance(["/x/site-packages/pytest/__main__.py", "-q"])
    assert other["command"] == "python -m pytest -q"
    assert "mujoco " in info["packages"] and "numpy " in info["packages"]
    assert "usable of" in info["machine"] and "cores" in info["machine"]
    assert info["git commit"]  # a commit hash here, or says that there is none


# ------------------------------------------------------------------ a real report in a browser


@pytest.fixture(scope="module")
def report(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """``pumactl reproduce`` on a short move, video included (the command, in this process),
    into a folder that holds a study: the page the browser opens, the files the command's
    own test checks and the leaderboard's link. One run for the three (it was one here, one
    in tests/test_cli.py and a third without the video for the link)."""
    import contextlib
    import io

    from pumactl.cli import main
    from pumactl.reproduce import STUDY_SUBFOLDER

    out = tmp_path_factory.mktemp("paper") / "paper"
    # a study in its study subfolder, which the page links (a page without one links none:
    # tests/test_reproduce.py::test_a_reproduction_without_a_study_links_no_leaderboard)
    (out / STUDY_SUBFOLDER).mkdir(parents=True)
    for name in ("leaderboard.html", "index.html"):
        (out / STUDY_SUBFOLDER / name).write_text("<!DOCTYPE html><title>study</title>\n")
    err = io.StringIO()
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(err):
        code = main(["reproduce", "--out", str(out), "--duration", "0.4", "--hold", "0.2"])
    assert code == 0, err.getvalue()
    return out / "index.html"


def test_reproduce_on_a_short_run_writes_every_figure_and_the_index(report, capsys) -> None:
    from pumactl.reproduce import output_names

    out_dir = report.parent
    names = output_names(video=True)
    for name in names:
        path = out_dir / name
        assert path.is_file() and path.stat().st_size > 0, name
    index = (out_dir / "index.md").read_text()
    for name in names:
        if name != "index.md" and not name.startswith("replay/"):  # index.html's scripts
            assert f"({name})" in index or name in ("verdict.md", "table1_rules.png",
                                                    "results.csv", "results.json",
                                                    "results.md"), name
    assert "claim" in (out_dir / "verdict.md").read_text()
    assert "Fig. 14" in (out_dir / "fig14_disturbance.md").read_text()
    assert not list(out_dir.glob("*.partial*"))
    before = (out_dir / "index.md").read_bytes()
    code, _, err = run_cli(capsys, "reproduce", "--out", str(out_dir), "--duration", "0.3")
    assert code == 2 and "already exists" in err
    assert (out_dir / "index.md").read_bytes() == before


def test_reproduce_writes_a_page_that_references_only_its_own_files(report) -> None:
    import re

    page = report.read_text()
    refs = set(re.findall(r'(?:src|href)="([^"#][^"]*)"', page))
    assert "compare_disturbance+payload.mp4" in refs and "rms_error_bars.png" in refs
    assert {"replay/three.min.js", "replay/replay-data.js", "replay/replay.js"} <= refs
    for ref in refs:
        assert (report.parent / ref).is_file(), ref
    assert "<video" in page and "does not hold" in page and "Provenance" in page
    # the study's pages are the only ones outside the reproduction's own files
    assert {r for r in refs if r.startswith("study/")} == {"study/leaderboard.html",
                                                          "study/index.html"}


def test_reproduce_links_the_leaderboard_of_a_study_in_its_study_subfolder(report) -> None:
    page = report.read_text(encoding="utf-8")
    report_html.check_self_contained(page, report.parent)  # the links name existing files
    assert 'href="study/leaderboard.html"' in page and 'href="study/index.html"' in page


@pytest.fixture(scope="module")
def bench_page(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from pumactl.cli import main

    out = tmp_path_factory.mktemp("bench")
    assert main(["bench", "--controllers", "pd,flc", "--scenarios", "nominal,payload",
                 "--duration", "0.2", "--hold", "0.1", "--out", str(out), "--overwrite",
                 "--json"]) == 0
    return out / "index.html"


def test_bench_writes_a_page_with_the_table_the_chart_and_provenance(bench_page) -> None:
    page = bench_page.read_text()
    # the metrics and the errors at the tool: each a header and one row per (controller,
    # scenario); the replay's readout table is filled by its script
    rows = {t.split("<th>")[3].split("<")[0]: t.split("</table>")[0].count("<tr>")
            for t in page.split("<table")[1:] if "<th>" in t}
    assert rows == {"RMS e [deg]": 1 + 4, "RMS position [mm]": 1 + 4}
    assert '<img src="rms_error_bars.png"' in page and 'href="results.csv"' in page
    assert 'src="replay/replay-data.js"' in page  # the 3D replay of the four runs
    data = (bench_page.parent / "replay" / "replay-data.js").read_text()
    assert data.count('"controller":') == 4
    assert "bench --controllers pd,flc" in page  # the command line, in the provenance


def test_report_in_headless_chromium_loads_every_image_and_plays_the_video(report,
                                                                        browser) -> None:
    browser.get(report.as_uri())
    assert _wait(browser, "return document.readyState === 'complete'")
    images = browser.execute_script(
        "return Array.from(document.images).map(i => [i.getAttribute('src'), i.complete, "
        "i.naturalWidth])")
    assert len(images) >= 20
    broken = [src for src, complete, width in images if not complete or width <= 0]
    assert not broken, f"images that did not load: {broken}"
    assert _wait(browser, "const v = document.querySelector('video'); "
                          "return v !== null && v.readyState >= 2"), \
        browser.execute_script("const v = document.querySelector('video'); "
                               "return [v.readyState, v.networkState, v.error && v.error.code]")
    size = browser.execute_script("const v = document.querySelector('video'); "
                                  "return [v.videoWidth, v.videoHeight, v.duration]")
    assert size[0] == 3 * 480 and size[1] == 640 and size[2] > 0.5  # portrait panels
    # the 3D replay holds every run (3 controllers x 4 scenarios), the video's scenario first
    assert _wait(browser, "return window.pumactlReplay && window.pumactlReplay.ready")
    assert browser.execute_script("return window.pumactlReplay.scenario()") == \
        "disturbance+payload"
    assert browser.execute_script("return window.PUMACTL_REPLAY.runs.length") == 12
    errors = [e for e in browser.get_log("browser") if e.get("level") == "SEVERE"]
    assert not errors, errors
    # the whole page as the browser shows it, kept as a test artefact
    height = browser.execute_script("return document.documentElement.scrollHeight")
    browser.set_window_size(1400, min(int(height) + 100, 12000))
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    shot = ARTIFACTS / "report.png"
    assert browser.save_screenshot(str(shot))
    assert shot.stat().st_size > 50_000


def test_markdown_report_turns_an_index_md_into_a_page_with_sections(tmp_path) -> None:
    (tmp_path / "pareto.png").write_bytes(b"\x89PNG")
    (tmp_path / "study.json").write_text("{}")
    md = ("# A study\n\nOne lead paragraph with `code`.\n\n## Results\n\n"
          "| a | b |\n|---|---|\n| 1 | 2 |\n\n![Pareto front](pareto.png)\n\n"
          "## Files\n\n- [study.json](study.json): everything\n- a second item\n  wrapped\n\n"
          "```\npumactl study --out x\n```\n")
    page = report_html.markdown_report(tmp_path, md, info={}).read_text()
    assert "<title>A study</title>" in page and "<code>code</code>" in page
    assert 'id="results"' in page and 'id="files"' in page and "<td>2</td>" in page
    assert '<img src="pareto.png"' in page and "<figcaption>Pareto front</figcaption>" in page
    assert '<li><a href="study.json">study.json</a>: everything</li>' in page
    assert "<li>a second item wrapped</li>" in page
    assert "<pre><code>pumactl study --out x</code></pre>" in page
    with pytest.raises(ValueError, match="names no file"):
        report_html.markdown_report(tmp_path, "# T\n\n## S\n\n![x](missing.png)\n", info={})


def test_bench_page_in_headless_chromium_loads_its_chart_without_errors(bench_page,
                                                                       browser) -> None:
    browser.get(bench_page.as_uri())
    assert _wait(browser, "return document.readyState === 'complete'")
    images = browser.execute_script(
        "return Array.from(document.images).map(i => [i.complete, i.naturalWidth])")
    assert images and all(complete and width > 0 for complete, width in images)
    # the replay shows one scenario at a time: its two controllers' rows in the readout
    assert _wait(browser, "return window.pumactlReplay && window.pumactlReplay.ready")
    options = browser.execute_script("return Array.from(document.querySelectorAll("
                                     "'#replay-scenario option')).map(o => o.value)")
    assert options == ["nominal", "payload"]
    rows = "return Array.from(document.querySelectorAll('#replay-readout tr[id]'))" \
           ".filter(r => r.style.display !== 'none').map(r => r.cells[0].textContent)"
    assert browser.execute_script(rows) == ["PD-CTC · nominal", "FLC · nominal"]
    browser.execute_script("window.pumactlReplay.setScenario('payload')")
    assert browser.execute_script(rows) == ["PD-CTC · payload", "FLC · payload"]
    assert not [e for e in browser.get_log("browser") if e.get("level") == "SEVERE"]


@pytest.fixture(scope="module")
def study_page(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from pumactl.study import study

    out = tmp_path_factory.mktemp("study")
    study(out, trials=2, test_size=3, duration_s=0.2, hold_s=0.1, backend="batch", workers=1,
          tune_seeds=1)
    return out / "index.html"


def test_study_page_in_headless_chromium_shows_its_tables_and_figures(study_page,
                                                                    browser) -> None:
    report_html.check_self_contained(study_page.read_text(encoding="utf-8"), study_page.parent)
    browser.get(study_page.as_uri())
    assert _wait(browser, "return document.readyState === 'complete'")
    images = browser.execute_script(
        "return Array.from(document.images).map(i => [i.complete, i.naturalWidth])")
    assert len(images) == 2 and all(complete and width > 0 for complete, width in images)
    tables = browser.execute_script("return document.querySelectorAll('table').length")
    assert tables >= 3  # per controller, pairwise, by class
    text = browser.execute_script("return document.body.innerText")
    assert "Verdict" in text and "claim" in text
    assert not [e for e in browser.get_log("browser") if e.get("level") == "SEVERE"]


def _tables(page: str) -> list[list[list[str]]]:
    """Every <table> of a page as rows of cell texts (header row first)."""
    from html.parser import HTMLParser

    class P(HTMLParser):
        def __init__(self) -> None:
            super().__init__()
            self.tables: list[list[list[str]]] = []
            self.cell: list[str] | None = None

        def handle_starttag(self, tag, attrs):
            if tag == "table":
                self.tables.append([])
            elif tag == "tr":
                self.tables[-1].append([])
            elif tag in ("td", "th"):
                self.cell = []

        def handle_endtag(self, tag):
            if tag in ("td", "th") and self.cell is not None:
                self.tables[-1][-1].append("".join(self.cell).strip())
                self.cell = None

        def handle_data(self, data):
            if self.cell is not None:
                self.cell.append(data)

    p = P()
    p.feed(page)
    return p.tables


def test_study_leaderboard_ranks_every_law_by_its_held_out_median(study_page) -> None:
    import json
    import math

    from pumactl.study import STUDY_CONTROLLERS

    folder = study_page.parent
    data = json.loads((folder / "study.json").read_text(encoding="utf-8"))
    page = (folder / "leaderboard.html").read_text(encoding="utf-8")
    report_html.check_self_contained(page, folder)
    entries = data["structures"]["groups"]["controllers"]
    assert list(entries) == list(STUDY_CONTROLLERS)
    for law in ("pd", "pid", "flc", "fpid", "smc_ctc", "adaptive_ctc", "pbc_ctc", "dob"):
        assert law in entries
    table = _tables(page)[0]
    head, rows = table[0], table[1:]
    assert len(rows) == len(entries)  # a row per law
    col = {h: i for i, h in enumerate(head)}
    by_label = {c["label"]: (n, c) for n, c in entries.items()}
    medians = []
    for i, row in enumerate(rows, 1):
        assert row[col["rank"]] == str(i)
        name, c = by_label[row[col["law"]]]
        med = c["test"]["median_rms_error_rad"]
        medians.append(med)
        # the page's numbers are study.json's
        assert row[col["median [deg]"]] == f"{math.degrees(med):.4g}"
        assert row[col["p90 [deg]"]] == f"{math.degrees(c['test']['p90_rms_error_rad']):.4g}"
        ci = c["test_median_ci_rad"]  # 3 test scenarios: too few for a 95 % interval
        assert ci is None and row[col["95 % interval [deg]"]] == "—"
        assert row[col["gross / diverged"]] == \
            f"{c['test']['gross_failures']} / {c['test']['diverged']}"
        cost = c["compute_us_per_step"]
        assert cost > 0 and row[col["compute [µs/step]"]] == f"{cost:.0f}"
        # one numeric damping rule for every law, torque laws too: always a ζ
        assert row[col["ζ bound"]].startswith(f"ζ {c['damping']:.2f}")
        assert c["test_violations"]["tuned"]["damping"] in (0.0, 1.0)
    assert medians == sorted(medians)  # rank order
    assert all(math.isfinite(entries[n]["damping"]) for n in ("smc_ctc", "pd"))
    # the verdict answers the class question for every law, from the study's numbers
    fc = data["structures"]["groups"]["flc_beats_all_in"]
    assert fc["opponents"] == [n for n in entries if n != "flc"]
    assert "A held-out class of scenarios in which the FLC beats every one of them" in \
        data["verdict"]
    # the whole-test-set sentence sorts every other law by its decision against the FLC: the
    # constrained table's (a constraint breaker loses), the one all tune seeds agree on
    from pumactl.controllers.registry import label
    from pumactl.study import UNSETTLED, _seed_decision

    st = data["structures"]["groups"]
    head = "Over the whole test set (Holm-significant) the FLC beats "
    sentence = st["verdict"].split(head)[1].split(
        " A held-out class")[0].rstrip(".").replace(" — every other law of the study", "")
    said: dict[str, list[str]] = {"beaten": [], "lost": [], "equivalent": [], "tied": [],
                                  "unsettled": []}
    prefixes = {"equivalent": "equivalent (two one-sided tests, within ±1 %, Holm) to ",
                "tied": "no significant difference from ",
                "unsettled": "unsettled between tunes against "}
    for i, part in enumerate(sentence.split("; ")):
        if i == 0:
            said["beaten"] = [] if part == "none of the other laws" else part.split(", ")
            continue
        for group, prefix in prefixes.items():
            if part.startswith(prefix):
                said[group] = part.removeprefix(prefix).removesuffix(
                    " (neither a difference nor equivalence shown)").split(", ")
                break
        else:
            said["lost"] = part.removesuffix(" beats it").removesuffix(" beat it").split(", ")
    want: dict[str, list[str]] = {k: [] for k in said}
    for b in fc["opponents"]:
        d = _seed_decision(st, "flc", b)
        want["beaten" if d == "flc" else "lost" if d == b else "equivalent"
             if d == "equivalent" else "unsettled" if d == UNSETTLED else "tied"].append(
            label(b))
    assert said == want


def test_the_median_interval_is_the_order_statistics_one() -> None:
    import numpy as np
    from scipy.stats import binom

    from pumactl.study import _median_ci

    x = np.arange(1.0, 21.0)  # 20 values: [x_(6), x_(15)] covers the median with >= 95 %
    lo, hi = _median_ci(x)
    assert (lo, hi) == (6.0, 15.0)
    assert binom.cdf(14, 20, 0.5) - binom.cdf(5, 20, 0.5) >= 0.95
    assert binom.cdf(13, 20, 0.5) - binom.cdf(6, 20, 0.5) < 0.95  # one narrower is not
    assert _median_ci(np.array([1.0, 2.0, np.nan])) is None  # too few values


def test_a_class_counts_only_where_the_flc_beats_every_law_after_holm() -> None:
    from pumactl.study import _flc_classes

    by_class = {
        "load: a": {"flc_vs_pd_win_rate": 1.0, "flc_vs_pd_p": 1e-6,
                    "flc_vs_dob_win_rate": 0.9, "flc_vs_dob_p": 1e-5},
        "load: b": {"flc_vs_pd_win_rate": 1.0, "flc_vs_pd_p": 1e-6,
                    "flc_vs_dob_win_rate": 0.7, "flc_vs_dob_p": 0.02},
        "load: c": {"flc_vs_pd_win_rate": 0.1, "flc_vs_pd_p": 1e-6,
                    "flc_vs_dob_win_rate": 0.9, "flc_vs_dob_p": 1e-6},
    }
    out = _flc_classes(by_class, ["pd", "dob"])
    assert out["family_size"] == 6
    # load: b's dob p = 0.02 is the largest of six: Holm multiplies it by 1 -> 0.02 < 0.05
    assert by_class["load: b"]["flc_vs_dob_p_holm"] == pytest.approx(0.02)
    assert out["classes"] == ["load: a", "load: b"]
    assert by_class["load: c"]["flc_vs_pd_decision"] == "pd"
    by_class["load: b"]["flc_vs_dob_p"] = 0.03
    by_class["load: a"]["flc_vs_dob_p"] = 0.02  # now Holm: 0.02·2 = 0.04, 0.03·1
    out = _flc_classes(by_class, ["pd", "dob"])
    assert by_class["load: a"]["flc_vs_dob_p_holm"] == pytest.approx(0.04)
    assert out["classes"] == ["load: a", "load: b"]
    by_class["load: a"]["flc_vs_dob_p"] = 0.03  # 0.03·2 = 0.06 > α: both drop out
    out = _flc_classes(by_class, ["pd", "dob"])
    assert out["classes"] == []
