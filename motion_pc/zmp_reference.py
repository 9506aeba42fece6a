"""ZMP reference over the preview horizon from the Step Data Buffer (paper §VI-A).

The timeline of the gait, rebuilt every tick from the SDB and the current phase (the short cycle of
paper §VI-A: a footstep rewritten mid-swing shows up in the next tick's reference):

- standing: the ZMP stays at the midpoint of the feet;
- double support of a step: the ZMP moves from the previous support point to the stance foot's
  centre (the foot opposite to the footstep's side); from standing, the previous support point is
  `zmp_start_xy` (default: the feet midpoint), the ZMP waits there `start_hold_s` and the transfer
  lasts at least `start_transfer_s` (the preview then starts the CoM without a large ZMP swing);
- single support: the ZMP stays on the stance foot's centre;
- after the last queued footstep lands: the ZMP moves to the midpoint of the final two feet over
  `stop_double_s` and stays (the robot stops in double support when the SDB runs out).

Knots (time, x, y, support z) are built with a short scalar loop over the footsteps inside the
horizon; the N samples are then filled in one compiled pass (`_fill_rows`, numba: the linear
interpolation of the knot index, its fractional part re-shaped by a linear or minimum-jerk blend,
then that of each coordinate, with `np.interp`'s own arithmetic and bit-equal to it; a third of
the numpy version's time, docs/2026-12-22-compiled-kinematics.md).
The same knots give the gait its timing (`phase_remaining_s`, `touchdown_in_s`), so reference and
gait cannot disagree. `support_z` is the height of the support point along the same timeline: the
controller keeps its LIPM height above it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from motion_pc.sdb import F_SIDE, F_T_DOUBLE, F_T_SINGLE, F_X, F_Y, F_Z, StepDataBuffer
from robot.side import NO_SIDE

STANDING = 0
DOUBLE = 1
SINGLE = 2
PHASE_NAMES = ("standing", "double", "single")


def phase_name(phase: int) -> str:
    """The gait phase as the messages and the summary name it."""
    return PHASE_NAMES[phase] if 0 <= phase < len(PHASE_NAMES) else "double"


SHAPES = ("linear", "smooth")


@dataclass(frozen=True)
class ZmpReferenceConfig:
    """Timeline of the ZMP reference."""

    dt_s: float = 0.002  # [s] sample spacing (the control period)
    horizon_s: float = 1.6  # [s] rows = round(horizon_s / dt_s); row 0 is now
    start_hold_s: float = 0.1  # [s] first double support from standing: ZMP waits at its start
    start_transfer_s: float = 0.8  # [s] ... then moves to the stance foot over at least this
    stop_double_s: float = 0.6  # [s] ZMP transfer to the feet midpoint after the last footstep
    transfer_shape: str = "smooth"  # "linear" or "smooth" (minimum-jerk blend in each transfer)
    max_knots: int = 96  # knot storage (two per footstep inside the horizon, plus four)

    def __post_init__(self) -> None:
        if self.dt_s <= 0 or self.horizon_s < self.dt_s:
            raise ValueError("need dt_s > 0 and horizon_s >= dt_s")
        if self.start_hold_s < 0 or self.start_transfer_s < 0 or self.stop_double_s <= 0:
            raise ValueError("need start_hold_s >= 0, start_transfer_s >= 0 and stop_double_s > 0")
        if self.transfer_shape not in SHAPES:
            raise ValueError(f"transfer_shape must be one of {SHAPES}, got {self.transfer_shape!r}")
        if self.max_knots < 8:
            raise ValueError("max_knots must be >= 8")

    @property
    def n(self) -> int:
        """Rows of the reference."""
        return int(round(self.horizon_s / self.dt_s))


_jit = njit(cache=True, nogil=True)


@_jit
def _interp_ascending(x, xp, fp, out, slope):
    """`out[:, c] = np.interp(x, xp, fp[:, c])` for every column c of `fp` (K, C), x ascending
    (mostly: a step back is found too), with numpy's own arithmetic (its special cases at knots,
    ends and NaN included): bit-equal to it, one pass for all columns; `slope` (>= C,) scratch."""
    n, m = xp.shape[0], fp.shape[1]
    j = 0
    last = xp[n - 1]
    seg = -1  # the segment `slope` holds
    for i in range(x.shape[0]):
        xv = x[i]
        if math.isnan(xv):
            out[i, :] = xv
            continue
        if xv > last:
            out[i, :] = fp[n - 1]
            continue
        if xv < xp[0]:
            out[i, :] = fp[0]
            continue
        while j + 1 < n and xp[j + 1] <= xv:
            j += 1
        while j > 0 and xp[j] > xv:
            j -= 1
        if j == n - 1 or xp[j] == xv:
            out[i, :] = fp[j]
            continue
        if seg != j:
            seg = j
            for c in range(m):
                slope[c] = (fp[j + 1, c] - fp[j, c]) / (xp[j + 1] - xp[j])
        for c in range(m):
            r = slope[c] * (xv - xp[j]) + fp[j, c]
            if math.isnan(r):  # as numpy: from the other end, then a flat segment's value
                r = slope[c] * (xv - xp[j + 1]) + fp[j + 1, c]
                if math.isnan(r) and fp[j, c] == fp[j + 1, c]:
                    r = fp[j, c]
            out[i, c] = r


@_jit
def _fill_rows(t, kt, idx, kp, smooth, u, w, out, zmp, support_z, slope):
    """The rows of `ZmpReference.fill` from its knots (see there)."""
    _interp_ascending(t, kt, idx.reshape(-1, 1), u.reshape(-1, 1), slope)
    if smooth:  # minimum-jerk blend 10 s^3 - 15 s^4 + 6 s^5 within each segment
        for i in range(u.shape[0]):
            fl = np.floor(u[i])
            s = u[i] - fl
            v = s * 6.0
            v -= 15.0
            v *= s
            v += 10.0
            v *= s
            v *= s
            v *= s
            w[i] = v + fl
        u = w
    _interp_ascending(u, idx, kp, out, slope)
    zmp[:, :] = out[:, :2]
    support_z[:] = out[:, 2]


class ZmpReference:
    """Fills the (N, 2) ZMP reference and (N,) support height for the preview controller.

    After `fill`: `zmp`, `support_z`, `knot_t[:n_knots]` / `knot_p[:n_knots]` (times from now [s],
    (x, y, z) [m]), `phase_duration_s` (total length of the current phase, inf when standing still),
    `phase_remaining_s` (time until it ends; 0 when standing with footsteps queued = start now),
    `touchdown_in_s` (time until the next planned touchdown, inf if none).
    """

    def __init__(self, cfg: ZmpReferenceConfig | None = None, n: int | None = None):
        self.cfg = cfg or ZmpReferenceConfig()
        self.n = int(n) if n is not None else self.cfg.n
        if self.n < 2:
            raise ValueError("need at least 2 rows")
        self.t = np.arange(self.n, dtype=float) * self.cfg.dt_s  # [s] row times from now
        self.zmp = np.zeros((self.n, 2))
        self.support_z = np.zeros(self.n)
        k = self.cfg.max_knots
        self.knot_t = np.zeros(k)
        self.knot_p = np.zeros((k, 3))
        self.n_knots = 0
        self.phase_duration_s = math.inf
        self.phase_remaining_s = math.inf
        self.touchdown_in_s = math.inf
        self._smooth = self.cfg.transfer_shape == "smooth"
        self._knot_index = np.arange(k, dtype=float)
        self._u = np.zeros(self.n)
        self._w = np.zeros(self.n)
        self._rows = np.zeros((self.n, 3))
        self._slope = np.zeros(3)

    # ------------------------------------------------------------------ knots
    def _knot(self, t: float, x: float, y: float, z: float) -> None:
        k = self.n_knots
        if k >= self.knot_t.shape[0]:
            raise RuntimeError("ZmpReference: knot storage full (raise max_knots)")
        self.knot_t[k] = t
        p = self.knot_p[k]
        p[0] = x
        p[1] = y
        p[2] = z
        self.n_knots = k + 1

    def phase_duration(self, sdb: StepDataBuffer, phase: int, from_standing: bool = False) -> float:
        """Total duration of the current phase [s] (the gait's timer; inf = standing still)."""
        n = sdb.n_steps
        if phase == SINGLE:
            return float(sdb.buffer[0, F_T_SINGLE]) if n else 0.0
        if phase == STANDING and n == 0:
            return math.inf
        if n == 0:
            return self.cfg.stop_double_s
        d = float(sdb.buffer[0, F_T_DOUBLE])
        if phase == STANDING or from_standing:
            d = self.cfg.start_hold_s + max(d, self.cfg.start_transfer_s)
        return d

    def build_knots(
        self,
        sdb: StepDataBuffer,
        phase: int,
        elapsed_s: float,
        *,
        from_standing: bool = False,
        zmp_start_xy: tuple[float, float] | np.ndarray | None = None,
    ) -> int:
        """Build the timeline's knots (times relative to now) and the timing outputs; returns n_knots."""
        cfg = self.cfg
        steps = sdb.buffer
        poses = sdb.poses
        n = sdb.n_steps
        t_h = self.t[-1]
        self.n_knots = 0
        self.touchdown_in_s = math.inf
        t0 = -float(elapsed_s)
        if phase == STANDING and n == 0:
            mx = 0.5 * (poses[0, 0] + poses[1, 0])
            my = 0.5 * (poses[0, 1] + poses[1, 1])
            mz = 0.5 * (poses[0, 2] + poses[1, 2])
            self._knot(0.0, mx, my, mz)
            self._knot(1.0, mx, my, mz)
            self.phase_duration_s = math.inf
            self.phase_remaining_s = math.inf
            return self.n_knots
        if phase == SINGLE:
            if n == 0 or sdb.swing_side == NO_SIDE:
                raise ValueError(
                    "SINGLE phase needs a swinging foot and its landing target in the SDB"
                )
            st = 1 - sdb.swing_side
            sp = poses[st]
            dur = float(steps[0, F_T_SINGLE])
            t_end = max(t0 + dur, 0.0)
            self._knot(t0, sp[0], sp[1], sp[2])
            self._knot(t_end, sp[0], sp[1], sp[2])
            self.phase_duration_s = dur
            self.phase_remaining_s = t_end
            self.touchdown_in_s = t_end
            t = t_end
        elif phase in (DOUBLE, STANDING):
            if phase == STANDING:
                from_standing = True
                t0 = 0.0
            mx = 0.5 * (poses[0, 0] + poses[1, 0])
            my = 0.5 * (poses[0, 1] + poses[1, 1])
            mz = 0.5 * (poses[0, 2] + poses[1, 2])
            if n == 0:  # stopping: previous support -> feet midpoint
                if from_standing and zmp_start_xy is not None:
                    sx, sy, sz = float(zmp_start_xy[0]), float(zmp_start_xy[1]), mz
                elif sdb.last_landed_side != NO_SIDE:
                    sp = poses[1 - sdb.last_landed_side]
                    sx, sy, sz = sp[0], sp[1], sp[2]
                else:
                    sx, sy, sz = mx, my, mz
                dur = cfg.stop_double_s
                t_end = max(t0 + dur, 0.0)
                self._knot(t0, sx, sy, sz)
                self._knot(t_end, mx, my, mz)
                self._knot(t_end + 1.0, mx, my, mz)
                self.phase_duration_s = dur
                self.phase_remaining_s = t_end
                return self.n_knots
            side0 = int(steps[0, F_SIDE])
            sp = poses[1 - side0]
            if from_standing:
                if zmp_start_xy is not None:
                    sx, sy, sz = float(zmp_start_xy[0]), float(zmp_start_xy[1]), mz
                else:
                    sx, sy, sz = mx, my, mz
                hold = cfg.start_hold_s
                dur = hold + max(float(steps[0, F_T_DOUBLE]), cfg.start_transfer_s)
            else:
                prev = poses[side0]  # the foot about to swing carried the previous single support
                sx, sy, sz = prev[0], prev[1], prev[2]
                hold = 0.0
                dur = float(steps[0, F_T_DOUBLE])
            t_ds = max(t0 + dur, 0.0)
            self._knot(t0, sx, sy, sz)
            if hold > 0.0:
                self._knot(t0 + hold, sx, sy, sz)
            self._knot(t_ds, sp[0], sp[1], sp[2])
            t = t_ds + float(steps[0, F_T_SINGLE])
            self._knot(t, sp[0], sp[1], sp[2])
            self.phase_duration_s = dur
            self.phase_remaining_s = t_ds if phase == DOUBLE else 0.0
            self.touchdown_in_s = t
        else:
            raise ValueError(f"unknown phase {phase!r}")
        # later steps: each double support moves the ZMP onto the previous footstep, which then
        # carries the single support
        for i in range(1, n):
            if t > t_h:
                return self.n_knots
            r = steps[i - 1]
            t += float(steps[i, F_T_DOUBLE])
            self._knot(t, r[F_X], r[F_Y], r[F_Z])
            t += float(steps[i, F_T_SINGLE])
            self._knot(t, r[F_X], r[F_Y], r[F_Z])
        if t > t_h:
            return self.n_knots
        # stop: onto the midpoint of the final two feet
        last = steps[n - 1]
        other = sdb.final_pose(1 - int(last[F_SIDE]))
        mx = 0.5 * (last[F_X] + other[0])
        my = 0.5 * (last[F_Y] + other[1])
        mz = 0.5 * (last[F_Z] + other[2])
        t += cfg.stop_double_s
        self._knot(t, mx, my, mz)
        self._knot(t + 1.0, mx, my, mz)
        return self.n_knots

    # ------------------------------------------------------------------ fill
    def fill(
        self,
        sdb: StepDataBuffer,
        phase: int,
        elapsed_s: float,
        *,
        from_standing: bool = False,
        zmp_start_xy: tuple[float, float] | np.ndarray | None = None,
    ) -> np.ndarray:
        """Fill `zmp` (N, 2) and `support_z` (N,) for the rows t = 0, dt, ... from now; returns `zmp`.

        `phase`: STANDING, DOUBLE or SINGLE; `elapsed_s`: time since the phase began [s];
        `from_standing`: the current double support is the first one after standing (the ZMP then
        starts at `zmp_start_xy`, default the feet midpoint). During single support index 0 of the
        SDB is the swing's landing target; otherwise it is the next step.
        """
        k = self.build_knots(
            sdb, phase, elapsed_s, from_standing=from_standing, zmp_start_xy=zmp_start_xy
        )
        _fill_rows(
            self.t,
            self.knot_t[:k],
            self._knot_index[:k],
            self.knot_p[:k],
            self._smooth,
            self._u,
            self._w,
            self._rows,
            self.zmp,
            self.support_z,
            self._slope,
        )
        return self.zmp


def reference_point(
    knot_t: np.ndarray, knot_p: np.ndarray, t: float, shape: str = "smooth"
) -> tuple[float, float, float]:
    """Plain scalar evaluation of the knot timeline at time t (the slow reference for tests/tools)."""
    k = len(knot_t)
    if t <= knot_t[0]:
        return tuple(float(v) for v in knot_p[0])  # type: ignore[return-value]
    for i in range(k - 1):
        a, b = knot_t[i], knot_t[i + 1]
        if a <= t <= b and b > a:
            s = (t - a) / (b - a)
            if shape == "smooth":
                s = s * s * s * (10.0 - 15.0 * s + 6.0 * s * s)
            return tuple(
                float(knot_p[i, j] + s * (knot_p[i + 1, j] - knot_p[i, j])) for j in range(3)
            )  # type: ignore[return-value]
    return tuple(float(v) for v in knot_p[-1])  # type: ignore[return-value]
