"""References as objects: what the arm is asked to follow, sampled by the closed loop.

A :class:`Reference` gives the desired joint state ``(q, q̇, q̈)`` [rad, rad/s, rad/s²] at any
times ``t ≥ 0`` [s] (:meth:`Reference.sample`, arrays of shape (n, 6)); after its
``duration_s`` it holds its last configuration at rest. Kinds (:data:`KINDS`):

* ``joint`` (:class:`JointMove`): the paper's quintic ``jtraj(q0, qf)`` — bit for bit what
  the loop ran before references were objects (the default run).
* ``multi`` (:class:`MultiSegment`, like the Toolbox's ``mstraj``): through joint-space via
  points, each segment at the speed of its slowest axis under per-axis speed limits (default
  the PUMA's, :data:`pumactl.params.JOINT_SPEED_LIMIT_RAD_S`), with quintic blends of
  ``blend_s`` at the via points (passed near, not through, as ``mstraj``'s).
* ``cartesian`` (:class:`CartesianPolyline`, like ``ctraj``): straight lines between tool
  poses, position along a rest-to-rest quintic, orientation by quaternion slerp; a closed
  polyline is a square or any polygon; a pick-and-place is a polyline too.
* ``circle`` (:class:`CartesianCircle`): a circle in a plane at a fixed tool orientation,
  the angle along a rest-to-rest quintic (``laps`` turns).

The Cartesian kinds are turned into joint references by closed-form inverse kinematics on
one branch (:func:`pumactl.kinematics.ik_solve`), ``q̇ = J⁻¹·[v; ω]`` and
``q̈ = J⁻¹·([a; α] − J̇·q̇)`` with MuJoCo's Jacobians (``mj_jac``, ``mj_jacDot``) at the tool
point. On construction the whole path is checked at :data:`CHECK_DT_S`: continuous (no branch
flip, no turn of a joint wrapped), inside the joint ranges and under the joint speed limits,
else :class:`~pumactl.kinematics.IKError` names the time, the pose and the reason (the nearest
singularity when the speed is what fails).

Poses are in the base frame [m] (see :mod:`pumactl.kinematics`).
"""

from __future__ import annotations

import csv
import json
import math
from abc import ABC, abstractmethod
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

import mujoco
import numpy as np
from numpy.typing import ArrayLike, NDArray

from pumactl import kinematics as kin
from pumactl import params
from pumactl._validate import finite_float, short_repr, vector
from pumactl.io import read_regular_text
from pumactl.trajectory import QuinticTrajectory, jtraj

__all__ = [
    "CHECK_DT_S", "DEFAULT_BLEND_S", "KINDS", "CartesianCircle", "CartesianPolyline",
    "CartesianReference", "JointMove", "MultiSegment", "Reference", "from_dict",
    "joint_move_samples",
]

DEFAULT_BLEND_S: float = 0.5
"""Blend time at the via points of a multi-segment reference [s]."""
CHECK_DT_S: float = 1e-3
"""Spacing of the grid on which a Cartesian reference is checked (and its turns of the
wrapped joint angles fixed) [s]: the default control period."""
PLANES: dict[str, tuple[tuple[float, ...], tuple[float, ...]]] = {
    "xy": ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0)),
    "yz": ((0.0, 1.0, 0.0), (0.0, 0.0, 1.0)),
    "xz": ((1.0, 0.0, 0.0), (0.0, 0.0, 1.0)),
}
"""Planes of a circle by name: two orthonormal axes ``(u, w)`` in the base frame; the circle
is ``c + r·(cos θ·u + sin θ·w)``."""


def _times(time_s: ArrayLike) -> NDArray[np.float64]:
    t = np.array(time_s, dtype=np.float64).reshape(-1)
    if t.size == 0 or not np.all(np.isfinite(t)) or np.any(t < 0.0):
        raise ValueError(f"time_s must be finite times >= 0 [s], got {short_repr(t.tolist())}")
    return t


def _quintic(s: NDArray[np.float64]) -> tuple[NDArray, NDArray, NDArray]:
    """``p = 10s³ − 15s⁴ + 6s⁵`` and its first two derivatives in ``s`` (s clipped to
    [0, 1]: rest before and after)."""
    s = np.clip(s, 0.0, 1.0)
    s2 = s * s
    return (s2 * s * (10.0 + s * (-15.0 + 6.0 * s)), s2 * (30.0 + s * (-60.0 + 30.0 * s)),
            s * (60.0 + s * (-180.0 + 120.0 * s)))


class Reference(ABC):
    """A desired joint motion the loop samples (see the module docstring)."""

    kind: ClassVar[str]

    @property
    @abstractmethod
    def duration_s(self) -> float:
        """Length of the motion [s]; afterwards the last configuration is held at rest."""

    @abstractmethod
    def sample(self, time_s: ArrayLike) -> tuple[NDArray, NDArray, NDArray]:
        """``(q, q̇, q̈)`` [rad, rad/s, rad/s²] at the times ``time_s`` [s] (finite, ≥ 0),
        each (n, 6)."""

    @abstractmethod
    def to_dict(self) -> dict[str, Any]:
        """Plain data (JSON-ready) with ``kind``; :func:`from_dict` reads it back."""

    @property
    def q_start(self) -> NDArray[np.float64]:
        """The configuration at ``t = 0`` [rad]."""
        return self.sample([0.0])[0][0]

    @property
    def q_end(self) -> NDArray[np.float64]:
        """The configuration held after ``duration_s`` [rad]."""
        return self.sample([self.duration_s])[0][0]

    @property
    def grasp_s(self) -> tuple[float, float] | None:
        """``(t_grasp, t_release)`` [s] if the motion grasps a payload and releases it (a
        pick-and-place: :func:`pick_and_place`), else ``None``. A scenario with
        ``payload_at_grasp`` carries its payload on the plant only over ``[t_grasp,
        t_release)`` (see :class:`~pumactl.scenarios.Scenario`)."""
        return None

    def describe(self) -> str:
        """One line for humans."""
        return f"{self.kind} reference, {self.duration_s:g} s"


# --------------------------------------------------------------------------------------------
# joint space


def joint_move_samples(q0: NDArray[np.float64], qf: NDArray[np.float64], duration_s: float,
                       time_s: NDArray[np.float64]) -> tuple[NDArray, NDArray, NDArray]:
    """``jtraj(q0, qf)`` over ``[0, duration_s]`` sampled at ``time_s``, then ``qf`` held:
    the paper's reference on the loop's grid (``time_s`` reaching ``duration_s``; the last
    sample at or before it is taken as the duration, since ``jtraj`` scales by ``max(t)``)."""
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


def _on_grid(t: NDArray[np.float64], duration_s: float) -> bool:
    """Do increasing times ``t`` contain ``duration_s`` (to 1e-9 s), as the loop's grid does?"""
    if t.size < 2 or np.any(np.diff(t) <= 0.0):
        return False
    k = int(np.searchsorted(t, duration_s + 1e-12, side="right")) - 1
    return k >= 1 and abs(t[k] - duration_s) <= 1e-9


