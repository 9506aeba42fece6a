"""Swing-leg ZMP compensation: a simplified dynamics filter for the LIPM preview (paper §VI-A).

The preview controller plans the whole-body CoM as a linear inverted pendulum: its ZMP is
p = c - (z_c / g) c''. A multi-body robot's ZMP differs by the moments of the bodies that do not
move with the CoM (Kajita et al. 2003, the second-stage "dynamics filter"). Here by far the largest
such term is the swing leg: its links sit well below the CoM and accelerate with the swing foot
(tens of m/s^2), so with the whole-body CoM on the LIPM plan the real ZMP is shifted by

    dp = sum_i m_i (z_c - z_i) x_i'' / (M g)  ~=  k_s * a_foot,

a_foot being the swing foot's horizontal acceleration and k_s [s^2] the leg's "lever" (each link's
acceleration taken as the foot's scaled by its height fraction between hip and sole;
`swing_leg_gain_s2`: 1.5e-3 s^2 for this robot). Feeding the preview the reference p_ref - dp over
its whole horizon makes the pattern's CoM lean against the coming leg swings, so that the robot's
multi-body ZMP tracks p_ref. The default gain, 2.4e-3 s^2, is the one measured best in MuJoCo (the
rigid-lever model leaves out e.g. the torso's reaction and the knee's own swing); a regression of
the measured ZMP's deviation from the whole-body LIPM on the swing foot's acceleration gave 1.9e-3.

`fill` gives dp for the N rows of the horizon: the current swing from its own (possibly
re-targeted) trajectory, the future ones as the rest-to-rest quintics `SwingTrajectory.start` will
plan from the Step Data Buffer's footsteps and timing.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

import robot
from motion_pc.sdb import F_SIDE, F_T_DOUBLE, F_T_SINGLE, F_X, F_Y, F_Z, StepDataBuffer
from motion_pc.swing import SwingTrajectory
from motion_pc.zmp_reference import SINGLE, STANDING, ZmpReference


def swing_leg_gain_s2(com_height_m: float, hip_height_m: float) -> float:
    """k_s = sum_i m_i (z_c - z_i) f_i / (M g) [s^2] of one leg of `robot` hanging straight
    below a hip at `hip_height_m` above the sole, link i at height z_i moving with the fraction
    f_i = (z_hip - z_i) / z_hip of the foot's horizontal acceleration; plus the links' own
    rotational inertia about the hip pitch axis (I_i theta'', theta'' = a_foot / z_hip)."""
    zc, zh = com_height_m, hip_height_m
    ankle_z = robot.ANKLE_HEIGHT_M
    knee_z = ankle_z + robot.SHANK_LENGTH_M
    links = (
        (robot.FOOT_MASS_KG, ankle_z + robot.FOOT_COM_M[2]),
        (robot.ANKLE_LINK_MASS_KG, ankle_z),
        (robot.SHANK_MASS_KG, knee_z + robot.SHANK_COM_M[2]),
        (robot.THIGH_MASS_KG, zh + robot.THIGH_COM_M[2]),
    )
    s = 0.0
    for m, z in links:
        s += m * (zc - z) * (zh - z) / zh
    # link inertias about their own pitch axes (robot/biped.xml: thigh 0.010, shank 0.0055)
    s += (0.010 + 0.0055) / zh
    return s / (robot.TOTAL_MASS_KG * robot.GRAVITY_MPS2)


@dataclass(frozen=True)
class SwingZmpConfig:
    enabled: bool = True
    # [s^2] ZMP shift per m/s^2 of swing-foot acceleration; None: `swing_leg_gain_s2` of the
    # model at the controller's CoM height and the walking hip height (1.5e-3). The default is the
    # value measured best on the 0.6 m/s walk (the rigid-lever mass model underestimates it)
    gain_s2: float | None = 0.0024
    hip_height_m: float = 0.61  # [m] hip above the stance sole while walking (mass-model lever)
    max_future_steps: int = 8  # future swings evaluated inside the horizon

    def __post_init__(self) -> None:
        if self.gain_s2 is not None and not (0.0 <= self.gain_s2 < 0.05):
            raise ValueError(f"gain_s2 must be in [0, 0.05) s^2, got {self.gain_s2!r}")
        if self.hip_height_m <= 0 or self.max_future_steps < 0:
            raise ValueError("need hip_height_m > 0 and max_future_steps >= 0")


class SwingZmp:
    """dp (N, 2) [m]: the swing legs' ZMP shift over the preview horizon (see module doc).

    While nothing changes (same SDB version, phase and swing plan) the timeline only slides by one
    row per tick, so `fill` plans 2N rows at a change and then returns a sliding (N, 2) view of them:
    the per-tick cost is a slice, the planning cost is paid at lift-off, touchdown and SDB writes.
    """

    def __init__(self, cfg: SwingZmpConfig, n: int, dt_s: float, com_height_m: float):
        self.cfg = cfg
        self.n = n
        self.dt = dt_s
        self.gain = (
            cfg.gain_s2
            if cfg.gain_s2 is not None
            else swing_leg_gain_s2(com_height_m, cfg.hip_height_m)
        )
        m = 2 * n
        self._m = m
        self._buf = np.zeros((m, 2))
        self._acc = np.zeros((m, 2))
        self._s = np.zeros(m)
        self._w = np.zeros(m)
        self._idx_f = np.arange(m, dtype=float)
        self._zero = np.zeros((n, 2))
        self.dp = self._zero
        self._offset = 0
        self._key: tuple[int, int, int, int] = (-1, -1, -1, -1)

    def _add_min_jerk(self, t0: float, d: float, dx: float, dy: float) -> None:
        """Add the acceleration of a rest-to-rest quintic of (dx, dy) over [t0, t0 + d] (from now)."""
        dt, m = self.dt, self._m
        j0 = max(0, math.ceil(t0 / dt - 1e-9))
        j1 = min(m, math.floor((t0 + d) / dt + 1e-9) + 1)
        if j1 <= j0 or d <= 0.0:
            return
        s = self._s[: j1 - j0]
        w = self._w[: j1 - j0]
        s[:] = self._idx_f[j0:j1]
        s *= dt / d
        s -= t0 / d
        # a(s) = D / d^2 (60 s - 180 s^2 + 120 s^3)
        np.multiply(s, 120.0, out=w)
        w -= 180.0
        w *= s
        w += 60.0
        w *= s
        inv = self.gain / (d * d)
        acc = self._buf[j0:j1]
        acc[:, 0] += (dx * inv) * w
        acc[:, 1] += (dy * inv) * w

    def _plan(
        self,
        zref: ZmpReference,
        sdb: StepDataBuffer,
        phase: int,
        elapsed_s: float,
        swing: SwingTrajectory,
    ) -> None:
        """dp over 2N rows from now: the current swing's own plan and the future footsteps'."""
        buf = self._buf
        buf[:] = 0.0
        t_td = zref.touchdown_in_s  # the next planned touchdown from now
        if not math.isfinite(t_td):
            return
        steps, poses = sdb.buffer, sdb.poses
        if phase == SINGLE:
            swing.horizontal_acc(elapsed_s, self.dt, self._acc)
            self._acc *= self.gain
            buf += self._acc
            first = 1
        else:
            first = 0
        n = min(sdb.n_steps, first + self.cfg.max_future_steps)
        t_end = t_td  # footstep i's single support ends at its touchdown
        t_h = self._m * self.dt
        for i in range(first, n):
            r = steps[i]
            if i > first or phase == SINGLE:
                t_end += float(r[F_T_DOUBLE]) + float(r[F_T_SINGLE])
            t_start = t_end - float(r[F_T_SINGLE])
            if t_start > t_h:
                break
            # the foot swinging onto footstep i starts from its previous footstep (i - 2) or its
            # current pose
            if i >= 2:
                p0 = steps[i - 2, F_X : F_Z + 1]
            else:
                p0 = poses[int(r[F_SIDE]), 0:3]
            # ... past its stance foot, footstep i - 1 (or the other foot's current pose)
            z_pass = steps[i - 1, F_Z] if i >= 1 else poses[1 - int(r[F_SIDE]), 2]
            t_a, t_b = swing.travel_window_for(
                float(r[F_T_SINGLE]), float(p0[2]), float(r[F_Z]), float(z_pass)
            )
            self._add_min_jerk(t_start + t_a, t_b - t_a, r[F_X] - p0[0], r[F_Y] - p0[1])

    def fill(
        self,
        zref: ZmpReference,
        sdb: StepDataBuffer,
        phase: int,
        elapsed_s: float,
        swing: SwingTrajectory,
    ) -> np.ndarray:
        """dp (N, 2) for the rows now, now + dt, ... after `zref.fill` of this tick; returns it
        (a view, valid until the next call)."""
        if not self.cfg.enabled or (phase == STANDING and sdb.n_steps == 0):
            self._key = (-1, -1, -1, -1)
            self.dp = self._zero
            return self.dp
        key = (sdb.version, phase, sdb.n_steps, swing.n_retargets)
        self._offset += 1
        if key != self._key or phase == STANDING or self._offset + self.n > self._m:
            self._plan(zref, sdb, phase, elapsed_s, swing)
            self._key = key
            self._offset = 0
        self.dp = self._buf[self._offset : self._offset + self.n]
        return self.dp
