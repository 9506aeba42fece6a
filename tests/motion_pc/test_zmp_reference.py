"""ZMP reference timeline: hand-computed values, and the vectorised fill against a plain loop."""

from __future__ import annotations

import math

import numpy as np
import pytest

from motion_pc.sdb import F_SIDE, Footstep, SdbConfig, StepDataBuffer
from motion_pc.zmp_reference import (
    DOUBLE,
    SHAPES,
    SINGLE,
    STANDING,
    ZmpReference,
    ZmpReferenceConfig,
    _interp_ascending,
    reference_point,
)
from robot.side import LEFT, RIGHT

TS, TD = 0.6, 0.2
LEFT_POSE = (0.0, 0.10, 0.0, 0.0)
RIGHT_POSE = (0.0, -0.10, 0.0, 0.0)


def walk(n: int, stride: float = 0.3, rise: float = 0.0) -> list[Footstep]:
    out = []
    for i in range(n):
        side = LEFT if i % 2 == 0 else RIGHT
        out.append(
            Footstep(
                side, stride * (i + 1), 0.1 if side == LEFT else -0.1, rise * (i + 1), 0.0, TS, TD
            )
        )
    return out


def sdb_with(steps: list[Footstep]) -> StepDataBuffer:
    sdb = StepDataBuffer(SdbConfig(), LEFT_POSE, RIGHT_POSE)
    assert sdb.write(steps, source="t", now_s=0.0).ok
    return sdb


def row(zr: ZmpReference, t: float) -> int:
    j = int(round(t / zr.cfg.dt_s))
    assert abs(zr.t[j] - t) < 1e-9
    return j


def blend(shape: str, s: float) -> float:
    s = min(max(s, 0.0), 1.0)
    return s if shape == "linear" else s**3 * (10 - 15 * s + 6 * s * s)


def plain_reference(
    sdb: StepDataBuffer,
    phase: int,
    elapsed: float,
    cfg: ZmpReferenceConfig,
    t: float,
    from_standing: bool = False,
    start=None,
) -> np.ndarray:
    """The timeline written out segment by segment, evaluated at one time (the slow reference)."""
    poses = sdb.poses
    n = sdb.n_steps
    steps = [sdb.peek(i) for i in range(n)]
    mid = poses[:, :3].mean(axis=0)
    segs = []  # (t0, t1, from, to)
    if phase == STANDING and n == 0:
        return mid
    if phase == SINGLE:
        sp = poses[1 - sdb.swing_side, :3]
        end = max(-elapsed + steps[0][5], 0.0)
        segs.append((-elapsed, end, sp, sp))
        t_cur, support = end, sp
    else:
        t0 = 0.0 if phase == STANDING else -elapsed
        fs = from_standing or phase == STANDING
        if n == 0:
            other = poses[1 - sdb.last_landed_side, :3]
            segs.append((t0, max(t0 + cfg.stop_double_s, 0.0), other, mid))
            t_cur = None
        else:
            side0 = int(steps[0][F_SIDE])
            sp = poses[1 - side0, :3]
            if fs:
                a = np.array([start[0], start[1], mid[2]]) if start is not None else mid
                hold = cfg.start_hold_s
                segs.append((t0, t0 + hold, a, a))
                end = max(t0 + hold + max(steps[0][6], cfg.start_transfer_s), 0.0)
                segs.append((t0 + hold, end, a, sp))
            else:
                end = max(t0 + steps[0][6], 0.0)
                segs.append((t0, end, poses[side0, :3], sp))
            segs.append((end, end + steps[0][5], sp, sp))
            t_cur, support = end + steps[0][5], sp
    if t_cur is not None:
        for i in range(1, n):
            new = steps[i - 1][1:4]
            segs.append((t_cur, t_cur + steps[i][6], support, new))
            t_cur += steps[i][6]
            segs.append((t_cur, t_cur + steps[i][5], new, new))
            t_cur += steps[i][5]
            support = new
        last = steps[n - 1]
        other = sdb.final_pose(1 - int(last[F_SIDE]))[:3]
        segs.append((t_cur, t_cur + cfg.stop_double_s, support, (last[1:4] + other) / 2))
    if t <= segs[0][0]:
        return np.asarray(segs[0][2], dtype=float)
    for t0, t1, a, b in segs:
        if t0 <= t <= t1:
            s = (t - t0) / (t1 - t0) if t1 > t0 else 1.0
            return np.asarray(a) + blend(cfg.transfer_shape, s) * (np.asarray(b) - np.asarray(a))
    return np.asarray(segs[-1][3], dtype=float)


