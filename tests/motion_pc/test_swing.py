"""Swing-foot trajectory: landing, clearance, edge safety, continuity across retargets, late cases."""

from __future__ import annotations

import math
import tracemalloc

import numpy as np
import pytest

from motion_pc.swing import SwingConfig, SwingTrajectory, quintic
from robot import SOLE_LENGTH_M

T = 0.6
P0 = (0.0, 0.1, 0.0, 0.0)
P1 = (0.6, 0.1, 0.0, 0.0)


def samples(sw: SwingTrajectory, t0: float = 0.0, t1: float | None = None, dt: float = 1e-4):
    t1 = sw.touchdown_s if t1 is None else t1
    ts = np.arange(t0, t1 + 0.5 * dt, dt)
    pos, vel = np.zeros((len(ts), 4)), np.zeros((len(ts), 4))
    for i, t in enumerate(ts):
        p, v = sw.sample(t)
        pos[i], vel[i] = p, v
    return ts, pos, vel


def test_a_swing_past_a_higher_stance_clears_it_before_travelling():
    """Stairs down from the top: the foot leaves the tread below the top, passes beside the stance
    foot on the top tread (8 cm higher) and lands on the tread beyond it, also lower. The apex and
    the horizontal travel are set by the stance tread, so the foot cannot hit its riser."""
    cfg = SwingConfig()
    sw = SwingTrajectory(cfg)
    z_stance = 0.27
    p0, p1 = (1.15, -0.11, 0.19, 0.0), (1.78, -0.11, 0.20, 0.0)
    sw.start(p0, p1, T, z_pass=z_stance)
    ts, pos, vel = samples(sw)
    assert pos[:, 2].max() == pytest.approx(z_stance + cfg.clearance_m, abs=1e-9)
    moving = np.hypot(vel[:, 0], vel[:, 1]) > 1e-6
    assert pos[moving, 2].min() >= z_stance + cfg.edge_margin_m - 1e-6
    np.testing.assert_allclose(sw.sample(sw.touchdown_s)[0], p1, atol=1e-12)
    # a retarget mid-swing keeps the stance's clearance
    sw.retarget((1.80, -0.13, 0.20, 0.05), 0.5 * T)
    ts, pos, vel = samples(sw, 0.5 * T)
    moving = np.hypot(vel[:, 0], vel[:, 1]) > 1e-6
    assert pos[moving, 2].min() >= z_stance + cfg.edge_margin_m - 1e-6
    t_a, t_b = sw.travel_window_for(T, p0[2], p1[2], z_stance)
    assert t_a > sw.travel_window_for(T, p0[2], p1[2])[0]  # later: it must rise higher first


def test_quintic_meets_its_boundary_conditions():
    rng = np.random.default_rng(3)
    for _ in range(20):
        p0, v0, a0, p1, v1, a1 = rng.uniform(-2, 2, 6)
        d = rng.uniform(0.05, 1.0)
        c = quintic(p0, v0, a0, p1, v1, a1, d)
        poly = np.polynomial.Polynomial(c)
        for t, want in ((0.0, (p0, v0, a0)), (d, (p1, v1, a1))):
            got = (poly(t), poly.deriv(1)(t), poly.deriv(2)(t))
            np.testing.assert_allclose(got, want, atol=1e-9)


@pytest.mark.parametrize("dz", [0.0, 0.10, -0.10])
def test_lands_exactly_at_rest_and_clears_the_higher_height(dz):
    cfg = SwingConfig()
    sw = SwingTrajectory(cfg)
    p1 = (0.6, 0.12, dz, 0.2)
    sw.start(P0, p1, T)
    p, v = sw.sample(0.0)
    np.testing.assert_array_equal(p, P0)
    np.testing.assert_array_equal(v, 0.0)
    p, v = sw.sample(T)
    np.testing.assert_allclose(p, p1, atol=1e-12)
    np.testing.assert_allclose(v, 0.0, atol=1e-9)
    ts, pos, vel = samples(sw)
    assert np.all(np.isfinite(pos)) and np.all(np.isfinite(vel))
    hi = max(0.0, dz)
    assert pos[:, 2].max() == pytest.approx(hi + cfg.clearance_m, abs=1e-9)
    assert pos[:, 2].min() >= min(0.0, dz) - 1e-12  # never below the lower surface
    # horizontal travel only while above the higher height by the edge margin
    moving = np.hypot(vel[:, 0], vel[:, 1]) > 1e-6
    assert moving.any()
    assert pos[moving, 2].min() >= hi + cfg.edge_margin_m - 1e-9
    # velocity is the derivative of position
    fd = np.gradient(pos, ts, axis=0)
    np.testing.assert_allclose(fd[2:-2], vel[2:-2], atol=2e-3)


