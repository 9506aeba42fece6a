"""The 500 Hz loop: controller tick -> backend step, paced by one of two clocks.

- `lockstep`: as fast as possible, deterministic (same course, seed and footsteps -> same run).
- `realtime`: each tick starts on a wall-clock deadline, t0 + k * dt. After the tick's work the loop
  sleeps until `spin_s` before the deadline, then spins. Overruns (work past the deadline) are
  counted, never fatal. Catch-up policy: a tick that ends more than one period late does not make
  the loop run the missed ticks back to back; the missed deadlines are skipped (counted in
  `skipped`) and the schedule is re-anchored on the current time. Simulated time always advances
  one tick per iteration, so a stall slows the simulation against the wall clock instead of
  bunching commands.

Per tick the loop records, into preallocated arrays, the period (start to start), the compute time
(controller + physics) and the slack (deadline minus end of work; lockstep: period budget minus
compute). The body is a `motion_pc.backend.Backend` (the process shell's: the simulator or the
hardware). Lift-offs are reported to it (`notify_liftoff`, for the course's events) and every
touchdown's landed pose is kept in `steps`: measured by the `LandingReferee` when there is one (the
simulator's ground truth), else the robot's own estimate with no block.

Hooks for the two-process system: `pre_tick(loop)` runs before each controller tick (e.g. SDB
writes from a mailbox), `post_tick(loop)` after each backend step (e.g. publishing `world_state()`).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

import robot
from motion_pc.backend import Backend, LandingReferee
from motion_pc.controller import LIFTOFF, STANDING, STOPPED, TOUCHDOWN, Controller


@dataclass(frozen=True)
class LoopConfig:
    mode: str = "lockstep"  # "lockstep" or "realtime"
    # [s] realtime: busy-wait this long before each deadline; 0: sleep only (a 0.4 ms spin cost the
    # motion process 0.05-0.1 core for the same period p99: docs/2026-12-21-realtime-cpu.md)
    spin_s: float = 0.0
    max_ticks: int = 60_000  # preallocated tick records (120 s of sim time at 500 Hz)

    def __post_init__(self) -> None:
        if self.mode not in ("lockstep", "realtime"):
            raise ValueError(f"mode must be 'lockstep' or 'realtime', got {self.mode!r}")
        if not 0.0 <= self.spin_s < 0.002:
            raise ValueError(f"spin_s must be in [0, 0.002) s, got {self.spin_s!r}")


@dataclass
class StepRecord:
    """One landed footstep (INTERFACES.md §3 `steps`)."""

    index: int
    foot: str
    block: str | None
    target: tuple[float, float, float, float]
    landed: tuple[float, float, float, float]
    edge_margin_m: float | None
    replanned_mid_swing: bool
    t_s: float  # [s] sim time of the touchdown
    # motion's own estimate of the landed pose (leg odometry), in the frame of `target`; `landed` is
    # the world's truth, so target vs landed also holds the odometry's drift, target vs this does not
    landed_motion: tuple[float, float, float, float]

    def to_json(self) -> dict:
        r = 4
        return {
            "index": self.index,
            "foot": self.foot,
            "block": self.block,
            "target": [round(float(v), r) for v in self.target],
            "landed": [round(float(v), r) for v in self.landed],
            "edge_margin_m": None if self.edge_margin_m is None else round(self.edge_margin_m, r),
            "replanned_mid_swing": self.replanned_mid_swing,
            "landed_motion": [round(float(v), r) for v in self.landed_motion],
        }


@dataclass
class TickStats:
    """Preallocated per-tick records [ms]; `n` ticks recorded."""

    capacity: int
    period_ms: np.ndarray = field(init=False)
    compute_ms: np.ndarray = field(init=False)
    slack_ms: np.ndarray = field(init=False)
    n: int = 0
    overruns: int = 0
    skipped: int = 0

    def __post_init__(self) -> None:
        self.period_ms = np.zeros(self.capacity)
        self.compute_ms = np.zeros(self.capacity)
        self.slack_ms = np.zeros(self.capacity)


class Loop:
    """Runs `controller` on the `backend` tick by tick; `referee` measures the landings."""

    def __init__(
        self,
        controller: Controller,
        backend: Backend,
        cfg: LoopConfig | None = None,
        referee: LandingReferee | None = None,
    ):
        self.controller = controller
        self.backend = backend
        self.referee = referee
        self.cfg = cfg or LoopConfig()
        self.dt = controller.cfg.dt_s
        if abs(backend.tick_s - self.dt) > 1e-12:
            raise ValueError(f"backend tick {backend.tick_s} s != controller tick {self.dt} s")
        self.stats = TickStats(self.cfg.max_ticks)
        self.steps: list[StepRecord] = []
        self.first_liftoff_s: float | None = None
        self.last_touchdown_s: float | None = None
        self.pre_tick: Callable[[Loop], None] | None = None
        self.post_tick: Callable[[Loop], None] | None = None
        self.on_event: Callable[[Loop, int, int], None] | None = None  # (loop, event, side)
        self.obs = None
        self.ticks = 0
        # ground-truth ZMP-tracking bookkeeping (measured ZMP from the F/T vs the reference)
        self._zmp_err2 = 0.0
        self._zmp_n = 0

    def reset(self) -> None:
        """Put the robot in its standing posture at the course start and reset the controller."""
        q0 = self.controller.standing_posture()
        self.obs = self.backend.reset(q0)
        self.controller.reset(self.obs)
        self.stats = TickStats(self.cfg.max_ticks)
        self.steps.clear()
        self.first_liftoff_s = self.last_touchdown_s = None
        self.ticks = 0
        self._zmp_err2, self._zmp_n = 0.0, 0

    # ------------------------------------------------------------------ one tick
    def tick(self) -> None:
        """Controller tick + backend step + event bookkeeping (no pacing)."""
        c, w = self.controller, self.backend
        if self.pre_tick is not None:
            self.pre_tick(self)
        q = c.tick(self.obs)
        ev = c.event
        if ev == LIFTOFF:
            tgt = c.sdb.buffer[0]
            w.notify_liftoff(robot.SIDES[c.event_side], (float(tgt[1]), float(tgt[2])))
            if self.first_liftoff_s is None:
                self.first_liftoff_s = self.obs.t_s
        elif ev == TOUCHDOWN:
            self.last_touchdown_s = self.obs.t_s
        if c.landed_side >= 0:  # the landed pose is final: record it
            side = robot.SIDES[c.landed_side]
            estimate = tuple(float(v) for v in c.last_landed)
            if self.referee is not None:
                land = self.referee.landing(side)
                block, pose, margin = land.block, land.pose, land.edge_margin_m
            else:
                block, pose, margin = None, estimate, None
            self.steps.append(
                StepRecord(
                    len(self.steps),
                    side,
                    block,
                    tuple(float(v) for v in c.last_target),
                    pose,
                    margin,
                    bool(c.last_replanned),
                    self.last_touchdown_s or self.obs.t_s,
                    estimate,
                )
            )
        if ev and self.on_event is not None:
            self.on_event(self, ev, c.event_side)
        if c.gait.phase != STANDING and self.first_liftoff_s is not None and c.estimator.zmp_valid:
            e0 = c.estimator.zmp[0] - c.zref.zmp[0, 0]
            e1 = c.estimator.zmp[1] - c.zref.zmp[0, 1]
            self._zmp_err2 += e0 * e0 + e1 * e1
            self._zmp_n += 1
        self.obs = w.step(q)
        if w.fallen:
            c.fall()
        if self.post_tick is not None:
            self.post_tick(self)
        self.ticks += 1

    @property
    def zmp_rms_m(self) -> float:
        """RMS distance between the measured ZMP (ankle F/T) and the reference while walking [m]."""
        return math.sqrt(self._zmp_err2 / self._zmp_n) if self._zmp_n else float("nan")

    # ------------------------------------------------------------------ run
    def run(self, done: Callable[[Loop], bool], max_sim_s: float) -> str:
        """Tick until `done(loop)`, a fall or `max_sim_s` of sim time; returns "completed", "fell"
        or "timeout"."""
        st = self.stats
        realtime = self.cfg.mode == "realtime"
        dt = self.dt
        spin = self.cfg.spin_s
        clock = time.perf_counter
        t_start = clock()
        deadline = t_start + dt
        prev_start = t_start
        while True:
            if self.backend.fallen:
                return "fell"
            if done(self):
                return "completed"
            if self.obs.t_s >= max_sim_s:
                return "timeout"
            t0 = clock()
            self.tick()
            t1 = clock()
            i = st.n
            if i < st.capacity:
                st.period_ms[i] = (t0 - prev_start) * 1e3
                st.compute_ms[i] = (t1 - t0) * 1e3
                st.slack_ms[i] = ((deadline - t1) if realtime else (dt - (t1 - t0))) * 1e3
                st.n = i + 1
            prev_start = t0
            if t1 - t0 > dt:
                st.overruns += 1
            if realtime:
                now = clock()
                if now > deadline + dt:  # more than a period late: skip the missed ticks, re-anchor
                    missed = int((now - deadline) / dt)
                    st.skipped += missed
                    deadline = now + dt
                    continue
                if deadline - now > spin:
                    time.sleep(deadline - now - spin)
                while clock() < deadline:
                    time.sleep(
                        0
                    )  # releases the GIL: a Zenoh callback waiting for it stamps at once
                deadline += dt

    def stopped(self) -> bool:
        """The controller came to rest in double support with no footstep left."""
        c = self.controller
        return c.gait.phase == STANDING and c.gait.n_steps_done > 0 and c.sdb.n_steps == 0


__all__ = ["Loop", "LoopConfig", "StepRecord", "TickStats", "STOPPED"]