def test_standing_is_the_feet_midpoint():
    sdb = StepDataBuffer(SdbConfig(), (0.1, 0.12, 0.02, 0), (0.0, -0.08, 0.0, 0))
    zr = ZmpReference()
    ref = zr.fill(sdb, STANDING, 3.0)
    assert ref.shape == (800, 2) and zr.support_z.shape == (800,)
    np.testing.assert_allclose(ref, np.tile([0.05, 0.02], (800, 1)), atol=1e-15)
    np.testing.assert_allclose(zr.support_z, 0.01)
    assert zr.phase_remaining_s == math.inf and zr.touchdown_in_s == math.inf


@pytest.mark.parametrize("shape", ["linear", "smooth"])
def test_double_support_from_standing_by_hand(shape):
    cfg = ZmpReferenceConfig(transfer_shape=shape, start_hold_s=0.1, start_transfer_s=0.4)
    zr = ZmpReference(cfg)
    sdb = sdb_with(walk(4))
    start = (0.02, 0.01)
    zr.fill(sdb, DOUBLE, 0.05, from_standing=True, zmp_start_xy=start)
    # hold at the start point until 0.1 s into the phase, then 0.4 s onto the right foot
    np.testing.assert_allclose(zr.zmp[row(zr, 0.0)], start, atol=1e-12)
    np.testing.assert_allclose(zr.zmp[row(zr, 0.04)], start, atol=1e-12)
    j = row(zr, 0.05 + 0.2)  # halfway through the transfer
    np.testing.assert_allclose(zr.zmp[j], [0.01, (0.01 - 0.10) / 2], atol=1e-12)
    j = row(zr, 0.15)  # a quarter through
    w = blend(shape, 0.25)
    np.testing.assert_allclose(zr.zmp[j], [0.02 - 0.02 * w, 0.01 + w * (-0.11)], atol=1e-12)
    # single support on the right foot until touchdown of footstep 0 at 0.45 + 0.6 s from now
    for t in (0.45, 0.8, 1.05):
        np.testing.assert_allclose(zr.zmp[row(zr, t)], [0.0, -0.10], atol=1e-12)
    # then double support onto footstep 0 (left, x = 0.3)
    np.testing.assert_allclose(zr.zmp[row(zr, 1.05 + 0.1)], [0.15, 0.0], atol=1e-12)
    np.testing.assert_allclose(zr.zmp[row(zr, 1.25)], [0.3, 0.1], atol=1e-12)
    assert zr.phase_remaining_s == pytest.approx(0.45)
    assert zr.phase_duration_s == pytest.approx(0.5) == zr.phase_duration(sdb, DOUBLE, True)
    assert zr.touchdown_in_s == pytest.approx(1.05)


def test_single_support_and_touchdown_timing():
    zr = ZmpReference()
    sdb = sdb_with(walk(3))
    sdb.begin_swing(LEFT)
    zr.fill(sdb, SINGLE, 0.25)
    assert zr.phase_remaining_s == pytest.approx(0.35) == zr.touchdown_in_s
    assert zr.phase_duration(sdb, SINGLE) == pytest.approx(TS)
    np.testing.assert_allclose(
        zr.zmp[: row(zr, 0.35) + 1], np.tile([0.0, -0.1], (row(zr, 0.35) + 1, 1)), atol=1e-12
    )
    np.testing.assert_allclose(zr.zmp[row(zr, 0.55)], [0.3, 0.1], atol=1e-12)  # after the transfer
    # late touchdown: nothing breaks, the ZMP waits on the stance foot
    zr.fill(sdb, SINGLE, 0.9)
    assert zr.phase_remaining_s == 0.0 and np.all(np.isfinite(zr.zmp))
    np.testing.assert_allclose(zr.zmp[0], [0.0, -0.1])


