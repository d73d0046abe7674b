"""Load the PUMA 560 plant and nominal models from the MJCF in ``assets/``.

Two models take part in every closed-loop run:

* the **plant**: the MuJoCo model as it really is in the scenario (it may carry a payload,
  have friction switched on, or be disturbed);
* the **nominal** model: what the controller's designer believes (no payload, no
  disturbance). The controller forms its computed torque on the nominal model only.

Both come from :func:`load_model`. Each call returns a model of its own (a copy of a cached
compile), so editing one model (payload, friction, parameter errors) never touches another;
:func:`shared_model` is the cached model itself, for code that only reads it.

Friction: the robot file carries the viscous ``damping = G²·B`` and Coulomb
``frictionloss = |G|·(Tc⁺ − Tc⁻)/2`` borrowed from Corke's ``mdl_puma560``. The paper's robot,
``p560m``, has none, so ``friction=False`` (zeroing both) is the default everywhere.

Payload semantics (``combine``): the payload is a point mass welded to link 6 at a position in
the link-6 frame; it adds to link 6's own mass. This is what the toolbox's Python port does
(``__payload_combine`` in the reference data). The MATLAB toolbox's ``payload(m, p)`` instead
*replaces* link 6's mass and centre of mass (``overwrite``); :mod:`pumactl.dynamics` can
compute both, the MuJoCo model only the physical one.
"""

from __future__ import annotations

import contextlib
import copy
import threading
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
from numpy.typing import NDArray

from pumactl import params
from pumactl._validate import vector
from pumactl.dynamics import Payload

ROBOT_XML = "puma560.xml"
SCENE_XML = "scene.xml"

POSES: dict[str, NDArray[np.float64]] = {
    "qz": params.Q_ZERO_RAD,
    "qr": params.Q_READY_RAD,
    "qs": params.Q_STRETCH_RAD,
    "qn": params.Q_NOMINAL_RAD,
    "qf": params.Q_GOAL_RAD,
}
"""Named poses [rad], the Robotics Toolbox's for the AKB PUMA: ``qz`` zero pose, ``qr``
ready (upright), ``qs`` stretched along x, ``qn`` nominal table-top picking pose; and ``qf``
the paper's goal (see :mod:`pumactl.params`)."""

LINK_BODIES: tuple[str, ...] = ("link1", "link2", "link3", "link4", "link5", "link6")
PAYLOAD_BODY = "payload"


ASSETS_DIR = "assets"
"""The model files live in ``assets/`` at the repository root. A wheel carries them as the
package ``pumactl.assets`` (``package_dir`` in setup.py maps ``assets/`` there), so an
installed copy has them in ``pumactl/assets/``; a source checkout or an editable install
finds them beside the package, in the repository's ``assets/``."""


def asset_dirs() -> list[Path]:
    """Where :func:`asset_path` looks, in order: ``pumactl/assets`` (an installed wheel), then
    the ``assets/`` folder beside the package directory (a checkout, an editable install)."""
    package = Path(__file__).resolve().parent
    return [package / ASSETS_DIR, package.parent / ASSETS_DIR]


def asset_path(name: str = SCENE_XML) -> Path:
    """Path of a model asset (``"scene.xml"`` or ``"puma560.xml"``).

    Raises:
        ValueError: if ``name`` is not one of the model's assets.
        FileNotFoundError: the assets are missing from this installation (a broken install).
    """
    if name not in (SCENE_XML, ROBOT_XML):
        raise ValueError(f"asset {name!r} is not a pumactl model file; valid: "
                         f"{[ROBOT_XML, SCENE_XML]}")
    for folder in asset_dirs():
        # both files must be there: scene.xml includes puma560.xml from its own folder
        if (folder / SCENE_XML).is_file() and (folder / ROBOT_XML).is_file():
            return folder / name
    raise FileNotFoundError(
        f"the model files {ROBOT_XML} and {SCENE_XML} are not in "
        f"{' or '.join(str(d) for d in asset_dirs())}; reinstall pumactl (pip install .)"
    )


