"""A payload held from the grasp to the release: the plant changes mid-run, the nominal never.

The pick-and-place declares its grasp (``Reference.grasp_s``); a scenario with
``payload_at_grasp`` puts its payload on the plant only over those steps
(:func:`pumactl.sim.setup.grasp_steps`), in the serial loop, the lockstep loop and the viewer
alike.
"""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np
import pytest

from pumactl import references
from pumactl.config import RunConfig
from pumactl.controllers.registry import get_controller
from pumactl.model import Payload
from pumactl.scenarios import Scenario, get_scenario
from pumactl.sim.lockstep import BatchRun, simulate_batch
from pumactl.sim.serial import simulate
from pumactl.sim.setup import grasp_plants, grasp_steps, prepare

MASS_KG = 2.0
WHERE_M = (0.0, 0.02, 0.1)
G = 9.81


@pytest.fixture(scope="module")
def task() -> references.CartesianPolyline:
    return references.pick_and_place()


def held(mass_kg: float = MASS_KG) -> Scenario:
    return Scenario("grasp", "a payload held from the grasp to the release",
                    payload=Payload(mass_kg, WHERE_M), payload_at_grasp=True)


def test_the_pick_and_place_declares_its_grasp_in_the_middle_of_its_dwells(task) -> None:
    t_grasp, t_release = references.grasp_time_s(task)
    assert (t_grasp, t_release) == task.grasp_s == pytest.approx((2.45, 5.85))
    # at rest at both: the tool is down at the pick and at the place points
    poses, twist, _ = task.task([t_grasp, t_release])
    assert np.allclose(twist, 0.0)
    assert np.allclose(poses[0, :3, 3] * 1e3, references.PICK_MM)
    assert np.allclose(poses[1, :3, 3] * 1e3, references.PLACE_MM)
    again = references.from_dict(task.to_dict())
    assert again == task and again.grasp_s == task.grasp_s
    # a path without a grasp reads as before (no grasp key) and has none
    square = references.parse_path("square", 4.0)
    assert "grasp" not in square.to_dict() and square.grasp_s is None
    assert references.circle_at_speed().grasp_s is None


def test_steps_of_the_grasp_are_the_first_samples_at_or_after_its_times(task) -> None:
    cfg = RunConfig(reference=task)
    k0, k1 = grasp_steps(held(), cfg)
    assert (k0, k1) == (2450, 5850)
    assert cfg.time_s[k0] >= task.grasp_s[0] - 1e-9 > cfg.time_s[k0 - 1]
    assert grasp_steps(get_scenario("payload"), cfg) is None
    setup = prepare(held(), cfg)
    released, loaded = grasp_plants(held(), cfg)
    assert setup.plant is released
    assert setup.plant_events == ((k0, loaded), (k1, released))
    assert prepare(get_scenario("payload"), cfg).plant_events == ()


def _residual(res, model: mujoco.MjModel) -> np.ndarray:
    """Per physics step k: the applied torque minus what ``model`` needs for the motion
    logged over it (``mj_inverse`` at q_k, qd_k with qacc = (qd_k+1 − qd_k)/dt: the
    implicitfast step of a plant without damping)."""
    data = mujoco.MjData(model)
    dt = res.dt_s
    out = np.empty((len(res.time_s) - 1, 6))
    for k in range(len(out)):
        data.qpos[:], data.qvel[:] = res.q[k], res.qd[k]
        data.qacc[:] = (res.qd[k + 1] - res.qd[k]) / dt
        mujoco.mj_inverse(model, data)
        out[k] = res.tau[k] - data.qfrc_inverse
    return out


