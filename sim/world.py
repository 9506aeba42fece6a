"""The physics world: the biped (robot/biped.xml) on a course, stepped once per 2 ms tick.

The MuJoCo implementation of the motion loop's `motion_pc.backend.Backend` (in the manner of
upkie's backends): `reset(q_joints) -> Observation`, `step(joint_targets) -> Observation`,
`notify_liftoff`, `fallen`, `close()`. What the controller may use (joint encoders, IMU, ankle F/T,
sim time) is the `Observation` (robot/observation.py); ground truth (`truth()`, `sole_pose()`,
`world_state()`, and the landings through `sim.referee.Referee`) is for bookkeeping, the depth
camera and tests.

The world also runs the course's events (`shift_block` on the lift-off of the swing onto a block,
which the controller reports with `notify_liftoff`, or at a sim time) and detects falls
(INTERFACES.md §2): torso below 60 % of its standing height above the soles, any robot geom other
than a sole touching anything, or anything touching the pit floor.
"""

from __future__ import annotations

import dataclasses
import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass

import mujoco
import numpy as np

import robot
from robot.geometry import yaw_of
from robot.observation import Observation
from sim.course import Block, Course
from sim.scene import add_course, block_body_name


def build_spec(course: Course) -> mujoco.MjSpec:
    """The robot (robot/biped.xml) with the course's blocks and pit floor, as an `MjSpec`.

    The course goes in through the MjSpec API only (`sim.scene.add_course`), never as XML text.
    Element order is the one the model always had (the course's world geoms, reversed, then the
    floor; the movable blocks' mocap bodies, reversed, before the robot), so that contacts, and
    with them lockstep runs, stay the same: the robot XML gets one empty, unnamed mocap body per
    movable block in front of the robot, which `add_course` then fills.
    """
    root = ET.parse(robot.MODEL_PATH).getroot()
    wb = root.find("worldbody")
    assert wb is not None
    n_movable = sum(1 for b in course.blocks if b.movable)
    for _ in range(n_movable):
        wb.insert(0, ET.Element("body", {"mocap": "true"}))
    spec = mujoco.MjSpec.from_string(ET.tostring(root, encoding="unicode"))
    slots = []
    body = spec.worldbody.first_body()
    for _ in range(n_movable):
        slots.append(body)
        body = spec.worldbody.next_body(body)
    add_course(spec.worldbody, course, reverse=True, mocap_bodies=slots)
    return spec


def build_mjcf(course: Course) -> str:
    """MJCF text of `build_spec(course)` (written, and escaped, by MuJoCo itself)."""
    return build_spec(course).to_xml()


@dataclass(frozen=True)
class WorldConfig:
    substeps: int = 2  # physics steps per control tick (model timestep 1 ms -> 2 ms tick)
    fall_height_ratio: float = 0.6  # torso below this fraction of its standing height = fall
    spawn_clearance_m: float = 0.0005  # [m] soles start this far above the start block


@dataclass(frozen=True)
class Truth:
    torso_pos: np.ndarray  # [m]
    torso_quat: np.ndarray  # wxyz
    com: np.ndarray  # [m] whole-body CoM
    com_vel: np.ndarray  # [m/s]


@dataclass(frozen=True)
class WorldState:
    """Snapshot for the depth camera / viewer: enough to re-pose a copy of the model."""

    t_s: float
    qpos: np.ndarray  # full generalized positions
    torso_pos: np.ndarray
    torso_quat: np.ndarray
    feet: dict[str, tuple[float, float, float, float]]  # sole x, y, z, yaw
    blocks: dict[str, tuple[float, float, float, float]]  # movable blocks: centre x, y, z, yaw


@dataclass
class _Shift:
    block: int
    t0: float
    duration: float
    start: np.ndarray
    delta: np.ndarray