def test_after_the_last_footstep_it_stops_at_the_final_feet_midpoint():
    zr = ZmpReference(ZmpReferenceConfig(stop_double_s=0.3, horizon_s=2.4))
    sdb = sdb_with(walk(2))  # left to 0.3, right to 0.6
    sdb.begin_swing(LEFT)
    zr.fill(sdb, SINGLE, 0.0)
    # touchdown L at 0.6, DS onto it (0.2), SS (0.6), touchdown R at 1.4, stop transfer until 1.7
    np.testing.assert_allclose(zr.zmp[row(zr, 1.4)], [0.3, 0.1], atol=1e-12)
    np.testing.assert_allclose(
        zr.zmp[row(zr, 1.7) :], np.tile([0.45, 0.0], (zr.n - row(zr, 1.7), 1)), atol=1e-12
    )
    # and once both have landed, in the stopping double support: from the previous support
    sdb.touchdown(LEFT)
    sdb.begin_swing(RIGHT)
    sdb.touchdown(RIGHT)
    assert sdb.n_steps == 0
    zr.fill(sdb, DOUBLE, 0.15)
    np.testing.assert_allclose(
        zr.zmp[0], [0.375, 0.05], atol=1e-12
    )  # halfway from left foot to mid
    np.testing.assert_allclose(
        zr.zmp[row(zr, 0.15) :], np.tile([0.45, 0.0], (zr.n - row(zr, 0.15), 1)), atol=1e-12
    )
    assert zr.phase_remaining_s == pytest.approx(0.15) and zr.phase_duration(sdb, DOUBLE) == 0.3


def test_support_height_follows_the_stairs():
    zr = ZmpReference()
    sdb = sdb_with(walk(3, stride=0.3, rise=0.08))
    sdb.begin_swing(LEFT)
    zr.fill(sdb, SINGLE, 0.0)
    assert zr.support_z[0] == 0.0
    assert zr.support_z[row(zr, 0.8)] == pytest.approx(
        0.08
    )  # on the first stair after the transfer
    assert np.all(np.diff(zr.support_z) >= -1e-15)  # going up only


CASES = [
    (STANDING, 0.0, 0, False),
    (DOUBLE, 0.03, 0, True),
    (DOUBLE, 0.3, 0, True),  # past the hold of the start
    (DOUBLE, 0.11, 1, False),
    (SINGLE, 0.0, 1, False),
    (SINGLE, 0.33, 2, False),
    (SINGLE, 0.71, 3, False),  # late touchdown
    (DOUBLE, 0.05, 6, False),  # stopping: nothing left in the queue
]


@pytest.mark.parametrize("shape", ["linear", "smooth"])
@pytest.mark.parametrize("case", range(len(CASES)))
def test_vectorised_fill_matches_the_plain_loop(shape, case):
    phase, elapsed, n_landed, from_standing = CASES[case]
    rng = np.random.default_rng(case)
    steps = []
    for i in range(6):  # an irregular walk with varied timing and heights
        side = LEFT if i % 2 == 0 else RIGHT
        steps.append(
            Footstep(
                side,
                0.25 * (i + 1) + rng.uniform(-0.03, 0.03),
                (0.1 if side == LEFT else -0.1) + rng.uniform(-0.02, 0.02),
                rng.uniform(-0.03, 0.03),
                rng.uniform(-0.1, 0.1),
                rng.uniform(0.4, 0.7),
                rng.uniform(0.1, 0.3),
            )
        )
    sdb = sdb_with(steps)
    for _ in range(n_landed):
        side = int(sdb.peek(0)[F_SIDE])
        sdb.begin_swing(side)
        sdb.touchdown(side)
    if phase == SINGLE:
        sdb.begin_swing(int(sdb.peek(0)[F_SIDE]))
    cfg = ZmpReferenceConfig(transfer_shape=shape, horizon_s=3.0)
    zr = ZmpReference(cfg)
    start = (0.01, -0.02)
    zr.fill(sdb, phase, elapsed, from_standing=from_standing, zmp_start_xy=start)
    for j in range(0, zr.n, 7):
        fs = from_standing or phase == STANDING
        want = plain_reference(
            sdb, phase, elapsed, cfg, zr.t[j], from_standing, start if fs else None
        )
        np.testing.assert_allclose(zr.zmp[j], want[:2], atol=1e-12, err_msg=f"row {j}")
        assert zr.support_z[j] == pytest.approx(want[2], abs=1e-12)
        got = reference_point(zr.knot_t[: zr.n_knots], zr.knot_p[: zr.n_knots], zr.t[j], shape)
        np.testing.assert_allclose(got, want, atol=1e-12)


