"""`stepstone bench loop`: per-tick compute of the 500 Hz loop (controller tick + physics) in lockstep.

Walks straight footsteps on the flat course (0.3 m stride, 0.5 s steps) for `n` ticks, timing each
`Loop.tick` (controller + two 1 ms MuJoCo steps + event bookkeeping) with `perf_counter`, and the
controller's own share of it. The first
`warmup` ticks are run but not counted. The footsteps are generated here from the seed (stride jitter
of +-2 cm) so the benchmark makes its own input.
"""

from __future__ import annotations

import time

import numpy as np

from motion_pc.controller import Controller, ControllerConfig
from motion_pc.loop import Loop, LoopConfig
from motion_pc.walk import FootstepFeed, footstep_rows, start_poses, straight_footholds
from shared.stats import bench_entry, summarize_ms
from sim.courses import flat
from sim.referee import Referee
from sim.world import World


def bench_loop(n: int = 5000, seed: int = 0, warmup: int = 100) -> dict[str, object]:
    """{"p50_ms", "p99_ms", "max_ms", "n", ...} of the per-tick compute over `n` lockstep ticks."""
    rng = np.random.default_rng(seed)
    course = flat()
    step_time = 0.5
    n_steps = int((n + warmup) * 0.002 / step_time) + 4
    footholds = straight_footholds(course, n_steps, 0.3)
    footholds = [(s, x + rng.uniform(-0.02, 0.02), y, z, yaw) for s, x, y, z, yaw in footholds]
    rows = footstep_rows(footholds, step_time, 0.2)
    left, right = start_poses(course)
    world = World(course)
    controller = Controller(ControllerConfig(), left, right)
    loop = Loop(
        controller, world, LoopConfig(mode="lockstep", max_ticks=n + warmup + 10), Referee(world)
    )
    feed = FootstepFeed(rows, 6)
    loop.reset()
    feed.top_up(controller)
    loop.pre_tick = lambda lp: feed.top_up(lp.controller)
    compute = np.zeros(n)
    ctrl = np.zeros(n)
    clock = time.perf_counter
    tick = controller.tick
    last = [0.0]

    def timed_tick(obs):  # type: ignore[no-untyped-def]
        t0 = clock()
        q = tick(obs)
        last[0] = clock() - t0
        return q

    controller.tick = timed_tick  # type: ignore[method-assign]
    for i in range(n + warmup):
        t0 = clock()
        loop.tick()
        t1 = clock()
        if i >= warmup:
            compute[i - warmup] = (t1 - t0) * 1e3
            ctrl[i - warmup] = last[0] * 1e3
    fell = world.fallen
    world.close()
    c = summarize_ms(ctrl)
    return bench_entry(
        compute,
        what="Loop.tick = controller.tick + world.step (2 x 1 ms mj_step), lockstep",
        course="flat",
        stride_m=0.3,
        step_time_s=step_time,
        footsteps=len(rows),
        walking_fell=fell,
        controller_only_p50_ms=c["p50"],
        controller_only_p99_ms=c["p99"],
    )
