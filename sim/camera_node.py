"""`stepstone camera`: the simulated depth camera + VIO process (stands in for the Azure Kinect and the
T265 of paper §III), wired to the bus as the README's
"Bus: keys and messages" and "Two-process behaviour" say.

It holds a MuJoCo model of the course only (`sim.camera.DepthCamera`), moves the movable blocks and
the camera to the poses of the newest `WorldState` from the motion process, renders a depth frame
and publishes it as a `DepthFrame` (bulk priority) with the VIO's camera and torso poses.

- realtime: frames at `CameraConfig.rate_hz` (15 Hz, the paper's mapping rate) by the wall clock, each from the newest world
  state received (none yet, or none for `WORLD_STATE_MAX_AGE_S`: no frame);
  `DepthFrame.stamp_ns` = capture time on this host's monotonic clock.
- lockstep: one frame for every world state received, no pacing; its depth noise is seeded by
  (run seed, world seq), and a world state received again gets the same frame again, so the frame
  of a world state does not depend on timing.
The VIO runs on the world state's simulation time in both modes.
"""

from __future__ import annotations

import argparse
import collections
import dataclasses
import statistics
import time

import numpy as np

from robot.geometry import matrix_to_quat, pose_matrix
from shared import messages as msgs
from shared.bus import topic_mailbox, topic_publisher
from shared.config import load
from shared.process import (
    ProcessShell,
    RateLimiter,
    StartupError,
    StartupInterrupted,
    start_process,
)
from sim.camera import CameraConfig, DepthCamera, DepthImage

PROCESS = "camera"
DEPTH_SCALE_M = 0.001  # DepthFrame.depth is uint16 millimetres
WORLD_STATE_MAX_AGE_S = 1.0  # realtime: no frames rendered from a world state older than this
PROGRESS_PERIOD_S = 5.0
EXIT_OK, EXIT_BAD_INPUT = 0, 2


def depth_m_to_u16(depth_m: np.ndarray, scale_m: float = DEPTH_SCALE_M) -> np.ndarray:
    """float depth [m] (0 / NaN = no return) -> uint16 counts of `scale_m`, rounded, clipped."""
    d = np.nan_to_num(np.asarray(depth_m, dtype=np.float32) / np.float32(scale_m), nan=0.0)
    return np.clip(np.rint(d), 0, 65535).astype(np.uint16)


def pose_msg(T: np.ndarray) -> msgs.Pose:
    """A 4x4 pose as a bus Pose (position, unit quaternion w, x, y, z)."""
    q = matrix_to_quat(T[:3, :3])
    return msgs.Pose(pos=tuple(float(v) for v in T[:3, 3]), quat=tuple(float(v) for v in q))


def depth_frame_from_image(
    img: DepthImage,
    *,
    seq: int,
    stamp_ns: int,
    sim_time_s: float,
    world_seq: int | None,
    T_torso_cam: np.ndarray,
    odom_base: msgs.Pose | None = None,
) -> msgs.DepthFrame:
    """A rendered frame as the bus DepthFrame: depth in mm, the VIO camera pose, the VIO torso
    pose (camera pose @ inverse mount) as `base`, and motion's own torso estimate at the instant
    rendered (`WorldState.odom_torso`) as `odom_base`."""
    k = img.intrinsics
    T_cam = np.asarray(img.camera_pose_world, dtype=float)
    T_torso = T_cam @ np.linalg.inv(T_torso_cam)
    return msgs.DepthFrame(
        seq=seq,
        stamp_ns=stamp_ns,
        sim_time_s=sim_time_s,
        world_seq=world_seq,
        intrinsics=msgs.Intrinsics(
            fx=k.fx, fy=k.fy, cx=k.cx, cy=k.cy, width=k.width, height=k.height
        ),
        camera=pose_msg(T_cam),
        base=pose_msg(T_torso),
        depth=depth_m_to_u16(img.depth),
        odom_base=odom_base,
    )


class CameraCore:
    """Renders bus WorldStates into bus DepthFrames (no bus here)."""

    def __init__(self, camera: DepthCamera, *, lockstep: bool, seed: int):
        self.camera, self.lockstep, self.seed = camera, lockstep, int(seed)
        self._movable = set(camera.movable_blocks())
        self._T_torso_cam = camera.cfg.T_torso_cam()
        self.seq = 0
        self.unknown_blocks: set[str] = set()
        self.render_ms: collections.deque[float] = collections.deque(maxlen=300)
        self._last: tuple | None = None  # ((world seq, sim time), its frame): lockstep re-sends

    def apply_world(self, ws: msgs.WorldState) -> None:
        """Move the movable blocks to the world state's poses (others are static in the model)."""
        for b in ws.blocks:
            if b.id in self._movable:
                self.camera.set_block_pose(b.id, b.pos, b.quat)
            elif b.id not in self.unknown_blocks and not self._is_static(b.id):
                self.unknown_blocks.add(b.id)

    def _is_static(self, block_id: str) -> bool:
        return any(b.id == block_id for b in self.camera.course.blocks)

    def render(self, ws: msgs.WorldState) -> msgs.DepthFrame:
        """The depth frame seen from the world state's torso pose (paper §III camera + VIO).
        Lockstep: a world state received again (a re-sent sample) gets the same frame again; a
        second render would advance the VIO's noise, and every later frame with it."""
        if self.lockstep and self._last is not None and self._last[0] == (ws.seq, ws.sim_time_s):
            return self._last[1]
        self.apply_world(ws)
        if self.lockstep:
            draw = self.camera.cfg.noise_draw
            self.camera.reseed_noise(
                (self.seed & 0xFFFFFFFFFFFFFFFF, ws.seq) + ((draw,) if draw else ())
            )
        T_torso = pose_matrix(ws.torso.pos, ws.torso.quat)
        capture_ns = time.monotonic_ns()
        t0 = time.perf_counter()
        img = self.camera.render(T_torso, stamp_ns=int(round(ws.sim_time_s * 1e9)))
        self.seq += 1
        frame = depth_frame_from_image(
            img,
            seq=self.seq,
            stamp_ns=capture_ns,
            sim_time_s=ws.sim_time_s,
            world_seq=ws.seq,
            T_torso_cam=self._T_torso_cam,
            odom_base=ws.odom_torso,
        )
        self.render_ms.append((time.perf_counter() - t0) * 1e3)
        self._last = ((ws.seq, ws.sim_time_s), frame)
        return frame

    def progress(self) -> str:
        p50 = f"{statistics.median(self.render_ms):.1f}" if self.render_ms else "-"
        return f"frames {self.seq}, p50 render {p50} ms ({self.camera.backend})"