@dataclass(frozen=True, eq=False)
class JointMove(Reference):
    """The quintic ``jtraj(q0, qf)`` over ``duration_s`` [s] (zero boundary velocity and
    acceleration), then ``qf`` held.

    Attributes:
        q0, qf: start and goal [rad], 6 values each.
        move_s: length of the move [s], > 0 (the :attr:`duration_s`).
    """

    q0: tuple[float, ...]
    qf: tuple[float, ...]
    move_s: float
    kind: ClassVar[str] = "joint"

    def __post_init__(self) -> None:
        object.__setattr__(self, "q0", tuple(vector("q0", self.q0, scalar_ok=False).tolist()))
        object.__setattr__(self, "qf", tuple(vector("qf", self.qf, scalar_ok=False).tolist()))
        object.__setattr__(self, "move_s", finite_float("move_s", self.move_s,
                                                        positive=True))

    @property
    def duration_s(self) -> float:
        return self.move_s

    def sample(self, time_s: ArrayLike) -> tuple[NDArray, NDArray, NDArray]:
        """On a grid through ``duration_s`` (the loop's), exactly :func:`jtraj` as the paper's
        run has it; at other times the same quintic (:class:`QuinticTrajectory`)."""
        t = _times(time_s)
        if _on_grid(t, self.move_s):
            return joint_move_samples(np.array(self.q0), np.array(self.qf), self.move_s, t)
        return QuinticTrajectory(self.q0, self.qf, self.move_s).sample_many(t)

    def to_dict(self) -> dict[str, Any]:
        return {"kind": self.kind, "q0_rad": list(self.q0), "qf_rad": list(self.qf),
                "duration_s": self.move_s}

    def __eq__(self, other: object) -> bool:
        return isinstance(other, JointMove) and self.to_dict() == other.to_dict()

    def __hash__(self) -> int:
        return hash((self.kind, self.q0, self.qf, self.move_s))


def _waypoints(name: str, value: ArrayLike) -> NDArray[np.float64]:
    try:
        arr = np.array(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be rows of 6 joint angles [rad], got "
                         f"{short_repr(value)}") from None
    if arr.ndim == 1 and arr.size == 6:
        arr = arr[None]
    if arr.ndim != 2 or arr.shape[1] != 6 or arr.shape[0] < 1:
        raise ValueError(f"{name} must have shape (m, 6) with m >= 1, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite, got {short_repr(arr.tolist())}")
    return arr


@dataclass(frozen=True, eq=False)
class MultiSegment(Reference):
    """Through joint-space via points at per-axis speed limits with blends (``mstraj``-like).

    Segment ``i`` (from ``P[i−1]`` to ``P[i]``, ``P[0] = q0``) lasts
    ``T_i = max(max_j |ΔP_ij| / qd_max_j, blend_s)``: its slowest axis moves at its limit, the
    others slower, all at the constant velocity ``v_i = ΔP_i / T_i``. The nominal arrival at
    ``P[i]`` is ``t_i = blend_s/2 + T_1 + … + T_i``. Around each ``t_i`` (and the start
    ``t_0 = blend_s/2`` and the end) a quintic over ``[t_i − blend_s/2, t_i + blend_s/2]``
    takes the velocity from ``v_i`` to ``v_{i+1}`` with zero acceleration at both ends
    (``q̇ = v_i + (v_{i+1} − v_i)·(3u² − 2u³)``: monotone, so no axis exceeds its limit;
    peak acceleration ``1.5·|Δv|/blend_s``). The motion starts and ends at rest at ``q0`` and
    ``P[−1]``; it passes within ``|Δv|·blend_s/8`` of the via points, not through them, as
    Corke's ``mstraj``. Unlike ``mstraj`` it is continuous in time (no ``dt`` rounding) and its
    first and last blends are full ``blend_s`` long.

    Attributes:
        q0: start [rad], 6 values.
        waypoints: via points and goal [rad], (m, 6), m ≥ 1.
        qd_max: per-axis speed limits [rad/s], 6 values > 0; default the PUMA's.
        blend_s: blend time [s], > 0.
    """

    q0: tuple[float, ...]
    waypoints: tuple[tuple[float, ...], ...]
    qd_max: tuple[float, ...] = tuple(params.JOINT_SPEED_LIMIT_RAD_S.tolist())
    blend_s: float = DEFAULT_BLEND_S
    kind: ClassVar[str] = "multi"
    _plan: dict = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        q0 = vector("q0", self.q0, scalar_ok=False)
        wp = _waypoints("waypoints", self.waypoints)
        vmax = vector("qd_max", self.qd_max, positive=True)
        tau = finite_float("blend_s", self.blend_s, positive=True)
        object.__setattr__(self, "q0", tuple(q0.tolist()))
        object.__setattr__(self, "waypoints", tuple(tuple(r) for r in wp.tolist()))
        object.__setattr__(self, "qd_max", tuple(vmax.tolist()))
        object.__setattr__(self, "blend_s", tau)
        pts = np.vstack([q0, wp])
        dq = np.diff(pts, axis=0)
        seg = np.maximum(np.max(np.abs(dq) / vmax, axis=1), tau)
        vel = dq / seg[:, None]
        centres = tau / 2 + np.r_[0.0, np.cumsum(seg)]  # t_0 .. t_m
        # velocities v_0 = 0, v_1..v_m, v_{m+1} = 0 and the linear pieces L_i(t) =
        # P[i−1] + v_i (t − t_{i−1}) (L_0 = P[0], L_{m+1} = P[m], both at rest)
        v_all = np.vstack([np.zeros(6), vel, np.zeros(6)])
        object.__setattr__(self, "_plan", {"pts": pts, "seg": seg, "v": v_all,
                                           "centres": centres,
                                           "duration": float(centres[-1] + tau / 2)})

    @property
    def duration_s(self) -> float:
        return self._plan["duration"]

    @property
    def segment_s(self) -> NDArray[np.float64]:
        """Durations ``T_i`` of the segments [s]."""
        return self._plan["seg"].copy()

    def sample(self, time_s: ArrayLike) -> tuple[NDArray, NDArray, NDArray]:
        t = _times(time_s)
        pl = self._plan
        pts, v, c, tau = pl["pts"], pl["v"], pl["centres"], self.blend_s
        m = len(pts) - 1
        # the linear piece i (1..m) holds for c[i-1] < t < c[i]; 0 before, m+1 after
        i = np.clip(np.searchsorted(c, t, side="right"), 0, m + 1)
        start = np.where(i[:, None] >= 1, pts[np.clip(i - 1, 0, m)], pts[0])
        t_from = c[np.clip(i - 1, 0, m)]
        q = start + v[i] * (t - t_from)[:, None]
        q[i == m + 1] = pts[m]
        qd = v[i].copy()
        qdd = np.zeros_like(q)
        # blends: nearest centre k within tau/2
        k = np.clip(np.searchsorted(c, t), 0, m)
        k = np.where((k > 0) & (np.abs(t - c[np.maximum(k - 1, 0)]) < np.abs(t - c[k])), k - 1,
                     k)
        u = (t - (c[k] - tau / 2)) / tau
        blend = (u >= 0.0) & (u <= 1.0)
        if blend.any():
            kb, ub = k[blend], u[blend][:, None]
            v0, v1 = v[kb], v[kb + 1]
            a = pts[kb] - v0 * (tau / 2)  # L_k(t_k − τ/2) (= P[0] for k = 0)
            q[blend] = a + v0 * tau * ub + tau * (v1 - v0) * (ub**3 - ub**4 / 2)
            qd[blend] = v0 + (v1 - v0) * (3 * ub**2 - 2 * ub**3)
            qdd[blend] = (v1 - v0) / tau * (6 * ub - 6 * ub**2)
        late = t >= self.duration_s
        q[late], qd[late], qdd[late] = pts[m], 0.0, 0.0
        return q, qd, qdd

    def to_dict(self) -> dict[str, Any]:
        return {"kind": self.kind, "q0_rad": list(self.q0),
                "waypoints_rad": [list(r) for r in self.waypoints],
                "qd_max_rad_s": list(self.qd_max), "blend_s": self.blend_s}

    def __eq__(self, other: object) -> bool:
        return isinstance(other, MultiSegment) and self.to_dict() == other.to_dict()

    def __hash__(self) -> int:
        return hash((self.kind, self.q0, self.waypoints, self.qd_max, self.blend_s))


