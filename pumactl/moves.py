"""Drawn moves: the start, goal, duration and path of a held-out (or training) scenario.

A study scenario no longer always runs the paper's move (``q0 → qf`` along ``jtraj`` in
5 s): :func:`draw_move` draws one from this family, from a NumPy generator, so the same seed
gives the same move.

* **Ranges.** Start and goal lie in the *trimmed* joint ranges (:func:`trimmed_ranges`):
  each joint's range ``[lo, hi]`` (:data:`pumactl.params.JOINT_LIMITS_RAD`) less
  :data:`TRIM` (10 %) of its width at each end, ``[lo + 0.1·(hi − lo), hi − 0.1·(hi − lo)]``
  (for j1 ``[−128°, 128°]``).
* **Duration** ``T`` uniform in :data:`DURATION_RANGE_S` (2–8 s; mean 5 s, the paper's),
  rounded to whole milliseconds (the plant's step).
* **Families** (:data:`MOVE_FAMILIES`):

  - ``joint``: the quintic ``jtraj(q0, qf)`` over ``T`` (:class:`~pumactl.references.JointMove`).
    ``q0`` and a candidate goal ``g`` are uniform in the trimmed box; the goal is
    ``qf = q0 + c·(g − q0)`` with ``c = min(1, ρ·min_j v_j·T / (1.875·|g_j − q0_j|))``, so
    that no joint's peak speed (``1.875·|Δ_j|/T`` for the quintic) exceeds
    :data:`SPEED_FRACTION` (ρ = 0.8) of its speed limit ``v_j``
    (:data:`pumactl.params.JOINT_SPEED_LIMIT_RAD_S`). ``qf`` lies on the segment from
    ``q0`` to ``g``, so inside the box too.
  - ``line``: a straight line of the tool (the flange) in the base frame from the pose at
    ``q0`` to the pose at ``g`` (orientation by slerp), position along a rest-to-rest
    quintic over ``T``, followed through the closed-form IK on ``q0``'s branch with each
    joint continuous (:func:`pumactl.references.line_to`, what ``--to X,Y,Z --interp line``
    runs). ``q0`` and ``g`` uniform in the trimmed box; when the path's peak joint speed
    exceeds ρ of a limit, the goal pose is pulled towards the start along the line (the
    fraction ``0.95·ρ/r`` of the way, ``r`` the peak ratio, at most
    :data:`MAX_SHRINKS` times). A draw is kept only if the whole joint path (checked every
    :data:`~pumactl.references.CHECK_DT_S`) lies in the trimmed box, its peak speeds are
    under ρ of the limits and IK finds it (no singular or unreachable pose, no branch
    flip); else ``q0`` and ``g`` are drawn again (up to :data:`MAX_TRIES` times).

* **Move-speed class** (:func:`speed_class`) by the peak-speed ratio
  ``r = max_j max_t |q̇_d,j(t)| / v_j`` of the reference (exact for a ``joint`` move,
  ``1.875·|Δ_j|/(T·v_j)``; over the 1 ms grid for a ``line``): ``slow`` ``r < 0.3``,
  ``medium`` ``0.3 ≤ r < 0.6``, ``fast`` ``r ≥ 0.6`` (:data:`SPEED_CLASS_EDGES`).

Why ρ = 0.8: a rest-to-rest move is tracked to well under a degree by a tuned PD-CTC, so
its actual speeds stay under the limit and the study's ``speed`` constraint (≤ 1 % of the
samples over a limit) can be met by every law; the margin covers the transients of the
disturbances (docs/tuning.md states how this was checked).
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from typing import Any

import numpy as np
from numpy.typing import NDArray

from pumactl import kinematics as kin
from pumactl import params
from pumactl import references as refs

__all__ = [
    "DURATION_RANGE_S", "MOVE_FAMILIES", "SPEED_CLASSES", "SPEED_CLASS_EDGES",
    "SPEED_FRACTION", "TRIM", "draw_move", "move_reference", "move_text", "peak_speed_ratio",
    "quintic_speed_ratio",
    "speed_class", "trimmed_ranges",
]

TRIM: float = 0.10
"""Share of each joint's range left out at each end of the box that starts and goals are
drawn in."""
DURATION_RANGE_S: tuple[float, float] = (2.0, 8.0)
"""Range of a drawn move's duration [s] (uniform; mean 5 s, the paper's move)."""
SPEED_FRACTION: float = 0.8
"""Largest peak joint speed of a drawn move as a fraction of the joint's speed limit."""
MOVE_FAMILIES: tuple[str, ...] = ("joint", "line")
"""``joint``: ``jtraj`` between two configurations; ``line``: a straight tool-space line."""
SPEED_CLASSES: tuple[str, ...] = ("slow", "medium", "fast")
SPEED_CLASS_EDGES: tuple[float, float] = (0.3, 0.6)
"""Peak-speed ratio edges of the classes: slow ``< 0.3 ≤`` medium ``< 0.6 ≤`` fast."""
MAX_TRIES: int = 200
"""Draws of ``(q0, g)`` a line may take before :func:`draw_move` gives up (never reached in
10 000 draws: about 2 tries on average)."""
MAX_SHRINKS: int = 4
"""Times a too fast line's goal is pulled towards its start before it is drawn again."""
_QUINTIC_PEAK = 1.875
"""Peak of ``d/ds (10s³ − 15s⁴ + 6s⁵)``: a quintic move's peak speed is ``1.875·Δ/T``."""


