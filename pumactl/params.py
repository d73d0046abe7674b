"""The PUMA 560 parameter table (Armstrong–Khatib–Burdick, as Corke's ``p560m``).

This module is the single place where the robot's numbers live in Python. The MJCF model
(``assets/puma560.xml``) carries the same numbers, and the test-suite checks the
compiled MuJoCo model against this table field by field, so the two cannot drift apart.

Sources:
    * Kinematics, masses, centres of mass, inertias about the centre of mass, motor inertia
      ``Jm`` and gear ratio ``G``: Peter Corke's Robotics Toolbox for MATLAB,
      ``models/mdl_puma560akb.m`` (robot ``p560m``), which transcribes Armstrong, Khatib &
      Burdick (1986). Craig *modified* D-H convention:
      ``T_{i-1,i} = Rx(alpha_{i-1}) Tx(a_{i-1}) Rz(q_i + theta_i) Tz(d_i)``.
    * Friction: the AKB file has none. The viscous ``B`` and asymmetric Coulomb ``Tc``
      (motor side) are borrowed from Corke's standard-D-H ``models/mdl_puma560.m``, whose
      joint directions coincide with the AKB model's.

Units: metres, radians, kilograms, kg·m², N·m·s/rad (motor side for ``B``), N·m (motor side
for ``Tc``). Gravity points along −z of the base frame with magnitude 9.81 m/s².
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

GRAVITY_MPS2: float = 9.81
"""Magnitude of gravity [m/s²]; it points along −z of the base (world) frame."""

JOINT_NAMES: tuple[str, ...] = ("j1", "j2", "j3", "j4", "j5", "j6")

# Craig modified D-H: a_{i-1} [m], alpha_{i-1} [rad], d_i [m], theta offset [rad].
A_PREV_M = np.array([0.0, 0.0, 0.4318, -0.0203, 0.0, 0.0])
ALPHA_PREV_RAD = np.array([0.0, -np.pi / 2, 0.0, np.pi / 2, -np.pi / 2, np.pi / 2])
D_M = np.array([0.0, 0.2435, -0.0934, 0.4331, 0.0, 0.0])
THETA_OFFSET_RAD = np.zeros(6)

# Link masses [kg]. Link 1 has m = 0 in p560m: its centre of mass is on the joint-1 axis, so
# its mass never enters a joint torque (see LINK1_MASS_MUJOCO_KG).
MASS_KG = np.array([0.0, 17.4, 4.8, 0.82, 0.34, 0.09])
# Centre of mass in link frame i [m].
COM_M = np.array(
    [
        [0.0, 0.0, 0.0],
        [0.068, 0.006, -0.016],
        [0.0, -0.070, 0.014],
        [0.0, 0.0, -0.019],
        [0.0, 0.0, 0.0],
        [0.0, 0.0, 0.032],
    ]
)
# Principal inertias about the centre of mass, axes parallel to link frame i [kg·m²]
# (all products of inertia are zero in the AKB table).
INERTIA_DIAG_KGM2 = np.array(
    [
        [0.0, 0.0, 0.35],
        [0.130, 0.524, 0.539],
        [0.066, 0.0125, 0.066],
        [1.8e-3, 1.8e-3, 1.3e-3],
        [0.3e-3, 0.3e-3, 0.4e-3],
        [0.15e-3, 0.15e-3, 0.04e-3],
    ]
)

# Motor rotor inertia, motor side [kg·m²], and gear ratio (motor/link; sign = direction).
JM_KGM2 = np.array([291e-6, 409e-6, 299e-6, 35e-6, 35e-6, 35e-6])
GEAR_RATIO = np.array([-62.6111, 107.815, -53.7063, 76.0364, 71.923, 76.686])

# Friction borrowed from mdl_puma560 (standard D-H model), motor side.
B_MOTOR_NMS_PER_RAD = np.array([1.48e-3, 0.817e-3, 1.38e-3, 71.2e-6, 82.6e-6, 36.7e-6])
TC_POS_MOTOR_NM = np.array([0.395, 0.126, 0.132, 11.2e-3, 9.26e-3, 3.96e-3])
TC_NEG_MOTOR_NM = np.array([-0.435, -0.071, -0.105, -16.9e-3, -14.5e-3, -10.5e-3])

# MuJoCo rejects a zero body mass and an inertia that violates the triangle inequality
# (A + B >= C). Link 1's centre of mass lies on the joint-1 axis, which is fixed in the base,
# so any mass placed there, and its Ixx, Iyy, change no joint torque. These are the values
# the MJCF uses in their place.
LINK1_MASS_MUJOCO_KG = 1e-3
LINK1_INERTIA_MUJOCO_KGM2 = np.array([0.175, 0.175, 0.35])

PAYLOAD_MASS_KG: float = 6.0
"""The paper's payload: ``p560m.payload(6, [0, 0, 0.1])``."""
PAYLOAD_POS_M = np.array([0.0, 0.0, 0.1])
"""Payload position in the link-6 frame [m]."""

