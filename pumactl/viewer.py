"""``pumactl view``: the closed loop live in MuJoCo's interactive viewer, or a saved run replayed.

The viewer is ``mujoco.viewer.launch_passive``: this module steps the simulation itself (the
same control step as :func:`pumactl.simulate.simulate`: the controller reads only the
plant's ``qpos``/``qvel``, through the hardware profile, and forms its torque on the
*nominal* model) and paces it to the wall
clock (``rate`` simulated seconds per wall second; 1 = real time). The translucent cyan arm is
the reference pose ``q_d``; the gold block is the payload. A text panel shows time,
controller, scenario, disturbance and payload state and the errors ``e = q_d − q`` [deg].

Keys (besides MuJoCo's own; the letters below also flip MuJoCo's contact and island
visualisation flags, which show nothing here: the arm has no contacts):

==========  ===========================================================================
Space       pause / resume
Backspace   restart the move from ``q0`` (integrators reset)
C           next controller (PD-CTC → PID-CTC → FLC → Fuzzy PID → PD+g → …), restarting
F           force disturbance on/off (the scenario's, else the paper's ``tau_d``)
P           payload on/off (the scenario's, else the paper's 6 kg at [0, 0, 0.1] m)
==========  ===========================================================================

The viewer needs a display (a desktop, or ``xvfb-run -s "-screen 0 1280x800x24"``). The bare
model opens in MuJoCo's own viewer with ``python -m mujoco.viewer --mjcf=assets/scene.xml``.
"""

from __future__ import annotations

import json
import math
import os
import queue
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, TextIO

import mujoco
import numpy as np
from numpy.typing import NDArray

from pumactl import params
from pumactl.config import DEFAULT_DT_S, DEFAULT_DURATION_S, DEFAULT_HOLD_S, RunConfig
from pumactl.controllers.ctc import as_torque_law
from pumactl.controllers.registry import BUILTIN, get_controller, label, make_law
from pumactl.controllers.torque import NominalModel, TorqueLaw
from pumactl.frames import GHOST_RGBA, GHOST_SCALE, PAYLOAD_RGBA
from pumactl.model import PAYLOAD_BODY, Payload, load_model
from pumactl.scenarios import ConstantDisturbance, get_scenario
from pumactl.sim.result import SimResult
from pumactl.sim.setup import configure_plant, prepare
from pumactl.sim.step import ControlStep, applied_buffer, law_kernel

__all__ = ["KEYS", "LiveLoop", "ViewerError", "replay", "run_live"]

KEY_SPACE, KEY_BACKSPACE = 32, 259  # GLFW key codes
KEYS: dict[int, tuple[str, str]] = {
    KEY_SPACE: ("Space", "pause / resume"),
    KEY_BACKSPACE: ("Backspace", "restart the move"),
    ord("C"): ("C", "next controller (restarts)"),
    ord("F"): ("F", "disturbance on/off"),
    ord("P"): ("P", "payload on/off"),
}
"""Key code -> (key name, what it does)."""

MAX_RATE = 100.0
FRAME_S = 1.0 / 60.0


class ViewerError(RuntimeError):
    """The viewer cannot run here (no display, no GLFW)."""


def keys_help() -> str:
    """One line per key, for ``--help`` and the README."""
    return "; ".join(f"{name}: {what}" for name, what in KEYS.values())


def check_rate(rate: Any) -> float:
    """``rate`` [simulated s per wall s] as a float in (0, 100]; ``ValueError`` otherwise."""
    try:
        value = float(rate)
    except (TypeError, ValueError):
        raise ValueError(f"rate must be a number of simulated seconds per wall second, "
                         f"got {rate!r}") from None
    if not math.isfinite(value) or not 0.0 < value <= MAX_RATE:
        raise ValueError(f"rate must be in (0, {MAX_RATE:g}] simulated seconds per wall "
                         f"second, got {rate!r}")
    return value


