"""Test helper: the lockstep walking set-up of `stepstone walk`, with hooks (not a test module)."""

from __future__ import annotations

import math
from collections.abc import Callable

from motion_pc.controller import Controller, ControllerConfig
from motion_pc.loop import Loop, LoopConfig
from motion_pc.walk import FootstepFeed, footstep_rows, start_poses, straight_footholds
from sim.catalog import load_course
from sim.course import Course
from sim.courses import footholds_from_geometry
from sim.referee import Referee
from sim.world import World


class Walk:
    """World + controller + loop + footstep feed, as `stepstone walk` builds them."""

    def __init__(
        self,
        course: Course,
        footholds: list[tuple],
        step_time_s: float,
        cfg: ControllerConfig | None = None,
        ds_ratio: float = 0.2,
        lookahead: int = 6,
    ):
        self.course = course
        self.rows = footstep_rows(footholds, step_time_s, ds_ratio)
        self.step_time_s = step_time_s
        left, right = start_poses(course)
        self.world = World(course)
        self.controller = Controller(cfg or ControllerConfig(), left, right)
        self.loop = Loop(
            self.controller, self.world, LoopConfig(mode="lockstep"), Referee(self.world)
        )
        self.feed = FootstepFeed(self.rows, lookahead)
        self.loop.reset()
        self.feed.top_up(self.controller)
        self.hook: Callable[[Walk], None] | None = None

        def pre(lp: Loop) -> None:
            self.feed.top_up(lp.controller)
            if self.hook is not None:
                self.hook(self)

        self.loop.pre_tick = pre

    @classmethod
    def straight(cls, n: int, stride: float, step_time_s: float, **kw) -> Walk:
        c = load_course("flat")
        return cls(c, straight_footholds(c, n, stride), step_time_s, **kw)

    @classmethod
    def standing(cls, **kw) -> Walk:
        """The robot standing on the flat course with no footsteps."""
        return cls(load_course("flat"), [], 0.5, **kw)

    @classmethod
    def course_footholds(cls, name: str, seed: int = 0, **kw) -> Walk:
        c = load_course(name, seed)
        return cls(c, footholds_from_geometry(c), c.step_time_s, **kw)

    def run(self, max_sim_s: float | None = None) -> str:
        limit = max_sim_s if max_sim_s is not None else len(self.rows) * self.step_time_s + 6.0
        return self.loop.run(lambda lp: self.feed.exhausted and lp.stopped(), limit)

    def run_until(self, pred: Callable[[Walk], bool], max_sim_s: float = 30.0) -> None:
        while not pred(self) and self.loop.obs.t_s < max_sim_s and not self.world.fallen:
            self.loop.tick()

    @property
    def landing_errors_m(self) -> list[float]:
        return [
            math.hypot(s.landed[0] - s.target[0], s.landed[1] - s.target[1])
            for s in self.loop.steps
        ]

    def mean_speed_mps(self) -> float:
        """INTERFACES.md §3: forward progress of the feet's midpoint / (last touchdown - first lift-off)."""
        a, b = self.world.sole_pose("left"), self.world.sole_pose("right")
        dist = 0.5 * (a[0] + b[0]) - self.course.start[0]
        return dist / (self.loop.last_touchdown_s - self.loop.first_liftoff_s)
