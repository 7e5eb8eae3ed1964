<mujoco model="gripper6 scene">
  <include file="gripper6.xml"/>

  <statistic center="0 0 0.15" extent="0.5"/>

  <visual>
    <headlight diffuse="0.6 0.6 0.6" ambient="0.3 0.3 0.3" specular="0 0 0"/>
    <global azimuth="120" elevation="-25" offwidth="640" offheight="480"/>
    <quality offsamples="0"/>
  </visual>

  <asset>
    <texture type="2d" name="groundplane" builtin="checker" mark="edge" rgb1="0.2 0.3 0.4" rgb2="0.1 0.2 0.3"
             markrgb="0.8 0.8 0.8" width="300" height="300"/>
    <material name="groundplane" texture="groundplane" texuniform="true" texrepeat="5 5" reflectance="0"/>
  </asset>

  <worldbody>
    <light pos="0 0 1.5" dir="0 0 -1" directional="true" castshadow="false"/>
    <geom name="floor" size="0 0 0.05" type="plane" material="groundplane"/>
    <!-- A 40 g test block to grasp. -->
    <body name="block" pos="0 0 0.02">
      <freejoint/>
      <geom type="box" size="0.02 0.02 0.02" mass="0.04" rgba="0.2 0.7 0.3 1"/>
    </body>
  </worldbody>

  <keyframe>
    <key name="home" qpos="0 0 0.25 0.04 0.04 0.04 0.04 0.04 0.04 0 0 0.02 1 0 0 0"
         ctrl="0 0 0.25 80"/>
  </keyframe>
</mujoco>
