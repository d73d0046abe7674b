"""The run in 3D, in the browser: a replay block for the HTML reports.

A video is fixed (one camera, one speed); the replay page lets a reader turn the arm with the
mouse, scrub through time and compare controllers without installing anything. The page
draws the model's own geoms (type, size, pose in their body, colour from their material) at
the **recorded body poses** — each body's ``xpos`` [m] and ``xquat`` (w, x, y, z) from
``mj_kinematics`` at the run's joint angles, sampled at the video frame times
(:func:`pumactl.frames.frame_times`, 30 frames/s by default) — and the reference arm (the
"ghost", translucent cyan, :data:`~pumactl.frames.GHOST_RGBA`) at ``q_d``. The page does not
simulate: what it shows is the log.

Offline and self-contained: :func:`write_replay` copies into ``<report>/replay/``

* ``three.min.js`` — three.js 0.187.0 with its ``OrbitControls``, vendored from the npm
  registry as one classic script (``scripts/vendor_three.py`` rebuilds it; MIT,
  ``three-LICENSE.txt`` beside it). Classic, not an ES module: Chromium refuses module scripts
  from ``file://`` pages;
* ``replay.js`` — the viewer (orbit/zoom, play/pause, time slider, speed, side by side or
  overlaid, ghost on/off, the error readout ``e = q_d − q`` [deg]);
* ``replay-data.js`` — the scene and the poses (:func:`record`), as
  ``window.PUMACTL_REPLAY = {...}``.

Size: the three.js bundle is 770 KB (194 KB gzipped); a reproduce report's poses (three
controllers and one ghost, 181 frames, 7 bodies) add about 0.3 MB (≈ 0.1 MB gzipped).

The page's state is readable for tests: ``window.pumactlReplay`` has ``setFrame(k)``,
``frame``, ``time_s``, ``pose(run, body)`` (the drawn body's position and quaternion in
the arm's frame) and ``ready``.
"""

from __future__ import annotations

import html
import json
from collections.abc import Mapping, Sequence
from importlib import resources
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
from numpy.typing import NDArray

from pumactl import params
from pumactl.controllers.registry import colour, label
from pumactl.frames import (
    DEFAULT_FPS,
    GHOST_RGBA,
    GHOST_SCALE,
    PAYLOAD_RGBA,
    frame_times,
    payload_geoms,
    resample,
)
from pumactl.io import atomic_write_bytes, atomic_write_text
from pumactl.model import Payload, load_model

__all__ = ["FOLDER", "OUTPUT_NAMES", "VENDORED", "body_poses", "record", "replay_html",
           "write_replay"]

FOLDER = "replay"
"""Where :func:`write_replay` puts the page's scripts, inside the report folder."""
VENDORED = ("three.min.js", "three-LICENSE.txt")
"""The vendored three.js files (``pumactl/web/``), copied beside each report."""
APP = "replay.js"
DATA = "replay-data.js"
OUTPUT_NAMES = tuple(f"{FOLDER}/{name}" for name in (*VENDORED, APP, DATA))
"""The files :func:`write_replay` writes, relative to the report folder (for the commands'
lists of output names, checked before anything is written)."""
POS_DECIMALS = 5
"""Body positions are stored to 1e-5 m (10 µm), quaternions to 1e-6, errors to 1e-3 deg."""

_TYPES = {mujoco.mjtGeom.mjGEOM_SPHERE: "sphere", mujoco.mjtGeom.mjGEOM_CAPSULE: "capsule",
          mujoco.mjtGeom.mjGEOM_ELLIPSOID: "ellipsoid",
          mujoco.mjtGeom.mjGEOM_CYLINDER: "cylinder", mujoco.mjtGeom.mjGEOM_BOX: "box",
          mujoco.mjtGeom.mjGEOM_MESH: "mesh"}
_VISIBLE_GROUPS = (0, 1, 2)  # the groups MuJoCo's viewer and our videos show


def _web_file(name: str) -> Any:
    return resources.files("pumactl").joinpath("web", name)


# --------------------------------------------------------------------------- recording


def _field(run: Any, key: str) -> Any:
    """``run[key]`` for a mapping, else the attribute (a :class:`~pumactl.simulate.SimResult`
    names the reference ``q_d`` and the scenario by its description)."""
    if isinstance(run, Mapping):
        return run.get(key)
    return getattr(run, key, None)


