"""Stabiliser parts alone: compliant-LIPM damping gains, the double-support force QP, the CoP,
ankle and leg-length feedback directions, and the on/off switches."""

import dataclasses
import math

import numpy as np
import pytest

import robot
from motion_pc.stabilizer import ForceDistributionQP, Stabilizer, StabilizerConfig, damping_gains

OMEGA = math.sqrt(9.81 / 0.66)
W = robot.TOTAL_MASS_KG * robot.GRAVITY_MPS2
FEET = np.array([[0.0, 0.1, 0.0, 0.0], [0.3, -0.1, 0.0, 0.2]])  # left behind, right ahead, yawed


@pytest.mark.parametrize(
    ("kappa", "beta", "ratio", "zeta"),
    [(257.0, 1.43, 1.0, 0.5), (385.0, 2.61, 0.8, 0.7), (300.0, 0.5, 1.5, 0.3)],
)
def test_damping_gains_place_the_deflection_mode(kappa, beta, ratio, zeta):
    k_pos, k_vel = damping_gains(kappa, beta, ratio, zeta, OMEGA)
    # closed loop of the compliant LIPM: e'' = w^2 e - kappa (1 + k_pos) e - (beta + kappa k_vel) e'
    a1 = beta + kappa * k_vel
    a0 = kappa * (1.0 + k_pos) - OMEGA**2
    wn = math.sqrt(a0)
    assert kappa * (1.0 + k_pos) == pytest.approx(ratio * kappa)
    assert a1 / (2.0 * wn) == pytest.approx(zeta)
    roots = np.roots([1.0, a1, a0])
    assert np.all(roots.real < 0)


def test_qp_puts_the_resultant_at_the_czmp_with_cops_inside_the_soles():
    cfg = StabilizerConfig()
    qp = ForceDistributionQP(cfg)
    hx = robot.SOLE_SIZE_M[0] / 2 - cfg.sole_margin_m
    hy = robot.SOLE_SIZE_M[1] / 2 - cfg.sole_margin_m
    rng = np.random.default_rng(42)
    p, yaw = FEET[:, :2].copy(), FEET[:, 3].copy()
    for _ in range(50):
        a = rng.uniform(0.05, 0.95)
        pd = a * p[0] + (1 - a) * p[1] + rng.uniform(-0.02, 0.02, 2)
        x = qp.solve(W, pd, p, yaw, a * W)
        assert qp.ok
        f = x[:2]
        assert f.sum() == pytest.approx(W, rel=1e-3) and np.all(f > -1e-3 * W)
        res = np.zeros(2)
        for k in range(2):
            c, s = math.cos(yaw[k]), math.sin(yaw[k])
            u = x[2 + 2 * k : 4 + 2 * k]
            if f[k] > 1e-3 * W:
                cop = u / f[k]
                assert abs(cop[0]) <= hx + 1e-3 and abs(cop[1]) <= hy + 1e-3
            res += f[k] * p[k] + np.array([[c, -s], [s, c]]) @ u
        assert res / W == pytest.approx(pd, abs=2e-3)


def test_qp_cannot_leave_the_support_and_clamps():
    qp = ForceDistributionQP(StabilizerConfig())
    x = qp.solve(W, np.array([1.0, 0.0]), FEET[:, :2].copy(), FEET[:, 3].copy(), 0.5 * W)
    assert qp.ok
    # the best it can do: all weight on the foot ahead, CoP at that sole's front margin
    assert x[1] == pytest.approx(W, rel=0.02)


def make(**kw):
    return Stabilizer(dataclasses.replace(StabilizerConfig(), **kw), 0.002, OMEGA)


def test_single_support_cop_target_is_the_czmp_clamped_to_the_sole():
    st = make()
    com = np.array([0.3, -0.1, 0.7])
    zero = np.zeros(2)
    st.update(
        (False, True),
        FEET,
        com,
        zero,
        com[:2],
        zero,
        np.array([0.32, -0.1]),
        np.array([0.0, W]),
        np.zeros((2, 2)),
    )
    c, s = math.cos(0.2), math.sin(0.2)
    assert st.cop_des[1] == pytest.approx([c * 0.02, -s * 0.02], abs=1e-9)
    assert tuple(st.f_des) == (0.0, W)
    st.update(
        (False, True),
        FEET,
        com,
        zero,
        com[:2],
        zero,
        np.array([0.6, -0.1]),
        np.array([0.0, W]),
        np.zeros((2, 2)),
    )
    assert st.cop_des[1, 0] == pytest.approx(robot.SOLE_SIZE_M[0] / 2 - st.cfg.sole_margin_m)


