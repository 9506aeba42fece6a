"""Walking state machine on a real Step Data Buffer and ZMP timeline: standing -> double ->
single -> ... -> stop in double support when the buffer runs out; early touchdown by F/T."""

import pytest

from motion_pc.gait import FALLEN, LIFTOFF, NO_EVENT, STOPPED, TOUCHDOWN, Gait, GaitConfig
from motion_pc.sdb import SdbConfig, StepDataBuffer
from motion_pc.zmp_reference import DOUBLE, SINGLE, STANDING, ZmpReference, ZmpReferenceConfig
from robot.side import LEFT, RIGHT

DT = 0.002


def setup(cfg: GaitConfig | None = None, n=3):
    cfg = cfg or GaitConfig()
    sdb = StepDataBuffer(SdbConfig(), (0.0, 0.1, 0.0, 0.0), (0.0, -0.1, 0.0, 0.0))
    steps = [
        (i % 2, 0.25 * (i + 1), 0.1 if i % 2 == 0 else -0.1, 0.0, 0.0, 0.4, 0.1) for i in range(n)
    ]
    zref = ZmpReference(ZmpReferenceConfig())
    return sdb, steps, Gait(cfg, zref)


def run_until(gait, sdb, event, fz=0.0, limit_s=5.0):
    t = 0.0
    while t < limit_s:
        ev = gait.tick(DT, sdb, fz)
        t += DT
        if ev == event:
            return t
        if ev == TOUCHDOWN:
            gait.touchdown(sdb, tuple(sdb.buffer[0, 1:5]))
    raise AssertionError(f"no event {event} in {limit_s} s")


def test_stands_until_two_footsteps_are_queued():
    sdb, steps, gait = setup()
    for _ in range(100):
        assert gait.tick(DT, sdb, 0.0) == NO_EVENT
    assert gait.phase == STANDING and gait.contact() == (True, True)
    sdb.write(steps[:1], source="t", now_s=0.0)
    assert gait.tick(DT, sdb, 0.0) == NO_EVENT and gait.phase == STANDING
    sdb.write(steps[:2], source="t", now_s=0.0)
    gait.tick(DT, sdb, 0.0)
    assert gait.phase == DOUBLE and gait.from_standing


def test_full_cycle_and_stop():
    sdb, steps, gait = setup(n=3)
    sdb.write(steps, source="t", now_s=0.0)
    zcfg = gait.zref.cfg
    t_lift = run_until(gait, sdb, LIFTOFF)
    assert t_lift == pytest.approx(zcfg.start_hold_s + zcfg.start_transfer_s + DT, abs=2 * DT)
    assert gait.phase == SINGLE and gait.swing_side == LEFT and sdb.swing_side == LEFT
    assert gait.contact() == (False, True)
    t_td = run_until(gait, sdb, TOUCHDOWN)
    assert t_td == pytest.approx(0.4, abs=2 * DT)
    gait.touchdown(sdb, (0.25, 0.1, 0.0, 0.0))
    assert gait.phase == DOUBLE and sdb.n_steps == 2 and gait.n_steps_done == 1
    assert run_until(gait, sdb, LIFTOFF) == pytest.approx(0.1, abs=2 * DT)
    assert gait.swing_side == RIGHT
    t_stop = run_until(gait, sdb, STOPPED)
    assert gait.phase == STANDING and sdb.n_steps == 0 and gait.n_steps_done == 3
    # remaining: right swing 0.4, double 0.1, left swing 0.4, stop transfer
    assert t_stop == pytest.approx(0.4 + 0.1 + 0.4 + zcfg.stop_double_s, abs=4 * DT)


def test_early_touchdown_by_force_only_late_in_the_swing():
    sdb, steps, gait = setup(GaitConfig(early_touchdown_ratio=0.8, touchdown_force_n=60.0))
    sdb.write(steps, source="t", now_s=0.0)
    run_until(gait, sdb, LIFTOFF)
    for _ in range(int(0.3 / DT)):  # contact force early in the swing is ignored
        assert gait.tick(DT, sdb, 200.0) == NO_EVENT
    t = 0.3
    while gait.tick(DT, sdb, 200.0) != TOUCHDOWN:
        t += DT
    assert t == pytest.approx(0.32, abs=2 * DT)


def test_fall_freezes_the_machine():
    sdb, steps, gait = setup()
    sdb.write(steps, source="t", now_s=0.0)
    gait.tick(DT, sdb, 0.0)
    gait.fall()
    assert gait.phase == FALLEN
    assert all(gait.tick(DT, sdb, 0.0) == NO_EVENT for _ in range(500))
