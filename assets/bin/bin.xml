<mujoco model="bin">
  <!--
    Open bin, inner 150 mm x 120 mm x 100 mm, floor top at z = 0 (world frame). Floor and walls are
    20 mm thick boxes: thin rods hitting a 10 mm static floor at a few m/s tunnelled through at dt 2 ms,
    a 20 mm slab plus a damped, low drop (noodlesim.pile) keeps every strip inside.
    noodlesim.scene resizes these geoms from the scene config; the names are part of the interface.
  -->
  <default>
    <default class="bin">
      <geom type="box" contype="1" conaffinity="1" friction="0.6 0.005 0.0001" solref="0.004 1"
            rgba="0.42 0.45 0.50 1"/>
    </default>
  </default>
  <worldbody>
    <body name="bin" childclass="bin">
      <geom name="bin_floor" size="0.095 0.08 0.01" pos="0 0 -0.01"/>
      <geom name="bin_wall_px" size="0.01 0.08 0.05" pos="0.085 0 0.05"/>
      <geom name="bin_wall_nx" size="0.01 0.08 0.05" pos="-0.085 0 0.05"/>
      <geom name="bin_wall_py" size="0.075 0.01 0.05" pos="0 0.07 0.05"/>
      <geom name="bin_wall_ny" size="0.075 0.01 0.05" pos="0 -0.07 0.05"/>
    </body>
  </worldbody>
</mujoco>
