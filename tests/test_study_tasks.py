"""``pumactl study --tasks``: every law, default and tuned, on the tool-space tasks."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from conftest import run_cli

from pumactl import tasks
from pumactl.sim.serial import simulate

TASKS = ("pick-and-place", "circle-at-speed")


@pytest.fixture(scope="module")
def with_tasks(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict]:
    from pumactl.study import study

    out = tmp_path_factory.mktemp("study_tasks")
    data = study(out, quick=True, trials=2, test_size=3, duration_s=0.2, hold_s=0.1,
                 backend="batch", workers=1, controllers=("pd", "flc"), tasks=TASKS)
    return out, data


def test_the_study_reports_each_laws_tool_errors_on_each_task(with_tasks) -> None:
    out, data = with_tasks
    on_disk = json.loads((out / "study.json").read_text())
    t = on_disk["tasks"]
    assert t == json.loads(json.dumps(data["tasks"]))
    assert t["settings"]["tasks"] == list(TASKS) and t["settings"]["hardware"] == "puma"
    assert t["settings"]["payload"]["mass_kg"] == tasks.TASK_PAYLOAD_KG == 2.0
    assert t["settings"]["payload"]["held"] == "from the grasp to the release"
    groups = on_disk["structures"]["groups"]["controllers"]
    for task in TASKS:
        scen, cfg = tasks.task_setup(task, hold_s=0.1)
        assert cfg.hardware.name == "puma" and cfg.hold_s == 0.1
        assert scen.payload_at_grasp == (task == "pick-and-place")
        for c in ("pd", "flc"):
            rows = t["results"][task]["groups"][c]
            assert set(rows) == {"default", "tuned"}
            for variant, params in (("default", {}), ("tuned", groups[c]["params"])):
                row = rows[variant]
                assert row["status"] == "ok"
                # the numbers are those of the law with these parameters on the task
                tool = simulate(c, scen, cfg, gains=params).tool_metrics()
                for k in tasks.METRICS:
                    assert row[k] == pytest.approx(tool[k], rel=1e-12), (task, c, variant, k)
                assert 0 < row["rms_position_error_mm"] <= row["max_position_error_mm"]
    # the held payload costs the laws at the tool (a joint-space law follows through IK)
    pnp = t["results"]["pick-and-place"]["groups"]["pd"]["default"]
    free = simulate("pd", "nominal", tasks.task_setup("pick-and-place", hold_s=0.1)[1])
    assert pnp["max_position_error_mm"] > 3 * free.tool_metrics()["max_position_error_mm"]


def test_index_and_leaderboard_show_the_tasks(with_tasks) -> None:
    out, data = with_tasks
    md = (out / "index.md").read_text()
    assert "## Tool-space tasks" in md
    for task in TASKS:
        assert f"### {task}, groups gains" in md
    row = data["tasks"]["results"]["circle-at-speed"]["groups"]["pd"]["tuned"]
    assert f"{row['rms_position_error_mm']:.3g} / {row['max_position_error_mm']:.3g}" in md
    assert "Tool-space tasks" in (out / "index.html").read_text()
    page = (out / "leaderboard.html").read_text()
    assert "pick-and-place, groups gains" in page and "circle-at-speed, groups gains" in page
    from pumactl.leaderboard import task_rows

    ranked = task_rows(data, "pick-and-place", "groups")
    assert [r["rank"] for r in ranked] == [1, 2]
    assert ranked[0]["tuned"]["rms_position_error_mm"] <= \
        ranked[1]["tuned"]["rms_position_error_mm"]


def test_a_study_without_tasks_has_none(tmp_path) -> None:
    from pumactl.study import study

    data = study(tmp_path, quick=True, trials=2, test_size=3, duration_s=0.2, hold_s=0.1,
                 backend="batch", workers=1, controllers=("pd", "flc"))
    assert "tasks" not in data and "tasks" not in json.loads((tmp_path / "study.json")
                                                               .read_text())
    assert "Tool-space" not in (tmp_path / "index.md").read_text()
    assert "tool-space tasks" not in data["profile"]["stages_s"]


def test_bad_tasks_name_the_argument_the_value_and_the_valid_ones(capsys) -> None:
    with pytest.raises(ValueError, match=r"tasks: unknown task 'spiral'; valid: "
                                         r"pick-and-place, circle-at-speed"):
        tasks.parse_tasks("circle-at-speed,spiral")
    assert tasks.parse_tasks(" Pick-and-Place ,circle-at-speed,pick-and-place") == \
        ["pick-and-place", "circle-at-speed"]
    assert tasks.parse_tasks(None) == [] and tasks.parse_tasks("") == []
    code, _, err = run_cli(capsys, "study", "--tasks", "spiral")
    assert code == 2
    assert "argument --tasks: unknown task 'spiral'; valid: pick-and-place, circle-at-speed" \
        in err


def test_the_docs_tool_space_table_is_what_the_script_computes() -> None:
    """docs/tool-space.md's closing table (``scripts/tool_space_table.py``): two of its rows
    recomputed (a law the held payload drags off, one that estimates it)."""
    doc = (Path(__file__).resolve().parents[1] / "docs" / "tool-space.md").read_text()
    block = doc.split("<!-- tool-space-table:start -->\n", 1)[1].split("<!--", 1)[0]
    lines = block.strip().splitlines()
    table = tasks.defaults_table(["pd", "dob"]).strip().splitlines()
    assert lines[:2] == table[:2]
    for row in table[2:]:
        assert row in lines, row