def test_single_phase_without_a_swing_is_refused():
    sdb = sdb_with(walk(2))
    with pytest.raises(ValueError):
        ZmpReference().fill(sdb, SINGLE, 0.0)


def _numpy_rows(t, kt, idx, kp, smooth):
    """The rows as numpy composes them (np.interp, the blend by whole-array ops)."""
    u = np.interp(t, kt, idx)
    if smooth:
        fl = np.floor(u)
        s = u - fl
        w = s * 6.0
        w -= 15.0
        w *= s
        w += 10.0
        w *= s
        w *= s
        w *= s
        u = w + fl
    return np.stack([np.interp(u, idx, kp[:, c]) for c in range(3)], axis=-1)


def test_the_compiled_interpolation_is_bit_equal_to_numpys():
    """`_interp_ascending` against `np.interp` itself: repeated knots, samples on knots, infinite
    values, one knot, and a descending stretch of samples."""
    rng = np.random.default_rng(7)
    for trial in range(3000):
        k = int(rng.integers(1, 12))
        xp = np.sort(rng.uniform(-1.0, 2.0, k))
        if k > 2 and trial % 3 == 0:
            xp[1] = xp[0]
        if trial % 5 == 0:
            xp = np.round(xp / 0.002) * 0.002
        fp = rng.normal(size=(k, 3))
        if trial % 11 == 0:
            fp[:, 0] = np.inf
        if k > 1 and trial % 13 == 0:
            fp[1] = fp[0]
        x = np.sort(np.concatenate([np.arange(300) * 0.002 - 0.2, xp, rng.uniform(-1.5, 2.5, 50)]))
        if trial % 17 == 0:
            x[100:120] = x[100:120][::-1]
        out = np.empty((len(x), 3))
        _interp_ascending(x, xp, fp, out, np.empty(3))
        want = np.stack([np.interp(x, xp, fp[:, c]) for c in range(3)], axis=-1)
        assert np.array_equal(out, want, equal_nan=True), trial


@pytest.mark.parametrize("shape", SHAPES)
def test_the_compiled_rows_are_bit_equal_to_numpys(shape):
    """`fill` writes what numpy's composition of the same rows gives, bit for bit, on the knots of
    a walk in every phase (so the compiled fill changes no run)."""
    z = ZmpReference(ZmpReferenceConfig(transfer_shape=shape))
    sdb = sdb_with(walk(6, rise=0.03))
    for phase, elapsed in ((STANDING, 0.0), (DOUBLE, 0.05), (DOUBLE, 0.3), (SINGLE, 0.41)):
        if phase == SINGLE:
            sdb.begin_swing(LEFT)
        z.fill(sdb, phase, elapsed, from_standing=phase != SINGLE)
        k = z.n_knots
        want = _numpy_rows(
            z.t, z.knot_t[:k], np.arange(k, dtype=float), z.knot_p[:k], shape == "smooth"
        )
        assert np.array_equal(z.zmp, want[:, :2]) and np.array_equal(z.support_z, want[:, 2])
