"""Named scenarios: what the plant carries and what disturbs it.

A scenario says how the *plant* differs from the *nominal* model the controller believes in.
The paper's four (``nominal``, ``disturbance``, ``payload``, ``disturbance+payload``) run on a
friction-free plant, as the toolbox's ``p560m`` is; ``friction`` switches the borrowed
friction on in the plant only.

Disturbances are joint torques [N·m] added to the plant through ``qfrc_applied`` (positive
along the joint axis, like ``ctrl``). Each kind evaluates to a ``(n, 6)`` array over the
simulation's time grid before the run starts, so the step loop only copies a row per step.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pumactl import params
from pumactl._validate import finite_float, vector
from pumactl.model import Payload, load_model, shared_model


class Disturbance:
    """Base class: joint torques [N·m] as a function of time [s]."""

    kind = "none"

    def torques(self, time_s: NDArray[np.float64]) -> NDArray[np.float64]:
        """Torque on each joint at each time, shape ``(len(time_s), 6)`` [N·m]."""
        return np.zeros((len(time_s), 6))

    def describe(self) -> dict:
        """Plain-data description (JSON-ready)."""
        return {"kind": self.kind}


class ConstantDisturbance(Disturbance):
    """A constant torque for the whole run (the paper's ``tau_d``).

    Args:
        amplitude_nm: torque per joint [N·m] (scalar or 6 values).
    """

    kind = "constant"

    def __init__(self, amplitude_nm: ArrayLike = params.PAPER_DISTURBANCE_NM) -> None:
        self.amplitude_nm = vector("amplitude_nm", amplitude_nm)

    def torques(self, time_s: NDArray[np.float64]) -> NDArray[np.float64]:
        return np.broadcast_to(self.amplitude_nm, (len(time_s), 6)).copy()

    def describe(self) -> dict:
        return {"kind": self.kind, "amplitude_nm": self.amplitude_nm.tolist()}


class StepDisturbance(ConstantDisturbance):
    """Zero until ``t_step_s``, then a constant torque.

    Args:
        amplitude_nm: torque per joint after the step [N·m].
        t_step_s: time of the step [s], ≥ 0.
    """

    kind = "step"

    def __init__(self, amplitude_nm: ArrayLike = params.PAPER_DISTURBANCE_NM,
                 t_step_s: float = 2.5) -> None:
        super().__init__(amplitude_nm)
        self.t_step_s = finite_float("t_step_s", t_step_s, nonnegative=True)

    def torques(self, time_s: NDArray[np.float64]) -> NDArray[np.float64]:
        return (time_s >= self.t_step_s)[:, None] * self.amplitude_nm[None, :]

    def describe(self) -> dict:
        return {**super().describe(), "t_step_s": self.t_step_s}


class SineDisturbance(ConstantDisturbance):
    """``amplitude · sin(2π·f·t + phase)`` per joint.

    Args:
        amplitude_nm: amplitude per joint [N·m].
        frequency_hz: frequency [Hz], > 0.
        phase_rad: phase per joint [rad].
    """

    kind = "sine"

    def __init__(self, amplitude_nm: ArrayLike = params.PAPER_DISTURBANCE_NM,
                 frequency_hz: float = 1.0, phase_rad: ArrayLike = 0.0) -> None:
        super().__init__(amplitude_nm)
        self.frequency_hz = finite_float("frequency_hz", frequency_hz, positive=True)
        self.phase_rad = vector("phase_rad", phase_rad)

    def torques(self, time_s: NDArray[np.float64]) -> NDArray[np.float64]:
        arg = 2.0 * np.pi * self.frequency_hz * time_s[:, None] + self.phase_rad[None, :]
        return self.amplitude_nm[None, :] * np.sin(arg)

    def describe(self) -> dict:
        return {**super().describe(), "frequency_hz": self.frequency_hz,
                "phase_rad": self.phase_rad.tolist()}


class NoiseDisturbance(ConstantDisturbance):
    """Seeded band-limited noise: white Gaussian noise through a 4th-order Butterworth
    low-pass filter, scaled so that each joint's RMS equals its amplitude.

    Args:
        amplitude_nm: RMS torque per joint [N·m].
        bandwidth_hz: cut-off frequency [Hz], > 0 and below the Nyquist rate of the grid.
        seed: seed of the generator; the same seed and time grid give the same torques.
    """

    kind = "noise"

    def __init__(self, amplitude_nm: ArrayLike = params.PAPER_DISTURBANCE_NM,
                 bandwidth_hz: float = 5.0, seed: int = 0) -> None:
        super().__init__(amplitude_nm)
        self.bandwidth_hz = finite_float("bandwidth_hz", bandwidth_hz, positive=True)
        if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
            raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
        self.seed = int(seed)

    def torques(self, time_s: NDArray[np.float64]) -> NDArray[np.float64]:
        from scipy import signal  # SciPy is a slow import: only for a noise disturbance

        n = len(time_s)
        if n < 2:
            return np.zeros((n, 6))
        dt = float(time_s[1] - time_s[0])
        nyquist = 0.5 / dt
        if self.bandwidth_hz >= nyquist:
            raise ValueError(
                f"bandwidth_hz must be below the Nyquist rate {nyquist:g} Hz of the "
                f"time step, got {self.bandwidth_hz}"
            )
        # Causal filter run over a warm-up of 20 cut-off periods that is then discarded, so
        # the noise is stationary from t = 0 (no filter start-up transient).
        warm = int(np.ceil(20.0 / (self.bandwidth_hz * dt)))
        rng = np.random.default_rng(self.seed)
        white = rng.standard_normal((n + warm, 6))
        sos = signal.butter(4, self.bandwidth_hz / nyquist, output="sos")
        coloured = signal.sosfilt(sos, white, axis=0)[warm:]
        rms = np.sqrt(np.mean(coloured**2, axis=0))
        return coloured / rms * self.amplitude_nm[None, :]

    def describe(self) -> dict:
        return {**super().describe(), "bandwidth_hz": self.bandwidth_hz, "seed": self.seed}


@dataclass(frozen=True)
class Scenario:
    """What the plant is and what disturbs it; the nominal model is separate.

    Attributes:
        name: registry key.
        description: one sentence for humans.
        payload: payload welded to the plant's link 6 (never to the nominal model).
        disturbance: torques added to the plant through ``qfrc_applied``.
        plant_friction: the plant has the borrowed joint friction.
        nominal_friction: the controller's nominal model has it too.
        payload_at_grasp: the payload is on the plant only while the run's reference holds
            it: from its ``t_grasp`` to its ``t_release``
            (:attr:`~pumactl.references.Reference.grasp_s`, e.g.
            :func:`~pumactl.references.pick_and_place`), a massless body at the same place
            before and after; never on the nominal model, so the controller does not know
            (as the paper's payload). Needs a payload, and a reference that grasps when the
            run is set up (:func:`pumactl.sim.setup.prepare` says which is missing).
            ``False`` (default): the payload is there for the whole run.
    """

    name: str
    description: str
    payload: Payload | None = None
    disturbance: Disturbance = field(default_factory=Disturbance)
    plant_friction: bool = False
    nominal_friction: bool = False
    payload_at_grasp: bool = False

    def __post_init__(self) -> None:
        for name in ("name", "description"):
            if not isinstance(getattr(self, name), str):
                raise ValueError(f"{name} must be a string, got {getattr(self, name)!r}")
        if self.payload is not None and not isinstance(self.payload, Payload):
            raise ValueError(f"payload must be a Payload or None, got {self.payload!r}")
        if not isinstance(self.disturbance, Disturbance):
            raise ValueError(f"disturbance must be a Disturbance (e.g. ConstantDisturbance), "
                             f"got {self.disturbance!r}")
        for name in ("plant_friction", "nominal_friction", "payload_at_grasp"):
            if not isinstance(getattr(self, name), (bool, np.bool_)):
                raise ValueError(f"{name} must be True or False, got {getattr(self, name)!r}")
        if self.payload_at_grasp and (self.payload is None or self.payload.mass_kg == 0.0):
            raise ValueError(f"scenario {self.name!r}: payload_at_grasp needs a payload of "
                             f"mass > 0 kg to grasp, got payload={self.payload!r}")

    def plant_model(self, *, scene: bool = True, visual: bool = True,
                    payload_body: bool = False):
        """A fresh plant ``MjModel`` for this scenario (``visual``, ``payload_body``: see
        :func:`~pumactl.model.load_model`), carrying the payload (with
        ``payload_at_grasp``: the plant while it is held; :meth:`released_plant_model` the
        one before and after)."""
        return load_model(scene=scene, friction=self.plant_friction, payload=self.payload,
                          visual=visual, payload_body=payload_body)

    def released_plant_model(self, *, scene: bool = True, visual: bool = True):
        """The plant when the payload is not held: :meth:`plant_model` with a massless
        payload body at the payload's place, so both give ``MjData`` one layout (with
        ``visual=False``: the held payload's visual block is a geom the massless body
        lacks)."""
        where = (0.0, 0.0, 0.1) if self.payload is None else tuple(self.payload.pos_m)
        return load_model(scene=scene, friction=self.plant_friction,
                          payload=Payload(0.0, where), visual=visual, payload_body=True)

    def nominal_model(self, *, shared: bool = False):
        """A fresh nominal ``MjModel``: no payload, friction as ``nominal_friction``.
        ``shared=True``: the cached compiled model itself, read-only (see
        :func:`~pumactl.model.shared_model`)."""
        if shared:
            return shared_model(scene=False, friction=self.nominal_friction)
        return load_model(scene=False, friction=self.nominal_friction)

    def describe(self) -> dict:
        """Plain-data description (JSON-ready)."""
        return {
            "name": self.name,
            "description": self.description,
            "payload": None if self.payload is None else
            {"mass_kg": self.payload.mass_kg, "pos_m": self.payload.pos_m.tolist()},
            "disturbance": self.disturbance.describe(),
            "plant_friction": self.plant_friction,
            "nominal_friction": self.nominal_friction,
            # only when set: every other scenario's description reads as before
            **({"payload_at_grasp": True} if self.payload_at_grasp else {}),
        }


SCENARIOS: dict[str, Callable[[], Scenario]] = {
    "nominal": lambda: Scenario(
        "nominal", "Plant equals the nominal model: no payload, no disturbance, no friction."),
    "disturbance": lambda: Scenario(
        "disturbance",
        "The paper's constant joint torque tau_d = [3.95 -9.87 0.56 -0.095 -0.122 0.031] N·m "
        "on the plant for the whole run.",
        disturbance=ConstantDisturbance(params.PAPER_DISTURBANCE_NM)),
    "payload": lambda: Scenario(
        "payload", "A 6 kg point mass at [0, 0, 0.1] m in the link-6 frame of the plant only.",
        payload=Payload.paper()),
    "disturbance+payload": lambda: Scenario(
        "disturbance+payload", "The paper's tau_d and the 6 kg payload together.",
        payload=Payload.paper(), disturbance=ConstantDisturbance(params.PAPER_DISTURBANCE_NM)),
    "friction": lambda: Scenario(
        "friction",
        "Plant has the borrowed viscous and Coulomb joint friction; the nominal model has none.",
        plant_friction=True),
    "step": lambda: Scenario(
        "step", "The paper's tau_d switched on as a step at t = 2.5 s.",
        disturbance=StepDisturbance(params.PAPER_DISTURBANCE_NM, 2.5)),
    "sine": lambda: Scenario(
        "sine", "A 1 Hz sinusoidal joint torque with the paper's tau_d as amplitude.",
        disturbance=SineDisturbance(params.PAPER_DISTURBANCE_NM, 1.0)),
    "noise": lambda: Scenario(
        "noise", "Band-limited (5 Hz) Gaussian joint torque, RMS = |tau_d|, seed 0.",
        disturbance=NoiseDisturbance(np.abs(params.PAPER_DISTURBANCE_NM), 5.0, 0)),
}
"""Registry of named scenarios; each entry builds a fresh :class:`Scenario`."""

PAPER_SCENARIOS: tuple[str, ...] = ("nominal", "disturbance", "payload", "disturbance+payload")

DEFAULT_SCENARIOS: dict[str, str] = {"simulate": "nominal", "video": "disturbance+payload",
                                     "view": "disturbance+payload"}
"""The scenario each command runs when none is named: ``simulate`` the paper's nominal plant
(its default run); ``video`` and ``view`` the paper's hardest case, where the laws differ most
visibly. Each says which it took when it was not named."""


def get_scenario(name: str | Scenario) -> Scenario:
    """A scenario by name (or the scenario itself).

    Raises:
        ValueError: for an unknown name; the message lists the valid ones.
    """
    if isinstance(name, Scenario):
        return name
    if not isinstance(name, str) or name not in SCENARIOS:
        raise ValueError(f"unknown scenario {name!r}; valid: {', '.join(SCENARIOS)}")
    return SCENARIOS[name]()
