"""What the processes say to each other (paper Fig. 2: Vision PC <-> Motion PC), as msgpack messages
declared with the specs of `shared.codec` (the wire format and its strictness are described there).

Every message carries ``stamp_ns``, the time it was made on its sender's clock, and the simulation
time ``sim_time_s``; `shared.latency` builds the latencies from them without comparing two hosts'
clocks.

Frames and units: SI, world frame x forward, y left, z up; quaternions are (w, x, y, z) unit
quaternions; yaw in rad about z; sides are "left" / "right".
"""

from __future__ import annotations

import numpy as np

from robot.side import SIDE_NAMES
from shared.codec import (
    INT64_MAX,
    MAX_NAME_LEN,
    MAX_TEXT_LEN,
    Array,
    Bool,
    Int,
    Message,
    Nested,
    Opt,
    Real,
    Seq,
    Table,
    Text,
    Vec,
    message,
    record,
)

MAX_FOOTSTEPS = 16  # paper §V plans at most 4; the wire bound leaves room
MAX_BLOCKS = 256
MAX_REGIONS = 256
MAX_POLYGON_VERTICES = 1024
MAX_DEPTH_DIM = 2048  # pixels per side
MAX_DEPTH_PIXELS = 1024 * 1024  # 320 x 288 typical (Azure Kinect WFOV binned)
MAX_GRID_DIM = 1024  # cells per side of MapSummary.grid_z
MAX_QPOS = 256

PHASES = ("standing", "double", "single", "stopping")
REQUEST_REASONS = ("startup", "single_support_start", "swing_refresh")
PLAN_STATUSES = ("ok", "partial", "failed")
PROCESS_STATES = ("starting", "ready", "running", "stopping", "stopped", "error")
CONTROL_COMMANDS = ("stop", "shutdown")


# ---------------------------------------------------------------------------------------------
# Shared spec shorthands
# ---------------------------------------------------------------------------------------------

SEQ = Int(0, INT64_MAX)  # per-sender message counter
STAMP = Int(0, INT64_MAX)  # time.monotonic_ns() on the sender's clock
DURATION = Int(0, INT64_MAX)  # [ns] measured on one clock
SIM_TIME = Real(0.0)  # [s] simulation time
SIDE = Text(8, choices=SIDE_NAMES)


# ---------------------------------------------------------------------------------------------
# Records
# ---------------------------------------------------------------------------------------------


@record
class Pose:
    """A rigid pose in the world frame: position [m] and unit quaternion (w, x, y, z)."""

    pos: tuple[float, float, float] = Vec(3)
    quat: tuple[float, float, float, float] = Vec(4, unit=True)


@record
class Footstep:
    """One foothold: which foot, the sole centre [m] in the world frame and its yaw [rad]."""

    side: str = SIDE
    x: float = Real()
    y: float = Real()
    z: float = Real()
    yaw: float = Real()

    def as_tuple(self) -> tuple[str, float, float, float, float]:
        """(side, x, y, z, yaw), the shape of `sim.courses.footholds_from_geometry` entries."""
        return (self.side, self.x, self.y, self.z, self.yaw)


@record
class BlockPose:
    """Pose of one movable (or any) block of the course, by its course id."""

    id: str = Text(MAX_NAME_LEN, nonempty=True)
    pos: tuple[float, float, float] = Vec(3)
    quat: tuple[float, float, float, float] = Vec(4, unit=True)


@record
class Goal:
    """Where the walk should end: the course goal's x, y [m] in the world frame."""

    x: float = Real()
    y: float = Real()


@record
class Intrinsics:
    """Pinhole intrinsics of a depth image [px]: u = fx * X / Z + cx, v = fy * Y / Z + cy."""

    fx: float = Real(1e-6)
    fy: float = Real(1e-6)
    cx: float = Real()
    cy: float = Real()
    width: int = Int(1, MAX_DEPTH_DIM)
    height: int = Int(1, MAX_DEPTH_DIM)


@record
class Region:
    """One steppable planar region (paper §IV): its plane and outline in the world frame."""

    id: int = Int(0, 2**31 - 1)
    height_m: float = Real()  # mean z of the region's plane
    normal: tuple[float, float, float] = Vec(3, unit=True)  # unit, pointing up
    outline: np.ndarray = Array(
        "f8", (None, 2), MAX_POLYGON_VERTICES, 2 * MAX_POLYGON_VERTICES, min_dim=3
    )
    area_m2: float = Real(0.0)


# ---------------------------------------------------------------------------------------------
# Messages
# ---------------------------------------------------------------------------------------------