def trimmed_ranges(trim: float = TRIM) -> NDArray[np.float64]:
    """The joint ranges less ``trim`` of their width at each end, (6, 2) [rad]."""
    lim = params.JOINT_LIMITS_RAD
    width = lim[:, 1] - lim[:, 0]
    return np.stack([lim[:, 0] + trim * width, lim[:, 1] - trim * width], axis=1)


def speed_class(ratio: float) -> str:
    """The move-speed class of a peak-speed ratio (:data:`SPEED_CLASS_EDGES`)."""
    r = float(ratio)
    if not (math.isfinite(r) and r >= 0.0):
        raise ValueError(f"peak-speed ratio must be a finite number >= 0, got {ratio!r}")
    lo, hi = SPEED_CLASS_EDGES
    return SPEED_CLASSES[0] if r < lo else SPEED_CLASSES[1] if r < hi else SPEED_CLASSES[2]


def quintic_speed_ratio(q0: Any, qf: Any, duration_s: float) -> float:
    """The peak-speed ratio of ``jtraj(q0, qf)`` over ``duration_s`` [s]:
    ``max_j 1.875·|qf_j − q0_j| / (duration_s·v_j)`` (the paper's move: 0.39, medium)."""
    d = np.abs(np.asarray(qf, dtype=np.float64) - np.asarray(q0, dtype=np.float64))
    return float(np.max(_QUINTIC_PEAK * d / (float(duration_s) * params.JOINT_SPEED_LIMIT_RAD_S)))


def peak_speed_ratio(reference: refs.Reference, dt_s: float = refs.CHECK_DT_S) -> float:
    """``max_j max_t |q̇_d,j(t)| / v_j`` of ``reference`` sampled every ``dt_s`` [s] over its
    duration (``v_j`` the joint speed limits)."""
    n = max(2, int(math.ceil(reference.duration_s / dt_s)) + 1)
    _, qd, _ = reference.sample(np.linspace(0.0, reference.duration_s, n))
    return float(np.max(np.abs(qd) / params.JOINT_SPEED_LIMIT_RAD_S))


_CACHE: dict[str, refs.Reference] = {}
_CACHE_SIZE = 1024
"""Most references :func:`move_reference` keeps (the oldest is dropped first)."""


