"""State estimation: CoP from the ankle F/T convention, CoM from leg kinematics, capture point."""

import math

import mujoco
import numpy as np
import pytest

import robot
from motion_pc import kinematics as kin
from motion_pc.estimator import Estimator, EstimatorConfig, quat_to_matrix, sole_cop
from robot.geometry import rot_y
from sim.courses import flat
from sim.world import World


def test_quat_to_matrix_matches_mujoco():
    rng = np.random.default_rng(42)
    out = np.empty((3, 3))
    for _ in range(50):
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        ref = np.empty(9)
        mujoco.mju_quat2Mat(ref, q)
        assert quat_to_matrix(q, out) == pytest.approx(ref.reshape(3, 3), abs=1e-12)


def test_sole_cop_of_a_known_wrench():
    # ground pushes up 200 N at (0.03, -0.02) in the sole plane: the leg-on-foot wrench about the
    # ankle (0.06 above) is the opposite of the ground's
    f, p = np.array([10.0, -5.0, 200.0]), np.array([0.03, -0.02, -robot.ANKLE_HEIGHT_M])
    tau_ground = np.cross(p, f)
    fz, cx, cy = sole_cop(np.concatenate([-f, -tau_ground]))
    assert fz == pytest.approx(200.0)
    assert (cx, cy) == pytest.approx((0.03, -0.02), abs=1e-12)
    assert sole_cop(np.zeros(6)) == (0.0, 0.0, 0.0)


def stance_q(height=0.66, x=0.0):
    q = np.zeros(12)
    for k, s in enumerate(robot.SIDES):
        y = 0.1 if s == "left" else -0.1
        q[6 * k : 6 * k + 6], _ = kin.leg_ik(s, np.eye(3), np.array([x, y, -height]))
    return q


def test_standing_estimate_matches_ground_truth():
    """In MuJoCo: CoM, ZMP (vs the true contact CoP) and the capture point of a standing robot."""
    w = World(flat())
    q0 = stance_q(x=-0.02)  # torso 2 cm ahead of the feet: CoP forward of the sole centres
    w.reset(q0)
    est = Estimator(EstimatorConfig(), 0.002, 0.66)
    anchors = np.array([[*w.sole_pose("left")], [*w.sole_pose("right")]])
    weights = np.zeros(2)
    for _ in range(500):
        obs = w.step(q0)
        est.anchor_weights((True, True), weights)
        est.update(obs.q, obs.quat, obs.ft, anchors, weights)
    tr = w.truth()
    assert est.com == pytest.approx(tr.com, abs=1e-3)
    assert est.comd == pytest.approx(tr.com_vel, abs=0.005)  # it still sways: no servo damping
    # true centre of pressure from MuJoCo's contact forces
    m, d = w.model, w.data
    soles = {m.geom(robot.SOLE_GEOM[s]).id for s in robot.SIDES}
    f6, tot, cop = np.zeros(6), 0.0, np.zeros(2)
    for i in range(d.ncon):
        if d.contact.geom1[i] in soles or d.contact.geom2[i] in soles:
            mujoco.mj_contactForce(m, d, i, f6)
            cop += f6[0] * d.contact.pos[i][:2]
            tot += f6[0]
    cop /= tot
    assert est.zmp_valid and est.zmp == pytest.approx(cop, abs=0.005)
    assert est.fz.sum() == pytest.approx(
        (robot.TOTAL_MASS_KG - 2 * robot.FOOT_MASS_KG) * 9.81, rel=0.01
    )
    assert est.cp == pytest.approx(est.com[:2] + est.comd[:2] / est.omega)
    assert est.omega == pytest.approx(math.sqrt(9.81 / 0.66))


def test_single_anchor_follows_the_stance_foot_and_velocity_is_differentiated():
    est = Estimator(EstimatorConfig(com_vel_cutoff_hz=1000.0), 0.002, 0.66)
    q = stance_q()
    quat = np.array([1.0, 0, 0, 0])
    ft = np.zeros((2, 6))
    ft[0, 2] = -270.0  # all weight on the left sole, CoP at its centre
    anchors = np.array([[1.0, 0.5, 0.0, 0.0], [9.0, 9.0, 9.0, 0.0]])  # right one is nonsense
    w = est.anchor_weights((True, False), np.zeros(2))
    assert tuple(w) == (1.0, 0.0)
    est.update(q, quat, ft, anchors, w)
    com0 = est.com.copy()
    R, p = kin.leg_fk("left", q[:6])
    assert est.p_torso == pytest.approx(anchors[0, :3] - p, abs=1e-12)
    anchors[0, 0] += 0.002  # the world moved the anchor by 2 mm in one tick: 1 m/s
    est.update(q, quat, ft, anchors, w)
    assert est.com[0] - com0[0] == pytest.approx(0.002)
    assert est.comd[0] == pytest.approx(1.0, rel=0.05)


def test_rolling_sole_anchors_at_its_cop():
    """A sole turned onto its toe edge: the toe stays put, so the torso estimate does not jump."""
    est = Estimator(EstimatorConfig(), 0.002, 0.66)
    q = stance_q()
    R_s, p_s = kin.leg_fk("left", q[:6])
    # the same sole pitched 0.1 rad toes-down about its toe edge, torso unchanged
    toe_t = p_s + R_s @ np.array([robot.SOLE_SIZE_M[0] / 2, 0.0, 0.0])
    R2 = R_s @ rot_y(0.1)
    p2 = toe_t - R2 @ np.array([robot.SOLE_SIZE_M[0] / 2, 0.0, 0.0])
    q2 = q.copy()
    q2[:6], exact = kin.leg_ik("left", R2, p2)
    assert exact
    ft = np.zeros((2, 6))
    ft[0, 2] = -270.0
    ft[0, 4] = 270.0 * robot.SOLE_SIZE_M[0] / 2  # -tau_y = f * cop_x: CoP at the toe
    anchors = np.array([[0.0, 0.1, 0.0, 0.0], [0.0, -0.1, 0.0, 0.0]])
    w = np.array([1.0, 0.0])
    est.update(q, np.array([1.0, 0, 0, 0]), ft, anchors, w)
    p_flat = est.p_torso.copy()
    # torso tilted by the same 0.1 rad (the whole robot rolled over the toe)
    quat = np.empty(4)
    mujoco.mju_mat2Quat(quat, rot_y(-0.1).reshape(9))
    est.update(q2, quat, ft, anchors, w)
    toe_w_flat = p_flat + toe_t
    toe_w_now = est.p_torso + rot_y(-0.1) @ toe_t
    assert toe_w_now == pytest.approx(toe_w_flat, abs=2e-3)
