"""Walking state machine (paper §VI): standing -> double support <-> single support -> standing.

Phases and their durations come from the same timeline as the ZMP reference
(`ZmpReference.phase_duration`), so reference and gait never disagree:

- STANDING: both feet down, ZMP at the feet midpoint. Starts a step (DOUBLE, `from_standing`) as soon
  as the Step Data Buffer holds at least `min_steps_to_start` footsteps (preview control needs the
  next two, paper §VI-A).
- DOUBLE: weight transfer onto the stance foot; at its end the foot of footstep 0 lifts off
  (`sdb.begin_swing`), or, with no footstep left, the robot has stopped (STANDING,
  `sdb.mark_standing`).
- SINGLE: the swing. Touchdown when the swing time is over, or earlier once `early_touchdown_ratio`
  of it has passed and the swing sole's ankle F/T reads more than `touchdown_force_n`. The caller
  measures the landed pose and calls `touchdown` (which calls `sdb.touchdown`).

A fall flag from the world (`fall`) freezes the machine in `FALLEN`.
"""

from __future__ import annotations

from dataclasses import dataclass

from motion_pc.sdb import F_SIDE, StepDataBuffer
from motion_pc.zmp_reference import DOUBLE, SINGLE, STANDING, ZmpReference
from robot.side import NO_SIDE

FALLEN = 3
PHASE_NAMES = ("standing", "double", "single", "fallen")

# events returned by `Gait.tick`
NO_EVENT, LIFTOFF, TOUCHDOWN, STOPPED = 0, 1, 2, 3


@dataclass(frozen=True)
class GaitConfig:
    min_steps_to_start: int = 2  # footsteps queued before walking starts (paper §VI-A: two)
    early_touchdown_ratio: float = 1.0  # fraction of the swing after which F/T contact ends it
    touchdown_force_n: float = 60.0  # [N] ankle vertical force that means the swing sole landed


class Gait:
    """Phase, time in phase and the swing side; `tick` advances one control period."""

    def __init__(self, cfg: GaitConfig, zref: ZmpReference):
        self.cfg = cfg
        self.zref = zref
        self.phase = STANDING
        self.elapsed_s = 0.0  # [s] time in the current phase
        self.from_standing = False  # the current double support is the first after standing
        self.swing_side = NO_SIDE
        self.duration_s = float("inf")  # [s] length of the current phase
        self.n_steps_done = 0

    def reset(self) -> None:
        self.phase = STANDING
        self.elapsed_s = 0.0
        self.from_standing = False
        self.swing_side = NO_SIDE
        self.duration_s = float("inf")
        self.n_steps_done = 0

    def contact(self) -> tuple[bool, bool]:
        """Which soles support the robot (LEFT, RIGHT)."""
        if self.phase == SINGLE:
            return (self.swing_side != 0, self.swing_side != 1)
        return (True, True)

    def fall(self) -> None:
        self.phase = FALLEN

    def tick(self, dt_s: float, sdb: StepDataBuffer, swing_fz: float) -> int:
        """Advance by `dt_s`; returns NO_EVENT, LIFTOFF (begin_swing done: the new swing is
        `swing_side`), TOUCHDOWN (the caller must call `touchdown`) or STOPPED."""
        if self.phase == FALLEN:
            return NO_EVENT
        self.elapsed_s += dt_s
        if self.phase == STANDING:
            if sdb.n_steps >= self.cfg.min_steps_to_start:
                self.phase, self.elapsed_s, self.from_standing = DOUBLE, 0.0, True
                self.duration_s = self.zref.phase_duration(sdb, DOUBLE, from_standing=True)
            return NO_EVENT
        if self.phase == DOUBLE:
            self.duration_s = self.zref.phase_duration(
                sdb, DOUBLE, from_standing=self.from_standing
            )
            if self.elapsed_s + 1e-9 < self.duration_s:
                return NO_EVENT
            if sdb.n_steps == 0:
                self.phase, self.elapsed_s, self.from_standing = STANDING, 0.0, False
                self.duration_s = float("inf")
                sdb.mark_standing()
                return STOPPED
            side = int(sdb.buffer[0, F_SIDE])
            sdb.begin_swing(side)
            self.phase, self.elapsed_s, self.from_standing, self.swing_side = (
                SINGLE,
                0.0,
                False,
                side,
            )
            self.duration_s = self.zref.phase_duration(sdb, SINGLE)
            return LIFTOFF
        # SINGLE
        self.duration_s = self.zref.phase_duration(sdb, SINGLE)
        over = self.elapsed_s + 1e-9 >= self.duration_s
        early = (
            self.elapsed_s >= self.cfg.early_touchdown_ratio * self.duration_s
            and swing_fz > self.cfg.touchdown_force_n
        )
        return TOUCHDOWN if (over or early) else NO_EVENT

    def touchdown(
        self, sdb: StepDataBuffer, measured_pose: tuple[float, float, float, float]
    ) -> None:
        """The swing foot landed at `measured_pose` (x, y, z, yaw): next double support."""
        sdb.touchdown(self.swing_side, measured_pose)
        self.swing_side = NO_SIDE
        self.phase, self.elapsed_s = DOUBLE, 0.0
        self.n_steps_done += 1
        self.duration_s = self.zref.phase_duration(sdb, DOUBLE)
