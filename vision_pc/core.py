"""The Vision PC without the bus — depth frame -> steppable map -> footstep plan (paper Fig. 2,
§IV–V); `vision_pc/node.py` wires it to Zenoh as the README's "Bus: keys and messages" and
"Two-process behaviour" say.

`VisionCore` is the protocol's state machine (newest map, lockstep wait for the frame of
`frame_world_seq`, `--no-replan`): messages in, messages out, clock injected, testable without
Zenoh. The conversions between bus messages and the stages' own types are `vision_pc/conversions.py`,
the rules for trusting a landing target the map cannot show `vision_pc/target_trust.py`.

Frames: a request arrives in motion's frame (its SDB, leg odometry); it is planned in the frame of the
map it uses (VIO) and answered in motion's again, through the torso pose both frames had at that map's
capture (`vision_pc/alignment.py`).

Realtime: every new frame is mapped (older unread frames are dropped by the mailbox), every new
request is planned at once on the newest map, with the planner's time budget as a cap. Lockstep: a
request waits (bounded) for the map of the frame rendered from its `frame_world_seq`; the planner is
seeded by (run seed, request seq) and stops on its sample budget only, so equal inputs give equal
footsteps.
"""

from __future__ import annotations

import collections
import dataclasses
import math
import os
import pickle
import statistics
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from shared import latency
from shared import messages as msgs
from sim.course import Course
from vision_pc.alignment import (
    plan_to_motion,
    request_to_map,
)
from vision_pc.conversions import (
    MapEntry,
    PlanTimings,
    failed_plan,
    footstep_array_from_plan,
    map_frame,
    map_summary_from_map,
    plan_request_from_msg,
    planner_seed,
)
from vision_pc.grid import SteppableMap, ground_truth_map
from vision_pc.known_ground import with_soles, with_standing_patch
from vision_pc.mapping import MappingConfig
from vision_pc.plan_types import Plan, PlannerConfig, PlanRequest
from vision_pc.planner import FootstepPlanner
from vision_pc.planner import warm_up as planner_warm_up
from vision_pc.remembered_ground import LandingMemory, recall_tracked
from vision_pc.target_trust import in_image, target_unobserved

PROCESS = "vision"
# [m] the landing stone found this far from where the swing's plans first saw it has moved: its
# target is tested on the map again, however little of it is in view (the tracking steps 1 cm)
LANDING_MOVED_M = 0.02
KNOWN_GROW_M = 0.025  # [m] a known foothold is filled this much larger: the validity margins (2 cm)
RECALL_BORDER_PX = (
    6.0  # [px] remembered ground this close to the image border counts as unseen (the raster thins)
)
EXIT_OK, EXIT_BAD_INPUT = 0, 2


@dataclass(frozen=True)
class VisionConfig:
    """The vision process (section [vision] of the run's config TOML)."""

    mapping: MappingConfig = field(default_factory=MappingConfig)
    planner: PlannerConfig = field(default_factory=PlannerConfig)
    realtime_time_budget_ms: float = 30.0  # planner cap in realtime; lockstep: sample budget only
    lockstep_frame_wait_s: float = 15.0  # lockstep: longest wait for the frame a request names
    maps_kept: int = 8  # recent maps kept by world seq (lockstep requests name one)
    map_summary_every: int = 3  # publish a MapSummary for every Nth map (the first included)
    summary_grid_resolution_m: float = 0.02  # MapSummary.grid_z cell size; 0 = no grid
    progress_period_s: float = 5.0  # one progress line (and one of problems) this often
    live_request_s: float = 0.1  # realtime: re-plan a swing request on newer maps for this long [s]

    def __post_init__(self) -> None:
        if self.maps_kept < 1 or self.map_summary_every < 0:
            raise ValueError("maps_kept must be >= 1 and map_summary_every >= 0")
        if self.lockstep_frame_wait_s <= 0 or self.realtime_time_budget_ms < 0:
            raise ValueError("lockstep_frame_wait_s must be > 0, realtime_time_budget_ms >= 0")
        if self.summary_grid_resolution_m < 0:
            raise ValueError("summary_grid_resolution_m must be >= 0")