@pytest.mark.parametrize("up", [True, False])
def test_does_not_scuff_the_edge_of_a_stone_10cm_higher_or_lower(up):
    """Terrain: ground at z = 0 up to an edge, a stone 10 cm higher after it (or the reverse)."""
    sw = SwingTrajectory()
    if up:
        p0, p1 = (0.0, 0.1, 0.0, 0.0), (0.6, 0.1, 0.10, 0.0)
        edge = p1[0] - SOLE_LENGTH_M / 2 - 0.02  # stone starts 2 cm before the landing sole
    else:
        p0, p1 = (0.0, 0.1, 0.10, 0.0), (0.6, 0.1, 0.0, 0.0)
        edge = p0[0] + SOLE_LENGTH_M / 2 + 0.02  # the block it leaves ends 2 cm past the sole

    def terrain(x):  # highest surface under any part of the sole centred at x
        lo, hi = x - SOLE_LENGTH_M / 2, x + SOLE_LENGTH_M / 2
        if up:
            return 0.10 if hi >= edge else 0.0
        return 0.10 if lo <= edge else 0.0

    sw.start(p0, p1, T)
    _, pos, _ = samples(sw)
    clearance = np.array([z - terrain(x) for x, z in zip(pos[:, 0], pos[:, 2], strict=True)])
    assert clearance.min() >= -1e-9
    # over the edge region itself the sole is at least the margin above the stone
    over = np.abs(pos[:, 0] + (SOLE_LENGTH_M / 2 if up else -SOLE_LENGTH_M / 2) - edge) < 0.05
    assert over.any() and pos[over, 2].min() >= 0.10 + SwingConfig().edge_margin_m - 1e-9


DIRECTIONS = [(math.cos(a), math.sin(a)) for a in np.linspace(0, 2 * math.pi, 8, endpoint=False)]


@pytest.mark.parametrize("fraction", [0.3, 0.4, 0.5, 0.6, 0.7])
@pytest.mark.parametrize("direction", range(len(DIRECTIONS)))
def test_retarget_mid_swing_is_continuous_and_lands_on_the_new_target(fraction, direction):
    cfg = SwingConfig()
    sw = SwingTrajectory(cfg)
    sw.start(P0, P1, T)
    t_now = fraction * T
    p_old, v_old = (a.copy() for a in sw.sample(t_now))
    a_old = sw.acc.copy()
    ux, uy = DIRECTIONS[direction]
    new = (P1[0] + 0.10 * ux, P1[1] + 0.10 * uy, 0.0, 0.1)
    sw.retarget(new, t_now)
    p_new, v_new = sw.sample(t_now)
    np.testing.assert_allclose(p_new, p_old, atol=1e-12)
    np.testing.assert_allclose(v_new, v_old, atol=1e-9)
    np.testing.assert_allclose(sw.acc, a_old, atol=1e-6)
    assert sw.touchdown_s == pytest.approx(T)
    p, v = sw.sample(T)
    np.testing.assert_allclose(p, new, atol=1e-12)
    np.testing.assert_allclose(v, 0.0, atol=1e-9)
    ts, pos, vel = samples(sw, t_now, T)
    assert np.all(np.isfinite(pos)) and np.all(np.isfinite(vel))
    # no jump right after the retarget and no sudden velocity change (continuity, checked on the grid)
    assert np.abs(np.diff(pos, axis=0)).max() <= np.abs(vel).max() * 1e-4 * 1.01 + 1e-12
    assert pos[:, 2].min() >= -1e-12
    moving = np.hypot(vel[:, 0], vel[:, 1]) > 1e-6
    assert pos[moving, 2].min() >= cfg.edge_margin_m - 1e-9  # still no scuffing
    # the foot lands on it with a sane speed (3 m/s SDB limit + what the swing already had)
    assert np.hypot(vel[:, 0], vel[:, 1]).max() < 8.0