# --------------------------------------------------------------------------------------------
# task space


class CartesianReference(Reference):
    """A tool path in the base frame, followed through closed-form IK on one branch.

    Subclasses give :meth:`task`; this class turns it into joint references and checks the
    path once, on construction (:meth:`_check`)."""

    tool_m: tuple[float, ...]
    branch: str

    @abstractmethod
    def task(self, time_s: ArrayLike) -> tuple[NDArray, NDArray, NDArray]:
        """The tool's pose (n, 4, 4) [m], twist ``[v; ω]`` (n, 6) [m/s, rad/s] and its
        derivative ``[a; α]`` (n, 6) [m/s², rad/s²] at ``time_s``, base frame."""

    @property
    def start_pose(self) -> NDArray[np.float64]:
        """The tool pose at ``t = 0`` (4, 4) [m]."""
        return self.task([0.0])[0][0]

    def _setup(self) -> None:
        """Validate the tool and branch, then check the path on a grid of :data:`CHECK_DT_S`."""
        object.__setattr__(self, "tool_m", tuple(kin.tool_offset(self.tool_m).tolist()))
        object.__setattr__(self, "branch", kin.parse_branch(self.branch))
        n = max(2, int(math.ceil(self.duration_s / CHECK_DT_S)) + 1)
        grid = np.linspace(0.0, self.duration_s, n)
        object.__setattr__(self, "_grid", (grid, None))
        q = self._joint_angles(grid, self.task(grid)[0])
        object.__setattr__(self, "_grid", (grid, q))
        self._check(grid)

    def _joint_angles(self, t: NDArray[np.float64], poses: NDArray[np.float64]
                      ) -> NDArray[np.float64]:
        """IK on the branch, each joint on the turn that keeps it continuous along the path
        (fixed on the check grid; the first sample moved into the joint ranges)."""
        try:
            q = kin.ik_solve(poses, self.branch, self.tool_m)
        except kin.IKError as exc:
            at = "" if exc.index is None else f" at t = {t[exc.index]:.3f} s"
            raise kin.IKError(f"{self.kind} reference: the tool's pose{at} ({exc.reason})",
                              reason=exc.reason) from None
        grid, q_grid = self._grid
        if q_grid is None:  # the grid itself: unwrap along it
            q[0] = kin.into_limits(q[0], params.JOINT_LIMITS_RAD)
            q = np.unwrap(q, axis=0)
            return q
        guess = np.stack([np.interp(t, grid, q_grid[:, j]) for j in range(6)], axis=1)
        return q + 2.0 * np.pi * np.round((guess - q) / (2.0 * np.pi))

    def _rates(self, q: NDArray[np.float64], twist: NDArray[np.float64],
               dtwist: NDArray[np.float64]) -> tuple[NDArray, NDArray]:
        """``q̇ = J⁻¹·[v; ω]`` and ``q̈ = J⁻¹·([a; α] − J̇·q̇)`` with MuJoCo's point Jacobians
        of the tool point (nominal robot model)."""
        from pumactl.model import pooled_data, shared_model

        mdl = shared_model(scene=False)
        site = mujoco.mj_name2id(mdl, mujoco.mjtObj.mjOBJ_SITE, "flange")
        body = int(mdl.site_bodyid[site])
        off = np.array(self.tool_m)
        jac = np.zeros((6, mdl.nv))
        jdot = np.zeros((6, mdl.nv))
        n = len(q)
        jacs = np.empty((n, 6, 6))
        jdots = np.empty((n, 6, 6))
        points = np.empty((n, 3))
        with pooled_data(mdl) as data:
            data.qvel[:] = 0.0
            # two passes, each linear solve batched over the samples (one LAPACK gesv per
            # sample either way, so the numbers are those of a solve per sample; a Python
            # solve per sample cost ~10x the MuJoCo calls): the Jacobians, then q̇, then J̇
            for k in range(n):
                data.qpos[:6] = q[k]
                mujoco.mj_kinematics(mdl, data)
                mujoco.mj_comPos(mdl, data)
                points[k] = data.site_xpos[site] + data.site_xmat[site].reshape(3, 3) @ off
                mujoco.mj_jac(mdl, data, jac[:3], jac[3:], points[k], body)
                jacs[k] = jac[:, :6]
            qd = self._solve(jacs, twist, q)
            for k in range(n):
                data.qpos[:6] = q[k]
                data.qvel[:6] = qd[k]
                mujoco.mj_kinematics(mdl, data)
                mujoco.mj_comPos(mdl, data)
                mujoco.mj_comVel(mdl, data)
                mujoco.mj_jacDot(mdl, data, jdot[:3], jdot[3:], points[k], body)
                jdots[k] = jdot[:, :6]
        qdd = self._solve(jacs, dtwist - (jdots @ qd[:, :, None])[:, :, 0], q)
        return qd, qdd

    def _solve(self, jacs: NDArray[np.float64], rhs: NDArray[np.float64],
               q: NDArray[np.float64]) -> NDArray[np.float64]:
        """``J_k⁻¹·rhs_k`` for every sample ``k``, or :class:`~pumactl.kinematics.IKError`
        naming the first sample whose Jacobian is singular."""
        try:
            return np.linalg.solve(jacs, rhs[:, :, None])[:, :, 0]
        except np.linalg.LinAlgError:  # numpy says only "Singular matrix": find which
            pass
        for k in range(len(jacs)):
            try:
                np.linalg.solve(jacs[k], rhs[k])
            except np.linalg.LinAlgError:
                why = (f"the tool's Jacobian is singular at q = "
                       f"{np.round(np.degrees(q[k]), 1).tolist()} deg"
                       f"{_near_singularity(q[k])}: no joint rates move the tool along "
                       "the path there; start or pass away from a singular pose (the "
                       "wrist at q5 = 0, the arm stretched out or the wrist centre above "
                       "the shoulder)")
                raise kin.IKError(f"{self.kind} reference: {why}", reason=why,
                                  index=k) from None
        raise AssertionError("a batched solve failed where no single one did")

    def sample(self, time_s: ArrayLike) -> tuple[NDArray, NDArray, NDArray]:
        t = _times(time_s)
        poses, twist, dtwist = self.task(t)
        q = self._joint_angles(t, poses)
        qd, qdd = self._rates(q, twist, dtwist)
        return q, qd, qdd

    def _check(self, grid: NDArray[np.float64]) -> None:
        """The path on the check grid: under the speed limits, continuous, inside the ranges."""
        q, qd, _ = self.sample(grid)
        poses = self.task(grid)[0]

        def refuse(k: int, what: str) -> kin.IKError:
            return kin.IKError(
                f"{self.kind} reference on branch {self.branch!r}: at t = {grid[k]:.3f} s "
                f"(pose {kin.describe_pose(poses[k])}) {what}{_near_singularity(q[k])}")

        vmax = params.JOINT_SPEED_LIMIT_RAD_S
        fast = np.abs(qd) > vmax
        if fast.any():
            k, j = np.argwhere(fast)[0]
            raise refuse(k, f"{params.JOINT_NAMES[j]} would turn at {abs(qd[k, j]):.3f} rad/s, "
                            f"over its limit {vmax[j]:.2f} rad/s; slow the path down or move it")
        # continuity: each step of q agrees with the trapezoid of q̇ (a branch flip or a
        # wrapped turn would not)
        step = np.diff(q, axis=0)
        jump = np.abs(step - 0.5 * (qd[1:] + qd[:-1]) * np.diff(grid)[:, None])
        bad = jump > 1e-3 + 0.05 * np.abs(step)
        if bad.any():
            k, j = np.argwhere(bad)[0]
            raise refuse(k + 1, f"the joint path jumps: {params.JOINT_NAMES[j]} moves "
                                f"{math.degrees(step[k, j]):.2f} deg in one step")
        lim = params.JOINT_LIMITS_RAD
        outside = (q < lim[:, 0]) | (q > lim[:, 1])
        if outside.any():
            k, j = np.argwhere(outside)[0]
            raise refuse(k, f"{params.JOINT_NAMES[j]} = {math.degrees(q[k, j]):.1f} deg leaves "
                            f"its range [{math.degrees(lim[j, 0]):.0f}, "
                            f"{math.degrees(lim[j, 1]):.0f}] deg")


