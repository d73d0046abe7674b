"""Forward and inverse kinematics of the PUMA 560 (AKB) at the flange or at a tool point.

Frames and units:
    * Poses are 4×4 homogeneous transforms in the robot's **base frame** (the D-H frame 0:
      origin on the joint-1 axis at shoulder height, z up; the MuJoCo ``base`` body, which
      sits 0.672 m above the floor), lengths in metres. The user-facing forms
      (:func:`pose_from_xyz_rpy`, the CLI) take millimetres and degrees.
    * Orientation as roll-pitch-yaw: ``R = Rz(yaw)·Ry(pitch)·Rx(roll)`` (the Robotics
      Toolbox's ``rpy2r`` default, "zyx").
    * The **flange** is the link-6 frame (D-H frame 6, the MuJoCo site ``flange``). A **tool
      point** is a point fixed in the flange frame, ``tool_m`` [m]; its frame has the
      flange's orientation.
    * Joint angles [rad], joints j1..j6, Craig modified D-H as :mod:`pumactl.dynamics`.

Closed-form inverse kinematics (:func:`ikine_a`), derived for THIS kinematics (modified D-H,
``a2 = 0.4318``, ``a3 = −0.0203``, ``d2 = 0.2435``, ``d3 = −0.0934``, ``d4 = 0.4331`` m):
the origins of frames 4, 5 and 6 coincide (a spherical wrist), so the flange position
``p`` is the wrist centre and depends on q1..q3 only:

* ``(px, py) = Rz(q1)·(X, D)`` with the lateral offset ``D = d2 + d3`` and ``X`` the reach
  in the arm plane, so ``X = ±√(px² + py² − D²)`` (**right** arm: ``X > 0`` ... see
  :data:`BRANCH_LETTERS` for how the signs map to the Toolbox's names) and
  ``q1 = atan2(py, px) − atan2(D, X)``;
* in the arm plane ``(X, −pz) = Rot(q2)·(vx, vy)`` with ``vx = a2 + a3·c3 + d4·s3``,
  ``vy = a3·s3 − d4·c3``, so ``a3·c3 + d4·s3 = (X² + pz² − a2² − a3² − d4²)/(2·a2)``
  (two elbow solutions, **up**/**down**) and ``q2 = atan2(−pz, X) − atan2(vy, vx)``;
* the wrist: ``Rx(π/2)ᵀ·R03ᵀ·R = Rz(q4)·Ry(q5)·Rz(q6)``, ZYZ Euler angles (two solutions,
  ``q5`` of either sign: the Toolbox's wrist **noflip** has ``q5 < 0`` in this model; the
  convention and its source below).

The eight branches are named as the Robotics Toolbox's ``Puma560.ikine_a`` names them
(``l``/``r`` arm, ``u``/``d`` elbow, ``n``/``f`` wrist; ``"lun"`` or ``"left-up-noflip"``);
the test-suite checks the names against the Toolbox's solutions for the same physical pose.

**The wrist letter's convention.** The arm and elbow letters are properties of q1..q3 (where
the wrist centre is), the same under every map of the Toolbox's standard-D-H angles onto this
model. The wrist letter is not: ``(q4, q5, q6)`` and ``(q4 + π, −q5, q6 + π)`` put the
flange in the same pose, so a map that only matches the flange may swap ``n`` and ``f``. The
letters here are the Toolbox's under the map that makes the two arms coincide *link by
link* (every body frame, also links 4 and 5, not only the flange; ``scripts/
make_ik_reference.py``): ``q = (q1ˢ − π, q2ˢ − π, q3ˢ − π, q4ˢ − π, π − q5ˢ, −q6ˢ)``, flange
frames related by ``diag(−1, 1, −1)``. In the Toolbox (roboticstoolbox-python 1.5.0,
``DHRobot.ikine_a``, after Paul & Zhang, IJRR 5(2) 1986) the wrist angles are the ZYZ
Euler angles of the wrist rotation, ``noflip`` the solution with the middle angle in
[0, π] (``R.eul()``; ``flip``: ``R.eul(flip=True)``), then negated because the Puma's
``links[3].alpha > 0``: ``q5ˢ ≤ 0``, so ``q5 = π − q5ˢ`` wraps to ``q5 < 0`` here. So
``n`` is the posture the Toolbox calls noflip for the same physical arm, link by link.

Numerical inverse kinematics (:func:`ikine_lm`): Levenberg–Marquardt on the 6-D pose error
with MuJoCo's Jacobians of the nominal model, inside the joint limits.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np
from numpy.typing import ArrayLike, NDArray

from pumactl import params
from pumactl._validate import finite_float, short_repr, vector
from pumactl.dynamics import fkine as _fkine_flange
from pumactl.model import pooled_data, shared_model

__all__ = [
    "BRANCHES", "IKError", "branch_of", "fkine", "ik_branches", "ik_solve", "ikine_a",
    "ikine_lm",
    "parse_branch", "pose_error", "pose_from_xyz_rpy", "tool_errors", "xyz_rpy",
]

BRANCH_LETTERS: dict[str, tuple[str, str]] = {
    "l": ("arm", "left"), "r": ("arm", "right"),
    "u": ("elbow", "up"), "d": ("elbow", "down"),
    "n": ("wrist", "noflip"), "f": ("wrist", "flip"),
}
"""The letters of a branch name and what they choose (as ``Puma560.ikine_a``'s ``config``)."""

BRANCHES: tuple[str, ...] = tuple(a + e + w for a in "lr" for e in "ud" for w in "nf")
"""The eight closed-form branches, as three letters: ``lun``, ``luf``, …, ``rdf``."""

DEFAULT_BRANCH = "lun"
"""The branch :func:`ikine_a` takes when none is named (the Toolbox's default)."""

_WORDS = {"left": "l", "right": "r", "up": "u", "down": "d", "noflip": "n", "flip": "f"}

# The kinematic constants, from the one table.
_A2, _A3 = float(params.A_PREV_M[2]), float(params.A_PREV_M[3])
_D2, _D3, _D4 = float(params.D_M[1]), float(params.D_M[2]), float(params.D_M[3])
WRIST_OFFSET_M: float = _D2 + _D3
"""Lateral offset of the wrist centre from the arm plane [m]."""
ELBOW_WRIST_ANGLE_RAD: float = math.atan2(_D4, _A3)
"""Angle of the elbow-to-wrist line against link 3's x axis [rad]."""
_D, _PHI = WRIST_OFFSET_M, ELBOW_WRIST_ANGLE_RAD  # the short names of the formulas below
_RHO = math.hypot(_A3, _D4)          # elbow-to-wrist distance [m]
_RX90T = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])  # Rx(π/2)ᵀ
REACH_M: float = math.sqrt(_D**2 + (_A2 + _RHO) ** 2)
"""Largest distance of the wrist centre from the base origin [m] (arm stretched)."""