DEG = np.pi / 180.0
Q_ZERO_RAD = np.zeros(6)
Q_READY_RAD = np.array([0.0, -90.0, 90.0, 0.0, 0.0, 0.0]) * DEG
"""``qr`` of the toolbox: arm upright."""
Q_STRETCH_RAD = np.array([0.0, 0.0, 90.0, 0.0, 0.0, 0.0]) * DEG
"""``qs`` (``qstretch`` in ``mdl_puma560akb.m``): arm stretched out horizontally along x."""
Q_NOMINAL_RAD = np.array([0.0, -45.0, 180.0, 0.0, 45.0, 0.0]) * DEG
"""``qn``, the toolbox's nominal table-top picking pose (flange pointing down, wrist centre
in front of the robot at shoulder height, away from every singularity). ``mdl_puma560akb.m``
has none: this is ``mdl_puma560.m``'s ``[0, 45, 180, 0, 45, 0]°`` with j2 and j3 negated, as
the toolbox's two files relate their ``qr`` and ``qs`` (j3 = 180° ≡ −180°)."""
Q_GOAL_RAD = np.array([90.0, -90.0, 90.0, 45.0, 66.0, 15.0]) * DEG
"""The paper's goal ``qf = [90, −90, 90, 45, 66, 15]°``."""
Q_GOAL_PAPER_RAD = np.array([1.5709, -1.5709, 1.5709, 0.7854, 1.1519, 0.2618])
"""``qf`` as typed in the paper's Fig. 14 (radians rounded to 4 decimals)."""

JOINT_LIMITS_RAD = np.array([[-160.0, 160.0], [-225.0, 45.0], [-45.0, 225.0],
                             [-110.0, 170.0], [-100.0, 100.0], [-266.0, 266.0]]) * DEG
"""Joint ranges ``[min, max]`` [rad], (6, 2): Wang & Chen (1991) as ``mdl_puma560.m``'s
``qlim``, with j2 and j3 negated (and so swapped) for this model's joint directions, as the
toolbox's AKB and standard files relate their ``qr``. Every named pose lies inside. The
MuJoCo model does not enforce them (the paper's runs have no limits); inverse kinematics and
the references respect them."""

JOINT_SPEED_LIMIT_RAD_S = np.array([1.92, 1.51, 2.40, 5.34, 5.09, 5.74])
"""Joint speed limits [rad/s] (Corke 1996, *Visual Control of Robots*, ch. 2): the default
per-axis limits of a multi-segment reference."""

PAPER_DISTURBANCE_NM = np.array([3.95, -9.87, 0.56, -0.095, -0.122, 0.031])
"""The paper's constant joint disturbance ``tau_d`` [N·m] (10 % of the move's peak torque)."""


def armature_kgm2() -> NDArray[np.float64]:
    """Reflected rotor inertia on the link side, ``G²·Jm`` [kg·m²] (MuJoCo ``armature``)."""
    return GEAR_RATIO**2 * JM_KGM2


def viscous_nms_per_rad() -> NDArray[np.float64]:
    """Link-side viscous friction ``G²·B`` [N·m·s/rad] (MuJoCo ``damping``)."""
    return GEAR_RATIO**2 * B_MOTOR_NMS_PER_RAD


def coulomb_link_nm() -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Link-side Coulomb friction ``(|G|·Tc⁺, |G|·Tc⁻)`` [N·m] for qd > 0 and qd < 0."""
    g = np.abs(GEAR_RATIO)
    return g * TC_POS_MOTOR_NM, g * TC_NEG_MOTOR_NM


def coulomb_symmetric_nm() -> NDArray[np.float64]:
    """Symmetric Coulomb level ``|G|·(Tc⁺ − Tc⁻)/2`` [N·m] (MuJoCo ``frictionloss``).

    MuJoCo's friction loss is symmetric, so the asymmetric toolbox values are replaced by
    their mean magnitude; the offset ``|G|·(Tc⁺ + Tc⁻)/2`` is dropped (see the README's
    model card).
    """
    pos, neg = coulomb_link_nm()
    return (pos - neg) / 2.0


@dataclass(frozen=True)
class Link:
    """One link of the table, with units in the field names."""

    a_prev_m: float
    alpha_prev_rad: float
    d_m: float
    theta_offset_rad: float
    mass_kg: float
    com_m: tuple[float, float, float]
    inertia_diag_kgm2: tuple[float, float, float]


def links() -> tuple[Link, ...]:
    """The six links of the table as :class:`Link` records."""
    return tuple(
        Link(
            float(A_PREV_M[i]),
            float(ALPHA_PREV_RAD[i]),
            float(D_M[i]),
            float(THETA_OFFSET_RAD[i]),
            float(MASS_KG[i]),
            tuple(float(x) for x in COM_M[i]),
            tuple(float(x) for x in INERTIA_DIAG_KGM2[i]),
        )
        for i in range(6)
    )