# ---------------------------------------------------------------------------------------------
# Pure conversions: bus messages <-> stage types


def plan_hint(last: Plan | None, req: PlanRequest, near_m: float = 0.05) -> PlanRequest:
    """`req` with what the previous plan `last` (map frame) says about it: the footsteps that
    should follow its first one (in single support, the ones after the footstep the swing is
    landing on, with that footstep's safety as planned; standing, the ones after the footstep the
    stance foot stands on, or all of them if none was taken yet). Unchanged when the previous plan
    does not fit (another swing, another stance)."""

    def at(f, side: str, x: float, y: float) -> bool:
        return f.side == side and math.hypot(f.x - x, f.y - y) < near_m

    steps = () if last is None else last.footsteps
    out: tuple = ()
    if req.swing is not None:
        t = req.swing.target
        k = next((i for i, f in enumerate(steps) if at(f, req.swing.side, t[0], t[1])), None)
        if k is None:
            return req
        out = tuple(steps[k + 1 :])
        swing = dataclasses.replace(req.swing, planned_safety=float(last.safety[k]))
        req = dataclasses.replace(req, swing=swing)
    elif steps:
        s = req.stance_pose
        k = next((i for i, f in enumerate(steps) if at(f, req.stance_side, s[0], s[1])), None)
        if k is not None:
            out = tuple(steps[k + 1 :])
        elif steps[0].side != req.stance_side:
            out = tuple(steps)
    return dataclasses.replace(req, hint=tuple((f.side, f.x, f.y, f.z, f.yaw) for f in out))


@dataclass
class _Pending:
    request: msgs.PlanRequest
    received_ns: int
    deadline_ns: int