def test_capture_point_feedback_moves_the_czmp_with_the_error():
    st = make(cp_gain=2.0)
    zero = np.zeros(2)
    com = np.array([0.15, 0.0, 0.7])
    st.update(
        (True, True),
        FEET,
        com,
        np.array([0.1, 0.0]),
        com[:2],
        zero,
        np.array([0.15, 0.0]),
        np.full(2, W / 2),
        np.zeros((2, 2)),
    )
    assert st.czmp[0] == pytest.approx(0.15 + 2.0 * 0.1 / OMEGA)
    off = make(cp_feedback_enabled=False)
    off.update(
        (True, True),
        FEET,
        com,
        np.array([0.1, 0.0]),
        com[:2],
        zero,
        np.array([0.15, 0.0]),
        np.full(2, W / 2),
        np.zeros((2, 2)),
    )
    assert off.czmp[0] == pytest.approx(0.15)


def test_ankle_and_leg_length_feedback_signs():
    st = make(damping_enabled=False, cp_feedback_enabled=False)
    zero = np.zeros(2)
    com = np.array([0.0, -0.1, 0.7])
    feet = np.array([[0.0, 0.1, 0.0, 0.0], [0.0, -0.1, 0.0, 0.0]])
    cop = np.array([[0.0, 0.0], [-0.03, 0.02]])  # right CoP behind and left of where it should be
    for _ in range(50):
        st.update(
            (False, True),
            feet,
            com,
            zero,
            com[:2],
            zero,
            np.array([0.0, -0.1]),
            np.array([0.0, W]),
            cop,
        )
    assert st.ankle_dq[1, 0] > 0.0  # press the toes: pitch the sole toes-down
    assert st.ankle_dq[1, 1] > 0.0  # move the CoP right (-y): roll the left edge up
    assert np.all(np.abs(st.ankle_dq) <= st.cfg.ankle_max_rad)
    # double support, left sole should carry more than it does: lengthen it (sole lower)
    st = make(damping_enabled=False, cp_feedback_enabled=False)
    for _ in range(50):
        st.update(
            (True, True),
            feet,
            com,
            zero,
            com[:2],
            zero,
            np.array([0.0, 0.05]),
            np.array([0.3 * W, 0.7 * W]),
            np.zeros((2, 2)),
        )
    assert st.f_des[0] > st.f_des[1]
    assert st.dz[0] < 0.0 < st.dz[1]
    off = make(force_enabled=False, ankle_enabled=False)
    for _ in range(50):
        off.update(
            (True, True),
            feet,
            com,
            zero,
            com[:2],
            zero,
            np.array([0.0, 0.05]),
            np.array([0.3 * W, 0.7 * W]),
            cop,
        )
    assert np.all(off.dz == 0.0) and np.all(off.ankle_dq == 0.0)


def test_damping_opposes_the_velocity_error_and_switches_off():
    st = make()
    zero = np.zeros(2)
    com = np.array([0.0, 0.0, 0.7])
    for _ in range(100):
        st.update(
            (True, True),
            FEET,
            com,
            np.array([0.0, 0.2]),
            com[:2],
            zero,
            zero,
            np.full(2, W / 2),
            np.zeros((2, 2)),
        )
    assert st.dcom[1] == pytest.approx(-st.k_vel[1] * 0.2, rel=1e-3)
    off = make(damping_enabled=False)
    off.update(
        (True, True),
        FEET,
        com,
        np.array([0.0, 0.2]),
        com[:2],
        zero,
        zero,
        np.full(2, W / 2),
        np.zeros((2, 2)),
    )
    assert np.all(off.dcom == 0.0)