def _require_display() -> None:
    if sys.platform.startswith("linux") and not (os.environ.get("DISPLAY") or
                                                  os.environ.get("WAYLAND_DISPLAY")):
        raise ViewerError("pumactl view needs a display (DISPLAY is unset): run it on a "
                          "desktop or under xvfb-run -s '-screen 0 1280x800x24' "
                          "(apt-get install xvfb); videos need no display: pumactl video")


# --------------------------------------------------------------------------- the live loop


@dataclass
class LiveLoop:
    """The closed loop, one physics step at a time, with switches the keys flip.

    It runs the serial loop's control step (:class:`~pumactl.sim.step.ControlStep`: measure
    → law → torque path) on a set-up from :func:`~pumactl.sim.setup.prepare`; only its plant
    differs: the scene model (floor, lights, cameras: the same dynamics) carrying a payload
    body that ``P`` switches on and off.

    Attributes:
        controller: a registry name (``pd``, ``pid``, ``flc``, ``fpid``, ``pdg``) or a user
            law's ``package.module:ClassName`` (an outer-loop or a torque law).
        scenario: scenario name or :class:`~pumactl.scenarios.Scenario` (what the plant
            carries and what disturbs it at the start).
        duration_s, hold_s, dt_s, control_every: timing, as in :func:`simulate` (defaults:
            :class:`~pumactl.config.RunConfig`'s).
        gains: parameters per controller name (as the CLI's gain flags and ``--params``
            give them), e.g. ``{"pd": {"kp": 400}}``; a controller without an entry runs
            on its defaults.
        q0, qf: start and goal [rad] (default: zero pose and the paper's goal).
        hardware: hardware profile (name, JSON path or profile; default ``ideal``): the live
            loop measures, delays and saturates through it as :func:`simulate` does.
        reference: a :class:`~pumactl.references.Reference` to follow instead of
            ``jtraj(q0, qf)`` (it sets q0, qf and the move's length, as in :func:`simulate`).
    """

    controller: str = "pd"
    scenario: Any = "nominal"
    duration_s: float = DEFAULT_DURATION_S
    hold_s: float = DEFAULT_HOLD_S
    dt_s: float = DEFAULT_DT_S
    control_every: int = 1
    gains: dict[str, dict[str, Any]] = field(default_factory=dict)
    q0: Any = None
    qf: Any = None
    hardware: Any = None
    reference: Any = None

    def __post_init__(self) -> None:
        pose = {k: v for k, v in (("q0", self.q0), ("qf", self.qf)) if v is not None}
        cfg = RunConfig(duration_s=self.duration_s, hold_s=self.hold_s, dt_s=self.dt_s,
                        control_every=self.control_every, hardware=self.hardware,
                        reference=self.reference, **pose)
        self.config = cfg
        self.hw = cfg.hardware
        self.controller = get_controller(self.controller).name
        self.controllers = list(BUILTIN) + ([] if self.controller in BUILTIN
                                            else [self.controller])
        """What ``C`` cycles through: the built-ins, then the controller given if it is a
        user law."""
        scen = get_scenario(self.scenario)
        self.scen = scen
        self.payload = scen.payload if scen.payload is not None else Payload.paper()
        self.model = configure_plant(load_model(scene=True, friction=scen.plant_friction,
                                                payload=self.payload), cfg)
        self.data = mujoco.MjData(self.model)
        self.setup = prepare(scen, cfg, plant=self.model)
        self.nominal = self.setup.nominal
        self.qadr = np.array([self.model.jnt_qposadr[self.model.joint(n).id]
                              for n in params.JOINT_NAMES])
        self.dofs = np.array([self.model.jnt_dofadr[self.model.joint(n).id]
                              for n in params.JOINT_NAMES])
        bid = self.model.body(PAYLOAD_BODY).id
        self._payload_body = bid
        self._payload_mass = float(self.model.body_mass[bid])
        self._payload_geoms = np.flatnonzero(self.model.geom_bodyid == bid)

        self.model.geom_rgba[self._payload_geoms] = PAYLOAD_RGBA
        self.grasp = self.setup.grasp_steps
        """``(k_grasp, k_release)`` of a ``payload_at_grasp`` scenario
        (:func:`~pumactl.sim.setup.grasp_steps`): the payload comes on before physics step
        ``k_grasp`` and off before ``k_release``, as in the serial loop; ``P`` still
        toggles it in between. ``None``: the payload is as ``P`` leaves it."""
        self.payload_on = scen.payload is not None and self.grasp is None
        self.n_steps = cfg.n_steps
        self.time_s = self.setup.time_s
        self.q0, self.qf = cfg.q0_rad, cfg.qf_rad
        self.q_d, self.qd_d, self.qdd_d = self.setup.q_d, self.setup.qd_d, self.setup.qdd_d
        own = self.setup.disturbance
        self.disturbance_on = bool(np.any(own))
        self.dist = own if self.disturbance_on else ConstantDisturbance(
            params.PAPER_DISTURBANCE_NM).torques(self.time_s)
        self.paused = False
        self.diverged = ""
        self._apply_payload()
        self.restart()

    # ---------------------------------------------------------------- switches

    def restart(self) -> None:
        """Back to ``q0`` at rest, time 0, controller state reset, the logs cleared (a
        payload held at the grasp is let go: it is picked up again at ``t_grasp``)."""
        if self.grasp is not None and self.payload_on:
            self.payload_on = False
            self._apply_payload()
        mujoco.mj_resetData(self.model, self.data)
        self.data.qpos[self.qadr] = self.q0
        mujoco.mj_forward(self.model, self.data)
        self.k = 0
        cfg, setup = self.config, self.setup
        self.law: TorqueLaw = as_torque_law(make_law(self.controller,
                                                     **self.gains.get(self.controller, {})))
        self.view = NominalModel(setup.nominal, mujoco.MjData(setup.nominal),
                                 control_period_s=cfg.ctrl_dt_s)
        self.law.reset(self.view)
        kernel = law_kernel(self.law, self.view, setup.ref, setup.qdd_ref, setup.time_s)
        self.control = ControlStep(kernel, self.hw, cfg.ctrl_dt_s,
                                   last_applied=applied_buffer(self.view, self.law))
        self.tau = np.zeros(6)
        self._state = np.zeros((2, 6))
        n_rows = self.n_steps + 1
        self._log_state = np.full((n_rows, 2, 6), np.nan)
        self._log_tau = np.full((n_rows, 6), np.nan)
        self._log_dist = np.zeros((n_rows, 6))
        self.diverged = ""

    def next_controller(self) -> str:
        names = self.controllers
        self.controller = names[(names.index(self.controller) + 1) % len(names)]
        self.restart()
        return self.controller

    def toggle_disturbance(self) -> bool:
        self.disturbance_on = not self.disturbance_on
        return self.disturbance_on

    def toggle_payload(self) -> bool:
        self.payload_on = not self.payload_on
        self._apply_payload()
        return self.payload_on

    def _apply_payload(self) -> None:
        m, d = self.model, self.data
        m.body_mass[self._payload_body] = self._payload_mass if self.payload_on else 0.0
        m.geom_rgba[self._payload_geoms, 3] = 1.0 if self.payload_on else 0.0
        qpos, qvel, t = d.qpos.copy(), d.qvel.copy(), d.time
        mujoco.mj_setConst(m, d)  # body masses changed: recompute the derived constants
        d.qpos[:], d.qvel[:], d.time = qpos, qvel, t
        mujoco.mj_forward(m, d)

    def handle_key(self, keycode: int) -> str | None:
        """Apply a key (GLFW code); returns what happened, or ``None`` for other keys."""
        if keycode == KEY_SPACE:
            self.paused = not self.paused
            return "paused" if self.paused else "running"
        if keycode == KEY_BACKSPACE:
            self.restart()
            return "restarted"
        if keycode == ord("C"):
            return f"controller {label(self.next_controller())}"
        if keycode == ord("F"):
            return f"disturbance {'on' if self.toggle_disturbance() else 'off'}"
        if keycode == ord("P"):
            return f"payload {'on' if self.toggle_payload() else 'off'}"
        return None

    # ---------------------------------------------------------------- stepping

    @property
    def t(self) -> float:
        """Simulated time [s]."""
        return self.k * self.dt_s

    def reference_at(self, k: int) -> tuple[NDArray, NDArray, NDArray]:
        i = min(k, self.n_steps)  # after the run: hold qf
        return self.q_d[i], self.qd_d[i], self.qdd_d[i]

    def step(self, n: int = 1) -> None:
        """Advance ``n`` physics steps (stops early if the state diverges). Samples ``0..N``
        of the run are logged (:meth:`result`); after the run the goal is held."""
        m, d = self.model, self.data
        run, state, tau = self.control.run, self._state, self.tau
        n_steps, every = self.n_steps, self.control_every
        grasp = self.grasp
        for _ in range(n):
            if self.diverged:
                return
            k = self.k
            if grasp is not None and k in grasp:  # grasp or release before this step
                self.payload_on = k == grasp[0]
                self._apply_payload()
            state[0] = d.qpos[self.qadr]
            state[1] = d.qvel[self.dofs]
            i = min(k, n_steps)  # after the run: the reference holds qf
            if k % every == 0:
                run(i, state, tau)
            d.ctrl[:] = tau
            dist = self.dist[i] if self.disturbance_on else 0.0
            d.qfrc_applied[self.dofs] = dist
            if k <= n_steps:
                self._log_state[k] = state
                self._log_tau[k] = tau
                self._log_dist[k] = dist
            mujoco.mj_step(m, d)
            self.k = k + 1
            if not (np.all(np.isfinite(d.qpos)) and np.all(np.isfinite(d.qvel))):
                self.diverged = f"diverged at t = {self.t:.3f} s"
                self.paused = True

    @property
    def finished(self) -> bool:
        """Every sample of the run (``0..N``) is logged: :meth:`result` is ready."""
        return self.k > self.n_steps

    def result(self) -> SimResult:
        """The run as a :class:`~pumactl.sim.result.SimResult` (the state, torque and
        disturbance as they happened since the last restart, with whatever the keys
        switched), once :attr:`finished`.

        Raises:
            ValueError: the run has not reached its last sample yet.
        """
        if not self.finished:
            raise ValueError(f"the live run is at sample {self.k} of {self.n_steps + 1}: "
                             "step past its end (t = duration + hold) first")
        cfg, setup = self.config, self.setup
        return SimResult(
            time_s=setup.time_s, q=np.ascontiguousarray(self._log_state[:, 0]),
            qd=np.ascontiguousarray(self._log_state[:, 1]), q_d=setup.q_d, qd_d=setup.qd_d,
            qdd_d=setup.qdd_d, tau=self._log_tau.copy(), disturbance=self._log_dist.copy(),
            controller=self.controller, scenario=self.scen.describe(),
            params=self.law.params(), duration_s=cfg.duration_s, hold_s=cfg.hold_s,
            dt_s=cfg.dt_s, control_every=cfg.control_every, hardware=self.hw.to_dict())

    def error_deg(self) -> NDArray[np.float64]:
        """``e = q_d − q`` now [deg]."""
        return np.degrees(self.reference_at(self.k)[0] - self.data.qpos[self.qadr])

    def status(self) -> tuple[str, str]:
        """(labels, values) for the text panel."""
        e = self.error_deg()
        labels = "time\ncontroller\nscenario\ndisturbance\npayload\nmax|e|\ne5"
        values = "\n".join([
            f"{self.t:7.3f} s" + ("  (paused)" if self.paused else ""),
            label(self.controller), self.scen.name
            + ("" if self.hw.is_ideal else f" ({self.hw.name} hardware)"),
            "on" if self.disturbance_on else "off",
            f"{self.payload.mass_kg:g} kg" if self.payload_on else "off",
            f"{np.max(np.abs(e)):8.3f} deg" if np.all(np.isfinite(e)) else self.diverged,
            f"{e[4]:+8.3f} deg" if np.all(np.isfinite(e)) else "",
        ])
        return labels, values