@pytest.mark.parametrize("fraction", [0.1, 0.2, 0.3, 0.4])
def test_retarget_onto_a_higher_stone_does_not_scuff_its_edge(fraction):
    """The landing stone turns out 8 cm higher: the foot must be above it before its edge."""
    cfg = SwingConfig()
    sw = SwingTrajectory(cfg)
    sw.start(P0, P1, T)
    t_now = fraction * T
    travelling = t_now > sw.travel_window_s[0]
    sw.retarget((0.6, 0.1, 0.08, 0.0), t_now)
    ts, pos, vel = samples(sw, t_now, T)
    edge = 0.6 - SOLE_LENGTH_M / 2 - 0.02
    toe_over = pos[:, 0] + SOLE_LENGTH_M / 2 >= edge
    assert pos[toe_over, 2].min() >= 0.08 - 1e-9
    if not travelling:  # not yet moving: it waits until it is above the new height
        moving = np.hypot(vel[:, 0], vel[:, 1]) > 1e-6
        assert pos[moving, 2].min() >= 0.08 + cfg.edge_margin_m - 1e-9
    assert pos[:, 2].max() == pytest.approx(0.08 + cfg.clearance_m, abs=1e-6)
    np.testing.assert_allclose(sw.sample(T)[0], (0.6, 0.1, 0.08, 0.0), atol=1e-12)


@pytest.mark.parametrize("t_now", [T - 0.05, T - 0.001, T - 1e-9, T, T + 0.1])
def test_late_retargets_stay_finite_and_still_land(t_now):
    sw = SwingTrajectory()
    sw.start(P0, P1, T)
    new = (0.65, 0.05, 0.03, 0.1)
    sw.retarget(new, t_now)
    assert math.isfinite(sw.touchdown_s) and sw.touchdown_s >= t_now
    _, pos, vel = samples(sw, max(t_now - 0.01, 0.0), sw.touchdown_s + 0.01, dt=2e-4)
    assert np.all(np.isfinite(pos)) and np.all(np.isfinite(vel))
    np.testing.assert_allclose(sw.sample(sw.touchdown_s)[0], new, atol=1e-12)
    np.testing.assert_allclose(sw.sample(sw.touchdown_s + 1.0)[1], 0.0)


def test_repeated_retargets_keep_continuity():
    sw = SwingTrajectory()
    sw.start(P0, P1, T)
    rng = np.random.default_rng(0)
    for t_now in (0.15, 0.2, 0.25, 0.31, 0.4, 0.45):
        p_old, v_old = (a.copy() for a in sw.sample(t_now))
        new = (
            0.6 + rng.uniform(-0.1, 0.1),
            0.1 + rng.uniform(-0.1, 0.1),
            rng.uniform(-0.03, 0.03),
            0.0,
        )
        sw.retarget(new, t_now)
        p, v = sw.sample(t_now)
        np.testing.assert_allclose(p, p_old, atol=1e-12)
        np.testing.assert_allclose(v, v_old, atol=1e-9)
    assert sw.n_retargets == 6
    np.testing.assert_allclose(sw.sample(T)[0], new, atol=1e-12)


def test_yaw_takes_the_short_way_round():
    sw = SwingTrajectory()
    sw.start((0, 0, 0, 3.1), (0.3, 0, 0, -3.1), T)
    _, pos, _ = samples(sw)
    assert np.ptp(pos[:, 3]) == pytest.approx(2 * math.pi - 6.2, abs=1e-9)
    assert math.remainder(sw.sample(T)[0][3] - (-3.1), 2 * math.pi) == pytest.approx(0.0, abs=1e-12)


def test_bad_inputs_are_refused():
    sw = SwingTrajectory()
    with pytest.raises(ValueError):
        sw.retarget(P1, 0.1)  # not started
    with pytest.raises(ValueError):
        sw.start(P0, (math.nan, 0, 0, 0), T)
    with pytest.raises(ValueError):
        sw.start(P0, P1, 0.0)
    with pytest.raises(ValueError):
        SwingConfig(rise_fraction=0.7, descend_fraction=0.5)


def test_sample_does_not_allocate_arrays():
    sw = SwingTrajectory()
    sw.start(P0, P1, T)
    p, v = sw.sample(0.3)
    tracemalloc.start()
    base = tracemalloc.get_traced_memory()[0]
    for i in range(500):
        p2, v2 = sw.sample(i * 0.0012)
    cur, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    assert p2 is p and v2 is v
    assert peak - base < 1024


@pytest.mark.parametrize(("z0", "z1"), [(0.0, 0.0), (0.0, 0.08), (0.1, 0.0), (0.05, 0.02)])
def test_travel_window_of_a_future_swing_is_the_one_start_plans(z0, z1):
    cfg = SwingConfig(edge_margin_m=0.005, descend_fraction=0.3)
    sw = SwingTrajectory(cfg)
    sw.start((0.0, 0.1, z0, 0.0), (0.5, 0.1, z1, 0.0), 0.4)
    assert sw.travel_window_for(0.4, z0, z1) == pytest.approx(sw.travel_window_s, abs=1e-9)