def load_model(*, scene: bool = True, friction: bool = False,
               payload: Payload | None = None, visual: bool = True,
               payload_body: bool = False) -> mujoco.MjModel:
    """Compile a fresh PUMA 560 model from the packaged MJCF.

    Args:
        scene: include floor, lights and cameras (``scene.xml``); ``False`` loads the robot
            alone. The dynamics are the same either way.
        friction: keep the borrowed viscous and Coulomb friction. ``False`` (default) zeroes
            ``dof_damping`` and ``dof_frictionloss``: the paper's ``p560m`` has none.
        payload: a :class:`Payload` welded to link 6 (combine semantics), or ``None``.
        visual: keep the geoms. Every geom is visual (no mass, no collisions: the links
            carry explicit inertials), so ``False`` changes no dynamics — stepping is bit for
            bit the same (tested) — and makes ``mj_step``/``mj_forward`` ~20 % cheaper; the
            lockstep loop (:mod:`pumactl.sim.lockstep`) uses it. Nothing to render then.
        payload_body: add the payload body even without a payload (a massless body at the
            paper's ``[0, 0, 0.1]`` m, or at ``payload.pos_m`` for a zero-mass payload):
            stepping is bit for bit the same (tested), and models with and without a
            payload then share one ``MjData`` layout, as ``mujoco.batch``'s ``set_models``
            needs.

    Returns:
        A new ``MjModel`` that shares nothing with any other.
    """
    return copy.copy(shared_model(scene=scene, friction=friction, payload=payload,
                                  visual=visual, payload_body=payload_body))


def shared_model(*, scene: bool = True, friction: bool = False,
                 payload: Payload | None = None, visual: bool = True,
                 payload_body: bool = False) -> mujoco.MjModel:
    """The compiled model :func:`load_model` copies, itself: **read-only** (stepping and
    ``mj_inverse`` only read a model; writing to this one would change every later
    :func:`load_model` with the same arguments). Saves the ~0.3 ms copy where a run only
    reads its model (:func:`pumactl.simulate.simulate`'s default nominal model).
    Arguments as for :func:`load_model`."""
    if not isinstance(friction, (bool, np.bool_)):
        raise ValueError(f"friction must be True or False, got {friction!r}")
    if payload is not None and not isinstance(payload, Payload):
        raise ValueError(
            f"payload must be a pumactl.model.Payload or None, got {type(payload).__name__}"
        )
    key = (bool(scene), bool(friction), payload, bool(visual), bool(payload_body))
    cached = _COMPILED.get(key)
    if cached is None:
        cached = remember(_COMPILED, key, _compile(*key), _COMPILED_MAX)
    return cached


def remember(cache: dict, key: Any, value: Any, most: int) -> Any:
    """``cache[key] = value``, first dropping the oldest entry when ``cache`` holds ``most``
    (a bounded memo shared by threads: a race can at worst drop one entry too many).
    Returns ``value``."""
    if len(cache) >= most:
        with contextlib.suppress(StopIteration, RuntimeError, KeyError):
            cache.pop(next(iter(cache)))
    cache[key] = value
    return value


_COMPILED: dict[tuple, mujoco.MjModel] = {}
"""Compiled models by ``load_model`` arguments; only copies are handed out (a compile costs
~1-2 ms, a copy ~0.1-0.4 ms: most of a short run's set-up)."""
_COMPILED_MAX = 64


@contextlib.contextmanager
def pooled_data(model: mujoco.MjModel) -> Iterator[mujoco.MjData]:
    """An ``MjData`` for ``model`` in exactly the state ``mujoco.MjData(model)`` starts in,
    taken from (and given back to) a small per-thread pool of used ones.

    Making an ``MjData`` costs ~0.6 ms in the Python bindings (its array views), two per
    closed-loop run; ``mj_resetData`` costs ~4 µs and leaves every field as a fresh one has it
    (tested field by field). Data are pooled by the model's sizes (every integer ``n*`` field
    of ``mjModel``, which fix ``mjData``'s layout) and reset with *this* model, so any model
    of the same layout may take one. Use it only for data that does not outlive the block.
    """
    key = data_layout(model)
    pool = _pool().setdefault(key, [])
    data = pool.pop() if pool else None
    if data is None:
        data = mujoco.MjData(model)
    else:
        mujoco.mj_resetData(model, data)
    try:
        yield data
    finally:
        if len(pool) < _POOL_MAX:
            pool.append(data)