# --------------------------------------------------------------------------- viewer plumbing


def _ghost_into(viewer: Any, model: mujoco.MjModel, ghost: mujoco.MjData,
                q_ref: NDArray[np.float64], qadr: NDArray[np.int_],
                hide_geoms: NDArray[np.int_] | None) -> None:
    """Draw the reference arm as translucent geoms in the viewer's user scene."""
    ghost.qpos[qadr] = q_ref
    mujoco.mj_kinematics(model, ghost)
    scn = viewer.user_scn
    scn.ngeom = 0
    mujoco.mjv_addGeoms(model, ghost, mujoco.MjvOption(), mujoco.MjvPerturb(),
                        mujoco.mjtCatBit.mjCAT_DYNAMIC, scn)
    hidden = set() if hide_geoms is None else {int(i) for i in hide_geoms}
    for i in range(scn.ngeom):
        g = scn.geoms[i]
        g.rgba[:] = GHOST_RGBA
        if g.objid in hidden:
            g.rgba[3] = 0.0
        g.size[:] = np.asarray(g.size) * GHOST_SCALE
        g.matid = -1
        g.emission = 0.25
        g.castshadow = 0
        g.transparent = 1


def _frame_camera(viewer: Any, model: mujoco.MjModel, q: NDArray, q_ref: NDArray) -> None:
    """Start the viewer's free camera framed to the whole move (as the videos are)."""
    from pumactl.render import frame_run  # needs OpenGL

    w = viewer.viewport.width if viewer.viewport is not None else 1280
    h = viewer.viewport.height if viewer.viewport is not None else 800
    f = frame_run(model, q, q_ref, camera="wide", width=max(2, w), height=max(2, h))
    with viewer.lock():
        viewer.cam.type = mujoco.mjtCamera.mjCAMERA_FREE
        viewer.cam.lookat[:] = f.lookat(0)
        viewer.cam.distance = f.distance_m
        viewer.cam.azimuth = f.azimuth_deg
        viewer.cam.elevation = f.elevation_deg