SINGULAR_TOL: float = 1e-10
"""Below this, a closed-form term counts as singular (``|sin q5|``, the arm-plane reach
``|X|``) [m or 1]."""


class IKError(ValueError):
    """The target pose has no inverse-kinematics solution of the kind asked for (out of
    reach, singular, outside the joint limits, or the solver did not converge); the message
    names the pose and why. ``reason`` is the message without the pose; ``index`` the
    failing pose's index in a batch (:func:`ik_solve`), else ``None``."""

    def __init__(self, message: str, *, reason: str = "", index: int | None = None) -> None:
        super().__init__(message)
        self.reason = reason or message
        self.index = index


# --------------------------------------------------------------------------------------------
# poses


def homogeneous(name: str, value: ArrayLike) -> NDArray[np.float64]:
    """A finite (4, 4) rigid transform, or ``ValueError`` naming ``name``."""
    try:
        arr = np.array(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a 4x4 homogeneous transform, got "
                         f"{short_repr(value)}") from None
    if arr.shape != (4, 4):
        raise ValueError(f"{name} must be a 4x4 homogeneous transform, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite, got {short_repr(arr.tolist())}")
    r = arr[:3, :3]
    if (np.abs(r.T @ r - np.eye(3)).max() > 1e-9 or np.linalg.det(r) < 0.0
            or np.abs(arr[3] - [0.0, 0.0, 0.0, 1.0]).max() > 0.0):
        raise ValueError(f"{name} must be a rigid transform (orthonormal rotation with det +1, "
                         f"last row 0 0 0 1), got {short_repr(arr.tolist())}")
    return arr


