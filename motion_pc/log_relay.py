"""What the motion process writes into the run's MCAP log beside the 500 Hz loop: each tick's
timing, the controller's state and the robot's frames (`/tf`) at `log_state_hz` (and the legs'
shape in `/scene` at a fifth of it), every landed step
and every block that moved, and what the vision side published (map summaries, every
`--log-depth`-th depth frame); and opening that log (`open_motion_log`)."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence

import numpy as np

import robot
from motion_pc.kinematics import leg_points
from motion_pc.node_config import MotionNodeConfig, MotionOptions
from motion_pc.zmp_reference import SINGLE

# the legs' shape goes to `/scene` every this many logged states (20 Hz at 100 Hz): between
# updates they move with the torso's frame
LEGS_EVERY_STATES = 5


def open_motion_log(opts: MotionOptions, cfg: MotionNodeConfig, course_json: dict):
    """(the run's MCAP logger, None), or (None, why) when it cannot be opened: a warning, the run
    goes on without one and the summary says why in `motion.log_error`."""
    from shared.run_logger import open_run_log  # lazy: 0.19 s of MCAP imports that --no-log skips

    def on_write_error(why: str) -> None:  # the recorder's thread, once
        print(
            f"[motion] warning: the log {opts.log} is incomplete from here on: {why}; "
            "the walk goes on",
            flush=True,
        )

    rotate_mb = opts.log_rotate_mb
    try:
        logger = open_run_log(
            opts.log,
            state_rate_hz=cfg.log_state_hz,
            depth_every=1 if opts.log_depth else 0,
            max_file_bytes=int(rotate_mb * 1e6) if rotate_mb else None,
            max_file_s=opts.log_rotate_s or None,
            max_files=opts.log_keep or None,
            on_write_error=on_write_error,
        )
    except (OSError, ValueError) as e:
        why = f"cannot open the log {opts.log}: {e}"
        print(f"[motion] warning: {why}; the walk goes on without one", flush=True)
        return None, why
    logger.log_config(
        {
            "motion": dataclasses.asdict(cfg),
            "course": course_json,
            "seed": opts.seed,
            "mode": opts.mode,
        }
    )
    return logger, None


class LogRelay:
    """Feeds `logger` (a `shared.run_logger.RunLogger`) from the loop's hooks; allocation-light,
    the logger's own thread does the encoding."""

    def __init__(
        self,
        logger,
        log_state_every_ticks: int,
        depth_every: int,
        camera_in_torso: tuple[tuple[float, ...], tuple[float, ...]] | None = None,
    ):
        self.logger = logger
        self.camera = camera_in_torso  # (position, quaternion wxyz): torso -> camera in `/tf`
        self.legs_every = LEGS_EVERY_STATES * log_state_every_ticks  # the legs' shape in `/scene`
        self.log_every = log_state_every_ticks  # 0: no /robot/state
        self.depth_every = max(1, depth_every)
        self._logged_steps = 0
        self._block_seen: dict[str, tuple] = {}
        self._n_depth = 0

    def tick_timing(self, lp, t: float) -> None:
        """The newest tick's period, compute and slack (/loop)."""
        st = lp.stats
        if st.n:
            i = st.n - 1
            self.logger.log_tick(
                t,
                float(st.period_ms[i]),
                float(st.compute_ms[i]),
                float(st.slack_ms[i]),
                bool(st.compute_ms[i] > 2.0),
                lp.ticks,
            )

    def tick(self, lp, c, obs, t: float) -> None:
        """The tick just done (/loop) and, every `log_every` ticks, the controller's state and
        `/tf` (world -> torso, left_foot, right_foot from its estimator; torso -> camera, the
        mount, when known)."""
        lg = self.logger
        self.tick_timing(lp, t)
        if self.log_every and lp.ticks % self.log_every == 0:
            e = c.estimator
            lg.log_state(
                t,
                com_ref=c.com_ref.tolist(),
                com=e.com.tolist(),
                zmp_ref=c.zref.zmp[0].tolist(),
                zmp=e.zmp.tolist(),
                cp_ref=c.preview.com.tolist(),
                cp=e.cp.tolist(),
                swing_ref=c.feet_ref[c.gait.swing_side, :3].tolist()
                if c.gait.phase == SINGLE
                else [0.0, 0.0, 0.0],
                phase=int(c.gait.phase),
                q=obs.q.tolist() if hasattr(obs, "q") else [],
                q_ref=c.q_cmd.tolist(),
            )
            # the controller's own estimate (as /robot/state's CoM), not the simulator's truth
            cam_p, cam_q = self.camera if self.camera is not None else (None, None)
            lg.log_tf(t, e.p_torso, e.R_torso, cam_p, cam_q, feet_pos=e.p_sole, feet_rot=e.R_sole)
            if lp.ticks % self.legs_every == 0 and hasattr(obs, "q"):
                q = obs.q
                lg.log_legs(t, [leg_points(s, q[robot.LEG_SLICE[s]]) for s in robot.SIDES])

    def landed(self, steps: Sequence, blocks_now: Callable[[], Sequence]) -> None:
        """Every newly landed step, and the blocks that moved since the last landing."""
        lg = self.logger
        if self._logged_steps >= len(steps):
            return
        while self._logged_steps < len(steps):
            s = steps[self._logged_steps]
            rec = s.to_json()
            rec["landing_error_m"] = round(
                math.hypot(s.landed[0] - s.target[0], s.landed[1] - s.target[1]), 4
            )
            lg.log_step_landed(rec, s.t_s)
            self._logged_steps += 1
        for b in blocks_now():
            if b.movable and self._block_seen.get(b.id, b.center) != b.center:
                lg.log_block_moved(b.id, list(b.center), b.yaw)
            self._block_seen[b.id] = b.center

    def vision_side(self, maps_in, depth_in) -> None:
        """The newest map summary (and every `depth_every`-th depth frame) from the mailboxes."""
        lg = self.logger
        if maps_in is not None:
            ms, _ = maps_in.take()
            if ms is not None:
                lg.log_map_summary(
                    ms.frame_seq,
                    {k: v / 1e6 for k, v in ms.stage_ns.items()},
                    ms.regions,
                    ms.sim_time_s,
                )
                if ms.grid_z is not None:
                    lg.log_grid(ms.grid_z, ms.grid_origin_xy, ms.grid_resolution_m, ms.sim_time_s)
        if depth_in is not None:
            fr, _ = depth_in.take()
            if fr is not None:
                self._n_depth += 1
                if self._n_depth % self.depth_every == 0:
                    k = fr.intrinsics
                    lg.log_depth(
                        np.asarray(fr.depth, np.float32) * 1e-3,
                        frame_seq=fr.seq,
                        intrinsics=(k.fx, k.fy, k.cx, k.cy),
                        camera_pos=fr.camera.pos,
                        camera_quat_wxyz=fr.camera.quat,
                        sim_time_s=fr.sim_time_s,
                        odom_base_pos=fr.odom_base.pos if fr.odom_base else None,
                        odom_base_quat_wxyz=fr.odom_base.quat if fr.odom_base else None,
                    )
