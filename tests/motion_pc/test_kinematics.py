"""Leg IK/FK and the CoM model: round trips, limits, and agreement with MuJoCo's own kinematics."""

import math

import mujoco
import numpy as np
import pytest

import robot
from motion_pc import kinematics as kin
from robot.geometry import rot_x, rot_y, rot_z, rpy, yaw_of


def random_leg_q(rng, side, scale=0.8):
    lim = np.array(robot.JOINT_LIMITS[side])
    q = rng.uniform(lim[:, 0] * scale, lim[:, 1] * scale)
    q[3] = max(q[3], 0.15)  # bent knee: the IK's branch
    return q


@pytest.fixture(scope="module")
def mj():
    m = mujoco.MjModel.from_xml_path(str(robot.MODEL_PATH))
    return m, mujoco.MjData(m)


def set_posture(m, d, q12):
    d.qpos[:] = 0.0
    d.qpos[:7] = (0.0, 0.0, 1.0, 1.0, 0.0, 0.0, 0.0)
    for i, n in enumerate(robot.JOINT_NAMES):
        d.qpos[m.jnt_qposadr[m.joint(n).id]] = q12[i]
    mujoco.mj_forward(m, d)


@pytest.mark.parametrize("side", robot.SIDES)
def test_ik_inverts_fk(side):
    rng = np.random.default_rng(42)
    for _ in range(300):
        q = random_leg_q(rng, side)
        R, p = kin.leg_fk(side, q)
        q2, exact = kin.leg_ik(side, R, p)
        assert exact
        assert q2 == pytest.approx(q, abs=1e-9)


def test_fk_and_com_match_mujoco(mj):
    m, d = mj
    rng = np.random.default_rng(42)
    torso = np.array([0.0, 0.0, 1.0])
    for _ in range(100):
        q = np.concatenate([random_leg_q(rng, s) for s in robot.SIDES])
        set_posture(m, d, q)
        for k, s in enumerate(robot.SIDES):
            R, p = kin.leg_fk(s, q[6 * k : 6 * k + 6])
            sid = m.site(robot.SOLE_SITE[s]).id
            assert p == pytest.approx(d.site_xpos[sid] - torso, abs=1e-12)
            assert R == pytest.approx(d.site_xmat[sid].reshape(3, 3), abs=1e-12)
        assert kin.com_in_torso(q) == pytest.approx(
            d.subtree_com[m.body("torso").id] - torso, abs=1e-12
        )


def test_ik_reaches_world_targets_in_mujoco(mj):
    """A torso pose and a sole pose in the world -> IK -> MuJoCo puts the sole there."""
    m, d = mj
    R_t = rpy(0.05, -0.03, 0.4)
    p_t = np.array([0.2, -0.1, 0.75])
    targets = {
        "left": (rpy(0.02, 0.1, 0.5), np.array([0.35, 0.12, 0.05])),
        "right": (rpy(-0.05, 0.0, 0.3), np.array([0.0, -0.25, 0.08])),
    }
    q = np.zeros(12)
    for k, s in enumerate(robot.SIDES):
        R_s, p_s = kin.sole_in_torso(R_t, p_t, *targets[s])
        q[6 * k : 6 * k + 6], exact = kin.leg_ik(s, R_s, p_s)
        assert exact
    d.qpos[:] = 0.0
    d.qpos[:3] = p_t
    mujoco.mju_mat2Quat(d.qpos[3:7], R_t.reshape(9))
    for i, n in enumerate(robot.JOINT_NAMES):
        d.qpos[m.jnt_qposadr[m.joint(n).id]] = q[i]
    mujoco.mj_kinematics(m, d)
    for s in robot.SIDES:
        sid = m.site(robot.SOLE_SITE[s]).id
        assert d.site_xpos[sid] == pytest.approx(targets[s][1], abs=1e-9)
        assert d.site_xmat[sid].reshape(3, 3) == pytest.approx(targets[s][0], abs=1e-9)


def test_out_of_reach_straightens_the_knee_and_says_so():
    R = np.eye(3)
    q, exact = kin.leg_ik("left", R, np.array([0.0, 0.1, -(kin.MAX_REACH_M + kin.H) - 0.05]))
    assert not exact
    assert q[3] == 0.0
    # still pointing at the target: straight down
    Rf, p = kin.leg_fk("left", q)
    assert p[0] == pytest.approx(0.0, abs=1e-9) and p[1] == pytest.approx(0.1, abs=1e-9)


def test_joint_limits_are_respected():
    rng = np.random.default_rng(7)
    for _ in range(200):
        R = rpy(*rng.uniform(-1.2, 1.2, 3))
        p = np.array([rng.uniform(-0.5, 0.5), rng.uniform(-0.4, 0.4), rng.uniform(-0.8, -0.3)])
        for s in robot.SIDES:
            q, exact = kin.leg_ik(s, R, p)
            lim = np.array(robot.JOINT_LIMITS[s])
            assert np.all(q >= lim[:, 0] - 1e-12) and np.all(q <= lim[:, 1] + 1e-12)
            if exact:
                R2, p2 = kin.leg_fk(s, q)
                assert p2 == pytest.approx(p, abs=1e-9)


def test_rotation_helpers():
    R = rpy(0.1, -0.2, 0.3)
    assert R @ R.T == pytest.approx(np.eye(3), abs=1e-12)
    assert yaw_of(rot_z(0.7) @ rot_y(0.1)) == pytest.approx(0.7)
    assert rot_x(math.pi / 2) @ np.array([0, 1, 0]) == pytest.approx([0, 0, 1], abs=1e-12)
