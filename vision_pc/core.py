"""The Vision PC without the bus — depth frame -> steppable map -> footstep plan (paper Fig. 2,
§IV–V); `vision_pc/node.py` wires it to Zenoh as the README's "Bus: keys and messages" and
"Two-process behaviour" say.

Two layers, both testable without Zenoh:
- pure conversions between bus messages and the stages' own types: `mapping_inputs_from_frame`,
  `plan_request_from_msg`, `footstep_array_from_plan`, `map_summary_from_map`, `planner_seed`;
- `VisionCore`: the protocol's state machine (newest map, lockstep wait for the frame of
  `frame_world_seq`, `--no-replan`), messages in, messages out, clock injected.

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

from robot import SOLE_LENGTH_M, SOLE_WIDTH_M
from robot.geometry import base_pose_of, pose_matrix
from robot.pinhole import Intrinsics
from shared import codec, latency
from shared import messages as msgs
from sim.course import Course
from vision_pc.alignment import (
    FrameAlignment,
    alignment_from_frame,
    plan_to_motion,
    request_to_map,
)
from vision_pc.grid import SteppableMap, ground_truth_map
from vision_pc.known_ground import with_soles, with_standing_patch
from vision_pc.mapping import MappingConfig, build_map
from vision_pc.plan_types import Plan, PlannerConfig, PlanRequest, SwingState
from vision_pc.planner import FootstepPlanner
from vision_pc.planner import warm_up as planner_warm_up
from vision_pc.remembered_ground import LandingMemory, recall_tracked

PROCESS = "vision"
DEPTH_SCALE_M = 0.001  # DepthFrame.depth is uint16 millimetres
TRUST_MARGIN_M = 0.01  # [m] a trusted target's visible part must hold this far beyond its sole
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


def depth_u16_to_m(depth: np.ndarray, scale_m: float = DEPTH_SCALE_M) -> np.ndarray:
    """uint16 depth counts -> float32 metres (0 stays 0 = no return)."""
    return np.asarray(depth, dtype=np.float32) * np.float32(scale_m)


def intrinsics_from_msg(k: msgs.Intrinsics) -> Intrinsics:
    return Intrinsics(k.width, k.height, k.fx, k.fy, k.cx, k.cy)


def mapping_inputs_from_frame(
    frame: msgs.DepthFrame,
) -> tuple[np.ndarray, Intrinsics, np.ndarray, tuple[float, float, float]]:
    """A DepthFrame as `build_map` inputs: depth [m], intrinsics, 4x4 optical frame in world (VIO)
    and the base pose (x, y, yaw) of the torso at capture (VIO): the map frame (paper §IV)."""
    depth = depth_u16_to_m(frame.depth)
    T_world_cam = pose_matrix(frame.camera.pos, frame.camera.quat)
    base = base_pose_of(pose_matrix(frame.base.pos, frame.base.quat))
    return depth, intrinsics_from_msg(frame.intrinsics), T_world_cam, base


def planner_seed(run_seed: int, request_seq: int) -> int:
    """The planner's seed for one request: a hash of (run seed, request seq), >= 0."""
    ss = np.random.SeedSequence([int(run_seed) & 0xFFFFFFFFFFFFFFFF, int(request_seq)])
    return int(ss.generate_state(1, np.uint64)[0] & np.uint64(2**63 - 1))


def plan_request_from_msg(
    msg: msgs.PlanRequest, *, seed: int = 0, default_goal: tuple[float, float] | None = None
) -> PlanRequest:
    """A bus PlanRequest as the planner's request (paper §III gait event -> Alg. 1 input).

    The stance foot is the tree's root. In single support with a landing target the swing is
    passed on (first footstep = that swing's landing; `swing_pos` missing: the target's xy).
    The goal is the request's, else `default_goal` (the course's). `seed` is the planner seed.
    """
    st = msg.stance
    swing = None
    if msg.phase == "single" and msg.swing_side is not None and msg.target is not None:
        t = msg.target
        xy = (msg.swing_pos[0], msg.swing_pos[1]) if msg.swing_pos is not None else (t.x, t.y)
        swing = SwingState(msg.swing_side, xy, (t.x, t.y, t.z, t.yaw), msg.swing_remaining_s)
    goal = (msg.goal.x, msg.goal.y) if msg.goal is not None else default_goal
    return PlanRequest(st.side, (st.x, st.y, st.z, st.yaw), swing, goal, seed)


