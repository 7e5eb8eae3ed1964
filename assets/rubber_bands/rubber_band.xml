<mujoco model="rubber_band">
  <!--
    One 8 mm x 100 mm x 3 mm rubber strip as a 1-D flexcomp rod (discrete elastic rod, MuJoCo >= 4.0).
    Units: SI (m, kg, Pa, s). The strip lies along x, centred on the flexcomp position, flat side down.

    The values are the strip of the default scene (noodlesim.config.DEFAULT_SCENE, preset 0.3; sources
    in README.md): width 8 mm, length 100 mm (paper), thickness 3 mm, density 1150 kg/m^3 -> mass
    2.76 g, Young's modulus 0.48 MPa (the similarity modulus: the bending length of a 1.2 mm band),
    Poisson 0.45, friction 0.8, Rayleigh damping 0.01 s, edge and contact time constants 8 ms. Scene
    0.3 also gives each strip a rest curl (40 mm +/- 30%); this file is straight.
    noodlesim.scene rewrites every value that StripConfig and PhysicsConfig set (segments, mass,
    section, elasticity, contact, options) when composing a bin; tests/test_assets.py checks that this
    file agrees with the default scene.
  -->
  <compiler autolimits="true"/>
  <option timestep="0.004" integrator="discrete" solver="CG" tolerance="1e-4" iterations="100"
          cone="pyramidal"/>
  <worldbody>
    <!-- 6 segments of 16.7 mm. radius must equal the minor half-size for a box section (else the
         compiler's "spacing larger than geometry" check uses the default radius). -->
    <flexcomp name="band" type="grid" dim="1" count="7 1 1" spacing="0.016666667 1 1" pos="0 0 0.01"
              mass="0.00276" radius="0.0015" rgba="0.85 0.35 0.25 1">
      <edge equality="true" solref="0.008 1"/>
      <elasticity young="4.8e5" poisson="0.45" damping="0.01" section="box" sectionsize="0.004 0.0015"/>
      <contact selfcollide="none" condim="3" friction="0.8" solref="0.008 1" contype="1" conaffinity="3"/>
    </flexcomp>
  </worldbody>
</mujoco>