class _Window:
    """The passive viewer's handle, plus the thread that runs its window: closing waits for
    that thread, so the window is gone before the interpreter shuts GLFW down."""

    def __init__(self, handle: Any, threads: list[threading.Thread]) -> None:
        self.handle = handle
        self.threads = threads

    def __getattr__(self, name: str) -> Any:
        return getattr(self.handle, name)

    def close(self) -> None:
        self.handle.close()
        for thread in self.threads:
            thread.join(timeout=10.0)


def _launch(model: mujoco.MjModel, data: mujoco.MjData, on_key: Callable[[int], None]) -> Any:
    _require_display()
    import mujoco.viewer  # opens a GLFW window: needs a display

    before = set(threading.enumerate())
    try:
        handle = mujoco.viewer.launch_passive(model, data, key_callback=on_key,
                                              show_left_ui=False, show_right_ui=False)
        return _Window(handle, [t for t in threading.enumerate() if t not in before])
    except Exception as exc:  # GLFW raises anything when it cannot open a window
        raise ViewerError(f"cannot open the MuJoCo viewer window "
                          f"({type(exc).__name__}: {' '.join(str(exc).split())[:200]}); "
                          f"DISPLAY={os.environ.get('DISPLAY', 'unset')}") from None


def _texts(viewer: Any, labels: str, values: str, keys: tuple[str, str]) -> None:
    """The status panel (top left) and the keys (bottom left); MuJoCo's font is ASCII."""
    font = mujoco.mjtFontScale.mjFONTSCALE_150
    viewer.set_texts([(font, mujoco.mjtGridPos.mjGRID_TOPLEFT, labels, values),
                      (mujoco.mjtFontScale.mjFONTSCALE_100, mujoco.mjtGridPos.mjGRID_BOTTOMLEFT,
                       *keys)])


