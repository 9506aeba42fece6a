"""The motion process's safety supervisor: when a step may start, when the robot halts and stands,
when the run ends. Pure: driven by sim time and events, no bus, no simulator.

The rules (times are sim time):
- a step starts only with footsteps from a plan accepted within `plan_timeout_s`: at a touchdown
  with no such plan the robot halts (no further step: it stands in double support), keeps asking,
  and resumes when plans come back;
- after a halt, plans are taken only once the robot stands (walking restarts from a full stand,
  never mid-transfer);
- standing with no footstep for more than `stop_timeout_s` ends the run `stopped`;
- an operator's stop: the step under way finishes (between steps: none starts), then the run ends
  `stopped` with the sender as the reason once the robot stands;
- a shutdown (a signal, a Control "shutdown") ends the run at once;
- the goal reached at a touchdown: no further step; the run ends `completed` once standing.
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class Verdict:
    """What the process is to do after an event: `end_steps` empty the SDB (no further step) with
    `reason`; `report` a new state to print and log once (a loss of plans, an operator's stop)."""

    end_steps: bool = False
    reason: str = ""
    report: bool = False


NOTHING = Verdict()


class Supervisor:
    """The safety rules of the motion process (module docstring), one instance per run."""

    def __init__(self, plan_timeout_s: float, stop_timeout_s: float):
        self.plan_timeout_s = plan_timeout_s
        self.stop_timeout_s = stop_timeout_s
        self.last_plan_ok_s = -math.inf  # [s] sim: the newest plan accepted or confirmed
        self.standing_since_s: float | None = 0.0  # [s] sim: standing with no footstep since
        self.goal_reached = False
        self.halted = False  # a halt is in progress: plans wait until the robot stands
        self.vision_lost = False  # halted for want of plans, until one is accepted
        self.operator_stop: str | None = None  # who asked for the stop, and why
        self.shutdown = False  # end the run now
        self.stop_reason: str | None = None

    # ------------------------------------------------------------------ requests to stop
    def request_shutdown(self, reason: str) -> None:
        """End the run now (a signal, a Control "shutdown"); the first reason stands."""
        if not self.shutdown:
            self.stop_reason = reason
        self.shutdown = True

    def request_stop(self, why: str, swinging: bool) -> Verdict:
        """An operator's stop: no further step (mid-swing: from the touchdown on). Only the first
        one counts."""
        if self.operator_stop is not None:
            return NOTHING
        self.operator_stop = why
        return Verdict(end_steps=not swinging, reason=why, report=True)

    # ------------------------------------------------------------------ plans
    @property
    def takes_plans(self) -> bool:
        """False after an operator's stop: no plan may start another step."""
        return self.operator_stop is None

    @property
    def may_request(self) -> bool:
        """Whether the tick may send a plan request (the lift-off's own is `on_liftoff`'s)."""
        return not self.goal_reached and not self.shutdown

    def may_apply(self, standing: bool) -> bool:
        """Whether a plan may go into the SDB now: after a halt, only once the robot stands."""
        if self.halted and not standing:
            return False
        self.halted = False
        return True

    def plan_confirmed(self, t_s: float) -> None:
        """A plan that confirms the footsteps the robot holds counts as a fresh plan."""
        self.last_plan_ok_s = t_s

    def plan_accepted(self, t_s: float) -> bool:
        """A plan went into the SDB; True if it ends a loss of plans (walking resumes)."""
        self.last_plan_ok_s = t_s
        resumed, self.vision_lost = self.vision_lost, False
        return resumed

    # ------------------------------------------------------------------ gait events
    def on_liftoff(self) -> bool:
        """A step started; True if a plan is to be requested for it."""
        self.standing_since_s = None
        return not self.goal_reached and self.operator_stop is None

    def on_touchdown(self, t_s: float, at_goal: bool) -> Verdict:
        """A step landed (`at_goal`: the feet past the goal): the goal, an operator's stop or a
        plan older than `plan_timeout_s` end the steps."""
        if at_goal:
            self.goal_reached = True
            return Verdict(end_steps=True, reason="goal reached")
        if self.operator_stop is not None:
            return Verdict(end_steps=True, reason=self.operator_stop)
        if t_s - self.last_plan_ok_s > self.plan_timeout_s:
            first = not self.vision_lost
            self.vision_lost = self.halted = True
            return Verdict(end_steps=True, reason="no fresh plan", report=first)
        return NOTHING

    def on_tick(self, t_s: float, standing_empty: bool) -> None:
        """After each tick: `standing_empty` the robot stands with no footstep in the SDB."""
        if standing_empty and self.standing_since_s is None:
            self.standing_since_s = t_s

    # ------------------------------------------------------------------ the end
    def should_end(self, standing: bool) -> bool:
        """A shutdown, or an operator's stop with the robot standing."""
        return self.shutdown or (self.operator_stop is not None and standing)

    def done(self, t_s: float, standing: bool, sdb_empty: bool) -> bool:
        """Whether the run ends before this tick; sets `stop_reason` when it stops."""
        if self.shutdown:
            self.stop_reason = self.stop_reason or "stop requested"
            return True
        if self.goal_reached and standing:
            return True
        if self.operator_stop is not None and standing:
            self.stop_reason = self.operator_stop
            return True
        if self.standing_since_s is not None and standing and sdb_empty:
            if t_s - self.standing_since_s > self.stop_timeout_s:
                self.stop_reason = f"no accepted plan for {self.stop_timeout_s:.1f} s"
                return True
        return False

    def result(self, loop_result: str) -> str:
        """The run's result from the loop's: a run that ended short of the goal is `stopped`."""
        if loop_result == "completed":
            return "completed" if self.goal_reached else "stopped"
        return loop_result
