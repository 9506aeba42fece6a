"""The Vision PC's conversions between bus messages and its stages' own types: a depth frame to
mapping inputs and a map (`map_frame`, `MapEntry`), a plan request to the planner's, a plan to a
footstep array, a map to its summary for the recorder. Pure functions, no bus."""

from __future__ import annotations

import math
import os
import pickle
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from robot.geometry import base_pose_of, pose_matrix
from robot.pinhole import Intrinsics
from shared import codec
from shared import messages as msgs
from vision_pc.alignment import (
    FrameAlignment,
    alignment_from_frame,
)
from vision_pc.grid import SteppableMap
from vision_pc.mapping import MappingConfig, build_map
from vision_pc.plan_types import Plan, PlanRequest, SwingState

DEPTH_SCALE_M = 0.001  # DepthFrame.depth is uint16 millimetres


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