def _run_parts(run: Any, i: int) -> dict[str, Any]:
    """Label, scenario, log and model of ``runs[i]`` (a SimResult or a mapping with
    ``time_s``, ``q``, ``q_d`` and optional ``label``, ``controller``, ``scenario``,
    ``payload``, ``model``)."""
    t = _field(run, "time_s")
    q = _field(run, "q")
    if t is None or q is None:
        raise ValueError(f"runs[{i}] has no time_s or q (a SimResult or a mapping with "
                         f"time_s [s], q and q_d [rad] is expected)")
    t = np.asarray(t, dtype=np.float64)
    q = np.asarray(q, dtype=np.float64)
    q_d = _field(run, "q_d")
    q_d = None if q_d is None else np.asarray(q_d, dtype=np.float64)
    n_joints = len(params.JOINT_NAMES)
    if t.ndim != 1 or t.size == 0 or not np.all(np.diff(t) > 0):
        raise ValueError(f"runs[{i}].time_s must be a non-empty strictly increasing 1-D "
                         f"array [s], got shape {t.shape}")
    for name, arr in (("q", q), ("q_d", q_d)):
        if arr is not None and arr.shape != (t.size, n_joints):
            raise ValueError(f"runs[{i}].{name} must have shape ({t.size}, {n_joints}) [rad], "
                             f"got {arr.shape}")
    controller = _field(run, "controller")
    scen = _field(run, "scenario")
    scenario = scen.get("name", "") if isinstance(scen, Mapping) else (scen or "")
    model = _field(run, "model")
    if model is None:
        payload = _field(run, "payload")
        desc = scen.get("payload") if isinstance(scen, Mapping) else None
        if payload is None and isinstance(desc, Mapping) and float(desc.get("mass_kg", 0)) > 0:
            payload = Payload(float(desc["mass_kg"]), tuple(desc["pos_m"]))
        model = load_model(scene=True, payload=payload)
    name = _field(run, "label") or (label(controller) if controller else f"run {i + 1}")
    return {"label": str(name), "controller": str(controller or ""),
            "colour": colour(controller) if controller else "#888888",
            "scenario": str(scenario), "time_s": t, "q": q, "q_d": q_d, "model": model}


def _drawn_geoms(model: mujoco.MjModel) -> NDArray[np.int_]:
    keep = [g for g in range(model.ngeom)
            if model.geom_bodyid[g] != 0 and model.geom_group[g] in _VISIBLE_GROUPS
            and int(model.geom_type[g]) in _TYPES and model.geom_rgba[g, 3] > 0]
    return np.asarray(keep, dtype=np.int_)


def _scene(model: mujoco.MjModel) -> dict[str, Any]:
    """The geoms to draw, each in its body's frame, and the bodies that carry them."""
    geoms = _drawn_geoms(model)
    bodies = sorted({int(model.geom_bodyid[g]) for g in geoms})
    gold = payload_geoms(model)
    out_geoms, meshes, mesh_index = [], [], {}
    for g in geoms:
        kind = _TYPES[int(model.geom_type[g])]
        mat = int(model.geom_matid[g])
        rgba = PAYLOAD_RGBA if int(g) in gold else \
            (model.mat_rgba[mat] if mat >= 0 else model.geom_rgba[g])
        entry = {"body": bodies.index(int(model.geom_bodyid[g])), "type": kind,
                 "size": np.round(model.geom_size[g], 6).tolist(),
                 "pos": np.round(model.geom_pos[g], 6).tolist(),
                 "quat": np.round(model.geom_quat[g], 7).tolist(),
                 "rgba": np.round(np.asarray(rgba, dtype=np.float64), 4).tolist()}
        if kind == "mesh":
            mid = int(model.geom_dataid[g])
            if mid not in mesh_index:
                v0, nv = model.mesh_vertadr[mid], model.mesh_vertnum[mid]
                f0, nf = model.mesh_faceadr[mid], model.mesh_facenum[mid]
                mesh_index[mid] = len(meshes)
                meshes.append({"vert": np.round(model.mesh_vert[v0:v0 + nv], 6).ravel().tolist(),
                               "face": model.mesh_face[f0:f0 + nf].ravel().tolist()})
            entry["mesh"] = mesh_index[mid]
        out_geoms.append(entry)
    names = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, b) or f"body{b}" for b in bodies]
    static = [bool(model.body_weldid[b] == 0) for b in bodies]  # fixed to the world
    return {"bodies": names, "static": static, "geoms": out_geoms, "meshes": meshes}


