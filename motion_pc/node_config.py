"""The motion process's config (section [motion] of the run's TOML): its bus and supervision
settings around the controller's own `ControllerConfig`; and its command-line options
(`MotionOptions`)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from motion_pc.controller import ControllerConfig
from motion_pc.loop import LoopConfig
from shared import config as shared_config


@dataclass(frozen=True)
class MotionNodeConfig:
    world_state_every_ticks: int = 8  # realtime world-state rate = 500 / 8 = 62.5 Hz
    # [s] plan refresh during single support (lockstep: one frame each)
    refresh_period_s: float = 1.0 / 30.0
    plan_timeout_s: float = 1.0  # [s] sim: a step starts only with a plan accepted this recently
    stop_timeout_s: float = 3.0  # [s] sim: standing this long without an accepted plan -> "stopped"
    standing_request_period_s: float = 0.25  # [s] sim: requests while standing without footsteps
    lockstep_latency_s: float = 0.05  # [s] sim: request -> plan applied, in lockstep
    lockstep_reply_timeout_s: float = (
        20.0  # [s] wall: wait for the answer to a request, in lockstep
    )
    lockstep_lost_timeout_s: float = (
        1.0  # [s] wall: the same wait while the last one went unanswered
    )
    double_support_ratio: float = 0.2  # double-support share of each step's duration
    retarget_deadband_m: float = 0.03  # [m] mid-swing target moves smaller than this are ignored
    retarget_deadband_rad: float = 0.08  # [rad] likewise for its yaw
    goal_lateral_m: float = 0.5  # [m] |midpoint y - goal.y| allowed at the goal (INTERFACES.md §2)
    # [m] the planner is sent a goal this far past goal.x: the run completes when the feet are
    # past goal.x, and a planner that stops at the goal itself stops on the line (a turning course
    # approached from the side: half the time short of it)
    goal_inset_m: float = 0.10
    time_limit_s: float = 90.0  # [s] sim-time limit when no --timeout is given
    status_period_s: float = 0.5  # [s] wall: heartbeat period
    progress_period_s: float = 2.0  # [s] wall: progress line period
    log_state_hz: float = 100.0  # /robot/state rate in the MCAP log
    max_answer_age_s: float = 1.0  # [s] sim: an answer to a request older than this is stale
    max_frame_age_s: float = 1.0  # [s] wall, realtime: a plan from an older depth frame is refused
    rejected_print_first: int = 5  # print the first N rejections of each kind, then every 50th
    rejected_events_max: int = 200  # MCAP events per rejection kind, then every 100th
    # [s] realtime: busy-wait before each tick's deadline (docs/architecture.md, "Measured defaults")
    loop_spin_s: float = LoopConfig.spin_s
    controller: ControllerConfig = field(default_factory=ControllerConfig)

    def __post_init__(self) -> None:
        if not 0.0 <= self.loop_spin_s < 0.002:
            raise ValueError(f"loop_spin_s must be in [0, 0.002) s, got {self.loop_spin_s!r}")


def load_motion_config(source: str | None) -> MotionNodeConfig:
    """Section [motion] of the run's config TOML (defaults without one); `stepstone run` checks
    a --config file with this same function before it starts any process."""
    return shared_config.load(MotionNodeConfig, source, section="motion")


@dataclass(frozen=True)
class MotionOptions:
    """The options of one `stepstone motion` run (flags: deploy/cli.py), typed; `from_args` is the
    one place that reads them from the command line."""

    mode: str  # "lockstep" or "realtime"
    seed: int
    timeout_s: float | None = None  # [s] sim-time limit; None: the config's `time_limit_s`
    log: str | None = None  # the MCAP log's path; None: no log
    log_depth: int = 0  # log depth frames too (nonzero)
    log_rotate_mb: float | None = None  # start a new log file at this size [MB]
    log_rotate_s: float | None = None  # start a new log file this often [s, wall]
    log_keep: int | None = None  # keep at most this many log files
    wait_peers_s: float = 30.0  # [s] wall: the wait for vision and camera
    summary: str | None = None  # the summary JSON's path; None: none written
    # the camera's mount (position [m], quaternion wxyz) in the torso frame, for the log's `/tf`
    camera_in_torso: tuple[tuple[float, ...], tuple[float, ...]] | None = None

    @property
    def lockstep(self) -> bool:
        return self.mode == "lockstep"

    @classmethod
    def from_args(cls, ns: Any) -> MotionOptions:
        """From the parsed arguments (an argparse Namespace); the log rotation flags may be absent."""
        return cls(
            mode=ns.mode,
            seed=ns.seed,
            timeout_s=ns.timeout,
            log=ns.log,
            log_depth=ns.log_depth,
            log_rotate_mb=getattr(ns, "log_rotate_mb", None),
            log_rotate_s=getattr(ns, "log_rotate_s", None),
            log_keep=getattr(ns, "log_keep", None),
            wait_peers_s=ns.wait_peers,
            summary=ns.summary,
        )