def _near_singularity(q: NDArray[np.float64]) -> str:
    """``", near the wrist singularity (q5 = 0.4 deg)"`` etc. for messages, or ``""``."""
    s5 = abs(math.sin(q[4]))
    t = kin.fkine(q)
    reach = math.sqrt(max(t[0, 3] ** 2 + t[1, 3] ** 2 - kin.WRIST_OFFSET_M**2, 0.0))
    elbow = abs(math.sin(q[2] - kin.ELBOW_WRIST_ANGLE_RAD))
    worst = min((s5, f"the wrist singularity (q5 = {math.degrees(q[4]):.1f} deg)"),
                (reach / 0.1, f"the shoulder singularity (wrist centre {reach * 1e3:.0f} mm "
                              f"from the shoulder-singular cylinder)"),
                (elbow, f"the elbow singularity (arm stretched, q3 = "
                        f"{math.degrees(q[2]):.1f} deg)"))
    return f", near {worst[1]}" if worst[0] < 0.2 else ""


def _pose(name: str, value: ArrayLike) -> NDArray[np.float64]:
    return kin.homogeneous(name, value)


def _slerp_terms(r0: NDArray[np.float64], r1: NDArray[np.float64]) -> NDArray[np.float64]:
    """The rotation vector ``ω`` of ``R1·R0ᵀ`` (base frame): ``R(s) = exp(s·ω)·R0`` is the
    slerp from ``R0`` to ``R1``."""
    from scipy.spatial.transform import Rotation  # a slow import: here, not at the top
    return Rotation.from_matrix(r1 @ r0.T).as_rotvec()


@dataclass(frozen=True, eq=False)
class CartesianPolyline(CartesianReference):
    """Straight lines between tool poses (``ctraj``-like), each segment at rest at both ends:
    position ``p_i + s·(p_{i+1} − p_i)`` and orientation ``slerp(R_i, R_{i+1}, s)`` with
    ``s`` a rest-to-rest quintic over the segment's duration. Two poses make one line; a
    closed polyline (last pose = first) a square or any polygon.

    Attributes:
        poses: (k+1, 4, 4) tool poses [m] in the base frame, k ≥ 1.
        durations_s: (k,) segment durations [s], > 0 (a zero-length segment is a dwell).
        tool_m: tool point in the flange frame [m] whose pose is given; default the flange.
        branch: the IK branch (:func:`pumactl.kinematics.parse_branch`); default ``qn``'s.
        label: a name for tables (``"line"``, ``"square"``, ``"pick-and-place"``).
        grasp: ``(t_grasp, t_release)`` [s], ``0 ≤ t_grasp < t_release ≤ duration_s``: the
            path picks a payload up at ``t_grasp`` and puts it down at ``t_release``
            (:attr:`grasp_s`; :func:`pick_and_place` sets it); default ``None``, no grasp.
    """

    poses: tuple
    durations_s: tuple[float, ...]
    tool_m: tuple[float, ...] = (0.0, 0.0, 0.0)
    branch: str = "luf"
    label: str = "line"
    grasp: tuple[float, float] | None = None
    kind: ClassVar[str] = "cartesian"

    def __post_init__(self) -> None:
        arr = np.array(self.poses, dtype=np.float64)
        if arr.ndim != 3 or arr.shape[0] < 2 or arr.shape[1:] != (4, 4):
            raise ValueError(f"poses must have shape (k+1, 4, 4) with k >= 1, got shape "
                             f"{arr.shape}")
        arr = np.stack([_pose(f"poses[{i}]", p) for i, p in enumerate(arr)])
        dur = np.array(self.durations_s, dtype=np.float64).reshape(-1)
        if dur.shape != (len(arr) - 1,) or not np.all(np.isfinite(dur)) or np.any(dur <= 0):
            raise ValueError(f"durations_s must be {len(arr) - 1} finite durations > 0 [s], "
                             f"got {short_repr(self.durations_s)}")
        object.__setattr__(self, "poses", tuple(tuple(map(tuple, p)) for p in arr.tolist()))
        object.__setattr__(self, "durations_s", tuple(dur.tolist()))
        if self.grasp is not None:
            object.__setattr__(self, "grasp", _grasp_window(self.grasp, float(dur.sum())))
        object.__setattr__(self, "_arr", (arr, np.r_[0.0, np.cumsum(dur)],
                                          [_slerp_terms(arr[i, :3, :3], arr[i + 1, :3, :3])
                                           for i in range(len(arr) - 1)]))
        self._setup()

    @property
    def duration_s(self) -> float:
        return float(sum(self.durations_s))

    @property
    def grasp_s(self) -> tuple[float, float] | None:
        return self.grasp

    def task(self, time_s: ArrayLike) -> tuple[NDArray, NDArray, NDArray]:
        from scipy.spatial.transform import Rotation  # a slow import: here, not at the top
        t = _times(time_s)
        arr, starts, omegas = self._arr
        k = np.clip(np.searchsorted(starts, t, side="right") - 1, 0, len(arr) - 2)
        dur = np.array(self.durations_s)[k]
        s, ds, dds = _quintic((t - starts[k]) / dur)
        ds, dds = ds / dur, dds / dur**2
        done = t >= starts[-1]
        ds[done], dds[done] = 0.0, 0.0
        p0, p1 = arr[k, :3, 3], arr[k + 1, :3, 3]
        om = np.array(omegas)[k]
        out = np.zeros((len(t), 4, 4))
        out[:, 3, 3] = 1.0
        out[:, :3, 3] = p0 + s[:, None] * (p1 - p0)
        out[:, :3, :3] = Rotation.from_rotvec(s[:, None] * om).as_matrix() @ arr[k, :3, :3]
        twist = np.hstack([ds[:, None] * (p1 - p0), ds[:, None] * om])
        dtwist = np.hstack([dds[:, None] * (p1 - p0), dds[:, None] * om])
        return out, twist, dtwist

    def to_dict(self) -> dict[str, Any]:
        out = {"kind": self.kind, "label": self.label,
               "poses": [[list(r) for r in p] for p in self.poses],
               "durations_s": list(self.durations_s), "tool_m": list(self.tool_m),
               "branch": self.branch}
        if self.grasp is not None:  # only then: a path without a grasp reads as before
            out["grasp"] = list(self.grasp)
        return out

    def describe(self) -> str:
        return (f"{self.label}: {len(self.poses) - 1} straight segments, {self.duration_s:g} s, "
                f"branch {self.branch}")

    def __eq__(self, other: object) -> bool:
        return isinstance(other, CartesianPolyline) and self.to_dict() == other.to_dict()

    def __hash__(self) -> int:
        return hash((self.kind, self.poses, self.durations_s, self.tool_m, self.branch,
                     self.grasp))


