"""Step Data Buffer (paper §VI-A): the current and future footsteps, rewritable even mid-swing.

The SDB holds the two current foot poses, which foot is swinging (if any) and a fixed-capacity queue
of future footsteps. Index 0 is the landing target of the swing in progress (single support) or the
next step (double support / standing). A step is a double support (weight onto the stance foot, the
foot opposite to the footstep's side) followed by a single support (the footstep's foot swings to it).

Writes are all-or-nothing: every rule is checked (finite numbers, alternating sides, the 0.5 m bound of
paper §VII-B, reach in the previous footstep's frame, sole overlap, mid-swing retarget limits,
durations, capacity) and a refused write leaves the buffer untouched and says which footstep broke
which rule. Reads never allocate arrays: `steps`, `peek` and `stance_pose` are views of preallocated
storage.

Footstep rows have the columns `F_SIDE, F_X, F_Y, F_Z, F_YAW, F_T_SINGLE, F_T_DOUBLE`; poses are
`(x, y, z, yaw)` [m, rad], world frame.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np

from robot import SOLE_LENGTH_M, SOLE_WIDTH_M
from robot.geometry import wrap_angle
from robot.side import LEFT, NO_SIDE, RIGHT, SIDE_NAMES

# footstep row columns
F_SIDE, F_X, F_Y, F_Z, F_YAW, F_T_SINGLE, F_T_DOUBLE = range(7)
FOOTSTEP_COLS = 7
# pose columns
P_X, P_Y, P_Z, P_YAW = range(4)


def parse_side(value: int | str) -> int:
    """`LEFT`/`RIGHT` from 0/1 or "left"/"right" (also "l"/"r", any case); ValueError otherwise."""
    if isinstance(value, str):
        v = value.strip().lower()
        if v in ("left", "l"):
            return LEFT
        if v in ("right", "r"):
            return RIGHT
        raise ValueError(f"unknown side {value!r} (expected 'left' or 'right')")
    if isinstance(value, bool):
        raise ValueError(f"unknown side {value!r}")
    if isinstance(value, int | np.integer | float | np.floating) and value in (LEFT, RIGHT):
        return int(value)
    raise ValueError(f"unknown side {value!r} (expected 0=left or 1=right)")


def side_name(side: int) -> str:
    """ "left" or "right"."""
    return SIDE_NAMES[side]


def opposite(side: int) -> int:
    """The other foot."""
    return 1 - side


class Footstep(NamedTuple):
    """One footstep: where the `side` foot lands and the timing of the step that puts it there."""

    side: int  # LEFT or RIGHT
    x: float  # [m] sole centre, world
    y: float  # [m]
    z: float  # [m] sole bottom height
    yaw: float  # [rad]
    t_single_s: float  # [s] single support (the swing onto this footstep)
    t_double_s: float  # [s] double support before it (weight onto the stance foot)


class SwingState(NamedTuple):
    """What the controller knows about the swing in progress, for the mid-swing retarget check."""

    xy: tuple[float, float]  # [m] the swing foot's current horizontal position
    remaining_s: float  # [s] swing time left until the planned touchdown


@dataclass(frozen=True)
class SdbConfig:
    """Limits of the Step Data Buffer (paper §VI-A, §VII-B)."""

    capacity: int = 16  # footsteps the queue can hold
    max_step_from_previous_m: float = (
        0.5  # [m] horizontal distance to the previous footstep (§VII-B)
    )
    # reach, in the frame of the previous footstep of the sequence (index 0: the current stance foot)
    reach_dx_min_m: float = -0.25  # [m] along the previous footstep's heading
    reach_dx_max_m: float = 0.45  # [m]
    reach_lateral_min_m: float = 0.07  # [m] toward the footstep's own side (0.10 = narrow path)
    reach_lateral_max_m: float = 0.40  # [m]
    reach_dyaw_max_rad: float = 0.45  # [rad]
    reach_dz_max_m: float = 0.20  # [m]
    sole_length_m: float = SOLE_LENGTH_M  # [m]
    sole_width_m: float = SOLE_WIDTH_M  # [m]
    overlap_clearance_m: float = 0.01  # [m] min gap between consecutive footprints
    min_retarget_time_s: float = 0.08  # [s] no landing change with less swing time left
    max_swing_speed_mps: float = 3.0  # [m/s] distance to the new target / remaining swing time
    retarget_tolerance_m: float = 0.002  # [m] smaller index-0 changes keep the current target
    retarget_tolerance_rad: float = 0.01  # [rad]
    t_single_min_s: float = 0.2  # [s]
    t_single_max_s: float = 2.0  # [s]
    t_double_min_s: float = 0.02  # [s]
    t_double_max_s: float = 2.0  # [s]
    history_length: int = 256  # write records kept for the flight recorder

    def __post_init__(self) -> None:
        if self.capacity < 2:
            raise ValueError("capacity must be >= 2 (preview control needs two footsteps ahead)")
        if self.history_length < 1:
            raise ValueError("history_length must be >= 1")
        if not (self.reach_dx_min_m < self.reach_dx_max_m):
            raise ValueError("reach_dx_min_m must be < reach_dx_max_m")
        if not (0.0 <= self.reach_lateral_min_m < self.reach_lateral_max_m):
            raise ValueError("need 0 <= reach_lateral_min_m < reach_lateral_max_m")
        if not (0.0 < self.t_single_min_s <= self.t_single_max_s):
            raise ValueError("need 0 < t_single_min_s <= t_single_max_s")
        if not (0.0 < self.t_double_min_s <= self.t_double_max_s):
            raise ValueError("need 0 < t_double_min_s <= t_double_max_s")


@dataclass(frozen=True)
class WriteResult:
    """Outcome of `StepDataBuffer.write`. On refusal `index` and `rule` name the offence."""

    ok: bool
    reason: str  # "" when ok
    index: int = -1  # queue index of the offending footstep, -1 if none / not about one footstep
    rule: str = ""  # short rule name: "finite", "side", "distance", "reach", "overlap", ...
    index0_changed: bool = False  # the (landing) target at index 0 changed
    version: int = 0  # buffer version after the call


@dataclass(frozen=True)
class WriteRecord:
    """One write, for the flight recorder."""

    t_s: float  # [s] `now_s` given to the write
    source: str
    ok: bool
    reason: str
    n_steps: int  # footsteps in the queue after the write
    index0_changed: bool
    midswing: bool  # written during single support
    version: int


class _Refusal(Exception):
    def __init__(self, index: int, rule: str, reason: str):
        super().__init__(reason)
        self.index, self.rule, self.reason = index, rule, reason


def sole_gap_m(a: Sequence[float], b: Sequence[float], length: float, width: float) -> float:
    """Planar gap between two sole rectangles centred at (x, y) with heading yaw (a[0], a[1], a[2]).

    Separating-axis test over the four edge normals: positive = separated by at least that much,
    negative or zero = overlapping or touching [m].
    """
    best = -math.inf
    hx, hy = length / 2.0, width / 2.0
    dx, dy = b[0] - a[0], b[1] - a[1]
    ca, sa = math.cos(a[2]), math.sin(a[2])
    cb, sb = math.cos(b[2]), math.sin(b[2])
    for ux, uy in ((ca, sa), (-sa, ca), (cb, sb), (-sb, cb)):
        # projection half-extents of each rectangle on axis u
        ra = hx * abs(ca * ux + sa * uy) + hy * abs(-sa * ux + ca * uy)
        rb = hx * abs(cb * ux + sb * uy) + hy * abs(-sb * ux + cb * uy)
        gap = abs(dx * ux + dy * uy) - ra - rb
        best = max(best, gap)
    return best


def _as_rows(steps: Any, where0: int) -> np.ndarray:
    """Footsteps (Footstep / 7-sequences with side int or str / (n, 7) array) as an (n, 7) array."""
    if isinstance(steps, np.ndarray):
        arr = np.asarray(steps, dtype=float)
        if arr.ndim != 2 or arr.shape[1] != FOOTSTEP_COLS:
            if arr.size == 0:
                return np.zeros((0, FOOTSTEP_COLS))
            raise _Refusal(-1, "format", f"expected an (n, {FOOTSTEP_COLS}) array, got {arr.shape}")
        for i in range(arr.shape[0]):
            s = arr[i, F_SIDE]
            if s not in (LEFT, RIGHT):
                raise _Refusal(
                    where0 + i, "side", f"footstep {where0 + i}: side {s!r} is neither 0 nor 1"
                )
        return arr.copy()
    rows = list(steps) if not isinstance(steps, list) else steps
    arr = np.empty((len(rows), FOOTSTEP_COLS))
    for i, r in enumerate(rows):
        idx = where0 + i
        try:
            vals = tuple(r)
        except TypeError:
            raise _Refusal(idx, "format", f"footstep {idx}: not a footstep: {r!r}") from None
        if len(vals) != FOOTSTEP_COLS:
            raise _Refusal(
                idx, "format", f"footstep {idx}: expected {FOOTSTEP_COLS} fields, got {len(vals)}"
            )
        try:
            arr[i, F_SIDE] = parse_side(vals[0])
        except ValueError as e:
            raise _Refusal(idx, "side", f"footstep {idx}: {e}") from None
        for c in range(1, FOOTSTEP_COLS):
            v = vals[c]
            if isinstance(v, bool) or not isinstance(v, int | float | np.integer | np.floating):
                raise _Refusal(
                    idx,
                    "format",
                    f"footstep {idx}: field {Footstep._fields[c]} is not a number: {v!r}",
                )
            arr[i, c] = float(v)
    return arr


class StepDataBuffer:
    """Current foot poses, swing state and the queue of future footsteps (paper §VI-A).

    `left_pose`, `right_pose`: (x, y, z, yaw) of the feet now [m, rad].
    """

    def __init__(self, cfg: SdbConfig, left_pose: Sequence[float], right_pose: Sequence[float]):
        self.cfg = cfg
        self._steps = np.zeros((cfg.capacity, FOOTSTEP_COLS))
        self._poses = np.zeros((2, 4))
        for side, pose in ((LEFT, left_pose), (RIGHT, right_pose)):
            p = np.asarray(pose, dtype=float)
            if p.shape != (4,) or not np.all(np.isfinite(p)):
                raise ValueError(
                    f"{side_name(side)}_pose must be 4 finite numbers (x, y, z, yaw), got {pose!r}"
                )
            self._poses[side] = p
        self._n = 0
        self._swing_side = NO_SIDE
        self._t_single_planned = math.nan
        self._last_landed = NO_SIDE
        self._required_first = NO_SIDE
        self._version = 0
        self.history: deque[WriteRecord] = deque(maxlen=cfg.history_length)
        self.n_writes_ok = 0
        self.n_writes_refused = 0
        self.n_midswing_retargets = (
            0  # accepted writes that moved the landing target during a swing
        )
        self._poses_ro = self._poses.view()
        self._poses_ro.flags.writeable = False
        self._steps_ro = self._steps.view()
        self._steps_ro.flags.writeable = False

    # ------------------------------------------------------------------ reads (no array allocation)
    @property
    def n_steps(self) -> int:
        """Footsteps in the queue."""
        return self._n

    @property
    def steps(self) -> np.ndarray:
        """Read-only (n_steps, 7) view of the queue (columns F_*)."""
        return self._steps_ro[: self._n]

    @property
    def buffer(self) -> np.ndarray:
        """Read-only (capacity, 7) view of the whole storage; rows >= n_steps are stale."""
        return self._steps_ro

    @property
    def poses(self) -> np.ndarray:
        """Read-only (2, 4) view of the current foot poses, row LEFT / RIGHT."""
        return self._poses_ro

    @property
    def swing_side(self) -> int:
        """The swinging foot (LEFT / RIGHT) or NO_SIDE."""
        return self._swing_side

    @property
    def in_single_support(self) -> bool:
        return self._swing_side != NO_SIDE

    @property
    def last_landed_side(self) -> int:
        """The foot of the latest touchdown, NO_SIDE before the first one."""
        return self._last_landed

    @property
    def required_first_side(self) -> int:
        """The side index 0 must have (swing foot, or the foot after the last touchdown) or NO_SIDE."""
        if self._swing_side != NO_SIDE:
            return self._swing_side
        return self._required_first

    @property
    def version(self) -> int:
        """Increments on every accepted write and every touchdown."""
        return self._version

    def peek(self, i: int) -> np.ndarray:
        """Read-only (7,) view of footstep i (IndexError beyond n_steps)."""
        if not 0 <= i < self._n:
            raise IndexError(f"footstep {i} not in queue of {self._n}")
        return self._steps_ro[i]

    def footstep(self, i: int) -> Footstep:
        """Footstep i as a `Footstep` (allocates; not for the tick)."""
        r = self.peek(i)
        return Footstep(int(r[F_SIDE]), *(float(v) for v in r[1:]))

    def stance_pose(self, side: int) -> np.ndarray:
        """Read-only (4,) view of the current pose of foot `side`."""
        return self._poses_ro[side]

    def final_pose(self, side: int) -> np.ndarray:
        """Where foot `side` ends up after the queue: its last queued footstep or its current pose."""
        for i in range(self._n - 1, -1, -1):
            if int(self._steps[i, F_SIDE]) == side:
                return self._steps_ro[i, F_X : F_YAW + 1]
        return self._poses_ro[side]

    # ------------------------------------------------------------------ gait events
    def begin_swing(self, side: int) -> None:
        """Lift-off of foot `side` onto footstep 0 (called by the gait)."""
        side = parse_side(side)
        if self._swing_side != NO_SIDE:
            raise ValueError(
                f"begin_swing({side_name(side)}): {side_name(self._swing_side)} is already swinging"
            )
        if self._n == 0:
            raise ValueError(f"begin_swing({side_name(side)}): no footstep queued")
        if int(self._steps[0, F_SIDE]) != side:
            raise ValueError(
                f"begin_swing({side_name(side)}): footstep 0 is for the {side_name(int(self._steps[0, F_SIDE]))} foot"
            )
        self._swing_side = side
        self._t_single_planned = float(self._steps[0, F_T_SINGLE])

    def extend_swing(self, t_single_s: float, *, source: str, now_s: float) -> WriteResult:
        """Balance control lengthens the swing in progress (paper §VI-A: the SDB may be changed by
        the planner or the balancing controller): footstep 0's single support becomes
        `t_single_s` (>= its current value, <= `t_single_max_s`). Logged like a write; a refused
        change leaves the buffer untouched. Later writes of footstep 0 with the swing's original
        timing keep the extension."""
        t = float(t_single_s)
        reason = ""
        if self._swing_side == NO_SIDE or self._n == 0:
            reason = "no swing in progress"
        elif not math.isfinite(t):
            reason = f"t_single_s is not finite ({t})"
        elif t < self._steps[0, F_T_SINGLE] - 1e-9:
            reason = (
                f"t_single_s={t:.3f} shorter than the swing's {self._steps[0, F_T_SINGLE]:.3f} s"
            )
        elif t > self.cfg.t_single_max_s + 1e-12:
            reason = f"t_single_s={t:.3f} above t_single_max_s={self.cfg.t_single_max_s} s"
        ok = not reason
        if ok:
            self._steps[0, F_T_SINGLE] = t
            self._version += 1
            self.n_writes_ok += 1
        else:
            self.n_writes_refused += 1
        self.history.append(
            WriteRecord(float(now_s), source, ok, reason, self._n, False, True, self._version)
        )
        return WriteResult(
            ok, reason, -1 if ok else 0, "" if ok else "timing", False, self._version
        )

    def touchdown(self, side: int, measured_pose: Sequence[float] | None = None) -> None:
        """Touchdown of the swinging foot: pops footstep 0, the foot's pose becomes `measured_pose`.

        `measured_pose` (x, y, z, yaw) defaults to footstep 0 itself.
        """
        side = parse_side(side)
        if self._swing_side != side:
            raise ValueError(f"touchdown({side_name(side)}): that foot is not swinging")
        if measured_pose is None:
            self._poses[side] = self._steps[0, F_X : F_YAW + 1]
        else:
            if len(measured_pose) != 4:
                raise ValueError("measured_pose must be (x, y, z, yaw)")
            for k in range(4):
                v = float(measured_pose[k])
                if not math.isfinite(v):
                    raise ValueError(f"measured_pose has a non-finite value: {measured_pose!r}")
            for k in range(4):
                self._poses[side, k] = float(measured_pose[k])
        n = self._n
        if n > 1:
            self._steps[: n - 1] = self._steps[1:n]
        self._n = n - 1
        self._swing_side = NO_SIDE
        self._last_landed = side
        self._required_first = opposite(side)
        self._version += 1

    def mark_standing(self) -> None:
        """The robot stands still: the next step may start with either foot."""
        if self._swing_side == NO_SIDE:
            self._required_first = NO_SIDE

    def set_pose(self, side: int, pose: Sequence[float]) -> None:
        """Overwrite a foot pose not swinging (e.g. from the estimator while standing)."""
        side = parse_side(side)
        if side == self._swing_side:
            raise ValueError(f"set_pose({side_name(side)}): that foot is swinging")
        p = [float(v) for v in pose]
        if len(p) != 4 or not all(math.isfinite(v) for v in p):
            raise ValueError("pose must be 4 finite numbers")
        self._poses[side] = p

    # ------------------------------------------------------------------ writes
    def write(
        self,
        steps: Iterable[Any] | np.ndarray,
        *,
        source: str,
        now_s: float,
        swing_state: SwingState | tuple[Sequence[float], float] | None = None,
        from_index: int = 0,
    ) -> WriteResult:
        """Replace the queue from `from_index` on with `steps`, all-or-nothing.

        `from_index` = 1 keeps the current footstep 0 (e.g. the landing target of the swing) and
        replaces only the later ones. In single support, replacing footstep 0 with a different
        landing target needs `swing_state` (the swing foot's xy now, remaining swing time) for the
        retarget limits.
        """
        midswing = self._swing_side != NO_SIDE
        try:
            new_rows, changed = self._validate(steps, from_index, swing_state)
        except _Refusal as r:
            self.n_writes_refused += 1
            self.history.append(
                WriteRecord(
                    float(now_s), source, False, r.reason, self._n, False, midswing, self._version
                )
            )
            return WriteResult(False, r.reason, r.index, r.rule, False, self._version)
        n_new = from_index + new_rows.shape[0]
        self._steps[from_index:n_new] = new_rows
        self._n = n_new
        self._version += 1
        self.n_writes_ok += 1
        if changed and midswing:
            self.n_midswing_retargets += 1
        self.history.append(
            WriteRecord(float(now_s), source, True, "", n_new, changed, midswing, self._version)
        )
        return WriteResult(True, "", -1, "", changed, self._version)

    def _validate(self, steps: Any, k0: int, swing_state: Any) -> tuple[np.ndarray, bool]:
        """The rows to store from index k0 and whether index 0 changes; raises _Refusal."""
        cfg = self.cfg
        if isinstance(k0, bool) or not isinstance(k0, int) or k0 < 0:
            raise _Refusal(-1, "from_index", f"from_index must be an integer >= 0, got {k0!r}")
        if k0 > self._n:
            raise _Refusal(
                -1, "from_index", f"from_index={k0} but only {self._n} footsteps are queued"
            )
        rows = _as_rows(steps, k0)
        n_new = rows.shape[0]
        if k0 + n_new > cfg.capacity:
            raise _Refusal(
                cfg.capacity,
                "capacity",
                f"too many footsteps: {k0 + n_new} > capacity {cfg.capacity}",
            )
        midswing = self._swing_side != NO_SIDE
        if midswing and k0 == 0 and n_new == 0:
            raise _Refusal(
                0, "swing", "footstep 0: the swing in progress needs a landing target (got none)"
            )
        # finite numbers and durations
        for i in range(n_new):
            idx = k0 + i
            r = rows[i]
            for c in range(1, FOOTSTEP_COLS):
                if not math.isfinite(r[c]):
                    raise _Refusal(
                        idx,
                        "finite",
                        f"footstep {idx}: {Footstep._fields[c]} is not finite ({r[c]})",
                    )
            if not cfg.t_single_min_s - 1e-12 <= r[F_T_SINGLE] <= cfg.t_single_max_s + 1e-12:
                raise _Refusal(
                    idx,
                    "duration",
                    f"footstep {idx}: t_single_s={r[F_T_SINGLE]:.3f} outside "
                    f"[{cfg.t_single_min_s}, {cfg.t_single_max_s}] s",
                )
            if not cfg.t_double_min_s - 1e-12 <= r[F_T_DOUBLE] <= cfg.t_double_max_s + 1e-12:
                raise _Refusal(
                    idx,
                    "duration",
                    f"footstep {idx}: t_double_s={r[F_T_DOUBLE]:.3f} outside "
                    f"[{cfg.t_double_min_s}, {cfg.t_double_max_s}] s",
                )
        # index 0 during a swing: same side, same swing timing, retarget limits
        changed = False
        if k0 == 0 and n_new > 0:
            r0 = rows[0]
            if midswing:
                if int(r0[F_SIDE]) != self._swing_side:
                    raise _Refusal(
                        0,
                        "side",
                        f"footstep 0: the {side_name(self._swing_side)} foot is swinging, "
                        f"footstep 0 must be {side_name(self._swing_side)} (got {side_name(int(r0[F_SIDE]))})",
                    )
                cur = self._steps[0]
                if abs(r0[F_T_SINGLE] - self._t_single_planned) <= 1e-6:
                    rows[0, F_T_SINGLE] = cur[F_T_SINGLE]  # the original timing: keep an extension
                if abs(rows[0, F_T_SINGLE] - cur[F_T_SINGLE]) > 1e-6:
                    raise _Refusal(
                        0,
                        "timing",
                        f"footstep 0: the swing in progress has t_single_s={cur[F_T_SINGLE]:.3f}; a mid-swing "
                        f"write may not change it (got {r0[F_T_SINGLE]:.3f})",
                    )
                moved = (
                    math.hypot(r0[F_X] - cur[F_X], r0[F_Y] - cur[F_Y]) > cfg.retarget_tolerance_m
                    or abs(r0[F_Z] - cur[F_Z]) > cfg.retarget_tolerance_m
                    or abs(wrap_angle(r0[F_YAW] - cur[F_YAW])) > cfg.retarget_tolerance_rad
                )
                if moved:
                    self._check_retarget(r0, swing_state)
                    changed = True
                else:  # below tolerance: keep the current landing target (swing stays as it is)
                    rows[0, F_X : F_YAW + 1] = cur[F_X : F_YAW + 1]
                    rows[0, F_T_DOUBLE] = cur[F_T_DOUBLE]
            else:
                req = self._required_first
                if req != NO_SIDE and int(r0[F_SIDE]) != req:
                    raise _Refusal(
                        0,
                        "side",
                        f"footstep 0: the {side_name(self._last_landed)} foot landed last, the next step "
                        f"must be {side_name(req)} (got {side_name(int(r0[F_SIDE]))})",
                    )
                changed = self._n == 0 or bool(np.any(np.abs(r0 - self._steps[0]) > 1e-12))
        elif k0 == 0:
            changed = self._n > 0
        # the chain: alternation, distance, reach, overlap
        if k0 == 0:
            prev = None  # index 0's previous is the current pose of the opposite foot
        else:
            prev = self._steps[k0 - 1]
        for i in range(n_new):
            idx = k0 + i
            r = rows[i]
            side = int(r[F_SIDE])
            if prev is None:
                px, py, pz, pyaw = self._poses[opposite(side)]
                prev_name = f"the {side_name(opposite(side))} stance foot"
            else:
                if int(prev[F_SIDE]) == side:
                    raise _Refusal(
                        idx,
                        "side",
                        f"footstep {idx}: sides must alternate ({side_name(side)} after {side_name(side)})",
                    )
                px, py, pz, pyaw = prev[F_X], prev[F_Y], prev[F_Z], prev[F_YAW]
                prev_name = f"footstep {idx - 1}"
            self._check_pair(idx, r, (px, py, pz, pyaw), prev_name)
            prev = r
        return rows, changed

    def _check_pair(
        self, idx: int, r: np.ndarray, prev: tuple[float, float, float, float], prev_name: str
    ) -> None:
        cfg = self.cfg
        px, py, pz, pyaw = prev
        side = int(r[F_SIDE])
        ddx, ddy, ddz = r[F_X] - px, r[F_Y] - py, r[F_Z] - pz
        dist = math.hypot(ddx, ddy)  # height is bounded on its own (reach_dz_max_m)
        if dist > cfg.max_step_from_previous_m + 1e-9:
            raise _Refusal(
                idx,
                "distance",
                f"footstep {idx}: {dist:.3f} m from {prev_name} exceeds {cfg.max_step_from_previous_m} m",
            )
        c, s = math.cos(pyaw), math.sin(pyaw)
        dx = c * ddx + s * ddy
        dy = -s * ddx + c * ddy
        lateral = dy if side == LEFT else -dy
        dyaw = wrap_angle(r[F_YAW] - pyaw)
        eps = 1e-9
        if not cfg.reach_dx_min_m - eps <= dx <= cfg.reach_dx_max_m + eps:
            raise _Refusal(
                idx,
                "reach",
                f"footstep {idx}: {dx:+.3f} m ahead of {prev_name} outside "
                f"[{cfg.reach_dx_min_m}, {cfg.reach_dx_max_m}] m",
            )
        if not cfg.reach_lateral_min_m - eps <= lateral <= cfg.reach_lateral_max_m + eps:
            raise _Refusal(
                idx,
                "reach",
                f"footstep {idx}: {lateral:+.3f} m to the {side_name(side)} of {prev_name} outside "
                f"[{cfg.reach_lateral_min_m}, {cfg.reach_lateral_max_m}] m",
            )
        if abs(dyaw) > cfg.reach_dyaw_max_rad + eps:
            raise _Refusal(
                idx,
                "reach",
                f"footstep {idx}: yaw {dyaw:+.3f} rad from {prev_name} exceeds {cfg.reach_dyaw_max_rad} rad",
            )
        if abs(ddz) > cfg.reach_dz_max_m + eps:
            raise _Refusal(
                idx,
                "reach",
                f"footstep {idx}: height {ddz:+.3f} m from {prev_name} exceeds {cfg.reach_dz_max_m} m",
            )
        gap = sole_gap_m(
            (px, py, pyaw), (r[F_X], r[F_Y], r[F_YAW]), cfg.sole_length_m, cfg.sole_width_m
        )
        if gap < cfg.overlap_clearance_m - eps:
            raise _Refusal(
                idx,
                "overlap",
                f"footstep {idx}: footprint {'overlaps' if gap < 0 else 'is ' + format(gap, '.3f') + ' m from'} "
                f"{prev_name}'s (min gap {cfg.overlap_clearance_m} m)",
            )

    def _check_retarget(self, r0: np.ndarray, swing_state: Any) -> None:
        cfg = self.cfg
        if swing_state is None:
            raise _Refusal(
                0,
                "retarget",
                "footstep 0: changing the landing target mid-swing needs swing_state (swing foot xy, remaining s)",
            )
        try:
            xy, remaining = swing_state
            sx, sy = float(xy[0]), float(xy[1])
            remaining = float(remaining)
        except (TypeError, ValueError, IndexError):
            raise _Refusal(0, "retarget", f"footstep 0: bad swing_state {swing_state!r}") from None
        if not (math.isfinite(sx) and math.isfinite(sy) and math.isfinite(remaining)):
            raise _Refusal(0, "retarget", "footstep 0: swing_state is not finite")
        if remaining < cfg.min_retarget_time_s:
            raise _Refusal(
                0,
                "retarget",
                f"footstep 0: landing target may not change with {remaining:.3f} s left in the swing "
                f"(min {cfg.min_retarget_time_s} s)",
            )
        d = math.hypot(r0[F_X] - sx, r0[F_Y] - sy)
        speed = d / remaining
        if speed > cfg.max_swing_speed_mps + 1e-9:
            raise _Refusal(
                0,
                "retarget",
                f"footstep 0: new target {d:.3f} m from the swing foot in {remaining:.3f} s needs "
                f"{speed:.2f} m/s > {cfg.max_swing_speed_mps} m/s",
            )