@message("world_state", version=2)
class WorldState(Message):
    """Motion -> camera (and recorder), >= 60 Hz: the simulated world the camera renders.

    `blocks` holds the current pose of the course's blocks (movable ones at least); `qpos` optionally
    the robot's MuJoCo generalised positions so the camera can render the legs too. `odom_torso` is
    the motion process's own estimate of the torso pose at the same instant, in the frame of its SDB
    and footsteps (leg odometry + IMU, which drifts from the world); the camera passes it on with
    the frame rendered from this state, so vision can express its plans in that frame (v2).
    """

    seq: int = SEQ
    stamp_ns: int = STAMP
    sim_time_s: float = SIM_TIME
    torso: Pose = Nested(Pose)
    left_foot: Pose = Nested(Pose)  # sole centre
    right_foot: Pose = Nested(Pose)
    left_contact: bool = Bool()
    right_contact: bool = Bool()
    blocks: tuple[BlockPose, ...] = Seq(Nested(BlockPose), MAX_BLOCKS)
    phase: str = Text(16, choices=PHASES)
    swing_side: str | None = Opt(SIDE)  # None unless phase == "single"
    phase_progress: float = Real(0.0, 1.0)  # fraction of the current phase elapsed
    step_index: int = Int(0)  # footsteps lifted so far
    qpos: np.ndarray | None = Opt(Array("f8", (None,), MAX_QPOS, MAX_QPOS))
    odom_torso: Pose | None = Opt(Nested(Pose))

    def block_poses(self) -> dict[str, BlockPose]:
        """{block id: its pose}."""
        return {b.id: b for b in self.blocks}

    def _invariant(self) -> str | None:
        ids = [b.id for b in self.blocks]
        if len(set(ids)) != len(ids):
            return "blocks: duplicate block ids"
        return None


@message("plan_request", version=2)
class PlanRequest(Message):
    """Motion -> vision: a gait event asking for footsteps (paper §III: at single-support start, and
    refreshed during the swing so the landing can be replanned mid-swing).

    `target` is the landing the controller holds for the swing foot now; `stance` the stance foot;
    `other_foot` the other sole where it stands on the ground (double support; v2), None in single
    support: the ground under both soles is known by touch, also where the camera cannot see it;
    `stamp_ns` (motion clock) comes back in `FootstepArray.request_stamp_ns` for the round trip.
    """

    seq: int = SEQ
    stamp_ns: int = STAMP
    sim_time_s: float = SIM_TIME
    reason: str = Text(32, choices=REQUEST_REASONS)
    phase: str = Text(16, choices=PHASES)
    swing_side: str | None = Opt(SIDE)
    step_index: int = Int(0)  # index of the step being swung (or next to swing)
    target: Footstep | None = Opt(Nested(Footstep))  # current landing target of the swing foot
    stance: Footstep = Nested(Footstep)  # stance foot pose (side = stance side)
    swing_pos: tuple[float, float, float] | None = Opt(Vec(3))  # swing foot's sole centre now [m]
    swing_remaining_s: float = Real(0.0)  # time left until the planned touchdown [s]
    goal: Goal | None = Opt(Nested(Goal))
    # lockstep: plan on the map of the depth frame rendered from this WorldState seq (deterministic)
    frame_world_seq: int | None = Opt(Int(0))
    other_foot: Footstep | None = Opt(Nested(Footstep))  # the other sole on the ground (v2)

    def _invariant(self) -> str | None:
        if self.swing_side is not None and self.swing_side == self.stance.side:
            return "swing_side equals stance.side"
        if self.other_foot is not None and self.other_foot.side == self.stance.side:
            return "other_foot.side equals stance.side"
        if (
            self.target is not None
            and self.swing_side is not None
            and self.target.side != self.swing_side
        ):
            return "target.side differs from swing_side"
        return None


@message("depth_frame", version=2)
class DepthFrame(Message):
    """Camera -> vision (same host): one depth image with the simulated VIO poses at capture.

    `depth` is uint16 millimetres along the optical axis, 0 = no return, shape (height, width).
    `camera` is the pose of the camera's optical frame (x right, y down, z forward, OpenCV
    convention) in the world frame; `base` the torso pose, both as the VIO reports them (the map
    frame). `odom_base` is the torso pose at the same instant in the motion process's footstep frame
    (WorldState.odom_torso), None if unknown: with it, vision plans in motion's frame (v2).
    """

    seq: int = SEQ
    stamp_ns: int = STAMP  # capture time, camera-host clock
    sim_time_s: float = SIM_TIME
    world_seq: int | None = Opt(Int(0))  # the WorldState it was rendered from
    intrinsics: Intrinsics = Nested(Intrinsics)
    camera: Pose = Nested(Pose)
    base: Pose = Nested(Pose)
    depth: np.ndarray = Array("u2", (None, None), MAX_DEPTH_DIM, MAX_DEPTH_PIXELS, min_dim=1)
    odom_base: Pose | None = Opt(Nested(Pose))

    def _invariant(self) -> str | None:
        want = (self.intrinsics.height, self.intrinsics.width)
        if self.depth.shape != want:
            return f"depth shape {list(self.depth.shape)} differs from intrinsics {list(want)}"
        return None


