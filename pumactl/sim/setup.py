"""What a closed-loop run is set up from: the plant ``MjModel`` (:func:`plant_model`, shared
read-only by :func:`shared_plant`), the reference (:func:`reference`, cached by
:func:`reference_of`) and the scenario's disturbance torques (:func:`disturbance_torques`);
:func:`prepare` gathers them (and the nominal model) for every loop.

**A payload held between grasp and release** (a scenario with ``payload_at_grasp`` on a
reference that grasps, e.g. the pick-and-place): the plant changes mid-run. The run steps
the *released* plant (a massless payload body at the payload's place) until ``t_grasp``,
the plant carrying the payload from the first sample at or after ``t_grasp`` to the first
at or after ``t_release``, then the released one again (:func:`grasp_steps`). The two are
separately compiled models of one ``MjData`` layout (no geoms), so a loop switches the
model it steps its data with between two physics steps (:attr:`Setup.plant_events`); the
state carries over untouched and every derived constant (subtree masses and the like) is
the compiler's. The nominal model never changes: the controller is not told.

The reference is ``jtraj(q0, qf)`` over ``duration_s`` (a quintic with zero boundary velocity
and acceleration), or the run's :class:`~pumactl.references.Reference`, then ``qf`` held for
``hold_s``."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np
from numpy.typing import NDArray

from pumactl.config import RunConfig
from pumactl.model import remember
from pumactl.references import joint_move_samples
from pumactl.scenarios import Scenario


def reference(q0: NDArray[np.float64], qf: NDArray[np.float64], duration_s: float,
              time_s: NDArray[np.float64]) -> tuple[NDArray, NDArray, NDArray]:
    """``jtraj(q0, qf)`` over ``[0, duration_s]`` sampled at ``time_s``, then ``qf`` held
    (:func:`pumactl.references.joint_move_samples`)."""
    return joint_move_samples(q0, qf, duration_s, time_s)


def reference_samples(cfg: RunConfig, time_s: NDArray[np.float64]
                      ) -> tuple[NDArray, NDArray, NDArray]:
    """The run's reference ``(q_d, qd_d, qdd_d)`` at ``time_s``: ``cfg.reference`` sampled,
    or the paper's ``jtraj(q0, qf)`` when it has none."""
    if cfg.reference is not None:
        return cfg.reference.sample(time_s)
    return reference(cfg.q0_rad, cfg.qf_rad, cfg.duration_s, time_s)


def reference_of(cfg: RunConfig, time_s: NDArray[np.float64], *,
                 with_qdd: bool = False) -> tuple[NDArray, ...]:
    """``reference(...)`` of ``cfg`` as fresh arrays, plus the loop's stacked ``(q_d, qd_d)``
    (read-only) and, with ``with_qdd``, a read-only ``qdd_d``. The reference depends only on
    q0, qf, the timing and ``cfg.reference``, which whole sweeps and tuning studies share, so
    the last few are kept (~1 ms of a 6 s run's set-up becomes three copies)."""
    key = (cfg.q0_rad.tobytes(), cfg.qf_rad.tobytes(), cfg.duration_s, cfg.hold_s, cfg.dt_s,
           cfg.reference)
    hit = _REFERENCES.get(key)
    if hit is None:
        q_d, qd_d, qdd_d = reference_samples(cfg, time_s)
        ref = np.stack([q_d, qd_d], axis=1)
        hit = (q_d, qd_d, qdd_d, ref)
        for arr in hit:
            arr.flags.writeable = False
        remember(_REFERENCES, key, hit, 8)
    q_d, qd_d, qdd_d, ref = hit
    if with_qdd:
        return q_d.copy(), qd_d.copy(), qdd_d.copy(), ref, qdd_d
    return q_d.copy(), qd_d.copy(), qdd_d.copy(), ref


_REFERENCES: dict[tuple, tuple[NDArray, ...]] = {}


def reference_rows(cfg: RunConfig, time_s: NDArray[np.float64]) -> tuple[list, list]:
    """The read-only rows of :func:`reference_of`'s stacked ``(q_d, qd_d)`` and of ``qdd_d``
    as two lists of views, cached with the reference: a list item costs ~15 ns where
    indexing the array costs ~150 ns, twice per control step of the serial loop. Building
    them costs about what one run saves, so a config's second run onwards gains."""
    _, _, _, ref, qdd = reference_of(cfg, time_s, with_qdd=True)
    key = (id(ref), id(qdd))
    hit = _ROWS.get(key)
    if hit is None or hit[0] is not ref or hit[1] is not qdd:
        hit = remember(_ROWS, key, (ref, qdd, list(ref), list(qdd)), 8)
    return hit[2], hit[3]


