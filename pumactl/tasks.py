"""The study's tool-space tasks: laws on a pick-and-place and a circle at speed, errors in mm.

``pumactl study --tasks pick-and-place,circle-at-speed`` (:func:`evaluate_tasks`, called by
:func:`pumactl.study.study`) runs every studied law with its default and its tuned
parameters on each task named, on ``puma`` hardware, and reports per law the tool's position
error (RMS and max [mm]) and orientation error (RMS and max [deg]) at the flange
(:meth:`~pumactl.sim.result.SimResult.tool_metrics`). The tasks
(:func:`task_setup`):

* ``pick-and-place`` (:func:`~pumactl.references.pick_and_place`): a payload of
  :data:`TASK_PAYLOAD_KG` kg (the PUMA 560 is rated for 2.5 kg) at the paper's
  ``[0, 0, 0.1]`` m in the link-6 frame, **held from the grasp to the release** only
  (:attr:`~pumactl.scenarios.Scenario.payload_at_grasp`): the plant changes at
  ``t_grasp`` and back at ``t_release``, the controller's nominal model never;
* ``circle-at-speed`` (:func:`~pumactl.references.circle_at_speed`): the nominal plant, the
  tool peaking at 500 mm/s.

Joint-space laws follow the task through its IK'd joint reference; the task-space laws
(``osc``, ``cpd``) act on the flange pose. Each run is the serial loop's
(:func:`~pumactl.sim.serial.simulate`), ~0.3 s; the runs are not stored (the study recomputes
them, a few seconds per law). A run that diverges is reported as such, its errors ``None``.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from typing import Any

from pumactl.config import DEFAULT_HOLD_S, RunConfig
from pumactl.controllers.registry import label
from pumactl.model import Payload
from pumactl.references import circle_at_speed, pick_and_place
from pumactl.scenarios import Scenario, get_scenario
from pumactl.sim.guards import SimulationDiverged
from pumactl.sim.serial import simulate

__all__ = ["TASKS", "TASK_HARDWARE", "TASK_PAYLOAD_KG", "defaults_table", "evaluate_tasks",
           "parse_tasks", "task_setup", "tasks_markdown"]

TASKS: tuple[str, ...] = ("pick-and-place", "circle-at-speed")
"""The tasks :func:`evaluate_tasks` knows (the ``--path`` kinds of the same names)."""
TASK_PAYLOAD_KG: float = 2.0
"""The pick-and-place's payload [kg], held from the grasp to the release (rated: 2.5 kg)."""
TASK_PAYLOAD_POS_M: tuple[float, float, float] = (0.0, 0.0, 0.1)
"""Where the payload sits in the link-6 frame [m]: the paper's offset."""
TASK_HARDWARE = "puma"
"""The hardware profile of every task run."""
METRICS: tuple[str, ...] = ("rms_position_error_mm", "max_position_error_mm",
                            "rms_orientation_error_deg", "max_orientation_error_deg")
"""What a task row reports, from :meth:`~pumactl.sim.result.SimResult.tool_metrics`."""


def parse_tasks(tasks: str | Sequence[str] | None) -> list[str]:
    """``tasks`` as a list of known task names (a comma-separated string or names; ``None``
    or empty: none), duplicates dropped.

    Raises:
        ValueError: an unknown task (naming it and the valid ones).
    """
    if tasks is None:
        return []
    names = tasks.split(",") if isinstance(tasks, str) else list(tasks)
    out: list[str] = []
    for n in names:
        n = str(n).strip().lower()
        if not n:
            continue
        if n not in TASKS:
            raise ValueError(f"tasks: unknown task {n!r}; valid: {', '.join(TASKS)}")
        if n not in out:
            out.append(n)
    return out


def task_setup(task: str, *, hold_s: float = DEFAULT_HOLD_S) -> tuple[Scenario, RunConfig]:
    """The scenario and run config of ``task`` (see the module docstring), ``hold_s`` [s]
    after the path, on :data:`TASK_HARDWARE`.

    Raises:
        ValueError: an unknown task.
    """
    (name,) = parse_tasks([task]) or [None]
    if name is None:
        raise ValueError(f"task must be one of {', '.join(TASKS)}, got {task!r}")
    if name == "pick-and-place":
        scen = Scenario(
            "pick-and-place", f"A {TASK_PAYLOAD_KG:g} kg payload at "
            f"{list(TASK_PAYLOAD_POS_M)} m in the link-6 frame, on the plant from the grasp "
            "to the release only.", payload=Payload(TASK_PAYLOAD_KG, TASK_PAYLOAD_POS_M),
            payload_at_grasp=True)
        ref = pick_and_place()
    else:
        scen = get_scenario("nominal")
        ref = circle_at_speed()
    return scen, RunConfig(reference=ref, hold_s=hold_s, hardware=TASK_HARDWARE)