@dataclass(frozen=True)
class MapEntry:
    """A built map and where it came from (stamps: monotonic ns of the Vision PC host)."""

    grid: SteppableMap
    frame_seq: int
    world_seq: int | None
    sim_time_s: float
    capture_ns: int  # DepthFrame.stamp_ns (camera clock = this host's)
    mapping_ns: int  # compute of the map
    ready_ns: int  # when the map was done
    valid_pixels: int
    T_world_cam: np.ndarray | None = None  # optical frame in world at capture (VIO)
    intrinsics: Intrinsics | None = None
    align: FrameAlignment = field(default_factory=FrameAlignment)  # map -> motion's frame


@dataclass(frozen=True)
class PlanTimings:
    """Stamps of one answer (vision clock, monotonic ns) and the map it used (None: no map)."""

    received_ns: int  # request receipt
    publish_ns: int
    planning_ns: int
    map: MapEntry | None = None


def failed_plan(reason: str) -> Plan:
    """A Plan that carries only why there is none."""
    return Plan((), (), 0, 0.0, reason=reason)


def footstep_array_from_plan(
    plan: Plan,
    request: msgs.PlanRequest,
    timings: PlanTimings,
    *,
    seq: int,
    max_footsteps: int = 4,
    clock_domain: str = "",
) -> msgs.FootstepArray:
    """The bus answer to `request`: the plan's footsteps (paper Alg. 1 output) with the request echo
    and the vision-clock durations of INTERFACES.md §3 (all clamped at 0).

    status: "ok" (max_footsteps found), "partial" (fewer, still a valid path), "failed" (none;
    `reason` says why, the footstep list is empty). `clock_domain`: the clock of the stamps
    (`messages.clock_domain()`; "" when they are not time.monotonic_ns).
    """
    m = timings.map
    steps: tuple[msgs.Footstep, ...] = ()
    safety: tuple[float, ...] = ()
    if plan.found and plan.footsteps:
        steps = tuple(
            msgs.Footstep(side=f.side, x=f.x, y=f.y, z=f.z, yaw=f.yaw) for f in plan.footsteps
        )[: msgs.MAX_FOOTSTEPS]
        safety = tuple(float(s) for s in plan.safety)[: len(steps)]
        if len(steps) >= max_footsteps:
            status, reason = "ok", ""
        else:
            status, reason = "partial", f"{len(steps)} of {max_footsteps} footsteps"
    else:
        status, reason = "failed", plan.reason or "no plan"
    score = float(plan.objective) if steps and math.isfinite(plan.objective) else 0.0
    pub = timings.publish_ns
    return msgs.FootstepArray(
        seq=seq,
        stamp_ns=pub,
        sim_time_s=m.sim_time_s if m is not None else 0.0,
        request_seq=request.seq,
        request_stamp_ns=request.stamp_ns,
        request_sim_time_s=request.sim_time_s,
        frame_seq=m.frame_seq if m is not None else None,
        request_to_publish_ns=max(0, pub - timings.received_ns),
        planning_ns=max(0, timings.planning_ns),
        mapping_ns=max(0, m.mapping_ns) if m is not None else None,
        capture_to_map_ns=max(0, m.ready_ns - m.capture_ns) if m is not None else None,
        frame_age_ns=max(0, pub - m.capture_ns) if m is not None else None,
        footsteps=steps,
        safety=safety,
        score=score,
        samples=max(0, int(plan.samples)),
        status=status,
        reason=reason[: codec.MAX_TEXT_LEN],
        clock_domain=clock_domain,
        target_invalid=bool(steps) and plan.target_valid is False,
    )