def describe_pose(pose: NDArray[np.float64]) -> str:
    """``"x, y, z = … mm, roll, pitch, yaw = … deg"`` for messages."""
    xyz, rpy = xyz_rpy(pose)
    return (f"x, y, z = {xyz[0] * 1e3:.1f}, {xyz[1] * 1e3:.1f}, {xyz[2] * 1e3:.1f} mm, "
            f"roll, pitch, yaw = {math.degrees(rpy[0]):.1f}, {math.degrees(rpy[1]):.1f}, "
            f"{math.degrees(rpy[2]):.1f} deg")


def pose_from_xyz_rpy(xyz_m: ArrayLike, *angles: Any, rpy_rad: ArrayLike | None = None,
                      rpy_deg: ArrayLike | None = None) -> NDArray[np.float64]:
    """A pose from a position [m] and roll, pitch, yaw (``Rz(y)·Ry(p)·Rx(r)``) given by name
    with its unit: ``rpy_rad=`` [rad] or ``rpy_deg=`` [deg] (neither: no rotation).

    The angles are keyword-only: passed by position, degrees where radians were meant gave
    another pose without a word (the CLI takes degrees, this function took radians).

    Raises:
        TypeError: angles passed by position, or both ``rpy_rad`` and ``rpy_deg``.
        ValueError: not 3 finite numbers (naming the argument).
    """
    from scipy.spatial.transform import Rotation  # a slow import: here, not at the top
    if angles:
        raise TypeError("pose_from_xyz_rpy: pass the roll, pitch, yaw by name with their "
                        "unit, rpy_rad=(r, p, y) [rad] or rpy_deg=(r, p, y) [deg], not by "
                        "position")
    if rpy_rad is not None and rpy_deg is not None:
        raise TypeError("pose_from_xyz_rpy: give rpy_rad or rpy_deg, not both")
    p = vector("xyz_m", xyz_m, 3, scalar_ok=False)
    if rpy_deg is not None:
        rpy = np.radians(vector("rpy_deg", rpy_deg, 3, scalar_ok=False))
    else:
        rpy = vector("rpy_rad", (0.0, 0.0, 0.0) if rpy_rad is None else rpy_rad, 3,
                     scalar_ok=False)
    out = np.eye(4)
    out[:3, :3] = Rotation.from_euler("ZYX", rpy[::-1]).as_matrix()
    out[:3, 3] = p
    return out