def _run(controller: str, params: Mapping[str, Any], scen: Scenario,
         cfg: RunConfig) -> dict[str, Any]:
    try:
        res = simulate(controller, scen, cfg, gains=dict(params))
    except SimulationDiverged as exc:
        return {"status": "diverged", "message": str(exc), **dict.fromkeys(METRICS)}
    tool = res.tool_metrics()
    return {"status": "ok", "message": "", **{k: float(tool[k]) for k in METRICS}}


def evaluate_tasks(params: Mapping[tuple[str, str, str], Mapping[str, Any]],
                   tasks: Sequence[str], *, hold_s: float = DEFAULT_HOLD_S
                   ) -> dict[str, Any]:
    """Every ``(controller, gains, variant)`` of ``params`` (the study's parameter sets;
    variants ``default`` and ``tuned`` are run, others skipped) on every task.

    Returns:
        ``{"settings": {...}, "results": {task: {gains: {controller: {variant: row}}}}}``,
        a row holding ``status`` (``ok``/``diverged``), ``message`` and :data:`METRICS`
        (``None`` when diverged). Equal parameter sets of a law run once.
    """
    names = parse_tasks(tasks)
    results: dict[str, Any] = {}
    for task in names:
        scen, cfg = task_setup(task, hold_s=hold_s)
        done: dict[tuple[str, str], dict[str, Any]] = {}
        out: dict[str, Any] = {}
        for (c, g, v), p in params.items():
            if v not in ("default", "tuned"):
                continue
            key = (c, json.dumps(p, sort_keys=True, default=list))
            if key not in done:
                done[key] = _run(c, p, scen, cfg)
            out.setdefault(g, {}).setdefault(c, {})[v] = done[key]
        results[task] = out
    return {"settings": {"tasks": names, "hardware": TASK_HARDWARE, "hold_s": hold_s,
                         "payload": {"task": "pick-and-place", "mass_kg": TASK_PAYLOAD_KG,
                                     "pos_m": list(TASK_PAYLOAD_POS_M),
                                     "held": "from the grasp to the release"},
                         "tool": "flange"},
            "results": results}


def _num(x: float | None) -> str:
    if x is None:
        return "diverged"
    return f"{x:.3g}" if math.isfinite(x) else "∞"


def tasks_markdown(data: Mapping[str, Any]) -> list[str]:
    """Lines of ``index.md``'s tool-space section: per task and gain structure, each law's
    tool errors with its default and tuned parameters."""
    s = data["settings"]
    pay = s["payload"]
    lines = ["## Tool-space tasks", "",
             f"Errors at the flange on {s['hardware']} hardware, {s['hold_s']:g} s hold after "
             f"the path; the pick-and-place holds a {pay['mass_kg']:g} kg payload at "
             f"{pay['pos_m']} m (link-6 frame) {pay['held']}, unknown to the controllers. "
             "Position [mm] and orientation [deg], RMS / max.", ""]
    for task, by_g in data["results"].items():
        for g, laws in by_g.items():
            lines += [f"### {task}, {g} gains", "",
                      "| controller | default: position [mm] | default: orientation [deg] | "
                      "tuned: position [mm] | tuned: orientation [deg] |",
                      "|---|---|---|---|---|"]
            for c, rows in laws.items():
                cells = []
                for v in ("default", "tuned"):
                    r = rows.get(v)
                    if r is None:
                        cells += ["—", "—"]
                        continue
                    cells += [f"{_num(r['rms_position_error_mm'])} / "
                              f"{_num(r['max_position_error_mm'])}",
                              f"{_num(r['rms_orientation_error_deg'])} / "
                              f"{_num(r['max_orientation_error_deg'])}"]
                lines.append(f"| {label(c)} | " + " | ".join(cells) + " |")
            lines.append("")
    return lines


def _cell(row: Mapping[str, Any], what: str, unit: str) -> str:
    return f"{_num(row[f'rms_{what}_error_{unit}'])} / {_num(row[f'max_{what}_error_{unit}'])}"


def defaults_table(controllers: Sequence[str], *, hold_s: float = DEFAULT_HOLD_S) -> str:
    """The tool-space table of docs/tool-space.md (``scripts/tool_space_table.py``): each
    law of ``controllers`` with its default parameters on both :data:`TASKS`, position RMS /
    max [mm] and orientation RMS / max [deg] at the flange, one Markdown row per law."""
    data = evaluate_tasks({(c, "defaults", "default"): {} for c in controllers}, TASKS,
                          hold_s=hold_s)["results"]
    lines = ["| controller | circle-at-speed: position RMS / max [mm] | orientation RMS / "
             f"max [deg] | pick-and-place, {TASK_PAYLOAD_KG:g} kg held: position RMS / max "
             "[mm] | orientation RMS / max [deg] |", "|---|---|---|---|---|"]
    for c in controllers:
        a = data["circle-at-speed"]["defaults"][c]["default"]
        b = data["pick-and-place"]["defaults"][c]["default"]
        lines.append(f"| {label(c)} | {_cell(a, 'position', 'mm')} | "
                     f"{_cell(a, 'orientation', 'deg')} | {_cell(b, 'position', 'mm')} | "
                     f"{_cell(b, 'orientation', 'deg')} |")
    return "\n".join(lines) + "\n"