def move_text(move: str | Mapping[str, Any]) -> str:
    """A move's plain data as canonical JSON (sorted keys, no spaces): what a
    :class:`~pumactl.sweep.RunSpec` stores."""
    if isinstance(move, str):
        try:
            move = json.loads(move)
        except json.JSONDecodeError as exc:
            raise ValueError(f"move must be a reference's plain data as JSON, got "
                             f"{move[:80]!r}: {exc.msg}") from None
    if not isinstance(move, Mapping):
        raise ValueError(f"move must be a reference's plain data (a mapping with 'kind'), "
                         f"got {type(move).__name__}")
    return json.dumps(dict(move), sort_keys=True, separators=(",", ":"))


def move_reference(move: str | Mapping[str, Any]) -> refs.Reference:
    """The :class:`~pumactl.references.Reference` of a move's plain data
    (:meth:`~pumactl.references.Reference.to_dict`, or its JSON), built once per process for
    each distinct move (a tool-space line checks its path on construction, ~0.3 s).

    Raises:
        ValueError: not a reference's plain data (names what is wrong).
        IKError: a tool-space path that leaves the reach, the ranges or the speed limits.
    """
    text = move_text(move)
    ref = _CACHE.get(text)
    if ref is None:
        ref = _remember(text, refs.from_dict(json.loads(text)))
    return ref


def _remember(text: str, ref: refs.Reference) -> refs.Reference:
    if len(_CACHE) >= _CACHE_SIZE:
        _CACHE.pop(next(iter(_CACHE)))
    _CACHE[text] = ref
    return ref


def _duration(rng: np.random.Generator, span: tuple[float, float]) -> float:
    lo, hi = (float(v) for v in span)
    if not (math.isfinite(lo) and math.isfinite(hi) and 0.0 < lo <= hi):
        raise ValueError(f"duration range must be 0 < lo <= hi [s], got {span!r}")
    return max(1e-3, round(float(rng.uniform(lo, hi)) * 1000.0) / 1000.0)


def _joint_move(rng: np.random.Generator, box: NDArray[np.float64], t_s: float
                ) -> tuple[refs.JointMove, float]:
    q0 = rng.uniform(box[:, 0], box[:, 1])
    g = rng.uniform(box[:, 0], box[:, 1])
    d = g - q0
    vmax = params.JOINT_SPEED_LIMIT_RAD_S
    with np.errstate(divide="ignore"):
        room = SPEED_FRACTION * vmax * t_s / (_QUINTIC_PEAK * np.abs(d))
    c = min(1.0, float(np.min(room)))
    qf = q0 + c * d
    ratio = quintic_speed_ratio(q0, qf, t_s)
    return refs.JointMove(q0=tuple(q0), qf=tuple(qf), move_s=t_s), ratio


def _line_joints(q0: NDArray[np.float64], p0: NDArray[np.float64], p1: NDArray[np.float64],
                 branch: str, t_s: float) -> tuple[NDArray[np.float64], float] | None:
    """The quick check of a line from pose ``p0`` (the tool at ``q0``) to ``p1``: its joint
    path every 1 ms (closed-form IK, vectorised; continuous from ``q0``) and its peak-speed
    ratio by finite differences, or ``None`` if IK fails on it. The kept line is checked
    again, exactly, as a :class:`~pumactl.references.CartesianPolyline` (Jacobian rates)."""
    from scipy.spatial.transform import Rotation, Slerp  # a slow import: here, not at the top
    t = np.linspace(0.0, t_s, max(2, int(math.ceil(t_s / refs.CHECK_DT_S)) + 1))
    s = np.clip(t / t_s, 0.0, 1.0)
    s = s * s * s * (10.0 + s * (-15.0 + 6.0 * s))
    poses = np.tile(np.eye(4), (len(s), 1, 1))
    poses[:, :3, 3] = p0[:3, 3] + s[:, None] * (p1[:3, 3] - p0[:3, 3])
    slerp = Slerp([0.0, 1.0], Rotation.from_matrix(np.stack([p0[:3, :3], p1[:3, :3]])))
    poses[:, :3, :3] = slerp(s).as_matrix()
    try:
        q = kin.ik_solve(poses, branch)
    except kin.IKError:
        return None
    q[0] = q0 + np.remainder(q[0] - q0 + np.pi, 2.0 * np.pi) - np.pi
    q = np.unwrap(q, axis=0)
    qd = np.gradient(q, t, axis=0)
    return q, float(np.max(np.abs(qd) / params.JOINT_SPEED_LIMIT_RAD_S))