def _unit(v: tuple[float, float, float]) -> tuple[float, float, float]:
    n = math.sqrt(sum(x * x for x in v))
    if not (n > 0 and math.isfinite(n)):
        return (0.0, 0.0, 1.0)
    return (v[0] / n, v[1] / n, v[2] / n)


def world_height_grid(
    grid: SteppableMap, resolution_m: float, max_cells: int = 512
) -> tuple[np.ndarray, tuple[float, float]] | None:
    """The map's heights resampled on a world-aligned grid (MapSummary.grid_z convention: cell
    (i, j) centred at origin + ((i + 0.5) r, (j + 0.5) r), NaN = not steppable); None if empty."""
    if grid.region.size == 0 or resolution_m <= 0:
        return None
    ny, nx = grid.region.shape
    r0 = grid.resolution_m
    cx = np.array([grid.x_min_m, grid.x_min_m + nx * r0])
    cy = np.array([grid.y_min_m, grid.y_min_m + ny * r0])
    corners = grid.map_to_world(np.stack(np.meshgrid(cx, cy), -1).reshape(-1, 2))
    lo, hi = corners.min(0), corners.max(0)
    n_x = min(max(int(math.ceil((hi[0] - lo[0]) / resolution_m)), 1), max_cells)
    n_y = min(max(int(math.ceil((hi[1] - lo[1]) / resolution_m)), 1), max_cells)
    xs = lo[0] + (np.arange(n_x) + 0.5) * resolution_m
    ys = lo[1] + (np.arange(n_y) + 0.5) * resolution_m
    xy = np.stack(np.meshgrid(xs, ys, indexing="ij"), -1)
    z = grid.height_at(xy).astype(np.float32)
    return z, (float(lo[0]), float(lo[1]))


def map_summary_from_map(
    entry: MapEntry, *, seq: int, publish_ns: int, grid_resolution_m: float = 0.0
) -> msgs.MapSummary:
    """What mapping made of one frame (paper §IV) for the recorder: regions (plane height and
    normal, convex outline, area), stage timings, and optionally a coarse world-aligned height grid.

    `points` is the number of valid depth pixels of the frame (the mapping stage does not report
    how many of them survived its region-of-interest crop)."""
    g = entry.grid
    res2 = g.resolution_m**2
    regions = []
    for r in g.regions[: msgs.MAX_REGIONS]:
        outline = np.asarray(r.outline_xy, dtype=np.float64).reshape(-1, 2)
        if len(outline) < 3 or not np.isfinite(outline).all() or not math.isfinite(r.height_m):
            continue
        regions.append(
            msgs.Region(
                id=int(r.id),
                height_m=float(r.height_m),
                normal=_unit(tuple(float(v) for v in r.normal)),  # type: ignore[arg-type]
                outline=outline[: msgs.MAX_POLYGON_VERTICES],
                area_m2=float(r.n_cells * res2),
            )
        )
    stage_ns = {
        str(k)[: codec.MAX_NAME_LEN]: max(0, int(round(v * 1e6)))
        for k, v in g.timings_ms.items()
        if k != "total" and math.isfinite(v)
    }
    hz = world_height_grid(g, grid_resolution_m) if grid_resolution_m > 0 else None
    return msgs.MapSummary(
        seq=seq,
        stamp_ns=publish_ns,
        sim_time_s=entry.sim_time_s,
        frame_seq=entry.frame_seq,
        capture_stamp_ns=entry.capture_ns,
        mapping_ns=max(0, entry.mapping_ns),
        stage_ns=dict(list(stage_ns.items())[:32]),
        points=entry.valid_pixels,
        regions=tuple(regions),
        grid_z=hz[0] if hz is not None else None,
        grid_origin_xy=hz[1] if hz is not None else (0.0, 0.0),
        grid_resolution_m=grid_resolution_m if hz is not None else 0.0,
    )