_ROWS: dict[tuple, tuple] = {}
"""Row lists by the ids of the cached arrays; each entry holds its arrays, so an id is
never reused while its entry lives."""


def plant_model(scen: Scenario, cfg: RunConfig, *, visual: bool = True,
                payload_body: bool = False) -> mujoco.MjModel:
    """The plant ``MjModel`` a run steps: the scenario's plant (no scene), ``opt.timestep``
    set to ``cfg.dt_s``, MuJoCo's auto-reset off (a diverging run is reported, not silently
    reset) and, on hardware with torque limits, ``ctrlrange`` set to them (the plant
    saturates; the controller does not know). ``visual=False`` drops the (massless,
    collision-free) geoms: the same dynamics bit for bit, cheaper steps; ``payload_body``
    adds a massless payload body when there is no payload (see
    :func:`~pumactl.model.load_model`)."""
    return configure_plant(scen.plant_model(scene=False, visual=visual,
                                            payload_body=payload_body), cfg)


def configure_plant(plant: mujoco.MjModel, cfg: RunConfig) -> mujoco.MjModel:
    """Make ``plant`` (edited in place, returned) the plant of a run of ``cfg``:
    ``opt.timestep = cfg.dt_s``, MuJoCo's auto-reset off and, on hardware with torque
    limits, ``ctrlrange`` set to them. What :func:`plant_model` and the viewer's scene plant
    share."""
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


_PLANTS: dict[tuple, Any] = {}


def grasp_steps(scen: Scenario, cfg: RunConfig) -> tuple[int, int] | None:
    """``(k_grasp, k_release)``: the physics steps over which a ``payload_at_grasp``
    scenario's payload is on the plant, ``k_grasp ≤ k < k_release`` (step ``k`` integrates
    ``[t_k, t_k+1)``; ``k_grasp`` is the first sample at or after the reference's
    ``t_grasp``, ``k_release`` the first at or after its ``t_release``); ``None`` for any
    other scenario (the payload, if any, is there all along).

    Raises:
        ValueError: ``payload_at_grasp`` on a run whose reference does not grasp (names the
            scenario, the reference and what is expected).
    """
    if not scen.payload_at_grasp:
        return None
    ref = cfg.reference
    window = None if ref is None else ref.grasp_s
    if window is None:
        what = "the paper's jtraj(q0, qf)" if ref is None else ref.describe()
        raise ValueError(
            f"scenario {scen.name!r} holds its payload from the grasp to the release "
            f"(payload_at_grasp), so the reference must grasp (Reference.grasp_s, e.g. "
            f"references.pick_and_place(); CLI --path pick-and-place), got {what}")
    time_s = cfg.time_s
    k0, k1 = (int(np.searchsorted(time_s, t - 1e-9)) for t in window)
    return k0, max(k1, k0 + 1)


def grasp_plants(scen: Scenario, cfg: RunConfig) -> tuple[mujoco.MjModel, mujoco.MjModel]:
    """``(released, held)``: the plant of a ``payload_at_grasp`` run without and with its
    payload (:meth:`~pumactl.scenarios.Scenario.released_plant_model`,
    :meth:`~pumactl.scenarios.Scenario.plant_model`; no geoms, so both give ``MjData`` one
    layout), made as :func:`plant_model`, cached and shared **read-only**."""
    limit = cfg.hardware.torque_limit_nm
    key = ("grasp", type(scen), scen.plant_friction, scen.payload, cfg.dt_s,
           None if limit is None else tuple(limit.tolist()))
    hit = _PLANTS.get(key)
    if hit is None:
        released = configure_plant(scen.released_plant_model(scene=False, visual=False), cfg)
        held = configure_plant(scen.plant_model(scene=False, visual=False), cfg)
        hit = remember(_PLANTS, key, (released, held), 64)
    return hit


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


