"""`stepstone motion`: the Motion PC process — MuJoCo world + 500 Hz loop, wired to the bus.

A thin shell around `motion_pc.loop.Loop` (the stages live in their own files). What it adds:
- plan requests (paper §III): at every lift-off and every `refresh_period_s` during single support,
  so the vision side can re-target the landing foot mid-swing (§VI-A, VII-B);
- footstep arrays from the vision process land in a newest-only mailbox that the tick reads without
  blocking, and go into the Step Data Buffer through its validated, all-or-nothing write;
- the world state for the depth camera (62.5 Hz in realtime);
- safety (`motion_pc.supervisor`): a new step starts only with footsteps from a plan accepted within
  `plan_timeout_s`; otherwise the robot finishes the step it is in and stands in double support,
  keeps asking, resumes when plans come back, and ends the run `stopped` after `stop_timeout_s`
  without any;
- lockstep (deterministic) mode per /work protocol (README "Two-process protocol"): world state and request
  only at request instants, a bounded wait for the answer, and the plan applied `lockstep_latency_s` of
  sim time after the request;
- latencies on one clock (link = half the round trip less vision's own time; replan = frame capture →
  applied in the SDB), the summary JSON and the MCAP log;
- screening of every footstep array before it can reach the SDB (`motion_pc.answer_screen` has the
  rules): a refused answer is counted, printed (rate-limited) and logged as a `footsteps_rejected`
  event with its reason; payloads that do not decode are counted and logged as `bad_input` events.
  The motion loop never stops for any of them;
- `--core N --fifo PRIO [--no-mlock]`: the `apply_realtime` hook that `main` is given (the CLI's:
  `deploy.realtime.apply_realtime_flags`) runs in the loop's thread once the bus is open;
- Control on P/control: "stop" (an operator's; the shipped ACL lets only the operator user send
  it) makes the robot finish the step under way and stand in double support, then the run ends
  `stopped` with the sender in `motion.stop_reason`; "shutdown", SIGTERM and SIGINT end it at once,
  in every phase (starting, the peer wait, walking, a lockstep wait for an answer); the log is
  closed and the summary written as always;
- a log that cannot be written (a full disk): one `[motion] warning:` line at the first failed
  write, the walk goes on, the summary says `motion.log_complete` false and `motion.log_error`
  why; a summary that cannot be written goes to stderr as one JSON line (exit 1), never a partial
  file.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import os
import signal
import sys
import threading
import time
from collections.abc import Callable

import numpy as np

from motion_pc.answer_screen import REJECT_KINDS, AnswerScreen, SentRequest
from motion_pc.controller import LIFTOFF, SINGLE, STANDING, TOUCHDOWN, Controller
from motion_pc.controller import warm_up as controller_warm_up
from motion_pc.log_relay import LogRelay, open_motion_log
from motion_pc.loop import Loop, LoopConfig
from motion_pc.node_config import MotionNodeConfig, MotionOptions, load_motion_config
from motion_pc.outgoing import odom_torso_pose, plan_request_message, world_state_message
from motion_pc.plan_intake import next_liftoff, write_plan
from motion_pc.run_failure import failure_record
from motion_pc.run_summary import (
    AnswerLatencies,
    InboxCounts,
    PlanCounts,
    feet_mid,
    motion_summary,
)
from motion_pc.supervisor import Supervisor
from motion_pc.walk import start_poses
from robot.geometry import matrix_to_quat
from shared import config as shared_config
from shared.bus import (
    StatusBoard,
    topic_mailbox,
    topic_publisher,
)
from shared.cpu_usage import cpu_section, process_cpu_s, thread_cpu_s, thread_shares
from shared.latency import clock_domain
from shared.messages import (
    FootstepArray,
    Goal,
    PlanRequest,
    Status,
    WorldState,
)
from shared.process import (
    StartupError,
    TolerantStream,
    start_process,
    write_summary_or_stderr,
)
from sim.camera import CameraConfig
from sim.course import Course
from sim.referee import Referee, steps_off_block
from sim.world import World

EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT = 0, 1, 2


CPU_PEERS = ("vision", "camera")  # the processes whose CPU over the walk the summary gives


class MotionNode:
    """The bus side of the motion process: requests out, footsteps in, world state out; built from
    typed options (`MotionOptions`) and the config."""

    def __init__(
        self, opts: MotionOptions, cfg: MotionNodeConfig, course: Course, session, keys, logger
    ):
        self.opts, self.cfg, self.course = opts, cfg, course
        self.lockstep = opts.lockstep
        self.session, self.keys, self.logger = session, keys, logger
        self.pub_world = topic_publisher(session, keys, "world_state", lockstep=self.lockstep)
        self.pub_request = topic_publisher(session, keys, "plan_request", lockstep=self.lockstep)
        self.pub_status = topic_publisher(session, keys, "status", process="motion")
        self.steps_in = topic_mailbox(session, keys, "footsteps")
        self.control_in = topic_mailbox(session, keys, "control")  # an operator's stop / shutdown
        self.board = StatusBoard(session, keys)
        # the flight recorder also keeps what the vision side produced (map summaries, depth frames)
        self.maps_in = topic_mailbox(session, keys, "map_summary") if logger else None
        # lockstep: declared once the chain is linked (`link_chain`), so that the camera's wait for
        # a depth-frame subscriber is vision's, not this recorder's
        self.depth_in = None
        if logger and opts.log_depth and not self.lockstep:
            self.depth_in = topic_mailbox(session, keys, "depth_frame")
        left, right = start_poses(course)
        self.world = World(course)
        self.referee = Referee(self.world)  # ground truth, for the summary and the log only
        self.controller = Controller(cfg.controller, left, right)
        self.dt = self.controller.cfg.dt_s
        self.max_sim_s = opts.timeout_s if opts.timeout_s is not None else cfg.time_limit_s
        self.loop = Loop(
            self.controller,
            self.world,
            LoopConfig(
                mode=opts.mode, max_ticks=int(self.max_sim_s / self.dt) + 10, spin_s=cfg.loop_spin_s
            ),
            self.referee,
        )
        t_step = course.step_time_s
        self.t_double = cfg.double_support_ratio * t_step
        self.t_single = t_step - self.t_double
        # bookkeeping
        self.world_seq = 0
        self.req_seq = 0
        max_frame_age_s = cfg.lockstep_reply_timeout_s if self.lockstep else cfg.max_frame_age_s
        self.screen = AnswerScreen(cfg.max_answer_age_s, max_frame_age_s)
        # lockstep: (apply at sim time, msg, rx); msg None while the answer is still in flight
        self.pending: list[tuple[float, FootstepArray | None, int]] = []
        self._in_flight: tuple[int, float] | None = None  # lockstep: (request seq, its sim time)
        self.liftoffs = 0
        self.next_refresh_s = math.inf
        self.next_standing_request_s = 0.0
        self.sup = Supervisor(cfg.plan_timeout_s, cfg.stop_timeout_s)
        self.latency = AnswerLatencies(clock_domain())
        self.counts = PlanCounts()
        self._unanswered = False
        self._t_status = 0.0
        self._t_progress = time.monotonic()
        self._rows = np.zeros((16, 7))
        log_every = max(1, round(1.0 / (cfg.log_state_hz * self.dt))) if cfg.log_state_hz > 0 else 0
        self.relay = (
            LogRelay(logger, log_every, opts.log_depth, opts.camera_in_torso) if logger else None
        )
        # screening of footstep arrays (motion_pc.answer_screen)
        self.rejected = dict.fromkeys(REJECT_KINDS, 0)
        self._decode_seen = 0
        self.realtime: dict = {}

    # ------------------------------------------------------------------ messages out
    def _status(self, state: str, detail: str = "") -> None:
        self.pub_status.put(
            Status(
                seq=0,
                stamp_ns=time.monotonic_ns(),
                sim_time_s=max(self.world.t_s, 0.0),
                process="motion",
                state=state,
                pid=os.getpid(),
                detail=detail[:200],
            )
        )

    def world_state_msg(self) -> WorldState:
        self.world_seq += 1
        odom = odom_torso_pose(self.controller, self.loop.obs, self.loop.ticks)
        return world_state_message(
            self.world.world_state(), self.controller, self.world_seq, self.liftoffs, odom
        )

    def request_msg(self, reason: str, frame_world_seq: int | None) -> PlanRequest:
        self.req_seq += 1
        stamp = time.monotonic_ns()
        sim_t = max(self.world.t_s, 0.0)
        single = self.controller.gait.phase == SINGLE
        self.screen.sent(SentRequest(self.req_seq, sim_t, single, self.liftoffs, stamp))
        goal = Goal(x=self.course.goal[0] + self.cfg.goal_inset_m, y=self.course.goal[1])
        return plan_request_message(
            self.controller,
            seq=self.req_seq,
            stamp_ns=stamp,
            sim_time_s=sim_t,
            reason=reason,
            step_index=self.liftoffs,
            start_heading=self.course.start[2],
            goal=goal,
            frame_world_seq=frame_world_seq,
        )

    def send_request(self, reason: str) -> None:
        if self.lockstep:
            self._settle_in_flight()  # vision keeps the newest request only: one in flight
            ws = self.world_state_msg()
            self.pub_world.put(ws)
            req = self.request_msg(reason, ws.seq)
            self.pub_request.put(req)
            # the loop ticks on while vision works; the answer is taken when it is due (or before
            # the next request), screened as of now: the run is the one a wait here would give
            self._in_flight = (req.seq, self.world.t_s)
            self.pending.append((self.world.t_s + self.cfg.lockstep_latency_s, None, 0))
        else:
            self.pub_request.put(self.request_msg(reason, None))

    def _settle_in_flight(self) -> None:
        """Lockstep: take the answer to the request in flight into its `pending` slot, waiting for
        it (bounded); no answer drops the slot."""
        if self._in_flight is None:
            return
        seq, t_request = self._in_flight
        self._in_flight = None
        msg, rx = self._await_reply(seq, t_request)
        slot = next((i for i, p in enumerate(self.pending) if p[1] is None), None)
        if msg is None:
            self.counts.unanswered += 1
            if slot is not None:
                del self.pending[slot]
        elif slot is not None:
            self.pending[slot] = (self.pending[slot][0], msg, rx)

    def _await_reply(self, seq: int, now_sim_s: float) -> tuple[FootstepArray | None, int]:
        """Lockstep: block (bounded) until the answer to request `seq`, screened at `now_sim_s` (the
        request's sim time). After one request went unanswered the wait is short, so a dead
        vision process costs seconds, not minutes."""
        wait = (
            self.cfg.lockstep_lost_timeout_s
            if self._unanswered
            else self.cfg.lockstep_reply_timeout_s
        )
        deadline = time.monotonic() + wait
        while not self.sup.shutdown:
            self.poll_control()
            self._check_decode_failures()
            msg, rx = self.steps_in.take()
            if msg is not None and self._guarded(self.take_footsteps, msg, rx, seq, now_sim_s):
                self._unanswered = False
                return msg, rx
            left = deadline - time.monotonic()
            if left <= 0:
                if not self._unanswered:
                    print(
                        f"[motion] t={self.world.t_s:6.2f} s no answer to plan request {seq} within {wait:.1f} s",
                        flush=True,
                    )
                self._unanswered = True
                return None, 0
            self.steps_in.wait(min(left, 0.5))
        return None, 0

    # ------------------------------------------------------------------ footsteps in
    def take_footsteps(
        self,
        msg: FootstepArray,
        rx_ns: int,
        awaited: int | None = None,
        now_sim_s: float | None = None,
    ) -> bool:
        """Screen `msg` (`motion_pc.answer_screen`) at sim time `now_sim_s` (default now); True if
        it is taken as the answer to its request. Lockstep passes the `awaited` request seq: only
        its answer is taken."""
        now = self.world.t_s if now_sim_s is None else now_sim_s
        verdict = self.screen.screen(msg, rx_ns, now, awaited)
        if verdict is not None:
            self._reject(verdict[0], verdict[1], msg)
            return False
        self.screen.taken(msg)
        return True

    def _reject(self, kind: str, reason: str, msg: FootstepArray) -> None:
        n = self.rejected[kind] = self.rejected[kind] + 1
        text = (
            f"footstep array seq {msg.seq} (request {msg.request_seq}) refused [{kind}]: {reason}"
        )
        if n <= self.cfg.rejected_print_first or n % 50 == 0:
            print(f"[motion] t={self.world.t_s:6.2f} s {text} ({n} {kind} so far)", flush=True)
        if self.logger and (n <= self.cfg.rejected_events_max or n % 100 == 0):
            self.logger.log_event("footsteps_rejected", text, level="warning")

    def _check_decode_failures(self) -> None:
        """Payloads on the footsteps key that did not decode: one line / event per new batch."""
        n = self.steps_in.decode_failures
        if n == self._decode_seen:
            return
        new, self._decode_seen = n - self._decode_seen, n
        text = f"ignored {new} undecodable footstep payload(s) ({n} in all): {self.steps_in.last_error[:200]}"
        if n - new < self.cfg.rejected_print_first or n // 50 != (n - new) // 50:
            print(f"[motion] t={self.world.t_s:6.2f} s {text}", flush=True)
        if self.logger and (n - new < self.cfg.rejected_events_max or n // 100 != (n - new) // 100):
            self.logger.log_event("bad_input", text, level="warning")

    def apply_plan(self, msg: FootstepArray, rx_ns: int) -> None:
        """Footstep array → SDB (validated). Skips footsteps that were landed since the request."""
        c, lg = self.controller, self.logger
        req = self.screen.requests.get(msg.request_seq)
        self.counts.received += 1
        link_ms, half_rtt_ms = self.latency.answer(msg, rx_ns)
        if lg:
            lg.log_latency("mapping", msg.mapping_ns / 1e6) if msg.mapping_ns is not None else None
            lg.log_latency("planning", msg.planning_ns / 1e6)
            lg.log_latency("link", link_ms)
            lg.log_latency("link_half_rtt", half_rtt_ms)
        if not self.sup.may_apply(c.gait.phase == STANDING):
            return
        if msg.status == "failed" or not msg.footsteps or req is None or self.sup.goal_reached:
            if msg.status == "failed":
                self.counts.failed += 1
                self.counts.last_failure = {
                    "sim_time_s": round(self.world.t_s, 3),
                    "request_seq": msg.request_seq,
                    "reason": msg.reason,
                }
                if self.counts.failed <= 5 or self.counts.failed % 50 == 0:
                    print(
                        f"[motion] t={self.world.t_s:6.2f} s plan for request {msg.request_seq} failed: {msg.reason}",
                        flush=True,
                    )
            return
        single_now = c.gait.phase == SINGLE
        intake = write_plan(
            c,
            msg.footsteps,
            next_liftoff(req.liftoffs, req.phase_single),
            next_liftoff(self.liftoffs, single_now),
            self._rows,
            self.t_single,
            self.t_double,
            swinging=single_now,
            deadband_m=self.cfg.retarget_deadband_m,
            deadband_rad=self.cfg.retarget_deadband_rad,
            target_invalid=msg.target_invalid,
        )
        if intake is None:
            return
        if intake.confirmed:
            self.sup.plan_confirmed(self.world.t_s)  # the plan confirms what the robot holds
            self._note_frame(msg)
            return
        applied_ns = time.monotonic_ns()
        res, rows, prev0, mid = intake.result, intake.rows, intake.previous_index0, intake.mid_swing
        if lg:
            if intake.snap_refused is not None:
                why, snapped = intake.snap_refused
                lg.log_sdb(
                    "planner",
                    False,
                    f"deadband snap refused ({why}); plan as sent",
                    False,
                    snapped,
                    False,
                    self.world.t_s,
                    plan_seq=msg.seq,
                    request_seq=msg.request_seq,
                )
            lg.log_sdb(
                "planner",
                bool(res.ok),
                res.reason or "",
                bool(res.index0_changed),
                rows.tolist(),
                mid,
                self.world.t_s,
                previous_index0=None if prev0 is None else prev0.tolist(),
                plan_seq=msg.seq,
                request_seq=msg.request_seq,
            )
        if not res.ok:
            self.counts.refused += 1
            if self.counts.refused <= 5 or self.counts.refused % 50 == 0:  # all are in /sdb
                print(
                    f"[motion] t={self.world.t_s:6.2f} s plan {msg.seq} refused ({self.counts.refused} so far): "
                    f"{res.reason}",
                    flush=True,
                )
            return
        resumed = self.sup.plan_accepted(self.world.t_s)
        self._note_frame(msg)
        if mid:
            self.counts.mid_swing_replans += 1
        if resumed:
            print(f"[motion] t={self.world.t_s:6.2f} s plans are back: walking on", flush=True)
            if lg:
                lg.log_event("vision_back", "plans are back")
        replan_ms = self.latency.applied(msg, rx_ns, applied_ns)  # None: no frame
        if replan_ms is not None and lg:
            lg.log_latency("replan", replan_ms)
        if lg:
            lg.log_footsteps_received(
                msg.seq,
                msg.request_seq,
                [f.as_tuple() for f in msg.footsteps],
                list(msg.safety),
                mapping_ms=(msg.mapping_ns or 0) / 1e6,
                planning_ms=msg.planning_ns / 1e6,
                link_ms=link_ms,
                replan_ms=replan_ms,
                frame_age_ms=(msg.frame_age_ns or 0) / 1e6,
                status=msg.status,
            )

    def _guarded(self, fn, msg: FootstepArray, rx_ns: int, *args):
        """`fn(msg, rx_ns, *args)`, but an exception while handling one footstep array is logged
        and counted (`internal_errors`) instead of stopping the 500 Hz loop; returns fn's result
        (False on an exception: the array is not used)."""
        try:
            return fn(msg, rx_ns, *args)
        except Exception as e:  # noqa: BLE001 - one bad array must never stop the loop
            self.counts.internal_errors += 1
            text = (
                f"internal error handling footstep array seq {msg.seq} (request {msg.request_seq}): "
                f"{type(e).__name__}: {e}"
            )
            if self.counts.internal_errors <= 5 or self.counts.internal_errors % 50 == 0:
                import traceback

                print(
                    f"[motion] t={self.world.t_s:6.2f} s {text}\n{traceback.format_exc(limit=4)}",
                    flush=True,
                )
            if self.logger:
                self.logger.log_event("internal_error", text, level="error")
            return False

    def _note_frame(self, msg: FootstepArray) -> None:
        if msg.frame_seq is not None:
            self.screen.frame_applied(msg.sim_time_s)

    def _truncate(self, why: str) -> None:
        sdb = self.controller.sdb
        if sdb.n_steps == 0:
            return
        res = self.controller.write_footsteps(self._rows[:0], source="safety", from_index=0)
        if self.logger:
            self.logger.log_sdb(
                "safety",
                bool(res.ok),
                res.reason or why,
                bool(res.index0_changed),
                [],
                False,
                self.world.t_s,
            )

    # ------------------------------------------------------------------ loop hooks
    def pre_tick(self, lp: Loop) -> None:
        c, t = self.controller, self.world.t_s
        self.poll_control()
        if not self.sup.takes_plans:  # no plan may start another step: drop what comes in
            self._settle_in_flight()
            self.pending.clear()
            self.steps_in.take()
            return
        if self.lockstep:
            while self.pending and self.pending[0][0] <= t:
                if self.pending[0][1] is None:
                    if self._in_flight is None:  # a slot whose wait ended in an error
                        self.pending.pop(0)
                    self._settle_in_flight()
                    continue
                _, msg, rx = self.pending.pop(0)
                self._guarded(self.apply_plan, msg, rx)
        else:
            self._check_decode_failures()
            msg, rx = self.steps_in.take()
            if msg is not None and self._guarded(self.take_footsteps, msg, rx):
                self._guarded(self.apply_plan, msg, rx)
        if not self.sup.may_request:
            return
        if c.gait.phase == SINGLE:
            if t >= self.next_refresh_s and (not self.lockstep or not self.pending):
                self.next_refresh_s = t + self.cfg.refresh_period_s
                if c.swing.remaining_s(c.gait.elapsed_s) > 0.1:
                    self.send_request("swing_refresh")
        elif c.sdb.n_steps == 0 and t >= self.next_standing_request_s and not self.pending:
            self.next_standing_request_s = t + self.cfg.standing_request_period_s
            self.send_request("startup")

    def on_event(self, lp: Loop, ev: int, side: int) -> None:
        t = self.world.t_s
        if ev == LIFTOFF:
            self.liftoffs += 1
            self.next_refresh_s = t + self.cfg.refresh_period_s
            if self.sup.on_liftoff():
                self.send_request("single_support_start")
        elif ev == TOUCHDOWN:
            # the course's end is the referee's verdict (INTERFACES.md §2), as every result is: the
            # estimate drifts past the line's millimetres (docs/2026-12-22-compiled-kinematics.md)
            mid = feet_mid(*self.referee.soles())
            gx, gy = self.course.goal
            at_goal = mid[0] > gx and abs(mid[1] - gy) <= self.cfg.goal_lateral_m
            verdict = self.sup.on_touchdown(t, at_goal)
            if verdict.report:  # a loss of plans, once
                print(
                    f"[motion] t={t:6.2f} s no fresh plan for {t - self.sup.last_plan_ok_s:.2f} s: "
                    "stopping in double support",
                    flush=True,
                )
                if self.logger:
                    self.logger.log_event(
                        "vision_lost", "no fresh plan: stopping in double support", level="warning"
                    )
            if verdict.end_steps:
                self._truncate(verdict.reason)

    def post_tick(self, lp: Loop) -> None:
        c, t = self.controller, self.world.t_s
        if not self.lockstep and lp.ticks % self.cfg.world_state_every_ticks == 0:
            self.pub_world.put(self.world_state_msg())
        self.sup.on_tick(t, c.gait.phase == STANDING and c.sdb.n_steps == 0)
        if self.relay is not None:
            self.relay.tick(lp, c, self.loop.obs, t)
            self.relay.landed(self.loop.steps, self.referee.blocks_now)
            if lp.ticks % 25 == 0:
                self.relay.vision_side(self.maps_in, self.depth_in)
        now = time.monotonic()
        if now - self._t_status >= self.cfg.status_period_s:
            self._t_status = now
            st = lp.stats
            self._status(
                "running",
                f"ticks={lp.ticks} overruns={st.overruns} skipped={st.skipped} "
                f"steps={len(lp.steps)} x={self._feet_mid()[0]:.2f} "
                f"plans={self.counts.received} refused={self.counts.refused} "
                f"rejected={sum(self.rejected.values())} "
                f"bad={self.steps_in.decode_failures}",
            )
        if now - self._t_progress >= self.cfg.progress_period_s:
            self._t_progress = now
            mid = self._feet_mid()
            print(
                f"[motion] t={t:6.2f} s  steps {len(lp.steps):3d}  x={mid[0]:5.2f} m  plans {self.counts.received} "
                f"(refused {self.counts.refused}, failed {self.counts.failed})  mid-swing replans {self.counts.mid_swing_replans}",
                flush=True,
            )

    def done(self, lp: Loop) -> bool:
        c = self.controller
        return self.sup.done(self.world.t_s, c.gait.phase == STANDING, c.sdb.n_steps == 0)

    def _feet_mid(self) -> tuple[float, float]:
        """The feet's midpoint as the controller estimates it (the progress lines)."""
        p = self.controller.estimator.p_sole
        return feet_mid(p[0], p[1])

    # ------------------------------------------------------------------ stopping
    def request_stop(self, reason: str) -> None:
        """End the run now (a signal, a Control "shutdown"): the loop returns at its next tick,
        a lockstep wait for an answer within 0.5 s, the peer wait within 0.1 s."""
        self.sup.request_shutdown(reason)

    def poll_control(self) -> bool:
        """Take a Control message, if one came: "shutdown" ends the run now (`request_stop`);
        "stop" (an operator's) makes the robot finish the step under way and stand in double
        support, then the run ends `stopped` with the sender named (`done`). Who may send
        Control is the bus's ACL's business (deploy/zenoh: the operator user). True when the run
        is to end."""
        msg, _ = self.control_in.take()
        if msg is not None:
            why = f"control {msg.command} from {msg.sender}" + (
                f" ({msg.reason})" if msg.reason else ""
            )
            if msg.command == "shutdown":
                self.request_stop(why)
            elif msg.command == "stop":
                verdict = self.sup.request_stop(why, self.controller.gait.phase == SINGLE)
                if verdict.report:
                    print(
                        f"[motion] t={self.world.t_s:6.2f} s {why}: finishing the step, then standing",
                        flush=True,
                    )
                    if self.logger:
                        self.logger.log_event("stop_requested", why, level="warning")
                if verdict.end_steps:  # between steps: no further one (mid-swing: at touchdown)
                    self._truncate(verdict.reason)
        return self.sup.should_end(self.controller.gait.phase == STANDING)

    # ------------------------------------------------------------------ run
    def link_chain(self, timeout_s: float) -> bool:
        """Lockstep, once the peers are ready: wait (bounded) until camera and vision subscribe to
        the world state and the requests, since one sample put before the match goes nowhere and
        its answer is awaited; then declare the recorder's depth-frame subscriber. True if linked
        (realtime: at once)."""
        if not self.lockstep:
            return True
        deadline = time.monotonic() + timeout_s
        ok = all(
            pub.wait_matched(max(0.0, deadline - time.monotonic()), stop=self.poll_control)
            for pub in (self.pub_world, self.pub_request)
        )
        if self.logger and self.opts.log_depth:
            self.depth_in = topic_mailbox(self.session, self.keys, "depth_frame")
        return ok

    def run(self) -> dict:
        lp = self.loop
        lp.reset()
        # commit the preallocated tick records now: no page faults, no RSS creep later
        for a in (lp.stats.period_ms, lp.stats.compute_ms, lp.stats.slack_ms):
            a.fill(0.0)
        lp.pre_tick, lp.post_tick, lp.on_event = self.pre_tick, self.post_tick, self.on_event
        if self.logger:
            self.logger.log_course(self.course)
        feet0 = self.referee.soles()  # the summary's distance counts from the true start
        self._status("ready")
        print(
            f"[motion] {self.course.name} (seed {self.opts.seed}), mode {self.opts.mode}, goal x={self.course.goal[0]:.2f} m",
            flush=True,
        )
        if self.logger:
            self.logger.log_event(
                "start", f"{self.course.name} seed {self.opts.seed} {self.opts.mode}"
            )
        peers = {n: st.pid for n, (st, _) in self.board.latest().items() if n in CPU_PEERS}
        cpu0, threads0, wall0 = self._cpu(peers), self._thread_cpu(), time.monotonic()
        result = lp.run(self.done, self.max_sim_s)
        wall_s = time.monotonic() - wall0
        self._settle_in_flight()  # its answer counted as a wait at the request would have
        cpu = cpu_section(wall_s, cpu0, self._cpu(peers))
        if cpu.get("motion") is not None:  # where motion's share goes: the loop, the log writer
            cpu["motion"]["threads"] = thread_shares(wall_s, threads0, self._thread_cpu())
        result = self.sup.result(result)
        if self.logger:
            if self.relay is not None:  # post_tick logs the tick before it; the last one here
                self.relay.tick_timing(lp, self.world.t_s)
                self.relay.landed(self.loop.steps, self.referee.blocks_now)
            if result == "fell":
                self.logger.log_event("fall", self.referee.fall_reason or "", level="error")
            else:
                self.logger.log_event("stop", f"{result}: {self.sup.stop_reason or ''}")
        return motion_summary(
            course=self.course.name,
            seed=self.opts.seed,
            mode=self.opts.mode,
            result=result,
            sim_time_s=self.world.t_s,
            feet0=feet0,
            steps=lp.steps,
            first_liftoff_s=lp.first_liftoff_s,
            last_touchdown_s=lp.last_touchdown_s,
            stats=lp.stats,
            latency_ms=self.latency.samples,
            link_half_rtt_ms=self.latency.link_half_rtt,
            link_one_clock_n=self.latency.one_clock_n,
            counts=self.counts,
            requests=self.req_seq,
            stop_reason=self.sup.stop_reason,
            fall_reason=self.referee.fall_reason,
            footsteps_in=InboxCounts(
                self.steps_in.decode_failures,
                self.steps_in.last_error,
                self.steps_in.received,
                self.steps_in.dropped,
            ),
            rejected=self.rejected,
            lockstep_latency_s=self.cfg.lockstep_latency_s if self.lockstep else None,
            realtime=self.realtime,
            log=self.opts.log,
            failure=self._failure(result),
            wall_s=wall_s,
            cpu=cpu,
        )

    def _thread_cpu(self) -> dict[str, float | None]:
        """CPU seconds so far of the loop thread (this one) and of the log's writer thread."""
        writer = self.logger.rec.writer_tid if self.logger is not None else None
        return {"loop": thread_cpu_s(threading.get_native_id()), "log_writer": thread_cpu_s(writer)}

    @staticmethod
    def _cpu(peers: dict[str, int]) -> dict[str, float | None]:
        """CPU seconds so far of motion and of each peer on this host (None elsewhere)."""
        out: dict[str, float | None] = {"motion": process_cpu_s()}
        for name in CPU_PEERS:
            out[name] = process_cpu_s(peers[name], name) if name in peers else None
        return out

    def _failure(self, result: str) -> dict | None:
        """Why the run did not complete, for `stepstone eval`: the kind, the reason, where the feet
        were, which step and phase; the newest planner failure and the landings off their block.
        None when it completed with every landing on a block."""
        g = self.controller.gait
        return failure_record(
            result,
            steps_off_block(self.loop.steps, self.referee.blocks_now()),
            fall_reason=self.referee.fall_reason,
            stop_reason=self.sup.stop_reason,
            sim_time_s=self.world.t_s,
            feet_mid_xy=feet_mid(*self.referee.soles()),
            liftoffs=self.liftoffs,
            phase=g.phase,
            swing_side=g.swing_side,
            last_plan_failure=self.counts.last_failure,
        )


def main(
    ns: argparse.Namespace, apply_realtime: Callable[[argparse.Namespace], dict] | None = None
) -> int:
    """Entry point of `stepstone motion` (arguments: deploy/cli.py). `apply_realtime(ns)` sets
    the loop thread's affinity, policy and locked memory once the bus threads exist; what it
    returns goes to the summary's `motion.realtime`.

    SIGTERM / SIGINT in every phase: before the node exists the signal is remembered and the run
    ends at once when it does; while waiting for the peers, the wait ends within 0.1 s; walking,
    at the next tick (a lockstep wait for an answer within 0.5 s). Then, as always, the log is
    closed and the summary written (result "stopped", `motion.stop_reason` "signal SIGTERM")."""
    sys.stdout = TolerantStream(sys.stdout)
    sys.stderr = TolerantStream(sys.stderr)
    opts = MotionOptions.from_args(ns)  # the one reading of the flags; the node sees only opts
    realtime = (lambda: apply_realtime(ns)) if apply_realtime is not None else dict
    pending = {"node": None, "reason": None}

    def on_signal(signum, frame):  # noqa: ARG001 - signal handler signature
        reason = f"signal {signal.Signals(signum).name}"
        pending["reason"] = pending["reason"] or reason
        if pending["node"] is not None:
            pending["node"].request_stop(reason)

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    try:  # bad flags or config -> 2; a bad course raises CourseError -> exit 2 in deploy.cli
        cfg, course, keys, session, _ = start_process(ns, load_motion_config)
    except StartupError as e:
        print(f"stepstone motion: {e}", file=sys.stderr)
        return EXIT_BAD_INPUT
    if opts.log:
        opts = dataclasses.replace(opts, camera_in_torso=camera_mount(getattr(ns, "config", None)))
    try:
        return _run_motion(opts, cfg, course, keys, session, pending, realtime)
    finally:
        try:
            session.close()
        except Exception:  # noqa: BLE001 - closing is best effort; the process is leaving
            pass


def camera_mount(config: str | None) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """The camera's mount in the torso frame (position [m], quaternion wxyz) as the run's
    [camera] section sets it (the camera process reads the same section)."""
    cam = shared_config.load(CameraConfig, config, section="camera") if config else CameraConfig()
    T = cam.T_torso_cam()
    return tuple(float(v) for v in T[:3, 3]), tuple(float(v) for v in matrix_to_quat(T[:3, :3]))


def _run_motion(
    opts: MotionOptions,
    cfg: MotionNodeConfig,
    course: Course,
    keys,
    session,
    pending: dict,
    apply_realtime: Callable[[], dict],
) -> int:
    spent = controller_warm_up(cfg.controller)  # before the loop: its first ticks must not compile
    if spent > 2.0:
        print(f"[motion] compiled the tick's kernels in {spent:.1f} s (a cold cache)", flush=True)
    logger, log_error = open_motion_log(opts, cfg, course.to_json()) if opts.log else (None, None)
    node = MotionNode(opts, cfg, course, session, keys, logger)
    pending["node"] = node
    if pending["reason"]:  # a signal while starting
        node.request_stop(pending["reason"])
    node._status("starting")
    # this (main) thread runs the 500 Hz loop; after the session, whose threads must not inherit it
    node.realtime = apply_realtime()
    t0 = time.monotonic()
    sup = node.sup
    if not sup.shutdown:
        print(f"[motion] waiting up to {opts.wait_peers_s:g} s for vision and camera", flush=True)
    ok = not sup.shutdown and node.board.wait_for(
        ["vision", "camera"], ["ready", "running"], opts.wait_peers_s, stop=node.poll_control
    )
    if sup.shutdown or sup.operator_stop:
        print(
            f"[motion] stopped before walking ({sup.operator_stop or sup.stop_reason})",
            flush=True,
        )
    elif not ok:
        print(
            f"[motion] vision/camera not ready after {opts.wait_peers_s:.0f} s; walking starts only with plans",
            flush=True,
        )
        node.link_chain(0.0)  # no wait now; the recorder's subscriber is declared
    elif not node.link_chain(max(1.0, opts.wait_peers_s - (time.monotonic() - t0))):
        if not sup.shutdown:
            print(
                "[motion] vision/camera ready but not subscribed to the world state and the "
                "requests; the first requests may go unanswered",
                flush=True,
            )
    else:
        print(f"[motion] peers ready after {time.monotonic() - t0:.1f} s", flush=True)
    try:
        summary = node.run()
    except BaseException:
        if logger:
            logger.close()  # an exception in the run: still finish the file
        raise
    finally:
        try:
            node._status("stopped")
        except Exception:  # noqa: BLE001 - the session may be gone; the summary matters more
            pass
    if logger:
        logger.log_summary(summary)
        st = logger.close()
        summary["motion"]["log_files"] = st.get("files", [opts.log])
        summary["motion"]["log_bytes"] = st.get("bytes_on_disk")
        log_error = log_error or st.get("write_error")
    if opts.log:
        summary["motion"]["log_complete"] = log_error is None
        summary["motion"]["log_error"] = log_error
    written = (
        write_summary_or_stderr(opts.summary, summary, "stepstone motion") if opts.summary else True
    )
    print(
        f"[motion] result: {summary['result']}"
        + (f" ({summary['motion']['stop_reason']})" if summary["motion"]["stop_reason"] else "")
        + (f" ({summary['motion']['fall_reason']})" if summary["result"] == "fell" else "")
        + (f"; the log is incomplete: {log_error}" if log_error else ""),
        flush=True,
    )
    node.world.close()
    if not written:
        return EXIT_FAILED
    return EXIT_OK if summary["result"] == "completed" else EXIT_FAILED
