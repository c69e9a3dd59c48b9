<!-- Acrobot: two 1 m capsule links of 1 kg (radii 0.05 and 0.049), the
     shoulder passive, the elbow driven (motor, gear 2, ctrl in [-1, 1]), joint
     damping 0.05, timestep 0.01: MJPC's acrobot (mjpc/tasks/acrobot). theta = 0
     is upright for both joints; the keyframe "hanging" (3.142, 0 in MJPC) is the
     swing-up start.
     Integrator: this file keeps RK4 because labkit's session tests need one
     RK4 model (split_step off); the acrobot-swingup task (labkit.mpc.tasks)
     compiles it with MJPC's default Euler integrator through MjSpec, which is
     also what mjd_transitionFD requires. -->
<mujoco model="acrobot">
  <compiler angle="radian"/>
  <option timestep="0.01" integrator="RK4">
    <flag constraint="disable" energy="enable"/>
  </option>

  <visual>
    <headlight ambient="0.4 0.4 0.4" diffuse="0.6 0.6 0.6"/>
  </visual>

  <asset>
    <texture name="grid" type="2d" builtin="checker" rgb1=".1 .2 .3" rgb2=".2 .3 .4"
             width="300" height="300" mark="edge" markrgb=".2 .3 .4"/>
    <material name="grid" texture="grid" texrepeat="1 1" texuniform="true" reflectance=".2"/>
    <material name="self" rgba=".7 .5 .3 1"/>
  </asset>

  <default>
    <joint type="hinge" axis="0 1 0" damping="0.05"/>
    <geom type="capsule" mass="1" material="self" contype="0" conaffinity="0"/>
  </default>

  <worldbody>
    <light name="light" pos="0 0 6"/>
    <geom name="floor" size="3 3 0.2" type="plane" material="grid"/>
    <body name="upper_arm" pos="0 0 2">
      <joint name="shoulder"/>
      <geom name="upper_arm" fromto="0 0 0 0 0 1" size="0.05"/>
      <body name="lower_arm" pos="0 0 1">
        <joint name="elbow"/>
        <geom name="lower_arm" fromto="0 0 0 0 0 1" size="0.049"/>
        <site name="tip" pos="0 0 1" size="0.01"/>
      </body>
    </body>
    <body name="target" mocap="true" pos="0 0 4">
      <geom type="sphere" size="0.05" rgba="0 1 0 0.4"/>
    </body>
  </worldbody>

  <actuator>
    <motor name="elbow" joint="elbow" gear="2" ctrllimited="true" ctrlrange="-1 1"/>
  </actuator>

  <keyframe>
    <key name="upright" qpos="0 0"/>
    <key name="hanging" qpos="3.142 0"/>
  </keyframe>
</mujoco>