def xyz_rpy(pose: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Position [m] and roll, pitch, yaw [rad] of a pose (inverse of
    :func:`pose_from_xyz_rpy`; pitch in [−π/2, π/2])."""
    from scipy.spatial.transform import Rotation  # a slow import: here, not at the top
    t = np.asarray(pose, dtype=np.float64)
    with warnings.catch_warnings():  # gimbal lock: scipy warns and sets roll = 0
        warnings.simplefilter("ignore", UserWarning)
        ypr = Rotation.from_matrix(t[:3, :3]).as_euler("ZYX")
    return t[:3, 3].copy(), ypr[::-1].copy()


def tool_offset(tool_m: ArrayLike | None) -> NDArray[np.float64]:
    """A tool point in the flange frame [m] as a (3,) array (zeros for ``None``)."""
    if tool_m is None:
        return np.zeros(3)
    return vector("tool_m", tool_m, 3, scalar_ok=False)


def fkine(q: ArrayLike, tool_m: ArrayLike | None = None) -> NDArray[np.float64]:
    """Pose of the flange, or of the tool point ``tool_m`` [m] in the flange frame.

    Args:
        q: joint angles [rad], shape (6,) or (n, 6).
        tool_m: tool point in the flange frame [m], (3,); default the flange origin.

    Returns:
        (4, 4) or (n, 4, 4) poses in the base frame [m].
    """
    t = _fkine_flange(q)
    off = tool_offset(tool_m)
    if np.any(off):
        t = t.copy()
        t[..., :3, 3] += t[..., :3, :3] @ off
    return t


def pose_error(target: ArrayLike, pose: ArrayLike
               ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The error of ``pose`` against ``target``, both (…, 4, 4): position ``p_d − p`` [m]
    and orientation as the rotation vector of ``R_d·Rᵀ`` [rad] (base frame), each (…, 3)."""
    from scipy.spatial.transform import Rotation  # a slow import: here, not at the top
    td = np.asarray(target, dtype=np.float64)
    ta = np.asarray(pose, dtype=np.float64)
    dp = td[..., :3, 3] - ta[..., :3, 3]
    r = td[..., :3, :3] @ np.swapaxes(ta[..., :3, :3], -1, -2)
    shape = r.shape[:-2]
    rv = Rotation.from_matrix(r.reshape(-1, 3, 3)).as_rotvec().reshape(*shape, 3)
    return dp, rv


def tool_errors(q: ArrayLike, q_d: ArrayLike, tool_m: ArrayLike | None = None
                ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Errors at the tool of a run: position [mm] and orientation [deg] of the tool at ``q``
    against the tool at ``q_d`` (the reference), per sample.

    Args:
        q, q_d: (n, 6) joint angles of the plant and the reference [rad].
        tool_m: tool point in the flange frame [m]; default the flange.

    Returns:
        ``(position_error_mm, orientation_error_deg)``, each (n,): ``|p_d − p|`` and the
        angle of ``R_d·Rᵀ``.
    """
    dp, rv = pose_error(fkine(q_d, tool_m), fkine(q, tool_m))
    return np.linalg.norm(dp, axis=-1) * 1e3, np.degrees(np.linalg.norm(rv, axis=-1))


# --------------------------------------------------------------------------------------------
# closed form


def parse_branch(name: str) -> str:
    """A branch name as three letters (``"lun"``): accepts ``"lun"`` (any order, the
    Toolbox's letters) or words ``"left-up-noflip"`` / ``"left,up,noflip"``.

    Raises:
        ValueError: naming the value and the valid letters and words.
    """
    if not isinstance(name, str):
        raise ValueError(f"branch must be a string such as 'lun' or 'left-up-noflip', got "
                         f"{short_repr(name)}")
    text = name.strip().lower()
    parts = [p for p in text.replace(",", "-").replace(" ", "-").split("-") if p]
    letters = "".join(_WORDS.get(p, p) for p in parts) if len(parts) > 1 else (
        _WORDS.get(text, text))
    chosen: dict[str, str] = {}
    for ch in letters:
        kind = BRANCH_LETTERS.get(ch)
        if kind is None or kind[0] in chosen:
            chosen = {}
            break
        chosen[kind[0]] = ch
    if len(chosen) != 3:
        raise ValueError(
            f"branch must name the arm (l/left, r/right), the elbow (u/up, d/down) and the "
            f"wrist (n/noflip, f/flip) once each, e.g. 'lun' or 'right-down-flip'; got "
            f"{name!r}")
    return chosen["arm"] + chosen["elbow"] + chosen["wrist"]


def _wrap(x: NDArray[np.float64] | float) -> NDArray[np.float64]:
    """Angles wrapped to (−π, π]."""
    return -np.remainder(-np.asarray(x) + np.pi, 2.0 * np.pi) + np.pi


def ik_branches(target: ArrayLike, tool_m: ArrayLike | None = None
                ) -> dict[str, NDArray[np.float64]]:
    """All eight closed-form solutions of a pose, by branch name (angles in (−π, π]).

    Joint limits are not applied here (see :func:`ikine_a`). At a wrist singularity
    (``sin q5 = 0``) only ``q4 ± q6`` is determined: ``q4`` is set to 0 (noflip) or π (flip).

    Raises:
        IKError: the pose is out of reach (naming it and the distance that fails), or the
            wrist centre lies on the shoulder-singular cylinder.
    """
    t = homogeneous("target", target)
    return {name: ik_solve(t[None], name, tool_m)[0] for name in BRANCHES}


def ik_solve(targets: ArrayLike, branch: str = DEFAULT_BRANCH,
             tool_m: ArrayLike | None = None) -> NDArray[np.float64]:
    """The closed form on one branch for many poses at once (no joint limits, angles in
    (−π, π]); see the module docstring for the derivation.

    Args:
        targets: (n, 4, 4) poses of the flange (or of the tool point) [m] (not re-checked
            for rigidity: :func:`ikine_a` checks a single pose).
        branch: a branch name (:func:`parse_branch`).
        tool_m: tool point in the flange frame [m].

    Returns:
        (n, 6) joint angles [rad].

    Raises:
        IKError: naming the first pose out of reach or shoulder-singular, and its index.
    """
    name = parse_branch(branch)
    arm, elbow, wrist = name
    t = np.asarray(targets, dtype=np.float64)
    if t.ndim != 3 or t.shape[1:] != (4, 4):
        raise ValueError(f"targets must have shape (n, 4, 4), got {t.shape}")
    off = tool_offset(tool_m)
    r = t[:, :3, :3]
    p = t[:, :3, 3] - r @ off  # flange origin = wrist centre
    px, py, pz = p[:, 0], p[:, 1], p[:, 2]
    r2 = px * px + py * py
    with np.errstate(invalid="ignore"):
        xr = np.sqrt(r2 - _D * _D)
        k = (xr * xr + pz * pz - _A2 * _A2 - _RHO * _RHO) / (2.0 * _A2)
    bad = ~(r2 >= _D * _D) | (xr < SINGULAR_TOL) | ~(np.abs(k) <= _RHO)
    if bad.any():
        i = int(np.argmax(bad))
        _unreachable(t[i], float(r2[i]), float(xr[i]) if r2[i] >= _D * _D else 0.0,
                     float(pz[i]), i if len(t) > 1 else None)
    gamma = np.arccos(np.clip(k / _RHO, -1.0, 1.0))
    x = xr if arm == "l" else -xr
    q1 = np.arctan2(py, px) - np.arctan2(_D, x)
    # which sign is "up" flips with the arm (x < 0 mirrors the arm plane), as in the
    # Toolbox's ikine_a
    q3 = _PHI + (1.0 if (elbow == "u") == (arm == "l") else -1.0) * gamma
    c3, s3 = np.cos(q3), np.sin(q3)
    q2 = np.arctan2(-pz, x) - np.arctan2(_A3 * s3 - _D4 * c3, _A2 + _A3 * c3 + _D4 * s3)
    c1, s1 = np.cos(q1), np.sin(q1)
    c23, s23 = np.cos(q2 + q3), np.sin(q2 + q3)
    r03 = np.zeros((len(t), 3, 3))  # Rz(q1)·Rx(−π/2)·Rz(q2 + q3)
    r03[:, 0, 0], r03[:, 0, 1], r03[:, 0, 2] = c1 * c23, -c1 * s23, -s1
    r03[:, 1, 0], r03[:, 1, 1], r03[:, 1, 2] = s1 * c23, -s1 * s23, c1
    r03[:, 2, 0], r03[:, 2, 1] = -s23, -c23
    w = _RX90T @ np.swapaxes(r03, 1, 2) @ r  # = Rz(q4)·Ry(q5)·Rz(q6)
    s5 = np.hypot(w[:, 0, 2], w[:, 1, 2])
    # the Toolbox's "noflip" is the solution with q5 < 0 in this model
    sg = -1.0 if wrist == "n" else 1.0
    q5 = np.arctan2(sg * s5, w[:, 2, 2])
    q4 = np.arctan2(sg * w[:, 1, 2], sg * w[:, 0, 2])
    q6 = np.arctan2(sg * w[:, 2, 1], -sg * w[:, 2, 0])
    sing = s5 < SINGULAR_TOL
    if sing.any():  # only q4 ± q6 is determined: q4 = 0 (noflip) or π (flip)
        up = w[sing, 2, 2] > 0.0
        q4s = 0.0 if wrist == "n" else math.pi
        q46 = np.where(up, np.arctan2(w[sing, 1, 0], w[sing, 1, 1]),
                       np.arctan2(w[sing, 1, 0], -w[sing, 1, 1]))
        q4[sing] = q4s
        q5[sing] = np.where(up, 0.0, math.pi)
        q6[sing] = np.where(up, q46 - q4s, q4s - q46)
    return _wrap(np.stack([q1, q2, q3, q4, q5, q6], axis=1))


def _unreachable(t: NDArray[np.float64], r2: float, xr: float, pz: float,
                 index: int | None) -> None:
    """Raise the :class:`IKError` that says why pose ``t`` has no closed-form solution."""
    what = f"pose {describe_pose(t)}" if index is None else (
        f"pose {index} ({describe_pose(t)})")
    if r2 < _D * _D:
        why = (f"is out of reach: its wrist centre is {math.sqrt(r2) * 1e3:.1f} mm from the "
               f"joint-1 axis, less than the shoulder offset d2 + d3 = {_D * 1e3:.1f} mm")
    elif xr < SINGULAR_TOL:
        why = (f"is singular: its wrist centre lies on the cylinder of radius d2 + d3 = "
               f"{_D * 1e3:.1f} mm about the joint-1 axis (shoulder singularity: the left "
               f"and right arms coincide)")
    else:
        why = (f"is out of reach: its wrist centre is {math.hypot(xr, pz) * 1e3:.1f} mm from "
               f"the shoulder in the arm plane, outside [{abs(_A2 - _RHO) * 1e3:.1f}, "
               f"{(_A2 + _RHO) * 1e3:.1f}] mm")
    raise IKError(f"{what} {why}", reason=f"{describe_pose(t)} {why}", index=index)


def joint_limits_rad() -> NDArray[np.float64]:
    """The joint ranges [rad], (6, 2) (see :data:`pumactl.params.JOINT_LIMITS_RAD`)."""
    return params.JOINT_LIMITS_RAD.copy()


def within_limits(q: ArrayLike, limits: ArrayLike | None = None) -> NDArray[np.bool_]:
    """Per joint: is ``q`` inside ``limits`` ((6, 2) [rad], default the robot's)?"""
    lim = params.JOINT_LIMITS_RAD if limits is None else np.asarray(limits, dtype=np.float64)
    qa = np.asarray(q, dtype=np.float64)
    return (qa >= lim[:, 0]) & (qa <= lim[:, 1])


def into_limits(q: NDArray[np.float64], lim: NDArray[np.float64]) -> NDArray[np.float64]:
    """``q`` with each angle moved by whole turns into its range where that is possible."""
    out = q.copy()
    for j in range(6):
        if out[j] < lim[j, 0]:
            out[j] += 2.0 * np.pi * math.ceil((lim[j, 0] - out[j]) / (2.0 * np.pi))
        elif out[j] > lim[j, 1]:
            out[j] -= 2.0 * np.pi * math.ceil((out[j] - lim[j, 1]) / (2.0 * np.pi))
    return out


def ikine_a(target: ArrayLike, branch: str = DEFAULT_BRANCH, *,
            tool_m: ArrayLike | None = None, limits: ArrayLike | None | bool = None
            ) -> NDArray[np.float64]:
    """Closed-form inverse kinematics on one named branch.

    Args:
        target: the pose of the flange (or of the tool point) in the base frame, (4, 4) [m].
        branch: ``"lun"`` (default), ``"rdf"``, … or ``"left-up-noflip"`` (see
            :func:`parse_branch`).
        tool_m: tool point in the flange frame [m]; the target is then the tool's pose.
        limits: (6, 2) joint ranges [rad]; default the robot's
            (:data:`pumactl.params.JOINT_LIMITS_RAD`); ``False`` for none. An angle outside
            its range is first moved by whole turns (q6's range spans more than one turn).

    Returns:
        q [rad], (6,): ``fkine(q, tool_m)`` equals ``target`` to round-off.

    Raises:
        IKError: out of reach, singular shoulder, or the branch's solution outside the
            joint limits (naming the joint, its angle and its range).
        ValueError: a malformed target or branch name.
    """
    name = parse_branch(branch)
    t = homogeneous("target", target)
    q = ik_branches(t, tool_m)[name]
    if limits is False:
        return q
    lim = params.JOINT_LIMITS_RAD if limits is None or limits is True else np.asarray(
        limits, dtype=np.float64)
    q = into_limits(q, lim)
    bad = ~within_limits(q, lim)
    if bad.any():
        j = int(np.argmax(bad))
        raise IKError(f"pose {describe_pose(t)} on branch {name!r} needs "
                      f"{params.JOINT_NAMES[j]} = {math.degrees(q[j]):.1f} deg, outside its "
                      f"range [{math.degrees(lim[j, 0]):.0f}, {math.degrees(lim[j, 1]):.0f}] "
                      f"deg")
    return q


def branch_of(q: ArrayLike) -> str:
    """The closed-form branch a configuration lies on (three letters, e.g. ``"lun"``)."""
    qa = vector("q", q, 6, scalar_ok=False)
    sols = ik_branches(fkine(qa))
    dist = {k: float(np.abs(_wrap(v - qa)).max()) for k, v in sols.items()}
    return min(dist, key=dist.__getitem__)


# --------------------------------------------------------------------------------------------
# numerical (Levenberg–Marquardt with MuJoCo Jacobians)


@dataclass(frozen=True)
class IKResult:
    """What :func:`ikine_lm` found: ``q`` [rad], the iterations it took and the residual
    position [m] and orientation [rad] errors."""

    q: NDArray[np.float64]
    iterations: int
    position_error_m: float
    orientation_error_rad: float


def ikine_lm(target: ArrayLike, q_init: ArrayLike | None = None, *,
             tool_m: ArrayLike | None = None, limits: ArrayLike | None | bool = None,
             model: mujoco.MjModel | None = None, tol: float = 1e-12,
             max_iter: int = 100, restarts: int = 20, seed: int = 0,
             damping: float = 1e-3) -> IKResult:
    """Numerical inverse kinematics: Levenberg–Marquardt (damped least squares with an
    adaptive damping) on the pose error, with MuJoCo's Jacobians of the nominal model.

    Each step solves ``(JᵀJ + λ·I)·Δq = Jᵀ·e`` with ``e`` the position error [m] and the
    orientation error as a rotation vector [rad] (:func:`pose_error`) and ``J`` MuJoCo's
    (``mj_jac``) at the flange or tool point; a step that lowers ``|e|`` is taken and λ
    shrinks tenfold, otherwise λ grows tenfold. Steps are clipped to the joint ranges
    (projected LM). LM is local: when a start does not converge, it starts again from a
    random configuration inside the limits (``restarts`` times, seeded), as the Toolbox's
    ``ikine_LM`` does.

    Args:
        target: (4, 4) pose of the flange (or tool point) in the base frame [m].
        q_init: first start [rad], default the nominal pose ``qn``.
        tool_m: tool point in the flange frame [m].
        limits: (6, 2) joint ranges [rad]; default the robot's; ``False`` for none.
        model: the nominal MuJoCo model (its site ``flange`` and body ``base``); default
            the robot without scene.
        tol: convergence on ``max(|e_p| [m], |e_o| [rad])``.
        max_iter: iterations per start.
        restarts: random starts after the first.
        seed: of the random starts.
        damping: initial λ.

    Returns:
        :class:`IKResult`: ``q`` with ``fkine(q, tool_m)`` equal to ``target`` within ``tol``.

    Raises:
        IKError: no start converged (naming the pose and the smallest residual left), e.g.
            an unreachable target or one beyond a joint limit.
    """
    t = homogeneous("target", target)
    off = tool_offset(tool_m)
    tol = finite_float("tol", tol, positive=True)
    lam0 = finite_float("damping", damping, positive=True)
    q = (params.Q_NOMINAL_RAD.copy() if q_init is None
         else vector("q_init", q_init, 6, scalar_ok=False).copy())
    if limits is False:
        lim = np.array([[-np.inf, np.inf]] * 6)
        box = np.array([[-np.pi, np.pi]] * 6)
    else:
        lim = params.JOINT_LIMITS_RAD if limits is None or limits is True else np.asarray(
            limits, dtype=np.float64)
        box = lim
    mdl = shared_model(scene=False) if model is None else model
    site = mujoco.mj_name2id(mdl, mujoco.mjtObj.mjOBJ_SITE, "flange")
    base = mujoco.mj_name2id(mdl, mujoco.mjtObj.mjOBJ_BODY, "base")
    jac = np.empty((6, mdl.nv))
    rng = np.random.default_rng(seed)
    best = (math.inf, math.inf)
    iterations = 0

    with pooled_data(mdl) as data:
        def error(qv: NDArray[np.float64]) -> NDArray[np.float64]:
            data.qpos[:6] = qv
            mujoco.mj_kinematics(mdl, data)
            rot = data.site_xmat[site].reshape(3, 3)
            pose = np.eye(4)
            pose[:3, :3], pose[:3, 3] = rot, data.site_xpos[site] - data.xpos[base] + rot @ off
            dp, rv = pose_error(t, pose)
            return np.concatenate([dp, rv])

        for attempt in range(int(restarts) + 1):
            if attempt:
                q = rng.uniform(box[:, 0], box[:, 1])
            q = np.clip(q, lim[:, 0], lim[:, 1])
            lam = lam0
            e = error(q)
            cost = float(e @ e)
            for _ in range(int(max_iter)):
                iterations += 1
                ep, eo = float(np.linalg.norm(e[:3])), float(np.linalg.norm(e[3:]))
                if max(ep, eo) <= tol:
                    return IKResult(q, iterations, ep, eo)
                mujoco.mj_comPos(mdl, data)
                point = data.site_xpos[site] + data.site_xmat[site].reshape(3, 3) @ off
                mujoco.mj_jac(mdl, data, jac[:3], jac[3:], point, mdl.site_bodyid[site])
                j6 = jac[:, :6]
                step = np.linalg.solve(j6.T @ j6 + lam * np.eye(6), j6.T @ e)
                q_new = np.clip(q + step, lim[:, 0], lim[:, 1])
                e_new = error(q_new)
                cost_new = float(e_new @ e_new)
                if cost_new < cost:
                    q, e, cost = q_new, e_new, cost_new
                    lam = max(lam * 0.1, 1e-12)
                else:
                    lam *= 10.0
                    error(q)  # data back at q for the next Jacobian
                    if lam > 1e10:
                        break
            ep, eo = float(np.linalg.norm(e[:3])), float(np.linalg.norm(e[3:]))
            if max(ep, eo) <= tol:
                return IKResult(q, iterations, ep, eo)
            best = min(best, (ep, eo))
    raise IKError(f"pose {describe_pose(t)}: no joint angles inside the limits reach it "
                  f"(Levenberg-Marquardt from {int(restarts) + 1} starts, {iterations} "
                  f"iterations; closest {best[0] * 1e3:.3g} mm, {math.degrees(best[1]):.3g} "
                  f"deg away)")
