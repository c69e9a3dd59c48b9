<!-- Torque-controlled Panda in its scene (built-in name `panda_scene`). -->
<mujoco model="panda_scene">
  <include file="panda.xml"/>
  <include file="panda_scene_common.xml"/>
</mujoco>
