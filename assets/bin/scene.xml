<mujoco model="bin scene">
  <!-- The empty bin on a floor and a 40 g test block dropped into it. -->
  <include file="bin.xml"/>

  <option timestep="0.004"/>

  <statistic center="0 0 0.05" extent="0.3"/>

  <visual>
    <headlight diffuse="0.6 0.6 0.6" ambient="0.3 0.3 0.3" specular="0 0 0"/>
    <global azimuth="120" elevation="-35" offwidth="640" offheight="480"/>
    <quality offsamples="0"/>
  </visual>

  <asset>
    <texture type="2d" name="groundplane" builtin="checker" mark="edge" rgb1="0.2 0.3 0.4" rgb2="0.1 0.2 0.3"
             markrgb="0.8 0.8 0.8" width="300" height="300"/>
    <material name="groundplane" texture="groundplane" texuniform="true" texrepeat="5 5" reflectance="0"/>
  </asset>

  <worldbody>
    <light pos="0 0 1.0" dir="0 0 -1" directional="true" castshadow="false"/>
    <!-- The bin's floor slab is 20 mm thick: its underside, on the floor, is at z = -0.02. -->
    <geom name="floor" size="0 0 0.05" pos="0 0 -0.02" type="plane" material="groundplane"/>
    <camera name="top" pos="0 0 0.5" xyaxes="1 0 0 0 1 0" fovy="27"/>
    <body name="block" pos="0.02 0.01 0.15">
      <freejoint/>
      <geom type="box" size="0.02 0.02 0.02" mass="0.04" rgba="0.2 0.7 0.3 1"/>
    </body>
  </worldbody>
</mujoco>
