<!--
  The quadruped (quadruped.xml) standing on a floor (built-in name
  `quadruped_scene`): the model of the `quadruped-push` lab. The floor takes
  contacts from the robot's geoms (contype 1 meets their conaffinity 1; the
  robot's own geoms never meet each other).
-->
<mujoco model="quadruped_scene">
  <include file="quadruped.xml"/>

  <statistic center="0 0 0.25" extent="1.2" meansize="0.05"/>

  <visual>
    <headlight diffuse="0.6 0.6 0.6" ambient="0.3 0.3 0.3" specular="0 0 0"/>
    <global azimuth="150" elevation="-20"/>
  </visual>

  <asset>
    <texture name="quadruped_grid" type="2d" builtin="checker" rgb1=".2 .3 .4"
             rgb2=".1 .15 .2" width="512" height="512" mark="cross" markrgb=".8 .8 .8"/>
    <material name="quadruped_grid" texture="quadruped_grid" texrepeat="2 2"
              texuniform="true" reflectance="0.1"/>
  </asset>

  <worldbody>
    <light name="sun" pos="0 0 3" dir="0 0 -1" directional="true"/>
    <light name="spot" pos="1 -1 2" dir="-0.5 0.5 -1" diffuse="0.3 0.3 0.3"/>
    <geom name="floor" type="plane" size="4 4 0.05" material="quadruped_grid"
          contype="1" conaffinity="2" friction="1 0.005 0.0001"/>
  </worldbody>
</mujoco>
