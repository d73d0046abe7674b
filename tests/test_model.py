"""The packaged MJCF against the toolbox reference data and pumactl.params."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from pumactl import params
from pumactl.model import (
    LINK_BODIES,
    Payload,
    asset_path,
    has_friction,
    joint_dof_ids,
    load_model,
    payload_of,
    pose,
    set_friction,
    summary,
)

TOL_NM = 1e-8
RIGID_VARIANTS = ("gravity_only", "rigid", "rigid_jm")
DISABLE_FRICTION = mujoco.mjtDisableBit.mjDSBL_DAMPER | mujoco.mjtDisableBit.mjDSBL_FRICTIONLOSS


def inverse(model: mujoco.MjModel, q, qd, qdd) -> np.ndarray:
    data = mujoco.MjData(model)
    data.qpos[:] = q
    data.qvel[:] = qd
    data.qacc[:] = qdd
    mujoco.mj_inverse(model, data)
    return data.qfrc_inverse.copy()


def rigid_model(variant: str) -> mujoco.MjModel:
    base, _, suffix = variant.partition("__")
    model = load_model(scene=False, friction=True,
                       payload=Payload.paper() if suffix == "payload_combine" else None)
    model.opt.disableflags |= DISABLE_FRICTION
    if base == "rigid":
        model.dof_armature[:] = 0.0
    return model


@pytest.mark.parametrize(
    "variant", [*RIGID_VARIANTS, *(v + "__payload_combine" for v in RIGID_VARIANTS)]
)
def test_mj_inverse_matches_reference_torques(rne_states, variant):
    model = rigid_model(variant)
    base = variant.split("__")[0]
    worst = 0.0
    for st in rne_states:
        qd = np.zeros(6) if base == "gravity_only" else st["qd"]
        qdd = np.zeros(6) if base == "gravity_only" else st["qdd"]
        tau = inverse(model, st["q"], qd, qdd)
        worst = max(worst, float(np.max(np.abs(tau - st["tau"][variant]))))
    assert worst <= TOL_NM, f"{variant}: max |mj_inverse - reference| = {worst:.3e} N·m"


def test_mass_matrix_equals_reference_plus_reflected_motor_inertia(rne_states):
    model = load_model(scene=False)
    data = mujoco.MjData(model)
    full = np.zeros((6, 6))
    for st in rne_states:
        data.qpos[:] = st["q"]
        mujoco.mj_forward(model, data)
        mujoco.mj_fullM(model, data, full)
        expected = st["inertia_rigid"] + np.diag(params.armature_kgm2())
        np.testing.assert_allclose(full, expected, rtol=0, atol=1e-10)


def test_viscous_term_is_gear_squared_times_b_times_qd(rne_states):
    model = load_model(scene=False, friction=True)
    model.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_FRICTIONLOSS
    no_damp = load_model(scene=False, friction=True)
    no_damp.opt.disableflags |= DISABLE_FRICTION
    for st in rne_states:
        viscous = inverse(model, st["q"], st["qd"], st["qdd"]) - inverse(
            no_damp, st["q"], st["qd"], st["qdd"]
        )
        np.testing.assert_allclose(
            viscous, params.viscous_nms_per_rad() * st["qd"], rtol=1e-12, atol=1e-12
        )


# MuJoCo's friction loss is a soft constraint. In inverse dynamics its force on dof i is
#   f_i = clip(-(qacc_i + b*qd_i) / R_i, -floss_i, +floss_i),  b = 2 / (dmax * timeconst),
# with the default solref (0.02 s, 1) and solimp dmax = 0.95: b = 105.26 1/s, and
# R_i = (1 - dmin)/dmin * A_ii (dmin = 0.9, A_ii MuJoCo's diagonal inverse-inertia estimate).
# It is the full Coulomb level iff |qacc_i + b*qd_i| >= floss_i * R_i. On this model
# floss*R <= ~0.7 rad/s^2 at moderate poses, so |qd| >= 0.05 rad/s with |qacc| <= 3 rad/s^2
# (b*|qd| - |qacc| >= 2.26) is on the saturated side; near qd = 0 the joint behaves instead
# like a stiff viscous damper of slope b / R_i.
B_FRICTION = 2.0 / (0.95 * 0.02)


def coulomb_states(n: int, seed: int = 7):
    rng = np.random.default_rng(seed)
    q = rng.uniform(-np.pi, np.pi, (n, 6))
    qd = rng.uniform(0.05, 1.5, (n, 6)) * rng.choice([-1.0, 1.0], (n, 6))
    qdd = rng.uniform(-3.0, 3.0, (n, 6))
    return q, qd, qdd


def test_coulomb_term_is_symmetric_level_where_saturated():
    model = load_model(scene=False, friction=True)
    model.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_DAMPER
    rigid = load_model(scene=False, friction=True)
    rigid.opt.disableflags |= DISABLE_FRICTION
    data = mujoco.MjData(model)
    for q, qd, qdd in zip(*coulomb_states(200), strict=True):
        data.qpos[:], data.qvel[:], data.qacc[:] = q, qd, qdd
        mujoco.mj_inverse(model, data)
        # The documented saturation condition holds on every joint of these states...
        floss_r = model.dof_frictionloss * data.efc_R[:6]
        assert np.all(np.abs(qdd + B_FRICTION * qd) >= floss_r)
        coulomb = data.qfrc_inverse - inverse(rigid, q, qd, qdd)
        # ...and the term is then exactly |G|·Tc_sym·sign(qd).
        np.testing.assert_allclose(
            coulomb, params.coulomb_symmetric_nm() * np.sign(qd), rtol=1e-12, atol=1e-9
        )


def test_coulomb_term_is_regularised_near_zero_velocity():
    model = load_model(scene=False, friction=True)
    model.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_DAMPER
    data = mujoco.MjData(model)
    data.qvel[:] = 1e-4  # b*qd = 0.0105 rad/s^2, far below floss*R
    mujoco.mj_inverse(model, data)
    rigid = load_model(scene=False)
    coulomb = data.qfrc_inverse - inverse(rigid, data.qpos, data.qvel, data.qacc)
    predicted = B_FRICTION * 1e-4 / data.efc_R[:6]
    np.testing.assert_allclose(coulomb, predicted, rtol=1e-9)
    assert np.all(np.abs(coulomb) < params.coulomb_symmetric_nm())


def relative_pose(model: mujoco.MjModel, data: mujoco.MjData, body: str) -> np.ndarray:
    base = model.body("base").id
    bid = model.body(body).id
    t_base = np.eye(4)
    t_base[:3, :3] = data.xmat[base].reshape(3, 3)
    t_base[:3, 3] = data.xpos[base]
    t_body = np.eye(4)
    t_body[:3, :3] = data.xmat[bid].reshape(3, 3)
    t_body[:3, 3] = data.xpos[bid]
    return np.linalg.solve(t_base, t_body)


@pytest.mark.parametrize("name", ["q0", "qf", "qr"])
def test_link6_frame_matches_kinematics_reference(kin_ref, name):
    model = load_model()
    data = mujoco.MjData(model)
    data.qpos[:] = kin_ref[name]["q"]
    mujoco.mj_kinematics(model, data)
    np.testing.assert_allclose(
        relative_pose(model, data, "link6"), kin_ref[name]["fkine_ee"], rtol=0, atol=1e-9
    )
    site = model.site("flange").id
    np.testing.assert_allclose(data.site_xpos[site], data.xpos[model.body("link6").id])
    for i, frame in enumerate(kin_ref[name].get("link_frames", [])):
        np.testing.assert_allclose(
            relative_pose(model, data, LINK_BODIES[i]), frame, rtol=0, atol=1e-9
        )


def test_link6_frame_matches_reference_on_random_states(rne_states):
    model = load_model(scene=False)
    data = mujoco.MjData(model)
    for st in rne_states:
        data.qpos[:] = st["q"]
        mujoco.mj_kinematics(model, data)
        np.testing.assert_allclose(
            relative_pose(model, data, "link6"), st["fkine_ee"], rtol=0, atol=1e-9
        )


def test_compiled_model_carries_the_parameter_table():
    model = load_model(scene=False, friction=True)
    ids = joint_dof_ids(model)
    for i, link in enumerate(params.links()):
        bid = model.body(LINK_BODIES[i]).id
        mass = params.LINK1_MASS_MUJOCO_KG if i == 0 else link.mass_kg
        inertia = params.LINK1_INERTIA_MUJOCO_KGM2 if i == 0 else link.inertia_diag_kgm2
        assert model.body_mass[bid] == pytest.approx(mass, abs=1e-15)
        np.testing.assert_allclose(model.body_ipos[bid], link.com_m, atol=1e-15)
        np.testing.assert_allclose(model.body_inertia[bid], inertia, atol=1e-15)
        np.testing.assert_allclose(model.body_iquat[bid], [1, 0, 0, 0], atol=1e-15)
        # body pose in the parent = modified D-H transform at q = 0
        a, alpha, d = link.a_prev_m, link.alpha_prev_rad, link.d_m
        np.testing.assert_allclose(
            model.body_pos[bid], [a, -np.sin(alpha) * d, np.cos(alpha) * d], atol=1e-15
        )
        quat = np.array([np.cos(alpha / 2), np.sin(alpha / 2), 0, 0])
        np.testing.assert_allclose(model.body_quat[bid], quat, atol=1e-15)
    np.testing.assert_allclose(model.dof_armature[ids], params.armature_kgm2(), rtol=1e-15)
    np.testing.assert_allclose(model.dof_damping[ids], params.viscous_nms_per_rad(), rtol=1e-15)
    np.testing.assert_allclose(
        model.dof_frictionloss[ids], params.coulomb_symmetric_nm(), rtol=1e-15
    )
    assert model.opt.timestep == 0.001
    assert model.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    np.testing.assert_array_equal(model.opt.gravity, [0, 0, -params.GRAVITY_MPS2])
    np.testing.assert_array_equal(model.actuator_gear[:, 0], np.ones(6))
    assert not np.any(model.actuator_ctrllimited)


def test_keyframes_are_the_named_poses():
    model = load_model()
    for name in ("qz", "qr", "qf"):
        np.testing.assert_allclose(model.key(name).qpos, pose(name), atol=1e-15)


def test_visual_geoms_do_not_collide_or_add_mass():
    model = load_model(payload=Payload.paper())
    robot = [g for g in range(model.ngeom) if model.geom_bodyid[g] != 0]
    assert robot
    assert not np.any(model.geom_contype[robot]) and not np.any(model.geom_conaffinity[robot])
    assert sum(model.body_mass) == pytest.approx(
        params.LINK1_MASS_MUJOCO_KG + params.MASS_KG.sum() + params.PAYLOAD_MASS_KG
    )


@pytest.fixture
def captured_warnings():
    seen: list[str] = []
    previous = mujoco.get_mju_user_warning()
    mujoco.set_mju_user_warning(seen.append)
    yield seen
    mujoco.set_mju_user_warning(previous)


@pytest.mark.parametrize("friction", [False, True])
@pytest.mark.parametrize("payload", [None, Payload.paper()])
def test_passive_simulation_stays_finite_without_warnings(captured_warnings, friction, payload):
    model = load_model(friction=friction, payload=payload)
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key("qr").id)
    for _ in range(2000):
        mujoco.mj_step(model, data)
    assert np.all(np.isfinite(data.qpos)) and np.all(np.isfinite(data.qvel))
    assert not np.any(data.warning.number), data.warning.number
    assert captured_warnings == []


def test_scene_compiles_without_mujoco_warnings(captured_warnings):
    mujoco.MjModel.from_xml_path(str(asset_path("scene.xml")))
    mujoco.MjModel.from_xml_path(str(asset_path("puma560.xml")))
    assert captured_warnings == []


def test_friction_is_off_by_default_and_can_be_switched():
    model = load_model()
    assert not has_friction(model)
    set_friction(model, True)
    assert has_friction(model)
    assert has_friction(load_model(friction=True))


def test_payload_changes_only_the_model_it_is_added_to():
    plain = load_model()
    loaded = load_model(payload=Payload(2.5, (0.0, 0.01, 0.05)))
    assert payload_of(plain) is None
    pl = payload_of(loaded)
    assert pl is not None and pl.mass_kg == 2.5
    np.testing.assert_array_equal(pl.pos_m, [0.0, 0.01, 0.05])
    assert plain.nbody == loaded.nbody - 1
    assert "2.5 kg" in summary(loaded)


def test_paper_payload_is_6_kg_at_10_cm_on_the_flange_axis():
    assert Payload.paper() == Payload(6.0, (0.0, 0.0, 0.1))


@pytest.mark.parametrize(
    ("kwargs", "fragment"),
    [
        ({"mass_kg": -1.0}, "mass_kg"),
        ({"mass_kg": float("nan")}, "mass_kg"),
        ({"mass_kg": float("inf")}, "mass_kg"),
        ({"mass_kg": "heavy"}, "mass_kg"),
        ({"pos_m": (0.0, 0.1)}, "pos_m"),
        ({"pos_m": 0.1}, "pos_m"),
        ({"pos_m": (0.0, float("nan"), 0.1)}, "pos_m"),
    ],
)
def test_raises_if_payload_is_invalid(kwargs, fragment):
    args = {"mass_kg": 6.0, "pos_m": (0.0, 0.0, 0.1), **kwargs}
    with pytest.raises(ValueError, match=fragment):
        Payload(**args)


def test_raises_on_bad_model_arguments():
    with pytest.raises(ValueError, match="payload"):
        load_model(payload=6.0)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="friction"):
        load_model(friction="yes")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="asset"):
        asset_path("nope.xml")
    with pytest.raises(ValueError, match="qr"):
        pose("home")
    with pytest.raises(ValueError, match="pose"):
        pose([0.0, 1.0])


@pytest.mark.parametrize("motor_inertia", [False, True])
@pytest.mark.parametrize("with_payload", [False, True])
def test_mj_inverse_matches_pumactl_dynamics_on_random_states(motor_inertia, with_payload):
    from pumactl import dynamics

    payload = Payload.paper() if with_payload else None
    model = load_model(scene=False, payload=payload)
    if not motor_inertia:
        model.dof_armature[:] = 0.0
    rng = np.random.default_rng(1234)
    n = 300
    q = rng.uniform(-np.pi, np.pi, (n, 6))
    qd = rng.uniform(-2.0, 2.0, (n, 6))
    qdd = rng.uniform(-5.0, 5.0, (n, 6))
    expected = dynamics.rne(q, qd, qdd, motor_inertia=motor_inertia, payload=payload)
    got = np.array([inverse(model, *s) for s in zip(q, qd, qdd, strict=True)])
    assert np.max(np.abs(got - expected)) <= TOL_NM


def test_mj_inverse_with_friction_matches_dynamics_with_symmetric_coulomb():
    from pumactl import dynamics

    model = load_model(scene=False, friction=True)
    q, qd, qdd = coulomb_states(100, seed=3)
    expected = dynamics.rne(q, qd, qdd, friction=True, coulomb="symmetric")
    got = np.array([inverse(model, *s) for s in zip(q, qd, qdd, strict=True)])
    assert np.max(np.abs(got - expected)) <= TOL_NM


def test_papers_disturbance_vector_is_reproduced_from_the_mujoco_model():
    from pumactl.trajectory import jtraj

    model = load_model(scene=False)  # p560m: rigid body + motor inertia, no friction
    q, qd, qdd = jtraj(np.zeros(6), params.Q_GOAL_PAPER_RAD, 11)  # normalised time
    tau = np.array([inverse(model, *s) for s in zip(q, qd, qdd, strict=True)])
    peak = tau[np.argmax(np.abs(tau), axis=0), np.arange(6)]
    np.testing.assert_allclose(0.1 * peak, params.PAPER_DISTURBANCE_NM, rtol=0, atol=0.01)


# --------------------------------------------------------------------------- pooled data


def _fields(data: mujoco.MjData) -> dict:
    out = {}
    for name in dir(data):
        if name.startswith("_"):
            continue
        try:
            value = getattr(data, name)
        except Exception:  # noqa: BLE001 - properties that need arguments
            continue
        if isinstance(value, np.ndarray) and value.dtype != object:
            out[name] = value.copy()
        elif isinstance(value, (int, float)):
            out[name] = value
    return out


def test_pooled_data_is_as_fresh_as_a_new_mjdata_after_a_used_one_comes_back():
    from pumactl.model import pooled_data

    model = load_model(scene=False)
    fresh = _fields(mujoco.MjData(model))
    with pooled_data(model) as data:
        data.qpos[:] = 0.3
        data.ctrl[:] = 5.0
        data.qfrc_applied[:] = 1.0
        for _ in range(50):
            mujoco.mj_step(model, data)
        mujoco.mj_inverse(model, data)
        used = data
    with pooled_data(model) as again:
        assert again is used  # it came back and was reused
        got = _fields(again)
    assert set(got) == set(fresh) and len(fresh) > 150
    for name, value in fresh.items():
        assert np.array_equal(np.atleast_1d(got[name]).view(np.uint8),
                              np.atleast_1d(value).view(np.uint8)), name


def test_pooled_data_lends_distinct_data_at_once_and_per_thread():
    import threading

    from pumactl.model import pooled_data

    model = load_model(scene=False)
    with pooled_data(model) as a, pooled_data(model) as b:
        assert a is not b
    seen = []

    def other():
        with pooled_data(model) as c:
            seen.append(c)

    with pooled_data(model) as mine:
        t = threading.Thread(target=other)
        t.start()
        t.join()
        assert seen and seen[0] is not mine
    # a model of another layout never gets this layout's data
    with pooled_data(load_model(scene=False, payload_body=True)) as d:
        assert d not in (a, b, mine) and d.xpos.shape[0] == model.nbody + 1


def test_shared_model_is_the_cached_one_and_load_model_copies_it():
    from pumactl.model import shared_model

    assert shared_model(scene=False) is shared_model(scene=False)
    copy = load_model(scene=False)
    assert copy is not shared_model(scene=False)
    copy.body_mass[3] = 99.0
    assert shared_model(scene=False).body_mass[3] != 99.0
    with pytest.raises(ValueError, match="friction must be True or False"):
        shared_model(friction="yes")
