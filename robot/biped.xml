<!-- A Gazelle-like biped (paper §III): heavy torso, two light 6-DoF legs, rigid rectangular soles.
     The numbers here are mirrored in sim/robot.py (the one place the controller reads them);
     tests/sim/test_world.py checks that both agree.
     Frames: torso origin = midpoint between the hip joints; foot origin = ankle joint centre;
     sole site = bottom centre of the sole, 0.06 m below the ankle. -->
<mujoco model="biped">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.001" integrator="implicitfast" cone="elliptic" impratio="5"/>
  <size memory="8M"/>
  <visual>
    <global offwidth="640" offheight="480"/>
  </visual>

  <default>
    <!-- course blocks use the top-level defaults (contype = conaffinity = 1); robot geoms
         collide with the course but never with each other (contype 2, conaffinity 1) -->
    <geom friction="1.0 0.05 0.001" solref="0.008 1" solimp="0.95 0.99 0.001"/>
    <position kp="3000" kv="8" inheritrange="1"/>
    <default class="robot">
      <joint armature="0.08" damping="0.5" frictionloss="0.0"/>
      <geom contype="2" conaffinity="1" condim="3" rgba="0.3 0.35 0.45 1"/>
      <default class="sole">
        <geom type="box" size="0.11 0.065 0.01" pos="0 0 -0.05" condim="4" rgba="0.15 0.15 0.15 1"/>
      </default>
      <default class="visual">
        <geom contype="0" conaffinity="0" group="2"/>
      </default>
    </default>
  </default>

  <worldbody>
    <light name="sun" pos="0 0 4" dir="0 0.2 -1" directional="true"/>
    <body name="torso" pos="0 0 0.69" childclass="robot">
      <freejoint name="root"/>
      <inertial pos="0 0 0.10" mass="24.0" diaginertia="0.38 0.30 0.17"/>
      <geom name="torso" type="box" size="0.08 0.14 0.15" pos="0 0 0.13" rgba="0.7 0.7 0.75 1"/>
      <site name="imu" pos="0 0 0.10" size="0.01"/>

      <!-- left leg -->
      <body name="l_hip_yaw_link" pos="0 0.1 0">
        <joint name="l_hip_yaw" axis="0 0 1" range="-0.6 0.6"/>
        <inertial pos="0 0 0" mass="0.15" diaginertia="0.0003 0.0003 0.0003"/>
        <body name="l_hip_roll_link">
          <joint name="l_hip_roll" axis="1 0 0" range="-0.5 0.6"/>
          <inertial pos="0 0 0" mass="0.15" diaginertia="0.0003 0.0003 0.0003"/>
          <body name="l_thigh">
            <joint name="l_hip_pitch" axis="0 1 0" range="-1.9 0.9"/>
            <inertial pos="0 0 -0.12" mass="0.9" diaginertia="0.010 0.010 0.0009"/>
            <geom name="l_thigh" type="capsule" fromto="0 0 -0.06 0 0 -0.30" size="0.04"/>
            <body name="l_shank" pos="0 0 -0.35">
              <joint name="l_knee" axis="0 1 0" range="0.0 2.4"/>
              <inertial pos="0 0 -0.13" mass="0.5" diaginertia="0.0055 0.0055 0.0005"/>
              <geom name="l_shank" type="capsule" fromto="0 0 -0.05 0 0 -0.29" size="0.035"/>
              <body name="l_ankle_link" pos="0 0 -0.35">
                <joint name="l_ankle_pitch" axis="0 1 0" range="-1.2 1.2"/>
                <inertial pos="0 0 0" mass="0.05" diaginertia="0.00005 0.00005 0.00005"/>
                <body name="l_foot">
                  <joint name="l_ankle_roll" axis="1 0 0" range="-0.6 0.6"/>
                  <inertial pos="0 0 -0.045" mass="0.35" diaginertia="0.0006 0.0015 0.0019"/>
                  <geom name="l_sole" class="sole"/>
                  <geom name="l_ankle_vis" class="visual" type="box" size="0.03 0.03 0.02" pos="0 0 -0.02"/>
                  <site name="l_ft" pos="0 0 0" size="0.01"/>
                  <site name="l_sole" pos="0 0 -0.06" size="0.01"/>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>

      <!-- right leg -->
      <body name="r_hip_yaw_link" pos="0 -0.1 0">
        <joint name="r_hip_yaw" axis="0 0 1" range="-0.6 0.6"/>
        <inertial pos="0 0 0" mass="0.15" diaginertia="0.0003 0.0003 0.0003"/>
        <body name="r_hip_roll_link">
          <joint name="r_hip_roll" axis="1 0 0" range="-0.6 0.5"/>
          <inertial pos="0 0 0" mass="0.15" diaginertia="0.0003 0.0003 0.0003"/>
          <body name="r_thigh">
            <joint name="r_hip_pitch" axis="0 1 0" range="-1.9 0.9"/>
            <inertial pos="0 0 -0.12" mass="0.9" diaginertia="0.010 0.010 0.0009"/>
            <geom name="r_thigh" type="capsule" fromto="0 0 -0.06 0 0 -0.30" size="0.04"/>
            <body name="r_shank" pos="0 0 -0.35">
              <joint name="r_knee" axis="0 1 0" range="0.0 2.4"/>
              <inertial pos="0 0 -0.13" mass="0.5" diaginertia="0.0055 0.0055 0.0005"/>
              <geom name="r_shank" type="capsule" fromto="0 0 -0.05 0 0 -0.29" size="0.035"/>
              <body name="r_ankle_link" pos="0 0 -0.35">
                <joint name="r_ankle_pitch" axis="0 1 0" range="-1.2 1.2"/>
                <inertial pos="0 0 0" mass="0.05" diaginertia="0.00005 0.00005 0.00005"/>
                <body name="r_foot">
                  <joint name="r_ankle_roll" axis="1 0 0" range="-0.6 0.6"/>
                  <inertial pos="0 0 -0.045" mass="0.35" diaginertia="0.0006 0.0015 0.0019"/>
                  <geom name="r_sole" class="sole"/>
                  <geom name="r_ankle_vis" class="visual" type="box" size="0.03 0.03 0.02" pos="0 0 -0.02"/>
                  <site name="r_ft" pos="0 0 0" size="0.01"/>
                  <site name="r_sole" pos="0 0 -0.06" size="0.01"/>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <position name="l_hip_yaw" joint="l_hip_yaw" kp="1500" kv="6" forcerange="-60 60"/>
    <position name="l_hip_roll" joint="l_hip_roll" forcerange="-150 150"/>
    <position name="l_hip_pitch" joint="l_hip_pitch" forcerange="-150 150"/>
    <position name="l_knee" joint="l_knee" forcerange="-200 200"/>
    <position name="l_ankle_pitch" joint="l_ankle_pitch" kp="2000" forcerange="-100 100"/>
    <position name="l_ankle_roll" joint="l_ankle_roll" kp="2000" forcerange="-100 100"/>
    <position name="r_hip_yaw" joint="r_hip_yaw" kp="1500" kv="6" forcerange="-60 60"/>
    <position name="r_hip_roll" joint="r_hip_roll" forcerange="-150 150"/>
    <position name="r_hip_pitch" joint="r_hip_pitch" forcerange="-150 150"/>
    <position name="r_knee" joint="r_knee" forcerange="-200 200"/>
    <position name="r_ankle_pitch" joint="r_ankle_pitch" kp="2000" forcerange="-100 100"/>
    <position name="r_ankle_roll" joint="r_ankle_roll" kp="2000" forcerange="-100 100"/>
  </actuator>

  <sensor>
    <gyro name="imu_gyro" site="imu"/>
    <accelerometer name="imu_acc" site="imu"/>
    <framequat name="imu_quat" objtype="site" objname="imu"/>
    <force name="l_ft_force" site="l_ft"/>
    <torque name="l_ft_torque" site="l_ft"/>
    <force name="r_ft_force" site="r_ft"/>
    <torque name="r_ft_torque" site="r_ft"/>
    <!-- ground truth, for the world's own bookkeeping and tests only (never the controller) -->
    <framepos name="truth_torso_pos" objtype="body" objname="torso"/>
    <framelinvel name="truth_torso_linvel" objtype="body" objname="torso"/>
    <subtreecom name="truth_com" body="torso"/>
  </sensor>
</mujoco>