def _grasp_window(value: Any, duration_s: float) -> tuple[float, float]:
    """``grasp`` checked: two finite times ``0 ≤ t_grasp < t_release ≤ duration_s`` [s]."""
    try:
        t = np.array(value, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError):
        t = np.array([])
    if t.shape != (2,) or not np.all(np.isfinite(t)) or not (
            0.0 <= t[0] < t[1] <= duration_s + 1e-12):
        raise ValueError(f"grasp must be (t_grasp, t_release) [s] with 0 <= t_grasp < "
                         f"t_release <= the path's duration {duration_s:g} s, got "
                         f"{short_repr(value)}")
    return float(t[0]), float(t[1])


@dataclass(frozen=True, eq=False)
class CartesianCircle(CartesianReference):
    """A circle of the tool point at a fixed orientation: ``p = c + r·(cos θ·u + sin θ·w)``
    with ``θ = θ0 + 2π·laps·s(t)``, ``s`` a rest-to-rest quintic over ``duration_s`` (peak
    speed ``1.875·2π·r·laps/duration_s``), then held at the start point.

    Attributes:
        centre_m: centre [m], base frame.
        radius_m: radius [m], > 0.
        plane: ``"xy"``, ``"yz"`` or ``"xz"`` (:data:`PLANES`).
        rotation: (3, 3) tool orientation held along the circle; default flange down
            (``Rx(π)``).
        move_s: duration [s], > 0 (the :attr:`duration_s`).
        laps: number of turns, > 0.
        start_deg: ``θ0`` [deg], where on the circle it starts.
        tool_m, branch: as :class:`CartesianPolyline`.
    """

    centre_m: tuple[float, ...]
    radius_m: float
    plane: str = "xy"
    rotation: tuple = ((1.0, 0.0, 0.0), (0.0, -1.0, 0.0), (0.0, 0.0, -1.0))
    move_s: float = 4.0
    laps: float = 1.0
    start_deg: float = 0.0
    tool_m: tuple[float, ...] = (0.0, 0.0, 0.0)
    branch: str = "luf"
    kind: ClassVar[str] = "circle"

    def __post_init__(self) -> None:
        object.__setattr__(self, "centre_m", tuple(vector("centre_m", self.centre_m, 3,
                                                          scalar_ok=False).tolist()))
        for name, kw in (("radius_m", {"positive": True}), ("move_s", {"positive": True}),
                         ("laps", {"positive": True}), ("start_deg", {})):
            object.__setattr__(self, name, finite_float(name, getattr(self, name), **kw))
        if self.plane not in PLANES:
            raise ValueError(f"plane must be one of {sorted(PLANES)}, got {self.plane!r}")
        rot = np.eye(4)
        rot[:3, :3] = np.array(self.rotation, dtype=np.float64)
        rot = _pose("rotation", rot)[:3, :3]
        object.__setattr__(self, "rotation", tuple(map(tuple, rot.tolist())))
        self._setup()

    @property
    def duration_s(self) -> float:
        return self.move_s

    def task(self, time_s: ArrayLike) -> tuple[NDArray, NDArray, NDArray]:
        t = _times(time_s)
        u, w = (np.array(a) for a in PLANES[self.plane])
        s, ds, dds = _quintic(t / self.move_s)
        ds, dds = ds / self.move_s, dds / self.move_s**2
        done = t >= self.move_s
        ds[done], dds[done] = 0.0, 0.0
        turn = 2.0 * np.pi * self.laps
        th = math.radians(self.start_deg) + turn * s
        dth, ddth = turn * ds, turn * dds
        c, sn = np.cos(th)[:, None], np.sin(th)[:, None]
        r = self.radius_m
        out = np.zeros((len(t), 4, 4))
        out[:, 3, 3] = 1.0
        out[:, :3, :3] = np.array(self.rotation)
        out[:, :3, 3] = np.array(self.centre_m) + r * (c * u + sn * w)
        tangent = -sn * u + c * w
        twist = np.hstack([r * dth[:, None] * tangent, np.zeros((len(t), 3))])
        dtwist = np.hstack([r * ddth[:, None] * tangent - r * (dth**2)[:, None] * (c * u + sn * w),
                            np.zeros((len(t), 3))])
        return out, twist, dtwist

    def to_dict(self) -> dict[str, Any]:
        return {"kind": self.kind, "centre_m": list(self.centre_m), "radius_m": self.radius_m,
                "plane": self.plane, "rotation": [list(r) for r in self.rotation],
                "duration_s": self.move_s, "laps": self.laps, "start_deg": self.start_deg,
                "tool_m": list(self.tool_m), "branch": self.branch}

    def describe(self) -> str:
        return (f"circle r = {self.radius_m * 1e3:g} mm in {self.plane} at "
                f"{', '.join(f'{x * 1e3:g}' for x in self.centre_m)} mm, {self.laps:g} "
                f"lap(s) in {self.move_s:g} s, branch {self.branch}")

    def __eq__(self, other: object) -> bool:
        return isinstance(other, CartesianCircle) and self.to_dict() == other.to_dict()

    def __hash__(self) -> int:
        return hash((self.kind, self.centre_m, self.radius_m, self.plane, self.rotation,
                     self.move_s, self.laps, self.start_deg, self.tool_m, self.branch))


KINDS: dict[str, type[Reference]] = {
    "joint": JointMove, "multi": MultiSegment, "cartesian": CartesianPolyline,
    "circle": CartesianCircle,
}
"""Reference kinds by name (the ``kind`` of :meth:`Reference.to_dict`)."""


def from_dict(data: Mapping[str, Any]) -> Reference:
    """A reference from :meth:`Reference.to_dict`'s plain data.

    Raises:
        ValueError: not a mapping, an unknown kind (naming the valid ones) or bad fields.
    """
    if not isinstance(data, Mapping):
        raise ValueError(f"a reference must be a mapping, got {type(data).__name__}")
    d = dict(data)
    kind = d.pop("kind", None)
    if kind not in KINDS:
        raise ValueError(f"reference kind must be one of {sorted(KINDS)}, got {kind!r}")
    rename = {"q0_rad": "q0", "qf_rad": "qf", "waypoints_rad": "waypoints",
              "qd_max_rad_s": "qd_max"}
    if kind in ("joint", "circle"):
        rename["duration_s"] = "move_s"
    d = {rename.get(k, k): v for k, v in d.items()}
    try:
        return KINDS[kind](**d)
    except TypeError as exc:
        raise ValueError(f"{kind} reference: {exc}") from None




# --------------------------------------------------------------------------------------------
# ready-made paths (the CLI's --to, --path and --waypoints)

DOWN_RPY_DEG: tuple[float, float, float] = (180.0, 0.0, 0.0)
"""Default tool orientation of a path: roll 180° (the flange's z axis points down)."""
DEFAULT_CENTRE_MM: tuple[float, float, float] = (500.0, 150.0, 100.0)
"""Default centre of a circle or square path [mm], base frame: in front of the shoulder,
reachable with the flange down on the default branch with room around it."""
DEFAULT_PATH_BRANCH = "luf"
"""The IK branch of a path by default: that of the nominal pose ``qn``."""

_PATH_KEYS: dict[str, dict[str, float | str]] = {
    "circle": {"r": 100.0, "x": DEFAULT_CENTRE_MM[0], "y": DEFAULT_CENTRE_MM[1],
               "z": DEFAULT_CENTRE_MM[2], "plane": "xy", "laps": 1.0, "start": 0.0,
               "roll": DOWN_RPY_DEG[0], "pitch": DOWN_RPY_DEG[1], "yaw": DOWN_RPY_DEG[2]},
    "square": {"side": 200.0, "x": DEFAULT_CENTRE_MM[0], "y": DEFAULT_CENTRE_MM[1],
               "z": DEFAULT_CENTRE_MM[2], "plane": "xy", "roll": DOWN_RPY_DEG[0],
               "pitch": DOWN_RPY_DEG[1], "yaw": DOWN_RPY_DEG[2]},
}
"""The keys of each ``--path`` kind and their defaults (lengths in mm, angles in deg)."""
PATH_KINDS: tuple[str, ...] = ("circle", "square", "pick-and-place", "circle-at-speed")
"""What ``--path`` accepts: the two shapes with keys, and the two tasks of the study."""
GRASPING_PATHS: tuple[str, ...] = ("pick-and-place",)
"""The ``--path`` kinds whose reference grasps (:attr:`Reference.grasp_s`)."""


