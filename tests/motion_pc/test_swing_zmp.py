"""Swing-leg ZMP compensation (dynamics filter): the shift over the horizon is the swing legs'
planned acceleration times the gain, every future swing moves its foot by its footstep displacement,
and the cheap per-tick path (a sliding view) equals a fresh plan."""

from __future__ import annotations

import numpy as np
import pytest

from motion_pc.sdb import Footstep, SdbConfig, StepDataBuffer
from motion_pc.swing import SwingConfig, SwingTrajectory
from motion_pc.swing_zmp import SwingZmp, SwingZmpConfig, swing_leg_gain_s2
from motion_pc.zmp_reference import DOUBLE, SINGLE, STANDING, ZmpReference, ZmpReferenceConfig
from robot.side import LEFT, RIGHT

DT, TS, TD = 0.002, 0.4, 0.1
SWING = SwingConfig(edge_margin_m=0.005, descend_fraction=0.3)
GAIN = 0.002


def footsteps(n: int, stride: float = 0.3) -> list[Footstep]:
    return [
        Footstep(
            LEFT if i % 2 == 0 else RIGHT,
            stride * (i + 1),
            0.1 if i % 2 == 0 else -0.1,
            0.0,
            0.0,
            TS,
            TD,
        )
        for i in range(n)
    ]


def setup(n: int = 6) -> tuple[StepDataBuffer, ZmpReference, SwingTrajectory, SwingZmp]:
    sdb = StepDataBuffer(SdbConfig(), (0.0, 0.1, 0.0, 0.0), (0.0, -0.1, 0.0, 0.0))
    assert sdb.write(footsteps(n), source="test", now_s=0.0).ok
    zref = ZmpReference(ZmpReferenceConfig())
    sw = SwingTrajectory(SWING)
    dp = SwingZmp(SwingZmpConfig(gain_s2=GAIN), zref.n, DT, 0.66)
    return sdb, zref, sw, dp


def test_model_gain_is_a_few_millimetres_per_g():
    k = swing_leg_gain_s2(0.66, 0.61)
    assert 1e-3 < k < 2e-3  # ~1.5 cm of ZMP per 10 m/s^2 of foot acceleration
    assert swing_leg_gain_s2(0.70, 0.61) > k  # the higher the CoM above the leg, the larger


def test_future_swings_move_each_foot_by_its_footstep_displacement():
    """In double support every swing inside the horizon is a rest-to-rest move: the doubly
    integrated dp / gain of its single support is the footstep's displacement."""
    sdb, zref, sw, f = setup()
    zref.fill(sdb, DOUBLE, 0.0)
    d = f.fill(zref, sdb, DOUBLE, 0.0, sw).copy() / GAIN
    t = np.arange(zref.n) * DT
    t_td = zref.touchdown_in_s
    starts = [(t_td - TS, 0.3, 0.0)]  # footstep 0: left from 0 to 0.3 (first step of the walk)
    starts += [(t_td + i * (TS + TD) - TS, 0.6, 0.0) for i in (1, 2)]  # then 0.6 per swing
    for t0, dx, dy in starts:
        m = (t >= t0 - 1e-9) & (t <= t0 + TS + 1e-9)
        if t0 + TS > t[-1]:
            break
        v = np.cumsum(d[m], axis=0) * DT
        x = np.cumsum(v, axis=0) * DT
        assert abs(v[-1, 0]) < 0.02 and x[-1, 0] == pytest.approx(dx, abs=0.01)
        assert x[-1, 1] == pytest.approx(dy, abs=1e-9)


def test_current_swing_uses_its_own_plan_and_the_view_slides():
    sdb, zref, sw, f = setup()
    sdb.begin_swing(LEFT)
    sw.start(sdb.poses[LEFT], sdb.peek(0)[1:5], TS)
    t = 0.1
    zref.fill(sdb, SINGLE, t)
    d0 = f.fill(zref, sdb, SINGLE, t, sw).copy()
    acc = np.zeros((zref.n, 2))
    sw.horizontal_acc(t, DT, acc)
    m = np.arange(zref.n) * DT < sw.touchdown_s - t
    np.testing.assert_allclose(d0[m], GAIN * acc[m], atol=1e-12)
    # next tick, nothing changed: the same timeline one row on (and no re-plan)
    zref.fill(sdb, SINGLE, t + DT)
    d1 = f.fill(zref, sdb, SINGLE, t + DT, sw)
    np.testing.assert_allclose(d1[:-1], d0[1:], atol=1e-12)
    fresh = SwingZmp(SwingZmpConfig(gain_s2=GAIN), zref.n, DT, 0.66)
    np.testing.assert_allclose(d1, fresh.fill(zref, sdb, SINGLE, t + DT, sw), atol=1e-12)
    # a retarget re-plans
    sw.retarget((0.3, 0.0, 0.0, 0.0), t + DT)
    zref.fill(sdb, SINGLE, t + 2 * DT)
    d2 = f.fill(zref, sdb, SINGLE, t + 2 * DT, sw)
    assert np.abs(d2[:50, 1]).max() > 1e-3 > np.abs(d0[:50, 1]).max()


def test_off_and_standing_still_give_zero():
    sdb, zref, sw, _ = setup()
    off = SwingZmp(SwingZmpConfig(enabled=False), zref.n, DT, 0.66)
    zref.fill(sdb, DOUBLE, 0.0)
    assert np.all(off.fill(zref, sdb, DOUBLE, 0.0, sw) == 0.0)
    idle = StepDataBuffer(SdbConfig(), (0.0, 0.1, 0.0, 0.0), (0.0, -0.1, 0.0, 0.0))
    zref.fill(idle, STANDING, 0.0)
    f = SwingZmp(SwingZmpConfig(), zref.n, DT, 0.66)
    assert np.all(f.fill(zref, idle, STANDING, 0.0, sw) == 0.0)
