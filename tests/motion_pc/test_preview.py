"""Preview control (Kajita 2003): gains from independent solutions, optimality, tracking, short cycle."""

from __future__ import annotations

import tracemalloc

import numpy as np
import pytest

from motion_pc.preview import PreviewConfig, PreviewController, cart_table, preview_gains
from motion_pc.sdb import F_SIDE, F_T_SINGLE, Footstep, SdbConfig, StepDataBuffer, SwingState
from motion_pc.zmp_reference import DOUBLE, SINGLE, STANDING, ZmpReference, ZmpReferenceConfig
from robot.side import LEFT, RIGHT

DT = 0.002


def augmented(cfg: PreviewConfig) -> tuple[np.ndarray, np.ndarray]:
    a, b, c = cart_table(cfg)
    at = np.block([[np.ones((1, 1)), (c @ a)[None, :]], [np.zeros((3, 1)), a]])
    bt = np.concatenate([[c @ b], b])[:, None]
    return at, bt


def riccati_iteration(a, b, q, r, tol=1e-14, max_iter=200_000):
    """P of the discrete LQR by iterating the Riccati difference equation to a fixed point."""
    p = q.copy()
    for _ in range(max_iter):
        s = r + b.T @ p @ b
        k = np.linalg.solve(s, b.T @ p @ a)
        pn = q + a.T @ p @ (a - b @ k)
        pn = 0.5 * (pn + pn.T)
        if np.abs(pn - p).max() <= tol * np.abs(pn).max():
            return pn, np.linalg.solve(r + b.T @ pn @ b, b.T @ pn @ a)
        p = pn
    raise AssertionError("Riccati iteration did not converge")


def test_p_gi_gx_equal_the_riccati_iteration():
    cfg = PreviewConfig()
    g = preview_gains(cfg)
    at, bt = augmented(cfg)
    p, k = riccati_iteration(at, bt, np.diag([cfg.q_e, 0, 0, 0.0]), np.array([[cfg.r]]))
    np.testing.assert_allclose(g.p, p, rtol=1e-8)
    assert g.gi == pytest.approx(k[0, 0], rel=1e-8)
    np.testing.assert_allclose(g.gx, k[0, 1:], rtol=1e-8)


def test_preview_gains_equal_the_lqr_of_the_reference_shift_register():
    """Another formulation: the future reference increments as a shift register in the state."""
    cfg = PreviewConfig(dt_s=0.02, horizon_s=1.0)
    g = preview_gains(cfg)
    at, bt = augmented(cfg)
    m = cfg.n - 1  # previewed increments dr(k+1) ... dr(k+m)
    az = np.zeros((4 + m, 4 + m))
    az[:4, :4] = at
    az[0, 4] = -1.0  # e(k+1) = ... - dr(k+1)
    az[4:-1, 5:] = np.eye(m - 1)
    bz = np.zeros((4 + m, 1))
    bz[:4] = bt
    qz = np.zeros((4 + m, 4 + m))
    qz[0, 0] = cfg.q_e
    _, k = riccati_iteration(az, bz, qz, np.array([[cfg.r]]), tol=1e-13)
    assert g.gi == pytest.approx(k[0, 0], rel=1e-7)
    np.testing.assert_allclose(g.gx, k[0, 1:4], rtol=1e-7)
    np.testing.assert_allclose(g.gd, k[0, 4:], rtol=1e-6, atol=1e-9 * abs(g.gi))


def smoothstep(s):
    s = np.clip(s, 0.0, 1.0)
    return s**3 * (10 - 15 * s + 6 * s * s)


