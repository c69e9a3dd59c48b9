<!--
  Franka Emika Panda with position servos (built-in name `panda_position`).
  The arm and hand are defined once in panda_body.xml (sources cited there);
  this file adds one position servo per joint, force = kp (ctrl - q) - kv qdot,
  with the gains MuJoCo Menagerie's Panda uses (kv = kp / 10), ctrlrange = the
  joint range and forcerange = Franka's torque limits.
-->
<mujoco model="panda_position">
  <include file="panda_body.xml"/>

  <actuator>
    <position name="joint1" joint="joint1" kp="4500" kv="450" ctrlrange="-2.8973 2.8973"
              forcerange="-87 87"/>
    <position name="joint2" joint="joint2" kp="4500" kv="450" ctrlrange="-1.7628 1.7628"
              forcerange="-87 87"/>
    <position name="joint3" joint="joint3" kp="3500" kv="350" ctrlrange="-2.8973 2.8973"
              forcerange="-87 87"/>
    <position name="joint4" joint="joint4" kp="3500" kv="350" ctrlrange="-3.0718 -0.0698"
              forcerange="-87 87"/>
    <position name="joint5" joint="joint5" kp="2000" kv="200" ctrlrange="-2.8973 2.8973"
              forcerange="-12 12"/>
    <position name="joint6" joint="joint6" kp="2000" kv="200" ctrlrange="-0.0175 3.7525"
              forcerange="-12 12"/>
    <position name="joint7" joint="joint7" kp="2000" kv="200" ctrlrange="-2.8973 2.8973"
              forcerange="-12 12"/>
  </actuator>

  <keyframe>
    <key name="home" qpos="0 0 0 -1.5708 0 1.5708 -0.7853"
         ctrl="0 0 0 -1.5708 0 1.5708 -0.7853"/>
  </keyframe>
</mujoco>
