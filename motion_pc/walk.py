"""`stepstone walk`: the motion side alone walks fixed footsteps in MuJoCo, without vision.

Footsteps: `--steps N` straight ahead from the start stance (`--stride` forward per footstep, the
last one closing the feet), or the course's own foothold list (`sim.courses.footholds_from_geometry`).
They are fed into the Step Data Buffer the way the planner would: `lookahead_steps` at a time, topped
up after every touchdown. Prints progress and a short human summary, writes the summary JSON of
INTERFACES.md §3 with `--summary`. Exit code 0 completed, 1 fell / timeout / stopped, 2 bad input.

Completed means: every footstep landed and the robot came to rest in double support; on a course's
foothold list, also the feet's midpoint past `goal.x` and within 0.5 m of `goal.y`.
"""

from __future__ import annotations

import argparse
import math
import sys
from dataclasses import dataclass, field

import numpy as np

from motion_pc.controller import Controller, ControllerConfig
from motion_pc.loop import Loop, LoopConfig
from robot.side import SIDE_INDEX, alternate_side
from shared import config as shared_config
from shared.summary import (
    build_summary,
    latency_block,
    loop_block,
    path_length_m,
    touchdown_mids,
    write_summary,
)
from sim.catalog import load_course
from sim.course import Course
from sim.courses import footholds_from_geometry
from sim.referee import Referee
from sim.world import World

EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT = 0, 1, 2


@dataclass(frozen=True)
class WalkConfig:
    double_support_ratio: float = 0.2  # double support share of each step's duration
    lookahead_steps: int = 6  # footsteps kept queued in the SDB (the planner's footstep array)
    time_margin_s: float = 10.0  # [s] sim-time limit = planned walking time + this (no --timeout)
    goal_lateral_m: float = 0.5  # [m] |midpoint y - goal.y| allowed at the goal (INTERFACES.md §2)
    controller: ControllerConfig = field(default_factory=ControllerConfig)


def start_poses(
    course: Course,
) -> tuple[tuple[float, float, float, float], tuple[float, float, float, float]]:
    """Left and right sole poses (x, y, z, yaw) of the start stance."""
    x0, y0, yaw = course.start
    b = course.block_under(x0, y0)
    z = b.top_z if b is not None else 0.0
    h = course.step_width_m / 2
    left = (x0 - h * math.sin(yaw), y0 + h * math.cos(yaw), z, yaw)
    right = (x0 + h * math.sin(yaw), y0 - h * math.cos(yaw), z, yaw)
    return left, right


def straight_footholds(
    course: Course, n: int, stride: float
) -> list[tuple[str, float, float, float, float]]:
    """N footsteps straight ahead along the start heading, left first, `stride` forward each; the
    last one (N >= 2) closes the feet next to the one before it."""
    x0, y0, yaw = course.start
    h = course.step_width_m / 2
    c, s = math.cos(yaw), math.sin(yaw)
    out = []
    for i in range(n):
        side = alternate_side(i)
        along = stride * (i + 1) if (i < n - 1 or n == 1) else stride * (n - 1)
        lat = h if side == "left" else -h
        x, y = x0 + along * c - lat * s, y0 + along * s + lat * c
        b = course.block_under(x, y)
        z = b.top_z if b is not None else start_poses(course)[0][2]
        out.append((side, x, y, z, yaw))
    return out


class FootstepFeed:
    """Writes a fixed footstep list into the controller's SDB, `lookahead` at a time."""

    def __init__(self, rows: np.ndarray, lookahead: int):
        self.rows = rows
        self.lookahead = lookahead
        self.next = 0  # footsteps written so far
        self.refusal: str | None = None

    @property
    def exhausted(self) -> bool:
        return self.next >= len(self.rows) or self.refusal is not None

    def top_up(self, controller: Controller) -> None:
        sdb = controller.sdb
        if self.exhausted or sdb.n_steps >= self.lookahead:
            return
        k = min(len(self.rows), self.next + self.lookahead - sdb.n_steps)
        res = controller.write_footsteps(
            self.rows[self.next : k], source="walk", from_index=sdb.n_steps
        )
        if res.ok:
            self.next = k
        else:
            self.refusal = (
                f"footstep {self.next + max(res.index - sdb.n_steps, 0)} refused: {res.reason}"
            )