def _keys_panel(keys: dict[int, tuple[str, str]]) -> tuple[str, str]:
    return "\n".join(k for k, _ in keys.values()), "\n".join(w for _, w in keys.values())


def overall_in_degrees(result: Any) -> dict[str, float]:
    """A run's overall metrics (:func:`pumactl.metrics.compute_metrics`) with every angle in
    degrees, as the viewer's live lines and the tables have them: ``rms_error_rad`` as
    ``rms_error_deg``, ``iae_rad_s`` as ``iae_deg_s``, …; torques [N·m] and fractions as
    they are."""
    out = {}
    for key, value in result.metrics()["overall"].items():
        if key.endswith("_rad") or key.endswith("_rad_s"):
            key = key.replace("_rad", "_deg")
            value = math.degrees(value)
        out[key] = value
    return out


def _say(out: TextIO | None, text: str) -> None:
    if out is not None:
        print(text, file=out, flush=True)


def run_live(loop: LiveLoop, *, rate: float = 1.0, once: bool = False,
             out: TextIO | None = sys.stdout) -> float:
    """Run ``loop`` in the viewer until the window closes (or, with ``once``, the run ends).

    Prints one status line per simulated second and one per key to ``out``; with ``once``,
    when the run reached its end, also ``view: run complete: {...}``: the run's overall
    metrics in degrees as the live lines (:func:`overall_in_degrees`) as one JSON object.

    Returns:
        The simulated time reached [s].

    Raises:
        ViewerError: no display or no window.
    """
    rate = check_rate(rate)
    keys: queue.SimpleQueue[int] = queue.SimpleQueue()
    viewer = _launch(loop.model, loop.data, keys.put)
    ghost = mujoco.MjData(loop.model)
    footer = _keys_panel(KEYS)
    try:
        _frame_camera(viewer, loop.model, loop.q_d, loop.q_d)
        wall0, sim0, next_report = time.perf_counter(), loop.t, 1.0
        while viewer.is_running():
            frame_start = time.perf_counter()
            while not keys.empty():
                what = loop.handle_key(keys.get())
                if what is not None:
                    _say(out, f"view: {what} at t = {loop.t:.3f} s")
                    wall0, sim0 = time.perf_counter(), loop.t
                    next_report = math.floor(loop.t) + 1.0
            if not loop.paused:
                target = sim0 + (time.perf_counter() - wall0) * rate
                n = min(max(int((target - loop.t) / loop.dt_s), 0),
                        int(0.25 * rate / loop.dt_s) + 1)
                if once:  # stop exactly at the end of the run (its last sample logged)
                    n = min(n, loop.n_steps + 1 - loop.k)
                loop.step(n)
                if loop.t < target - 0.25 * rate:  # cannot keep up: do not accumulate lag
                    wall0, sim0 = time.perf_counter(), loop.t
            else:
                wall0, sim0 = time.perf_counter(), loop.t
            while loop.t >= next_report:
                e = loop.error_deg()
                _say(out, f"view: t = {next_report:.3f} s  {label(loop.controller)}  "
                          f"{loop.scen.name}  max|e| {np.max(np.abs(e)):.3f} deg")
                next_report += 1.0
            with viewer.lock():
                _ghost_into(viewer, loop.model, ghost, loop.reference_at(loop.k)[0],
                            loop.qadr, None if loop.payload_on else loop._payload_geoms)
            _texts(viewer, *loop.status(), footer)
            viewer.sync()
            if once and loop.finished:
                break
            time.sleep(max(0.0, FRAME_S - (time.perf_counter() - frame_start)))
    finally:
        viewer.close()
    if once and loop.finished and not loop.diverged:
        _say(out, f"view: run complete: {json.dumps(overall_in_degrees(loop.result()))}")
    _say(out, f"view: closed at t = {loop.t:.3f} s")
    return loop.t