@dataclass(frozen=True)
class Setup:
    """Everything a closed-loop run is set up from (:func:`prepare`), for the serial loop,
    the lockstep loop and the viewer alike.

    Attributes:
        scenario: the :class:`~pumactl.scenarios.Scenario`.
        config: the :class:`~pumactl.config.RunConfig`.
        plant: the plant ``MjModel`` (:func:`shared_plant`: shared, **read-only**; or the one
            given to :func:`prepare`).
        nominal: the controller's nominal ``MjModel`` (never the plant; read-only).
        time_s: (N+1,) sample times [s].
        q_d, qd_d, qdd_d: (N+1, 6) the reference [rad, rad/s, rad/s²] (fresh arrays, the
            result's).
        ref: (N+1, 2, 6) the stacked ``(q_d, qd_d)``, read-only (what the loops index).
        qdd_ref: (N+1, 6) ``qdd_d``, read-only (what the loops index).
        ref_rows, qdd_rows: ``ref`` and ``qdd_ref`` as lists of their rows
            (:func:`reference_rows`: cheaper to index per step).
        disturbance: (N+1, 6) the scenario's disturbance torque [N·m] on the grid.
        grasp_steps: ``(k_grasp, k_release)`` of a ``payload_at_grasp`` run
            (:func:`grasp_steps`), else ``None``.
        plant_events: ``((k, model), ...)``, increasing ``k``: from physics step ``k`` on, the
            loop steps ``model`` instead of :attr:`plant` (the held and the released plant
            of :func:`grasp_plants`); empty for a run whose plant never changes, and when
            :func:`prepare` was given the plant (its owner applies :attr:`grasp_steps`
            itself, as the viewer does).
    """

    scenario: Scenario
    config: RunConfig
    plant: mujoco.MjModel
    nominal: mujoco.MjModel
    time_s: NDArray[np.float64]
    q_d: NDArray[np.float64]
    qd_d: NDArray[np.float64]
    qdd_d: NDArray[np.float64]
    ref: NDArray[np.float64]
    qdd_ref: NDArray[np.float64]
    disturbance: NDArray[np.float64]
    ref_rows: list
    qdd_rows: list
    grasp_steps: tuple[int, int] | None = None
    plant_events: tuple[tuple[int, mujoco.MjModel], ...] = ()

    @property
    def has_disturbance(self) -> bool:
        return bool(np.any(self.disturbance))


def prepare(scenario: Scenario, config: RunConfig, *, plant: mujoco.MjModel | None = None,
            nominal: mujoco.MjModel | None = None) -> Setup:
    """Plant, nominal model, reference and disturbance of a run of ``scenario`` under
    ``config``: the one set-up of every loop.

    Args:
        scenario: the scenario (plant payload and friction, disturbance, nominal friction).
        config: timing, start and goal, hardware.
        plant: the plant to step instead of :func:`shared_plant`'s (the viewer's scene
            model, the lockstep loop's lean one); it must have ``config``'s timestep. For
            a ``payload_at_grasp`` run the default is :func:`grasp_plants`' released plant
            with the switches to the held one and back in ``plant_events``.
        nominal: the controller's model instead of the scenario's nominal model (a sweep's
            mass error).

    Raises:
        ValueError: a plant of another timestep, a nominal model that is not 6-dof, a bad
            disturbance (named), ``payload_at_grasp`` without a reference that grasps.
    """
    steps = grasp_steps(scenario, config)
    events: tuple[tuple[int, mujoco.MjModel], ...] = ()
    if plant is None and steps is not None:
        plant, held = grasp_plants(scenario, config)
        events = ((steps[0], held), (steps[1], plant))
    elif plant is None:
        plant = shared_plant(scenario, config)
    elif plant.opt.timestep != config.dt_s:
        raise ValueError(f"plant timestep {plant.opt.timestep:g} s differs from the run's "
                         f"dt_s = {config.dt_s:g} s")
    if nominal is None:
        nominal = scenario.nominal_model(shared=type(scenario).nominal_model is
                                         Scenario.nominal_model)
    if not isinstance(nominal, mujoco.MjModel):
        raise ValueError(f"nominal must be a mujoco.MjModel, got {type(nominal).__name__}")
    if nominal.nv != 6:
        raise ValueError(f"nominal model must have 6 dofs, got nv={nominal.nv}")
    time_s = config.time_s
    q_d, qd_d, qdd_d, ref, qdd_ref = reference_of(config, time_s, with_qdd=True)
    dist = np.ascontiguousarray(disturbance_torques(scenario, time_s), dtype=np.float64)
    ref_rows, qdd_rows = reference_rows(config, time_s)
    return Setup(scenario, config, plant, nominal, time_s, q_d, qd_d, qdd_d, ref, qdd_ref,
                 dist, ref_rows, qdd_rows, grasp_steps=steps, plant_events=events)