def stance_right(st: Stabilizer, fz: np.ndarray, fxy: np.ndarray | None = None, n: int = 1) -> None:
    """n ticks of single support on the right sole (FEET[1]) with the cZMP 2 cm ahead of it."""
    zero = np.zeros(2)
    com = np.array([0.3, -0.1, 0.7])
    for _ in range(n):
        st.update(
            (False, True),
            FEET,
            com,
            zero,
            com[:2],
            zero,
            np.array([0.3 + 0.02 * math.cos(0.2), -0.1 + 0.02 * math.sin(0.2)]),
            fz,
            np.zeros((2, 2)),
            fxy,
        )


def test_torque_mode_asks_the_ankle_for_the_cop_target_at_the_measured_load():
    st = make()
    fxy = np.array([[0.0, 0.0], [10.0, -4.0]])  # ground's horizontal push on the right sole
    stance_right(st, np.array([0.0, 0.8 * W]), fxy)
    h = robot.ANKLE_HEIGHT_M
    cx, cy = st.cop_des[1]
    assert cx == pytest.approx(0.02, abs=1e-9) and cy == pytest.approx(0.0, abs=1e-9)
    # pitch: f_z cop_x + h f_x (toes pressed for a CoP ahead); roll: -(f_z cop_y + h f_y)
    assert st.ankle_tau[1, 0] == pytest.approx(0.8 * W * cx + h * 10.0)
    assert st.ankle_tau[1, 1] == pytest.approx(-(0.8 * W * cy + h * -4.0))
    assert st.ankle_tau_weight[1] == 1.0 and st.ankle_tau_weight[0] == 0.0
    # a lightly loaded sole blends in, in proportion to its load
    stance_right(st, np.array([0.0, 0.15 * W]), fxy)
    assert st.ankle_tau_weight[1] == pytest.approx(0.15 / st.cfg.ankle_torque_load_ratio)
    for kw in (dict(ankle_mode="admittance"), dict(ankle_enabled=False)):
        other = make(**kw)
        stance_right(other, np.array([0.0, 0.8 * W]), fxy)
        assert np.all(other.ankle_tau_weight == 0.0)
    with pytest.raises(ValueError, match="ankle_mode"):
        StabilizerConfig(ankle_mode="stiff")


def test_leg_compliance_feed_forward_lowers_the_loaded_sole():
    st = make()
    stance_right(st, np.array([0.0, W]))
    k = st.cfg.leg_stiffness_n_per_m
    # the stance sole goes down by W / k overall, the swing sole not at all
    assert st.dz[1] + st.dz_common == pytest.approx(-W / k, rel=1e-6)
    assert st.dz[0] + st.dz_common == pytest.approx(0.0, abs=1e-12)
    off = make(force_enabled=False)
    stance_right(off, np.array([0.0, W]))
    assert off.dz_common == 0.0 and np.all(off.dz == 0.0)


def test_a_swing_sole_touching_early_is_lifted_and_lets_go_on_contact():
    st = make()
    stance_right(st, np.array([40.0, W - 40.0]), n=20)  # left (swing) sole already feels 40 N
    lift = st.dz[0] + st.dz_common
    assert lift == pytest.approx(40.0 / st.cfg.touchdown_stiffness_n_per_m, rel=0.05)
    for _ in range(100):  # double support: the lift leaks out
        st.update(
            (True, True),
            FEET,
            np.array([0.15, 0.0, 0.7]),
            np.zeros(2),
            np.array([0.15, 0.0]),
            np.zeros(2),
            np.array([0.15, 0.0]),
            np.full(2, W / 2),
            np.zeros((2, 2)),
        )
    assert abs(st._td[0]) < 0.01 * lift


def test_vertical_damping_lowers_the_com_while_the_soles_push_it_up():
    st = make()
    stance_right(st, np.array([0.0, 1.3 * W]), n=10)  # accelerating upwards: z' grows
    assert st.dcom_z < 0.0
    z = st.dcom_z
    stance_right(st, np.array([0.0, W]), n=600)  # at rest again: the correction leaks away
    assert abs(st.dcom_z) < 0.01 * abs(z)
    off = make(vertical_damping_enabled=False)
    stance_right(off, np.array([0.0, 1.3 * W]), n=10)
    assert off.dcom_z == 0.0
