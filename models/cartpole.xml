<!-- Cart-pole in MJPC's conventions: theta = 0 is upright, the slide moves the
     cart along x, one motor with gear 10 and control in [-1, 1]. Written for
     labkit; dimensions follow MJPC's cartpole task (cart 1 kg, pole 1 m). -->
<mujoco model="cartpole">
  <compiler angle="radian"/>
  <option timestep="0.01" integrator="implicitfast"/>

  <visual>
    <headlight ambient="0.4 0.4 0.4" diffuse="0.6 0.6 0.6"/>
  </visual>

  <asset>
    <texture name="grid" type="2d" builtin="checker" rgb1=".1 .2 .3" rgb2=".2 .3 .4"
             width="300" height="300" mark="edge" markrgb=".2 .3 .4"/>
    <material name="grid" texture="grid" texrepeat="1 1" texuniform="true" reflectance=".2"/>
    <material name="self" rgba=".7 .5 .3 1"/>
    <material name="decoration" rgba=".3 .5 .7 1"/>
  </asset>

  <default>
    <default class="pole">
      <joint type="hinge" axis="0 1 0" damping="2e-6"/>
      <geom type="capsule" fromto="0 0 0 0 0 1" size="0.045" material="self" mass="0.1"/>
    </default>
  </default>

  <worldbody>
    <light name="light" pos="0 0 6"/>
    <camera name="fixed" pos="0 -4 1" zaxis="0 -1 0"/>
    <geom name="floor" pos="0 0 -0.05" size="4 4 0.2" type="plane" material="grid"/>
    <geom name="rail1" type="capsule" pos="0 0.07 1" zaxis="1 0 0" size="0.02 2"
          material="decoration" contype="0" conaffinity="0"/>
    <geom name="rail2" type="capsule" pos="0 -0.07 1" zaxis="1 0 0" size="0.02 2"
          material="decoration" contype="0" conaffinity="0"/>
    <body name="cart" pos="0 0 1">
      <joint name="slider" type="slide" limited="true" axis="1 0 0" range="-1.8 1.8"
             solreflimit="0.08 1" damping="5e-4"/>
      <geom name="cart" type="box" size="0.2 0.15 0.1" material="self" mass="1"
            contype="0" conaffinity="0"/>
      <body name="pole" childclass="pole">
        <joint name="hinge"/>
        <geom name="pole" contype="0" conaffinity="0"/>
        <site name="tip" pos="0 0 1" size="0.02"/>
      </body>
    </body>
    <!-- Goal marker for the cart position (moved by the task's goal parameter). -->
    <body name="goal" mocap="true" pos="0 0 1">
      <geom type="sphere" size="0.04" rgba="0 1 0 0.4" contype="0" conaffinity="0"/>
    </body>
  </worldbody>

  <actuator>
    <motor name="slide" joint="slider" gear="10" ctrllimited="true" ctrlrange="-1 1"/>
  </actuator>

  <keyframe>
    <key name="upright" qpos="0 0"/>
    <key name="hanging" qpos="0 3.141592653589793"/>
  </keyframe>
</mujoco>
