"""The physics world: the MJCF agrees with robot/__init__.py, the robot is placed on the start block,
sensors read what physics says, course events move blocks, falls and landings are measured."""

import math

import mujoco
import numpy as np
import pytest

import robot
from motion_pc import kinematics as kin
from sim.course import Block, Course, Event
from sim.courses import flat, moving_stone, stepping_stones
from sim.referee import Referee
from sim.world import World, build_mjcf


def stance(side_y: float = 0.1, height: float = 0.66) -> np.ndarray:
    """Joint angles of a symmetric crouch: torso `height` above the soles."""
    q = np.zeros(robot.N_JOINTS)
    for s in robot.SIDES:
        y = side_y if s == "left" else -side_y
        q[robot.LEG_SLICE[s]], ok = kin.leg_ik(s, np.eye(3), np.array([0.0, y, -height]))
        assert ok
    return q


@pytest.fixture(scope="module")
def model():
    return mujoco.MjModel.from_xml_path(str(robot.MODEL_PATH))


def test_robot_constants_match_the_mjcf(model):
    m = model
    assert m.opt.timestep == pytest.approx(robot.PHYSICS_DT_S) and m.opt.timestep <= 0.002
    assert m.nu == robot.N_JOINTS
    assert [m.actuator(i).name for i in range(m.nu)] == list(robot.JOINT_NAMES)
    total = m.body_subtreemass[m.body(robot.TORSO_BODY).id]
    assert total == pytest.approx(robot.TOTAL_MASS_KG) and 25.0 <= total <= 40.0
    assert m.body_mass[m.body("torso").id] == pytest.approx(robot.TORSO_MASS_KG)
    for s, p in robot.PREFIX.items():
        assert m.body_mass[m.body(p + "thigh").id] == pytest.approx(robot.THIGH_MASS_KG)
        assert m.body_mass[m.body(p + "shank").id] == pytest.approx(robot.SHANK_MASS_KG)
        assert m.body_mass[m.body(p + "foot").id] == pytest.approx(robot.FOOT_MASS_KG)
        assert m.body_ipos[m.body(p + "thigh").id] == pytest.approx(robot.THIGH_COM_M)
        assert m.body_ipos[m.body(p + "shank").id] == pytest.approx(robot.SHANK_COM_M)
        assert m.body_pos[m.body(p + "hip_yaw_link").id] == pytest.approx(robot.HIP_OFFSET_M[s])
        assert -m.body_pos[m.body(p + "shank").id][2] == pytest.approx(robot.THIGH_LENGTH_M)
        assert -m.body_pos[m.body(p + "ankle_link").id][2] == pytest.approx(robot.SHANK_LENGTH_M)
        g = m.geom(robot.SOLE_GEOM[s])
        assert 2 * g.size[0] == pytest.approx(robot.SOLE_SIZE_M[0]) and 2 * g.size[
            1
        ] == pytest.approx(robot.SOLE_SIZE_M[1])
        assert g.type == mujoco.mjtGeom.mjGEOM_BOX
        assert -m.site(robot.SOLE_SITE[s]).pos[2] == pytest.approx(robot.ANKLE_HEIGHT_M)
        for j, name in enumerate(robot.JOINTS_PER_LEG):
            jid = m.joint(p + name).id
            assert tuple(m.jnt_range[jid]) == pytest.approx(robot.JOINT_LIMITS[s][j])
            a = m.actuator(p + name)
            assert a.gainprm[0] == pytest.approx(robot.SERVO_KP[j])
            assert -a.biasprm[2] == pytest.approx(robot.SERVO_KV[j])
            assert a.forcerange[1] == pytest.approx(robot.TORQUE_LIMIT_NM[j])
    assert robot.HIP_SPACING_M == pytest.approx(0.2)
    assert robot.THIGH_LENGTH_M + robot.SHANK_LENGTH_M == pytest.approx(0.7)


def test_reset_places_the_soles_on_the_start_block():
    w = World(stepping_stones(0))
    w.reset(stance())
    top = w.start_block().top_z
    for s in robot.SIDES:
        x, y, z, yaw = w.sole_pose(s)
        assert z == pytest.approx(top + w.cfg.spawn_clearance_m, abs=1e-9)
        assert abs(yaw) < 1e-9
    mid_x = 0.5 * (w.sole_pose("left")[0] + w.sole_pose("right")[0])
    mid_y = 0.5 * (w.sole_pose("left")[1] + w.sole_pose("right")[1])
    assert (mid_x, mid_y) == pytest.approx(w.course.start[:2], abs=1e-9)
    assert w.standing_height_m == pytest.approx(0.66 + w.cfg.spawn_clearance_m * 0, abs=1e-3)
    w.close()


def test_standing_sensors_read_the_weight_and_the_world_steps_one_tick():
    w = World(flat())
    q0 = stance()
    obs = w.reset(q0)
    for _ in range(300):
        obs = w.step(q0)
    assert obs.t_s == pytest.approx(300 * 0.002)
    assert w.tick_s == pytest.approx(robot.CONTROL_DT_S)
    above_feet = (robot.TOTAL_MASS_KG - 2 * robot.FOOT_MASS_KG) * robot.GRAVITY_MPS2
    # the F/T reads the wrench the leg applies to the foot: fz = -(weight above the feet) in total
    assert obs.ft[0, 2] + obs.ft[1, 2] == pytest.approx(-above_feet, rel=0.01)
    assert obs.ft[0, 2] == pytest.approx(obs.ft[1, 2], rel=0.02)
    assert obs.acc[2] == pytest.approx(robot.GRAVITY_MPS2, rel=0.01)  # specific force, upright
    assert 2 * math.acos(min(1.0, abs(obs.quat[0]))) < 0.02  # upright within 0.02 rad
    assert np.allclose(obs.q, q0, atol=0.02)
    assert w.fall_reason is None
    # ground truth is kept apart from the observation
    assert not hasattr(obs, "com")
    tr = w.truth()  # the truth CoM is the kinematic model's CoM of the measured posture
    R = np.empty((3, 3))
    mujoco.mju_quat2Mat(R.reshape(9), tr.torso_quat)
    assert tr.com == pytest.approx(tr.torso_pos + R @ kin.com_in_torso(obs.q), abs=2e-4)