class World:
    """MuJoCo model of the biped on `course`."""

    def __init__(self, course: Course, cfg: WorldConfig | None = None):
        self.course = course
        self.cfg = cfg or WorldConfig()
        self.model = build_spec(course).compile()
        self.data = mujoco.MjData(self.model)
        m = self.model
        self.tick_s = self.cfg.substeps * m.opt.timestep
        self._qadr = np.array([m.jnt_qposadr[m.joint(n).id] for n in robot.JOINT_NAMES])
        self._vadr = np.array([m.jnt_dofadr[m.joint(n).id] for n in robot.JOINT_NAMES])
        self._act = np.array([m.actuator(n).id for n in robot.JOINT_NAMES])
        self._torso = m.body(robot.TORSO_BODY).id
        self._root_q = m.jnt_qposadr[m.joint(robot.ROOT_JOINT).id]
        self._sole_site = [m.site(robot.SOLE_SITE[s]).id for s in robot.SIDES]
        self._sole_geom = [m.geom(robot.SOLE_GEOM[s]).id for s in robot.SIDES]

        def sens(name: str) -> slice:
            i = m.sensor(name).id
            a = m.sensor_adr[i]
            return slice(a, a + m.sensor_dim[i])

        self._s_gyro, self._s_acc, self._s_quat = (
            sens(robot.IMU_GYRO),
            sens(robot.IMU_ACC),
            sens(robot.IMU_QUAT),
        )
        self._s_ft = [
            (sens(robot.FT_FORCE_SENSOR[s]), sens(robot.FT_TORQUE_SENSOR[s])) for s in robot.SIDES
        ]
        self._s_com = sens("truth_com")
        # geoms whose contact with anything is a fall: robot geoms but the soles, and the pit floor
        robot_bodies = {self._torso} | {b for b in range(m.nbody) if self._is_robot_body(b)}
        bad = np.zeros(m.ngeom, dtype=bool)
        for g in range(m.ngeom):
            if m.geom_bodyid[g] in robot_bodies and g not in self._sole_geom and m.geom_contype[g]:
                bad[g] = True
        pit = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "pit_floor")
        if pit >= 0:
            bad[pit] = True
        self._bad_geom = bad
        self._geom_name = [m.geom(g).name for g in range(m.ngeom)]
        # blocks: their current pose (movable ones move with events)
        self._blocks: list[Block] = list(course.blocks)
        self._block_index = {b.id: i for i, b in enumerate(course.blocks)}
        self._mocap = {}
        for i, b in enumerate(course.blocks):
            if b.movable:
                self._mocap[i] = m.body_mocapid[m.body(block_body_name(b.id)).id]
        self.obs = Observation()
        self._shifts: list[_Shift] = []
        self._fired: set[int] = set()
        self._push_until = -1.0
        self.standing_height_m = 0.0
        self.fall_reason: str | None = None

    def _is_robot_body(self, b: int) -> bool:
        m = self.model
        while b > 0:
            if b == self._torso:
                return True
            b = m.body_parentid[b]
        return False

    # ------------------------------------------------------------------ reset / step
    def start_block(self) -> Block:
        x, y, _ = self.course.start
        b = self.course.block_under(x, y)
        if b is None:
            raise ValueError("course start is not on a block")
        return b

    def reset(self, q_joints: np.ndarray) -> Observation:
        """Place the robot with joint angles `q_joints` standing at `course.start`, soles on its block.

        The torso is upright with the start heading; the soles' midpoint is put over the start point.
        """
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        self._blocks = list(self.course.blocks)
        for i, mid in self._mocap.items():
            b = self._blocks[i]
            d.mocap_pos[mid] = b.center
            d.mocap_quat[mid] = (math.cos(b.yaw / 2), 0.0, 0.0, math.sin(b.yaw / 2))
        self._shifts.clear()
        self._fired.clear()
        self._push_until = -1.0
        self.fall_reason = None
        x0, y0, yaw0 = self.course.start
        r = self._root_q
        d.qpos[r : r + 3] = (0.0, 0.0, 1.0)
        d.qpos[r + 3 : r + 7] = (math.cos(yaw0 / 2), 0.0, 0.0, math.sin(yaw0 / 2))
        d.qpos[self._qadr] = q_joints
        mujoco.mj_kinematics(m, d)
        soles = d.site_xpos[self._sole_site]
        mid = soles.mean(axis=0)
        top = self.start_block().top_z
        d.qpos[r] += x0 - mid[0]
        d.qpos[r + 1] += y0 - mid[1]
        d.qpos[r + 2] += top + self.cfg.spawn_clearance_m - soles[:, 2].min()
        d.ctrl[self._act] = q_joints
        mujoco.mj_forward(m, d)
        self.standing_height_m = float(
            d.xpos[self._torso, 2] - d.site_xpos[self._sole_site, 2].mean()
        )
        self._read()
        return self.obs

    def step(self, joint_targets: np.ndarray) -> Observation:
        """Hold `joint_targets` [rad] (servo set points) for one tick, then read the sensors."""
        m, d = self.model, self.data
        d.ctrl[self._act] = joint_targets
        t = d.time
        if self._shifts:
            self._run_shifts(t)
        for ev_i, ev in enumerate(self.course.events):
            if ev.time_s is not None and ev_i not in self._fired and t >= ev.time_s:
                self._fire(ev_i, t)
        if self._push_until >= 0.0 and t >= self._push_until:
            d.xfrc_applied[self._torso] = 0.0
            self._push_until = -1.0
        for _ in range(self.cfg.substeps):
            mujoco.mj_step(m, d)
        self._read()
        if self.fall_reason is None:
            self._check_fall()
        return self.obs

    def _read(self) -> None:
        d, o = self.data, self.obs
        o.t_s = d.time
        o.q[:] = d.qpos[self._qadr]
        o.qd[:] = d.qvel[self._vadr]
        o.tau[:] = d.actuator_force[self._act]
        s = d.sensordata
        o.gyro[:] = s[self._s_gyro]
        o.acc[:] = s[self._s_acc]
        o.quat[:] = s[self._s_quat]
        for k in range(2):
            fs, ts = self._s_ft[k]
            o.ft[k, 0:3] = s[fs]
            o.ft[k, 3:6] = s[ts]

    def _check_fall(self) -> None:
        d = self.data
        n = d.ncon
        if n:
            g = d.contact.geom
            bad = self._bad_geom[g[:, 0]] | self._bad_geom[g[:, 1]]
            if bad.any():
                k = int(np.argmax(bad))
                a, b = self._geom_name[g[k, 0]], self._geom_name[g[k, 1]]
                self.fall_reason = f"contact {a} - {b} at t={d.time:.3f} s"
                return
        h = d.xpos[self._torso, 2] - 0.5 * (
            d.site_xpos[self._sole_site[0], 2] + d.site_xpos[self._sole_site[1], 2]
        )
        if h < self.cfg.fall_height_ratio * self.standing_height_m:
            self.fall_reason = f"torso {h:.3f} m above the soles (< {self.cfg.fall_height_ratio:.0%} of standing) at t={d.time:.3f} s"

    @property
    def fallen(self) -> bool:
        return self.fall_reason is not None

    @property
    def t_s(self) -> float:
        return float(self.data.time)

    # ------------------------------------------------------------------ events and disturbances
    def notify_liftoff(self, side: str, target_xy: tuple[float, float]) -> None:
        """The `side` foot lifted off towards `target_xy`: fire `swing_onto` events of that block."""
        del side
        b = self.block_under(float(target_xy[0]), float(target_xy[1]))
        if b is None:
            return
        for ev_i, ev in enumerate(self.course.events):
            if ev.swing_onto == b.id and ev_i not in self._fired:
                self._fire(ev_i, self.data.time)

    def _fire(self, ev_i: int, t: float) -> None:
        ev = self.course.events[ev_i]
        self._fired.add(ev_i)
        bi = self._block_index[ev.block]
        self._shifts.append(
            _Shift(
                bi,
                t + ev.delay_s,
                ev.duration_s,
                np.array(self._blocks[bi].center),
                np.array(ev.delta),
            )
        )

    def _run_shifts(self, t: float) -> None:
        done = []
        for s in self._shifts:
            if t < s.t0:
                continue
            a = min(1.0, (t - s.t0) / s.duration)
            c = s.start + a * s.delta
            self.data.mocap_pos[self._mocap[s.block]] = c
            self._blocks[s.block] = dataclasses.replace(
                self._blocks[s.block], center=tuple(float(v) for v in c)
            )
            if a >= 1.0:
                done.append(s)
        for s in done:
            self._shifts.remove(s)

    def push(self, force_xyz: tuple[float, float, float], duration_s: float) -> None:
        """Apply a force [N] at the torso's CoM for `duration_s` [s] from now (xfrc_applied)."""
        self.data.xfrc_applied[self._torso, 0:3] = force_xyz
        self._push_until = self.data.time + duration_s

    # ------------------------------------------------------------------ ground truth
    def blocks_now(self) -> list[Block]:
        """The course's blocks where they are now (movable ones may have moved)."""
        return list(self._blocks)

    def block_under(self, x: float, y: float) -> Block | None:
        """The highest block (as it is now) whose top contains (x, y)."""
        best = None
        p = np.array([[x, y]])
        for b in self._blocks:
            if b.contains_xy(p)[0] and (best is None or b.top_z > best.top_z):
                best = b
        return best

    def _sync(self) -> None:
        """Positions of bodies and sites from the current qpos (after mj_step they lag it by one
        physics step); for the ground-truth read-outs, not the controller's path."""
        mujoco.mj_kinematics(self.model, self.data)

    def sole_pose(self, side: str) -> tuple[float, float, float, float]:
        """Ground-truth sole (bottom centre) pose x, y, z, yaw."""
        self._sync()
        k = robot.SIDES.index(side)
        sid = self._sole_site[k]
        p = self.data.site_xpos[sid]
        R = self.data.site_xmat[sid].reshape(3, 3)
        return (float(p[0]), float(p[1]), float(p[2]), yaw_of(R))

    def truth(self) -> Truth:
        d = self.data
        r = self._root_q
        return Truth(
            torso_pos=d.qpos[r : r + 3].copy(),
            torso_quat=d.qpos[r + 3 : r + 7].copy(),
            com=d.sensordata[self._s_com].copy(),
            com_vel=self._subtree_linvel(),
        )

    def _subtree_linvel(self) -> np.ndarray:
        mujoco.mj_subtreeVel(self.model, self.data)
        return self.data.subtree_linvel[self._torso].copy()

    def world_state(self) -> WorldState:
        d = self.data
        r = self._root_q
        blocks = {}
        for i in self._mocap:
            b = self._blocks[i]
            blocks[b.id] = (b.center[0], b.center[1], b.center[2], b.yaw)
        return WorldState(
            t_s=float(d.time),
            qpos=d.qpos.copy(),
            torso_pos=d.qpos[r : r + 3].copy(),
            torso_quat=d.qpos[r + 3 : r + 7].copy(),
            feet={s: self.sole_pose(s) for s in robot.SIDES},
            blocks=blocks,
        )

    def close(self) -> None:
        """Release the model (the world is unusable afterwards)."""
        self.data = None  # type: ignore[assignment]
        self.model = None  # type: ignore[assignment]
