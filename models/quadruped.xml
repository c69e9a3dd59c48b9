<!--
  A 12-joint trotting-dog class quadruped (built-in name `quadruped`), written
  for this course from the published figures of the Unitree Go2. Primitive
  geoms only; the robot alone, without a floor (quadruped_scene.xml adds one).

  Figures used (Unitree's public description, unitreerobotics/unitree_ros,
  robots/go2_description: urdf/go2_description.urdf and xacro/const.xacro):
    trunk     6.921 kg, CoM (0.021112, 0, -0.005366) m, inertia
              ixx 0.02448 iyy 0.098077 izz 0.107 ixy 0.00012166
              ixz 0.0014849 iyz -3.12e-5 kg m^2, collision box
              0.3762 x 0.0935 x 0.114 m
    hip       0.678 kg, joint at (+-0.1934, +-0.0465, 0) m from the trunk
              origin, axis x, range +-1.0472 rad, 23.7 N m, 30.1 rad/s
    thigh     1.152 kg, joint 0.0955 m outboard of the hip joint, axis y,
              length 0.213 m, range [-1.5708, 3.4907] front and
              [-0.5236, 4.5379] rear, 23.7 N m, 30.1 rad/s
    calf      0.154 kg, length 0.213 m, axis y, range [-2.7227, -0.83776],
              35.55 N m, 20.07 rad/s
    foot      0.04 kg, sphere of radius 0.022 m at the end of the calf
  Total 6.921 + 4 (0.678 + 1.152 + 0.154 + 0.04) = 15.017 kg; Unitree's
  product page gives "about 15 kg" with the battery.

  Simplifications (docs/decisions.md): link inertias keep the URDF's diagonal
  (their products of inertia are below 1e-3 of it), CoMs keep the URDF's
  positions, geoms are capsules and spheres of the URDF's collision sizes.
  The URDF gives no rotor inertia: armature 0.01 kg m^2 per joint is an
  assumption of the order of a geared motor's reflected inertia; joint
  damping 0.01 N m s/rad and friction loss 0.2 N m are the URDF's
  (const.xacro) values.

  Legs FL, FR, RL, RR (front/rear, left/right); joints <leg>_hip (abduction,
  about x), <leg>_thigh and <leg>_calf (about y); one torque motor per joint,
  gear 1, ctrlrange = the URDF's effort limit, so ctrl is joint torque in N m.
  The keyframe `home` stands with every leg at (0, 0.9, -1.8) rad: the foot
  right under the thigh joint, 2 x 0.213 cos(0.9) = 0.2648 m below it.