def body_poses(model: mujoco.MjModel, q: NDArray[np.float64], bodies: Sequence[str]
               ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """``xpos`` (n, nb, 3) [m] and ``xquat`` (n, nb, 4) (w, x, y, z) of ``bodies`` at each
    row of joint angles ``q`` (n, 6) [rad], from ``mj_kinematics``."""
    data = mujoco.MjData(model)
    qadr = np.array([model.jnt_qposadr[model.joint(n).id] for n in params.JOINT_NAMES])
    ids = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, b) for b in bodies]
    pos = np.empty((len(q), len(ids), 3))
    quat = np.empty((len(q), len(ids), 4))
    for k, qk in enumerate(q):
        data.qpos[qadr] = qk
        mujoco.mj_kinematics(model, data)
        pos[k] = data.xpos[ids]
        quat[k] = data.xquat[ids]
    return pos, quat


def _poses_json(pos: NDArray[np.float64], quat: NDArray[np.float64]) -> dict[str, Any]:
    n = pos.shape[0]
    return {"pos": np.round(pos.reshape(n, -1), POS_DECIMALS).tolist(),
            "quat": np.round(quat.reshape(n, -1), 6).tolist()}


def record(runs: Sequence[Any], *, fps: float = DEFAULT_FPS, scenario: str | None = None
           ) -> dict[str, Any]:
    """The replay's data: scenes (geoms per model), and per run the body poses of the arm and
    of its reference at the frame times, and the errors ``e = q_d − q`` [deg].

    Args:
        runs: SimResults (or mappings with ``time_s`` [s], ``q``, ``q_d`` [rad] and optional
            ``label``, ``controller``, ``scenario``, ``payload``/``model``) on one time axis.
        fps: frames per second of the recording [frames/s] (30 or more for smooth playback).
        scenario: the scenario the page shows first when the runs are of several (the page
            shows one scenario at a time); default the first run's.

    Returns:
        A JSON-able dict (see ``replay.js`` for how it is drawn).

    Raises:
        ValueError: no runs, a run without a log, or runs on different time axes.
    """
    if isinstance(runs, (str, bytes, Mapping)) or not isinstance(runs, Sequence) or not runs:
        raise ValueError(f"runs must be a non-empty list of runs, got {type(runs).__name__}")
    parts = [_run_parts(run, i) for i, run in enumerate(runs)]
    t0 = parts[0]["time_s"]
    for i, p in enumerate(parts[1:], start=1):
        t = p["time_s"]
        if t.shape != t0.shape or not np.allclose(t, t0, rtol=0.0, atol=1e-9):
            raise ValueError(f"runs must share one time axis: runs[{i}].time_s ({t.size} "
                             f"samples) differs from runs[0].time_s ({t0.size} samples)")
    times = frame_times(t0, fps)
    scenes: list[dict[str, Any]] = []
    ghosts: list[dict[str, Any]] = []
    ghost_keys: list[tuple[int, NDArray[np.float64]]] = []
    out_runs = []
    lo, hi = np.full(3, np.inf), np.full(3, -np.inf)
    for p in parts:
        scene = _scene(p["model"])
        if scene not in scenes:
            scenes.append(scene)
        s = scenes.index(scene)
        q = resample(p["time_s"], p["q"], times)
        pos, quat = body_poses(p["model"], q, scene["bodies"])
        lo, hi = np.minimum(lo, pos.min(axis=(0, 1))), np.maximum(hi, pos.max(axis=(0, 1)))
        run = {"label": p["label"], "controller": p["controller"], "colour": p["colour"],
               "scenario": p["scenario"], "scene": s, **_poses_json(pos, quat),
               "ghost": None, "error_deg": None}
        if p["q_d"] is not None:
            q_d = resample(p["time_s"], p["q_d"], times)
            run["error_deg"] = np.round(np.degrees(q_d - q), 3).tolist()
            key = next((j for j, (gs, gq) in enumerate(ghost_keys)
                        if gs == s and np.array_equal(gq, q_d)), None)
            if key is None:
                gpos, gquat = body_poses(p["model"], q_d, scene["bodies"])
                ghost_keys.append((s, q_d))
                ghosts.append({"scene": s, **_poses_json(gpos, gquat)})
                key = len(ghosts) - 1
            run["ghost"] = key
        out_runs.append(run)
    return {"version": 1, "fps": float(fps), "time_s": np.round(times, 6).tolist(),
            "scenario": parts[0]["scenario"] if scenario is None else str(scenario),
            "joints": list(params.JOINT_NAMES),
            "ghost_style": {"rgba": list(GHOST_RGBA), "scale": GHOST_SCALE},
            "extent_m": [np.round(lo, 3).tolist(), np.round(hi, 3).tolist()],
            "camera": _camera(parts[0]["model"]),
            "scenes": scenes, "ghosts": ghosts, "runs": out_runs}