def footstep_rows(footholds: list[tuple], step_time_s: float, ds_ratio: float) -> np.ndarray:
    """SDB rows (side, x, y, z, yaw, t_single, t_double) for (side, x, y, z, yaw) footholds."""
    t_double = ds_ratio * step_time_s
    t_single = step_time_s - t_double
    return np.array(
        [[SIDE_INDEX[f[0]], f[1], f[2], f[3], f[4], t_single, t_double] for f in footholds],
        dtype=float,
    )


def _bad(msg: str) -> int:
    print(f"stepstone walk: {msg}", file=sys.stderr)
    return EXIT_BAD_INPUT


def main(ns: argparse.Namespace) -> int:
    """Entry point of `stepstone walk` (arguments: deploy/cli.py)."""
    try:
        cfg = shared_config.load(WalkConfig, ns.config)
    except (shared_config.ConfigError, OSError) as e:
        return _bad(f"bad config: {e}")
    course = load_course(ns.course, ns.seed)  # CourseError -> exit 2 in deploy.cli
    step_time = ns.step_time if ns.step_time is not None else course.step_time_s
    stride = ns.stride if ns.stride is not None else course.stride_m
    # name where a bad value came from: the flag, or the course's hint when no flag was given
    step_src = "--step-time" if ns.step_time is not None else "course hints.step_time_s"
    stride_src = "--stride" if ns.stride is not None else "course hints.stride_m"
    if not (math.isfinite(step_time) and 0.2 < step_time <= 3.0):
        return _bad(f"{step_src} must be in (0.2, 3] s, got {step_time}")
    if not (math.isfinite(stride) and 0.0 <= stride <= 0.5):
        return _bad(f"{stride_src} must be in [0, 0.5] m, got {stride}")
    if ns.steps is not None:
        if ns.steps < 1:
            return _bad(f"--steps must be >= 1, got {ns.steps}")
        footholds = straight_footholds(course, ns.steps, stride)
        to_goal = False
    else:
        footholds = footholds_from_geometry(course, stride_m=ns.stride)
        to_goal = True
        if not footholds:
            return _bad(f"course {course.name!r}: no foothold list could be made from its geometry")
    rows = footstep_rows(footholds, step_time, cfg.double_support_ratio)
    if ns.timeout is not None and not (math.isfinite(ns.timeout) and ns.timeout > 0):
        return _bad(f"--timeout must be > 0 s, got {ns.timeout}")
    max_sim_s = ns.timeout if ns.timeout is not None else len(rows) * step_time + cfg.time_margin_s

    left, right = start_poses(course)
    world = World(course)
    controller = Controller(cfg.controller, left, right)
    loop = Loop(
        controller,
        world,
        LoopConfig(mode=ns.mode, max_ticks=int(max_sim_s / controller.cfg.dt_s) + 10),
        Referee(world),
    )
    feed = FootstepFeed(rows, cfg.lookahead_steps)
    loop.reset()
    feed.top_up(controller)
    loop.pre_tick = lambda lp: feed.top_up(lp.controller)
    viewer = _open_viewer(world) if ns.viewer else None
    printed = [0]

    def post(lp: Loop) -> None:
        while printed[0] < len(lp.steps):
            s = lp.steps[printed[0]]
            err = math.hypot(s.landed[0] - s.target[0], s.landed[1] - s.target[1])
            margin = "-" if s.edge_margin_m is None else f"{s.edge_margin_m:+.3f}"
            print(
                f"  step {s.index:3d} {s.foot:5s} t={s.t_s:6.2f} s  landed ({s.landed[0]:+.3f}, {s.landed[1]:+.3f}) "
                f"err {1000 * err:5.1f} mm  on {s.block}  edge margin {margin} m",
                flush=True,
            )
            printed[0] += 1
        if viewer is not None and lp.ticks % 8 == 0:
            viewer.sync()

    loop.post_tick = post
    mid0 = _feet_mid(world)
    feet0 = (world.sole_pose("left"), world.sole_pose("right"))

    def done(lp: Loop) -> bool:
        return feed.exhausted and lp.stopped()

    print(
        f"stepstone walk: {course.name} (seed {ns.seed}), {len(rows)} footsteps, step {step_time:.2f} s, "
        f"mode {ns.mode}",
        flush=True,
    )
    result = loop.run(done, max_sim_s)
    post(loop)
    if viewer is not None:
        viewer.close()
    mid1 = _feet_mid(world)
    distance = path_length_m(mid0, touchdown_mids(*feet0, loop.steps))
    if result == "completed":
        if feed.refusal is not None or len(loop.steps) < len(rows):
            result = "stopped"
        elif to_goal and not (
            mid1[0] > course.goal[0] and abs(mid1[1] - course.goal[1]) <= cfg.goal_lateral_m
        ):
            result = "stopped"
    st = loop.stats
    errs = [math.hypot(s.landed[0] - s.target[0], s.landed[1] - s.target[1]) for s in loop.steps]
    extra = {
        "walk": {
            "footsteps_planned": len(rows),
            "step_time_s": step_time,
            "max_landing_error_m": round(max(errs), 4) if errs else None,
            "zmp_rms_m": None if math.isnan(loop.zmp_rms_m) else round(loop.zmp_rms_m, 4),
            "fall_reason": world.fall_reason,
            "refusal": feed.refusal,
            "mid_swing_retargets": controller.n_retargets,
        }
    }
    summary = build_summary(
        course=course.name,
        seed=ns.seed,
        mode=ns.mode,
        result=result,
        sim_time_s=world.t_s,
        distance_m=distance,
        first_liftoff_s=loop.first_liftoff_s,
        last_touchdown_s=loop.last_touchdown_s,
        steps=[s.to_json() for s in loop.steps],
        loop=loop_block(st.period_ms[: st.n], st.compute_ms[: st.n], st.overruns),
        latency=latency_block(),
        log=None,
        extra=extra,
    )
    world.close()
    if ns.summary:
        write_summary(ns.summary, summary)
    lp = summary["loop"]
    print(
        f"result: {result}"
        + (f" ({summary['walk']['fall_reason']})" if result == "fell" else "")
        + (f" ({feed.refusal})" if feed.refusal else "")
    )
    print(
        f"  {len(loop.steps)}/{len(rows)} footsteps landed, distance {distance:.2f} m, mean speed "
        f"{summary['mean_speed_mps']:.3f} m/s, sim time {summary['sim_time_s']:.2f} s"
    )
    if errs:
        print(
            f"  landing error max {1000 * max(errs):.1f} mm, ZMP tracking RMS "
            f"{1000 * loop.zmp_rms_m:.1f} mm (ankle F/T vs reference)"
        )
    print(
        f"  loop: {lp['ticks']} ticks, compute p50 {lp['compute_ms']['p50']:.3f} ms p99 "
        f"{lp['compute_ms']['p99']:.3f} ms, overruns {lp['overruns']}"
    )
    if ns.summary:
        print(f"  summary: {ns.summary}")
    return EXIT_OK if result == "completed" else EXIT_FAILED


def _feet_mid(world: World) -> tuple[float, float]:
    a, b = world.sole_pose("left"), world.sole_pose("right")
    return (0.5 * (a[0] + b[0]), 0.5 * (a[1] + b[1]))


def _open_viewer(world: World):  # type: ignore[no-untyped-def]
    try:
        import mujoco.viewer

        return mujoco.viewer.launch_passive(world.model, world.data)
    except Exception as e:  # no display, no GL: walk on without it
        print(f"stepstone walk: no viewer ({e})", file=sys.stderr)
        return None