def test_closed_loop_from_rest_is_the_least_squares_optimum():
    """From rest, the controller's trajectory minimises sum(q e^2 + r du^2): compare with the
    batch least-squares solution of the same problem (catches a mis-initialised integral term)."""
    cfg = PreviewConfig(dt_s=0.02, horizon_s=2.0)
    pc = PreviewController(cfg)
    k_total = 250
    t = np.arange(k_total + cfg.n) * cfg.dt_s
    r_all = -0.1 * smoothstep((t - 0.6) / 0.6)
    pc.reset((0.0, 0.0))
    ref = np.zeros((cfg.n, 2))
    zmp, u = np.zeros(k_total), np.zeros(k_total)
    for k in range(k_total):
        ref[:, 1] = r_all[k : k + cfg.n]
        zmp[k] = pc.zmp[1]
        pc.step(ref)
        u[k] = pc.jerk[1]
    a, b, c = cart_table(cfg)
    h = np.zeros(k_total)  # impulse response jerk -> ZMP
    ak = np.eye(3)
    for m in range(k_total):
        h[m] = c @ ak @ b
        ak = a @ ak
    g = np.zeros((k_total, k_total))
    for k in range(1, k_total):
        g[k, :k] = h[k - 1 :: -1][:k]
    g = g @ np.tril(np.ones((k_total, k_total)))  # as a function of du
    lhs = np.vstack([np.sqrt(cfg.q_e) * g, np.sqrt(cfg.r) * np.eye(k_total)])
    rhs = np.concatenate([np.sqrt(cfg.q_e) * r_all[:k_total], np.zeros(k_total)])
    du_opt = np.linalg.lstsq(lhs, rhs, rcond=None)[0]
    zmp_opt = g @ du_opt
    # the end of the batch window (5 s) is distorted by its finite length: compare the first 2 s
    np.testing.assert_allclose(zmp[:100], zmp_opt[:100], atol=2e-5)
    np.testing.assert_allclose(u[:100], np.cumsum(du_opt)[:100], atol=2e-3 * np.abs(u).max())
    # and the ZMP does the non-minimum-phase thing: it first moves away (by millimetres only)
    assert 0.0 < zmp[:30].max() < 0.01


def test_reset_is_an_equilibrium():
    pc = PreviewController()
    pc.reset((1.2, -0.3))
    ref = np.tile([1.2, -0.3], (pc.n, 1))
    for _ in range(500):
        pc.step(ref)
    np.testing.assert_allclose(pc.com, [1.2, -0.3], atol=1e-12)
    np.testing.assert_allclose(pc.comd, 0.0, atol=1e-12)


# ---------------------------------------------------------------------------------------------
# Walking: SDB -> ZMP reference -> preview, with a minimal gait clock (what the controller does)


class Walk:
    """SDB + ZMP reference + preview driven through standing / double / single support."""

    def __init__(self, steps, shape="smooth", feet=((0.0, 0.1, 0.0, 0.0), (0.0, -0.1, 0.0, 0.0))):
        self.sdb = StepDataBuffer(SdbConfig(), *feet)
        assert self.sdb.write(steps, source="test", now_s=0.0).ok
        self.zr = ZmpReference(ZmpReferenceConfig(transfer_shape=shape))
        self.pc = PreviewController()
        self.pc.reset(self.sdb.poses[:, :2].mean(axis=0))
        self.phase, self.elapsed, self.from_standing, self.start = STANDING, 0.0, False, None
        self.t = 0.0
        self.log = []  # (t, phase, com x, com y, zmp x, zmp y, ref x, ref y)

    def tick(self):
        ref = self.zr.fill(
            self.sdb,
            self.phase,
            self.elapsed,
            from_standing=self.from_standing,
            zmp_start_xy=self.start,
        )
        self.log.append((self.t, self.phase, *self.pc.com, *self.pc.zmp, *ref[0]))
        self.pc.step(ref)
        self.t += DT
        self.elapsed += DT
        sdb = self.sdb
        if self.phase == STANDING:
            if sdb.n_steps:
                self.phase, self.elapsed, self.from_standing, self.start = (
                    DOUBLE,
                    DT,
                    True,
                    ref[0].copy(),
                )
        elif self.phase == DOUBLE:
            if self.elapsed >= self.zr.phase_duration(sdb, DOUBLE, self.from_standing) - 1e-9:
                if sdb.n_steps:
                    sdb.begin_swing(int(sdb.peek(0)[F_SIDE]))
                    self.phase = SINGLE
                else:
                    sdb.mark_standing()
                    self.phase = STANDING
                self.elapsed, self.from_standing = 0.0, False
        elif self.elapsed >= sdb.peek(0)[F_T_SINGLE] - 1e-9:
            sdb.touchdown(sdb.swing_side)
            self.phase, self.elapsed = DOUBLE, 0.0

    def run(self, seconds):
        for _ in range(int(round(seconds / DT))):
            self.tick()
        return np.array(self.log)


def straight(n, stride=0.3, ts=0.6, td=0.2):
    out = [
        Footstep(
            LEFT if i % 2 == 0 else RIGHT,
            stride * (i + 1),
            0.1 if i % 2 == 0 else -0.1,
            0.0,
            0.0,
            ts,
            td,
        )
        for i in range(n)
    ]
    out.append(
        Footstep(
            LEFT if n % 2 == 0 else RIGHT, stride * n, 0.1 if n % 2 == 0 else -0.1, 0.0, 0.0, ts, td
        )
    )
    return out