def test_the_plant_carries_the_payload_exactly_from_the_grasp_to_the_release(task) -> None:
    cfg = RunConfig(reference=task)
    scen = held()
    res = simulate("pd", scen, cfg)
    k0, k1 = grasp_steps(scen, cfg)
    released, loaded = grasp_plants(scen, cfg)
    off, on = _residual(res, released), _residual(res, loaded)
    holding = np.zeros(len(off), bool)
    holding[k0:k1] = True
    # the plant stepped is the released one outside [k0, k1) and the loaded one inside
    assert np.abs(off[~holding]).max() < 1e-6
    assert np.abs(on[holding]).max() < 1e-6
    # and what changes is the payload: the gravity torque the stepped plant needs
    # (qfrc_bias at rest) jumps by its weight's moment J_p^T·(m·g·z) at the grasp and drops
    # back at the release
    bid = released.body("payload").id
    data = mujoco.MjData(released)

    def gravity(model: mujoco.MjModel, q: np.ndarray) -> np.ndarray:
        data.qpos[:], data.qvel[:] = q, 0.0
        mujoco.mj_forward(model, data)
        return data.qfrc_bias.copy()

    stepped = {k: (loaded if holding[k] else released) for k in (k0 - 1, k0, k1 - 1, k1)}
    for before, after in ((k0 - 1, k0), (k1 - 1, k1)):
        q = res.q[after]
        jump = gravity(stepped[after], q) - gravity(stepped[before], q)
        data.qpos[:] = q
        mujoco.mj_forward(released, data)
        jacp = np.zeros((3, 6))
        mujoco.mj_jac(released, data, jacp, None, data.xpos[bid], bid)
        weight_moment = jacp.T @ np.array([0.0, 0.0, MASS_KG * G])
        assert np.linalg.norm(weight_moment) > 5.0  # N·m: a real load
        sign = 1.0 if after == k0 else -1.0
        np.testing.assert_allclose(jump, sign * weight_moment, rtol=1e-6, atol=1e-3)
    assert np.abs(off[k0 - 1]).max() < 1e-6 and np.abs(off[k1]).max() < 1e-6
    # the nominal model never knew: before the grasp the run is the payload-free run's
    free = simulate("pd", "nominal", cfg)
    assert np.array_equal(res.q[:k0 + 1], free.q[:k0 + 1])
    assert not np.allclose(res.q[k0 + 2:], free.q[k0 + 2:], atol=1e-9)
    assert res.scenario["payload_at_grasp"] is True


def test_a_payload_without_the_grasp_is_carried_all_along_as_before(task) -> None:
    cfg = RunConfig(reference=task)
    res = simulate("pd", "payload", cfg, duration_s=None)
    scen = get_scenario("payload")
    assert "payload_at_grasp" not in scen.describe()
    loaded = scen.plant_model(scene=False)
    loaded.opt.timestep = cfg.dt_s
    assert np.abs(_residual(res, loaded)).max() < 1e-6


@pytest.mark.parametrize("hardware", ["ideal", "puma"])
def test_the_lockstep_loop_switches_the_plant_as_the_serial_loop(task, hardware) -> None:
    cfg = RunConfig(reference=task, hardware=hardware)
    scen = held()
    setup = prepare(scen, cfg)
    names = ["pd", "flc", "pdg"]  # batched outer-loop laws and a batched torque law
    runs = [BatchRun(setup.plant, setup.nominal, get_controller(c).make(), None, c,
                     scen.describe(), plant_events=setup.plant_events) for c in names]
    # a run without events in the same plant batch keeps its plant
    plain = prepare(get_scenario("nominal"), cfg, plant=setup.plant)
    runs.append(BatchRun(plain.plant, plain.nominal, get_controller("pd").make(), None, "pd"))
    out = simulate_batch(runs, cfg, keep=list(range(len(runs))))
    for c, o in zip(names, out, strict=False):
        assert o.status == "ok", o.message
        serial = simulate(c, scen, cfg)
        # the batched computed torque M·(qdd_d + u) + qfrc_bias rounds apart from
        # mj_inverse's by ~1e-16 per step: ~1e-12 rad after 7800 steps, 7.4e-12 seen in a
        # fresh CI venv on puma hardware (the loop's gains amplify it); a plant switched one
        # step early or late is off by ~1e-5 rad (the 2 kg weight moment over one step)
        # pdg runs on its batched form (issue 27): its gravity term is a closed-form sum over
        # the chain, not mj_rne's, so it rounds apart per step by ~1e-16 N·m more; on puma
        # hardware over this 7.8 s task that reaches 4.9e-10 rad (measured, deterministic;
        # torques still within 3e-14 N·m), hence its own bound
        atol_q = 2e-9 if c == "pdg" else 1e-10
        np.testing.assert_allclose(o.result.q, serial.q, rtol=0, atol=atol_q)
        np.testing.assert_allclose(o.result.tau, serial.tau, rtol=0, atol=1e-9)
    np.testing.assert_allclose(out[-1].result.q, simulate("pd", "nominal", cfg).q, rtol=0,
                               atol=1e-10)  # the same rounding: 2.4e-12 seen on puma
    assert not np.allclose(out[0].result.q, out[-1].result.q, atol=1e-6)


