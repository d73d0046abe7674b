"""A plain MuJoCo closed loop for torque laws, independent of pumactl's step loop: what the
law tests run the laws on (the plant integrates with its own integrator; ctrl is joint torque
[N·m], the disturbance is added to the generalised forces)."""

from __future__ import annotations

from collections.abc import Callable

import mujoco
import numpy as np

from pumactl.controllers.torque import NominalModel, Reference

RefFn = Callable[[float], tuple[np.ndarray, np.ndarray, np.ndarray]]


def excitation(t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A persistently exciting reference: per joint a sum of two sines of incommensurate
    frequencies [rad/s] around the paper's goal (amplitudes 0.3-0.5 rad)."""
    centre = np.deg2rad([0.0, -45.0, 90.0, 0.0, 45.0, 0.0])
    amp = np.array([[0.5, 0.3], [0.4, 0.2], [0.4, 0.3], [0.5, 0.3], [0.5, 0.3], [0.5, 0.3]])
    w = np.array([[0.9, 2.3], [1.1, 2.9], [1.3, 2.1], [1.7, 3.1], [1.9, 2.7], [2.2, 3.7]])
    q = centre + np.sum(amp * np.sin(w * t), axis=1)
    qd = np.sum(amp * w * np.cos(w * t), axis=1)
    qdd = -np.sum(amp * w * w * np.sin(w * t), axis=1)
    return q, qd, qdd


def run(law, plant: mujoco.MjModel, nominal: mujoco.MjModel, ref: RefFn, duration_s: float,
        *, dt: float = 1e-3, tau_d: np.ndarray | None = None, q0: np.ndarray | None = None,
        every: int = 1, watch: Callable[[float, object], None] | None = None) -> dict:
    """Run ``law`` on ``plant`` for ``duration_s``; returns time, q, reference, tau."""
    plant.opt.timestep = dt
    d = mujoco.MjData(plant)
    d.qpos[:] = ref(0.0)[0] if q0 is None else q0
    d.qvel[:] = ref(0.0)[1] if q0 is None else 0.0
    if tau_d is not None:
        d.qfrc_applied[:] = tau_d
    view = NominalModel(nominal, control_period_s=dt)
    law.reset(view)
    n = int(round(duration_s / dt))
    out = np.zeros(6)
    log = {"t": np.zeros(n), "q": np.zeros((n, 6)), "q_d": np.zeros((n, 6)),
           "tau": np.zeros((n, 6))}
    for k in range(n):
        t = k * dt
        q_d, qd_d, qdd_d = ref(t)
        log["t"][k], log["q"][k], log["q_d"][k] = t, d.qpos, q_d
        if k % every == 0:
            law.torque(t, d.qpos.copy(), d.qvel.copy(), Reference(q_d, qd_d, qdd_d, t), view,
                       out)
            if watch is not None:
                watch(t, law)
        d.ctrl[:] = out
        log["tau"][k] = out
        mujoco.mj_step(plant, d)
    return log