@message("footsteps", version=3)
class FootstepArray(Message):
    """Vision -> motion: the planned footsteps answering one PlanRequest (paper §V, Alg. 1).

    `footsteps[0]` is the next landing of the swing foot, then alternating feet. `safety[i]` is the
    edge-distance safety score of footstep i (Eq. 2), `score` the chosen candidate's total score.
    Durations are vision-clock: `request_to_publish_ns` from the receipt of the request to publish,
    `planning_ns` the planner's own compute, `mapping_ns` the compute of the map used,
    `capture_to_map_ns` that frame's capture -> map ready, `frame_age_ns` its capture -> publish
    (so map ready -> publish = frame_age_ns - capture_to_map_ns). Frame stamps are camera-host
    clock, which is the vision host's: the camera process runs beside vision (paper Fig. 2).
    `clock_domain` (v2) names vision's clock (`clock_domain()`): where it is motion's own,
    `stamp_ns` and motion's receive stamp are on one clock and the link is measured one-way.
    `target_invalid` (v3): the swing's landing target of the request is not valid on this map
    (it was tested, not trusted as unobserved), so `footsteps[0]` replaces it however close it is.
    """

    seq: int = SEQ
    stamp_ns: int = STAMP  # publish time, vision clock
    sim_time_s: float = SIM_TIME  # sim time of the depth frame the map came from (0 if none)
    request_seq: int = SEQ
    request_stamp_ns: int = STAMP  # echoed PlanRequest.stamp_ns (motion clock)
    request_sim_time_s: float = SIM_TIME
    frame_seq: int | None = Opt(Int(0))  # DepthFrame.seq of the map used
    request_to_publish_ns: int = DURATION
    planning_ns: int = DURATION
    mapping_ns: int | None = Opt(DURATION)
    capture_to_map_ns: int | None = Opt(DURATION)
    frame_age_ns: int | None = Opt(DURATION)
    footsteps: tuple[Footstep, ...] = Seq(Nested(Footstep), MAX_FOOTSTEPS)
    safety: tuple[float, ...] = Seq(Real(), MAX_FOOTSTEPS)
    score: float = Real()
    samples: int = Int(0)  # candidates sampled within the time budget
    status: str = Text(16, choices=PLAN_STATUSES)
    reason: str = Text(MAX_TEXT_LEN, default="")  # why partial / failed
    clock_domain: str = Text(MAX_NAME_LEN * 2, default="")  # vision's clock; "" = unknown
    # the request's landing target failed the validity test on this map (v3): not map noise
    target_invalid: bool = Bool(default=False)

    def _invariant(self) -> str | None:
        if len(self.safety) != len(self.footsteps):
            return f"{len(self.safety)} safety scores for {len(self.footsteps)} footsteps"
        if self.status == "ok" and not self.footsteps:
            return "status 'ok' with no footsteps"
        if (self.frame_seq is None) != (self.frame_age_ns is None):
            return "frame_seq and frame_age_ns must both be set or both be None"
        return None


@message("map_summary", version=1)
class MapSummary(Message):
    """Vision -> recorder: what the mapping stage made of one depth frame (paper §IV).

    `stage_ns` maps stage names (e.g. "points", "downsample", "segment", "grid") to their durations.
    `grid_z` is an optional downsampled height grid [m] (NaN = not steppable): cell (i, j) has its
    centre at x = origin_x + (i + 0.5) * res, y = origin_y + (j + 0.5) * res, world frame.
    """

    seq: int = SEQ
    stamp_ns: int = STAMP  # publish time, vision clock
    sim_time_s: float = SIM_TIME  # of the frame
    frame_seq: int = SEQ
    capture_stamp_ns: int = STAMP  # the frame's capture, camera-host (= vision) clock
    mapping_ns: int = DURATION
    stage_ns: dict[str, int] = Table(DURATION, 32)
    points: int = Int(0)  # points that entered segmentation
    regions: tuple[Region, ...] = Seq(Nested(Region), MAX_REGIONS)
    grid_z: np.ndarray | None = Opt(
        Array("f4", (None, None), MAX_GRID_DIM, 512 * 512, allow_nonfinite=True)
    )
    grid_origin_xy: tuple[float, float] = Vec(2, default=(0.0, 0.0))
    grid_resolution_m: float = Real(0.0, default=0.0)

    def _invariant(self) -> str | None:
        if self.grid_z is not None and self.grid_resolution_m <= 0.0:
            return "grid_resolution_m must be > 0 with a grid"
        if self.grid_z is not None and bool(np.isinf(self.grid_z).any()):
            return "grid_z: inf heights (use NaN for no data)"
        return None


@message("status", version=1)
class Status(Message):
    """Any -> any: a process's heartbeat and state (starting / ready / running / stopping / ...)."""

    seq: int = SEQ
    stamp_ns: int = STAMP
    sim_time_s: float | None = Opt(SIM_TIME)  # None where the process has no sim clock
    process: str = Text(MAX_NAME_LEN, nonempty=True)
    state: str = Text(16, choices=PROCESS_STATES)
    pid: int = Int(0, 2**31 - 1, default=0)
    detail: str = Text(MAX_TEXT_LEN, default="")


@message("control", version=1)
class Control(Message):
    """Any -> all: "stop" (safe stop of the walk) or "shutdown" (exit cleanly)."""

    seq: int = SEQ
    stamp_ns: int = STAMP
    sender: str = Text(MAX_NAME_LEN, nonempty=True)
    command: str = Text(16, choices=CONTROL_COMMANDS)
    reason: str = Text(MAX_TEXT_LEN, default="")