def _partway(p0: NDArray[np.float64], p1: NDArray[np.float64], c: float) -> NDArray[np.float64]:
    """The pose the fraction ``c`` of the way along the line (and slerp) from ``p0`` to ``p1``."""
    from scipy.spatial.transform import Rotation, Slerp  # a slow import: here, not at the top
    out = np.eye(4)
    out[:3, 3] = p0[:3, 3] + c * (p1[:3, 3] - p0[:3, 3])
    slerp = Slerp([0.0, 1.0], Rotation.from_matrix(np.stack([p0[:3, :3], p1[:3, :3]])))
    out[:3, :3] = slerp([c]).as_matrix()[0]
    return out


def _inside(q: NDArray[np.float64], box: NDArray[np.float64]) -> bool:
    return bool(np.all((q >= box[:, 0]) & (q <= box[:, 1])))


def _line_move(rng: np.random.Generator, box: NDArray[np.float64], t_s: float
               ) -> tuple[refs.CartesianPolyline, float]:
    for _ in range(MAX_TRIES):
        q0 = rng.uniform(box[:, 0], box[:, 1])
        g = rng.uniform(box[:, 0], box[:, 1])
        try:
            branch = kin.branch_of(q0)
        except kin.IKError:
            continue
        p0, target = kin.fkine(q0), kin.fkine(g)
        for _shrink in range(MAX_SHRINKS + 1):
            quick = _line_joints(q0, p0, target, branch, t_s)
            if quick is None or not _inside(quick[0], box):
                break
            if quick[1] > SPEED_FRACTION:
                target = _partway(p0, target, 0.95 * SPEED_FRACTION / quick[1])
                continue
            try:
                ref = refs.line_to(q0, target, t_s, branch=branch)
            except kin.IKError:
                break
            n = max(2, int(math.ceil(t_s / refs.CHECK_DT_S)) + 1)
            q, qd, _ = ref.sample(np.linspace(0.0, t_s, n))
            ratio = float(np.max(np.abs(qd) / params.JOINT_SPEED_LIMIT_RAD_S))
            if _inside(q, box) and ratio <= SPEED_FRACTION:
                return ref, ratio
            break
    raise RuntimeError(f"no tool-space line inside the trimmed ranges in {MAX_TRIES} draws")


def draw_move(rng: np.random.Generator, family: str,
              duration_range_s: tuple[float, float] = DURATION_RANGE_S) -> dict[str, Any]:
    """One move of ``family`` (:data:`MOVE_FAMILIES`) from ``rng`` (see the module docstring),
    its duration uniform in ``duration_range_s`` [s] (rounded to whole milliseconds).

    Returns:
        ``{"move_family", "duration_s", "move" (the reference's plain data),
        "peak_speed_ratio", "speed_class"}``.

    Raises:
        ValueError: an unknown family or a bad duration range.
    """
    if family not in MOVE_FAMILIES:
        raise ValueError(f"move family must be one of {', '.join(MOVE_FAMILIES)}, got "
                         f"{family!r}")
    box = trimmed_ranges()
    t_s = _duration(rng, duration_range_s)
    ref, ratio = (_joint_move if family == "joint" else _line_move)(rng, box, t_s)
    data = ref.to_dict()
    _remember(move_text(data), ref)  # a line is checked once per process
    return {"move_family": family, "duration_s": t_s, "move": data,
            "peak_speed_ratio": ratio, "speed_class": speed_class(ratio)}
