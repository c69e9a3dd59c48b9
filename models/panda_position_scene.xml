<!-- Position-servo Panda in its scene (built-in name `panda_position_scene`). -->
<mujoco model="panda_position_scene">
  <include file="panda_position.xml"/>
  <include file="panda_scene_common.xml"/>
</mujoco>