def _camera(model: mujoco.MjModel) -> dict[str, Any]:
    """The scene's ``wide`` camera as position [m], the point it looks at [m] and its
    vertical field of view [deg] (the videos' default view), else a view from the front
    right."""
    cid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, "wide")
    if cid < 0:
        return {"pos": [1.6, -1.9, 1.4], "lookat": [0.0, 0.0, 0.9], "fovy_deg": 45.0}
    pos = np.asarray(model.cam_pos[cid], dtype=np.float64)
    rot = np.empty(9)
    mujoco.mju_quat2Mat(rot, model.cam_quat[cid])
    forward = -rot.reshape(3, 3)[:, 2]  # a camera looks along its −z axis
    # the point on the view axis at the height of the scene's centre
    centre_z = float(model.stat.center[2])
    dist = (pos[2] - centre_z) / -forward[2] if forward[2] < -1e-6 else 2.5
    return {"pos": np.round(pos, 4).tolist(),
            "lookat": np.round(pos + dist * forward, 4).tolist(),
            "fovy_deg": float(model.cam_fovy[cid])}


# --------------------------------------------------------------------------- the page block


def write_replay(out_dir: str | Path, runs: Sequence[Any], *, fps: float = DEFAULT_FPS,
                 scenario: str | None = None) -> list[Path]:
    """Record ``runs`` (see :func:`record`) and write the replay's files
    (:data:`OUTPUT_NAMES`) into ``out_dir/replay/``, each atomically; returns their paths.
    Existing files there are replaced: the caller checked its output names first."""
    data = record(runs, fps=fps, scenario=scenario)
    folder = Path(out_dir) / FOLDER
    folder.mkdir(parents=True, exist_ok=True)
    paths = [atomic_write_bytes(folder / name, _web_file(name).read_bytes())
             for name in (*VENDORED, APP)]
    text = json.dumps(data, separators=(",", ":"), allow_nan=False)
    paths.append(atomic_write_text(folder / DATA, f"window.PUMACTL_REPLAY = {text};\n"))
    return paths


def replay_html(caption: str = "") -> str:
    """The page fragment for the files :func:`write_replay` wrote: the canvas, the controls
    and the scripts (relative links into ``replay/``)."""
    cap = f"<p class=\"replay-caption\">{html.escape(caption)}</p>" if caption else ""
    return (
        '<div class="replay" id="replay">\n'
        '<div class="replay-view"><canvas id="replay-canvas" width="1200" height="560">'
        "</canvas><div class=\"replay-labels\"></div></div>\n"
        '<div class="replay-controls">'
        '<button type="button" id="replay-play">Play</button> '
        '<input type="range" id="replay-slider" min="0" max="0" value="0" step="1" '
        'aria-label="time"> <span id="replay-time">t = 0.000 s</span> '
        '<label>speed <select id="replay-speed"><option value="0.25">0.25×</option>'
        '<option value="0.5">0.5×</option><option value="1" selected>1×</option>'
        '<option value="2">2×</option></select></label> '
        '<label>layout <select id="replay-layout"><option value="side" selected>side by side'
        '</option><option value="overlay">overlaid</option></select></label> '
        '<label>scenario <select id="replay-scenario"></select></label> '
        '<label><input type="checkbox" id="replay-ghost" checked> reference</label>'
        '<span id="replay-runs"></span></div>\n'
        '<table class="replay-readout" id="replay-readout"></table>\n'
        f"{cap}"
        "<noscript>The 3D replay needs JavaScript.</noscript>\n"
        f'<script src="{FOLDER}/{VENDORED[0]}"></script>\n'
        f'<script src="{FOLDER}/{DATA}"></script>\n'
        f'<script src="{FOLDER}/{APP}"></script>\n'
        "</div>\n"
    )
