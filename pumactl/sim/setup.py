"""What a closed-loop run is set up from: the plant ``MjModel`` (:func:`plant_model`, shared
read-only by :func:`shared_plant`), the reference (:func:`reference`, cached by
:func:`reference_of`) and the scenario's disturbance torques (:func:`disturbance_torques`).

The reference is ``jtraj(q0, qf)`` over ``duration_s`` (a quintic with zero boundary velocity
and acceleration), then ``qf`` held for ``hold_s``."""

from __future__ import annotations

import mujoco
import numpy as np
from numpy.typing import NDArray

from pumactl.config import RunConfig
from pumactl.model import remember
from pumactl.scenarios import Scenario
from pumactl.trajectory import jtraj


def reference(q0: NDArray[np.float64], qf: NDArray[np.float64], duration_s: float,
              time_s: NDArray[np.float64]) -> tuple[NDArray, NDArray, NDArray]:
    """``jtraj(q0, qf)`` over ``[0, duration_s]`` sampled at ``time_s``, then ``qf`` held."""
    n = len(time_s)
    q_d = np.empty((n, 6))
    qd_d = np.zeros((n, 6))
    qdd_d = np.zeros((n, 6))
    moving = time_s <= duration_s + 1e-12
    k = int(np.count_nonzero(moving))
    if moving[:k].all():  # increasing times (every caller's): slices, not masks
        moving = slice(0, k)
        still = slice(k, n)
    else:
        still = ~moving
    t_move = np.minimum(time_s[moving], duration_s)
    t_move[-1] = duration_s  # jtraj scales time by max(t): make it exactly the duration
    qm, qdm, qddm = jtraj(q0, qf, t_move)
    q_d[moving], qd_d[moving], qdd_d[moving] = qm, qdm, qddm
    q_d[still] = qf
    return q_d, qd_d, qdd_d


def reference_of(cfg: RunConfig, time_s: NDArray[np.float64]) -> tuple[NDArray, ...]:
    """``reference(...)`` of ``cfg`` as fresh arrays, plus the loop's stacked ``(q_d, qd_d)``
    (read-only). The reference depends only on q0, qf and the timing, which whole sweeps
    and tuning studies share, so the last few are kept (~1 ms of a 6 s run's set-up
    becomes three copies)."""
    key = (cfg.q0_rad.tobytes(), cfg.qf_rad.tobytes(), cfg.duration_s, cfg.hold_s, cfg.dt_s)
    hit = _REFERENCES.get(key)
    if hit is None:
        q_d, qd_d, qdd_d = reference(cfg.q0_rad, cfg.qf_rad, cfg.duration_s, time_s)
        ref = np.stack([q_d, qd_d], axis=1)
        hit = (q_d, qd_d, qdd_d, ref)
        for arr in hit:
            arr.flags.writeable = False
        remember(_REFERENCES, key, hit, 8)
    q_d, qd_d, qdd_d, ref = hit
    return q_d.copy(), qd_d.copy(), qdd_d.copy(), ref


_REFERENCES: dict[tuple, tuple[NDArray, ...]] = {}


def plant_model(scen: Scenario, cfg: RunConfig, *, visual: bool = True,
                payload_body: bool = False) -> mujoco.MjModel:
    """The plant ``MjModel`` a run steps: the scenario's plant (no scene), ``opt.timestep``
    set to ``cfg.dt_s``, MuJoCo's auto-reset off (a diverging run is reported, not silently
    reset) and, on hardware with torque limits, ``ctrlrange`` set to them (the plant
    saturates; the controller does not know). ``visual=False`` drops the (massless,
    collision-free) geoms: the same dynamics bit for bit, cheaper steps; ``payload_body``
    adds a massless payload body when there is no payload (see
    :func:`~pumactl.model.load_model`)."""
    plant = scen.plant_model(scene=False, visual=visual, payload_body=payload_body)
    plant.opt.timestep = cfg.dt_s
    plant.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_AUTORESET
    hw = cfg.hardware
    if hw.torque_limit_nm is not None:
        plant.actuator_ctrlrange[:] = np.stack([-hw.torque_limit_nm, hw.torque_limit_nm], 1)
        plant.actuator_ctrllimited[:] = 1
    return plant


def shared_plant(scen: Scenario, cfg: RunConfig) -> mujoco.MjModel:
    """:func:`plant_model` for :func:`simulate`, cached and shared **read-only** (a run only
    steps its plant; the ~0.3 ms copy per run is saved). Keyed by everything
    :func:`plant_model` reads."""
    if type(scen).plant_model is not Scenario.plant_model:  # a subclass builds its own
        return plant_model(scen, cfg)
    limit = cfg.hardware.torque_limit_nm
    key = (scen.plant_friction, scen.payload, cfg.dt_s,
           None if limit is None else tuple(limit.tolist()))
    plant = _PLANTS.get(key)
    if plant is None:
        plant = remember(_PLANTS, key, plant_model(scen, cfg), 64)
    return plant


_PLANTS: dict[tuple, mujoco.MjModel] = {}


def disturbance_torques(scen: Scenario, time_s: NDArray[np.float64]) -> NDArray[np.float64]:
    """The scenario's disturbance on the time grid, checked to be finite and (n, 6)."""
    try:
        tau = np.asarray(scen.disturbance.torques(time_s), dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"scenario {scen.name!r}: its disturbance failed: {exc}") from None
    if tau.shape != (len(time_s), 6):
        raise ValueError(f"scenario {scen.name!r}: disturbance.torques must return shape "
                         f"({len(time_s)}, 6), got {tau.shape}")
    if not np.all(np.isfinite(tau)):
        raise ValueError(f"scenario {scen.name!r}: disturbance torques must be finite")
    return tau
