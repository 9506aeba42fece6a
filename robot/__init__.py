"""The robot model: the biped's constants (robot/biped.xml): names, link lengths, masses, sole size.

The bottom layer: sim, motion and vision all import it, and it imports none of them. One source of
truth for everything that reasons about the robot without MuJoCo (IK, CoM model, estimator, the
planner's sole). `tests/sim/test_world.py` checks every number here against the compiled MJCF.

Frames: the torso frame's origin is the midpoint between the hip joints (x forward, y left, z up);
the foot frame's origin is the ankle joint centre (hip yaw/roll/pitch axes intersect at the hip,
ankle pitch/roll axes at the ankle); the sole frame is the bottom centre of the sole, `ANKLE_HEIGHT_M`
below the ankle, axes as the foot's.
"""

from __future__ import annotations

from pathlib import Path

MODEL_PATH = Path(__file__).with_name("biped.xml")  # the MJCF that sim.world builds its scene on

SIDES = ("left", "right")
PREFIX = {"left": "l_", "right": "r_"}
JOINTS_PER_LEG = ("hip_yaw", "hip_roll", "hip_pitch", "knee", "ankle_pitch", "ankle_roll")
# Joint (= actuator) names in the controller's order: left leg then right leg, hip to ankle.
JOINT_NAMES = tuple(PREFIX[s] + j for s in SIDES for j in JOINTS_PER_LEG)
N_JOINTS = len(JOINT_NAMES)  # 12
LEG_SLICE = {"left": slice(0, 6), "right": slice(6, 12)}

# Joint limits [rad], per leg in JOINTS_PER_LEG order (the right leg mirrors the roll limits).
JOINT_LIMITS = {
    "left": ((-0.6, 0.6), (-0.5, 0.6), (-1.9, 0.9), (0.0, 2.4), (-1.2, 1.2), (-0.6, 0.6)),
    "right": ((-0.6, 0.6), (-0.6, 0.5), (-1.9, 0.9), (0.0, 2.4), (-1.2, 1.2), (-0.6, 0.6)),
}

# Position servos (MuJoCo <position> actuators + joint properties), per leg in JOINTS_PER_LEG order:
# force = kp (q* - q) - kv q' - d q', clipped to the torque limit.
SERVO_KP = (1500.0, 3000.0, 3000.0, 3000.0, 2000.0, 2000.0)  # [N m / rad]
SERVO_KV = (6.0, 8.0, 8.0, 8.0, 8.0, 8.0)  # [N m s / rad]
TORQUE_LIMIT_NM = (60.0, 150.0, 150.0, 200.0, 100.0, 100.0)  # [N m]
JOINT_DAMPING = 0.5  # [N m s / rad]
JOINT_ARMATURE = 0.08  # [kg m^2] reflected rotor inertia

# Geometry [m]
HIP_SPACING_M = 0.20  # lateral distance between the hip joints
HIP_OFFSET_M = {"left": (0.0, 0.10, 0.0), "right": (0.0, -0.10, 0.0)}  # hip joint in torso frame
THIGH_LENGTH_M = 0.35  # hip pitch axis -> knee axis
SHANK_LENGTH_M = 0.35  # knee axis -> ankle axis
ANKLE_HEIGHT_M = 0.06  # ankle axis -> sole bottom
SOLE_LENGTH_M = 0.22  # sole size along the foot's x
SOLE_WIDTH_M = 0.13  # sole size along the foot's y
SOLE_SIZE_M = (SOLE_LENGTH_M, SOLE_WIDTH_M)  # rigid box
SOLE_THICKNESS_M = 0.02

# Mass model [kg], CoM offsets [m] in each link's own frame (origin at its parent joint).
TORSO_MASS_KG = 24.0
TORSO_COM_M = (0.0, 0.0, 0.10)
HIP_LINKS_MASS_KG = 0.3  # hip yaw + hip roll links, both centred on the hip point
THIGH_MASS_KG = 0.9
THIGH_COM_M = (0.0, 0.0, -0.12)
SHANK_MASS_KG = 0.5
SHANK_COM_M = (0.0, 0.0, -0.13)
ANKLE_LINK_MASS_KG = 0.05  # centred on the ankle point
FOOT_MASS_KG = 0.35
FOOT_COM_M = (0.0, 0.0, -0.045)
LEG_MASS_KG = HIP_LINKS_MASS_KG + THIGH_MASS_KG + SHANK_MASS_KG + ANKLE_LINK_MASS_KG + FOOT_MASS_KG
TOTAL_MASS_KG = TORSO_MASS_KG + 2 * LEG_MASS_KG  # 28.2
GRAVITY_MPS2 = 9.81

# MJCF element names
TORSO_BODY = "torso"
ROOT_JOINT = "root"
FOOT_BODY = {"left": "l_foot", "right": "r_foot"}
SOLE_GEOM = {"left": "l_sole", "right": "r_sole"}
SOLE_SITE = {"left": "l_sole", "right": "r_sole"}
FT_SITE = {"left": "l_ft", "right": "r_ft"}
FT_FORCE_SENSOR = {"left": "l_ft_force", "right": "r_ft_force"}
FT_TORQUE_SENSOR = {"left": "l_ft_torque", "right": "r_ft_torque"}
IMU_SITE = "imu"
IMU_GYRO, IMU_ACC, IMU_QUAT = "imu_gyro", "imu_acc", "imu_quat"

# Physics: 1 ms MuJoCo steps, two per 2 ms control tick.
PHYSICS_DT_S = 0.001
CONTROL_DT_S = 0.002