def replay(result: Any, *, rate: float = 1.0, once: bool = False,
           out: TextIO | None = sys.stdout) -> float:
    """Play a saved run (a :class:`pumactl.simulate.SimResult`, e.g. from ``run.npz``).

    Space pauses, Backspace restarts; the other keys do nothing (a replay cannot be
    changed). With ``once`` the viewer closes at the end of the log.

    Returns:
        The log time reached [s].
    """
    rate = check_rate(rate)
    scen = result.scenario if isinstance(result.scenario, dict) else {}
    desc = scen.get("payload")
    payload = Payload(float(desc["mass_kg"]), tuple(desc["pos_m"])) \
        if isinstance(desc, dict) and float(desc.get("mass_kg", 0.0)) > 0 else None
    model = load_model(scene=True, payload=payload)
    if payload is not None:
        geoms = np.flatnonzero(model.geom_bodyid == model.body(PAYLOAD_BODY).id)
        model.geom_rgba[geoms] = PAYLOAD_RGBA
    data = mujoco.MjData(model)
    qadr = np.array([model.jnt_qposadr[model.joint(n).id] for n in params.JOINT_NAMES])
    t_log = np.asarray(result.time_s, dtype=np.float64)
    q, q_d = np.asarray(result.q), np.asarray(result.q_d)
    keys: queue.SimpleQueue[int] = queue.SimpleQueue()
    viewer = _launch(model, data, keys.put)
    ghost = mujoco.MjData(model)
    name = label(result.controller)
    footer = _keys_panel({k: v for k, v in KEYS.items() if k in (KEY_SPACE, KEY_BACKSPACE)})
    paused, t, next_report = False, float(t_log[0]), float(t_log[0]) + 1.0
    try:
        _frame_camera(viewer, model, q[:: max(1, len(q) // 200)], q_d[:: max(1, len(q) // 200)])
        wall0, sim0 = time.perf_counter(), t
        while viewer.is_running():
            frame_start = time.perf_counter()
            while not keys.empty():
                code = keys.get()
                if code == KEY_SPACE:
                    paused = not paused
                    _say(out, f"view: {'paused' if paused else 'running'} at t = {t:.3f} s")
                elif code == KEY_BACKSPACE:
                    t, next_report = float(t_log[0]), float(t_log[0]) + 1.0
                    _say(out, "view: restarted")
                wall0, sim0 = time.perf_counter(), t
            if not paused:
                t = min(float(t_log[-1]), sim0 + (time.perf_counter() - wall0) * rate)
            else:
                wall0, sim0 = time.perf_counter(), t
            qk = np.array([np.interp(t, t_log, q[:, j]) for j in range(6)])
            rk = np.array([np.interp(t, t_log, q_d[:, j]) for j in range(6)])
            data.qpos[qadr] = qk
            data.time = t
            mujoco.mj_forward(model, data)
            while t >= next_report:
                _say(out, f"view: t = {next_report:.3f} s  replay {name}")
                next_report += 1.0
            with viewer.lock():
                _ghost_into(viewer, model, ghost, rk, qadr, None)
            e = np.degrees(rk - qk)
            _texts(viewer, "time\ncontroller\nscenario\nmax|e|\ne5",
                   f"{t:7.3f} s{'  (paused)' if paused else ''}\n{name}\n"
                   f"{scen.get('name', '?')} (replay)\n{np.max(np.abs(e)):8.3f} deg\n"
                   f"{e[4]:+8.3f} deg",
                   footer)
            viewer.sync()
            if t >= float(t_log[-1]):
                if once:
                    break
            time.sleep(max(0.0, FRAME_S - (time.perf_counter() - frame_start)))
    finally:
        viewer.close()
    end = "end of the log" if t >= float(t_log[-1]) else "closed"
    _say(out, f"view: {end} at t = {t:.3f} s")
    return t