def _rotation_deg(roll: float, pitch: float, yaw: float) -> NDArray[np.float64]:
    return kin.pose_from_xyz_rpy((0.0, 0.0, 0.0), rpy_deg=(roll, pitch, yaw))[:3, :3]


def parse_path(spec: str, duration_s: float, *, tool_m: ArrayLike | None = None,
               branch: str | None = None) -> CartesianReference:
    """A Cartesian path from a ``--path`` spec: ``KIND`` or ``KIND:key=value,...``.

    Kinds and keys (lengths mm, angles deg; defaults in :data:`_PATH_KEYS`):

    * ``circle:r=,x=,y=,z=,plane=,laps=,start=,roll=,pitch=,yaw=`` — a circle of radius
      ``r`` about ``(x, y, z)`` in ``plane`` (xy, yz, xz), ``laps`` turns starting at angle
      ``start``, in ``duration_s``;
    * ``square:side=,x=,y=,z=,plane=,roll=,pitch=,yaw=`` — a closed square centred at
      ``(x, y, z)``, each side in ``duration_s / 4``, at rest at the corners;
    * ``pick-and-place``, ``circle-at-speed``: :func:`pick_and_place`, :func:`circle_at_speed`
      (no keys; ``duration_s`` ignored: they have their own timing).

    Raises:
        ValueError: an unknown kind or key, or a value that is not a number (naming it).
        IKError: the path is out of reach, too fast or singular.
    """
    if not isinstance(spec, str) or not spec.strip():
        raise ValueError(f"path must be KIND or KIND:key=value,... with KIND one of "
                         f"{list(PATH_KINDS)}, got {spec!r}")
    kind, _, rest = spec.strip().partition(":")
    kind = kind.strip().lower()
    if kind not in PATH_KINDS:
        raise ValueError(f"path kind must be one of {list(PATH_KINDS)}, got {kind!r}")
    tool = kin.tool_offset(tool_m)
    br = DEFAULT_PATH_BRANCH if branch is None else branch
    if kind in ("pick-and-place", "circle-at-speed"):
        if rest.strip():
            raise ValueError(f"path {kind} takes no keys, got {rest!r}")
        return (pick_and_place if kind == "pick-and-place" else circle_at_speed)(
            tool_m=tool, branch=br)
    values: dict[str, float | str] = dict(_PATH_KEYS[kind])
    for item in filter(None, (p.strip() for p in rest.split(","))):
        key, eq, text = item.partition("=")
        key = key.strip().lower()
        if not eq or key not in values:
            raise ValueError(f"path {kind}: unknown key {key!r} (in {item!r}); valid: "
                             f"{', '.join(f'{k}=' for k in values)}")
        if key == "plane":
            values[key] = text.strip().lower()
            continue
        try:
            values[key] = float(text)
        except ValueError:
            raise ValueError(f"path {kind}: {key} must be a number, got {text!r}") from None
        if not math.isfinite(float(values[key])):
            raise ValueError(f"path {kind}: {key} must be finite, got {text!r}")
    if values["plane"] not in PLANES:
        raise ValueError(f"path {kind}: plane must be one of {sorted(PLANES)}, got "
                         f"{values['plane']!r}")
    centre = np.array([values["x"], values["y"], values["z"]], dtype=float) * 1e-3
    rot = _rotation_deg(float(values["roll"]), float(values["pitch"]), float(values["yaw"]))
    if kind == "circle":
        return CartesianCircle(centre_m=tuple(centre), radius_m=float(values["r"]) * 1e-3,
                               plane=str(values["plane"]), rotation=rot,
                               move_s=duration_s, laps=float(values["laps"]),
                               start_deg=float(values["start"]), tool_m=tuple(tool), branch=br)
    half = float(values["side"]) * 1e-3 / 2
    if not half > 0:
        raise ValueError(f"path square: side must be > 0 mm, got {values['side']}")
    u, w = (np.array(a) for a in PLANES[str(values["plane"])])
    corners = [centre + half * (a * u + b * w) for a, b in
               ((-1, -1), (1, -1), (1, 1), (-1, 1), (-1, -1))]
    return CartesianPolyline(poses=[_pose_at(c, rot) for c in corners],
                             durations_s=[duration_s / 4] * 4, tool_m=tuple(tool),
                             branch=br, label="square")


def _pose_at(p: ArrayLike, rot: NDArray[np.float64]) -> NDArray[np.float64]:
    out = np.eye(4)
    out[:3, :3], out[:3, 3] = rot, p
    return out


def line_to(q0: ArrayLike, target: ArrayLike, duration_s: float, *,
            tool_m: ArrayLike | None = None, branch: str | None = None) -> CartesianPolyline:
    """A straight Cartesian line (``ctraj``-like) from the tool at ``q0`` [rad] to the pose
    ``target`` (4, 4) [m] in ``duration_s``, on ``q0``'s branch unless one is named.

    Raises:
        IKError: the line leaves the reach, the ranges or the speed limits, or ``q0`` does
            not lie on the named branch (the line would start elsewhere than ``q0``).
    """
    q = vector("q0", q0, scalar_ok=False)
    tool = kin.tool_offset(tool_m)
    br = kin.branch_of(q) if branch is None else branch
    _check_start(q, br, tool, CartesianPolyline.kind)
    return CartesianPolyline(poses=[kin.fkine(q, tool), target], durations_s=[duration_s],
                             tool_m=tuple(tool), branch=br, label="line")


def _check_start(q0: NDArray[np.float64], branch: str, tool: NDArray[np.float64],
                 kind: str) -> None:
    """Refuse a straight-line path from ``q0`` on ``branch`` whose joint path would not start
    at ``q0`` (to whole turns): on another branch than ``q0``'s, the plant would be asked to
    jump at ``t = 0``."""
    br = kin.parse_branch(branch)
    gap = np.abs(_wrap(kin.ik_solve(kin.fkine(q0, tool)[None], br, tool)[0] - q0))
    if gap.max() > START_TOL_RAD:
        j = int(np.argmax(gap))
        raise kin.IKError(
            f"{kind} reference on branch {br!r}: the start q0 lies on branch "
            f"{kin.branch_of(q0)!r} ({params.JOINT_NAMES[j]} would jump "
            f"{math.degrees(gap[j]):.1f} deg at t = 0); a straight line keeps one branch: "
            f"start on {br!r}, name q0's branch or interpolate in joint space")


def _wrap(x: Any) -> Any:
    """Angles [rad] wrapped to [−π, π)."""
    return np.remainder(np.asarray(x) + np.pi, 2.0 * np.pi) - np.pi


START_TOL_RAD: float = 1e-6
"""How far [rad] a Cartesian reference's first joint angles may lie from ``q0`` (to whole
turns) before :func:`line_to` and :func:`pose_waypoints` refuse it."""


