<mujoco model="rubber_bands scene">
  <!-- One strip dropped onto a floor. Piles of many strips in the bin (assets/bin/) are composed by
       noodlesim.scene. -->
  <include file="rubber_band.xml"/>

  <statistic center="0 0 0.01" extent="0.2"/>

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
    <geom name="floor" size="0 0 0.05" type="plane" material="groundplane"/>
    <camera name="top" pos="0 0 0.3" xyaxes="1 0 0 0 1 0" fovy="27"/>
  </worldbody>
</mujoco>