_POOL_MAX = 4
_THREAD = threading.local()
_SIZE_FIELDS: tuple[str, ...] = ()


def _pool() -> dict[tuple, list[mujoco.MjData]]:
    pool = getattr(_THREAD, "pool", None)
    if pool is None:
        pool = _THREAD.pool = {}
    return pool


def data_layout(model: mujoco.MjModel) -> tuple:
    """The sizes that fix an ``MjData``'s layout: every integer ``n*`` field of ``model``
    (what :func:`pooled_data` pools by, and ``mujoco.batch``'s ``set_models`` needs equal)."""
    global _SIZE_FIELDS
    if not _SIZE_FIELDS:
        _SIZE_FIELDS = tuple(k for k in dir(model) if k.startswith("n")
                             and isinstance(getattr(model, k), int))
    return tuple(getattr(model, k) for k in _SIZE_FIELDS)


def _compile(scene: bool, friction: bool, payload: Payload | None, visual: bool,
             payload_body: bool) -> mujoco.MjModel:
    spec = mujoco.MjSpec.from_file(str(asset_path(SCENE_XML if scene else ROBOT_XML)))
    if payload is not None and payload.mass_kg > 0.0:
        _add_payload_body(spec, payload)
    elif payload_body:
        _add_payload_body(spec, payload if payload is not None else Payload(0.0, [0.0, 0.0, 0.1]))
    if not visual:
        for geom in list(spec.geoms):
            spec.delete(geom)
    model = spec.compile()
    set_friction(model, bool(friction))
    return model


def _add_payload_body(spec: mujoco.MjSpec, payload: Payload) -> None:
    body = spec.body("link6").add_body(name=PAYLOAD_BODY, pos=list(payload.pos_m))
    body.explicitinertial = True
    body.mass = payload.mass_kg
    body.ipos = [0.0, 0.0, 0.0]
    body.inertia = [0.0, 0.0, 0.0]  # a point mass, as in the toolbox
    if payload.mass_kg == 0.0:
        return  # a massless body (see load_model's payload_body): nothing to show
    # A visual block whose size grows with the mass (steel, 7850 kg/m^3); no mass of its own.
    side = float(np.cbrt(payload.mass_kg / 7850.0))
    body.add_geom(
        type=mujoco.mjtGeom.mjGEOM_BOX, size=[side / 2] * 3, contype=0, conaffinity=0,
        group=2, mass=0.0, rgba=[0.25, 0.45, 0.85, 1.0],
    )


def set_friction(model: mujoco.MjModel, enabled: bool) -> None:
    """Switch the borrowed joint friction on (values from :mod:`pumactl.params`) or off.

    Edits ``model`` in place: ``dof_damping = G²·B`` [N·m·s/rad] and
    ``dof_frictionloss = |G|·(Tc⁺ − Tc⁻)/2`` [N·m], or zero for both.
    """
    ids = joint_dof_ids(model)
    if enabled:
        model.dof_damping[ids] = params.viscous_nms_per_rad()
        model.dof_frictionloss[ids] = params.coulomb_symmetric_nm()
    else:
        model.dof_damping[ids] = 0.0
        model.dof_frictionloss[ids] = 0.0


def joint_dof_ids(model: mujoco.MjModel) -> NDArray[np.intp]:
    """DOF addresses of joints ``j1..j6`` in order."""
    return np.array([model.jnt_dofadr[model.joint(n).id] for n in params.JOINT_NAMES])


def has_friction(model: mujoco.MjModel) -> bool:
    """Whether any joint of ``model`` has damping or friction loss."""
    return bool(np.any(model.dof_damping) or np.any(model.dof_frictionloss))


