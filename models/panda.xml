<!--
  Franka Emika Panda with torque motors (built-in name `panda`).
  The arm and hand are defined once in panda_body.xml (sources cited there);
  this file adds one motor per joint: ctrl is joint torque in N m (gear 1),
  ctrlrange = Franka's torque limits.
-->
<mujoco model="panda">
  <include file="panda_body.xml"/>

  <actuator>
    <motor name="joint1" joint="joint1" gear="1" ctrlrange="-87 87"/>
    <motor name="joint2" joint="joint2" gear="1" ctrlrange="-87 87"/>
    <motor name="joint3" joint="joint3" gear="1" ctrlrange="-87 87"/>
    <motor name="joint4" joint="joint4" gear="1" ctrlrange="-87 87"/>
    <motor name="joint5" joint="joint5" gear="1" ctrlrange="-12 12"/>
    <motor name="joint6" joint="joint6" gear="1" ctrlrange="-12 12"/>
    <motor name="joint7" joint="joint7" gear="1" ctrlrange="-12 12"/>
  </actuator>

  <keyframe>
    <key name="home" qpos="0 0 0 -1.5708 0 1.5708 -0.7853"/>
  </keyframe>
</mujoco>