@pytest.mark.parametrize("shape", ["smooth", "linear"])
def test_steady_walking_tracks_the_reference_within_5mm(shape):
    w = Walk(straight(12), shape)
    log = w.run(12.0)
    err = np.hypot(log[:, 4] - log[:, 6], log[:, 5] - log[:, 7])
    steady = (log[:, 0] > 2.5) & (log[:, 0] < 9.0)  # after the start, before the stop
    assert steady.sum() > 3000
    assert err[steady].max() < 0.005, err[steady].max()
    # the CoM really walks: 0.3 m per 0.8 s step
    assert log[steady, 2][-1] - log[steady, 2][0] == pytest.approx(0.375 * 6.5, rel=0.05)


def test_stops_in_double_support_at_the_feet_midpoint_when_the_sdb_runs_out():
    w = Walk(straight(5))
    log = w.run(9.0)
    assert w.sdb.n_steps == 0 and w.phase == STANDING
    mid = w.sdb.poses[:, :2].mean(axis=0)
    np.testing.assert_allclose(mid, [1.5, 0.0])
    np.testing.assert_allclose(w.pc.com, mid, atol=1e-3)
    assert np.abs(w.pc.comd).max() < 1e-3
    # after the last touchdown the phase never left double support / standing
    last_single = np.nonzero(log[:, 1] == SINGLE)[0][-1]
    assert np.all(np.isin(log[last_single + 1 :, 1], (DOUBLE, STANDING)))


def test_midswing_retarget_changes_the_com_trajectory_without_a_jump():
    a, b = Walk(straight(8)), Walk(straight(8))
    # run both into the single support of the third step, 40 % into the swing
    while not (a.sdb.version >= 3 and a.phase == SINGLE and a.elapsed >= 0.24):
        a.tick()
        b.tick()
    assert b.phase == SINGLE and b.sdb.swing_side == a.sdb.swing_side
    np.testing.assert_array_equal(a.pc.com, b.pc.com)
    # the stone moves 8 cm sideways: the planner rewrites the landing target (and what follows)
    steps = [b.sdb.footstep(i) for i in range(b.sdb.n_steps)]
    steps = [s._replace(y=s.y + 0.08) for s in steps]
    lift_off, target = b.sdb.stance_pose(b.sdb.swing_side)[:2], b.sdb.peek(0)[1:3]
    swing_xy = lift_off + 0.4 * (target - lift_off)
    res = b.sdb.write(steps, source="planner", now_s=b.t, swing_state=SwingState(swing_xy, 0.36))
    assert res.ok and res.index0_changed, res.reason
    com_before = b.pc.com.copy()
    a.tick()
    b.tick()  # the update tick
    assert np.linalg.norm(b.pc.com - com_before) <= 1e-3  # the brief's bound
    # compared with the run that kept its target, the update moved the CoM by nanometres
    assert np.linalg.norm(b.pc.com - a.pc.com) <= 1e-6
    assert np.linalg.norm(b.pc.comd - a.pc.comd) <= 1e-3
    # ... but the CoM heads elsewhere afterwards
    for _ in range(int(0.6 / DT)):
        a.tick()
        b.tick()
    assert b.pc.com[1] - a.pc.com[1] > 0.02
    # and the new CoM path is still smooth: no kink anywhere (second difference = comdd dt^2)
    lb = np.array(b.log)
    assert np.abs(np.diff(lb[:, 2:4], n=2, axis=0)).max() < 1e-4


def test_step_does_not_allocate():
    pc = PreviewController()
    pc.reset((0.0, 0.0))
    ref = np.zeros((pc.n, 2))
    for _ in range(10):
        pc.step(ref)
    tracemalloc.start()
    tracemalloc.reset_peak()
    base = tracemalloc.get_traced_memory()[0]
    for _ in range(200):
        pc.step(ref)
    cur, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    assert cur - base < 256 and peak - base < 2048  # no (N, 2) temporaries (12.8 kB each)


def test_rejects_a_reference_of_the_wrong_shape():
    pc = PreviewController()
    pc.reset((0.0, 0.0))
    with pytest.raises(ValueError):
        pc.step(np.zeros((pc.n - 1, 2)))
