<mujoco model="rubber_band">
  <!--
    One 8 mm x 100 mm x 3 mm natural-rubber strip as a 1-D flexcomp rod (discrete elastic rod,
    MuJoCo >= 4.0). Units: SI (m, kg, Pa). The strip lies along x, centred on the flexcomp position, flat side
    down. noodlesim.scene rewrites count/spacing (segments) and the section when composing a bin.

    Physical parameters (sources in README.md):
      width 8 mm, length 100 mm (paper), thickness 3 mm, density 1150 kg/m^3 -> mass 2.76 g,
      Young's modulus 3 MPa, Poisson 0.45, friction 0.8, Rayleigh damping 0.01 s.
  -->
  <compiler autolimits="true"/>
  <option timestep="0.004" integrator="discrete" solver="CG" tolerance="1e-3" iterations="50"
          cone="pyramidal"/>
  <worldbody>
    <!-- 6 segments of 16.7 mm. radius must equal the minor half-size for a box section (else the
         compiler's "spacing larger than geometry" check uses the default radius). -->
    <flexcomp name="band" type="grid" dim="1" count="7 1 1" spacing="0.0166667 1 1" pos="0 0 0.01"
              mass="0.00276" radius="0.0015" rgba="0.85 0.35 0.25 1">
      <edge equality="true"/>
      <elasticity young="3e6" poisson="0.45" damping="0.01" section="box" sectionsize="0.004 0.0015"/>
      <contact selfcollide="none" condim="3" friction="0.8" solref="0.004 1" contype="1" conaffinity="3"/>
    </flexcomp>
  </worldbody>
</mujoco>