class VisionCore:
    """Maps frames and answers plan requests (README "Two-process behaviour"); returns the messages to publish.

    `on_frame` -> (MapSummary or None, answers), `on_request` -> answers, `expire` -> answers
    (lockstep requests whose frame never came). Never raises on a message: a failure becomes a
    "failed" FootstepArray (requests) or a counted error (frames).
    """

    def __init__(
        self,
        cfg: VisionConfig,
        course: Course | None,
        *,
        mode: str = "realtime",
        seed: int = 0,
        replan: bool = True,
        clock: Callable[[], int] = time.monotonic_ns,
        log: Callable[[str], None] | None = None,
    ):
        if mode not in ("realtime", "lockstep"):
            raise ValueError(f"mode {mode!r}: expected realtime or lockstep")
        self.cfg, self.mode, self.seed, self.replan = cfg, mode, int(seed), replan
        budget = 0.0 if mode == "lockstep" else cfg.realtime_time_budget_ms
        self.planner_cfg = dataclasses.replace(cfg.planner, time_budget_ms=budget)
        self.planner = FootstepPlanner(self.planner_cfg)
        self._last_plan: Plan | None = None  # the newest plan, map frame (the next one's hint)
        self._memo: tuple | None = None  # (grid, request, plan) of the newest plan
        self._soled: tuple = ()  # (map entry, soles, the map with them): known_ground.with_soles
        # the last map planned on, with the soles (vision_pc/remembered_ground.py), its entry,
        # and (entry, the regions recalled, the entry's map with them)
        self._memory: SteppableMap | None = None
        self._memory_entry: MapEntry | None = None
        self._memory_of: tuple[SteppableMap, tuple] | None = (
            None  # the base and soles it was made of
        )
        self._recalled: tuple = ()
        # the swing's landing stone as its first map knew it, and how far it was found moved
        self._landing_memory = LandingMemory()
        self.goal = (float(course.goal[0]), float(course.goal[1])) if course is not None else None
        self._clock = clock
        # stamps are on a clock motion may share (one host) only when this is time.monotonic_ns
        self.clock_domain = latency.clock_domain() if clock is time.monotonic_ns else ""
        self._log = log or (lambda _s: None)
        self.newest: MapEntry | None = None
        self._by_world: collections.OrderedDict[int, MapEntry] = collections.OrderedDict()
        self.pending: _Pending | None = None
        self._held: dict[int, tuple[Plan, MapEntry | None]] = {}  # --no-replan: plan per step
        # (step index, first footstep) of the newest answer during a swing: the landing motion holds
        # from then on (`_live_request`)
        self._newest_landing: tuple[int, msgs.Footstep] | None = None
        self._seq_steps = 0
        self._seq_summary = 0
        # counters and recent timings [ms] for the progress line
        self.frames = self.maps = self.empty_maps = self.frame_errors = 0
        self.plans = self.failed = self.partial = self.resent = self.superseded = 0
        self.timeouts = 0
        self.map_replans = 0  # realtime: answers to the live swing request on a newer map
        self.frame_offset_m = 0.0  # map frame <-> motion's frame, at the last plan [m]
        self._live: tuple[msgs.PlanRequest, int] | None = None  # realtime: the swing's last request
        self.map_ms: collections.deque[float] = collections.deque(maxlen=300)
        self.plan_ms: collections.deque[float] = collections.deque(maxlen=300)
        self.last_error = ""
        self.last_failure = ""  # why the last failed plan failed
        self.last_empty = ""  # why the last empty map is empty

    # ---- frames -----------------------------------------------------------------------------
    def on_frame(
        self, frame: msgs.DepthFrame, received_ns: int
    ) -> tuple[msgs.MapSummary | None, list[msgs.FootstepArray]]:
        """Map a new frame (paper §IV); answer a lockstep request that waited for it."""
        del received_ns
        self.frames += 1
        try:
            entry = map_frame(frame, self.cfg.mapping, self._clock)
        except Exception as e:  # noqa: BLE001 - a frame that decoded but cannot be mapped
            self.frame_errors += 1
            self.last_error = f"frame {frame.seq}: {type(e).__name__}: {e}"
            self._log(f"cannot map depth frame {frame.seq}: {type(e).__name__}: {e}")
            return None, []
        self.maps += 1
        if entry.grid.is_empty:
            self.empty_maps += 1
            self.last_empty = f"frame {frame.seq}: {entry.grid.reason or 'no steppable cell'}"
        self.map_ms.append(entry.mapping_ns * 1e-6)
        self.newest = entry
        if entry.world_seq is not None:
            self._by_world[entry.world_seq] = entry
            self._by_world.move_to_end(entry.world_seq)
            while len(self._by_world) > self.cfg.maps_kept:
                self._by_world.popitem(last=False)
        summary = None
        every = self.cfg.map_summary_every
        if every and (self.maps - 1) % every == 0:
            self._seq_summary += 1
            summary = map_summary_from_map(
                entry,
                seq=self._seq_summary,
                publish_ns=self._clock(),
                grid_resolution_m=self.cfg.summary_grid_resolution_m,
            )
        out = []
        p = self.pending
        if p is not None and p.request.frame_world_seq == entry.world_seq:
            self.pending = None
            out.append(self._answer(p.request, p.received_ns, entry))
        live = self._live_request()
        if live is not None:
            self.map_replans += 1
            out.append(self._answer(live[0], live[1], entry))
        return summary, out

    def _live_request(self) -> tuple[msgs.PlanRequest, int] | None:
        """Realtime: the swing's last request, its remaining time advanced to now, while it can still
        change the landing (paper §VI: re-plan on each new map during the swing, not only when asked).

        Planning on every new map rather than waiting for the next request takes up to one request
        period off the capture -> SDB latency. None in lockstep (requests name their frame),
        without replanning, in double support, and for a request older than `live_request_s`."""
        if self._live is None or self.mode != "realtime" or not self.replan:
            return None
        req, received_ns = self._live
        age_s = (self._clock() - received_ns) * 1e-9
        remaining = req.swing_remaining_s - age_s
        if age_s > self.cfg.live_request_s or remaining < self.planner_cfg.reach.retarget_lock_s:
            self._live = None
            return None
        # the newest answer's landing, not the request's: keep_bonus must not pull a re-plan back to
        # a target motion already left (docs/architecture.md, "Measured defaults")
        newest = self._newest_landing
        if newest is not None and newest[0] == req.step_index and req.target is not None:
            req = dataclasses.replace(req, target=newest[1])
        return dataclasses.replace(req, swing_remaining_s=remaining), received_ns

    # ---- requests ---------------------------------------------------------------------------
    def on_request(self, req: msgs.PlanRequest, received_ns: int) -> list[msgs.FootstepArray]:
        """Plan now on the newest map (realtime), or on the map of `frame_world_seq` once it
        exists (lockstep); with replanning off, a swing refresh gets the step's plan again."""
        if not self.replan and req.reason == "swing_refresh":
            held = self._held.get(req.step_index)
            if held is not None:
                self.resent += 1
                plan, entry = held
                return [self._publishable(plan, req, received_ns, 0, entry)]
        live = req.phase == "single" and req.target is not None and req.swing_side is not None
        self._live = (req, received_ns) if live else None
        w = req.frame_world_seq
        if self.mode == "lockstep" and w is not None:
            entry = self._by_world.get(w)
            if entry is None:
                if self.pending is not None:
                    self.superseded += 1
                    self._log(
                        f"request {self.pending.request.seq} superseded by {req.seq} before its "
                        f"frame (world seq {self.pending.request.frame_world_seq}) came"
                    )
                wait_ns = int(self.cfg.lockstep_frame_wait_s * 1e9)
                self.pending = _Pending(req, received_ns, received_ns + wait_ns)
                return []
            return [self._answer(req, received_ns, entry)]
        return [self._answer(req, received_ns, self.newest)]

    def expire(self) -> list[msgs.FootstepArray]:
        """Answer "failed" to a lockstep request whose frame did not come in time."""
        p = self.pending
        if p is None or self._clock() < p.deadline_ns:
            return []
        self.pending = None
        self.timeouts += 1
        s = self.cfg.lockstep_frame_wait_s
        reason = f"no_frame: no depth frame of world seq {p.request.frame_world_seq} within {s:g} s"
        self._log(f"request {p.request.seq}: {reason}")
        return [self._publishable(failed_plan(reason), p.request, p.received_ns, 0, None)]

    def next_deadline_s(self) -> float | None:
        """Seconds until the pending lockstep request expires (None: nothing pending)."""
        if self.pending is None:
            return None
        return max(0.0, (self.pending.deadline_ns - self._clock()) * 1e-9)

    def _grid_with_soles(
        self, entry: MapEntry, mreq: msgs.PlanRequest, known: tuple = ()
    ) -> SteppableMap:
        """The entry's map with the ground seen before that it cannot see, the soles on the ground
        and the `known` footholds (x, y, z, yaw) added (vision_pc/remembered_ground.py,
        vision_pc/known_ground.py), once per map and stance."""
        feet = self._feet(mreq)
        soles = feet + tuple(known)
        if self._soled and self._soled[0] is entry and self._soled[1] == soles:
            return self._soled[2]
        base = self._with_memory(entry, feet, *self._landing(mreq))
        # the known footholds first: a sole the camera cannot see join to then finds its plane
        mem = self._memory_of
        if not known and mem is not None and mem[0] is base and mem[1] == feet:
            self._soled = (
                entry,
                soles,
                self._memory,
            )  # the memory is this map: made once, not twice
            return self._memory
        grid = with_soles(base, soles[len(feet) :], grow_m=KNOWN_GROW_M) if known else base
        grid = with_soles(grid, feet)
        self._soled = (entry, soles, grid)
        return grid

    @staticmethod
    def _feet(mreq: msgs.PlanRequest) -> tuple:
        """The soles on the ground (x, y, z, yaw): the stance foot, and the other one if it stands."""
        feet = [mreq.stance] + ([mreq.other_foot] if mreq.other_foot is not None else [])
        return tuple((f.x, f.y, f.z, f.yaw) for f in feet)

    @staticmethod
    def _landing(mreq: msgs.PlanRequest) -> tuple[tuple[float, float] | None, int]:
        """The swing's landing target (x, y) in the map frame (None out of a swing), its step."""
        t = mreq.target if mreq.swing_pos is not None else None
        return (None if t is None else (t.x, t.y)), mreq.step_index

    def _landing_moved(self, entry: MapEntry, mreq: msgs.PlanRequest) -> bool:
        """Whether the swing's landing stone was found moved since the swing's first map."""
        self._with_memory(entry, self._feet(mreq), *self._landing(mreq))
        lm = self._landing_memory
        return lm.step == mreq.step_index and math.hypot(*lm.shift) >= LANDING_MOVED_M

    def _with_memory(
        self,
        entry: MapEntry,
        feet: tuple,
        target: tuple[float, float] | None = None,
        step: int = -1,
    ) -> SteppableMap:
        """The entry's map with the remembered ground in it (the standing patch on the first map
        planned on); the memory moves on to it, soles included, when the entry is a newer one.

        Remembered: the stone of the swing's landing target as the swing's first map knew it,
        found again where it moved (`LandingMemory`, which keeps that shift)."""
        first = self._memory is None
        wanted: list[int] = []
        ref = None
        if not first and target is not None:
            ref, region = self._landing_memory.region_for(step, self._memory, target)
            if region >= 0:
                wanted.append(region)
        key = (step if ref is not None else None, tuple(wanted))  # one reference per swing
        if self._recalled and self._recalled[0] is entry and self._recalled[1] == key:
            return self._recalled[2]
        if entry.T_world_cam is not None and entry.intrinsics is not None:

            def in_view(pts: np.ndarray) -> np.ndarray:
                return in_image(entry, pts, RECALL_BORDER_PX)

        else:  # no camera pose: nothing is known to be in view

            def in_view(pts: np.ndarray) -> np.ndarray:
                return np.zeros(len(pts), bool)

        base, moved = (
            recall_tracked(ref, entry.grid, in_view, wanted, wanted) if wanted else (entry.grid, {})
        )
        if wanted:
            self._landing_memory.found(moved)
        if first:
            base = with_standing_patch(base, feet)
        self._recalled = (entry, key, base)
        if self._memory_entry is None or entry.frame_seq > self._memory_entry.frame_seq:
            self._memory, self._memory_entry = with_soles(base, feet), entry
            self._memory_of = (base, feet)
        return base

    def _answer(
        self, req: msgs.PlanRequest, received_ns: int, entry: MapEntry | None
    ) -> msgs.FootstepArray:
        t0 = self._clock()
        if entry is None:
            plan = failed_plan("no_map: no depth frame has been mapped yet")
        else:
            try:
                # plan in the map's frame, answer in motion's (vision_pc/alignment.py)
                mreq = request_to_map(req, entry.align)
                preq = plan_request_from_msg(
                    mreq, seed=planner_seed(self.seed, req.seq), default_goal=self.goal
                )
                t = mreq.target
                if (
                    preq.swing is not None
                    and t is not None
                    and not self._landing_moved(entry, mreq)
                    and target_unobserved(entry, (t.x, t.y, t.z, t.yaw), mreq.swing_pos)
                ):
                    preq = dataclasses.replace(
                        preq, swing=dataclasses.replace(preq.swing, trusted=True)
                    )
                hinted = plan_hint(self._last_plan, preq)
                # footholds planned on earlier maps that this one cannot see all of, while what
                # it does see of them still holds: ground known from before (trust the hidden,
                # believe the visible), so a plan keeps a way it found when it comes close
                known = tuple(
                    h[1:5]
                    for h in hinted.hint
                    if target_unobserved(entry, tuple(h[1:5]), mreq.swing_pos)
                )
                grid = self._grid_with_soles(entry, mreq, known)
                memo = self._memo
                if memo is not None and memo[0] is grid and memo[1] == preq:
                    plan = memo[2]  # the same question on the same map: the same answer
                else:
                    plan = self.planner.plan(grid, hinted)
                    self._memo = (grid, preq, plan)
                if plan.found:
                    self._last_plan = plan
                dump_dir = os.environ.get("STEPSTONE_DUMP_FAILED")
                if dump_dir and (
                    plan.reason
                    or len(plan.footsteps) < self.planner_cfg.max_footsteps
                    or os.environ.get("STEPSTONE_DUMP_ALL")
                ):
                    os.makedirs(dump_dir, exist_ok=True)
                    with open(f"{dump_dir}/fail-{req.seq}.pkl", "wb") as fh:
                        pickle.dump((req, hinted, entry, grid), fh)
                self.frame_offset_m = entry.align.offset_m
                plan = plan_to_motion(plan, entry.align, req.target)
            except Exception as e:  # noqa: BLE001 - never let one request kill the process
                self.last_error = f"request {req.seq}: {type(e).__name__}: {e}"
                self._log(f"planning failed on request {req.seq}: {type(e).__name__}: {e}")
                plan = failed_plan(f"internal: {type(e).__name__}: {e}")
        planning_ns = self._clock() - t0
        self.plans += 1
        self.plan_ms.append(planning_ns * 1e-6)
        if req.reason != "swing_refresh":
            self._held = {req.step_index: (plan, entry)}
        return self._publishable(plan, req, received_ns, planning_ns, entry)

    def _publishable(
        self,
        plan: Plan,
        req: msgs.PlanRequest,
        received_ns: int,
        planning_ns: int,
        entry: MapEntry | None,
    ) -> msgs.FootstepArray:
        self._seq_steps += 1
        timings = PlanTimings(received_ns, self._clock(), planning_ns, entry)
        arr = footstep_array_from_plan(
            plan,
            req,
            timings,
            seq=self._seq_steps,
            max_footsteps=self.planner_cfg.max_footsteps,
            clock_domain=self.clock_domain,
        )
        if (
            req.phase == "single"
            and req.target is not None
            and arr.footsteps
            and arr.footsteps[0].side == req.swing_side
        ):
            self._newest_landing = (req.step_index, arr.footsteps[0])
        self.failed += arr.status == "failed"
        self.partial += arr.status == "partial"
        if arr.status == "failed":
            self.last_failure = f"request {req.seq}: {arr.reason}"
        return arr

    # ---- reporting ----------------------------------------------------------------------------
    def progress(self) -> str:
        def p50(d: collections.deque[float]) -> str:
            return f"{statistics.median(d):.1f}" if d else "-"

        return (
            f"frames {self.frames}, maps {self.maps} (empty {self.empty_maps}), plans {self.plans} "
            f"(failed {self.failed}, partial {self.partial}, resent {self.resent}, "
            f"on new maps {self.map_replans}), "
            f"p50 mapping {p50(self.map_ms)} ms, planning {p50(self.plan_ms)} ms, "
            f"map-motion frames {100 * self.frame_offset_m:.1f} cm apart"
        )

    def problems(self) -> str:
        """The last failed plan's and empty map's reasons (for the progress line)."""
        parts = [f"last failed plan: {self.last_failure[:120]}"] if self.last_failure else []
        if self.last_empty:
            parts.append(f"last empty map: {self.last_empty[:80]}")
        return "; ".join(parts)

    def warm_up(self, course: Course) -> None:
        """The planner's compiled kernels (planner.warm_up: double support and mid-swing) and one
        plan on the course's ground truth (imports, first-call costs), before "ready"."""
        planner_warm_up()
        x, y, yaw = course.start
        g = ground_truth_map(course.blocks, (x, y, yaw), (-0.3, 1.7), (-0.5, 0.5))
        self.planner.plan(g, PlanRequest("right", (x, y - 0.1, 0.0, yaw), None, self.goal, 0))


# ---------------------------------------------------------------------------------------------
# The process