def load_camera_config(source: str | None, seed: int, noise_draw: int = 0) -> CameraConfig:
    """Section [camera] of the run's config TOML; the run seed seeds noise and VIO, and a
    `noise_draw` > 0 (`--noise-draw`) replaces the file's."""
    cfg = load(CameraConfig, source, section="camera") if source else CameraConfig()
    cfg = dataclasses.replace(cfg, seed=seed, vio=dataclasses.replace(cfg.vio, seed=seed))
    return dataclasses.replace(cfg, noise_draw=noise_draw) if noise_draw else cfg


def main(ns: argparse.Namespace) -> int:
    """Run the camera process until SIGTERM/SIGINT or Control("shutdown"); 0 then, 2 on bad
    configuration."""
    lockstep = ns.mode == "lockstep"
    try:  # a bad course raises CourseError -> exit 2 in deploy.cli
        cfg, course, keys, session, bus_cfg = start_process(
            ns, lambda path: load_camera_config(path, ns.seed, getattr(ns, "noise_draw", 0))
        )
    except StartupError as e:
        print(f"[{PROCESS}] {e}", flush=True)
        return EXIT_BAD_INPUT
    with session:
        shell = ProcessShell(session, keys, PROCESS, interrupt_startup=True)
        camera = None
        try:  # SIGTERM/SIGINT until "ready" (GL context, first render) leave at once
            # lockstep: every world state wakes the loop; realtime: the clock paces it
            with shell.uninterrupted():
                worlds = topic_mailbox(
                    session, keys, "world_state", wake=shell.wake if lockstep else None
                )
                shell.watch("world_state", worlds)
                frames_out = topic_publisher(session, keys, "depth_frame", lockstep=lockstep)
            camera = DepthCamera(course, cfg)
            core = CameraCore(camera, lockstep=lockstep, seed=ns.seed)
            x, y, yaw = course.start  # first render (GL context, caches) before "ready"
            camera.render(pose_matrix((x, y, 0.8), (np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2))))
            camera.vio.reset()  # the VIO starts at the first world state, as if just switched on
            if lockstep:  # motion's first world state, once camera is ready, asks for a frame
                shell.await_subscriber(frames_out, "vision")
            shell.log(
                f"ready: {course.name} seed {ns.seed}, {ns.mode}, {cfg.width_px}x{cfg.height_px} "
                f"@ {cfg.rate_hz:g} Hz, backend {camera.backend}, {bus_cfg.describe()}"
            )
            shell.set_state("ready", detail=core.progress())
        except StartupInterrupted:
            shell.log(f"stopping during start-up ({shell.stop_reason})")
            if camera is not None:
                camera.close()
            shell.finish()
            return EXIT_OK
        progress = RateLimiter(PROGRESS_PERIOD_S)
        period_s = 1.0 / cfg.rate_hz
        next_frame = time.monotonic()
        latest: msgs.WorldState | None = None
        latest_ns = 0
        skipped = 0
        n_unknown = 0

        def publish(ws: msgs.WorldState) -> None:
            try:
                frames_out.put(core.render(ws))
            except Exception as e:  # noqa: BLE001 - a world state that decoded but cannot be drawn
                shell.bad_input("world_state", f"world seq {ws.seq}: {type(e).__name__}: {e}")

        try:
            while not shell.stop.is_set():
                if lockstep:
                    shell.wait(0.5)
                    ws, _ = worlds.take()
                    if ws is not None:
                        publish(ws)
                else:
                    shell.wait(max(0.0, next_frame - time.monotonic()))
                    now = time.monotonic()
                    if now >= next_frame and not shell.stop.is_set():
                        next_frame += period_s
                        if now - next_frame > period_s:  # fell behind: skip, do not catch up
                            skipped += int((now - next_frame) / period_s)
                            next_frame = now + period_s
                        ws, ws_ns = worlds.take()
                        if ws is not None:
                            latest, latest_ns = ws, ws_ns
                        fresh = (time.monotonic_ns() - latest_ns) * 1e-9 <= WORLD_STATE_MAX_AGE_S
                        if latest is not None and fresh:
                            publish(latest)
                if len(core.unknown_blocks) > n_unknown:
                    n_unknown = len(core.unknown_blocks)
                    shell.bad_input(
                        "world_state", f"unknown block ids {sorted(core.unknown_blocks)}"
                    )
                shell.tick(detail=core.progress())
                if progress.due():
                    waiting = "" if latest is not None or lockstep else ", waiting for world state"
                    shell.log(
                        f"{core.progress()}, world states {worlds.received} (dropped "
                        f"{worlds.dropped}), skipped {skipped}, bad inputs {shell.bad_inputs}{waiting}"
                    )
        finally:
            camera.close()
        shell.log(f"stopping ({shell.stop_reason}): {core.progress()}")
        shell.finish()
        frames_out.close()
        worlds.close()
    return EXIT_OK
