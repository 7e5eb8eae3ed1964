<mujoco model="rubber_bands scene">
  <!-- One strip dropped into the empty bin. Piles of many strips are composed by noodlesim.scene. -->
  <include file="bin.xml"/>
  <include file="rubber_band.xml"/>

  <statistic center="0 0 0.03" extent="0.3"/>

  <visual>
    <headlight diffuse="0.6 0.6 0.6" ambient="0.3 0.3 0.3" specular="0 0 0"/>
    <global azimuth="120" elevation="-35" offwidth="640" offheight="480"/>
    <quality offsamples="0"/>
  </visual>

  <worldbody>
    <light pos="0 0 1.0" dir="0 0 -1" directional="true" castshadow="false"/>
    <camera name="top" pos="0 0 0.5" xyaxes="1 0 0 0 1 0" fovy="27"/>
  </worldbody>
</mujoco>
