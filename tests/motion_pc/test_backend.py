"""motion_pc/backend.py: the loop runs on any `Backend`; the simulator is one, injected."""

from __future__ import annotations

import numpy as np

from motion_pc.backend import Backend, Observation
from motion_pc.controller import Controller, ControllerConfig
from motion_pc.loop import Loop, LoopConfig
from motion_pc.walk import FootstepFeed, footstep_rows, start_poses, straight_footholds
from sim.catalog import load_course
from sim.referee import Referee
from sim.world import World


class Recording:
    """A backend around another one that records what the loop asked of it."""

    def __init__(self, inner: World, fall_after_ticks: int | None = None):
        self.inner = inner
        self.fall_after_ticks = fall_after_ticks
        self.steps = 0
        self.liftoffs: list[tuple[str, tuple[float, float]]] = []

    @property
    def tick_s(self) -> float:
        return self.inner.tick_s

    @property
    def fallen(self) -> bool:
        return self.fall_after_ticks is not None and self.steps >= self.fall_after_ticks

    def reset(self, q_joints: np.ndarray) -> Observation:
        return self.inner.reset(q_joints)

    def step(self, joint_targets: np.ndarray) -> Observation:
        self.steps += 1
        return self.inner.step(joint_targets)

    def notify_liftoff(self, side: str, target_xy: tuple[float, float]) -> None:
        self.liftoffs.append((side, target_xy))
        self.inner.notify_liftoff(side, target_xy)

    def close(self) -> None:
        self.inner.close()


def _loop(backend: Backend, world: World, referee: Referee | None, n_steps: int) -> Loop:
    course = world.course
    left, right = start_poses(course)
    controller = Controller(ControllerConfig(), left, right)
    loop = Loop(controller, backend, LoopConfig(mode="lockstep"), referee)
    feed = FootstepFeed(footstep_rows(straight_footholds(course, n_steps, 0.2), 0.6, 0.2), 6)
    loop.reset()
    feed.top_up(controller)
    loop.pre_tick = lambda lp: feed.top_up(lp.controller)
    return loop


def test_the_simulator_is_a_backend() -> None:
    world = World(load_course("flat"))
    assert isinstance(world, Backend)
    assert isinstance(world.reset(np.zeros(12)), Observation)


def test_the_loop_steps_the_backend_it_is_given_and_reports_its_liftoffs() -> None:
    world = World(load_course("flat"))
    body = Recording(world)
    loop = _loop(body, world, Referee(world), 3)
    assert loop.run(lambda lp: lp.stopped(), 6.0) == "completed"
    assert body.steps == loop.ticks > 0
    assert [side for side, _ in body.liftoffs] == ["left", "right", "left"]
    assert body.liftoffs[0][1][0] > world.course.start[0] + 0.1  # towards the first footstep
    assert [s.block for s in loop.steps] == [world.course.blocks[0].id] * 3  # the referee's


def test_a_fall_the_backend_reports_ends_the_run() -> None:
    world = World(load_course("flat"))
    body = Recording(world, fall_after_ticks=20)
    loop = _loop(body, world, Referee(world), 3)
    assert loop.run(lambda lp: False, 6.0) == "fell"
    assert loop.ticks == 20


def test_without_a_referee_a_landing_is_the_robots_own_estimate() -> None:
    world = World(load_course("flat"))
    loop = _loop(world, world, None, 2)
    assert loop.run(lambda lp: lp.stopped(), 6.0) == "completed"
    assert len(loop.steps) == 2
    for s in loop.steps:
        assert s.block is None and s.edge_margin_m is None
        assert s.landed == s.landed_motion