def test_the_viewer_picks_the_payload_up_at_the_grasp_as_the_serial_loop(task) -> None:
    from pumactl import viewer

    scen = held()
    loop = viewer.LiveLoop("pd", scen, reference=task, hardware="puma")
    assert not loop.payload_on
    k0, k1 = loop.grasp
    loop.step(k0)
    assert not loop.payload_on
    loop.step(1)
    assert loop.payload_on
    loop.step(k1 - k0 - 1)
    assert loop.payload_on
    loop.step(loop.n_steps + 1 - k1)
    assert not loop.payload_on
    res = loop.result()
    serial = simulate("pd", scen, reference=task, hardware="puma")
    np.testing.assert_allclose(res.q, serial.q, rtol=0, atol=1e-9)
    loop.restart()
    assert not loop.payload_on


def test_bad_grasp_input_names_the_argument_the_value_and_what_is_expected(task) -> None:
    with pytest.raises(ValueError, match=r"payload_at_grasp needs a payload of mass > 0 kg"):
        Scenario("x", "y", payload_at_grasp=True)
    with pytest.raises(ValueError, match=r"payload_at_grasp must be True or False, got 'yes'"):
        Scenario("x", "y", payload=Payload.paper(), payload_at_grasp="yes")
    circle = references.circle_at_speed()
    with pytest.raises(ValueError, match=r"scenario 'grasp' .*payload_at_grasp.*reference "
                                         r"must grasp.*got circle r = 150 mm"):
        simulate("pd", held(), reference=circle)
    with pytest.raises(ValueError, match=r"got the paper's jtraj"):
        simulate("pd", held())
    poses = [np.eye(4) @ p for p in (task.start_pose, task.task([1.5])[0][0])]
    with pytest.raises(ValueError, match=r"grasp must be \(t_grasp, t_release\) \[s\] with "
                                         r"0 <= t_grasp < t_release <= the path's duration "
                                         r"1.5 s, got \[1.0, 2.0\]"):
        references.CartesianPolyline(poses=poses, durations_s=[1.5], grasp=[1.0, 2.0])
    with pytest.raises(ValueError, match=r"task must be a reference that grasps"):
        references.grasp_time_s(circle)
    cfg = RunConfig(reference=task)
    setup = prepare(held(), cfg)
    run = BatchRun(setup.plant, setup.nominal, get_controller("pd").make(),
                   plant_events=((cfg.n_steps + 5, setup.plant),))
    with pytest.raises(ValueError, match=r"runs\[0\].plant_events\[0\]: step 7805 must be "
                                         r"in 1..7800"):
        simulate_batch([run], cfg)
    other = get_scenario("nominal").plant_model(scene=False)
    other.opt.timestep = cfg.dt_s
    run = dataclasses.replace(run, plant_events=((10, other),))
    with pytest.raises(ValueError, match=r"must give MjData the plant's layout"):
        simulate_batch([run], cfg)