def map_frame(frame: msgs.DepthFrame, cfg: MappingConfig, clock: Callable[[], int]) -> MapEntry:
    """Build the map of one DepthFrame (paper §IV) and stamp it."""
    t0 = clock()
    depth, k, T_world_cam, base = mapping_inputs_from_frame(frame)
    grid = build_map(depth, k, T_world_cam, base, cfg, frame_seq=frame.seq, stamp_ns=frame.stamp_ns)
    ready = clock()
    dump_dir = os.environ.get("STEPSTONE_DUMP_FAILED")
    if dump_dir:  # README "Development": mapping inputs for offline reproduction
        os.makedirs(dump_dir, exist_ok=True)
        with open(f"{dump_dir}/frame-{frame.seq}.pkl", "wb") as fh:
            pickle.dump((depth, k, T_world_cam, base), fh)
    total = grid.timings_ms.get("total")
    mapping_ns = (
        int(round(total * 1e6)) if total is not None and math.isfinite(total) else ready - t0
    )
    return MapEntry(
        grid,
        frame.seq,
        frame.world_seq,
        frame.sim_time_s,
        frame.stamp_ns,
        mapping_ns,
        ready,
        int(np.count_nonzero(frame.depth)),
        T_world_cam,
        k,
        alignment_from_frame(frame),
    )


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


def _sole_points(
    x: float,
    y: float,
    z: float,
    yaw: float,
    nx: int = 7,
    ny: int = 4,
    sole: tuple[float, float] = (SOLE_LENGTH_M, SOLE_WIDTH_M),
) -> np.ndarray:
    """(nx * ny, 3) points spread over a sole's rectangle (edges included), world frame."""
    u = np.linspace(-sole[0] / 2, sole[0] / 2, nx)
    v = np.linspace(-sole[1] / 2, sole[1] / 2, ny)
    uu, vv = (a.ravel() for a in np.meshgrid(u, v))
    c, s_ = math.cos(yaw), math.sin(yaw)
    return np.stack([x + c * uu - s_ * vv, y + s_ * uu + c * vv, np.full(uu.shape, z)], -1)


def _hidden_by_foot(
    entry: MapEntry,
    pts: np.ndarray,
    yaw: float,
    swing_pos: tuple[float, float, float],
    foot_half_m: tuple[float, float, float],
) -> np.ndarray:
    """Which of `pts` the swing foot (a box at `swing_pos`, turned by `yaw`) hides from the camera."""
    sx, sy, sz = (float(v) for v in swing_pos)
    cam = entry.T_world_cam[:3, 3]
    # the segment camera -> point in the foot box's frame (axes along the target's yaw)
    c, s_ = math.cos(yaw), math.sin(yaw)
    rot = np.array([[c, s_, 0.0], [-s_, c, 0.0], [0.0, 0.0, 1.0]])
    hx, hy, hz = foot_half_m
    centre = np.array([sx, sy, sz + hz])
    o = rot @ (cam - centre)
    d = (pts - cam) @ rot.T
    half = np.array([hx, hy, hz])
    with np.errstate(divide="ignore", invalid="ignore"):
        t0 = (-half - o) / d
        t1 = (half - o) / d
    lo = np.nanmax(np.minimum(t0, t1), axis=1)
    hi = np.nanmin(np.maximum(t0, t1), axis=1)
    return (lo <= hi) & (hi > 0.0) & (lo < 0.98)