def payload_of(model: mujoco.MjModel) -> Payload | None:
    """The payload welded to link 6 of ``model``, or ``None``."""
    bid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, PAYLOAD_BODY)
    if bid < 0:
        return None
    return Payload(float(model.body_mass[bid]), model.body_pos[bid].copy())


def pose(name: str | Sequence[float]) -> NDArray[np.float64]:
    """A joint configuration [rad] by name (``qz``, ``qr``, ``qf``) or as 6 numbers."""
    if isinstance(name, str):
        if name not in POSES:
            raise ValueError(f"unknown pose {name!r}; valid: {sorted(POSES)}")
        return POSES[name].copy()
    return vector("pose", name)


def summary(model: mujoco.MjModel) -> str:
    """A short human-readable description of ``model``: masses, armature, friction, payload."""
    ids = joint_dof_ids(model)
    lines = [f"PUMA 560 (AKB) — MuJoCo {mujoco.__version__}, timestep {model.opt.timestep} s, "
             f"integrator {mujoco.mjtIntegrator(model.opt.integrator).name}"]
    lines.append("joint  mass[kg]  armature[kg·m²]  damping[N·m·s/rad]  frictionloss[N·m]")
    for i, name in enumerate(params.JOINT_NAMES):
        bid = model.body(LINK_BODIES[i]).id
        lines.append(
            f"{name:5s}  {model.body_mass[bid]:8.3f}  {model.dof_armature[ids[i]]:15.5f}  "
            f"{model.dof_damping[ids[i]]:18.5f}  {model.dof_frictionloss[ids[i]]:17.5f}"
        )
    pl = payload_of(model)
    lines.append("payload: none" if pl is None else
                 f"payload: {pl.mass_kg:g} kg at {pl.pos_m.tolist()} m (link-6 frame)")
    return "\n".join(lines)


def state_view(data: mujoco.MjData) -> NDArray[np.float64]:
    """A writable (2, nv) view of ``data`` whose rows are ``qpos`` and ``qvel`` themselves.

    MuJoCo allocates ``qvel`` right after ``qpos`` in its arena (64-byte aligned), so one
    strided view covers both and a state copy is one NumPy call instead of two. The view is
    checked to alias exactly ``data.qpos`` and ``data.qvel``; if the layout ever differs, a
    ``ValueError`` says so (the caller falls back to two copies).
    """
    qpos, qvel = data.qpos, data.qvel
    delta = qvel.ctypes.data - qpos.ctypes.data
    itemsize = qpos.itemsize
    if qpos.shape != qvel.shape or delta < qpos.nbytes or delta % itemsize \
            or qpos.strides != (itemsize,) or qvel.strides != (itemsize,):
        raise ValueError("qpos and qvel do not form one strided block")
    view = np.lib.stride_tricks.as_strided(qpos, shape=(2, qpos.size),
                                           strides=(delta, itemsize))
    if view[0].ctypes.data != qpos.ctypes.data or view[1].ctypes.data != qvel.ctypes.data:
        raise ValueError("qpos and qvel do not form one strided block")
    return view


class _TwoArrays:
    """Fallback for :func:`state_view`: ``x[...] = y`` copies into/out of qpos and qvel."""

    def __init__(self, data: mujoco.MjData) -> None:
        self.qpos, self.qvel = data.qpos, data.qvel

    def __getitem__(self, row: int) -> NDArray[np.float64]:
        return (self.qpos, self.qvel)[row]

    def __setitem__(self, key: Any, value: Any) -> None:
        self.qpos[...] = value[0]
        self.qvel[...] = value[1]

    def __array__(self, dtype: Any = None, copy: Any = None) -> NDArray[np.float64]:
        return np.stack([self.qpos, self.qvel]).astype(dtype or np.float64)


def state_of(data: mujoco.MjData) -> Any:
    """``(qpos, qvel)`` of ``data`` as one writable (2, 6) block (:func:`state_view`), or an
    object that copies the two arrays where MuJoCo's layout does not allow one."""
    try:
        return state_view(data)
    except ValueError:  # pragma: no cover - MuJoCo's arena layout changed
        return _TwoArrays(data)
