<!-- A planar point mass (two slide joints, two motors) and a mocap goal. -->
<mujoco model="particle">
  <compiler angle="radian"/>
  <option timestep="0.01" integrator="implicitfast">
    <flag gravity="disable" contact="disable"/>
  </option>

  <visual>
    <headlight ambient="0.4 0.4 0.4" diffuse="0.6 0.6 0.6"/>
  </visual>

  <asset>
    <texture name="grid" type="2d" builtin="checker" rgb1=".1 .2 .3" rgb2=".2 .3 .4"
             width="300" height="300" mark="edge" markrgb=".2 .3 .4"/>
    <material name="grid" texture="grid" texrepeat="1 1" texuniform="true" reflectance=".2"/>
  </asset>

  <worldbody>
    <light name="light" pos="0 0 3"/>
    <geom name="ground" type="plane" size="0.5 0.5 0.1" material="grid" pos="0 0 -0.01"/>
    <body name="pointmass" pos="0 0 0.01">
      <joint name="root_x" type="slide" axis="1 0 0" range="-0.3 0.3" damping="0.1"/>
      <joint name="root_y" type="slide" axis="0 1 0" range="-0.3 0.3" damping="0.1"/>
      <geom name="pointmass" type="sphere" size="0.01" mass="0.3" rgba="0.7 0.5 0.3 1"/>
      <site name="tip" size="0.005"/>
    </body>
    <body name="goal" mocap="true" pos="0.2 0.1 0.01">
      <geom type="sphere" size="0.012" rgba="0 1 0 0.5" contype="0" conaffinity="0"/>
    </body>
  </worldbody>

  <actuator>
    <motor name="x" joint="root_x" gear="1" ctrllimited="true" ctrlrange="-1 1"/>
    <motor name="y" joint="root_y" gear="1" ctrllimited="true" ctrlrange="-1 1"/>
  </actuator>

  <keyframe>
    <key name="home" qpos="0 0" mpos="0.2 0.1 0.01" mquat="1 0 0 0"/>
  </keyframe>
</mujoco>
