"""Swing-foot trajectory, regenerated on the fly when the landing target moves (paper §VI-A, §VII-B).

Vertical: a quintic rise from the lift-off height to the apex (the highest of the lift-off and
landing heights and of `z_pass`, the ground the swing passes beside, plus `clearance_m`), a hold, and a quintic descent onto the landing height, all with zero
velocity and acceleration at the joints. Horizontal (x, y, yaw): one quintic that starts only once
the sole is `edge_margin_m` above the higher of the two heights and ends when the descent passes
that level again, so the foot rises first, travels, then descends: it can neither drag over the
edge of the block it leaves nor hit the edge of a higher block it lands on. `z_pass` is the stance
foot's height: the swing passes beside it, so a foot stepping from one stair over the top tread
down to the next clears that tread instead of hitting its riser.

`retarget` replans from the foot's position, velocity and acceleration at `t_now` (both parts are
again quintics with those initial conditions), so position, velocity and acceleration stay
continuous, and the foot still lands exactly on the new target with zero velocity at the planned
touchdown time. Late retargets (the SDB refuses those with less than 0.08 s left) degrade
gracefully: the descent is compressed, never below `min_segment_s`, and nothing becomes NaN; the
caller may lengthen the swing with the retarget (`duration_s`). With `touchdown_speed_mps` > 0 the
descent meets the landing height moving down at that speed (the sole touches at the planned time
instead of hovering a fraction of a millimetre above the ground for its last tens of ms).

Times are measured from lift-off [s]; poses are (x, y, z, yaw) [m, rad]; z is the sole's height.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from robot.geometry import wrap_angle

_Coeffs = tuple[float, float, float, float, float, float]


@dataclass(frozen=True)
class SwingConfig:
    """Shape of the swing."""

    clearance_m: float = 0.06  # [m] apex above the higher of lift-off and landing heights
    edge_margin_m: float = 0.02  # [m] horizontal travel only while this far above that height
    rise_fraction: float = 0.4  # of the swing, lift-off to apex
    descend_fraction: float = 0.4  # of the swing, apex to touchdown
    min_segment_s: float = 0.02  # [s] shortest replanned segment
    touchdown_speed_mps: float = 0.0  # [m/s] downward sole speed at the planned touchdown

    def __post_init__(self) -> None:
        if not 0.0 <= self.edge_margin_m < self.clearance_m:
            raise ValueError("need 0 <= edge_margin_m < clearance_m")
        if not (
            0.0 < self.rise_fraction
            and 0.0 < self.descend_fraction
            and self.rise_fraction + self.descend_fraction <= 1.0
        ):
            raise ValueError("need rise_fraction, descend_fraction > 0 with a sum <= 1")
        if self.min_segment_s <= 0:
            raise ValueError("min_segment_s must be > 0")

    @property
    def travel_fraction_flat(self) -> float:
        """Fraction of the swing used for horizontal travel on flat ground (derived)."""
        s = _min_jerk_inverse(self.edge_margin_m / self.clearance_m)
        return 1.0 - (self.rise_fraction + self.descend_fraction) * s


@functools.lru_cache(maxsize=512)
def _min_jerk_inverse(f: float) -> float:
    """tau in [0, 1] with 10 t^3 - 15 t^4 + 6 t^5 = f (memoised: the same few ratios recur)."""
    lo, hi = 0.0, 1.0
    for _ in range(60):
        m = 0.5 * (lo + hi)
        if m * m * m * (10.0 - 15.0 * m + 6.0 * m * m) < f:
            lo = m
        else:
            hi = m
    return 0.5 * (lo + hi)


def quintic(p0: float, v0: float, a0: float, p1: float, v1: float, a1: float, d: float) -> _Coeffs:
    """Coefficients c0..c5 of p(tau) = sum c_i tau^i on [0, d] meeting both boundary states."""
    d2 = d * d
    d3 = d2 * d
    dp = p1 - p0
    c3 = (20.0 * dp - (8.0 * v1 + 12.0 * v0) * d - (3.0 * a0 - a1) * d2) / (2.0 * d3)
    c4 = (-30.0 * dp + (14.0 * v1 + 16.0 * v0) * d + (3.0 * a0 - 2.0 * a1) * d2) / (2.0 * d3 * d)
    c5 = (12.0 * dp - 6.0 * (v1 + v0) * d + (a1 - a0) * d2) / (2.0 * d3 * d2)
    return (p0, v0, 0.5 * a0, c3, c4, c5)


def _eval(c: _Coeffs, t: float) -> tuple[float, float, float]:
    c0, c1, c2, c3, c4, c5 = c
    p = c0 + t * (c1 + t * (c2 + t * (c3 + t * (c4 + t * c5))))
    v = c1 + t * (2.0 * c2 + t * (3.0 * c3 + t * (4.0 * c4 + t * 5.0 * c5)))
    a = 2.0 * c2 + t * (6.0 * c3 + t * (12.0 * c4 + t * 20.0 * c5))
    return p, v, a


def _crossing(c: _Coeffs, d: float, level: float) -> float | None:
    """First tau in [0, d] where the (monotone) polynomial crosses `level`, None if it does not."""
    f0 = _eval(c, 0.0)[0] - level
    f1 = _eval(c, d)[0] - level
    if f0 == 0.0:
        return 0.0
    if (f0 > 0.0) == (f1 > 0.0):
        return None
    lo, hi = 0.0, d
    for _ in range(60):
        m = 0.5 * (lo + hi)
        fm = _eval(c, m)[0] - level
        if (fm > 0.0) == (f0 > 0.0):
            lo = m
        else:
            hi = m
    return 0.5 * (lo + hi)


_FLOOR_SAMPLES = 12
_FLOOR_TOL_M = 1e-4  # [m] how far below the landing height a descent may dip (numerics)


def _floor_ok(c: _Coeffs, d: float, floor: float) -> bool:
    """Whether the segment stays at or above `floor` on [0, d] (sampled)."""
    lo = floor - _FLOOR_TOL_M
    return all(_eval(c, d * k / _FLOOR_SAMPLES)[0] >= lo for k in range(1, _FLOOR_SAMPLES))


def _settle_s(
    z: float, v: float, a: float, z_end: float, floor: float, d_max: float, d_min: float
) -> float:
    """The longest of d_max, d_max/2, ... (not below d_min) over which the quintic from (z, v, a)
    to rest at `z_end` stays above `floor`: a foot moving down fast needs a short, firm stop."""
    d = max(d_max, d_min)
    while d > d_min and not _floor_ok(quintic(z, v, a, z_end, 0.0, 0.0, d), d, floor):
        d = max(0.5 * d, d_min)
    return d


def _pose(p: Sequence[float], name: str) -> tuple[float, float, float, float]:
    if len(p) != 4:
        raise ValueError(f"{name} must be (x, y, z, yaw), got {p!r}")
    v = tuple(float(x) for x in p)
    if not all(math.isfinite(x) for x in v):
        raise ValueError(f"{name} must be finite, got {p!r}")
    return v  # type: ignore[return-value]


class SwingTrajectory:
    """One swing, from lift-off (t = 0) to touchdown (t = `touchdown_s`).

    `sample(t)` writes into and returns the preallocated `pos` (4,) and `vel` (4,) (and `acc`):
    copy them if you keep them across calls.
    """

    def __init__(self, cfg: SwingConfig | None = None):
        self.cfg = cfg or SwingConfig()
        self.pos = np.zeros(4)
        self.vel = np.zeros(4)
        self.acc = np.zeros(4)
        self.target = np.zeros(4)  # (x, y, z, yaw) landing pose (yaw unwrapped near lift-off)
        self.active = False
        self.n_retargets = 0
        self._T = 0.0  # planned touchdown [s]
        self._t_end = 0.0  # end of the plan (= _T unless a retarget came too late)
        self._z0 = 0.0
        self._z_pass = -math.inf  # ground the swing passes beside (stance sole height)
        self._t_r = 0.0  # nominal end of the rise
        self._t_d = 0.0  # nominal start of the descent
        # horizontal: one quintic per axis (x, y, yaw) on [h_t0, h_t0 + h_d]
        self._h_t0 = 0.0
        self._h_d = 1.0
        self._h_c: list[_Coeffs] = [(0.0,) * 6] * 3  # type: ignore[list-item]
        # vertical: up to three quintic segments
        self._v_t0: list[float] = [0.0]
        self._v_d: list[float] = [1.0]
        self._v_c: list[_Coeffs] = [(0.0,) * 6]  # type: ignore[list-item]

    # ------------------------------------------------------------------ info
    @property
    def touchdown_s(self) -> float:
        """Time of touchdown from lift-off [s] (end of the plan)."""
        return self._t_end

    @property
    def duration_s(self) -> float:
        """Planned swing duration [s] given to `start`."""
        return self._T

    @property
    def travel_window_s(self) -> tuple[float, float]:
        """(start, end) of the current horizontal travel [s from lift-off]."""
        return (self._h_t0, self._h_t0 + self._h_d)

    @property
    def apex_z(self) -> float:
        """Highest planned sole height [m]."""
        return max(max(c[0] for c in self._v_c), float(self.target[2]))

    def travel_window_for(
        self, duration_s: float, z0: float, z1: float, z_pass: float = -math.inf
    ) -> tuple[float, float]:
        """(start, end) of the horizontal travel [s from lift-off] that `start` plans for a swing of
        `duration_s` from height z0 to z1 past ground at `z_pass` (for footsteps not yet swinging)."""
        cfg = self.cfg
        T = float(duration_s)
        hi = max(z0, z1, z_pass)
        z_top = hi + cfg.clearance_m
        t_r = cfg.rise_fraction * T
        t_d = T - cfg.descend_fraction * T
        f_a = (cfg.edge_margin_m + hi - z0) / (z_top - z0)
        f_b = (cfg.clearance_m - cfg.edge_margin_m) / (z_top - z1)
        t_a = _min_jerk_inverse(f_a) * t_r if f_a < 1.0 else 0.0
        t_b = t_d + _min_jerk_inverse(f_b) * (T - t_d) if f_b < 1.0 else T
        return t_a, max(t_b, t_a + cfg.min_segment_s)

    def horizontal_acc(self, t0: float, dt: float, out: np.ndarray) -> np.ndarray:
        """Planned horizontal acceleration (x, y) [m/s^2] at t0 + j dt [s from lift-off] into
        `out` (m, 2) (zero outside the travel and after touchdown); returns `out`."""
        m = out.shape[0]
        out[:] = 0.0
        if not self.active or m == 0:
            return out
        h_t0, h_d = self._h_t0, self._h_d
        t_stop = min(h_t0 + h_d, self._t_end)
        j0 = max(0, math.ceil((h_t0 - t0) / dt - 1e-9))
        j1 = min(m, math.floor((t_stop - t0) / dt + 1e-9) + 1)
        if j1 <= j0:
            return out
        tau = np.arange(j0, j1, dtype=float)
        tau *= dt
        tau += t0 - h_t0
        for i in range(2):
            _, _, c2, c3, c4, c5 = self._h_c[i]
            col = out[j0:j1, i]
            col[:] = 20.0 * c5
            col *= tau
            col += 12.0 * c4
            col *= tau
            col += 6.0 * c3
            col *= tau
            col += 2.0 * c2
        return out

    def peak_horizontal_acc(
        self, t_from: float, yaw: float, samples: int = 16
    ) -> tuple[float, float]:
        """Largest |acceleration| [m/s^2] of the planned horizontal travel from `t_from` on, along
        and across the heading `yaw` (sampled; for the retarget's timing check, not per tick)."""
        t0 = max(t_from, self._h_t0) - self._h_t0
        t1 = self._h_d
        if t1 <= t0:
            return 0.0, 0.0
        c, s = math.cos(yaw), math.sin(yaw)
        best_a = best_c = 0.0
        for i in range(samples + 1):
            tau = t0 + (t1 - t0) * i / samples
            ax = _eval(self._h_c[0], tau)[2]
            ay = _eval(self._h_c[1], tau)[2]
            best_a = max(best_a, abs(c * ax + s * ay))
            best_c = max(best_c, abs(-s * ax + c * ay))
        return best_a, best_c

    def copy_from(self, other: SwingTrajectory) -> None:
        """Become a copy of `other` (to try a replan without touching the live trajectory)."""
        self.cfg = other.cfg
        self.pos[:], self.vel[:], self.acc[:] = other.pos, other.vel, other.acc
        self.target[:] = other.target
        self.active, self.n_retargets = other.active, other.n_retargets
        self._T, self._t_end, self._z0 = other._T, other._t_end, other._z0
        self._z_pass = other._z_pass
        self._t_r, self._t_d = other._t_r, other._t_d
        self._h_t0, self._h_d, self._h_c = other._h_t0, other._h_d, list(other._h_c)
        self._v_t0, self._v_d, self._v_c = list(other._v_t0), list(other._v_d), list(other._v_c)

    def remaining_s(self, t: float) -> float:
        """Swing time left at t [s] (for the SDB's retarget check)."""
        return max(self._t_end - t, 0.0)

    # ------------------------------------------------------------------ planning
    def start(
        self,
        p0: Sequence[float],
        p1: Sequence[float],
        duration_s: float,
        z_pass: float = -math.inf,
    ) -> None:
        """Plan a swing from lift-off pose p0 to landing pose p1 over `duration_s` [s], passing
        beside ground at height `z_pass` [m] (the stance sole; -inf: none)."""
        cfg = self.cfg
        a = _pose(p0, "p0")
        b = _pose(p1, "p1")
        T = float(duration_s)
        if not (math.isfinite(T) and T >= 2.0 * cfg.min_segment_s):
            raise ValueError(
                f"duration_s must be finite and >= {2 * cfg.min_segment_s} s, got {duration_s!r}"
            )
        self._T = self._t_end = T
        self._z0 = z0 = a[2]
        z1 = b[2]
        self._z_pass = float(z_pass) if math.isfinite(z_pass) else -math.inf
        hi = max(z0, z1, self._z_pass)
        z_top = hi + cfg.clearance_m
        level = hi + cfg.edge_margin_m
        self._t_r = t_r = cfg.rise_fraction * T
        self._t_d = t_d = T - cfg.descend_fraction * T
        rise = quintic(z0, 0.0, 0.0, z_top, 0.0, 0.0, t_r)
        hold = (z_top, 0.0, 0.0, 0.0, 0.0, 0.0)
        vt = -cfg.touchdown_speed_mps
        fall = quintic(z_top, 0.0, 0.0, z1, vt, 0.0, T - t_d)
        self._v_t0 = [0.0, t_r, t_d]
        self._v_d = [t_r, max(t_d - t_r, 0.0), T - t_d]
        self._v_c = [rise, hold, fall]
        ta = _crossing(rise, t_r, level)
        tb = _crossing(fall, T - t_d, level)
        t_a = ta if ta is not None else 0.0
        t_b = t_d + tb if tb is not None else T
        yaw1 = a[3] + wrap_angle(b[3] - a[3])
        self.target[:] = (b[0], b[1], z1, yaw1)
        self._h_t0 = t_a
        self._h_d = max(t_b - t_a, cfg.min_segment_s)
        self._h_c = [
            quintic(a[k], 0.0, 0.0, (b[0], b[1], yaw1)[i], 0.0, 0.0, self._h_d)
            for i, k in enumerate((0, 1, 3))
        ]
        self.active = True
        self.n_retargets = 0

    def retarget(
        self, new_p1: Sequence[float], t_now: float, duration_s: float | None = None
    ) -> None:
        """Replan from the state at `t_now` [s from lift-off] to land on `new_p1` at touchdown;
        `duration_s` (>= the planned one) moves the touchdown later (the descent moves with it)."""
        if not self.active:
            raise ValueError("retarget before start")
        cfg = self.cfg
        b = _pose(new_p1, "new_p1")
        t_now = float(t_now)
        if not math.isfinite(t_now):
            raise ValueError("t_now must be finite")
        t_s = max(t_now, self._v_t0[0])
        # state now
        self._state(t_s)
        if duration_s is not None:
            ext = float(duration_s) - self._T
            if not (math.isfinite(ext) and ext >= 0.0):
                raise ValueError(
                    f"duration_s must be >= the planned {self._T} s, got {duration_s!r}"
                )
            if ext > 0.0:
                self._T += ext
                if t_s < self._t_d:
                    self._t_d += ext
        px, py, z, yaw = self.pos
        vx, vy, vz, vyaw = self.vel
        ax, ay, az, ayaw = self.acc
        T = self._T
        ms = cfg.min_segment_s
        R = T - t_s
        z1 = b[2]
        hi = max(self._z0, z1, self._z_pass)
        z_top = hi + cfg.clearance_m
        level = hi + cfg.edge_margin_m
        t_end = T
        vt = -cfg.touchdown_speed_mps
        if R < 2.0 * ms:  # too late for a proper descent: one segment, possibly past T
            d = max(R, ms)
            t_end = t_s + d
            v_t0, v_d, v_c = [t_s], [d], [quintic(z, vz, az, z1, vt, 0.0, d)]
        elif t_s < self._t_d:  # before the descent: (rise to) apex, hold, descend
            z_apex = max(z_top, z)
            t_D = min(max(self._t_d, t_s + ms), T - ms)
            t_A = max(self._t_r, t_s + ms) if t_s < self._t_r else t_D
            t_A = min(t_A, t_D)
            v_t0 = [t_s, t_A, t_D]
            v_d = [t_A - t_s, t_D - t_A, T - t_D]
            v_c = [
                quintic(z, vz, az, z_apex, 0.0, 0.0, t_A - t_s),
                (z_apex, 0.0, 0.0, 0.0, 0.0, 0.0),
                quintic(z_apex, 0.0, 0.0, z1, vt, 0.0, T - t_D),
            ]
        else:
            # descending: the edge that matters now is the new target's own (the foot is past the
            # stance sole); a lengthened swing must not carry the foot's downward speed into the
            # ground (a quintic over the longer time dips below the landing and lifts the robot)
            level = z1 + cfg.edge_margin_m
            direct = quintic(z, vz, az, z1, vt, 0.0, R) if z >= level else None
            if direct is not None and _floor_ok(direct, R, z1):
                v_t0, v_d, v_c = [t_s], [R], [direct]
            else:
                # above the edge level: slow down onto it, then land from rest; below it (the
                # target moved up late): rise again, then land
                z_via, floor, d_max = (
                    (level, z1, R - ms) if direct is not None else (z_top, min(z, z1), 0.5 * R)
                )
                h = _settle_s(z, vz, az, z_via, floor, d_max, ms)
                v_t0 = [t_s, t_s + h]
                v_d = [h, R - h]
                v_c = [
                    quintic(z, vz, az, z_via, 0.0, 0.0, h),
                    quintic(z_via, 0.0, 0.0, z1, vt, 0.0, R - h),
                ]
        # horizontal: starts now if already travelling, else when the new rise passes the edge level
        if t_s > self._h_t0 or vx != 0.0 or vy != 0.0 or vyaw != 0.0:
            h_t0 = t_s
            x0 = ((px, vx, ax), (py, vy, ay), (yaw, vyaw, ayaw))
        else:
            h_t0 = t_s
            if z < level:
                tc = _crossing(v_c[0], v_d[0], level)
                if tc is not None:
                    h_t0 = t_s + tc
            x0 = ((px, 0.0, 0.0), (py, 0.0, 0.0), (yaw, 0.0, 0.0))
        tb = _crossing(v_c[-1], v_d[-1], level)
        t_b = v_t0[-1] + tb if tb is not None and v_c[-1][0] >= level else t_end
        t_b = max(t_b, h_t0 + ms)
        t_end = max(t_end, t_b)
        yaw1 = yaw + wrap_angle(b[3] - yaw)
        goal = (b[0], b[1], yaw1)
        h_d = t_b - h_t0
        self._h_t0 = h_t0
        self._h_d = h_d
        self._h_c = [
            quintic(x0[i][0], x0[i][1], x0[i][2], goal[i], 0.0, 0.0, h_d) for i in range(3)
        ]
        self._v_t0, self._v_d, self._v_c = v_t0, v_d, v_c
        self._t_end = t_end
        self.target[:] = (b[0], b[1], z1, yaw1)
        self.n_retargets += 1

    # ------------------------------------------------------------------ sampling
    def _state(self, t: float) -> None:
        tau = t - self._h_t0
        if tau < 0.0:
            tau = 0.0
        elif tau > self._h_d:
            tau = self._h_d
        pos, vel, acc = self.pos, self.vel, self.acc
        for i, k in ((0, 0), (1, 1), (2, 3)):
            p, v, a = _eval(self._h_c[i], tau)
            pos[k] = p
            vel[k] = v
            acc[k] = a
        v_t0 = self._v_t0
        j = len(v_t0) - 1
        while j > 0 and t < v_t0[j]:
            j -= 1
        tau = t - v_t0[j]
        if tau < 0.0:
            tau = 0.0
        elif tau > self._v_d[j]:
            tau = self._v_d[j]
        p, v, a = _eval(self._v_c[j], tau)
        pos[2] = p
        vel[2] = v
        acc[2] = a
        if t >= self._t_end:  # landed: exactly on target, at rest
            pos[:] = self.target
            vel[:] = 0.0
            acc[:] = 0.0

    def sample(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """Pose (4,) and velocity (4,) at t [s from lift-off], written into `pos` and `vel`."""
        self._state(t)
        return self.pos, self.vel