def test_horizontal_acceleration_rows_are_the_second_derivative_of_the_path():
    sw = SwingTrajectory(SwingConfig())
    sw.start(P0, P1, T)
    sw.retarget((0.55, 0.2, 0.0, 0.0), 0.35)  # non-zero initial velocity and acceleration
    dt = 0.002
    out = np.zeros((int(T / dt) + 20, 2))
    sw.horizontal_acc(0.0, dt, out)
    ts, pos, _ = samples(sw, 0.0, T, dt=1e-4)
    num = np.gradient(np.gradient(pos[:, :2], 1e-4, axis=0), 1e-4, axis=0)
    t0, t1 = sw.travel_window_s
    for j in range(out.shape[0]):
        t = j * dt
        if t > T:
            assert np.all(out[j] == 0.0)
        elif t0 + 0.005 < t < t1 - 0.005:
            i = int(round(t / 1e-4))
            np.testing.assert_allclose(out[j], num[i], atol=0.05)
        elif t < t0 - 1e-9:
            assert np.all(out[j] == 0.0)


def test_retarget_may_lengthen_the_swing_and_that_lowers_its_acceleration():
    sw = SwingTrajectory(SwingConfig(edge_margin_m=0.005, descend_fraction=0.3))
    sw.start(P0, P1, 0.4)
    t_now = 0.28
    p_old, v_old = (a.copy() for a in sw.sample(t_now))
    new = (P1[0], P1[1] - 0.10, 0.0, 0.0)
    trial = SwingTrajectory()
    peaks = []
    for d in (0.4, 0.45, 0.5, 0.55):
        trial.copy_from(sw)
        trial.retarget(new, t_now, d)
        peaks.append(trial.peak_horizontal_acc(t_now, 0.0)[1])
        assert trial.touchdown_s == pytest.approx(d)
    assert peaks == sorted(peaks, reverse=True) and peaks[-1] < 0.5 * peaks[0]
    assert sw.touchdown_s == pytest.approx(0.4)  # trials leave the live plan alone
    sw.retarget(new, t_now, 0.52)
    p, v = sw.sample(t_now)
    np.testing.assert_allclose(p, p_old, atol=1e-12)
    np.testing.assert_allclose(v, v_old, atol=1e-9)
    assert sw.remaining_s(t_now) == pytest.approx(0.52 - t_now)
    p, v = sw.sample(0.52)
    np.testing.assert_allclose(p, new, atol=1e-12)
    np.testing.assert_allclose(v, 0.0, atol=1e-12)
    assert np.all(np.isfinite(samples(sw, t_now, 0.52)[1]))
    with pytest.raises(ValueError):
        sw.retarget(new, 0.3, 0.45)  # shorter than planned


def test_touchdown_speed_meets_the_ground_moving_down():
    sw = SwingTrajectory(SwingConfig(touchdown_speed_mps=0.15))
    sw.start(P0, P1, T)
    _, v = sw.sample(T - 1e-6)
    assert v[2] == pytest.approx(-0.15, abs=1e-4)
    ts, pos, _ = samples(sw)
    assert pos[:, 2].min() >= -1e-12  # never below the landing height
    p, v = sw.sample(T)
    np.testing.assert_allclose(p, P1, atol=1e-12)
    np.testing.assert_allclose(v, 0.0)


@pytest.mark.parametrize("t_now", [0.45, 0.5, 0.55, 0.6])
@pytest.mark.parametrize("z_pass", [0.03, -math.inf])
def test_a_swing_lengthened_while_descending_never_dips_below_its_landing(t_now, z_pass):
    """A late retarget that lengthens the swing by 0.2 s while the foot comes down at up to 1 m/s
    (random-moving seed 10): the foot slows and lands at the new touchdown; it never goes below the
    landing height on the way (a quintic over the longer time from that speed dipped 13 mm into
    the stone and pushed the robot up for 0.2 s before touchdown)."""
    sw = SwingTrajectory()
    sw.start((1.02, 0.19, -0.057, 0.0), (1.43, 0.22, -0.047, 0.0), 0.67, z_pass=z_pass)
    sw.sample(t_now)
    assert sw.vel[2] < 0.0  # on the way down
    sw.retarget((1.447, 0.217, -0.047, 0.028), t_now, 0.87)
    _, pos, vel = samples(sw, t_now, dt=1e-3)
    assert pos[:, 2].min() >= -0.047 - 1e-4
    np.testing.assert_allclose(pos[-1], (1.447, 0.217, -0.047, 0.028), atol=1e-9)
    assert sw.touchdown_s == pytest.approx(0.87)
    # the horizontal travel is over before the sole is within the edge margin of the landing
    t_b = sw.travel_window_s[1]
    sw.sample(t_b)
    assert sw.pos[2] >= -0.047 + sw.cfg.edge_margin_m - 1e-6
