"""One 2 ms tick of the walking controller (paper §VI), no I/O, no MuJoCo handle.

    sense -> estimate -> gait / SDB -> ZMP reference + preview (every tick: short cycle) ->
    swing (re-targeted when footstep 0 of the SDB changed) -> stabilise -> IK -> joint set points

The preview plans the LIPM around the swing legs' own ZMP shift (`swing_zmp`, a simplified
dynamics filter): it is fed p_ref - dp, and the stabiliser's reference is the pattern's ZMP plus dp,
so that the robot's multi-body ZMP tracks p_ref. A landing change too late for the swing's time
(its planned foot acceleration beyond `retarget_acc_max_mps2`) lengthens the swing: balance
control's write into the SDB (paper §VI-A). The servo set points of unloaded legs carry a velocity
feed-forward; in the stabiliser's torque mode the loaded ankles' set points are computed from the
encoders so that the position servo applies the wanted ankle torque.

Whole-body reference: the preview gives the CoM in x, y (plus the stabiliser's damping correction);
its height is the constant LIPM height above the mean support height of the two feet (the swing
foot's share moves from its lift-off height to its target's: stairs, uneven stones). The torso is
placed so that the model's CoM (`kinematics.com_in_torso` of the last commanded posture) is at that
reference, upright, heading the feet's mean yaw. The soles are at their reference poses (stance: the
SDB's measured pose plus the leg-length offset; swing: the swing trajectory), tilted by the ankle
damping offsets. A foot not carrying weight is placed through the *measured* torso pose instead of
the reference one, so that it lands (and stays) where it should in the world.

Landings: the gait ends a swing at its planned time; the landed pose is measured from the other
foot's kinematics at touchdown and again once the foot has settled and carries weight (it may
bounce and skid a few mm first), which keeps the odometry from drifting.

Footsteps come in through `write_footsteps` (validated by the SDB; during a swing it supplies the
swing state the SDB needs for the retarget limits), at any time between ticks.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

import robot
from motion_pc import kinematics as kin
from motion_pc.estimator import Estimator, EstimatorConfig
from motion_pc.gait import FALLEN, LIFTOFF, NO_EVENT, STOPPED, TOUCHDOWN, Gait, GaitConfig
from motion_pc.preview import PreviewConfig, PreviewController
from motion_pc.sdb import F_X, F_YAW, SdbConfig, StepDataBuffer, SwingState, WriteResult
from motion_pc.stabilizer import Stabilizer, StabilizerConfig
from motion_pc.swing import SwingConfig, SwingTrajectory
from motion_pc.swing_zmp import SwingZmp, SwingZmpConfig
from motion_pc.zmp_reference import DOUBLE, SINGLE, STANDING, ZmpReference, ZmpReferenceConfig
from robot.geometry import yaw_of
from robot.observation import Observation
from robot.side import NO_SIDE

__all__ = [
    "Controller",
    "ControllerConfig",
    "NO_EVENT",
    "LIFTOFF",
    "TOUCHDOWN",
    "STOPPED",
    "STANDING",
    "DOUBLE",
    "SINGLE",
    "FALLEN",
]


@dataclass(frozen=True)
class ControllerConfig:
    dt_s: float = robot.CONTROL_DT_S  # [s] tick
    com_height_m: float = 0.66  # [m] LIPM height of the CoM above the mean support height (z_c)
    preview: PreviewConfig = field(default_factory=PreviewConfig)  # its com_height_m is overridden
    zmp: ZmpReferenceConfig = field(default_factory=ZmpReferenceConfig)
    sdb: SdbConfig = field(default_factory=SdbConfig)
    estimator: EstimatorConfig = field(default_factory=EstimatorConfig)
    stabilizer: StabilizerConfig = field(default_factory=StabilizerConfig)
    gait: GaitConfig = field(default_factory=GaitConfig)
    swing_zmp: SwingZmpConfig = field(default_factory=SwingZmpConfig)
    # horizontal travel until 5 mm above the higher block top and a 30 % descent: late retargets
    # keep more time to travel (measured: better landings on every course than the 2 cm / 40 %)
    swing: SwingConfig = field(
        default_factory=lambda: SwingConfig(
            edge_margin_m=0.005, descend_fraction=0.3, touchdown_speed_mps=0.15
        )
    )
    # a landed foot settles (it may bounce and skid a little before it carries weight): it joins
    # the kinematic anchors, and its pose in the SDB is re-measured, once it has been down at least
    # landing_settle_s and carries loaded_force_ratio of the weight (at the latest at the next lift-off)
    landing_settle_s: float = 0.04  # [s]
    remeasure_landing: bool = True
    # An unloaded foot follows its leg's set points, so it is placed through the torso pose the
    # estimator measures (IMU attitude + leg kinematics) instead of the reference torso pose, which
    # the real torso tracks with some error: a swing foot then lands where it should in the world,
    # and a foot just landed stays where it landed until it carries weight.
    unloaded_in_measured_frame: bool = True
    frame_blend_s: float = 0.06  # [s] ramps between the two frames (after lift-off, once loaded)
    loaded_force_ratio: float = 0.25  # a foot carrying this fraction of the weight is loaded
    # a late landing change whose planned foot acceleration exceeds these (along, across the stance
    # foot) lengthens the swing (balance control's SDB write), by steps up to the maximum
    retarget_acc_max_mps2: tuple[float, float] = (40.0, 25.0)  # [m/s^2]
    retarget_max_extension_s: float = 0.2  # [s]
    retarget_extension_step_s: float = 0.01  # [s]
    # velocity feed-forward of the servo set points: "off", "swing" (legs not in contact) or "all"
    servo_velocity_ff: str = "swing"

    def __post_init__(self) -> None:
        if self.servo_velocity_ff not in ("off", "swing", "all"):
            raise ValueError(
                f"servo_velocity_ff must be 'off', 'swing' or 'all', got {self.servo_velocity_ff!r}"
            )
        if min(self.retarget_acc_max_mps2) <= 0 or self.retarget_extension_step_s <= 0:
            raise ValueError("need retarget_acc_max_mps2 > 0 and retarget_extension_step_s > 0")


_SERVO_KP = robot.SERVO_KP * 2  # per joint of the controller's order (left leg, right leg)
_SERVO_KV = tuple(kv + robot.JOINT_DAMPING for kv in robot.SERVO_KV * 2)  # servo + joint damping


class Controller:
    """The walking controller. `tick(obs) -> joint set points (12,)`; after a tick `event` is one of
    NO_EVENT / LIFTOFF / TOUCHDOWN / STOPPED and `event_side` its foot (0 left, 1 right)."""

    def __init__(
        self,
        cfg: ControllerConfig,
        left_pose: tuple[float, float, float, float],
        right_pose: tuple[float, float, float, float],
    ):
        self.cfg = cfg
        dt = cfg.dt_s
        zc = cfg.com_height_m
        pcfg = cfg.preview
        if pcfg.com_height_m != zc or pcfg.dt_s != dt:
            pcfg = PreviewConfig(
                dt_s=dt,
                horizon_s=pcfg.horizon_s,
                com_height_m=zc,
                g=pcfg.g,
                q_e=pcfg.q_e,
                q_x=pcfg.q_x,
                r=pcfg.r,
            )
        self.preview = PreviewController(pcfg)
        self.zref = ZmpReference(cfg.zmp, n=self.preview.n)
        self.sdb = StepDataBuffer(cfg.sdb, left_pose, right_pose)
        self.estimator = Estimator(cfg.estimator, dt, zc)
        self.omega = self.estimator.omega
        self.stabilizer = Stabilizer(cfg.stabilizer, dt, self.omega)
        self.gait = Gait(cfg.gait, self.zref)
        self.swing = SwingTrajectory(cfg.swing)
        self._swing_trial = SwingTrajectory(cfg.swing)  # scratch plan for the retarget timing
        self.swing_zmp = SwingZmp(cfg.swing_zmp, self.preview.n, dt, zc)
        self._zmp_plan = np.zeros((self.preview.n, 2))  # the preview's input: zref - swing shift
        self.zmp_cmd = np.zeros(2)  # the pattern's multi-body ZMP (stabiliser's reference)
        # preallocated per-tick state
        self.q_cmd = np.zeros(robot.N_JOINTS)  # [rad] joint set points (the output)
        self.feet_ref = np.zeros((2, 4))  # reference sole poses x, y, z, yaw (world)
        self.com_ref = np.zeros(3)  # [m] commanded CoM (after the stabiliser)
        self.p_torso_ref = np.zeros(3)
        self.R_torso_ref = np.eye(3)
        self.frame_weight = np.zeros(2)  # per foot: 0 = reference torso frame, 1 = measured
        self._com_t = np.zeros(3)
        self._ik_work = (np.zeros((3, 3, 3)), np.zeros((3, 3)))  # whole_body_ik's scratch
        self._anchors = np.zeros((2, 4))
        self._weights = np.zeros(2)
        self._swing_target = np.zeros(4)  # x, y, z, yaw the swing is heading to
        self._swing_p0 = np.zeros(4)
        self._swing_version = -1
        self._support_acc = 0.0
        self._q_vff_prev = np.zeros(robot.N_JOINTS)
        self._vff_ready = False
        self.event = NO_EVENT
        self.event_side = NO_SIDE
        self.landed_side = NO_SIDE  # set on the tick a landed pose is final (settled), else NO_SIDE
        self._settling = NO_SIDE
        self._settle_t = 0.0
        self.replanned_this_swing = False
        self.n_retargets = 0
        self.last_target = np.zeros(4)  # the target held by the last swing when it landed
        self.last_replanned = False
        self.last_landed = np.zeros(4)
        self.t_s = 0.0

    # ------------------------------------------------------------------ set-up
    def standing_posture(self) -> np.ndarray:
        """Joint angles of the standing posture on the start poses (for `World.reset`)."""
        self._set_feet_from_sdb()
        mid = 0.5 * (self.feet_ref[0, :3] + self.feet_ref[1, :3])
        self._com_t[:] = (0.0, 0.0, 0.0)
        for _ in range(6):  # fixed point: torso such that the model CoM is over the feet midpoint
            self._whole_body(mid[0], mid[1], mid[2] + self.cfg.com_height_m)
        return self.q_cmd.copy()

    def reset(self, obs: Any) -> None:
        """Start standing on the start poses from the observation `obs` (after `World.reset`)."""
        self.standing_posture()
        self.gait.reset()
        self._settling = NO_SIDE
        self.frame_weight[:] = 0.0
        self.stabilizer.reset()
        self._vff_ready = False
        self.estimator.reset()
        self._update_estimate(obs)
        mid = 0.5 * (self.feet_ref[0, :2] + self.feet_ref[1, :2])
        self.preview.reset(mid)
        self.zref.fill(self.sdb, STANDING, 0.0)
        self.t_s = obs.t_s

    # ------------------------------------------------------------------ footsteps in
    def write_footsteps(self, steps: Any, *, source: str, from_index: int = 0) -> WriteResult:
        """Validated write into the Step Data Buffer (see `StepDataBuffer.write`)."""
        state = None
        if self.gait.phase == SINGLE:
            remaining = self.swing.remaining_s(self.gait.elapsed_s)
            k = self.gait.swing_side
            state = SwingState((float(self.feet_ref[k, 0]), float(self.feet_ref[k, 1])), remaining)
        return self.sdb.write(
            steps, source=source, now_s=self.t_s, swing_state=state, from_index=from_index
        )

    # ------------------------------------------------------------------ the tick
    def tick(self, obs: Any) -> np.ndarray:
        """One control period: observation in, joint set points out."""
        cfg = self.cfg
        self.t_s = obs.t_s
        self.event = NO_EVENT
        self.landed_side = NO_SIDE
        gait, sdb = self.gait, self.sdb
        if gait.phase == FALLEN:
            return self.q_cmd
        self._update_estimate(obs)
        # gait and Step Data Buffer
        swing_fz = self.estimator.fz[gait.swing_side] if gait.phase == SINGLE else 0.0
        ev = gait.tick(cfg.dt_s, sdb, swing_fz)
        if ev == TOUCHDOWN:
            k = gait.swing_side
            est = self.estimator
            p, R = est.p_sole[k], est.R_sole[k]
            landed = (float(p[0]), float(p[1]), float(p[2]), yaw_of(R))
            self.last_target[:] = self._swing_target
            self.last_replanned = self.replanned_this_swing
            self.last_landed[:] = landed
            self.event, self.event_side = TOUCHDOWN, k
            gait.touchdown(sdb, landed)
            self._settling, self._settle_t = k, 0.0
        elif self._settling != NO_SIDE:
            self._settle_landing(ev == LIFTOFF)
        if ev == LIFTOFF:
            k = gait.swing_side
            self._swing_p0[:] = sdb.poses[k]
            self._swing_target[:] = sdb.buffer[0, F_X : F_YAW + 1]
            self._swing_version = sdb.version
            self.replanned_this_swing = False
            z_stance = float(sdb.poses[1 - k][2])  # the swing passes beside the stance foot
            self.swing.start(self._swing_p0, self._swing_target, gait.duration_s, z_stance)
            self.event, self.event_side = LIFTOFF, k
        elif ev == STOPPED:
            self.event, self.event_side = STOPPED, NO_SIDE
        # reference: rebuilt from the SDB every tick (short cycle)
        self.zref.fill(sdb, gait.phase, gait.elapsed_s, from_standing=gait.from_standing)
        pv = self.preview
        if cfg.swing_zmp.enabled:  # dynamics filter: the LIPM plans around the swing legs' shift
            dp = self.swing_zmp.fill(self.zref, sdb, gait.phase, gait.elapsed_s, self.swing)
            np.subtract(self.zref.zmp, dp, out=self._zmp_plan)
            pv.step(self._zmp_plan)
            self.zmp_cmd[0] = pv.zmp[0] + dp[1, 0]
            self.zmp_cmd[1] = pv.zmp[1] + dp[1, 1]
        else:
            pv.step(self.zref.zmp)
            self.zmp_cmd[:] = pv.zmp
        # swing foot
        self._set_feet_from_sdb()
        if gait.phase == SINGLE:
            k = gait.swing_side
            if sdb.version != self._swing_version:
                self._swing_version = sdb.version
                tgt = sdb.buffer[0, F_X : F_YAW + 1]
                if (
                    abs(tgt[0] - self._swing_target[0]) > 1e-9
                    or abs(tgt[1] - self._swing_target[1]) > 1e-9
                    or abs(tgt[2] - self._swing_target[2]) > 1e-9
                    or abs(tgt[3] - self._swing_target[3]) > 1e-9
                ):
                    self._swing_target[:] = tgt
                    self._retarget_swing(k)
                    self.replanned_this_swing = True
                    self.n_retargets += 1
            pos, _ = self.swing.sample(gait.elapsed_s)
            self.feet_ref[k, :] = pos
        # stabiliser
        contact = gait.contact()
        est = self.estimator
        st = self.stabilizer
        z_sup = self._support_height()
        st.update(
            contact,
            self.feet_ref,
            est.com,
            est.comd,
            pv.com,
            pv.comd,
            self.zmp_cmd,
            est.fz,
            est.cop_local,
            est.fxy,
            self._support_acc,
        )
        # offsets apply to both soles: they leak to zero in swing, so lift-off does not jump
        self.feet_ref[0, 2] += st.dz[0] + st.dz_common
        self.feet_ref[1, 2] += st.dz[1] + st.dz_common
        self._update_frame_weights(contact)
        self._whole_body(
            pv.com[0] + st.dcom[0],
            pv.com[1] + st.dcom[1],
            z_sup + cfg.com_height_m + st.dcom_z,
        )
        self._servo_feed_forward()
        self._ankle_torque_set_points(obs)
        return self.q_cmd

    def _servo_feed_forward(self) -> None:
        """Velocity feed-forward through the position servos: q* = q_ik + (k_v / k_p) q_ik', so the
        servo's damping acts on the tracking error, not on the motion (no k_v/k_p q' of lag)."""
        mode = self.cfg.servo_velocity_ff
        if mode == "off":
            return
        qp, q, dt = self._q_vff_prev, self.q_cmd, self.cfg.dt_s
        contact = self.gait.contact()
        for k in range(2):
            on = mode == "all" or not contact[k]
            for i in range(6 * k, 6 * k + 6):
                rate = (q[i] - qp[i]) / dt
                qp[i] = q[i]
                if on and self._vff_ready:
                    q[i] += _SERVO_KV[i] / _SERVO_KP[i] * rate
        self._vff_ready = True

    def _ankle_torque_set_points(self, obs: Any) -> None:
        """Torque mode of the stabiliser: each loaded sole's ankle pitch/roll set point becomes
        q* = q + (tau + (k_v + d) q') / k_p (the position servo of `robot` then applies tau),
        blended with the IK set point by `ankle_tau_weight`."""
        st = self.stabilizer
        for k in range(2):
            w = st.ankle_tau_weight[k]
            if w <= 0.0:
                continue
            for j in range(2):
                i = 6 * k + 4 + j
                q_t = obs.q[i] + (st.ankle_tau[k, j] + _SERVO_KV[i] * obs.qd[i]) / _SERVO_KP[i]
                self.q_cmd[i] += w * (q_t - self.q_cmd[i])

    def _retarget_swing(self, k: int) -> None:
        """Replan the swing of foot k onto `_swing_target`. A late change may need a foot
        acceleration the robot cannot carry (the swing leg's reaction is a ZMP shift of
        `swing_zmp.gain` per m/s^2, and the stance sole is only 13 cm wide): then the swing is
        lengthened, in `retarget_extension_step_s` steps up to `retarget_max_extension_s`, until the
        planned acceleration along / across the stance foot stays within `retarget_acc_max_mps2`,
        and the new timing is written into the SDB (balance control's write, source
        "stabilizer")."""
        cfg, g, sw = self.cfg, self.gait, self.swing
        t0 = g.duration_s
        yaw = float(self.sdb.poses[1 - k, 3])
        lim_a, lim_c = cfg.retarget_acc_max_mps2
        best = t0
        trial = self._swing_trial
        n_try = int(round(cfg.retarget_max_extension_s / cfg.retarget_extension_step_s))
        for i in range(n_try + 1):
            d = t0 + i * cfg.retarget_extension_step_s
            if d > self.sdb.cfg.t_single_max_s:
                break
            trial.copy_from(sw)
            trial.retarget(self._swing_target, g.elapsed_s, d)
            a_along, a_across = trial.peak_horizontal_acc(g.elapsed_s, yaw)
            best = d
            if a_along <= lim_a and a_across <= lim_c:
                break
        if best > t0 + 1e-9:
            res = self.sdb.extend_swing(best, source="stabilizer", now_s=self.t_s)
            if res.ok:
                self._swing_version = self.sdb.version
                g.duration_s = best
            else:
                best = t0
        sw.retarget(self._swing_target, g.elapsed_s, best)

    def _support_height(self) -> float:
        """Mean height of the two feet's supports [m]: in single support the swing foot counts with
        a height moving smoothly from its lift-off height to its target's, so the CoM steps up or
        down with the feet (stairs, uneven stones) and is continuous at lift-off and touchdown."""
        g, poses = self.gait, self.sdb.poses
        self._support_acc = 0.0  # [m/s^2] its acceleration (the vertical damping's reference)
        if g.phase != SINGLE:
            return 0.5 * (poses[0, 2] + poses[1, 2])
        k = g.swing_side
        T = g.duration_s
        u = g.elapsed_s / T
        s = min(1.0, max(0.0, u))
        dz = self._swing_target[2] - self._swing_p0[2]
        if 0.0 < u < 1.0:
            self._support_acc = 0.5 * dz * 60.0 * s * (1.0 - s) * (1.0 - 2.0 * s) / (T * T)
        s = s * s * s * (10.0 - 15.0 * s + 6.0 * s * s)
        z_swing = self._swing_p0[2] + s * dz
        return 0.5 * (poses[1 - k, 2] + z_swing)

    def _update_frame_weights(self, contact: tuple[bool, bool]) -> None:
        """Per foot, ramp towards the measured frame while unloaded, back once loaded."""
        if not self.cfg.unloaded_in_measured_frame:
            return
        step = self.cfg.dt_s / self.cfg.frame_blend_s
        loaded = self.cfg.loaded_force_ratio * self.stabilizer.weight_n
        for k in range(2):
            w = self.frame_weight[k]
            if not contact[k] or (w > 0.0 and self.estimator.fz[k] < loaded):
                self.frame_weight[k] = min(1.0, w + step) if not contact[k] else w
            else:
                self.frame_weight[k] = max(0.0, w - step)

    def _settle_landing(self, force_final: bool) -> None:
        """End the settling of a just-landed foot once it is down `landing_settle_s` and loaded:
        re-measure its pose from the other foot's kinematics into the SDB; the landing is then
        final (`landed_side`: the world measures it on that tick)."""
        k = self._settling
        self._settle_t += self.cfg.dt_s
        loaded = self.estimator.fz[k] >= self.cfg.loaded_force_ratio * self.stabilizer.weight_n
        if force_final or (self._settle_t + 1e-9 >= self.cfg.landing_settle_s and loaded):
            if self.cfg.remeasure_landing:
                est = self.estimator
                p, pose = est.p_sole[k], self.last_landed
                pose[0], pose[1], pose[2], pose[3] = p[0], p[1], p[2], yaw_of(est.R_sole[k])
                self.sdb.set_pose(k, pose)
            self.landed_side = k
            self._settling = NO_SIDE

    # ------------------------------------------------------------------ parts
    def _set_feet_from_sdb(self) -> None:
        self.feet_ref[:, :] = self.sdb.poses

    def _update_estimate(self, obs: Any) -> None:
        c = self.gait.contact()
        if self._settling != NO_SIDE:  # a foot still settling does not anchor the kinematics
            c = (c[0] and self._settling != 0, c[1] and self._settling != 1)
        self._anchors[:, :] = self.sdb.poses
        self.estimator.anchor_weights(c, self._weights)
        self.estimator.update(obs.q, obs.quat, obs.ft, self._anchors, self._weights)

    def _whole_body(self, cx: float, cy: float, cz: float) -> None:
        """Torso pose putting the model CoM at (cx, cy, cz), then leg IK; fills `q_cmd`."""
        st = self.stabilizer
        kin.whole_body_ik(
            self.feet_ref,
            st.ankle_dq,
            self.frame_weight,
            self.estimator.R_torso,
            self.estimator.p_torso,
            (cx, cy, cz),
            self.R_torso_ref,
            self.p_torso_ref,
            self.com_ref,
            self._com_t,
            self.q_cmd,
            self._ik_work,
        )

    # ------------------------------------------------------------------ read-outs
    @property
    def phase(self) -> int:
        return self.gait.phase

    def fall(self) -> None:
        """The world reported a fall: stop stepping (set points freeze)."""
        self.gait.fall()


def warm_up(cfg: ControllerConfig | None = None) -> float:
    """Compile every kernel of the tick now (or load it from numba's on-disk cache); seconds spent.

    The kernels (kinematics, estimator, ZMP rows, preview) compile on first use: with a cold cache
    that takes 10-20 s, loading cached ones a few tenths. A process whose loop must not stall on
    its first ticks calls this at start: a controller standing on a flat floor, ticked a few times
    with the sensors of a robot standing still.
    """
    t0 = time.perf_counter()
    c = Controller(cfg or ControllerConfig(), (0.0, 0.1, 0.0, 0.0), (0.0, -0.1, 0.0, 0.0))
    obs = Observation()
    obs.q[:] = c.standing_posture()
    obs.ft[:, 2] = -0.5 * robot.TOTAL_MASS_KG * robot.GRAVITY_MPS2  # each leg carries half
    c.reset(obs)
    for _ in range(3):
        obs.t_s += c.cfg.dt_s
        c.tick(obs)
    return time.perf_counter() - t0