def ik_near(target: ArrayLike, branch: str, q_near: ArrayLike,
            tool_m: ArrayLike | None = None) -> NDArray[np.float64]:
    """The closed-form solution of ``target`` (4, 4) [m] on ``branch`` with each joint on the
    turn nearest ``q_near`` [rad] inside the joint ranges: what keeps a joint-space move from
    ``q_near`` short (q6's range spans more than one turn).

    Raises:
        IKError: out of reach, or a joint has no turn inside its range (naming it).
    """
    t = kin.homogeneous("target", target)
    near = vector("q_near", q_near, scalar_ok=False)
    q = kin.ik_solve(t[None], branch, tool_m)[0]
    lim = params.JOINT_LIMITS_RAD
    out = np.empty(6)
    for j in range(6):
        k = np.round((near[j] - q[j]) / (2.0 * np.pi))
        cands = q[j] + 2.0 * np.pi * (k + np.array([-1.0, 0.0, 1.0]))
        cands = cands[(cands >= lim[j, 0]) & (cands <= lim[j, 1])]
        if cands.size == 0:
            raise kin.IKError(
                f"pose {kin.describe_pose(t)} on branch {kin.parse_branch(branch)!r} needs "
                f"{params.JOINT_NAMES[j]} = {math.degrees(_wrap(q[j])):.1f} deg, outside "
                f"its range [{math.degrees(lim[j, 0]):.0f}, {math.degrees(lim[j, 1]):.0f}] deg")
        out[j] = cands[np.argmin(np.abs(cands - near[j]))]
    return out


def joint_move_to(q0: ArrayLike, target: ArrayLike, duration_s: float, *,
                  tool_m: ArrayLike | None = None, branch: str | None = None) -> JointMove:
    """A move from ``q0`` [rad] to the pose ``target`` (4, 4) [m] interpolated in joint space
    (``jtraj``): the goal is the target's closed-form solution on ``q0``'s branch (or the one
    named), each joint on the turn nearest ``q0`` (:func:`ik_near`). The tool leaves the
    straight line; the joints do not change branch."""
    q = vector("q0", q0, scalar_ok=False)
    br = kin.branch_of(q) if branch is None else branch
    return JointMove(q0=tuple(q), qf=tuple(ik_near(target, br, q, tool_m)), move_s=duration_s)


INTERPOLATIONS: tuple[str, ...] = ("joint", "line")
"""How a move to a pose is interpolated: ``joint`` (``jtraj`` between the IK solutions, or
``mstraj`` through them) or ``line`` (the tool on straight lines, ``ctraj``)."""


def pose_waypoints(q0: ArrayLike, rows: list[tuple[Any, Any]], *, interp: str = "line",
                   duration_s: float = 5.0, tool_m: ArrayLike | None = None,
                   branch: str | None = None, blend_s: float = DEFAULT_BLEND_S) -> Reference:
    """A reference through Cartesian via poses of the tool, from ``q0`` [rad].

    Args:
        rows: ``(xyz_mm, rpy_deg)`` per via pose (:func:`poses_from_file`); ``rpy_deg`` ``None``
            keeps the orientation before it (the first: the tool's at ``q0``).
        interp: ``line``: straight lines between the poses (:class:`CartesianPolyline`, at
            rest at each, ``duration_s`` split evenly); ``joint``: each pose's IK solution on
            the branch, each joint on the turn nearest the previous via point (branch
            continuity), then :class:`MultiSegment` through them at the joint speed limits
            with blends of ``blend_s``.
        branch: the IK branch; default ``q0``'s (:func:`pumactl.kinematics.branch_of`).

    Raises:
        IKError: a pose out of reach or outside the ranges (naming it), or, for ``line``,
            a segment too fast or ``q0`` off the branch.
    """
    if interp not in INTERPOLATIONS:
        raise ValueError(f"interp must be one of {', '.join(INTERPOLATIONS)}, got {interp!r}")
    q = vector("q0", q0, scalar_ok=False)
    tool = kin.tool_offset(tool_m)
    br = kin.branch_of(q) if branch is None else kin.parse_branch(branch)
    if not rows:
        raise ValueError("pose waypoints: no via poses")
    rot = kin.fkine(q, tool)[:3, :3]
    poses = []
    for xyz_mm, rpy_deg in rows:
        if rpy_deg is not None:
            rot = _rotation_deg(*rpy_deg)
        poses.append(_pose_at(np.asarray(xyz_mm, dtype=np.float64) * 1e-3, rot))
    if interp == "line":
        _check_start(q, br, tool, CartesianPolyline.kind)
        return CartesianPolyline(poses=[kin.fkine(q, tool), *poses],
                                 durations_s=[duration_s / len(poses)] * len(poses),
                                 tool_m=tuple(tool), branch=br, label="waypoints")
    via, prev = [], q
    for i, p in enumerate(poses):
        try:
            prev = ik_near(p, br, prev, tool)
        except kin.IKError as exc:
            raise kin.IKError(f"via pose {i + 1}: {exc}", reason=exc.reason) from None
        via.append(prev)
    return MultiSegment(q0=tuple(q), waypoints=np.array(via), blend_s=blend_s)


MAX_WAYPOINTS_FILE_BYTES: int = 4 * 2**20
"""Largest via-point file read [bytes] (a via point is a line of about 50)."""


def _text_file(path: Any, what: str) -> str:
    """The UTF-8 text of a regular file of at most :data:`MAX_WAYPOINTS_FILE_BYTES`."""
    return read_regular_text(path, what, limit=MAX_WAYPOINTS_FILE_BYTES)


def _csv_rows(text: str, where: str, counts: tuple[int, ...], what: str, finite: str
              ) -> list[tuple[int, list[float]]]:
    """``(line number, numbers)`` of each data row of a CSV text: a header row (first line,
    not numbers) and lines starting with ``#`` are skipped; every other row has as many finite
    numbers as one of ``counts`` (``what`` and ``finite`` say what a row is, for messages)."""
    rows: list[tuple[int, list[float]]] = []
    for n, cells in enumerate(csv.reader(text.splitlines()), start=1):
        if not cells or not "".join(cells).strip() or cells[0].lstrip().startswith("#"):
            continue
        try:
            vals = [float(c) for c in cells]
        except ValueError:
            if not rows and n == 1:
                continue  # a header
            raise ValueError(f"{where}, line {n}: expected {what}, got "
                             f"{','.join(cells)!r}") from None
        if len(vals) not in counts or not all(math.isfinite(v) for v in vals):
            raise ValueError(f"{where}, line {n}: expected {finite}, got "
                             f"{','.join(cells)!r}")
        rows.append((n, vals))
    return rows


def waypoints_from_csv(path: Any) -> NDArray[np.float64]:
    """Joint via points from a CSV file: one row of 6 angles in **degrees** per via point; a
    header row and lines starting with ``#`` are skipped. Returns (m, 6) [rad]. The file must
    be a regular file of at most :data:`MAX_WAYPOINTS_FILE_BYTES`.

    Raises:
        ValueError: naming the file and the line that is not 6 numbers, or an empty file.
    """
    text = _text_file(path, "waypoints file")
    rows = _csv_rows(text, f"waypoints file {path}", (6,), "6 angles in degrees",
                     "6 finite angles in degrees")
    if not rows:
        raise ValueError(f"waypoints file {path} has no via points (rows of 6 angles in "
                         "degrees)")
    lim = np.degrees(params.JOINT_LIMITS_RAD)
    for n, vals in rows:
        for j, v in enumerate(vals):  # as --to refuses a pose the arm cannot reach
            if not lim[j, 0] <= v <= lim[j, 1]:
                raise ValueError(f"waypoints file {path}, line {n}: {params.JOINT_NAMES[j]} = "
                                 f"{v:g} deg lies outside its range [{lim[j, 0]:.0f}, "
                                 f"{lim[j, 1]:.0f}] deg")
    return np.radians(np.array([r for _, r in rows]))