def _in_image(entry: MapEntry, pts: np.ndarray, margin_px: float) -> np.ndarray:
    """Which of `pts` project into the map's image at least `margin_px` inside its border."""
    R, t = entry.T_world_cam[:3, :3], entry.T_world_cam[:3, 3]
    pc = (pts - t) @ R  # world -> optical frame (x right, y down, z forward)
    k = entry.intrinsics
    with np.errstate(divide="ignore", invalid="ignore"):
        u = k.fx * pc[:, 0] / pc[:, 2] + k.cx
        v = k.fy * pc[:, 1] / pc[:, 2] + k.cy
    return (
        (pc[:, 2] > 0.05)
        & (u >= margin_px)
        & (u <= k.width - 1 - margin_px)
        & (v >= margin_px)
        & (v <= k.height - 1 - margin_px)
    )


def _visible_part_holds(entry: MapEntry, pts: np.ndarray, z: float) -> bool:
    """Every one of `pts` (seen by the camera) lies on one steppable region at height `z`."""
    if len(pts) == 0:
        return True
    rid, h, _ = entry.grid.query(pts[:, :2])
    return bool((rid >= 0).all() and (rid == rid[0]).all() and np.all(np.abs(h - z) < 0.03))


def target_hidden_by_swing(
    entry: MapEntry,
    target: tuple[float, float, float, float],
    swing_pos: tuple[float, float, float],
    *,
    foot_half_m: tuple[float, float, float] = (0.15, 0.10, 0.08),
) -> bool:
    """Whether the landing target fails on this map only where the swing foot hides it.

    Late in a swing the foot passes between the head camera and the ground it is about to land on,
    so the map has a hole exactly at the target: *unobserved*, not unsafe (like a target out of
    view). Re-targeting because of it sends the foot elsewhere at the worst moment (measured on
    narrow-path: 13 cm moves at 65 % of the swing, then falls). Points over the target's sole are
    tested for a line of sight from the camera through a box around the swing foot (turned like the
    target, grown for the ankle and the mapping's edge erosion); True when some are hidden and every
    visible one still lies on one steppable region at the target's height. A stone that really moved
    leaves visible points off it, so its target is not trusted.
    """
    if entry.T_world_cam is None or entry.intrinsics is None:
        return False
    x, y, z, yaw = (float(v) for v in target)
    pts = _sole_points(x, y, z, yaw)
    hidden = _hidden_by_foot(entry, pts, yaw, swing_pos, foot_half_m)
    return bool(hidden.any()) and _visible_part_holds(entry, pts[~hidden], z)


def target_unobserved(
    entry: MapEntry,
    target: tuple[float, float, float, float],
    swing_pos: tuple[float, float, float] | None,
    *,
    border_px: float = 6.0,
    foot_half_m: tuple[float, float, float] = (0.15, 0.10, 0.08),
) -> bool:
    """Whether the planner should trust the landing target rather than this map: part of its sole
    is unobserved (outside the image, or within `border_px` of its border where the raster thins,
    or hidden by the swing foot) and every part the camera does see still lies on one steppable
    region at the target's height. Trust the hidden, believe the visible: a stone that moved while
    the target was leaving the view (late in a swing the camera loses the ground just ahead of the
    torso) shows its shifted edge on the part still in view, and is not trusted."""
    if entry.T_world_cam is None or entry.intrinsics is None:
        return False
    x, y, z, yaw = (float(v) for v in target)
    # the sole a margin larger: a visible part at the stone's very edge already shows it moved
    sole = (SOLE_LENGTH_M + 2 * TRUST_MARGIN_M, SOLE_WIDTH_M + 2 * TRUST_MARGIN_M)
    pts = _sole_points(x, y, z, yaw, nx=9, ny=5, sole=sole)
    unseen = ~_in_image(entry, pts, border_px)
    if swing_pos is not None:
        unseen |= _hidden_by_foot(entry, pts, yaw, swing_pos, foot_half_m)
    return bool(unseen.any()) and _visible_part_holds(entry, pts[~unseen], z)


# ---------------------------------------------------------------------------------------------
# The protocol's state machine, without the bus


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
                return _in_image(entry, pts, RECALL_BORDER_PX)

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
