<!--
  The world around a Panda (included by panda_scene.xml and
  panda_position_scene.xml, not a model on its own): floor, lights, a
  mocap `target` for task-space controllers and a mocap `obstacle` sphere for
  the nullspace elbow-avoidance exercise. Both mocap bodies are visual only
  (contype = conaffinity = 0): dragging them never pushes the arm.
-->
<mujoco model="panda scene common">
  <statistic center="0.3 0 0.4" extent="1.0" meansize="0.05"/>

  <visual>
    <headlight diffuse="0.6 0.6 0.6" ambient="0.3 0.3 0.3" specular="0 0 0"/>
    <global azimuth="120" elevation="-20"/>
  </visual>

  <asset>
    <texture name="panda_scene_grid" type="2d" builtin="checker" rgb1=".2 .3 .4"
             rgb2=".1 .15 .2" width="512" height="512" mark="cross" markrgb=".8 .8 .8"/>
    <material name="panda_scene_grid" texture="panda_scene_grid" texrepeat="1 1"
              texuniform="true" reflectance="0.1"/>
  </asset>

  <worldbody>
    <light name="sun" pos="0 0 2" dir="0 0 -1" directional="true"/>
    <light name="spot" pos="1 -1 2" dir="-0.5 0.5 -1" diffuse="0.3 0.3 0.3"/>
    <geom name="floor" type="plane" size="1.5 1.5 0.05" material="panda_scene_grid"/>

    <!-- tool target: 0.5 m ahead, 0.5 m up, tool pointing down (x axis flipped) -->
    <body name="target" mocap="true" pos="0.5 0 0.5" quat="0 1 0 0">
      <geom name="target" type="box" size="0.03 0.03 0.03" contype="0" conaffinity="0"
            rgba="0.6 0.3 0.3 0.4" group="1"/>
      <site name="target" type="sphere" size="0.01" rgba="0 0 1 1" group="1"/>
    </body>

    <!-- obstacle for the elbow: beside the elbow at the home pose -->
    <body name="obstacle" mocap="true" pos="0.1 0.2 0.65">
      <geom name="obstacle" type="sphere" size="0.08" contype="0" conaffinity="0"
            rgba="0.9 0.2 0.2 0.35" group="1"/>
    </body>
  </worldbody>
</mujoco>