POSE_KEYS: tuple[str, ...] = ("x", "y", "z", "roll", "pitch", "yaw")
"""The fields of a via pose in a JSON pose file: position [mm], roll-pitch-yaw [deg]."""


def poses_from_file(path: Any) -> list[tuple[list[float], list[float] | None]]:
    """Cartesian via poses of the tool from a file, in the base frame, **mm and degrees**.

    * ``.json``: a list (or ``{"poses": [...]}``) whose items are ``[x, y, z]``,
      ``[x, y, z, roll, pitch, yaw]`` or objects with the keys of :data:`POSE_KEYS`
      (``roll``, ``pitch``, ``yaw`` together or not at all);
    * anything else is CSV: rows ``X,Y,Z`` or ``X,Y,Z,ROLL,PITCH,YAW``; a header row and lines
      starting with ``#`` are skipped.

    A pose without an orientation keeps the one before it. The file must be a regular file of
    at most :data:`MAX_WAYPOINTS_FILE_BYTES`.

    Returns:
        ``(xyz_mm, rpy_deg or None)`` per via pose.

    Raises:
        ValueError: naming the file and the line or item that is not a pose, or no poses.
    """
    what = f"pose waypoints file {path}"
    out: list[tuple[list[float], list[float] | None]] = []
    if Path(path).suffix.lower() == ".json":
        try:
            data = json.loads(_text_file(path, "pose waypoints file"),
                              parse_constant=lambda c: float("nan"))
        except (json.JSONDecodeError, RecursionError) as exc:
            raise ValueError(f"{what} is not valid JSON ({type(exc).__name__})") from None
        if isinstance(data, Mapping) and set(data) == {"poses"}:
            data = data["poses"]
        if not isinstance(data, list):
            raise ValueError(f"{what}: expected a list of poses (or {{\"poses\": [...]}}), "
                             f"got {type(data).__name__}")
        for i, item in enumerate(data):
            if isinstance(item, Mapping):
                extra = sorted(set(item) - set(POSE_KEYS))
                if extra or not {"x", "y", "z"} <= set(item) or (
                        0 < len({"roll", "pitch", "yaw"} & set(item)) < 3):
                    raise ValueError(f"{what}, item {i}: expected the keys x, y, z [mm] and "
                                     f"optionally roll, pitch, yaw [deg], got "
                                     f"{short_repr(dict(item))}")
                item = [item[k] for k in POSE_KEYS if k in item]
            ok = isinstance(item, list) and len(item) in (3, 6) and all(
                isinstance(v, (int, float)) and not isinstance(v, bool)
                and math.isfinite(v) for v in item)
            if not ok:
                raise ValueError(f"{what}, item {i}: expected [x, y, z] [mm] or [x, y, z, "
                                 f"roll, pitch, yaw] [mm, deg] (finite numbers), got "
                                 f"{short_repr(item)}")
            vals = [float(v) for v in item]
            out.append((vals[:3], vals[3:] or None))
    else:
        for _, vals in _csv_rows(_text_file(path, "pose waypoints file"), what, (3, 6),
                                 "X,Y,Z [mm] or X,Y,Z,ROLL,PITCH,YAW [mm, deg]",
                                 "3 or 6 finite numbers X,Y,Z[,ROLL,PITCH,YAW] [mm, deg]"):
            out.append((vals[:3], vals[3:] or None))
    if not out:
        raise ValueError(f"{what} has no poses (rows X,Y,Z[,ROLL,PITCH,YAW] in mm and "
                         "degrees)")
    return out


PICK_MM: tuple[float, float, float] = (550.0, -100.0, -100.0)
"""Where :func:`pick_and_place` picks [mm], base frame (the grasp point of the tool)."""
PLACE_MM: tuple[float, float, float] = (450.0, 350.0, -100.0)
"""Where it places [mm]."""
APPROACH_MM: float = 150.0
"""Height of the approach above the pick and place points [mm]."""


def pick_and_place(*, tool_m: ArrayLike | None = None, branch: str = DEFAULT_PATH_BRANCH,
                   move_s: float = 1.5, vertical_s: float = 0.8, dwell_s: float = 0.3
                   ) -> CartesianPolyline:
    """The study's pick-and-place task, flange down: approach above :data:`PICK_MM`, descend
    :data:`APPROACH_MM`, dwell (the grasp at ``t_grasp``: :func:`grasp_time_s`), lift, move
    above :data:`PLACE_MM` (turning the tool 90° about z on the way), descend, dwell (the
    release), lift. Segment times [s]: ``move_s`` for the approach and the transfer,
    ``vertical_s`` for each descent and lift, ``dwell_s`` at the grasp and the release."""
    rot = _rotation_deg(*DOWN_RPY_DEG)
    rot_place = _rotation_deg(DOWN_RPY_DEG[0], DOWN_RPY_DEG[1], DOWN_RPY_DEG[2] + 90.0)
    pick = np.array(PICK_MM) * 1e-3
    place = np.array(PLACE_MM) * 1e-3
    up = np.array([0.0, 0.0, APPROACH_MM * 1e-3])
    start = _pose_at(pick + up + np.array([-0.1, 0.0, 0.1]), rot)
    poses = [start, _pose_at(pick + up, rot), _pose_at(pick, rot), _pose_at(pick, rot),
             _pose_at(pick + up, rot), _pose_at(place + up, rot_place),
             _pose_at(place, rot_place), _pose_at(place, rot_place),
             _pose_at(place + up, rot_place)]
    durations = [move_s, vertical_s, dwell_s, vertical_s, move_s, vertical_s, dwell_s,
                 vertical_s]
    starts = np.r_[0.0, np.cumsum(durations)]
    grasp = (float(starts[2] + dwell_s / 2), float(starts[6] + dwell_s / 2))
    return CartesianPolyline(poses=poses, durations_s=durations,
                             tool_m=tuple(kin.tool_offset(tool_m)), branch=branch,
                             label="pick-and-place", grasp=grasp)


def grasp_time_s(task: Reference) -> tuple[float, float]:
    """``(t_grasp, t_release)`` [s] of a reference that grasps (:attr:`Reference.grasp_s`);
    for :func:`pick_and_place` the middle of its two dwells (2.45 s and 5.85 s by default).

    Raises:
        ValueError: the reference does not grasp (naming it).
    """
    if not isinstance(task, Reference) or task.grasp_s is None:
        what = task.describe() if isinstance(task, Reference) else type(task).__name__
        raise ValueError(f"task must be a reference that grasps (e.g. pick_and_place()), got "
                         f"{what}")
    return task.grasp_s


CIRCLE_AT_SPEED_MM_S: float = 500.0
"""Peak tool speed of :func:`circle_at_speed` [mm/s]."""


def circle_at_speed(*, tool_m: ArrayLike | None = None, branch: str = DEFAULT_PATH_BRANCH,
                    radius_mm: float = 150.0, laps: float = 2.0) -> CartesianCircle:
    """The study's circle at speed: two laps of a 150 mm circle about
    :data:`DEFAULT_CENTRE_MM` in the horizontal plane, flange down, timed so the tool peaks
    at :data:`CIRCLE_AT_SPEED_MM_S` (``1.875·2π·r·laps / duration``)."""
    duration = 1.875 * 2 * math.pi * radius_mm * laps / CIRCLE_AT_SPEED_MM_S
    return CartesianCircle(centre_m=tuple(np.array(DEFAULT_CENTRE_MM) * 1e-3),
                           radius_m=radius_mm * 1e-3, plane="xy",
                           rotation=_rotation_deg(*DOWN_RPY_DEG), move_s=round(duration, 3),
                           laps=laps, tool_m=tuple(kin.tool_offset(tool_m)), branch=branch)
