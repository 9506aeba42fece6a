"""The map frame (VIO) and motion's footstep frame (leg odometry): one rigid transform per frame.

The map of a depth frame is built in the frame the VIO reports the camera in (paper §IV: a local
map, regenerated every frame, so VIO drift never accumulates *in* the map). The Motion PC's SDB,
its plan requests and the footsteps it executes are in its own frame: the stance foot where the
leg odometry put it (measured at each touchdown from the other foot's kinematics). The two drift
apart as the robot walks: the VIO by its random walk, the odometry by a few mm per metre of
uneven ground — mostly in height, where each step up or down adds the legs' compliance error
(measured: 1 cm after ~150 stepping-stone footsteps, and from then on the robot's landings creep
until it falls, because the map's heights no longer match the stance heights they are planned
from).

Both processes know the torso at the frame's capture instant: the VIO in the map frame
(`DepthFrame.base`) and motion in its own (`DepthFrame.odom_base`, from `WorldState.odom_torso`).
The gravity-aligned transform between them (x, y, z, yaw: roll and pitch are observable from
gravity in both) takes a request into the map frame and the planned footsteps back, so each plan is
relative to the torso as both frames saw it at that instant, and no drift between them matters.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from robot.geometry import pose_matrix, yaw_of
from shared import messages as msgs
from vision_pc.plan_types import Footstep, Plan

__all__ = [
    "FrameAlignment",
    "alignment_from_frame",
    "base4_of",
    "plan_to_motion",
    "request_to_map",
]


def _wrap(a: float) -> float:
    # not robot.geometry.wrap_angle: atan2 keeps a drift of 1e-17 rad exact, where the % form rounds
    return math.atan2(math.sin(a), math.cos(a))


def base4_of(T: np.ndarray) -> tuple[float, float, float, float]:
    """A 4x4 body pose as (x, y, z, yaw): position and heading of its x axis on the ground."""
    return (float(T[0, 3]), float(T[1, 3]), float(T[2, 3]), yaw_of(T[:3, :3]))


def _base4(pose: msgs.Pose) -> tuple[float, float, float, float]:
    return base4_of(pose_matrix(pose.pos, pose.quat))


@dataclass(frozen=True)
class FrameAlignment:
    """motion = Rz(dyaw) @ map + (dx, dy, dz); yaw_motion = yaw_map + dyaw. Identity by default."""

    dx: float = 0.0  # [m]
    dy: float = 0.0  # [m]
    dz: float = 0.0  # [m]
    dyaw: float = 0.0  # [rad]

    @classmethod
    def from_bases(
        cls,
        map_base: tuple[float, float, float, float],
        motion_base: tuple[float, float, float, float],
    ) -> FrameAlignment:
        """The transform that takes one body's pose in the map frame (x, y, z, yaw) to its pose in
        motion's frame."""
        xm, ym, zm, am = (float(v) for v in map_base)
        xo, yo, zo, ao = (float(v) for v in motion_base)
        dyaw = _wrap(ao - am)
        c, s = math.cos(dyaw), math.sin(dyaw)
        return cls(xo - (c * xm - s * ym), yo - (s * xm + c * ym), zo - zm, dyaw)

    @property
    def is_identity(self) -> bool:
        return self.dx == 0.0 and self.dy == 0.0 and self.dz == 0.0 and self.dyaw == 0.0

    @property
    def offset_m(self) -> float:
        """Length of the translation (for logs: how far the two frames have drifted apart)."""
        return math.sqrt(self.dx * self.dx + self.dy * self.dy + self.dz * self.dz)

    def point_to_motion(self, x: float, y: float, z: float) -> tuple[float, float, float]:
        c, s = math.cos(self.dyaw), math.sin(self.dyaw)
        return (c * x - s * y + self.dx, s * x + c * y + self.dy, z + self.dz)

    def point_to_map(self, x: float, y: float, z: float) -> tuple[float, float, float]:
        c, s = math.cos(self.dyaw), math.sin(self.dyaw)
        u, v = x - self.dx, y - self.dy
        return (c * u + s * v, -s * u + c * v, z - self.dz)

    def to_motion(
        self, x: float, y: float, z: float, yaw: float
    ) -> tuple[float, float, float, float]:
        """A pose (x, y, z, yaw) from the map frame to motion's."""
        return (*self.point_to_motion(x, y, z), _wrap(yaw + self.dyaw))

    def to_map(self, x: float, y: float, z: float, yaw: float) -> tuple[float, float, float, float]:
        """A pose (x, y, z, yaw) from motion's frame to the map frame."""
        return (*self.point_to_map(x, y, z), _wrap(yaw - self.dyaw))


def alignment_from_frame(frame: msgs.DepthFrame) -> FrameAlignment:
    """The map -> motion transform of one frame: identity if it carries no `odom_base`."""
    if frame.odom_base is None:
        return FrameAlignment()
    return FrameAlignment.from_bases(_base4(frame.base), _base4(frame.odom_base))


def _footstep_to_map(f: msgs.Footstep, a: FrameAlignment) -> msgs.Footstep:
    x, y, z, yaw = a.to_map(f.x, f.y, f.z, f.yaw)
    return msgs.Footstep(side=f.side, x=x, y=y, z=z, yaw=yaw)


def request_to_map(req: msgs.PlanRequest, a: FrameAlignment) -> msgs.PlanRequest:
    """A plan request's stance, held target and swing foot from motion's frame into the map frame
    (the goal is the course's, a world point, and stays as it is)."""
    if a.is_identity:
        return req
    swing_pos = req.swing_pos
    if swing_pos is not None:
        swing_pos = a.point_to_map(*swing_pos)
    return dataclasses.replace(
        req,
        stance=_footstep_to_map(req.stance, a),
        target=None if req.target is None else _footstep_to_map(req.target, a),
        swing_pos=swing_pos,
        other_foot=None if req.other_foot is None else _footstep_to_map(req.other_foot, a),
    )


def plan_to_motion(plan: Plan, a: FrameAlignment, held: msgs.Footstep | None = None) -> Plan:
    """A plan from the map frame into motion's. A first footstep that keeps the swing's target
    (`plan.kept_target`) becomes `held` (the request's own target, motion's frame) exactly, so the
    round trip through the map frame never moves a landing by a rounding error."""
    if a.is_identity or not plan.footsteps:
        return plan
    steps = [Footstep(f.side, *a.to_motion(f.x, f.y, f.z, f.yaw)) for f in plan.footsteps]
    if plan.kept_target and held is not None and held.side == steps[0].side:
        steps[0] = Footstep(held.side, held.x, held.y, held.z, held.yaw)
    return dataclasses.replace(plan, footsteps=tuple(steps))