def test_unactuated_collapse_is_a_fall():
    w = World(flat())
    q0 = stance()
    w.reset(q0)
    limp = np.zeros(robot.N_JOINTS)
    limp[robot.LEG_SLICE["left"]] = [0, 0, -1.5, 2.3, -1.0, 0]  # knees folded: the torso drops
    limp[robot.LEG_SLICE["right"]] = [0, 0, -1.5, 2.3, -1.0, 0]
    for _ in range(1500):
        w.step(limp)
        if w.fallen:
            break
    assert w.fallen and ("torso" in w.fall_reason or "contact" in w.fall_reason)


def test_touching_the_pit_floor_is_a_fall():
    blocks = (
        Block("start", (0.0, 0.0, -0.05), (0.8, 0.8, 0.1)),
        Block("far", (3.0, 0.0, -0.05), (0.5, 0.5, 0.1)),
    )
    c = Course("pit", blocks, (0.0, 0.0, 0.0), (3.0, 0.0), floor_z=-0.6)
    w = World(c)
    q0 = stance()
    w.reset(q0)
    r = w._root_q
    w.data.qpos[r] += 1.5  # carry the standing robot over the pit
    for _ in range(400):
        w.step(q0)
        if w.fallen:
            break
    assert w.fallen and "pit_floor" in w.fall_reason


def test_swing_onto_event_moves_the_block_after_the_delay():
    c = moving_stone(3)
    ev = c.events[0]
    w = World(c)
    q0 = stance()
    w.reset(q0)
    b0 = c.block(ev.block)
    w.notify_liftoff(
        "left", (b0.center[0] + 0.03, b0.center[1])
    )  # a landing that lies on the block
    t_fire = w.t_s
    moved_at = None
    while w.t_s < t_fire + ev.delay_s + ev.duration_s + 0.05:
        w.step(q0)
        now = next(b for b in w.blocks_now() if b.id == ev.block)
        if moved_at is None and abs(now.center[1] - b0.center[1]) > 1e-6:
            moved_at = w.t_s
    assert moved_at == pytest.approx(t_fire + ev.delay_s, abs=0.005)
    now = next(b for b in w.blocks_now() if b.id == ev.block)
    assert np.allclose(np.subtract(now.center, b0.center), ev.delta, atol=1e-9)
    mocap = w.data.mocap_pos[w._mocap[c.blocks.index(b0)]]
    assert np.allclose(mocap, now.center)
    assert w.world_state().blocks[ev.block][:3] == pytest.approx(now.center)
    # the event fires once
    w.notify_liftoff("left", (now.center[0], now.center[1]))
    assert not w._shifts


def test_time_triggered_event():
    blocks = (
        Block("start", (0.0, 0.0, -0.05), (0.8, 0.8, 0.1)),
        Block("m", (1.0, 0.0, -0.05), (0.3, 0.3, 0.1), movable=True),
    )
    c = Course(
        "t",
        blocks,
        (0.0, 0.0, 0.0),
        (1.0, 0.0),
        events=(Event("shift_block", "m", (0.1, 0.0, 0.0), 0.0, 0.1, None, 0.2),),
    )
    w = World(c)
    q0 = stance()
    w.reset(q0)
    while w.t_s < 0.35:
        w.step(q0)
    assert w.blocks_now()[1].center[0] == pytest.approx(1.1)


def test_landing_reports_block_and_edge_margin():
    w = World(flat())
    w.reset(stance())
    land = Referee(w).landing("left")
    b = w.course.blocks[0]
    assert land.block == b.id
    x, y = land.pose[0], land.pose[1]
    # flat slab 11 m x 2 m: the sole's left edge is the nearest, 1.0 - (y + width/2)
    assert land.edge_margin_m == pytest.approx(1.0 - (y + robot.SOLE_SIZE_M[1] / 2), abs=1e-6)
    assert land.pose[3] == pytest.approx(0.0, abs=1e-9)
    assert x == pytest.approx(0.0, abs=1e-9)


def test_world_state_snapshot_reposes_a_copy():
    c = stepping_stones(1)
    w = World(c)
    q0 = stance()
    w.reset(q0)
    for _ in range(10):
        w.step(q0)
    ws = w.world_state()
    m2 = mujoco.MjModel.from_xml_string(build_mjcf(c))
    d2 = mujoco.MjData(m2)
    d2.qpos[:] = ws.qpos
    mujoco.mj_kinematics(m2, d2)
    sid = m2.site(robot.SOLE_SITE["right"]).id
    assert d2.site_xpos[sid] == pytest.approx(ws.feet["right"][:3])
    assert ws.torso_pos == pytest.approx(w.truth().torso_pos)
    w.close()


def test_push_applies_and_releases():
    w = World(flat())
    q0 = stance()
    w.reset(q0)
    w.push((0.0, 50.0, 0.0), 0.02)
    w.step(q0)
    assert w.data.xfrc_applied[w._torso, 1] == pytest.approx(50.0)
    for _ in range(12):
        w.step(q0)
    assert np.all(w.data.xfrc_applied[w._torso] == 0.0)
    assert math.isfinite(w.truth().com_vel[1])