-->
<mujoco model="quadruped">
  <compiler angle="radian" autolimits="true"/>

  <!-- implicitfast: stable joint damping at a 2 ms step; elliptic cones with
       impratio 10 keep the rubber feet from creeping sideways. -->
  <option timestep="0.002" integrator="implicitfast" cone="elliptic" impratio="10"/>

  <default>
    <default class="dog">
      <joint damping="0.01" frictionloss="0.2" armature="0.01"/>
      <!-- Robot geoms (contype 2, conaffinity 1) meet the floor (1, 2), never each other. -->
      <geom contype="2" conaffinity="1" condim="3" friction="0.6" rgba="0.85 0.86 0.88 1"/>
      <motor ctrlrange="-23.7 23.7"/>
      <default class="abduction">
        <joint axis="1 0 0" range="-1.0472 1.0472"/>
      </default>
      <default class="front_thigh">
        <joint axis="0 1 0" range="-1.5708 3.4907"/>
      </default>
      <default class="rear_thigh">
        <joint axis="0 1 0" range="-0.5236 4.5379"/>
      </default>
      <default class="knee">
        <joint axis="0 1 0" range="-2.7227 -0.83776"/>
        <motor ctrlrange="-35.55 35.55"/>
      </default>
      <default class="thigh_geom">
        <geom type="capsule" size="0.017" fromto="0 0 0 0 0 -0.19" rgba="0.25 0.27 0.3 1"/>
      </default>
      <default class="calf_geom">
        <geom type="capsule" size="0.012" fromto="0 0 0 0.008 0 -0.19" rgba="0.15 0.15 0.17 1"/>
      </default>
      <!-- Rubber feet: more grip than the links. -->
      <default class="foot_geom">
        <geom type="sphere" size="0.022" friction="0.9 0.02 0.01" rgba="0.05 0.05 0.05 1"/>
      </default>
      <default class="hip_geom">
        <geom type="cylinder" size="0.046 0.02" quat="1 1 0 0" rgba="0.6 0.62 0.66 1"/>
      </default>
    </default>
  </default>

  <worldbody>
    <body name="trunk" pos="0 0 0.29" childclass="dog">
      <freejoint name="root"/>
      <inertial pos="0.021112 0 -0.005366" mass="6.921"
                fullinertia="0.02448 0.098077 0.107 0.00012166 0.0014849 -3.12e-5"/>
      <geom name="trunk" type="box" size="0.1881 0.04675 0.057"/>
      <geom name="head" type="sphere" size="0.05" pos="0.27 0 0.01" rgba="0.25 0.27 0.3 1"/>
      <site name="imu" pos="0 0 0" size="0.01"/>

      <body name="FL_hip" pos="0.1934 0.0465 0">
        <inertial pos="-0.0054 0.00194 -0.000105" mass="0.678" diaginertia="0.00048 0.000884 0.000596"/>
        <joint name="FL_hip" class="abduction"/>
        <geom class="hip_geom" pos="0 0.08 0"/>
        <body name="FL_thigh" pos="0 0.0955 0">
          <inertial pos="-0.00374 -0.0223 -0.0327" mass="1.152" diaginertia="0.00584 0.0058 0.00103"/>
          <joint name="FL_thigh" class="front_thigh"/>
          <geom class="thigh_geom"/>
          <body name="FL_calf" pos="0 0 -0.213">
            <inertial pos="0.00548 -0.000975 -0.115" mass="0.154" diaginertia="0.00108 0.0011 3.29e-5"/>
            <joint name="FL_calf" class="knee"/>
            <geom class="calf_geom"/>
            <body name="FL_foot" pos="0 0 -0.213">
              <inertial pos="0 0 0" mass="0.04" diaginertia="9.6e-6 9.6e-6 9.6e-6"/>
              <geom name="FL_foot" class="foot_geom"/>
            </body>
          </body>
        </body>
      </body>

      <body name="FR_hip" pos="0.1934 -0.0465 0">
        <inertial pos="-0.0054 -0.00194 -0.000105" mass="0.678" diaginertia="0.00048 0.000884 0.000596"/>
        <joint name="FR_hip" class="abduction"/>
        <geom class="hip_geom" pos="0 -0.08 0"/>
        <body name="FR_thigh" pos="0 -0.0955 0">
          <inertial pos="-0.00374 0.0223 -0.0327" mass="1.152" diaginertia="0.00584 0.0058 0.00103"/>
          <joint name="FR_thigh" class="front_thigh"/>
          <geom class="thigh_geom"/>
          <body name="FR_calf" pos="0 0 -0.213">
            <inertial pos="0.00548 0.000975 -0.115" mass="0.154" diaginertia="0.00108 0.0011 3.29e-5"/>
            <joint name="FR_calf" class="knee"/>
            <geom class="calf_geom"/>
            <body name="FR_foot" pos="0 0 -0.213">
              <inertial pos="0 0 0" mass="0.04" diaginertia="9.6e-6 9.6e-6 9.6e-6"/>
              <geom name="FR_foot" class="foot_geom"/>
            </body>
          </body>
        </body>
      </body>

      <body name="RL_hip" pos="-0.1934 0.0465 0">
        <inertial pos="0.0054 0.00194 -0.000105" mass="0.678" diaginertia="0.00048 0.000884 0.000596"/>
        <joint name="RL_hip" class="abduction"/>
        <geom class="hip_geom" pos="0 0.08 0"/>
        <body name="RL_thigh" pos="0 0.0955 0">
          <inertial pos="-0.00374 -0.0223 -0.0327" mass="1.152" diaginertia="0.00584 0.0058 0.00103"/>
          <joint name="RL_thigh" class="rear_thigh"/>
          <geom class="thigh_geom"/>
          <body name="RL_calf" pos="0 0 -0.213">
            <inertial pos="0.00548 -0.000975 -0.115" mass="0.154" diaginertia="0.00108 0.0011 3.29e-5"/>
            <joint name="RL_calf" class="knee"/>
            <geom class="calf_geom"/>
            <body name="RL_foot" pos="0 0 -0.213">
              <inertial pos="0 0 0" mass="0.04" diaginertia="9.6e-6 9.6e-6 9.6e-6"/>
              <geom name="RL_foot" class="foot_geom"/>
            </body>
          </body>
        </body>
      </body>

      <body name="RR_hip" pos="-0.1934 -0.0465 0">
        <inertial pos="0.0054 -0.00194 -0.000105" mass="0.678" diaginertia="0.00048 0.000884 0.000596"/>
        <joint name="RR_hip" class="abduction"/>
        <geom class="hip_geom" pos="0 -0.08 0"/>
        <body name="RR_thigh" pos="0 -0.0955 0">
          <inertial pos="-0.00374 0.0223 -0.0327" mass="1.152" diaginertia="0.00584 0.0058 0.00103"/>
          <joint name="RR_thigh" class="rear_thigh"/>
          <geom class="thigh_geom"/>
          <body name="RR_calf" pos="0 0 -0.213">
            <inertial pos="0.00548 0.000975 -0.115" mass="0.154" diaginertia="0.00108 0.0011 3.29e-5"/>
            <joint name="RR_calf" class="knee"/>
            <geom class="calf_geom"/>
            <body name="RR_foot" pos="0 0 -0.213">
              <inertial pos="0 0 0" mass="0.04" diaginertia="9.6e-6 9.6e-6 9.6e-6"/>
              <geom name="RR_foot" class="foot_geom"/>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <motor name="FL_hip" joint="FL_hip" class="dog"/>
    <motor name="FL_thigh" joint="FL_thigh" class="dog"/>
    <motor name="FL_calf" joint="FL_calf" class="knee"/>
    <motor name="FR_hip" joint="FR_hip" class="dog"/>
    <motor name="FR_thigh" joint="FR_thigh" class="dog"/>
    <motor name="FR_calf" joint="FR_calf" class="knee"/>
    <motor name="RL_hip" joint="RL_hip" class="dog"/>
    <motor name="RL_thigh" joint="RL_thigh" class="dog"/>
    <motor name="RL_calf" joint="RL_calf" class="knee"/>
    <motor name="RR_hip" joint="RR_hip" class="dog"/>
    <motor name="RR_thigh" joint="RR_thigh" class="dog"/>
    <motor name="RR_calf" joint="RR_calf" class="knee"/>
  </actuator>

  <keyframe>
    <!-- Feet 0.2868 m below the trunk origin (0.2648 leg + 0.022 foot): start them 0.8 mm
         into the floor, close to where the soft contacts settle under the weight. -->
    <key name="home" qpos="0 0 0.286 1 0 0 0
                           0 0.9 -1.8  0 0.9 -1.8  0 0.9 -1.8  0 0.9 -1.8"/>
  </keyframe>
</mujoco>
