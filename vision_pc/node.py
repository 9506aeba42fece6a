"""`stepstone vision`: the Vision PC process, a shell over `vision_pc.core.VisionCore`.

Zenoh callbacks only fill newest-only mailboxes that share one wake event; the loop blocks on it (no
polling), takes the newest frame and the newest request, hands them to the core and publishes what it
answers. In lockstep, "ready" waits for motion's footsteps subscriber (`ProcessShell.await_subscriber`).
"""

from __future__ import annotations

import argparse

from shared.bus import topic_mailbox, topic_publisher
from shared.config import load
from shared.process import (
    ProcessShell,
    RateLimiter,
    StartupError,
    StartupInterrupted,
    start_process,
)
from vision_pc.core import EXIT_BAD_INPUT, EXIT_OK, PROCESS, VisionConfig, VisionCore


def load_vision_config(source: str | None) -> VisionConfig:
    """Section [vision] of the run's config TOML (defaults without one)."""
    return load(VisionConfig, source, section="vision") if source else VisionConfig()


def main(ns: argparse.Namespace) -> int:
    """Run the vision process until SIGTERM/SIGINT or Control("shutdown"); 0 then, 2 on bad
    configuration."""
    try:  # a bad course raises CourseError -> exit 2 in deploy.cli
        cfg, course, keys, session, bus_cfg = start_process(ns, load_vision_config)
    except StartupError as e:
        print(f"[{PROCESS}] {e}", flush=True)
        return EXIT_BAD_INPUT
    with session:
        shell = ProcessShell(session, keys, PROCESS, interrupt_startup=True)
        try:  # SIGTERM/SIGINT until "ready" (the planner's compilation) leave at once
            with shell.uninterrupted():
                frames = topic_mailbox(session, keys, "depth_frame", wake=shell.wake)
                requests = topic_mailbox(session, keys, "plan_request", wake=shell.wake)
                shell.watch("depth_frame", frames)
                shell.watch("plan_request", requests)
                lockstep = ns.mode == "lockstep"
                steps_out = topic_publisher(session, keys, "footsteps", lockstep=lockstep)
                summary_out = topic_publisher(session, keys, "map_summary")
            core = VisionCore(
                cfg, course, mode=ns.mode, seed=ns.seed, replan=not ns.no_replan, log=shell.log
            )
            core.warm_up(course)
            if lockstep:  # motion awaits the answer to its first request
                shell.await_subscriber(steps_out, "motion")
            shell.log(
                f"ready: {course.name} seed {ns.seed}, {ns.mode}, replan {'off' if ns.no_replan else 'on'}"
                f", {bus_cfg.describe()}"
            )
            shell.set_state("ready", detail=core.progress())
        except StartupInterrupted:
            shell.log(f"stopping during start-up ({shell.stop_reason})")
            shell.finish()
            return EXIT_OK
        progress = RateLimiter(cfg.progress_period_s)
        while not shell.stop.is_set():
            wait = core.next_deadline_s()
            shell.wait(0.5 if wait is None else min(0.5, wait))
            # the newest frame first: a request waiting meanwhile is planned on its fresh map
            frame, frame_ns = frames.take()
            if frame is not None:
                summary, answers = core.on_frame(frame, frame_ns)
                for arr in answers:
                    steps_out.put(arr)
                if summary is not None:
                    summary_out.put(summary)
            req, req_ns = requests.take()
            if req is not None:
                for arr in core.on_request(req, req_ns):
                    steps_out.put(arr)
            for arr in core.expire():
                steps_out.put(arr)
            shell.tick(detail=core.progress())
            if progress.due():
                shell.log(core.progress() + f", bad inputs {shell.bad_inputs}")
                if core.problems():
                    shell.log(core.problems())
                core.last_failure = core.last_empty = ""
        shell.log(f"stopping ({shell.stop_reason}): {core.progress()}")
        shell.finish()
        for p in (steps_out, summary_out):
            p.close()
        frames.close()
        requests.close()
    return EXIT_OK
