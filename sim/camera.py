"""Simulated time-of-flight depth camera and visual-inertial odometry (paper §III: Azure Kinect at
30 Hz on the torso, mapped at up to 15 Hz, Intel T265 VIO at 200 Hz); realtime frames come at the
mapping rate.

`DepthCamera(course, cfg)` holds a MuJoCo model of the course only (no robot). It renders from a world
state handed to it (`set_block_pose` for the movable blocks, `render(torso_pose_world)` for the robot),
so it can run in its own process fed over the bus. Two back-ends give the same image:
- "egl": MuJoCo's offscreen OpenGL renderer (`MUJOCO_GL=egl`, set here if unset);
- "raycast": `mujoco.mj_multiRay` from the optical centre through every pixel, no GL at all.
"auto" takes EGL when a GL context can be made and falls back to ray casting otherwise.

The noise model (`DepthNoiseConfig`) adds, in this order: range-dependent Gaussian noise, flying
pixels at depth edges (a ToF pixel that sees two surfaces reports a depth in between), random
dropouts, and the range limits. `CameraConfig.ideal()` turns every error off (ground-truth tests).
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from robot.geometry import (
    as_pose_matrix,
    base_pose_of,
    matrix_to_quat,
    pose_matrix,
    rot_x,
    rot_y,
    rot_z,
)
from robot.pinhole import Intrinsics
from sim.course import Course
from sim.scene import add_course, block_body_name

os.environ.setdefault("MUJOCO_GL", "egl")  # must precede the first `import mujoco` to take effect
import mujoco  # noqa: E402

# Optical frame (x right, y down, z forward) of a camera looking along the torso's x axis.
_R_TORSO_OPTICAL = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
# MuJoCo cameras look along their -z with y up: optical = mujoco @ diag(1, -1, -1).
_OPTICAL_TO_MJ = np.diag([1.0, -1.0, -1.0])


@dataclass(frozen=True)
class DepthNoiseConfig:
    """ToF error model; `enabled=False` gives exact depth."""

    enabled: bool = True
    sigma_m: float = 0.001  # Gaussian noise std at zero range [m]
    sigma_per_m: float = 0.0015  # growth of the std per metre of range [m/m]
    flying_pixel_prob: float = 0.3  # chance that a pixel at a depth edge reports a mixed depth
    edge_jump_m: float = 0.05  # depth step to a 4-neighbour that makes a pixel an edge pixel [m]
    dropout_prob: float = 0.005  # chance that any pixel reports no return
    edge_dropout_prob: float = 0.1  # extra chance of no return at depth edges (low signal)

    @classmethod
    def off(cls) -> DepthNoiseConfig:
        return cls(enabled=False)


@dataclass(frozen=True)
class VioConfig:
    """Visual-inertial odometry like the T265: white noise per sample plus a drifting world frame.

    Roll and pitch are observable from gravity, so only x, y, z and yaw drift (random walks).
    """

    rate_hz: float = 200.0
    pos_noise_m: float = 0.0005  # white noise per axis per sample [m]
    rot_noise_rad: float = 0.0005  # white noise per axis (roll, pitch, yaw) per sample [rad]
    pos_drift_m_per_sqrt_s: float = 0.002  # random walk of the position error [m/sqrt(s)]
    yaw_drift_rad_per_sqrt_s: float = 0.0005  # random walk of the yaw error [rad/sqrt(s)]
    seed: int = 0

    @classmethod
    def off(cls) -> VioConfig:
        return cls(
            pos_noise_m=0.0,
            rot_noise_rad=0.0,
            pos_drift_m_per_sqrt_s=0.0,
            yaw_drift_rad_per_sqrt_s=0.0,
        )


@dataclass(frozen=True)
class CameraConfig:
    """Depth camera like the Azure Kinect NFOV (2x2 binned: 320 x 288, 75 x 65 deg), torso-mounted."""

    width_px: int = 320
    height_px: int = 288
    fov_h_deg: float = 75.0
    fov_v_deg: float = 65.0
    # realtime frame rate: the paper maps at up to 15 Hz (§III), so frames nobody maps are not
    # rendered (30 Hz: camera + vision 1.05 cores of the 2, 15 Hz: 0.65; lockstep renders per request)
    rate_hz: float = 15.0
    min_range_m: float = 0.25  # nearer returns are dropped
    max_range_m: float = 5.0  # farther returns are dropped (NFOV binned: 5.46 m)
    # mount: optical centre in the torso frame [m] and pitch below the torso's horizontal [deg].
    # With the torso 0.75-0.85 m above the ground, the ground 0.1-2.0 m ahead of the base and
    # +-0.5 m across is in view (it spans 64.5 of the 65 deg vertical FOV at 0.75 m).
    mount_offset_m: tuple[float, float, float] = (0.12, 0.0, 0.20)
    mount_pitch_deg: float = 59.0
    backend: str = "auto"  # "auto" | "egl" | "raycast"
    seed: int = 0  # noise generator seed
    # > 0: another draw of the depth noise for the same course and run seed (a check that a result
    # does not hang on one draw); 0: the run seed's own
    noise_draw: int = 0
    noise: DepthNoiseConfig = field(default_factory=DepthNoiseConfig)
    vio: VioConfig = field(default_factory=VioConfig)

    def __post_init__(self) -> None:
        if self.backend not in ("auto", "egl", "raycast"):
            raise ValueError(f"backend must be auto, egl or raycast, got {self.backend!r}")
        if self.width_px < 1 or self.height_px < 1:
            raise ValueError("image size must be positive")
        if self.noise_draw < 0:
            raise ValueError("noise_draw must be >= 0")

    @classmethod
    def ideal(cls, **kw: object) -> CameraConfig:
        """No depth noise and exact VIO (unless given): for ground-truth tests."""
        return cls(**{"noise": DepthNoiseConfig.off(), "vio": VioConfig.off(), **kw})  # type: ignore[arg-type]

    @property
    def intrinsics(self) -> Intrinsics:
        return Intrinsics.from_fov(self.width_px, self.height_px, self.fov_h_deg, self.fov_v_deg)

    def T_torso_cam(self) -> np.ndarray:
        """The optical frame in the torso frame (pitched down by `mount_pitch_deg`)."""
        return pose_matrix(
            self.mount_offset_m, rot_y(math.radians(self.mount_pitch_deg)) @ _R_TORSO_OPTICAL
        )


@dataclass
class DepthImage:
    """One depth frame with its intrinsics and the camera pose (true and as the VIO estimates it)."""

    depth: np.ndarray = field(repr=False)  # (H, W) float32 planar depth [m], 0 = no return
    intrinsics: Intrinsics
    camera_pose_world: np.ndarray = field(repr=False)  # 4x4 optical frame in world, from VIO
    camera_pose_world_true: np.ndarray = field(repr=False)
    base_pose_world: tuple[float, float, float]  # (x, y, yaw) of the torso, from VIO: the map frame
    base_pose_world_true: tuple[float, float, float]
    seq: int = 0
    stamp_ns: int = 0
    backend: str = ""


# ---------------------------------------------------------------------------------------------
# VIO


class SimulatedVio:
    """Torso pose estimate with T265-like errors: E(t) @ T_true @ N, E a drifting rigid transform
    (x, y, z, yaw random walks advanced in 1/rate_hz ticks) and N white noise per sample."""

    def __init__(self, cfg: VioConfig | None = None):
        self.cfg = cfg or VioConfig()
        self.reset()

    def reset(self) -> None:
        self._rng = np.random.default_rng(self.cfg.seed)
        self._drift = np.zeros(4)  # x, y, z [m], yaw [rad]
        self._tick = 0
        self._t0: float | None = None

    @property
    def drift(self) -> tuple[float, float, float, float]:
        """Current world-frame error (x, y, z, yaw)."""
        return tuple(float(v) for v in self._drift)  # type: ignore[return-value]

    def estimate(self, T_world_torso: np.ndarray, t_s: float) -> np.ndarray:
        """The VIO estimate of a true torso pose at time `t_s` (times must not decrease)."""
        c = self.cfg
        if self._t0 is None:
            self._t0 = t_s
        tick = int(math.floor((t_s - self._t0) * c.rate_hz + 1e-9))
        k = max(tick - self._tick, 0)
        self._tick = max(tick, self._tick)
        if k and (c.pos_drift_m_per_sqrt_s or c.yaw_drift_rad_per_sqrt_s):
            dt = k / c.rate_hz  # k ticks of a random walk = one Gaussian step of variance k*dt
            sd = np.array(
                [c.pos_drift_m_per_sqrt_s] * 3 + [c.yaw_drift_rad_per_sqrt_s]
            ) * math.sqrt(dt)
            self._drift += self._rng.standard_normal(4) * sd
        E = pose_matrix(self._drift[:3], rot_z(self._drift[3]))
        T = E @ T_world_torso
        if c.pos_noise_m or c.rot_noise_rad:
            n = self._rng.standard_normal(6)
            N = pose_matrix(
                n[:3] * c.pos_noise_m,
                rot_z(n[5] * c.rot_noise_rad)
                @ rot_y(n[4] * c.rot_noise_rad)
                @ rot_x(n[3] * c.rot_noise_rad),
            )
            T = T @ N
        return T


# ---------------------------------------------------------------------------------------------
# Noise


def apply_depth_noise(
    depth: np.ndarray,
    cfg: DepthNoiseConfig,
    rng: np.random.Generator,
    ray_norm: np.ndarray | None = None,
) -> np.ndarray:
    """The ToF error model on an exact planar depth image (0 = no return); returns a new image.

    `ray_norm` (H*W,): |(x/z, y/z, 1)| per pixel, to turn planar depth into range (1 if None).
    """
    z = depth.astype(np.float32, copy=True)
    if not cfg.enabled:
        return z
    valid = z > 0
    H, W = z.shape
    # flying pixels / edge dropouts: a 4-neighbour differs by more than edge_jump_m
    jump = np.zeros((H, W), np.float32)  # signed depth difference to the most different neighbour
    for dz in (z[:, 1:] - z[:, :-1], z[1:, :] - z[:-1, :]):
        ok = np.abs(dz) > cfg.edge_jump_m
        if dz.shape[1] != W:  # horizontal pairs
            a, b = jump[:, :-1], jump[:, 1:]
        else:
            a, b = jump[:-1, :], jump[1:, :]
        # pixel on the left/top sees dz towards its right/bottom neighbour, and vice versa
        np.copyto(a, dz, where=ok & (np.abs(dz) > np.abs(a)))
        np.copyto(b, -dz, where=ok & (np.abs(dz) > np.abs(b)))
    edge = (jump != 0) & valid
    # neighbours without a return (0) carry no depth to mix with
    ne = int(edge.sum())
    if ne:
        ii = np.flatnonzero(edge)
        zf, jf = z.reshape(-1), jump.reshape(-1)
        r = rng.random(ne)
        fly = r < cfg.flying_pixel_prob
        mix = rng.random(ne).astype(np.float32)
        target = zf[ii] + jf[ii]
        fly &= target > 0
        zf[ii[fly]] += mix[fly] * jf[ii[fly]]
        drop = (r >= cfg.flying_pixel_prob) & (r < cfg.flying_pixel_prob + cfg.edge_dropout_prob)
        zf[ii[drop]] = 0.0
    # range-dependent Gaussian along the ray: range r = Z * |ray|, sigma(r) = sigma_m + sigma_per_m * r,
    # which moves the planar depth by N(0, sigma(r)) / |ray|
    zf = z.reshape(-1)
    vi = np.flatnonzero(valid)
    zv = zf[vi]
    if ray_norm is not None:
        ln = ray_norm[vi]
        sig = (np.float32(cfg.sigma_m) + np.float32(cfg.sigma_per_m) * zv * ln) / ln
    else:
        sig = np.float32(cfg.sigma_m) + np.float32(cfg.sigma_per_m) * zv
    zf[vi] = zv + rng.standard_normal(vi.size, dtype=np.float32) * sig
    if cfg.dropout_prob > 0:  # as many dropouts as Bernoulli draws per pixel would give
        k = rng.binomial(zf.size, cfg.dropout_prob)
        zf[rng.integers(0, zf.size, k)] = 0.0
    z[~valid] = 0.0
    return z


# ---------------------------------------------------------------------------------------------
# Camera


def camera_spec(course: Course, cfg: CameraConfig) -> mujoco.MjSpec:
    """The course (blocks, pit floor) and a mocap rig carrying the depth camera, as an `MjSpec`
    (the course goes in through the MjSpec API only, never as XML text)."""
    k = cfg.intrinsics
    spec = mujoco.MjSpec()
    spec.modelname = f"depth_camera_{course.name}"
    spec.stat.extent = 1.0
    spec.stat.center = [0.0, 0.0, 0.0]
    spec.visual.global_.offwidth = max(k.width, 1)
    spec.visual.global_.offheight = max(k.height, 1)
    spec.visual.map.znear = 0.05
    spec.visual.map.zfar = 50.0
    spec.visual.quality.shadowsize = 0
    add_course(spec.worldbody, course)
    rig = spec.worldbody.add_body(name="camera_rig", mocap=True)
    # MuJoCo's intrinsic camera model: sensor in pixels of unit size, principal point at the centre.
    cam = rig.add_camera(name="depth")
    cam.resolution = [k.width, k.height]
    cam.sensor_size = [float(f"{k.width:.9g}"), float(f"{k.height:.9g}")]
    cam.focal_pixel = [float(f"{k.fx:.9g}"), float(f"{k.fy:.9g}")]
    cam.principal_pixel = [0.0, 0.0]
    return spec


def camera_mjcf(course: Course, cfg: CameraConfig) -> str:
    """MJCF text of `camera_spec` (written, and escaped, by MuJoCo itself)."""
    return camera_spec(course, cfg).to_xml()


class DepthCamera:
    """A depth camera over a course. `render(torso_pose_world)` -> `DepthImage`."""

    def __init__(self, course: Course, cfg: CameraConfig | None = None):
        self.course = course
        self.cfg = cfg or CameraConfig()
        self.intrinsics = self.cfg.intrinsics
        self.model = camera_spec(course, self.cfg).compile()
        self.data = mujoco.MjData(self.model)
        mujoco.mj_kinematics(self.model, self.data)
        self._rig_mocap = int(self.model.body_mocapid[self._body_id("camera_rig")])
        self._cam_id = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_CAMERA, "depth")
        draw = (self.cfg.noise_draw,) if self.cfg.noise_draw else ()
        self._rng = np.random.default_rng((self.cfg.seed, *draw))
        self.vio = SimulatedVio(self.cfg.vio)
        self._seq = 0
        self._renderer = None
        self.backend = self._choose_backend(self.cfg.backend)
        # raycast buffers, allocated once
        n = self.intrinsics.width * self.intrinsics.height
        self._dist = np.empty(n, np.float64)
        self._geomid = np.empty(n, np.int32)
        self._ray_norm = np.linalg.norm(self.intrinsics.rays(), axis=1).astype(np.float32)

    def _body_id(self, name: str) -> int:
        i = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, name)
        if i < 0:
            raise KeyError(name)
        return i

    def _choose_backend(self, want: str) -> str:
        # MuJoCo's default GL backend (GLFW) aborts the whole process without a display, which no
        # try/except can catch: "auto" renders with GL only where an offscreen backend is selected.
        gl_ok = os.environ.get("MUJOCO_GL", "").lower() in ("egl", "osmesa")
        if want == "egl" or (want == "auto" and gl_ok):
            try:
                r = mujoco.Renderer(self.model, self.intrinsics.height, self.intrinsics.width)
                r.enable_depth_rendering()
                self._renderer = r
                return "egl"
            except Exception as e:  # no GL context here: fall back to ray casting
                if want == "egl":
                    raise RuntimeError(f"EGL rendering unavailable: {e}") from e
        return "raycast"

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    def __enter__(self) -> DepthCamera:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ---- world state ----------------------------------------------------------------------------
    def set_block_pose(
        self, block_id: str, pos: Sequence[float], quat_wxyz: Sequence[float] | None = None
    ) -> None:
        """Move a movable block (a mocap body) to a world pose (its centre; quaternion w, x, y, z)."""
        bid = self._body_id(block_body_name(block_id))
        mid = int(self.model.body_mocapid[bid])
        if mid < 0:
            raise KeyError(f"block {block_id!r} is not movable")
        self.data.mocap_pos[mid] = np.asarray(pos, dtype=float)
        if quat_wxyz is not None:
            self.data.mocap_quat[mid] = np.asarray(quat_wxyz, dtype=float)

    def reseed_noise(self, seed: int | Sequence[int]) -> None:
        """Restart the depth-noise generator from `seed` (e.g. (run seed, frame number) for frames
        that must not depend on what was rendered before them)."""
        self._rng = np.random.default_rng(seed)

    def movable_blocks(self) -> list[str]:
        return [b.id for b in self.course.blocks if b.movable]

    # ---- rendering ------------------------------------------------------------------------------
    def camera_pose(self, torso_pose_world: np.ndarray | Sequence[float]) -> np.ndarray:
        """4x4 optical-frame pose in world for a torso pose (4x4 or x, y, z, qw, qx, qy, qz)."""
        return as_pose_matrix(torso_pose_world) @ self.cfg.T_torso_cam()

    def render_exact(self, T_world_cam: np.ndarray) -> np.ndarray:
        """Exact planar depth (H, W) float32 from an optical-frame pose; 0 where nothing is hit."""
        m, d = self.model, self.data
        d.mocap_pos[self._rig_mocap] = T_world_cam[:3, 3]
        d.mocap_quat[self._rig_mocap] = matrix_to_quat(T_world_cam[:3, :3] @ _OPTICAL_TO_MJ)
        mujoco.mj_kinematics(m, d)
        k = self.intrinsics
        if self.backend == "egl":
            mujoco.mj_camlight(m, d)
            self._renderer.update_scene(d, camera=self._cam_id)
            z = self._renderer.render()
            # background (nothing hit) renders at the far plane
            z[z >= 0.999 * m.vis.map.zfar * m.stat.extent] = 0.0
        else:
            # rays (x/z, y/z, 1) in world: mj_ray's distance is in units of |vec|, i.e. planar depth
            vec = np.ascontiguousarray(
                (k.rays() @ T_world_cam[:3, :3].T).astype(np.float64).reshape(-1)
            )
            mujoco.mj_multiRay(
                m,
                d,
                np.ascontiguousarray(T_world_cam[:3, 3]),
                vec,
                None,
                True,
                -1,
                self._geomid,
                self._dist,
                None,
                k.width * k.height,
                1e3,
            )
            z = (
                np.where(self._dist > 0, self._dist, 0.0)
                .astype(np.float32)
                .reshape(k.height, k.width)
            )
        return z

    def render(
        self, torso_pose_world: np.ndarray | Sequence[float], stamp_ns: int | None = None
    ) -> DepthImage:
        """One frame seen from a true torso pose; the pose it reports comes from the simulated VIO."""
        cfg = self.cfg
        if stamp_ns is None:
            stamp_ns = round(self._seq * 1e9 / cfg.rate_hz)
        T_torso = as_pose_matrix(torso_pose_world)
        T_cam = T_torso @ cfg.T_torso_cam()
        z = self.render_exact(T_cam)
        z = apply_depth_noise(z, cfg.noise, self._rng, self._ray_norm)
        z[(z < cfg.min_range_m) | (z > cfg.max_range_m)] = 0.0
        T_torso_est = self.vio.estimate(T_torso, stamp_ns * 1e-9)
        img = DepthImage(
            depth=z,
            intrinsics=self.intrinsics,
            camera_pose_world=T_torso_est @ cfg.T_torso_cam(),
            camera_pose_world_true=T_cam,
            base_pose_world=base_pose_of(T_torso_est),
            base_pose_world_true=base_pose_of(T_torso),
            seq=self._seq,
            stamp_ns=int(stamp_ns),
            backend=self.backend,
        )
        self._seq += 1
        return img


def standing_torso_pose(
    x: float, y: float, yaw: float, ground_z: float = 0.0, height_m: float = 0.80
) -> np.ndarray:
    """4x4 torso pose of a robot standing upright at (x, y, yaw) on ground at `ground_z`."""
    return pose_matrix((x, y, ground_z + height_m), rot_z(yaw))


__all__ = [
    "CameraConfig",
    "DepthCamera",
    "DepthImage",
    "DepthNoiseConfig",
    "SimulatedVio",
    "VioConfig",
    "apply_depth_noise",
    "camera_mjcf",
    "standing_torso_pose",
]
