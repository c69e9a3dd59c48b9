<!--
  Franka Emika Panda arm + hand, written for this course from published facts.
  This file holds the one body definition that every Panda variant includes
  (panda.xml: torque motors, panda_position.xml: position servos); it has no
  actuators of its own.

  Kinematics: Franka's modified (Craig) Denavit-Hartenberg parameters
  (Franka Control Interface documentation, "Robot and interface specifications"):

      joint   a [m]     d [m]    alpha [rad]
        1     0         0.333     0
        2     0         0        -pi/2
        3     0         0.316     pi/2
        4     0.0825    0         pi/2
        5    -0.0825    0.384    -pi/2
        6     0         0         pi/2
        7     0.088     0         pi/2
      flange  0         0.107     0

  With the modified convention T(i-1, i) = RotX(alpha) TransX(a) RotZ(q) TransZ(d),
  body i sits at pos = (a, 0, 0) + RotX(alpha) (0, 0, d) with orientation
  RotX(alpha), and its hinge turns about its own z axis. Written below as
  axisangle="1 0 0 alpha" so each line can be read against the table.

  The Franka Hand is mounted on the flange turned by -pi/4 about the flange z
  axis; the tool frame `attachment_site` lies 0.107 m beyond the flange on the
  hand (the same place and orientation as MuJoCo Menagerie's Panda, which
  tests/test_models.py checks). Its orientation is the flange frame turned by
  -pi/2 about z (-pi/4 hand mounting, then -pi/4 more).

  Limits (Franka Emika Panda datasheet / FCI "limits for Panda"):
      q_min  [-2.8973 -1.7628 -2.8973 -3.0718 -2.8973 -0.0175 -2.8973] rad
      q_max  [ 2.8973  1.7628  2.8973 -0.0698  2.8973  3.7525  2.8973] rad
      dq_max [ 2.1750  2.1750  2.1750  2.1750  2.6100  2.6100  2.6100] rad/s
      tau_max [87 87 87 87 12 12 12] N m
  MuJoCo has no joint velocity limit, so dq_max is stored as the custom
  numeric `velocity_limit` for controllers to read; tau_max is each joint's
  actuatorfrcrange, so both actuator variants saturate at the real torques.

  Link masses, centres of mass and inertia tensors (link frames, kg, m, kg m^2):
  C. Gaz, M. Cognetti, A. Oliva, P. Robuffo Giordano, A. De Luca,
  "Dynamic Identification of the Franka Emika Panda Robot With Retrieval of
  Feasible Parameters Using Penalty-Based Optimization", IEEE Robotics and
  Automation Letters 4(4), 4147-4154, 2019 (the same values are published in
  franka_description's inertial.yaml). fullinertia = Ixx Iyy Izz Ixy Ixz Iyz.
  The hand's 0.73 kg is the Franka Hand datasheet mass; its inertia is that of
  a 0.2 x 0.06 x 0.07 m box (an estimate, not identified).

  Geometry is primitive (capsules, cylinders, boxes), sized by eye from the
  datasheet drawings: good enough to see, to collide with the floor and
  objects, not a collision model of the real arm. Arm geoms have contype=0,
  conaffinity=1: they touch the floor and objects but not each other, so
  random configurations inside the joint limits never lock up on
  self-contact of the rough shapes.

  Joint damping and armature: armature 0.1 kg m^2 stands in for the reflected
  rotor inertia behind each harmonic drive, damping 1 N m s/rad for the
  viscous friction Gaz et al. identify (of that order); both keep explicit
  integration of stiff servos stable at the 2 ms step.
-->
<mujoco model="panda body">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.002" integrator="implicitfast"/>

  <custom>
    <numeric name="velocity_limit" data="2.175 2.175 2.175 2.175 2.61 2.61 2.61"/>
  </custom>

  <default>
    <default class="panda">
      <joint axis="0 0 1" armature="0.1" damping="1" range="-2.8973 2.8973"
             actuatorfrcrange="-87 87"/>
      <geom contype="0" conaffinity="1" group="2" material="panda_white" density="0"/>
      <site group="3" rgba="1 0.6 0 1" size="0.01"/>
      <default class="wrist">
        <joint actuatorfrcrange="-12 12"/>
      </default>
      <default class="dark">
        <geom material="panda_dark"/>
      </default>
    </default>
  </default>

  <asset>
    <material name="panda_white" rgba="0.92 0.93 0.94 1" specular="0.5" shininess="0.25"/>
    <material name="panda_dark" rgba="0.25 0.25 0.25 1" specular="0.5" shininess="0.25"/>
  </asset>

  <worldbody>
    <body name="link0" childclass="panda">
      <inertial mass="0.629769" pos="-0.041018 -0.00014 0.049974"
                fullinertia="0.00315 0.00388 0.004285 8.2904e-7 0.00015 8.2299e-6"/>
      <geom name="link0_base" type="cylinder" size="0.075 0.01" pos="-0.03 0 0.01" class="dark"/>
      <geom name="link0_body" type="capsule" fromto="-0.04 0 0.06 0 0 0.14" size="0.065"/>

      <!-- joint 1: a=0, d=0.333, alpha=0 -->
      <body name="link1" pos="0 0 0.333">
        <inertial mass="4.970684" pos="0.003875 0.002081 -0.04762"
                  fullinertia="0.70337 0.70661 0.009117 -0.000139 0.006772 0.019169"/>
        <joint name="joint1"/>
        <geom name="link1_column" type="capsule" fromto="0 0 -0.18 0 0 -0.03" size="0.06"/>
        <geom name="link1_shoulder" type="cylinder" fromto="0 -0.06 0 0 0.06 0" size="0.06"/>

        <!-- joint 2: a=0, d=0, alpha=-pi/2 -->
        <body name="link2" axisangle="1 0 0 -1.5707963268">
          <inertial mass="0.646926" pos="-0.003141 -0.02872 0.003495"
                    fullinertia="0.007962 0.02811 0.025995 -0.003925 0.010254 0.000704"/>
          <joint name="joint2" range="-1.7628 1.7628"/>
          <geom name="link2_upper_arm" type="capsule" fromto="0 -0.05 0 0 -0.2 0" size="0.06"/>

          <!-- joint 3: a=0, d=0.316, alpha=pi/2: RotX(pi/2) (0 0 0.316) = (0 -0.316 0) -->
          <body name="link3" pos="0 -0.316 0" axisangle="1 0 0 1.5707963268">
            <inertial mass="3.228604" pos="0.027518 0.039252 -0.066502"
                      fullinertia="0.037242 0.036155 0.01083 -0.004761 -0.011396 -0.012805"/>
            <joint name="joint3"/>
            <geom name="link3_upper_arm" type="capsule" fromto="0 0 -0.12 0 0 -0.03" size="0.06"/>
            <geom name="link3_offset" type="capsule" fromto="0 0 0 0.0825 0 0" size="0.055"/>

            <!-- joint 4: a=0.0825, d=0, alpha=pi/2 -->
            <body name="link4" pos="0.0825 0 0" axisangle="1 0 0 1.5707963268">
              <inertial mass="3.587895" pos="-0.05317 0.104419 0.027454"
                        fullinertia="0.025853 0.019552 0.028323 0.007796 -0.001332 0.008641"/>
              <joint name="joint4" range="-3.0718 -0.0698"/>
              <!-- the elbow: on the joint-4 axis, for nullspace elbow tasks -->
              <site name="elbow_site"/>
              <geom name="link4_elbow" type="cylinder" fromto="0 0 -0.06 0 0 0.06" size="0.06"
                    class="dark"/>
              <geom name="link4_offset" type="capsule" fromto="0 0 0 -0.0825 0.08 0" size="0.055"/>

              <!-- joint 5: a=-0.0825, d=0.384, alpha=-pi/2: RotX(-pi/2) (0 0 0.384) = (0 0.384 0) -->
              <body name="link5" pos="-0.0825 0.384 0" axisangle="1 0 0 -1.5707963268">
                <inertial mass="1.225946" pos="-0.011953 0.041065 -0.038437"
                          fullinertia="0.035549 0.029474 0.008627 -0.002117 -0.004037 0.000229"/>
                <joint name="joint5" class="wrist"/>
                <geom name="link5_forearm" type="capsule" fromto="0 0 -0.3 0 0 -0.08" size="0.05"/>
                <geom name="link5_wrist" type="capsule" fromto="0 0.03 -0.08 0 0.08 0" size="0.045"/>

                <!-- joint 6: a=0, d=0, alpha=pi/2 -->
                <body name="link6" axisangle="1 0 0 1.5707963268">
                  <inertial mass="1.666555" pos="0.060149 -0.014117 -0.010517"
                            fullinertia="0.001964 0.004354 0.005433 0.000109 -0.001158 0.000341"/>
                  <joint name="joint6" range="-0.0175 3.7525" class="wrist"/>
                  <geom name="link6_wrist" type="cylinder" fromto="0 0 -0.05 0 0 0.03" size="0.055"
                        class="dark"/>
                  <geom name="link6_offset" type="capsule" fromto="0 0 0 0.088 0 0" size="0.045"/>

                  <!-- joint 7: a=0.088, d=0, alpha=pi/2 -->
                  <body name="link7" pos="0.088 0 0" axisangle="1 0 0 1.5707963268">
                    <inertial mass="0.735522" pos="0.010517 -0.004252 0.061597"
                              fullinertia="0.012516 0.010027 0.004815 -0.000428 -0.001196 -0.000741"/>
                    <joint name="joint7" class="wrist"/>
                    <geom name="link7_flange" type="cylinder" fromto="0 0 -0.03 0 0 0.1" size="0.045"/>

                    <!-- flange: d=0.107; the hand is mounted turned by -pi/4 about z -->
                    <body name="hand" pos="0 0 0.107" axisangle="0 0 1 -0.7853981634">
                      <inertial mass="0.73" pos="0 0 0.035" diaginertia="0.00273 0.00052 0.00265"/>
                      <geom name="hand_mount" type="cylinder" size="0.04 0.005" pos="0 0 0.005"
                            class="dark"/>
                      <geom name="hand_body" type="box" size="0.03 0.1 0.028" pos="0 0 0.038"/>
                      <geom name="hand_finger_left" type="box" size="0.009 0.01 0.025"
                            pos="0 0.03 0.0834" class="dark"/>
                      <geom name="hand_finger_right" type="box" size="0.009 0.01 0.025"
                            pos="0 -0.03 0.0834" class="dark"/>
                      <!-- tool frame: 0.107 m beyond the flange, turned -pi/4 more about z -->
                      <site name="attachment_site" pos="0 0 0.107" axisangle="0 0 1 -0.7853981634"
                            group="1" rgba="1 0 0 1"/>
                    </body>
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
</mujoco>
